"""Stage-2 validation: the 10 LIBERO-Spatial layouts (objects at region centres, SPEC 2) load and settle,
drawers slide and stay put, a bowl rests inside the open top drawer.

Run: /work/venvs/mj/bin/python assets/tools/layouts_check.py
"""
import math

import mujoco
import numpy as np

import compose

TABLE_Z = 0.90
Q0 = np.array([0, -0.161, 0, -2.445, 0, 2.227, math.pi / 4])
YAW90 = (math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4))


def yaw_quat(a):
    return (math.cos(a / 2), 0, 0, math.sin(a / 2))


def centre(r):
    return ((r[0] + r[2]) / 2, (r[1] + r[3]) / 2)


REG = {
    "plate": (0.05, 0.19, 0.07, 0.21), "next_to_plate": (0.0, 0.3, 0.02, 0.32), "box": (0.06, 0.02, 0.08, 0.04),
    "next_to_box": (0.12, -0.08, 0.14, -0.06), "between_plate_ramekin": (-0.06, 0.19, -0.04, 0.21),
    "ramekin": (-0.21, 0.19, -0.19, 0.21), "next_to_ramekin": (-0.19, 0.31, -0.17, 0.33),
    "table_center": (-0.1, -0.01, -0.05, 0.01), "table_front": (0.19, -0.01, 0.21, 0.01),
    "cabinet": (0.02, -0.28, 0.04, -0.26), "stove": (-0.42, -0.15, -0.4, -0.13),
}
CAB_YAW = 0.5 * (2.661 + 2.724)
# (bowl_1 at, bowl_2 at) per task; a region name on the table or "site:<site name>"
TASKS = [
    ("between_plate_ramekin", "next_to_ramekin"),
    ("next_to_ramekin", "next_to_box"),
    ("table_center", "next_to_plate"),
    ("site:cookies_1_top_side", "site:wooden_cabinet_1_top_side"),
    ("site:wooden_cabinet_1_top_region", "site:wooden_cabinet_1_top_side"),
    ("site:glazed_rim_porcelain_ramekin_1_top_side", "site:cookies_1_top_side"),
    ("next_to_box", "site:flat_stove_1_cook_region"),
    ("site:flat_stove_1_cook_region", "site:wooden_cabinet_1_top_side"),
    ("next_to_plate", "next_to_ramekin"),
    ("site:wooden_cabinet_1_top_side", "site:flat_stove_1_cook_region"),
]
MOVABLE = ["akita_black_bowl_1", "akita_black_bowl_2", "plate_1", "glazed_rim_porcelain_ramekin_1", "cookies_1"]


def table_xyz(reg):
    x, y = centre(REG[reg])
    return (x, y, TABLE_Z)


def fixtures_and_support():
    return [
        ("fixtures/wooden_cabinet", "wooden_cabinet_1", table_xyz("cabinet"), yaw_quat(CAB_YAW)),
        ("fixtures/flat_stove", "flat_stove_1", table_xyz("stove"), (1, 0, 0, 0)),
        ("objects/plate", "plate_1", table_xyz("plate"), YAW90),
        ("objects/glazed_rim_porcelain_ramekin", "glazed_rim_porcelain_ramekin_1", table_xyz("ramekin"), YAW90),
        ("objects/cookies", "cookies_1", table_xyz("box"), YAW90),
    ]


def site_positions(top_drawer_open):
    """Site positions in the world, from a model without the bowls (the placer does the same)."""
    m = compose.load(fixtures_and_support())
    d = mujoco.MjData(m)
    if top_drawer_open:
        d.qpos[m.joint("wooden_cabinet_1_top_drawer_slide").qposadr[0]] = -0.15
    mujoco.mj_forward(m, d)
    return {m.site(i).name: d.site_xpos[i].copy() for i in range(m.nsite)}


def build(task):
    a, b = TASKS[task]
    opened = task == 4
    sites = site_positions(opened)
    objs = fixtures_and_support()
    for name, at in (("akita_black_bowl_1", a), ("akita_black_bowl_2", b)):
        pos = tuple(sites[at[5:]]) if at.startswith("site:") else table_xyz(at)
        objs.append(("objects/akita_black_bowl", name, pos, YAW90))
    m = compose.load(objs)
    d = mujoco.MjData(m)
    d.qpos[:7] = Q0
    d.ctrl[:7] = Q0
    fj = [m.joint("panda_finger_joint1").qposadr[0], m.joint("panda_finger_joint2").qposadr[0]]
    d.qpos[fj] = 0.04
    d.ctrl[7] = 0.04
    if opened:
        d.qpos[m.joint("wooden_cabinet_1_top_drawer_slide").qposadr[0]] = -0.15
    mujoco.mj_forward(m, d)
    return m, d


def settle(task):
    m, d = build(task)
    ids = [m.body(n).id for n in MOVABLE]
    p0 = d.xpos[ids].copy()
    for _ in range(500):
        mujoco.mj_step(m, d)
    p1 = d.xpos[ids].copy()
    for _ in range(500):
        mujoco.mj_step(m, d)
    p2 = d.xpos[ids].copy()
    drop = np.linalg.norm(p1 - p0, axis=1)
    after = np.linalg.norm(p2 - p1, axis=1)
    tilt = [math.degrees(math.acos(min(1.0, d.xmat[i][8]))) for i in ids]
    slides = [d.qpos[m.joint(f"wooden_cabinet_1_{lv}_drawer_slide").qposadr[0]] for lv in ("top", "middle", "bottom")]
    return m, drop, after, tilt, slides


def drawer_check():
    """Open each drawer with a force, release, check it stays put; then a bowl resting in the open top drawer."""
    m = compose.load(fixtures_and_support())
    d = mujoco.MjData(m)
    d.qpos[:7] = Q0
    d.ctrl[:7] = Q0
    mujoco.mj_forward(m, d)
    out = {}
    for lv in ("top", "middle", "bottom"):
        j = m.joint(f"wooden_cabinet_1_{lv}_drawer_slide")
        dof = j.dofadr[0]
        qa = j.qposadr[0]
        for _ in range(400):  # pull with 10 N for 0.8 s
            d.qfrc_applied[dof] = -10.0
            mujoco.mj_step(m, d)
        d.qfrc_applied[dof] = 0
        q_rel = d.qpos[qa]
        for _ in range(500):
            mujoco.mj_step(m, d)
        out[lv] = (round(float(q_rel), 4), round(float(d.qpos[qa]), 4))
        for _ in range(400):  # push it closed again
            d.qfrc_applied[dof] = 10.0
            mujoco.mj_step(m, d)
        d.qfrc_applied[dof] = 0
        for _ in range(200):
            mujoco.mj_step(m, d)
        out[lv] += (round(float(d.qpos[qa]), 4),)
    return out


def main():
    print("drawers (q after 0.8 s of 10 N pull, q 1 s after release, q after pushing closed):", drawer_check())
    worst = 0.0
    for t in range(10):
        m, drop, after, tilt, slides = settle(t)
        worst = max(worst, after.max())
        print(f"task {t}: settle displacement over 1 s (mm) " + " ".join(f"{x * 1000:.2f}" for x in drop)
              + " | next 1 s (mm) " + " ".join(f"{x * 1000:.3f}" for x in after)
              + " | tilt (deg) " + " ".join(f"{x:.1f}" for x in tilt)
              + f" | drawers {np.round(slides, 4).tolist()}")
    print("order:", MOVABLE)
    print(f"worst motion in the second after a 1 s settle: {worst * 1000:.3f} mm")


if __name__ == "__main__":
    main()
