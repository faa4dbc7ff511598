"""Stage-1 validation: arm holds still at the initial joints, and a scripted rim grasp of the black bowl
(DLS IK at 20 Hz, 25 substeps of 2 ms) lifts, carries and places it on the plate by friction alone.

Run: /work/venvs/mj/bin/python assets/tools/grasp_check.py [--trials 10] [--seed 0]
"""
import argparse
import math
import time

import mujoco
import numpy as np

import compose

Q0 = np.array([0, -0.161, 0, -2.445, 0, 2.227, math.pi / 4])
TABLE_Z = 0.90
SUBSTEPS = 25

# ---- grasp recipe (mirrored in assets/README.md) ----
R_TOP = 0.0515          # wall centre-line radius at the rim (z = 0.050 above the bowl bottom)
TILT = math.radians(12)
GRASP_DZ = 0.035        # TCP height above the bowl bottom at the grasp
R_GRASP = R_TOP - (0.050 - GRASP_DZ) * math.tan(TILT)   # wall centre-line radius at that height
PRE_DZ = 0.12           # pre-grasp TCP height above the bowl bottom
LIFT = 0.15
PLACE_DZ = 0.008 + 0.012  # extra height above plate top for release
# hand orientation: z down, hand x = world x, hand y = world -y  (fingers close along world y)
R_DOWN = np.diag([1.0, -1.0, -1.0])


def ik(m, d_scratch, qpos_full, p_des, R_des, site, iters=8, lam=0.05):
    """DLS IK for the 7 arm joints (the first 7 qpos entries), starting from the current state."""
    d = d_scratch
    d.qpos[:] = qpos_full
    q_init = qpos_full[:7]
    jp = np.zeros((3, m.nv))
    jr = np.zeros((3, m.nv))
    q = q_init.copy()
    for _ in range(iters):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        p = d.site_xpos[site]
        R = d.site_xmat[site].reshape(3, 3)
        ep = p_des - p
        er = 0.5 * sum(np.cross(R[:, i], R_des[:, i]) for i in range(3))
        e = np.concatenate([ep, er])
        if np.linalg.norm(e) < 1e-5:
            break
        mujoco.mj_jacSite(m, d, jp, jr, site)
        J = np.vstack([jp, jr])[:, :7]
        dq = J.T @ np.linalg.solve(J @ J.T + lam ** 2 * np.eye(6), e)
        q = q + dq
        q = np.clip(q, m.jnt_range[:7, 0], m.jnt_range[:7, 1])
    return q


def hand_rot(u):
    """Hand orientation pointing down with the finger axis (hand y) along the horizontal unit vector u."""
    y = np.array([u[0], u[1], 0.0]) / math.hypot(u[0], u[1])
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([np.cross(y, z), y, z])


class Sim:
    def __init__(self, bowl_xy=None, plate_xy=None, model=None, data=None):
        if model is None:
            model = compose.load([
                ("objects/akita_black_bowl", "akita_black_bowl_1", (bowl_xy[0], bowl_xy[1], TABLE_Z), (1, 0, 0, 0)),
                ("objects/plate", "plate_1", (plate_xy[0], plate_xy[1], TABLE_Z), (1, 0, 0, 0)),
            ])
        self.m = m = model
        self.R_des = R_DOWN
        self.d = data if data is not None else mujoco.MjData(m)
        self.ds = mujoco.MjData(m)
        self.site = m.site("panda_grip_site").id
        self.bowl = m.body("akita_black_bowl_1").id
        self.plate = m.body("plate_1").id
        self.hand = m.body("panda_hand").id
        self.j1 = m.joint("panda_finger_joint1").qposadr[0]
        self.j2 = m.joint("panda_finger_joint2").qposadr[0]
        if data is None:
            self.d.qpos[:7] = Q0
            self.d.qpos[self.j1] = self.d.qpos[self.j2] = 0.04
            self.d.ctrl[:7] = Q0
            self.d.ctrl[7] = 0.04
        mujoco.mj_forward(m, self.d)
        self.q_cmd = Q0.copy()
        self.log = []
        self.steps = 0
        self.p_last = self.tcp()

    def tcp(self):
        return self.d.site_xpos[self.site].copy()

    def step(self, p_des, grip):
        self.q_cmd = ik(self.m, self.ds, self.d.qpos.copy(), p_des, self.R_des, self.site)
        self.d.ctrl[:7] = self.q_cmd
        self.d.ctrl[7] = grip
        for _ in range(SUBSTEPS):
            mujoco.mj_step(self.m, self.d)
        self.steps += 1
        self.log.append((self.steps, np.linalg.norm(self.tcp() - p_des),
                         self.d.qpos[self.j1] + self.d.qpos[self.j2], self.d.xpos[self.bowl].copy(),
                         self.tcp()))

    def move(self, p_to, secs, grip):
        p_from = self.p_last
        n = max(1, round(secs * 20))
        for k in range(1, n + 1):
            s = k / n
            s = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5  # min-jerk
            self.step(p_from + s * (p_to - p_from), grip)
        self.p_last = p_to.copy()

    def hold(self, secs, grip):
        for _ in range(max(1, round(secs * 20))):
            self.step(self.p_last, grip)


