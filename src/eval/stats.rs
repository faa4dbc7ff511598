//! Seed statistics: mean, standard deviation, percentiles and seed-paired t-tests.

use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

/// Arithmetic mean; NaN for no values.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.iter().sum::<f64>() / v.len() as f64
}

/// Sample standard deviation (n − 1); 0 for fewer than two values.
pub fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Linearly interpolated percentile, `p` in [0, 100].
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    crate::conformal::linear_quantile(&s, p / 100.0)
}

/// Result of a two-sided seed-paired t-test of `other − baseline`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedTest {
    /// Number of pairs.
    pub n: usize,
    /// Mean of `other − baseline`.
    pub mean_diff: f64,
    /// The t statistic.
    pub t: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// Two-sided paired t-test. Identical pairs give p = 1; a constant non-zero difference gives p = 0.
pub fn paired_t_test(other: &[f64], baseline: &[f64]) -> Option<PairedTest> {
    let n = other.len().min(baseline.len());
    if n < 2 {
        return None;
    }
    let d: Vec<f64> = other.iter().zip(baseline).map(|(a, b)| a - b).collect();
    let m = mean(&d);
    let sd = std_dev(&d);
    if sd == 0.0 {
        let (t, p) = if m == 0.0 {
            (0.0, 1.0)
        } else {
            (f64::INFINITY.copysign(m), 0.0)
        };
        return Some(PairedTest {
            n,
            mean_diff: m,
            t,
            p,
        });
    }
    let t = m / (sd / (n as f64).sqrt());
    let dist = StudentsT::new(0.0, 1.0, (n - 1) as f64).ok()?;
    let p = (2.0 * (1.0 - dist.cdf(t.abs()))).clamp(0.0, 1.0);
    Some(PairedTest {
        n,
        mean_diff: m,
        t,
        p,
    })
}

/// Bonferroni significance: p·m < level.
pub fn bonferroni_significant(p: f64, tests: usize, level: f64) -> bool {
    p * (tests.max(1) as f64) < level
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_test_hand_case() {
        // d = [1, 2, 3]: mean 2, sd 1, t = 2/(1/√3) = 3.4641, df 2 → two-sided p = 0.07418.
        let r = paired_t_test(&[2.0, 4.0, 6.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((r.t - 3.464_101_6).abs() < 1e-6);
        assert!((r.p - 0.074_180).abs() < 1e-4, "{}", r.p);
        assert_eq!(paired_t_test(&[1.0, 1.0], &[1.0, 1.0]).unwrap().p, 1.0);
        assert!(bonferroni_significant(0.004, 12, 0.05));
        assert!(!bonferroni_significant(0.005, 12, 0.05));
    }

    #[test]
    fn percentiles() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&v, 50.0), 3.0);
        assert!((percentile(&v, 10.0) - 1.4).abs() < 1e-12);
        assert!((std_dev(&[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-12);
    }
}
