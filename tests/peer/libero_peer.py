"""The real LIBERO as a test peer: states, frames, traces and the composed XML.

    libero_peer.py OUT_DIR JOB.json

JOB is {"hard_reset": bool, "cameras": bool (camera observations; both default true), "cases": [{"suite", "task", "init", "warmup": 10, "actions": [[7]...] | null,
"frames": [128, 256], "xml": bool, "objects": bool, "init_state": bool}]}. For each case it
writes, under OUT_DIR, with `init_state` the state right after `set_init_state` (before the
warm-up) as `init_states/<suite>_<task>_<init>.json`, then
`<suite>_<task>_<init>.state.json` (examples/libero_state.py's layout), the frames as
`..._<camera>_<size>.png` (flipped 180°, as openpi's client sends them), the trace
`..._trace.csv` (`step,eef_x,eef_y,eef_z,finger_l,finger_r`; row 0 is the start), the object
positions after the warm-up `..._objects.json`, and `..._model.xml` (MuJoCo's saved XML).
One env is built per (suite, task) and reused across its inits.
"""

import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "examples"))

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from libero_state import SETTLE, make_env, reset_to, state_record  # noqa: E402

CAMERAS = {"agentview": "agentview_image", "eye_in_hand": "robot0_eye_in_hand_image"}


def trace_row(env, step):
    robot = env.env.robots[0]
    sim = env.env.sim
    eef = sim.data.site_xpos[sim.model.site_name2id("gripper0_grip_site")]
    fingers = [sim.data.qpos[i] for i in robot._ref_gripper_joint_pos_indexes]
    return [step] + [float(v) for v in eef] + [float(v) for v in fingers]


def render(env, size):
    sim = env.env.sim
    out = {}
    for cam, _ in CAMERAS.items():
        name = "agentview" if cam == "agentview" else "robot0_eye_in_hand"
        img = sim.render(camera_name=name, width=size, height=size)
        out[cam] = np.ascontiguousarray(img[::-1, ::-1])
    return out


def main():
    out_dir, job_path = sys.argv[1], sys.argv[2]
    os.makedirs(out_dir, exist_ok=True)
    with open(job_path) as f:
        job = json.load(f)
    envs = {}
    for case in job["cases"]:
        suite, task, init = case["suite"], int(case["task"]), int(case["init"])
        key = (suite, task)
        if key not in envs:
            envs.clear()
            envs[key] = make_env(
                suite,
                task,
                hard_reset=bool(job.get("hard_reset", True)),
                cameras=bool(job.get("cameras", True)),
            )
        env, inits, _ = envs[key]
        stem = os.path.join(out_dir, f"{suite}_{task}_{init}")
        if case.get("init_state"):
            os.makedirs(os.path.join(out_dir, "init_states"), exist_ok=True)
            reset_to(env, inits, init, 0)
            with open(os.path.join(out_dir, "init_states", f"{suite}_{task}_{init}.json"), "w") as f:
                json.dump(state_record(env, suite, task, init), f)
            for _ in range(int(case.get("warmup", 10))):
                env.step(SETTLE)
        else:
            reset_to(env, inits, init, int(case.get("warmup", 10)))
        with open(stem + ".state.json", "w") as f:
            json.dump(state_record(env, suite, task, init), f)
        if case.get("xml"):
            with open(stem + "_model.xml", "w") as f:
                f.write(env.env.sim.model.get_xml())
        if case.get("objects"):
            sim = env.env.sim
            objs = {}
            for name, obj in env.env.objects_dict.items():
                body = sim.model.body_name2id(obj.root_body)
                objs[obj.root_body] = [float(v) for v in sim.data.xpos[body]]
            with open(stem + "_objects.json", "w") as f:
                json.dump(objs, f)
        for size in case.get("frames", []):
            for cam, img in render(env, int(size)).items():
                Image.fromarray(img).save(f"{stem}_{cam}_{size}.png")
        actions = case.get("actions")
        if actions:
            rows = [trace_row(env, 0)]
            for i, a in enumerate(actions):
                env.step(list(a))
                rows.append(trace_row(env, i + 1))
            with open(stem + "_trace.csv", "w") as f:
                f.write("step,eef_x,eef_y,eef_z,finger_l,finger_r\n")
                for r in rows:
                    f.write(",".join([str(r[0])] + [repr(v) for v in r[1:]]) + "\n")


if __name__ == "__main__":
    main()
