//! FastDTW (Salvador & Chan) and exact DTW over 3-D trajectories, plus the SAFECAST
//! active-rejection rule (SPEC §4). Pure functions over data, no I/O.
//!
//! Conventions (they match Python's `fastdtw` package):
//! - point cost is the Euclidean distance;
//! - the recursion stops at full DTW when a series is shorter than `radius + 2`;
//! - coarsening averages consecutive pairs and drops an odd last point;
//! - the coarse path is widened by ±`radius` (in coarse cells), projected to the fine grid
//!   (each coarse cell covers 2×2 fine cells), and DTW runs inside that window;
//! - ties between predecessors are broken in the order up `(i-1, j)`, left `(i, j-1)`,
//!   diagonal `(i-1, j-1)`;
//! - the normalised distance is the summed cost divided by the number of path cells.

#![warn(missing_docs)]

use std::collections::BTreeMap;

mod csv;
pub use csv::{CsvError, MAX_CSV_POINTS, parse_csv};

/// A trajectory point (metres).
pub type Point = [f64; 3];

/// Errors from the DTW functions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DtwError {
    /// One of the two series has no points.
    #[error("DTW needs non-empty series, but series {which} is empty")]
    EmptySeries {
        /// `a` or `b`.
        which: &'static str,
    },
    /// A point holds NaN or infinity, or a coordinate beyond [`MAX_COORD_M`].
    #[error(
        "series {which} has a non-finite value or one beyond ±{MAX_COORD_M} m at point {index}"
    )]
    NonFinite {
        /// `a` or `b`.
        which: &'static str,
        /// The point's index.
        index: usize,
    },
    /// The radius is over [`MAX_RADIUS`].
    #[error("FastDTW radius {radius} is over the limit of {MAX_RADIUS}")]
    RadiusTooLarge {
        /// The radius asked for.
        radius: usize,
    },
    /// The cost matrix (or FastDTW window) would hold more than [`MAX_CELLS`] cells.
    #[error(
        "DTW of {len_a} × {len_b} points needs {cells} cells, over the limit of {MAX_CELLS} \
         (use FastDTW, or shorter series)"
    )]
    TooLarge {
        /// Points of series `a`.
        len_a: usize,
        /// Points of series `b`.
        len_b: usize,
        /// Cells it would need.
        cells: usize,
    },
}

/// Largest FastDTW radius.
pub const MAX_RADIUS: usize = 1000;
/// Most cells one DTW grid or window may have (9 bytes each: about 300 MB).
pub const MAX_CELLS: usize = 1 << 25;
/// Largest coordinate magnitude (m); with it every sum of costs stays finite.
pub const MAX_COORD_M: f64 = 1e6;

/// The result of one DTW alignment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DtwResult {
    /// Sum of point costs along the warping path.
    pub distance: f64,
    /// Number of cells on the warping path.
    pub path_length: usize,
}

impl DtwResult {
    /// `distance / path_length`, the figure the rejection rule compares with τ.
    pub fn normalized(&self) -> f64 {
        if self.path_length == 0 {
            0.0
        } else {
            self.distance / self.path_length as f64
        }
    }
}

/// Turns end-effector positions into a trajectory: each position minus the first one.
pub fn relative_trajectory(ee_pos_m: &[Point]) -> Vec<Point> {
    let Some(first) = ee_pos_m.first().copied() else {
        return Vec::new();
    };
    ee_pos_m
        .iter()
        .map(|p| [p[0] - first[0], p[1] - first[1], p[2] - first[2]])
        .collect()
}

#[inline]
fn euclid(a: &Point, b: &Point) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy + dz * dz).sqrt()
}

const DIR_UP: u8 = 0;
const DIR_LEFT: u8 = 1;
const DIR_DIAG: u8 = 2;

/// Reusable buffers for FastDTW and exact DTW. Keep one per thread and call it many times:
/// after warm-up it allocates nothing.
#[derive(Debug, Default, Clone)]
pub struct Dtw {
    /// Coarsened series per level (level 0 is the input and is not stored).
    levels_a: Vec<Vec<Point>>,
    levels_b: Vec<Vec<Point>>,
    /// Window per row: inclusive column range and flat offset.
    lo: Vec<usize>,
    hi: Vec<usize>,
    offset: Vec<usize>,
    cost: Vec<f64>,
    dir: Vec<u8>,
    /// Point costs of the current row.
    row_cost: Vec<f64>,
    /// Warping path, from (0, 0) to (n-1, m-1).
    path: Vec<(u32, u32)>,
    /// Per coarse row, min and max path column.
    pmin: Vec<usize>,
    pmax: Vec<usize>,
}

