//! Sampling object placements in table regions, with overlap rejection by parry.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::query;
use parry3d::shape::{ConvexPolyhedron, Cylinder, Shape};
use rand::Rng;

use super::SceneError;

/// Attempts per object before placement is declared impossible.
pub const MAX_ATTEMPTS: usize = 2_000;

/// Attempts between two growth steps of a blocked region.
pub const GROW_EVERY: usize = 200;
/// Growth per step, in metres (at most 10 steps: 2.5 cm with [`MAX_ATTEMPTS`] = 2,000).
pub const GROW_STEP_M: f64 = 0.0025;

/// Clearance kept between footprints, in metres.
pub const CLEARANCE_M: f64 = 0.005;

/// An axis-aligned xy rectangle in the table frame: `[x_min, y_min, x_max, y_max]`.
pub type Rect = [f64; 4];

/// What to place in a table region.
#[derive(Debug, Clone)]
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
    /// Convex hull points of the collision geometry in the object frame (origin at the
    /// bottom centre); `None` falls back to a cylinder of `radius_m` × `height_m`.
    pub hull: Option<Arc<ConvexPolyhedron>>,
}

/// Builds a convex hull from object-frame points.
pub fn hull_from_points(points: &[[f64; 3]]) -> Option<Arc<ConvexPolyhedron>> {
    let pts: Vec<Point3<f32>> = points
        .iter()
        .map(|p| Point3::new(p[0] as f32, p[1] as f32, p[2] as f32))
        .collect();
    ConvexPolyhedron::from_convex_hull(&pts).map(Arc::new)
}

/// A sampled xy position and yaw.
#[derive(Debug, Clone)]
pub struct Footprint {
    /// Position x in the region's target frame (the table frame for table regions), metres.
    pub x_m: f64,
    /// Position y in the same frame, metres.
    pub y_m: f64,
    /// Height of the body origin above the table top (0 for things on the table).
    pub z_m: f64,
    /// Yaw about +z, radians.
    pub yaw_rad: f64,
    /// Radius of the bounding cylinder, metres.
    pub radius_m: f64,
    /// Height of the bounding cylinder, metres.
    pub height_m: f64,
    /// Convex hull of the collision geometry, for exact overlap tests; `None` uses the cylinder.
    pub hull: Option<Arc<ConvexPolyhedron>>,
}

impl PartialEq for RegionRequest {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && self.ranges == other.ranges && self.yaw_rad == other.yaw_rad
    }
}

impl Footprint {
    fn pose(&self) -> Isometry3<f32> {
        Isometry3::new(
            Vector3::new(self.x_m as f32, self.y_m as f32, self.z_m as f32),
            Vector3::new(0.0, 0.0, self.yaw_rad as f32),
        )
    }

    /// Whether two footprints come closer than [`CLEARANCE_M`], by parry's distance query.
    pub fn overlaps(&self, other: &Footprint) -> bool {
        self.distance_m(other) < CLEARANCE_M
    }

    /// The cylinder standing in for a footprint without a hull, and its world pose.
    fn cylinder(&self) -> (Cylinder, Isometry3<f32>) {
        // parry's cylinder axis is y: rotate it to z and lift it to its mid-height.
        let shape = Cylinder::new(self.height_m as f32 / 2.0, self.radius_m as f32);
        let pose = self.pose()
            * Isometry3::new(
                Vector3::new(0.0, 0.0, self.height_m as f32 / 2.0),
                Vector3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0),
            );
        (shape, pose)
    }

    /// Distance between two footprints by parry (0 when they intersect or parry cannot tell).
    pub fn distance_m(&self, other: &Footprint) -> f64 {
        match &other.hull {
            Some(h) => self.distance_to_shape_m(h.as_ref(), &other.pose()),
            None => {
                let (s, p) = other.cylinder();
                self.distance_to_shape_m(&s, &p)
            }
        }
    }

    /// Distance to any parry shape at `pose` (0 when they intersect or parry cannot tell).
    pub fn distance_to_shape_m(&self, shape: &dyn Shape, pose: &Isometry3<f32>) -> f64 {
        let d = match &self.hull {
            Some(h) => query::distance(&self.pose(), h.as_ref(), pose, shape),
            None => {
                let (s, p) = self.cylinder();
                query::distance(&p, &s, pose, shape)
            }
        };
        d.map_or(0.0, f64::from)
    }
}

