//! robosuite 1.4.0's `OSC_POSE` controller as LIBERO configures it (`osc_pose.json`: kp 150,
//! damping ratio 1, fixed impedance, output ±0.05 m / ±0.5 rad, `control_delta`,
//! `uncouple_pos_ori`, no interpolation), and the Panda gripper's action mapping. Pure
//! functions over the arm's state; [`crate::sim::Sim`] feeds them from MuJoCo.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Arm joints the OSC drives (the Panda).
pub const OSC_DOF: usize = 7;
/// Position stiffness, N/m (and N·m/rad for orientation).
pub const KP: f64 = 150.0;
/// Damping ratio.
pub const DAMPING_RATIO: f64 = 1.0;
/// Nullspace joint stiffness (robosuite's `nullspace_torques`).
pub const JOINT_KP: f64 = 10.0;
/// Per-substep change of the gripper's integrated command (`PandaGripper.speed`).
pub const GRIPPER_SPEED: f64 = 0.01;

/// A 7-vector.
pub type Joints = SVector<f64, OSC_DOF>;

/// What the controller reads each substep (robosuite's `Controller.update`).
#[derive(Debug, Clone)]
pub struct ArmState {
    /// Grip-site position, world, metres.
    pub ee_pos_m: Vector3<f64>,
    /// Grip-site orientation, world.
    pub ee_ori: Matrix3<f64>,
    /// Grip-site linear velocity, world, m/s.
    pub ee_vel_m_s: Vector3<f64>,
    /// Grip-site angular velocity, world, rad/s.
    pub ee_angvel_rad_s: Vector3<f64>,
    /// Arm joint positions, radians.
    pub q: Joints,
    /// Arm joint velocities, rad/s.
    pub qd: Joints,
    /// Position Jacobian of the grip site over the arm joints.
    pub jac_pos: SMatrix<f64, 3, OSC_DOF>,
    /// Rotation Jacobian of the grip site over the arm joints.
    pub jac_ori: SMatrix<f64, 3, OSC_DOF>,
    /// The arm's block of the joint-space inertia matrix.
    pub mass: SMatrix<f64, OSC_DOF, OSC_DOF>,
    /// Bias forces (Coriolis, gravity) on the arm joints.
    pub bias: Joints,
}

/// The controller's state kept outside MuJoCo's.
#[derive(Debug, Clone, PartialEq)]
pub struct Osc {
    /// Position goal, world, metres.
    pub goal_pos_m: Vector3<f64>,
    /// Orientation goal, world.
    pub goal_ori: Matrix3<f64>,
    /// The nullspace posture target: the joints at reset.
    pub initial_joint: Joints,
}

/// `orientation_error(desired, current)`: ½ Σᵢ cᵢ × dᵢ over the matrices' columns.
pub fn orientation_error(desired: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    for i in 0..3 {
        e += current.column(i).cross(&desired.column(i));
    }
    e * 0.5
}

/// numpy's `pinv` of a symmetric 3×3 matrix (singular values below 1e-15 of the largest are
/// dropped).
fn pinv3(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let max = svd.singular_values.max();
    svd.pseudo_inverse(1e-15 * max)
        .unwrap_or_else(|_| Matrix3::zeros())
}

impl Osc {
    /// A controller whose goal is the current pose and whose posture target is `initial_joint`.
    pub fn new(state: &ArmState, initial_joint: Joints) -> Self {
        Self {
            goal_pos_m: state.ee_pos_m,
            goal_ori: state.ee_ori,
            initial_joint,
        }
    }

    /// `set_goal` for a 6-D delta in [-1, 1] (clipped): the position goal moves from the
    /// current pose; the orientation goal is re-set only when a rotation component is
    /// non-zero.
    pub fn set_goal(&mut self, delta: &[f64; 6], state: &ArmState) {
        let c = |v: f64| v.clamp(-1.0, 1.0);
        let dpos = Vector3::new(c(delta[0]), c(delta[1]), c(delta[2])) * 0.05;
        let drot = Vector3::new(c(delta[3]), c(delta[4]), c(delta[5])) * 0.5;
        if drot.iter().any(|v| *v != 0.0) {
            let r = nalgebra::Rotation3::from_scaled_axis(drot);
            self.goal_ori = r.matrix() * state.ee_ori;
        }
        self.goal_pos_m = state.ee_pos_m + dpos;
    }