fn check(series: &[Point], which: &'static str) -> Result<(), DtwError> {
    if series.is_empty() {
        return Err(DtwError::EmptySeries { which });
    }
    if let Some(index) = series
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite() || v.abs() > MAX_COORD_M))
    {
        return Err(DtwError::NonFinite { which, index });
    }
    Ok(())
}

fn reduce_by_half(src: &[Point], dst: &mut Vec<Point>) {
    dst.clear();
    for pair in src.chunks_exact(2) {
        dst.push([
            (pair[0][0] + pair[1][0]) / 2.0,
            (pair[0][1] + pair[1][1]) / 2.0,
            (pair[0][2] + pair[1][2]) / 2.0,
        ]);
    }
}

impl Dtw {
    /// Creates empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// Exact DTW over the full grid.
    pub fn exact(&mut self, a: &[Point], b: &[Point]) -> Result<DtwResult, DtwError> {
        check(a, "a")?;
        check(b, "b")?;
        self.full_window(a.len(), b.len());
        self.run_window(a, b)
    }

    /// FastDTW with the given radius (SPEC default 1).
    pub fn fast(&mut self, a: &[Point], b: &[Point], radius: usize) -> Result<DtwResult, DtwError> {
        check(a, "a")?;
        check(b, "b")?;
        if radius > MAX_RADIUS {
            return Err(DtwError::RadiusTooLarge { radius });
        }
        let min_size = radius + 2;
        // Build the coarse levels: level k+1 = reduce(level k) while both are long enough.
        let mut depth = 0usize;
        {
            let (mut len_a, mut len_b) = (a.len(), b.len());
            while len_a >= min_size && len_b >= min_size {
                if self.levels_a.len() <= depth {
                    self.levels_a.push(Vec::new());
                    self.levels_b.push(Vec::new());
                }
                let (done_a, rest_a) = self.levels_a.split_at_mut(depth);
                let (done_b, rest_b) = self.levels_b.split_at_mut(depth);
                let (prev_a, prev_b): (&[Point], &[Point]) = if depth == 0 {
                    (a, b)
                } else {
                    (&done_a[depth - 1], &done_b[depth - 1])
                };
                reduce_by_half(prev_a, &mut rest_a[0]);
                reduce_by_half(prev_b, &mut rest_b[0]);
                len_a = rest_a[0].len();
                len_b = rest_b[0].len();
                depth += 1;
            }
        }
        // Coarsest level: full DTW.
        let mut levels_a = std::mem::take(&mut self.levels_a);
        let mut levels_b = std::mem::take(&mut self.levels_b);
        let series = |k: usize, la: &[Vec<Point>], lb: &[Vec<Point>]| -> (usize, usize) {
            if k == 0 {
                (a.len(), b.len())
            } else {
                (la[k - 1].len(), lb[k - 1].len())
            }
        };
        let result = (|| {
            let (sa, sb): (&[Point], &[Point]) = if depth == 0 {
                (a, b)
            } else {
                (&levels_a[depth - 1], &levels_b[depth - 1])
            };
            self.full_window(sa.len(), sb.len());
            let mut res = self.run_window(sa, sb)?;
            let mut level = depth;
            while level > 0 {
                let (cn, cm) = series(level, &levels_a, &levels_b);
                level -= 1;
                let (n, m) = series(level, &levels_a, &levels_b);
                self.expand_window(cn, cm, n, m, radius);
                let (fa, fb): (&[Point], &[Point]) = if level == 0 {
                    (a, b)
                } else {
                    (&levels_a[level - 1], &levels_b[level - 1])
                };
                res = self.run_window(fa, fb)?;
            }
            Ok(res)
        })();
        std::mem::swap(&mut self.levels_a, &mut levels_a);
        std::mem::swap(&mut self.levels_b, &mut levels_b);
        result
    }

    /// The warping path of the last call, as (index into a, index into b).
    pub fn last_path(&self) -> &[(u32, u32)] {
        &self.path
    }

    fn full_window(&mut self, n: usize, m: usize) {
        self.lo.clear();
        self.hi.clear();
        self.lo.resize(n, 0);
        self.hi.resize(n, m - 1);
    }

