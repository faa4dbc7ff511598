//! Damped-least-squares end-effector controller (pure math over Jacobians).
//!
//! Each physics substep the controller turns the task-space error between the commanded
//! tool pose and the current one into a joint-position target for the arm's position
//! actuators: `q_des = q + Jᵀ(JJᵀ + λ²I)⁻¹ · [k_pos·e_pos; k_rot·e_rot]`, clipped per joint.

use nalgebra::{Matrix3, Matrix6, SMatrix, SVector, UnitQuaternion, Vector3, Vector6};

/// Most arm joints the controller handles (the Panda's 7; a 6-joint arm leaves one column zero).
pub const MAX_ARM_DOF: usize = 7;

/// Tunables of the DLS controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerGains {
    /// Damping λ of the least-squares solve.
    pub damping: f64,
    /// Fraction of the position error corrected per substep.
    pub pos_gain: f64,
    /// Fraction of the orientation error corrected per substep.
    pub rot_gain: f64,
    /// Largest joint-target offset per substep, in radians.
    pub max_dq_rad: f64,
}

impl Default for ControllerGains {
    fn default() -> Self {
        Self {
            damping: 0.05,
            pos_gain: 1.0,
            rot_gain: 1.0,
            max_dq_rad: 0.2,
        }
    }
}

/// Orientation error as a rotation vector: the world-frame rotation taking `current` to `target`.
pub fn rotation_error(target: &UnitQuaternion<f64>, current: &UnitQuaternion<f64>) -> Vector3<f64> {
    let delta = target * current.inverse();
    delta.scaled_axis()
}

/// One DLS step: joint offsets that reduce the task error.
///
/// `jac_pos` and `jac_rot` are the 3×7 arm columns of the tool site's Jacobian.
pub fn dls_step(
    jac_pos: &SMatrix<f64, 3, MAX_ARM_DOF>,
    jac_rot: &SMatrix<f64, 3, MAX_ARM_DOF>,
    pos_err_m: &Vector3<f64>,
    rot_err_rad: &Vector3<f64>,
    gains: &ControllerGains,
) -> SVector<f64, MAX_ARM_DOF> {
    let mut jac = SMatrix::<f64, 6, MAX_ARM_DOF>::zeros();
    jac.fixed_view_mut::<3, MAX_ARM_DOF>(0, 0)
        .copy_from(jac_pos);
    jac.fixed_view_mut::<3, MAX_ARM_DOF>(3, 0)
        .copy_from(jac_rot);
    let err = Vector6::new(
        gains.pos_gain * pos_err_m.x,
        gains.pos_gain * pos_err_m.y,
        gains.pos_gain * pos_err_m.z,
        gains.rot_gain * rot_err_rad.x,
        gains.rot_gain * rot_err_rad.y,
        gains.rot_gain * rot_err_rad.z,
    );
    let jjt: Matrix6<f64> = jac * jac.transpose() + Matrix6::identity() * gains.damping.powi(2);
    let solved = jjt
        .cholesky()
        .map(|c| c.solve(&err))
        .unwrap_or_else(Vector6::zeros);
    let mut dq = jac.transpose() * solved;
    let largest = dq.amax();
    if largest > gains.max_dq_rad {
        dq *= gains.max_dq_rad / largest;
    }
    dq
}

/// Converts a row-major 3×3 MuJoCo rotation matrix to a unit quaternion (direct, not
/// iterative: the matrix is already orthonormal).
pub fn quat_from_mat(mat: &[f64; 9]) -> UnitQuaternion<f64> {
    let m = Matrix3::new(
        mat[0], mat[1], mat[2], mat[3], mat[4], mat[5], mat[6], mat[7], mat[8],
    );
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
}

/// Quaternion to axis-angle (rotation vector), as robosuite's `quat2axisangle`.
pub fn axis_angle(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_error_is_zero_for_equal_orientations() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        assert!(rotation_error(&q, &q).norm() < 1e-12);
    }

    #[test]
    fn rotation_error_recovers_a_known_rotation() {
        let current = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let delta = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.4));
        let target = delta * current;
        let err = rotation_error(&target, &current);
        assert!((err - Vector3::new(0.0, 0.0, 0.4)).norm() < 1e-9);
    }

    #[test]
    fn dls_step_moves_along_an_identity_jacobian() {
        let mut jp = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        jp[(0, 0)] = 1.0;
        jp[(1, 1)] = 1.0;
        jp[(2, 2)] = 1.0;
        let jr = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        let gains = ControllerGains {
            damping: 1e-6,
            ..ControllerGains::default()
        };
        let dq = dls_step(
            &jp,
            &jr,
            &Vector3::new(0.01, -0.02, 0.0),
            &Vector3::zeros(),
            &gains,
        );
        assert!((dq[0] - 0.01).abs() < 1e-6);
        assert!((dq[1] + 0.02).abs() < 1e-6);
        assert!(dq[3].abs() < 1e-12);
    }

    #[test]
    fn quat_from_mat_matches_the_rotation() {
        let q = UnitQuaternion::from_euler_angles(0.4, -1.1, 2.5);
        let r = q.to_rotation_matrix();
        let m = r.matrix();
        let flat = [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        ];
        assert!(quat_from_mat(&flat).angle_to(&q) < 1e-12);
    }

    #[test]
    fn dls_step_is_clipped() {
        let mut jp = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        jp[(0, 0)] = 1.0;
        let jr = SMatrix::<f64, 3, MAX_ARM_DOF>::zeros();
        let gains = ControllerGains::default();
        let dq = dls_step(
            &jp,
            &jr,
            &Vector3::new(5.0, 0.0, 0.0),
            &Vector3::zeros(),
            &gains,
        );
        assert!((dq.amax() - gains.max_dq_rad).abs() < 1e-12);
    }
}
