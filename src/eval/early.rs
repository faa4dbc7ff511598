//! Early warning and the progress-proxy check. Pure functions over score curves that are
//! already cut to their horizon ([`super::horizon`]).
//!
//! - [`early_warning_auc`]: the threshold-sweep ROC-AUC of max over the first k inferences,
//!   for k = 1 … k_max: how early the score separates failures from successes.
//! - [`mean_lead`]: how many inferences before its horizon a true failure is flagged.
//! - [`progress_proxy`]: among successes only, the within-task Spearman correlation between
//!   the score and the success's length. A strong positive value means the probe reads "not
//!   done yet" (time left to the goal) rather than "failing".

use std::collections::BTreeMap;

use super::{average_ranks, threshold_auc};

/// ROC-AUC of max over the first min(k, len) points of each curve, for k = 1 ..= `k_max`.
pub fn early_warning_auc(curves: &[&[f32]], failure: &[bool], k_max: usize) -> Vec<f64> {
    // Running maxima, held at the last value past a curve's end.
    let prefix: Vec<Vec<f64>> = curves
        .iter()
        .map(|c| {
            c.iter()
                .scan(f64::NEG_INFINITY, |m, &v| {
                    *m = m.max(v as f64);
                    Some(*m)
                })
                .collect()
        })
        .collect();
    (1..=k_max)
        .map(|k| {
            let scores: Vec<f64> = prefix
                .iter()
                .map(|p| {
                    p.get(k - 1)
                        .or(p.last())
                        .copied()
                        .unwrap_or(f64::NEG_INFINITY)
                })
                .collect();
            threshold_auc(&scores, failure)
        })
        .collect()
}

/// Mean over flagged true failures of `horizon − (flag + 1)`: the inferences left before the
/// horizon when the alarm came (0 = flagged at the last scored inference). `None` when no
/// failure was flagged.
pub fn mean_lead(failure: &[bool], flags: &[Option<usize>], horizon: &[usize]) -> Option<f64> {
    let leads: Vec<f64> = failure
        .iter()
        .zip(flags)
        .zip(horizon)
        .filter_map(|((&y, f), &h)| match (y, f) {
            (true, Some(t)) => Some(h.saturating_sub(t + 1) as f64),
            _ => None,
        })
        .collect();
    (!leads.is_empty()).then(|| leads.iter().sum::<f64>() / leads.len() as f64)
}

/// Fewest successes of a task for its Spearman correlation to count.
pub const MIN_SUCCESSES_PER_TASK: usize = 3;

/// The within-task Spearman correlation between `score` and `length` over the successes
/// (`failure` false), averaged over tasks weighted by their number of successes. Tasks with
/// fewer than [`MIN_SUCCESSES_PER_TASK`] successes, or with constant scores or lengths, do
/// not count. `None` when no task counts.
pub fn progress_proxy(
    tasks: &[&str],
    failure: &[bool],
    score: &[f64],
    length: &[usize],
) -> Option<f64> {
    let mut by_task: BTreeMap<&str, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    for i in 0..tasks.len() {
        if !failure[i] {
            let e = by_task.entry(tasks[i]).or_default();
            e.0.push(score[i]);
            e.1.push(length[i] as f64);
        }
    }
    let (mut sum, mut weight) = (0.0, 0.0);
    for (s, l) in by_task.values() {
        if s.len() < MIN_SUCCESSES_PER_TASK {
            continue;
        }
        if let Some(rho) = spearman(s, l) {
            sum += rho * s.len() as f64;
            weight += s.len() as f64;
        }
    }
    (weight > 0.0).then(|| sum / weight)
}

/// Spearman's ρ (Pearson on average ranks); `None` when either side is constant.
pub fn spearman(x: &[f64], y: &[f64]) -> Option<f64> {
    pearson(&average_ranks(x), &average_ranks(y))
}

fn pearson(x: &[f64], y: &[f64]) -> Option<f64> {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn early_warning_hand_case() {
        // Failures rise from the 2nd inference on; successes stay flat.
        let f1 = [0.0f32, 1.0, 2.0];
        let f2 = [0.0f32, 0.9, 0.9];
        let s1 = [0.0f32, 0.1, 0.2];
        let s2 = [0.0f32, 0.0];
        let curves: Vec<&[f32]> = vec![&f1, &f2, &s1, &s2];
        let failure = [true, true, false, false];
        let auc = early_warning_auc(&curves, &failure, 3);
        // k = 1: every score 0 → ties → 0.5; k = 2: failures 1.0, 0.9 above 0.1, 0 → 1.
        assert_eq!(auc, vec![0.5, 1.0, 1.0]);
    }

    #[test]
    fn lead_counts_inferences_left_before_the_horizon() {
        let failure = [true, true, true, false];
        let flags = [Some(2), None, Some(9), Some(0)];
        let horizon = [10, 10, 10, 10];
        // (10 − 3) and (10 − 10) over the two flagged failures.
        assert_eq!(mean_lead(&failure, &flags, &horizon), Some(3.5));
        assert_eq!(mean_lead(&[true], &[None], &[5]), None);
    }

    #[test]
    fn spearman_hand_cases() {
        assert_eq!(spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]), Some(1.0));
        assert_eq!(spearman(&[3.0, 2.0, 1.0], &[10.0, 20.0, 30.0]), Some(-1.0));
        assert_eq!(spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        // Ties share ranks: x ranks [1.5, 1.5, 3], y ranks [1, 2, 3] → ρ = √3/2.
        let r = spearman(&[1.0, 1.0, 5.0], &[1.0, 2.0, 3.0]).unwrap();
        assert!((r - 3f64.sqrt() / 2.0).abs() < 1e-12, "{r}");
    }

    #[test]
    fn progress_proxy_is_within_task_over_successes() {
        // Task a: score rises with length (ρ = 1, 3 successes); task b: falls (ρ = −1, 4
        // successes); the failure and task c (2 successes) do not count.
        let tasks = ["a", "a", "a", "b", "b", "b", "b", "a", "c", "c"];
        let failure = [
            false, false, false, false, false, false, false, true, false, false,
        ];
        let score = [1.0, 2.0, 3.0, 4.0, 3.0, 2.0, 1.0, 99.0, 1.0, 2.0];
        let length = [10, 20, 30, 10, 20, 30, 40, 1, 5, 6];
        let rho = progress_proxy(&tasks, &failure, &score, &length).unwrap();
        assert!((rho - (3.0 - 4.0) / 7.0).abs() < 1e-12, "{rho}");
        assert_eq!(progress_proxy(&["a"], &[false], &[1.0], &[3]), None);
    }
}
