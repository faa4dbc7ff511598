"""Stage-3 validation: every distractor loads, rests stably on the table (alone, at several yaws) and inside a
full task layout.

Run: /work/venvs/mj/bin/python assets/tools/distractor_check.py
"""
import math

import mujoco
import numpy as np

import compose
import layouts_check as L

KINDS = ["mug", "soda_can", "cereal_box", "water_bottle", "toy_block", "plush_bear", "book"]
SPOTS = [(-0.25, 0.05), (0.0, -0.05), (0.10, 0.40), (-0.30, -0.40)]


def motion(m, d, name):
    b = m.body(name).id
    p0, q0 = d.xpos[b].copy(), d.xquat[b].copy()
    for _ in range(500):
        mujoco.mj_step(m, d)
    p1, q1 = d.xpos[b].copy(), d.xquat[b].copy()
    for _ in range(500):
        mujoco.mj_step(m, d)
    p2 = d.xpos[b].copy()
    tilt = math.degrees(math.acos(min(1.0, d.xmat[b][8])))
    return np.linalg.norm(p1 - p0), np.linalg.norm(p2 - p1), tilt


def alone(kind):
    out = []
    for k, (x, y) in enumerate(SPOTS):
        yaw = k * math.pi / 3
        m = compose.load([("objects/" + kind, kind + "_1", (x, y, L.TABLE_Z), L.yaw_quat(yaw))])
        d = mujoco.MjData(m)
        d.qpos[:7] = L.Q0
        d.ctrl[:7] = L.Q0
        mujoco.mj_forward(m, d)
        out.append(motion(m, d, kind + "_1"))
    return out, m


def in_layout(kind, task=2, spot=(0.25, 0.40)):
    m0, d0 = L.build(task)
    objs = L.fixtures_and_support()
    a, b = L.TASKS[task]
    objs += [("objects/akita_black_bowl", "akita_black_bowl_1", L.table_xyz(a), L.YAW90),
             ("objects/akita_black_bowl", "akita_black_bowl_2", L.table_xyz(b), L.YAW90),
             ("objects/" + kind, kind + "_1", (spot[0], spot[1], L.TABLE_Z), L.YAW90)]
    m = compose.load(objs)
    d = mujoco.MjData(m)
    d.qpos[:7] = L.Q0
    d.ctrl[:7] = L.Q0
    mujoco.mj_forward(m, d)
    return motion(m, d, kind + "_1")


def main():
    worst = 0.0
    for kind in KINDS:
        res, m = alone(kind)
        b = m.body(kind + "_1").id
        mass = m.body_subtreemass[b]
        lay = in_layout(kind)
        worst = max([worst, lay[1]] + [r[1] for r in res])
        print(f"{kind:13s} mass {mass:.3f} kg  geoms {int(m.body_geomnum[b])}  alone: settle (mm) "
              + " ".join(f"{r[0] * 1000:.2f}" for r in res) + " | next 1 s (mm) "
              + " ".join(f"{r[1] * 1000:.3f}" for r in res) + " | tilt (deg) " + " ".join(f"{r[2]:.1f}" for r in res)
              + f" || in task-2 layout: settle {lay[0] * 1000:.2f} mm, next 1 s {lay[1] * 1000:.3f} mm, tilt {lay[2]:.1f}")
    print(f"worst motion in the second after a 1 s settle: {worst * 1000:.3f} mm")


if __name__ == "__main__":
    main()