    /// `run_controller`: the joint torques (before clipping to the actuators' ranges).
    pub fn torques(&self, s: &ArmState) -> Joints {
        let kd = 2.0 * KP.sqrt() * DAMPING_RATIO;
        let force = (self.goal_pos_m - s.ee_pos_m) * KP - s.ee_vel_m_s * kd;
        let torque = orientation_error(&self.goal_ori, &s.ee_ori) * KP - s.ee_angvel_rad_s * kd;
        let m_inv = s.mass.try_inverse().unwrap_or_else(SMatrix::zeros);
        let mut jac = SMatrix::<f64, 6, OSC_DOF>::zeros();
        jac.fixed_rows_mut::<3>(0).copy_from(&s.jac_pos);
        jac.fixed_rows_mut::<3>(3).copy_from(&s.jac_ori);
        let lambda_full = (jac * m_inv * jac.transpose())
            .pseudo_inverse(1e-15)
            .unwrap_or_else(|_| SMatrix::zeros());
        let lambda_pos = pinv3(&(s.jac_pos * m_inv * s.jac_pos.transpose()));
        let lambda_ori = pinv3(&(s.jac_ori * m_inv * s.jac_ori.transpose()));
        let jbar = m_inv * jac.transpose() * lambda_full;
        let nullspace = SMatrix::<f64, OSC_DOF, OSC_DOF>::identity() - jbar * jac;
        let mut wrench = SVector::<f64, 6>::zeros();
        wrench
            .fixed_rows_mut::<3>(0)
            .copy_from(&(lambda_pos * force));
        wrench
            .fixed_rows_mut::<3>(3)
            .copy_from(&(lambda_ori * torque));
        let joint_kv = JOINT_KP.sqrt() * 2.0;
        let pose = s.mass * ((self.initial_joint - s.q) * JOINT_KP - s.qd * joint_kv);
        jac.transpose() * wrench + s.bias + nullspace.transpose() * pose
    }
}

/// `PandaGripper.format_action`: integrates the sign of the gripper input into the command
/// of its two finger actuators, each clipped to [-1, 1].
pub fn gripper_step(current: &mut [f64; 2], input: f64) -> [f64; 2] {
    let s = if input > 0.0 {
        1.0
    } else if input < 0.0 {
        -1.0
    } else {
        0.0
    };
    current[0] = (current[0] - GRIPPER_SPEED * s).clamp(-1.0, 1.0);
    current[1] = (current[1] + GRIPPER_SPEED * s).clamp(-1.0, 1.0);
    *current
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_error_is_the_small_rotation() {
        let cur = Matrix3::identity();
        let des = *nalgebra::Rotation3::from_scaled_axis(Vector3::new(0.0, 0.0, 0.01)).matrix();
        let e = orientation_error(&des, &cur);
        assert!((e.z - 0.01).abs() < 1e-6 && e.x.abs() < 1e-9, "{e}");
    }

    #[test]
    fn gripper_integrates_the_sign_and_saturates() {
        let mut c = [0.0, 0.0];
        for _ in 0..150 {
            gripper_step(&mut c, 0.3);
        }
        assert_eq!(c, [-1.0, 1.0]);
        gripper_step(&mut c, -5.0);
        assert!((c[0] + 0.99).abs() < 1e-12 && (c[1] - 0.99).abs() < 1e-12);
        assert_eq!(gripper_step(&mut c, 0.0), c);
    }

    #[test]
    fn a_rotation_free_delta_keeps_the_orientation_goal() {
        let s = ArmState {
            ee_pos_m: Vector3::new(0.1, 0.0, 1.0),
            ee_ori: *nalgebra::Rotation3::from_scaled_axis(Vector3::new(0.3, 0.0, 0.0)).matrix(),
            ee_vel_m_s: Vector3::zeros(),
            ee_angvel_rad_s: Vector3::zeros(),
            q: Joints::zeros(),
            qd: Joints::zeros(),
            jac_pos: SMatrix::zeros(),
            jac_ori: SMatrix::zeros(),
            mass: SMatrix::identity(),
            bias: Joints::zeros(),
        };
        let mut osc = Osc::new(&s, Joints::zeros());
        osc.goal_ori = Matrix3::identity();
        osc.set_goal(&[1.0, 0.0, -2.0, 0.0, 0.0, 0.0], &s);
        assert_eq!(osc.goal_ori, Matrix3::identity());
        assert!((osc.goal_pos_m - Vector3::new(0.15, 0.0, 0.95)).norm() < 1e-12);
        osc.set_goal(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.2], &s);
        assert!((osc.goal_ori - s.ee_ori).norm() > 0.05);
    }
}