    /// Builds the fine window (rows `n`, columns `m`) from the coarse path in `self.path`
    /// over a `cn × cm` grid.
    fn expand_window(&mut self, cn: usize, cm: usize, n: usize, m: usize, radius: usize) {
        self.pmin.clear();
        self.pmax.clear();
        self.pmin.resize(cn, usize::MAX);
        self.pmax.resize(cn, 0);
        for &(i, j) in &self.path {
            let (i, j) = (i as usize, j as usize);
            self.pmin[i] = self.pmin[i].min(j);
            self.pmax[i] = self.pmax[i].max(j);
        }
        self.lo.clear();
        self.hi.clear();
        for i in 0..n {
            let ei = i / 2;
            let low_row = ei.saturating_sub(radius).min(cn - 1);
            let high_row = (ei + radius).min(cn - 1);
            let lo = 2 * self.pmin[low_row].saturating_sub(radius);
            let mut hi = 2 * (self.pmax[high_row] + radius) + 1;
            if radius == 0 && self.pmax[high_row] + 1 == cm {
                // With radius 0 nothing widens the window into an odd leftover column (Python's
                // fastdtw then fails); include it so the corner stays reachable.
                hi = m - 1;
            }
            self.lo.push(lo.min(m - 1));
            self.hi.push(hi.min(m - 1));
        }
    }

    /// DTW inside the window `lo..=hi` per row; fills `self.path`. The window's size is
    /// checked against [`MAX_CELLS`] before its matrices are allocated.
    fn run_window(&mut self, a: &[Point], b: &[Point]) -> Result<DtwResult, DtwError> {
        let n = a.len();
        let total = (0..n).fold(0usize, |acc, i| {
            acc.saturating_add(self.hi[i] + 1 - self.lo[i])
        });
        if total > MAX_CELLS {
            return Err(DtwError::TooLarge {
                len_a: n,
                len_b: b.len(),
                cells: total,
            });
        }
        self.offset.clear();
        let mut total = 0usize;
        for i in 0..n {
            self.offset.push(total);
            total += self.hi[i] + 1 - self.lo[i];
        }
        self.cost.clear();
        self.cost.resize(total, f64::INFINITY);
        self.dir.clear();
        self.dir.resize(total, DIR_DIAG);
        for (i, ai) in a.iter().enumerate() {
            let (lo, hi, off) = (self.lo[i], self.hi[i], self.offset[i]);
            let width = hi + 1 - lo;
            // Point costs of the row first (independent, so they pipeline), then the DP.
            self.row_cost.clear();
            self.row_cost
                .extend(b[lo..=hi].iter().map(|bj| euclid(ai, bj)));
            let (before, rest) = self.cost.split_at_mut(off);
            let cur = &mut rest[..width];
            let dir = &mut self.dir[off..off + width];
            let (plo, phi, prev): (usize, usize, &[f64]) = if i > 0 {
                let (plo, phi, poff) = (self.lo[i - 1], self.hi[i - 1], self.offset[i - 1]);
                (plo, phi, &before[poff..poff + phi + 1 - plo])
            } else {
                (1, 0, &[])
            };
            let mut left = f64::INFINITY;
            for (dj, (&pc, (c, dslot))) in self
                .row_cost
                .iter()
                .zip(cur.iter_mut().zip(dir.iter_mut()))
                .enumerate()
            {
                let j = lo + dj;
                let up = if j >= plo && j <= phi {
                    prev[j - plo]
                } else {
                    f64::INFINITY
                };
                let diag = if i == 0 && j == 0 {
                    0.0
                } else if j > plo && j <= phi + 1 {
                    prev[j - 1 - plo]
                } else {
                    f64::INFINITY
                };
                let (mut best, mut d) = (up, DIR_UP);
                if left < best {
                    best = left;
                    d = DIR_LEFT;
                }
                if diag < best {
                    best = diag;
                    d = DIR_DIAG;
                }
                let v = best + pc;
                *c = v;
                *dslot = d;
                left = v;
            }
        }
        // Backtrack.
        self.path.clear();
        let (mut i, mut j) = (n - 1, b.len() - 1);
        let distance = self.cost[self.offset[i] + j - self.lo[i]];
        loop {
            self.path.push((i as u32, j as u32));
            if i == 0 && j == 0 {
                break;
            }
            // On the first row or column there is one way back, whatever the cell says.
            match (i, j, self.dir[self.offset[i] + j - self.lo[i]]) {
                (0, _, _) => j -= 1,
                (_, 0, _) | (_, _, DIR_UP) => i -= 1,
                (_, _, DIR_LEFT) => j -= 1,
                _ => {
                    i -= 1;
                    j -= 1;
                }
            }
        }
        self.path.reverse();
        Ok(DtwResult {
            distance,
            path_length: self.path.len(),
        })
    }
}

