//! Camera viewpoint shifts (LIBERO-Plus style), pure pose math.
//!
//! Levels 1–5 map linearly onto SPEC §3's ranges: yaw 15°·level (so ±75° at 5, sign drawn from
//! the seed), tilt 3°·level (0–15°), distance ×(1.15 + 0.2125·(level − 1)) (1.15–2.0).

use nalgebra::{Point3, Unit, UnitQuaternion, Vector3};

/// Table-top centre in the world frame (the pivot of all viewpoint shifts).
pub const TABLE_CENTER_M: [f64; 3] = [0.0, 0.0, 0.90];

/// A camera pose in the world frame. MuJoCo cameras look along their local −z, +y up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera position in the world frame, metres.
    pub pos_m: Point3<f64>,
    /// Camera orientation: maps camera-frame vectors to the world frame.
    pub world_from_camera: UnitQuaternion<f64>,
}

impl CameraPose {
    /// A pose at `pos_m` looking at `target_m`, with world +z as up.
    pub fn look_at(pos_m: Point3<f64>, target_m: Point3<f64>) -> CameraPose {
        let forward = (target_m - pos_m).normalize();
        // Camera z points backwards; x = up × z, y = z × x.
        let z = -forward;
        let up = Vector3::z();
        let x = up.cross(&z);
        let x = if x.norm() < 1e-9 {
            Vector3::x()
        } else {
            x.normalize()
        };
        let y = z.cross(&x);
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        CameraPose {
            pos_m,
            world_from_camera: UnitQuaternion::from_rotation_matrix(&rot),
        }
    }

    /// A pose from MJCF's `pos` and `xyaxes` (camera x and y axes in the world frame; y is
    /// re-orthogonalised against x, z = x × y).
    pub fn from_xyaxes(pos_m: [f64; 3], xyaxes: [f64; 6]) -> CameraPose {
        let x = Vector3::new(xyaxes[0], xyaxes[1], xyaxes[2]).normalize();
        let y = Vector3::new(xyaxes[3], xyaxes[4], xyaxes[5]);
        let y = (y - x * x.dot(&y)).normalize();
        let z = x.cross(&y);
        let rot = nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]);
        CameraPose {
            pos_m: Point3::from(pos_m),
            world_from_camera: UnitQuaternion::from_rotation_matrix(&rot),
        }
    }

    /// The viewing direction (camera −z) in the world frame.
    pub fn forward(&self) -> Vector3<f64> {
        self.world_from_camera * -Vector3::z()
    }

    /// MuJoCo `quat` attribute order: w x y z.
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let q = self.world_from_camera.quaternion();
        [q.w, q.i, q.j, q.k]
    }
}

/// The shift a level stands for, before the yaw sign is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewShift {
    /// Yaw about the vertical through the pivot, radians; signed (see [`ViewShift::for_level`]).
    pub yaw_rad: f64,
    /// Tilt (elevation change), radians.
    pub tilt_rad: f64,
    /// Factor on the camera's distance to the table centre.
    pub distance_scale: f64,
}

impl ViewShift {
    /// SPEC §3 ranges by level (1–5, clamped); `yaw_sign` is +1 or −1.
    pub fn for_level(level: u8, yaw_sign: f64) -> ViewShift {
        let l = f64::from(level.clamp(1, 5));
        ViewShift {
            yaw_rad: (15.0 * l).to_radians() * yaw_sign.signum(),
            tilt_rad: (3.0 * l).to_radians(),
            distance_scale: 1.15 + 0.2125 * (l - 1.0),
        }
    }

