"""Write a safecast state file from a live LIBERO env (robosuite 1.4.0 + LIBERO).

A state file is the simulator's exact state: `safecast render|rollout --world libero --state F`
loads it with no warm-up steps added. Layout (docs/libero.md):

    {"suite", "task", "init", "state": [time, qpos..., qvel...],
     "fixtures": {"<fixture>_main": [x, y, z, qw, qx, qy, qz]},
     "controller": {"goal_pos": [3], "goal_ori": [9, row-major], "gripper": [2]}}

`controller` is optional: it is the OSC_POSE goal and the gripper's integrated command, which
robosuite keeps outside MuJoCo's state.

    python examples/libero_state.py --suite libero_spatial --task 0 --init 0 --out s.json

runs openpi's procedure (`env.seed(7)`, reset, `set_init_state`, 10 steps of
`[0,0,0,0,0,0,-1]`) and writes the state after the warm-up (`--warmup 0` for none).
"""

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

SETTLE = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]


def make_env(suite, task, size=256, seed=7, hard_reset=True, cameras=True):
    """Build LIBERO's env for a task the way openpi's LIBERO evaluation does.

    `hard_reset=False` keeps the compiled model across resets (fixtures are still re-placed);
    it saves the ~10 s recompilation of each reset. `cameras=False` renders no camera
    observations at each step (the frames cost ~0.3 s a step on a CPU)."""
    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    bench = benchmark.get_benchmark_dict()[suite]()
    t = bench.get_task(task)
    bddl = os.path.join(get_libero_path("bddl_files"), t.problem_folder, t.bddl_file)
    env = OffScreenRenderEnv(
        bddl_file_name=bddl,
        camera_heights=size,
        camera_widths=size,
        hard_reset=hard_reset,
        use_camera_obs=cameras,
    )
    env.seed(seed)
    return env, bench.get_task_init_states(task), bddl


def state_record(env, suite, task, init):
    """The state file's dict for the env as it is now."""
    inner = env.env
    sim = inner.sim
    fixtures = {}
    for name, fixture in inner.fixtures_dict.items():
        body = sim.model.body_name2id(fixture.root_body)
        fixtures[fixture.root_body] = [float(v) for v in sim.model.body_pos[body]] + [
            float(v) for v in sim.model.body_quat[body]
        ]
    ctrl = inner.robots[0].controller
    gripper = inner.robots[0].gripper
    return {
        "suite": suite,
        "task": task,
        "init": init,
        "state": [float(v) for v in env.get_sim_state()],
        "fixtures": fixtures,
        "controller": {
            "goal_pos": [float(v) for v in ctrl.goal_pos],
            "goal_ori": [float(v) for v in np.asarray(ctrl.goal_ori).reshape(9)],
            "gripper": [float(v) for v in gripper.current_action],
        },
    }


def reset_to(env, inits, init, warmup):
    env.reset()
    obs = env.set_init_state(inits[init])
    for _ in range(warmup):
        obs, _, _, _ = env.step(SETTLE)
    return obs


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="libero_spatial")
    ap.add_argument("--task", type=int, default=0)
    ap.add_argument("--init", type=int, default=0)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    env, inits, _ = make_env(args.suite, args.task)
    reset_to(env, inits, args.init, args.warmup)
    with open(args.out, "w") as f:
        json.dump(state_record(env, args.suite, args.task, args.init), f)


if __name__ == "__main__":
    main()
