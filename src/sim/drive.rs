//! The OSC drive of a torque-driven arm ([`super::ArmControl::Osc`]): each substep reads the
//! arm's state from MuJoCo (robosuite's `Controller.update`), computes OSC_POSE torques and
//! the gripper command, and steps.

use nalgebra::{Matrix3, SMatrix, Vector3};

use super::osc::{self, ArmState, Joints, OSC_DOF};
use super::{Action, SUBSTEPS, Sim, SimError};

impl Sim {
    /// The arm's state as the OSC reads it (after a forward pass).
    pub(super) fn osc_state(&self) -> ArmState {
        let arm = &self.arm;
        let nv = self.model().ffi().nv as usize;
        let (jp, jr) = self.data.jac_site(true, true, arm.grip_site);
        let qvel = self.data.qvel();
        let mut ee_vel = Vector3::zeros();
        let mut ee_angvel = Vector3::zeros();
        for r in 0..3 {
            for (c, v) in qvel.iter().enumerate() {
                ee_vel[r] += jp[r * nv + c] * v;
                ee_angvel[r] += jr[r * nv + c] * v;
            }
        }
        let mut full = vec![0.0; nv * nv];
        // The buffer is nv × nv, as full_m requires; it cannot fail on that size.
        let _ = self.data.full_m(&mut full);
        let dofs = &arm.dof_adr[..OSC_DOF.min(arm.dof)];
        let mut jac_pos = SMatrix::<f64, 3, OSC_DOF>::zeros();
        let mut jac_ori = SMatrix::<f64, 3, OSC_DOF>::zeros();
        let mut mass = SMatrix::<f64, OSC_DOF, OSC_DOF>::zeros();
        for (c, &dc) in dofs.iter().enumerate() {
            for r in 0..3 {
                jac_pos[(r, c)] = jp[r * nv + dc];
                jac_ori[(r, c)] = jr[r * nv + dc];
            }
            for (r, &dr) in dofs.iter().enumerate() {
                mass[(r, c)] = full[dr * nv + dc];
            }
        }
        let qpos = self.data.qpos();
        let bias = self.data.qfrc_bias();
        let m = self.data.site_xmat()[arm.grip_site];
        ArmState {
            ee_pos_m: self.tool_pos_m(),
            ee_ori: Matrix3::from_row_slice(&m),
            ee_vel_m_s: ee_vel,
            ee_angvel_rad_s: ee_angvel,
            q: Joints::from_fn(|i, _| qpos[arm.qpos_adr[i]]),
            qd: Joints::from_fn(|i, _| qvel[arm.dof_adr[i]]),
            jac_pos,
            jac_ori,
            mass,
            bias: Joints::from_fn(|i, _| bias[arm.dof_adr[i]]),
        }
    }

    /// One 20 Hz step under OSC_POSE: the goal is set from the first substep's state; each of
    /// the 25 substeps runs the controller and the gripper between `mj_step1` and `mj_step2`.
    pub(super) fn step_osc(&mut self, action: &Action) -> Result<(), SimError> {
        let Some(mut drive) = self.osc.take() else {
            return Ok(());
        };
        let delta = [
            action[0], action[1], action[2], action[3], action[4], action[5],
        ];
        let result = (|| {
            for sub in 0..SUBSTEPS {
                // mj_step1 computes what the controller reads (kinematics, Jacobians, the
                // inertia matrix, bias forces) at the current state; mj_step2 then applies
                // the new controls and integrates. Together they are robosuite's
                // `forward(); control(); mj_step()`, without computing the forward pass twice.
                let t = std::time::Instant::now();
                self.data.step1();
                self.step_secs += t.elapsed().as_secs_f64();
                let state = self.osc_state();
                if sub == 0 {
                    drive.osc.set_goal(&delta, &state);
                }
                let torques = drive.osc.torques(&state);
                let grip = osc::gripper_step(&mut drive.gripper, action[6]);
                self.apply_osc_ctrl(&torques, grip);
                let t = std::time::Instant::now();
                self.data.step2();
                self.step_secs += t.elapsed().as_secs_f64();
                self.check_stable()?;
            }
            Ok(())
        })();
        self.osc = Some(drive);
        result
    }

    fn apply_osc_ctrl(&mut self, torques: &Joints, grip: [f64; 2]) {
        let arm = self.arm.clone();
        let range: Vec<[f64; 2]> = self.model().actuator_ctrlrange().to_vec();
        let ctrl = self.data.ctrl_mut();
        for i in 0..OSC_DOF.min(arm.dof) {
            let [lo, hi] = range[arm.actuator[i]];
            ctrl[arm.actuator[i]] = torques[i].clamp(lo, hi);
        }
        let second = arm.second_gripper_actuator.unwrap_or(arm.gripper_actuator);
        for (act, g) in [arm.gripper_actuator, second].into_iter().zip(grip) {
            let [lo, hi] = range[act];
            ctrl[act] = 0.5 * (hi + lo) + 0.5 * (hi - lo) * g;
        }
    }

    /// An independent copy of this simulation: model shared, data and controller copied.
    pub fn clone_state(&self) -> Sim {
        Sim {
            data: self.data.clone(),
            arm: self.arm.clone(),
            gains: self.gains,
            target_pos_m: self.target_pos_m,
            target_quat: self.target_quat,
            gripper_ctrl_m: self.gripper_ctrl_m,
            bad_qacc_count: self.bad_qacc_count,
            step_secs: 0.0,
            osc: self.osc.clone(),
        }
    }

    /// Loads a full state `[time, qpos (nq), qvel (nv)]` and runs a forward pass.
    pub fn set_full_state(&mut self, state: &[f64]) -> Result<(), SimError> {
        let nq = self.model().ffi().nq as usize;
        let nv = self.model().ffi().nv as usize;
        if state.len() != 1 + nq + nv {
            return Err(SimError::StateLength {
                expected: 1 + nq + nv,
                got: state.len(),
            });
        }
        self.data.set_time(state[0]);
        self.data.qpos_mut().copy_from_slice(&state[1..1 + nq]);
        self.data.qvel_mut().copy_from_slice(&state[1 + nq..]);
        self.data.forward();
        Ok(())
    }

    /// The full state `[time, qpos, qvel]`.
    pub fn full_state(&self) -> Vec<f64> {
        let mut s = vec![self.time_secs()];
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s
    }

    /// Sets an OSC arm's controller state: its goal pose, posture target and gripper command.
    /// `None` for the goal puts it at the current pose. No-op on other arms.
    pub fn set_osc(
        &mut self,
        goal: Option<(Vector3<f64>, Matrix3<f64>)>,
        initial_joint: Option<&[f64]>,
        gripper: [f64; 2],
    ) {
        let state = self.osc_state();
        if let Some(drive) = self.osc.as_mut() {
            let (pos, ori) = goal.unwrap_or((state.ee_pos_m, state.ee_ori));
            drive.osc.goal_pos_m = pos;
            drive.osc.goal_ori = ori;
            if let Some(q) = initial_joint {
                drive.osc.initial_joint =
                    Joints::from_iterator(q.iter().copied().chain(std::iter::repeat(0.0)));
            }
            drive.gripper = gripper;
        }
    }

    /// An OSC arm's goal orientation (`None` for other arms).
    pub fn osc_goal(&self) -> Option<(Vector3<f64>, Matrix3<f64>)> {
        self.osc
            .as_ref()
            .map(|d| (d.osc.goal_pos_m, d.osc.goal_ori))
    }
}