    /// Moves `base` about `pivot_m`: scale its distance, tilt it (rotate about the horizontal
    /// axis across the view so the camera rises and looks more steeply down), then yaw it about
    /// the vertical through the pivot. The orientation turns with it, so the camera keeps
    /// looking at the same point of the table. Elevation stays below 89°.
    pub fn apply(&self, base: &CameraPose, pivot_m: Point3<f64>) -> CameraPose {
        let mut offset = (base.pos_m - pivot_m) * self.distance_scale;
        let mut rot = base.world_from_camera;
        let horizontal = Vector3::new(offset.x, offset.y, 0.0);
        if horizontal.norm() > 1e-9 && self.tilt_rad != 0.0 {
            let elevation = offset.z.atan2(horizontal.norm());
            let max_tilt = 89f64.to_radians() - elevation;
            let tilt = self.tilt_rad.min(max_tilt);
            let axis = Unit::new_normalize(horizontal.cross(&Vector3::z()));
            let q = UnitQuaternion::from_axis_angle(&axis, tilt);
            offset = q * offset;
            rot = q * rot;
        }
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rad);
        CameraPose {
            pos_m: pivot_m + yaw * offset,
            world_from_camera: yaw * rot,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn agentview() -> CameraPose {
        CameraPose::look_at(
            Point3::new(0.6586, 0.0, 1.6104),
            Point3::from(TABLE_CENTER_M),
        )
    }

    fn pivot() -> Point3<f64> {
        Point3::from(TABLE_CENTER_M)
    }

    #[test]
    fn look_at_points_the_camera_at_the_target() {
        let cam = agentview();
        let dir = (pivot() - cam.pos_m).normalize();
        assert!((cam.forward() - dir).norm() < 1e-9);
        // Camera +y has a positive world z component (image up is world up).
        assert!((cam.world_from_camera * Vector3::y()).z > 0.0);
    }

    #[test]
    fn from_xyaxes_matches_the_scene_agentview() {
        // assets/scene_base.xml: pos="0.6586 0 1.6104" xyaxes="0 1 0 -0.628 0 0.778".
        let cam =
            CameraPose::from_xyaxes([0.6586, 0.0, 1.6104], [0.0, 1.0, 0.0, -0.628, 0.0, 0.778]);
        let f = cam.forward();
        // Looks back towards the robot (−x) and down.
        assert!(f.x < -0.7 && f.z < -0.5 && f.y.abs() < 1e-12, "{f}");
        let shifted = ViewShift::for_level(3, 1.0).apply(&cam, pivot());
        // Rotations keep the camera's roll: its x axis stays horizontal.
        assert!((shifted.world_from_camera * Vector3::x()).z.abs() < 1e-9);
    }

    #[test]
    fn identity_shift_keeps_the_pose() {
        let cam = agentview();
        let s = ViewShift {
            yaw_rad: 0.0,
            tilt_rad: 0.0,
            distance_scale: 1.0,
        };
        let out = s.apply(&cam, pivot());
        assert!((out.pos_m - cam.pos_m).norm() < 1e-12);
        assert!(out.world_from_camera.angle_to(&cam.world_from_camera) < 1e-12);
    }

    #[test]
    fn shifted_camera_still_looks_at_the_pivot() {
        let cam = agentview();
        for level in 1..=5 {
            for sign in [1.0, -1.0] {
                let s = ViewShift::for_level(level, sign);
                let out = s.apply(&cam, pivot());
                let dir = (pivot() - out.pos_m).normalize();
                assert!((out.forward() - dir).norm() < 1e-9, "level {level}");
                let d0 = (cam.pos_m - pivot()).norm();
                let d1 = (out.pos_m - pivot()).norm();
                assert!((d1 / d0 - s.distance_scale).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn level_ranges_match_spec() {
        let l1 = ViewShift::for_level(1, 1.0);
        let l5 = ViewShift::for_level(5, -1.0);
        assert!((l1.distance_scale - 1.15).abs() < 1e-12);
        assert!((l5.distance_scale - 2.0).abs() < 1e-12);
        assert!((l5.yaw_rad + 75f64.to_radians()).abs() < 1e-12);
        assert!((l5.tilt_rad - 15f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn yaw_rotates_about_the_vertical_and_tilt_raises() {
        let cam = agentview();
        let s = ViewShift {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            tilt_rad: 0.0,
            distance_scale: 1.0,
        };
        let out = s.apply(&cam, pivot());
        assert!((out.pos_m.x - 0.0).abs() < 1e-9);
        assert!((out.pos_m.y - 0.6586).abs() < 1e-9);
        assert!((out.pos_m.z - cam.pos_m.z).abs() < 1e-12);
        let t = ViewShift {
            yaw_rad: 0.0,
            tilt_rad: 10f64.to_radians(),
            distance_scale: 1.0,
        };
        let up = t.apply(&cam, pivot());
        assert!(up.pos_m.z > cam.pos_m.z);
        assert!(up.pos_m.x < cam.pos_m.x);
        let e0 = (cam.pos_m.z - 0.9).atan2(cam.pos_m.x);
        let e1 = (up.pos_m.z - 0.9).atan2(up.pos_m.x);
        assert!((e1 - e0 - 10f64.to_radians()).abs() < 1e-9);
    }
}
