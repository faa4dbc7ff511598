"""Run the rim-grasp recipe (grasp_check.py) on bowl_1 of each of the 10 layouts (region centres), to check
that every pick-up location is physically graspable and the bowl ends On the plate.

Run: /work/venvs/mj/bin/python assets/tools/expert_check.py [--offsets 3]
"""
import argparse
import math

import numpy as np

import mujoco

import grasp_check as G
import layouts_check as L


CARRY_Z = 0.935 + 0.15   # carry height of the TCP: 0.15 above a table grasp ...
CLEAR_DZ = 0.08          # ... or 8 cm above the grasp height for raised bowls (cabinet top, drawer, stove)


def grasp_axis(m, d, task):
    """Finger axis (hand y, horizontal) and per-finger opening for the pick-up of bowl_1 in this task."""
    if task == 4:  # inside the open top drawer: close across the drawer's width, open only 20 mm per finger
        R = d.xmat[m.body("wooden_cabinet_1_top_drawer").id].reshape(3, 3)
        u = R[:, 1]
        if u[1] > 0:
            u = -u
        return u, 0.02
    return None, 0.04


def clear_axis(s, c, opening):
    """First finger axis among +-y, +-x whose grasp pose (arm by IK, fingers open) touches nothing but the bowl."""
    m, ds = s.m, s.ds
    robot = {i for i in range(m.nbody) if m.body(i).name.startswith("panda")}
    for u in ((0.0, -1.0), (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)):
        u = np.array(u)
        R = G.hand_rot(u)
        g = np.array([c[0] + G.R_GRASP * u[0], c[1] + G.R_GRASP * u[1], c[2] + G.GRASP_DZ])
        q = s.d.qpos.copy()
        for _ in range(10):
            q[:7] = G.ik(m, ds, q, g, R, s.site, iters=10)
        q[s.j1] = q[s.j2] = opening
        ds.qpos[:] = q
        mujoco.mj_forward(m, ds)
        if np.linalg.norm(ds.site_xpos[s.site] - g) > 0.005:
            continue
        hit = [c_ for c_ in ds.contact[:ds.ncon]
               if (m.geom_bodyid[c_.geom1] in robot) != (m.geom_bodyid[c_.geom2] in robot)
               and s.bowl not in (m.geom_bodyid[c_.geom1], m.geom_bodyid[c_.geom2]) and c_.dist < 0.003]
        if not hit:
            return u
    return np.array([0.0, -1.0])


def run(task, off):
    m, d = L.build(task)
    s = G.Sim(model=m, data=d)
    s.hold(0.5, 0.04)
    u, opening = grasp_axis(m, s.d, task)
    c = s.d.xpos[s.bowl].copy()
    if u is None:
        u = clear_axis(s, c, opening)
    u = np.array(u[:2]) / np.linalg.norm(u[:2])
    s.R_des = G.hand_rot(u)
    g = np.array([c[0] + G.R_GRASP * u[0] + off[0], c[1] + G.R_GRASP * u[1] + off[1], c[2] + G.GRASP_DZ])
    pre = g + np.array([0, 0, G.PRE_DZ - G.GRASP_DZ])
    s.move(pre, 2.0, opening)
    s.move(g, 1.0, opening)
    s.hold(0.6, 0.0)
    z_grip = s.d.xpos[s.bowl][2]
    up = np.array([g[0], g[1], max(CARRY_Z, g[2] + CLEAR_DZ)])
    s.move(up, 1.2, 0.0)
    s.hold(0.2, 0.0)
    lifted = s.d.xpos[s.bowl][2] - z_grip
    rel = s.d.xpos[s.bowl] - s.tcp()
    pc = s.d.xpos[s.plate].copy()
    above = np.array([pc[0] - rel[0], pc[1] - rel[1], up[2]])
    s.move(above, 1.5, 0.0)
    gap = s.d.qpos[s.j1] + s.d.qpos[s.j2]
    place = np.array([above[0], above[1], pc[2] + 0.008 + G.GRASP_DZ + 0.012])
    s.move(place, 1.0, 0.0)
    s.hold(0.5, 0.04)
    s.move(place + np.array([0, 0, 0.10]), 0.8, 0.04)
    s.hold(0.5, 0.04)
    b, p = s.d.xpos[s.bowl], s.d.xpos[s.plate]
    dxy = np.linalg.norm(b[:2] - p[:2])
    touching = any({m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]} == {s.bowl, s.plate} for c in s.d.contact[:s.d.ncon])
    ok = dxy < 0.03 and touching and b[2] > p[2]
    track = max(e[1] for e in s.log)
    return ok, dict(u=np.round(u, 2).tolist(), lifted=round(float(lifted), 3), gap_mm=round(float(gap) * 1000, 1), dxy_mm=round(float(dxy) * 1000, 1),
                    max_track_mm=round(float(track) * 1000, 1), steps=s.steps)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--offsets", type=int, default=3)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    total = 0
    for t in range(10):
        n = 0
        for k in range(a.offsets):
            off = rng.uniform(-0.005, 0.005, 2) if k else np.zeros(2)
            ok, info = run(t, off)
            n += ok
            print(f"task {t} offset {np.round(off * 1000, 1).tolist()} mm: {'ok' if ok else 'FAIL'} {info}")
        total += n
        print(f"task {t}: {n}/{a.offsets}")
    print(f"total {total}/{10 * a.offsets}")


if __name__ == "__main__":
    main()
