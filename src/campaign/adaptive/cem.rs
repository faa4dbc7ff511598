//! The proposal distribution of an adaptive search: the cross-entropy method over a mixture of
//! families (pure; `docs/adaptive.md`).
//!
//! The state is, per family, a weight and a diagonal Gaussian over the family's unit cube.
//! Round 0 draws every point uniformly (a family uniformly, then each coordinate). Later rounds
//! draw a fraction [`EXPLORE`] of their points uniformly too, and the rest from the mixture:
//! a family by weight, then each coordinate from its Gaussian, redrawn while outside [0, 1]
//! (clamped after [`MAX_REDRAWS`]). After each round the elite, the top [`ELITE_FRACTION`] of
//! every point scored so far by detector error, pulls the state toward itself with smoothing
//! [`SMOOTHING`]: the weights toward the elite's family shares (each family counted once more,
//! so none reaches 0), a family's mean and spread toward those of its elite points (with at
//! least 2 of them; spread floored at [`MIN_STD`]). `strategy = "random"` draws every round
//! as round 0. Draws come from a ChaCha8 stream seeded by (seed, round) only.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Share of a later round's points drawn uniformly.
pub const EXPLORE: f64 = 0.2;
/// Share of the scored points that form the elite.
pub const ELITE_FRACTION: f64 = 0.3;
/// Weight of the elite in each update.
pub const SMOOTHING: f64 = 0.7;
/// Smallest spread of a coordinate (unit cube).
pub const MIN_STD: f64 = 0.05;
/// Redraws of a Gaussian coordinate outside [0, 1] before clamping.
pub const MAX_REDRAWS: usize = 16;

/// One draw: a family (index into the space) and unit coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// Index of the family in the search space.
    pub family: usize,
    /// Unit coordinates, one per parameter.
    pub unit: Vec<f64>,
    /// Drawn uniformly (round 0, `random`, or exploration) rather than from the mixture.
    pub uniform: bool,
}

/// A scored point for the update.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// Index of the family in the search space.
    pub family: usize,
    /// Its unit coordinates.
    pub unit: Vec<f64>,
    /// Its detector error in [0, 1].
    pub error: f64,
}

/// The mixture: per family a weight, a mean and a spread per coordinate.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Mixture {
    /// Family weights, summing to 1.
    pub weights: Vec<f64>,
    /// Per family, the mean of each coordinate.
    pub mean: Vec<Vec<f64>>,
    /// Per family, the spread of each coordinate.
    pub std: Vec<Vec<f64>>,
}

impl Mixture {
    /// The starting state for families of these dimensions: equal weights, centred, wide.
    pub fn new(dims: &[usize]) -> Mixture {
        let n = dims.len().max(1) as f64;
        Mixture {
            weights: vec![1.0 / n; dims.len()],
            mean: dims.iter().map(|&d| vec![0.5; d]).collect(),
            std: dims.iter().map(|&d| vec![0.5; d]).collect(),
        }
    }

    fn dims(&self) -> Vec<usize> {
        self.mean.iter().map(Vec::len).collect()
    }

