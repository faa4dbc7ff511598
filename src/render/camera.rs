//! Pinhole model of a MuJoCo camera, to project world points into upright frames.

use nalgebra::{Matrix3, Vector3};

/// A camera's pose and vertical field of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Camera position in the world frame.
    pub world_from_cam_pos_m: Vector3<f64>,
    /// Camera axes in the world frame (columns x, y, z). MuJoCo cameras look along −z, y up.
    pub world_from_cam_rot: Matrix3<f64>,
    /// Vertical field of view in degrees.
    pub fovy_deg: f64,
}

impl CameraModel {
    /// Builds the model from MuJoCo's `cam_xpos`, row-major `cam_xmat` and `cam_fovy`.
    pub fn from_mujoco(pos: &[f64; 3], xmat: &[f64; 9], fovy_deg: f64) -> Self {
        Self {
            world_from_cam_pos_m: Vector3::new(pos[0], pos[1], pos[2]),
            world_from_cam_rot: Matrix3::new(
                xmat[0], xmat[1], xmat[2], xmat[3], xmat[4], xmat[5], xmat[6], xmat[7], xmat[8],
            ),
            fovy_deg,
        }
    }

    /// Projects a world point to (column, row) in a square upright frame of `size_px`.
    /// `None` when the point is behind the camera.
    pub fn project(&self, world_m: &Vector3<f64>, size_px: u32) -> Option<(f64, f64)> {
        let cam = self.world_from_cam_rot.transpose() * (world_m - self.world_from_cam_pos_m);
        let depth = -cam.z;
        if depth <= 1e-9 {
            return None;
        }
        let half = size_px as f64 / 2.0;
        let focal_px = half / (self.fovy_deg.to_radians() / 2.0).tan();
        let u = half + focal_px * cam.x / depth;
        let v = half - focal_px * cam.y / depth;
        Some((u, v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_on_the_axis_lands_in_the_centre() {
        let cam = CameraModel {
            world_from_cam_pos_m: Vector3::new(0.0, 0.0, 1.0),
            world_from_cam_rot: Matrix3::identity(),
            fovy_deg: 45.0,
        };
        let (u, v) = cam.project(&Vector3::new(0.0, 0.0, 0.0), 128).unwrap();
        assert!((u - 64.0).abs() < 1e-9 && (v - 64.0).abs() < 1e-9);
        // Up in the camera frame is up in the picture (smaller row).
        let (_, v_up) = cam.project(&Vector3::new(0.0, 0.1, 0.0), 128).unwrap();
        assert!(v_up < 64.0);
        assert!(cam.project(&Vector3::new(0.0, 0.0, 2.0), 128).is_none());
    }
}
