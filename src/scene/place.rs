//! Sampling object placements in table regions, with overlap rejection by parry.

use nalgebra::{Isometry3, Vector3};
use parry3d::query;
use parry3d::shape::Cylinder;
use rand::Rng;

use super::SceneError;

/// Attempts per object before placement is declared impossible.
pub const MAX_ATTEMPTS: usize = 2_000;

/// Clearance kept between footprints, in metres.
pub const CLEARANCE_M: f64 = 0.005;

/// An axis-aligned xy rectangle in the table frame: `[x_min, y_min, x_max, y_max]`.
pub type Rect = [f64; 4];

/// What to place in a table region.
#[derive(Debug, Clone, PartialEq)]
pub struct RegionRequest {
    /// Instance name (for errors).
    pub name: String,
    /// Candidate rectangles; one is chosen uniformly, then a uniform point in it.
    pub ranges: Vec<Rect>,
    /// Yaw range in radians; `None` gives LIBERO's fixed 90°.
    pub yaw_rad: Option<(f64, f64)>,
    /// Footprint radius used to shrink the region and test overlap.
    pub radius_m: f64,
    /// Footprint height used for the overlap test.
    pub height_m: f64,
}

/// A sampled xy position and yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    pub radius_m: f64,
    pub height_m: f64,
}

impl Footprint {
    fn shape_and_pose(&self) -> (Cylinder, Isometry3<f32>) {
        // parry's cylinder axis is y: rotate it to z.
        let shape = Cylinder::new(self.height_m as f32 / 2.0, self.radius_m as f32);
        let pose = Isometry3::new(
            Vector3::new(self.x_m as f32, self.y_m as f32, self.height_m as f32 / 2.0),
            Vector3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0),
        );
        (shape, pose)
    }

    /// Whether two footprints overlap (with clearance), by parry's intersection test.
    pub fn overlaps(&self, other: &Footprint) -> bool {
        let grow = |f: &Footprint| Footprint {
            radius_m: f.radius_m + CLEARANCE_M / 2.0,
            ..*f
        };
        let (sa, pa) = grow(self).shape_and_pose();
        let (sb, pb) = grow(other).shape_and_pose();
        query::intersection_test(&pa, &sa, &pb, &sb).unwrap_or(true)
    }
}

/// Shrinks a rectangle by `radius` on each side; a rectangle too small collapses to its centre.
pub fn shrink(rect: &Rect, radius_m: f64) -> Rect {
    let [x0, y0, x1, y1] = *rect;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let hx = ((x1 - x0) / 2.0 - radius_m).max(0.0);
    let hy = ((y1 - y0) / 2.0 - radius_m).max(0.0);
    [cx - hx, cy - hy, cx + hx, cy + hy]
}

/// Samples one request against already placed footprints.
///
/// LIBERO's spatial regions are 2 cm squares, far smaller than the objects, so the region
/// gives the centre and the shrink usually collapses it to a point; the overlap test then
/// guards against bad task files rather than rejecting normal samples.
pub fn sample<R: Rng>(
    req: &RegionRequest,
    placed: &[Footprint],
    rng: &mut R,
) -> Result<Footprint, SceneError> {
    if req.ranges.is_empty() {
        return Err(SceneError::Placement {
            object: req.name.clone(),
            what: "its region has no ranges".to_string(),
        });
    }
    for _ in 0..MAX_ATTEMPTS {
        let rect = shrink(&req.ranges[rng.gen_range(0..req.ranges.len())], req.radius_m);
        let x_m = sample_between(rng, rect[0], rect[2]);
        let y_m = sample_between(rng, rect[1], rect[3]);
        let yaw_rad = match req.yaw_rad {
            Some((lo, hi)) => sample_between(rng, lo, hi),
            None => std::f64::consts::FRAC_PI_2,
        };
        let fp = Footprint {
            x_m,
            y_m,
            yaw_rad,
            radius_m: req.radius_m,
            height_m: req.height_m,
        };
        if placed.iter().all(|p| !fp.overlaps(p)) {
            return Ok(fp);
        }
    }
    Err(SceneError::Placement {
        object: req.name.clone(),
        what: format!("no overlap-free position after {MAX_ATTEMPTS} attempts"),
    })
}

fn sample_between<R: Rng>(rng: &mut R, lo: f64, hi: f64) -> f64 {
    if hi > lo { rng.gen_range(lo..=hi) } else { lo }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn fp(x: f64, y: f64, r: f64) -> Footprint {
        Footprint {
            x_m: x,
            y_m: y,
            yaw_rad: 0.0,
            radius_m: r,
            height_m: 0.05,
        }
    }

    #[test]
    fn overlap_matches_circle_distance() {
        assert!(fp(0.0, 0.0, 0.05).overlaps(&fp(0.09, 0.0, 0.05)));
        assert!(!fp(0.0, 0.0, 0.05).overlaps(&fp(0.12, 0.0, 0.05)));
    }

    #[test]
    fn shrink_collapses_small_regions() {
        assert_eq!(shrink(&[0.0, 0.0, 0.02, 0.02], 0.05), [0.01, 0.01, 0.01, 0.01]);
        let r = shrink(&[0.0, 0.0, 1.0, 0.5], 0.1);
        assert!((r[0] - 0.1).abs() < 1e-12 && (r[3] - 0.4).abs() < 1e-12);
    }

    #[test]
    fn sampling_is_deterministic_and_rejects_overlap() {
        let req = RegionRequest {
            name: "a".into(),
            ranges: vec![[-0.3, -0.3, 0.3, 0.3]],
            yaw_rad: Some((0.0, 1.0)),
            radius_m: 0.04,
            height_m: 0.05,
        };
        let blocker = [fp(0.0, 0.0, 0.2)];
        let a = sample(&req, &blocker, &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        let b = sample(&req, &blocker, &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        assert_eq!(a, b);
        assert!(!a.overlaps(&blocker[0]));
    }

    #[test]
    fn impossible_placement_is_an_error() {
        let req = RegionRequest {
            name: "a".into(),
            ranges: vec![[0.0, 0.0, 0.01, 0.01]],
            yaw_rad: None,
            radius_m: 0.04,
            height_m: 0.05,
        };
        let err = sample(&req, &[fp(0.0, 0.0, 0.1)], &mut ChaCha8Rng::seed_from_u64(1));
        assert!(matches!(err, Err(SceneError::Placement { .. })));
    }
}