/// FastDTW with fresh buffers (convenience; prefer [`Dtw::fast`] in loops).
pub fn fastdtw(a: &[Point], b: &[Point], radius: usize) -> Result<DtwResult, DtwError> {
    Dtw::new().fast(a, b, radius)
}

/// Exact DTW with fresh buffers.
pub fn dtw_exact(a: &[Point], b: &[Point]) -> Result<DtwResult, DtwError> {
    Dtw::new().exact(a, b)
}

/// Outcome pool of a rollout.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum OutcomePool {
    /// Successful rollouts.
    Success,
    /// Failed rollouts.
    Failure,
}

/// Parameters of the active-rejection rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RejectionParams {
    /// Budget K_succ per task.
    pub k_success: usize,
    /// Budget K_fail per task.
    pub k_failure: usize,
    /// Minimum normalised DTW distance τ to every accepted rollout (SPEC: 0.02).
    pub tau: f64,
    /// FastDTW radius (SPEC default 1).
    pub radius: usize,
}

impl Default for RejectionParams {
    fn default() -> Self {
        Self {
            k_success: 50,
            k_failure: 50,
            tau: 0.02,
            radius: 1,
        }
    }
}

impl RejectionParams {
    /// Budget of one outcome pool.
    pub fn budget(&self, pool: OutcomePool) -> usize {
        match pool {
            OutcomePool::Success => self.k_success,
            OutcomePool::Failure => self.k_failure,
        }
    }
}

/// What the rule decided for one candidate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "decision", rename_all = "snake_case")]
pub enum Decision {
    /// Accepted; `min_distance` is the minimum normalised distance to the pool (None if it was empty).
    Accepted {
        /// Normalised distance to the nearest pool member.
        min_distance: Option<f64>,
    },
    /// Rejected: the pool already holds its budget.
    PoolFull,
    /// Rejected: the accepted rollout `nearest` is closer than τ (the first one found).
    TooClose {
        /// Normalised distance to `nearest`.
        distance: f64,
        /// Index of that rollout in its pool.
        nearest: usize,
    },
}

impl Decision {
    /// True when the candidate goes into the pool.
    pub fn is_accepted(&self) -> bool {
        matches!(self, Decision::Accepted { .. })
    }
}

/// The rule for one pool: accept `candidate` when `accepted.len() < budget` and its minimum
/// normalised FastDTW distance to every accepted trajectory is ≥ `tau`. Stops at the first
/// accepted trajectory closer than τ.
pub fn decide(
    accepted: &[Vec<Point>],
    budget: usize,
    candidate: &[Point],
    tau: f64,
    radius: usize,
    dtw: &mut Dtw,
) -> Result<Decision, DtwError> {
    if accepted.len() >= budget {
        return Ok(Decision::PoolFull);
    }
    let mut min_distance: Option<f64> = None;
    for (index, other) in accepted.iter().enumerate() {
        let d = dtw.fast(candidate, other, radius)?.normalized();
        if d < tau {
            return Ok(Decision::TooClose {
                distance: d,
                nearest: index,
            });
        }
        min_distance = Some(min_distance.map_or(d, |m: f64| m.min(d)));
    }
    Ok(Decision::Accepted { min_distance })
}

/// Stateful pools per (task, outcome), fed candidates in order.
#[derive(Debug, Clone, Default)]
pub struct ActiveRejection {
    /// Budgets, τ and the FastDTW radius.
    pub params: RejectionParams,
    pools: BTreeMap<(String, OutcomePool), Vec<Vec<Point>>>,
    dtw: Dtw,
}

impl ActiveRejection {
    /// Empty pools.
    pub fn new(params: RejectionParams) -> Self {
        Self {
            params,
            pools: BTreeMap::new(),
            dtw: Dtw::new(),
        }
    }

    /// Offers one candidate trajectory; it is stored when accepted.
    pub fn offer(
        &mut self,
        task: &str,
        outcome: OutcomePool,
        trajectory: Vec<Point>,
    ) -> Result<Decision, DtwError> {
        let key = (task.to_string(), outcome);
        let pool = self.pools.entry(key).or_default();
        let decision = decide(
            pool,
            self.params.budget(outcome),
            &trajectory,
            self.params.tau,
            self.params.radius,
            &mut self.dtw,
        )?;
        if decision.is_accepted() {
            pool.push(trajectory);
        }
        Ok(decision)
    }

