//! Functional conformal prediction (SPEC §5): time-varying thresholds δ_t = μ_t + q·σ_t calibrated on
//! the score curves of successful calibration rollouts. Pure functions over data.

#![warn(missing_docs)]

use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// How q is taken from the nonconformity scores R of split B.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuantileRule {
    /// SAFE's variant: the linearly interpolated (1−α) quantile of R (numpy's default).
    #[default]
    Safe,
    /// The finite-sample conformal rank: the ⌈(n+1)(1−α)⌉-th smallest R, +∞ if that exceeds n.
    FiniteSample,
}

/// Errors of calibration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FcpError {
    /// Fewer than two calibration curves.
    #[error("functional CP needs at least 2 successful calibration curves, got {got}")]
    TooFewCurves {
        /// How many were given.
        got: usize,
    },
    /// α outside (0, 1).
    #[error("alpha {alpha} is outside (0, 1)")]
    BadAlpha {
        /// The α given.
        alpha: f64,
    },
    /// The curves differ in length.
    #[error("curve {index} has length {len}, the others {expected}")]
    Ragged {
        /// The curve's index.
        index: usize,
        /// Its length.
        len: usize,
        /// The first curve's length.
        expected: usize,
    },
    /// A curve has no points.
    #[error("calibration curve {index} is empty")]
    EmptyCurve {
        /// The curve's index.
        index: usize,
    },
}

/// A calibrated one-sided band. Beyond the calibrated length the last value is repeated.
#[derive(Debug, Clone, PartialEq)]
pub struct Threshold {
    /// The miscoverage level α it was calibrated at.
    pub alpha: f64,
    /// Mean calibration score at each step.
    pub mu: Vec<f64>,
    /// Modulation (spread) of the calibration scores at each step.
    pub sigma: Vec<f64>,
    /// The conformal quantile: the band is `mu + q · sigma`.
    pub q: f64,
}

impl Threshold {
    /// δ_t.
    pub fn at(&self, t: usize) -> f64 {
        if self.mu.is_empty() {
            return self.q;
        }
        let i = t.min(self.mu.len() - 1);
        if self.q.is_infinite() {
            return self.q;
        }
        self.mu[i] + self.q * self.sigma[i]
    }

    /// A threshold that flags every rollout at its first step.
    pub fn always_flag(alpha: f64) -> Threshold {
        Threshold {
            alpha,
            mu: Vec::new(),
            sigma: Vec::new(),
            q: f64::NEG_INFINITY,
        }
    }

    /// A threshold that never flags.
    pub fn never_flag(alpha: f64) -> Threshold {
        Threshold {
            alpha,
            mu: Vec::new(),
            sigma: Vec::new(),
            q: f64::INFINITY,
        }
    }

    /// The first step t with s_t ≥ δ_t, if any.
    pub fn first_flag(&self, curve: &[f32]) -> Option<usize> {
        curve
            .iter()
            .enumerate()
            .find(|&(t, &s)| s as f64 >= self.at(t))
            .map(|(t, _)| t)
    }
}

/// Pads curves to a common length by repeating their last value.
pub fn pad_curves(curves: &[&[f32]]) -> Result<Vec<Vec<f64>>, FcpError> {
    let len = curves.iter().map(|c| c.len()).max().unwrap_or(0);
    curves
        .iter()
        .enumerate()
        .map(|(index, c)| {
            let last = *c.last().ok_or(FcpError::EmptyCurve { index })?;
            Ok(c.iter()
                .chain(std::iter::repeat_n(&last, len - c.len()))
                .map(|&v| v as f64)
                .collect())
        })
        .collect()
}

/// Random 30/70-style split of `n` curves: `(A, B)` with |A| = round(frac·n) clamped to 1..n−1.
pub fn split_ab(n: usize, a_fraction: f64, rng: &mut impl Rng) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(rng);
    let m = ((a_fraction * n as f64).round() as usize).clamp(1, n.saturating_sub(1).max(1));
    let b = idx.split_off(m.min(n));
    (idx, b)
}