    /// Draws `n` points for `round`; `adaptive` false (or round 0) draws them all uniformly.
    pub fn draw(&self, seed: u64, round: usize, n: usize, adaptive: bool) -> Vec<Draw> {
        let mut rng = ChaCha8Rng::seed_from_u64(crate::hash::episode_seed(seed, 0xADA7, round));
        let dims = self.dims();
        (0..n)
            .map(|_| {
                let uniform = !adaptive || round == 0 || rng.gen_bool(EXPLORE);
                if uniform || dims.is_empty() {
                    let family = rng.gen_range(0..dims.len().max(1));
                    let unit = (0..dims.get(family).copied().unwrap_or(0))
                        .map(|_| rng.r#gen::<f64>())
                        .collect();
                    return Draw {
                        family,
                        unit,
                        uniform: true,
                    };
                }
                let family = pick(&self.weights, rng.r#gen::<f64>());
                let unit = self.mean[family]
                    .iter()
                    .zip(&self.std[family])
                    .map(|(&m, &s)| truncated_normal(&mut rng, m, s))
                    .collect();
                Draw {
                    family,
                    unit,
                    uniform: false,
                }
            })
            .collect()
    }

    /// Moves the state toward the elite of `history` (every point scored so far).
    pub fn update(&mut self, history: &[Scored]) {
        if history.is_empty() {
            return;
        }
        let mut order: Vec<usize> = (0..history.len()).collect();
        // Highest error first; ties keep the proposal order.
        order.sort_by(|&a, &b| {
            history[b]
                .error
                .total_cmp(&history[a].error)
                .then(a.cmp(&b))
        });
        let k = ((history.len() as f64 * ELITE_FRACTION).ceil() as usize).clamp(1, history.len());
        let elite: Vec<&Scored> = order[..k].iter().map(|&i| &history[i]).collect();
        let families = self.weights.len();
        let total = (elite.len() + families) as f64;
        for f in 0..families {
            let members: Vec<&&Scored> = elite.iter().filter(|s| s.family == f).collect();
            let share = (members.len() + 1) as f64 / total;
            self.weights[f] = (1.0 - SMOOTHING) * self.weights[f] + SMOOTHING * share;
            if members.len() < 2 {
                continue;
            }
            for j in 0..self.mean[f].len() {
                let xs: Vec<f64> = members.iter().map(|s| s.unit[j]).collect();
                let m = xs.iter().sum::<f64>() / xs.len() as f64;
                let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64;
                self.mean[f][j] = (1.0 - SMOOTHING) * self.mean[f][j] + SMOOTHING * m;
                let s = (1.0 - SMOOTHING) * self.std[f][j] + SMOOTHING * var.sqrt();
                self.std[f][j] = s.max(MIN_STD);
            }
        }
        let sum: f64 = self.weights.iter().sum();
        if sum > 0.0 {
            self.weights.iter_mut().for_each(|w| *w /= sum);
        }
    }
}

/// The index whose cumulative weight first exceeds `u` in [0, 1).
fn pick(weights: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, w) in weights.iter().enumerate() {
        acc += w;
        if u < acc {
            return i;
        }
    }
    weights.len().saturating_sub(1)
}

fn truncated_normal(rng: &mut ChaCha8Rng, mean: f64, std: f64) -> f64 {
    for _ in 0..MAX_REDRAWS {
        let z: f64 = StandardNormal.sample(rng);
        let x = mean + std * z;
        if (0.0..=1.0).contains(&x) {
            return x;
        }
    }
    mean.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_seeded_by_seed_and_round_only() {
        let m = Mixture::new(&[4, 3, 1]);
        assert_eq!(m.draw(7, 2, 20, true), m.draw(7, 2, 20, true));
        assert_ne!(m.draw(7, 2, 20, true), m.draw(8, 2, 20, true));
        assert_ne!(m.draw(7, 2, 20, true), m.draw(7, 3, 20, true));
        // Round 0 of an adaptive search is the random strategy's round 0.
        assert_eq!(m.draw(7, 0, 20, true), m.draw(7, 0, 20, false));
        for d in m.draw(7, 1, 50, true) {
            assert!(d.unit.iter().all(|u| (0.0..=1.0).contains(u)));
            assert_eq!(d.unit.len(), [4, 3, 1][d.family]);
        }
    }

    #[test]
    fn the_update_moves_weight_and_mean_toward_high_error() {
        let mut m = Mixture::new(&[1, 1]);
        // Family 1 errs near 0.9; family 0 never does.
        let history: Vec<Scored> = (0..40)
            .map(|i| {
                let family = i % 2;
                let x = (i as f64 * 0.618).fract();
                let error = if family == 1 {
                    (1.0 - (x - 0.9).abs() * 3.0).max(0.0)
                } else {
                    0.0
                };
                Scored {
                    family,
                    unit: vec![x],
                    error,
                }
            })
            .collect();
        for _ in 0..3 {
            m.update(&history);
        }
        // 8 of the 12 elite points are family 1 (the other 4 are ties at 0): share 9/14.
        assert!(m.weights[1] > 0.65, "{:?}", m.weights);
        assert!((m.mean[1][0] - 0.9).abs() < 0.15, "{:?}", m.mean);
        assert!(m.std[1][0] >= MIN_STD && m.std[1][0] < 0.3, "{:?}", m.std);
        let sum: f64 = m.weights.iter().sum();
        assert!((sum - 1.0).abs() < 1e-12);
        // Adaptive draws now favour family 1; random draws do not.
        let favoured = |d: &[Draw]| d.iter().filter(|d| d.family == 1).count();
        assert!(favoured(&m.draw(1, 1, 200, true)) > 115);
        assert!(favoured(&m.draw(1, 1, 200, false)) < 130);
    }
}
