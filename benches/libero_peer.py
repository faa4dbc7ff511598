"""robosuite-LIBERO's control steps/s on a libero_spatial task, for `safecast bench world --peer`.

    libero_peer.py TASK STEPS SIZE

prints one JSON line {"no_camera": steps/s, "cameras": steps/s} (both cameras at SIZE px).
"""

import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "examples"))

from libero_state import SETTLE, make_env, reset_to  # noqa: E402


def rate(env, inits, steps):
    reset_to(env, inits, 0, 10)
    t = time.perf_counter()
    for _ in range(steps):
        env.step(SETTLE)
    return steps / (time.perf_counter() - t)


def main():
    task, steps, size = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    env, inits, _ = make_env("libero_spatial", task, size=size, hard_reset=False, cameras=False)
    none = rate(env, inits, steps)
    env.close()
    env, inits, _ = make_env("libero_spatial", task, size=size, hard_reset=False, cameras=True)
    cams = rate(env, inits, max(steps // 4, 5))
    print(json.dumps({"no_camera": none, "cameras": cams}))


if __name__ == "__main__":
    main()