/// Shrinks a rectangle by `radius` on each side so the object stays inside it.
///
/// A side shorter than the object is wide is LIBERO's spawn-square idiom (a 2 cm square
/// of admissible centres): that side is kept as it is.
pub fn shrink(rect: &Rect, radius_m: f64) -> Rect {
    let [x0, y0, x1, y1] = *rect;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let keep = |half: f64| {
        if half > radius_m {
            half - radius_m
        } else {
            half
        }
    };
    let hx = keep((x1 - x0) / 2.0);
    let hy = keep((y1 - y0) / 2.0);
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
    for attempt in 0..MAX_ATTEMPTS {
        // LIBERO's fixed spawn squares sit closer than some of our objects are wide; when
        // a square is blocked, the search grows it a few millimetres at a time.
        let grow_m = GROW_STEP_M * (attempt / GROW_EVERY) as f64;
        let r = shrink(
            &req.ranges[rng.gen_range(0..req.ranges.len())],
            req.radius_m,
        );
        let rect = [r[0] - grow_m, r[1] - grow_m, r[2] + grow_m, r[3] + grow_m];
        let x_m = sample_between(rng, rect[0], rect[2]);
        let y_m = sample_between(rng, rect[1], rect[3]);
        let yaw_rad = match req.yaw_rad {
            Some((lo, hi)) => sample_between(rng, lo, hi),
            None => std::f64::consts::FRAC_PI_2,
        };
        let fp = Footprint {
            x_m,
            y_m,
            z_m: 0.0,
            yaw_rad,
            radius_m: req.radius_m,
            height_m: req.height_m,
            hull: req.hull.clone(),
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
            z_m: 0.0,
            yaw_rad: 0.0,
            radius_m: r,
            height_m: 0.05,
            hull: None,
        }
    }

    #[test]
    fn overlap_matches_circle_distance() {
        assert!(fp(0.0, 0.0, 0.05).overlaps(&fp(0.09, 0.0, 0.05)));
        assert!(!fp(0.0, 0.0, 0.05).overlaps(&fp(0.12, 0.0, 0.05)));
    }

    #[test]
    fn hulls_let_a_cone_sit_closer_than_its_cylinder() {
        // A cone narrow at the bottom next to a flat disc: the hulls clear, the cylinders do not.
        let ring = |r: f64, z: f64| -> Vec<[f64; 3]> {
            (0..16)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::TAU / 16.0;
                    [r * a.cos(), r * a.sin(), z]
                })
                .collect()
        };
        let cone = hull_from_points(&[ring(0.02, 0.0), ring(0.05, 0.05)].concat());
        let disc = hull_from_points(&[ring(0.05, 0.0), ring(0.05, 0.01)].concat());
        let mut a = fp(0.0, 0.0, 0.05);
        let mut b = fp(0.085, 0.0, 0.05);
        assert!(a.overlaps(&b));
        a.hull = cone;
        b.hull = disc;
        assert!(!a.overlaps(&b));
    }

    #[test]
    fn shrink_keeps_spawn_squares_and_shrinks_large_regions() {
        assert_eq!(
            shrink(&[0.0, 0.0, 0.02, 0.02], 0.05),
            [0.0, 0.0, 0.02, 0.02]
        );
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
            hull: None,
        };
        let blocker = [fp(0.0, 0.0, 0.2)];
        let a = sample(&req, &blocker, &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        let b = sample(&req, &blocker, &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        assert_eq!((a.x_m, a.y_m, a.yaw_rad), (b.x_m, b.y_m, b.yaw_rad));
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
            hull: None,
        };
        let err = sample(
            &req,
            &[fp(0.0, 0.0, 0.1)],
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        assert!(matches!(err, Err(SceneError::Placement { .. })));
    }
}