    /// Number of accepted trajectories in one pool.
    pub fn accepted(&self, task: &str, outcome: OutcomePool) -> usize {
        self.pools
            .get(&(task.to_string(), outcome))
            .map_or(0, Vec::len)
    }
}

/// A candidate for [`run_active_rejection`].
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The task's pool key.
    pub task: String,
    /// Success or failure pool.
    pub outcome: OutcomePool,
    /// End-effector path (relative to its first point).
    pub trajectory: Vec<Point>,
}

/// Runs the rule over candidates in order; returns one decision per candidate.
pub fn run_active_rejection(
    params: RejectionParams,
    candidates: &[Candidate],
) -> Result<Vec<Decision>, DtwError> {
    let mut state = ActiveRejection::new(params);
    candidates
        .iter()
        .map(|c| state.offer(&c.task, c.outcome, c.trajectory.clone()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn line(xs: &[f64]) -> Vec<Point> {
        xs.iter().map(|&x| [x, 0.0, 0.0]).collect()
    }

    fn random_walk(rng: &mut ChaCha8Rng, n: usize) -> Vec<Point> {
        let mut p = [0.0; 3];
        (0..n)
            .map(|_| {
                for v in &mut p {
                    *v += rng.gen_range(-0.01..0.01);
                }
                p
            })
            .collect()
    }

    #[test]
    fn hand_case_1d() {
        // a = 0 1 2, b = 0 2: cost matrix |a_i - b_j| = [[0,2],[1,1],[2,0]].
        // Best path (0,0)->(1,0)->(2,1): 0 + 1 + 0 = 1, 3 cells.
        let r = dtw_exact(&line(&[0.0, 1.0, 2.0]), &line(&[0.0, 2.0])).unwrap();
        assert_eq!(r.distance, 1.0);
        assert_eq!(r.path_length, 3);
        assert!((r.normalized() - 1.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn hand_case_3d() {
        // Two points each; Euclidean cost in 3-D. a = (0,0,0),(3,4,0); b = (0,0,0),(0,0,0).
        // Matrix: [[0,0],[5,5]]; path (0,0)->(0,1)? up/left/diag at (1,1): up=D(0,1)=0, diag=0,
        // left=D(1,0)=5 -> up wins the tie: path (0,0),(0,1),(1,1) = 0+0+5 = 5, 3 cells.
        let a = vec![[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]];
        let b = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let mut d = Dtw::new();
        let r = d.exact(&a, &b).unwrap();
        assert_eq!(r.distance, 5.0);
        assert_eq!(r.path_length, 3);
        assert_eq!(d.last_path(), &[(0, 0), (0, 1), (1, 1)]);
    }

    #[test]
    fn hand_case_shift() {
        // b is a delayed by one sample: 0 0 1 2 3 vs 0 1 2 3 3: distance 0, path 6 cells.
        let r = fastdtw(
            &line(&[0.0, 0.0, 1.0, 2.0, 3.0]),
            &line(&[0.0, 1.0, 2.0, 3.0, 3.0]),
            1,
        )
        .unwrap();
        assert_eq!(r.distance, 0.0);
        assert_eq!(r.path_length, 6);
    }

    #[test]
    fn short_series_use_full_dtw() {
        let a = line(&[0.0, 5.0]);
        let b = line(&[1.0, 2.0, 7.0, 1.0]);
        assert_eq!(fastdtw(&a, &b, 1).unwrap(), dtw_exact(&a, &b).unwrap());
    }

    #[test]
    fn equals_exact_when_radius_covers_grid() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut d = Dtw::new();
        for &(n, m) in &[(10, 13), (31, 17), (64, 64), (33, 5)] {
            let a = random_walk(&mut rng, n);
            let b = random_walk(&mut rng, m);
            let exact = d.exact(&a, &b).unwrap();
            let fast = d.fast(&a, &b, n.max(m)).unwrap();
            assert!((exact.distance - fast.distance).abs() < 1e-12, "{n}x{m}");
            assert_eq!(exact.path_length, fast.path_length);
        }
    }

    #[test]
    fn fast_is_an_upper_bound_and_close() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut d = Dtw::new();
        for _ in 0..20 {
            let a = random_walk(&mut rng, 220);
            let b = random_walk(&mut rng, 180);
            let exact = d.exact(&a, &b).unwrap().distance;
            let fast = d.fast(&a, &b, 1).unwrap().distance;
            assert!(fast >= exact - 1e-9);
            assert!(fast <= exact * 2.0 + 1e-9, "fast {fast} exact {exact}");
        }
    }

    #[test]
    fn symmetric() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut d = Dtw::new();
        for &(n, m) in &[(220, 220), (219, 101), (7, 9), (2, 50)] {
            let a = random_walk(&mut rng, n);
            let b = random_walk(&mut rng, m);
            for r in [0, 1, 3] {
                let ab = d.fast(&a, &b, r).unwrap();
                let ba = d.fast(&b, &a, r).unwrap();
                assert!((ab.distance - ba.distance).abs() < 1e-9, "{n}x{m} r={r}");
            }
            let ab = d.exact(&a, &b).unwrap().distance;
            let ba = d.exact(&b, &a).unwrap().distance;
            assert!((ab - ba).abs() < 1e-9);
        }
    }

    #[test]
    fn identical_is_zero() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let a = random_walk(&mut rng, 220);
        let r = fastdtw(&a, &a, 1).unwrap();
        assert_eq!(r.distance, 0.0);
        assert_eq!(r.path_length, 220);
        assert_eq!(r.normalized(), 0.0);
    }

    #[test]
    fn odd_lengths_and_radius_zero_reach_the_corner() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut d = Dtw::new();
        for &(n, m) in &[(5, 7), (9, 3), (101, 77), (3, 3)] {
            let a = random_walk(&mut rng, n);
            let b = random_walk(&mut rng, m);
            for r in [0, 1, 2] {
                let res = d.fast(&a, &b, r).unwrap();
                assert!(res.distance.is_finite());
                let path = d.last_path();
                assert_eq!(path.first(), Some(&(0, 0)));
                assert_eq!(path.last(), Some(&((n - 1) as u32, (m - 1) as u32)));
            }
        }
    }

    #[test]
    fn empty_and_nan_are_errors() {
        let a = line(&[0.0]);
        assert!(matches!(
            fastdtw(&a, &[], 1),
            Err(DtwError::EmptySeries { which: "b" })
        ));
        let bad = vec![[0.0, f64::NAN, 0.0]];
        assert!(matches!(
            fastdtw(&bad, &a, 1),
            Err(DtwError::NonFinite {
                which: "a",
                index: 0
            })
        ));
    }

    #[test]
    fn relative_subtracts_first() {
        let t = relative_trajectory(&[[1.0, 2.0, 3.0], [1.5, 2.0, 2.0]]);
        assert_eq!(t, vec![[0.0, 0.0, 0.0], [0.5, 0.0, -1.0]]);
    }

    #[test]
    fn rejection_rule() {
        let params = RejectionParams {
            k_success: 2,
            k_failure: 1,
            tau: 0.02,
            radius: 1,
        };
        let base = line(&[0.0, 0.1, 0.2, 0.3]);
        let near = line(&[0.0, 0.1, 0.2, 0.31]); // normalised distance 0.0025
        let far = line(&[0.0, 0.2, 0.4, 0.6]);
        let third = line(&[0.0, -0.2, -0.4, -0.6]);
        let cands = vec![
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Success,
                trajectory: base.clone(),
            },
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Success,
                trajectory: near,
            },
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Success,
                trajectory: far,
            },
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Success,
                trajectory: third.clone(),
            },
            Candidate {
                task: "t1".into(),
                outcome: OutcomePool::Success,
                trajectory: base.clone(),
            },
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Failure,
                trajectory: base,
            },
            Candidate {
                task: "t0".into(),
                outcome: OutcomePool::Failure,
                trajectory: third,
            },
        ];
        let ds = run_active_rejection(params, &cands).unwrap();
        assert_eq!(ds[0], Decision::Accepted { min_distance: None });
        assert!(matches!(ds[1], Decision::TooClose { nearest: 0, .. }));
        assert!(matches!(ds[2], Decision::Accepted { min_distance: Some(d) } if d >= 0.02));
        assert_eq!(ds[3], Decision::PoolFull);
        assert!(ds[4].is_accepted(), "pools are per task");
        assert!(ds[5].is_accepted(), "pools are per outcome");
        assert_eq!(ds[6], Decision::PoolFull);
    }
}