def hold_still():
    s = Sim((-0.075, 0.0), (0.06, 0.2))
    p0 = s.tcp()
    q_start = s.d.qpos[:7].copy()
    for _ in range(2 * 500):
        mujoco.mj_step(s.m, s.d)
    return np.abs(s.d.qpos[:7] - q_start).max(), np.linalg.norm(s.tcp() - p0)


def trial(rng, bowl_xy, plate_xy, verbose=False):
    s = Sim(bowl_xy, plate_xy)
    s.hold(0.5, 0.04)  # settle (like the 10 warm-up steps)
    c = s.d.xpos[s.bowl].copy()
    off = rng.uniform(-0.005, 0.005, size=2)
    g = np.array([c[0] + off[0], c[1] - R_GRASP + off[1], c[2] + GRASP_DZ])
    pre = g + np.array([0, 0, PRE_DZ - GRASP_DZ])
    s.move(pre, 2.0, 0.04)
    s.move(g, 1.0, 0.04)
    i_close = len(s.log)
    s.hold(0.6, 0.0)
    bowl_at_grip = s.d.xpos[s.bowl].copy()
    rel0 = s.d.xpos[s.bowl] - s.tcp()
    up = g + np.array([0, 0, LIFT])
    s.move(up, 1.2, 0.0)
    s.hold(0.2, 0.0)
    rel0 = s.d.xpos[s.bowl] - s.tcp()
    i_carry = len(s.log)
    # carry so that the bowl centre ends above the plate centre (uses the grasp offset as measured)
    pc = s.d.xpos[s.plate].copy()
    above = np.array([pc[0] - rel0[0], pc[1] - rel0[1], up[2]])
    s.move(above, 1.5, 0.0)
    rel1 = s.d.xpos[s.bowl] - s.tcp()
    slip = np.linalg.norm(rel1 - rel0)
    lifted = s.d.xpos[s.bowl][2] - bowl_at_grip[2]
    i_end_carry = len(s.log)
    place = np.array([above[0], above[1], pc[2] + 0.008 + GRASP_DZ + 0.012])
    s.move(place, 1.0, 0.0)
    s.hold(0.5, 0.04)
    s.move(place + np.array([0, 0, 0.10]), 0.8, 0.04)
    s.hold(0.5, 0.04)
    b = s.d.xpos[s.bowl]
    p = s.d.xpos[s.plate]
    dxy = np.linalg.norm(b[:2] - p[:2])
    touching = any({s.m.geom_bodyid[c.geom1], s.m.geom_bodyid[c.geom2]} == {s.bowl, s.plate} for c in s.d.contact[:s.d.ncon])
    gaps = [e[2] for e in s.log[i_close + 10:i_end_carry]]
    track = max(e[1] for e in s.log[i_carry:i_end_carry])
    ok = dxy < 0.03 and touching and b[2] > p[2] and min(gaps) > 0 and lifted > 0.12
    return dict(ok=ok, off_mm=(off * 1000).round(1).tolist(), lifted=round(lifted, 4), slip_mm=round(slip * 1000, 2),
                min_gap_mm=round(min(gaps) * 1000, 2), dxy_mm=round(dxy * 1000, 1), touching=touching,
                carry_track_mm=round(track * 1000, 2), steps=s.steps)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    dq, dp = hold_still()
    print(f"hold still 2 s at Q0: max |dq| = {dq:.2e} rad, TCP drift = {dp * 1000:.3f} mm")
    rng = np.random.default_rng(a.seed)
    n_ok = 0
    t0 = time.time()
    for i in range(a.trials):
        bowl_xy = (-0.075 + rng.uniform(-0.02, 0.02), rng.uniform(-0.05, 0.05))
        r = trial(rng, bowl_xy, (0.06, 0.2))
        n_ok += r["ok"]
        print(i, r)
    print(f"{n_ok}/{a.trials} grasps held and placed ({time.time() - t0:.1f} s)")


if __name__ == "__main__":
    main()
