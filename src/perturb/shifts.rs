//! Robot-init offsets and layout region shifts (pure). The offsets are added to the arm's
//! home joints when the scene is built, within the joint ranges of the compiled model
//! (`crate::scene::arm::start_qpos`); an arm with fewer than 7 joints takes the first ones.

use rand::Rng;

use crate::bddl::{Problem, Region};

/// Magnitude (norm of the 7-D offset, rad) of a robot-init level: 0.1 · level (0.1–0.5).
pub fn robot_init_magnitude(level: u8) -> f64 {
    0.1 * f64::from(level.clamp(1, 5))
}

/// A random unit 7-D direction (Gaussian, normalised) times `magnitude`.
pub fn robot_init_offsets<R: Rng + ?Sized>(magnitude: f64, rng: &mut R) -> [f64; 7] {
    loop {
        let mut v = [0.0; 7];
        for x in &mut v {
            let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
            let u2: f64 = rng.r#gen();
            *x = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        }
        let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if n > 1e-9 {
            return v.map(|x| x / n * magnitude);
        }
    }
}

/// Maximum region-centre shift (m) of a layout level: 0.01 · level.
pub fn layout_max_shift_m(level: u8) -> f64 {
    0.01 * f64::from(level.clamp(1, 5))
}

/// `region` with every range moved by `dxy_m` (its size and yaw unchanged).
pub fn shift_region(region: &Region, dxy_m: [f64; 2]) -> Region {
    let mut out = region.clone();
    for r in &mut out.ranges {
        r[0] += dxy_m[0];
        r[2] += dxy_m[0];
        r[1] += dxy_m[1];
        r[3] += dxy_m[1];
    }
    out
}

/// A random shift for every region that has ranges: uniform direction, length uniform in
/// [0, max_shift_m]. Returned in the problem's region order.
pub fn random_region_shifts<R: Rng + ?Sized>(
    problem: &Problem,
    max_shift_m: f64,
    rng: &mut R,
) -> Vec<(String, [f64; 2])> {
    problem
        .regions
        .iter()
        .filter(|r| !r.ranges.is_empty())
        .map(|r| {
            let angle = rng.gen_range(0.0..std::f64::consts::TAU);
            let len = rng.gen_range(0.0..=max_shift_m);
            (r.name.clone(), [len * angle.cos(), len * angle.sin()])
        })
        .collect()
}

/// `problem` with the named regions shifted; everything else, the goal included, unchanged.
pub fn apply_region_shifts(problem: &Problem, shifts: &[(String, [f64; 2])]) -> Problem {
    let mut out = problem.clone();
    for region in &mut out.regions {
        if let Some((_, d)) = shifts.iter().find(|(n, _)| *n == region.name) {
            *region = shift_region(region, *d);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn offsets_have_the_requested_norm_and_are_seeded() {
        for level in 1..=5 {
            let m = robot_init_magnitude(level);
            let a = robot_init_offsets(m, &mut ChaCha8Rng::seed_from_u64(3));
            let b = robot_init_offsets(m, &mut ChaCha8Rng::seed_from_u64(3));
            assert_eq!(a, b);
            let n = a.iter().map(|x| x * x).sum::<f64>().sqrt();
            assert!((n - m).abs() < 1e-12);
        }
        let a = robot_init_offsets(0.3, &mut ChaCha8Rng::seed_from_u64(3));
        let c = robot_init_offsets(0.3, &mut ChaCha8Rng::seed_from_u64(4));
        assert_ne!(a, c);
    }

    #[test]
    fn region_shift_moves_the_centre_only() {
        let r = Region {
            name: "main_table_plate_region".into(),
            target: "main_table".into(),
            ranges: vec![[0.05, 0.19, 0.07, 0.21]],
            yaw_rotation: Some((0.0, 1.0)),
            rgba: None,
        };
        let s = shift_region(&r, [0.01, -0.02]);
        let c0 = r.center_xy().unwrap();
        let c1 = s.center_xy().unwrap();
        assert!((c1[0] - c0[0] - 0.01).abs() < 1e-12);
        assert!((c1[1] - c0[1] + 0.02).abs() < 1e-12);
        let w = |r: &Region| r.ranges[0][2] - r.ranges[0][0];
        assert!((w(&s) - w(&r)).abs() < 1e-12);
        assert_eq!(s.yaw_rotation, r.yaw_rotation);
    }
}