/// Calibrates one threshold from padded curves of split A (band) and split B (scores).
pub fn calibrate(
    a: &[Vec<f64>],
    b: &[Vec<f64>],
    alpha: f64,
    rule: QuantileRule,
) -> Result<Threshold, FcpError> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(FcpError::BadAlpha { alpha });
    }
    if a.is_empty() || b.is_empty() {
        return Err(FcpError::TooFewCurves {
            got: a.len() + b.len(),
        });
    }
    let len = a[0].len();
    if len == 0 {
        return Err(FcpError::EmptyCurve { index: 0 });
    }
    if let Some((index, c)) = a.iter().enumerate().find(|(_, c)| c.len() != len) {
        return Err(FcpError::Ragged {
            index,
            len: c.len(),
            expected: len,
        });
    }
    let m = a.len();
    let mu: Vec<f64> = (0..len)
        .map(|t| a.iter().map(|c| c[t]).sum::<f64>() / m as f64)
        .collect();
    // Alpha-max modulation: pointwise max deviation over the k curves of A with the smallest sup-deviation.
    let sup: Vec<f64> = a
        .iter()
        .map(|c| {
            c.iter()
                .zip(&mu)
                .map(|(y, u)| (y - u).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    let k = ((m + 1) as f64 * (1.0 - alpha)).ceil() as usize;
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&i, &j| sup[i].total_cmp(&sup[j]));
    let chosen = if k > m {
        &order[..]
    } else {
        &order[..k.max(1)]
    };
    let sigma: Vec<f64> = (0..len)
        .map(|t| {
            chosen
                .iter()
                .map(|&i| (a[i][t] - mu[t]).abs())
                .fold(0.0, f64::max)
                + 1e-8
        })
        .collect();
    let mut r: Vec<f64> = b
        .iter()
        .map(|c| {
            c.iter()
                .enumerate()
                .map(|(t, y)| {
                    let i = t.min(len - 1);
                    (y - mu[i]) / sigma[i]
                })
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    r.sort_by(f64::total_cmp);
    let q = match rule {
        QuantileRule::Safe => linear_quantile(&r, 1.0 - alpha),
        QuantileRule::FiniteSample => {
            let n = r.len();
            let rank = ((n + 1) as f64 * (1.0 - alpha)).ceil() as usize;
            if rank > n {
                f64::INFINITY
            } else {
                r[rank.max(1) - 1]
            }
        }
    };
    Ok(Threshold {
        alpha,
        mu,
        sigma,
        q,
    })
}

/// Linearly interpolated quantile of sorted data (numpy's default method).
pub fn linear_quantile(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// Calibrates thresholds for every α from success curves: pad, split A/B with `rng`, calibrate.
pub fn calibrate_grid(
    curves: &[&[f32]],
    alphas: &[f64],
    a_fraction: f64,
    rule: QuantileRule,
    rng: &mut impl Rng,
) -> Result<Vec<Threshold>, FcpError> {
    if curves.len() < 2 {
        return Err(FcpError::TooFewCurves { got: curves.len() });
    }
    let padded = pad_curves(curves)?;
    let (ia, ib) = split_ab(padded.len(), a_fraction, rng);
    let a: Vec<Vec<f64>> = ia.iter().map(|&i| padded[i].clone()).collect();
    let b: Vec<Vec<f64>> = ib.iter().map(|&i| padded[i].clone()).collect();
    alphas
        .iter()
        .map(|&alpha| calibrate(&a, &b, alpha, rule))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// Exchangeable synthetic success curves: a random level plus a random slope plus noise.
    fn curves(rng: &mut ChaCha8Rng, n: usize, len: usize) -> Vec<Vec<f32>> {
        (0..n)
            .map(|_| {
                let level: f32 = StandardNormal.sample(rng);
                let slope: f32 = StandardNormal.sample(rng);
                (0..len)
                    .map(|t| {
                        let e: f32 = StandardNormal.sample(rng);
                        level + 0.1 * slope * t as f32 + 0.3 * e
                    })
                    .collect()
            })
            .collect()
    }

    /// Mean FPR over many seeds on held-out successes.
    fn mean_fpr(alpha: f64, rule: QuantileRule, seeds: u64, n_cal: usize, n_test: usize) -> f64 {
        let mut total = 0.0;
        for seed in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let cal = curves(&mut rng, n_cal, 20);
            let test = curves(&mut rng, n_test, 20);
            let cal_refs: Vec<&[f32]> = cal.iter().map(|c| c.as_slice()).collect();
            let thr = calibrate_grid(&cal_refs, &[alpha], 0.3, rule, &mut rng).unwrap();
            let flagged = test
                .iter()
                .filter(|c| thr[0].first_flag(c).is_some())
                .count();
            total += flagged as f64 / n_test as f64;
        }
        total / seeds as f64
    }

    /// Coverage: with n_B = 140 scoring curves and 400 held-out successes per seed, one seed's FPR has
    /// sd ≈ sqrt(α(1−α)/(n_B+2) + α(1−α)/400) ≤ 0.045 (the conditional-coverage Beta spread plus the
    /// binomial test noise); the mean of 200 seeds has sd ≤ 0.0032, so ±0.03 is about 9 sd, and the
    /// SAFE quantile's known bias is below 1/(n_B+1) ≈ 0.007.
    #[test]
    fn coverage_within_tolerance() {
        for alpha in [0.1, 0.2, 0.3] {
            for rule in [QuantileRule::Safe, QuantileRule::FiniteSample] {
                let fpr = mean_fpr(alpha, rule, 200, 200, 400);
                assert!(
                    (fpr - alpha).abs() <= 0.03,
                    "alpha {alpha} {rule:?}: mean FPR {fpr}"
                );
            }
        }
    }

    #[test]
    fn finite_sample_rank_is_conservative() {
        // With n_B = 7, α = 0.1 needs rank ⌈8·0.9⌉ = 8 > 7, so nothing is ever flagged.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cal = curves(&mut rng, 10, 5);
        let refs: Vec<&[f32]> = cal.iter().map(|c| c.as_slice()).collect();
        let thr = calibrate_grid(&refs, &[0.1], 0.3, QuantileRule::FiniteSample, &mut rng).unwrap();
        assert!(thr[0].q.is_infinite());
        assert_eq!(thr[0].first_flag(&[1e30, 1e30]), None);
    }

    #[test]
    fn extremes_flag_always_or_never() {
        let curve = [-1e9f32, 0.0, 5.0];
        assert_eq!(Threshold::always_flag(0.5).first_flag(&curve), Some(0));
        assert_eq!(Threshold::never_flag(0.5).first_flag(&curve), None);
        // Larger α never raises the threshold: flags at larger α are a superset.
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let cal = curves(&mut rng, 60, 10);
        let test = curves(&mut rng, 200, 10);
        let refs: Vec<&[f32]> = cal.iter().map(|c| c.as_slice()).collect();
        let alphas = [0.02, 0.1, 0.5, 0.9];
        let thr = calibrate_grid(&refs, &alphas, 0.3, QuantileRule::Safe, &mut rng).unwrap();
        let counts: Vec<usize> = thr
            .iter()
            .map(|th| test.iter().filter(|c| th.first_flag(c).is_some()).count())
            .collect();
        assert!(counts.windows(2).all(|w| w[0] <= w[1]), "{counts:?}");
        assert!(counts[3] > 150, "α = 0.9 flags most successes: {counts:?}");
        assert!(counts[0] < 30, "α = 0.02 flags few: {counts:?}");
    }

    #[test]
    fn hand_case() {
        // A = {[0,0],[2,2]} → μ = [1,1], sup-deviations 1 and 1, m = 2, α = 0.5 → k = ⌈1.5⌉ = 2, σ = 1 + 1e-8.
        let a = vec![vec![0.0, 0.0], vec![2.0, 2.0]];
        let b = vec![vec![1.0, 2.0], vec![1.0, 4.0], vec![0.0, 1.0]];
        let th = calibrate(&a, &b, 0.5, QuantileRule::Safe).unwrap();
        assert_eq!(th.mu, vec![1.0, 1.0]);
        // R = [1, 3, 0] (÷σ) → sorted [0,1,3], median 1.
        assert!((th.q - 1.0).abs() < 1e-6);
        assert!((th.at(0) - 2.0).abs() < 1e-6 && (th.at(99) - 2.0).abs() < 1e-6);
        assert_eq!(th.first_flag(&[1.5, 2.5]), Some(1));
        assert_eq!(th.first_flag(&[1.5, 1.9]), None);
        let fs = calibrate(&a, &b, 0.5, QuantileRule::FiniteSample).unwrap();
        // rank ⌈4·0.5⌉ = 2 → second smallest = 1.
        assert!((fs.q - 1.0).abs() < 1e-6);
    }

    #[test]
    fn padding_repeats_last_value() {
        let p = pad_curves(&[&[1.0, 2.0], &[3.0]]).unwrap();
        assert_eq!(p, vec![vec![1.0, 2.0], vec![3.0, 3.0]]);
        assert!(pad_curves(&[&[]]).is_err());
    }
}
