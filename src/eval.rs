//! Detection metrics (failure is the positive class), α-sweep ROC-AUC, threshold-sweep ROC-AUC,
//! PR curves and seed statistics, SAFE's matched horizon ([`horizon`]) and early warning
//! ([`early`]). Pure functions; the experiment driver is [`experiment`].

#![warn(missing_docs)]

pub mod early;
pub mod experiment;
pub mod horizon;
pub mod stats;

use serde::Serialize;

/// The α grid of the paper.
pub const ALPHA_GRID: [f64; 15] = [
    0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9,
];

/// The nine α values of α-marginal F1 and the full-curve α-sweep ROC-AUC.
pub const MARGINAL_ALPHAS: [f64; 9] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];

/// Whether two α values are the same grid point.
pub fn same_alpha(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// Metrics of one detector at one α on one evaluation set.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlphaMetrics {
    /// The miscoverage level α.
    pub alpha: f64,
    /// True positives: failures flagged.
    pub tp: usize,
    /// False positives: successes flagged.
    pub fp: usize,
    /// True negatives: successes not flagged.
    pub tn: usize,
    /// False negatives: failures not flagged.
    #[serde(rename = "fn")]
    pub fn_: usize,
    /// TP/(TP+FN), 0 without failures.
    pub tpr: f64,
    /// FP/(FP+TN), 0 without successes.
    pub fpr: f64,
    /// TP/(TP+FP), 0 when nothing is flagged.
    pub precision: f64,
    /// 2TP/(2TP+FP+FN), 0 when that is 0/0.
    pub f1: f64,
    /// (TPR + TNR)/2.
    pub bal_acc: f64,
    /// Mean over true failures of (first flag step + 1)/T; an undetected failure counts 1.
    pub det_time: f64,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 { 0.0 } else { a as f64 / b as f64 }
}

/// Metrics from per-rollout labels (`true` = failure), first-flag steps and lengths.
pub fn alpha_metrics(
    alpha: f64,
    failure: &[bool],
    flags: &[Option<usize>],
    steps: &[usize],
) -> AlphaMetrics {
    let (mut tp, mut fp, mut tn, mut fn_) = (0, 0, 0, 0);
    let mut det_sum = 0.0;
    for ((&y, flag), &t_n) in failure.iter().zip(flags).zip(steps) {
        match (y, flag) {
            (true, Some(t)) => {
                tp += 1;
                det_sum += ((t + 1) as f64 / t_n.max(1) as f64).min(1.0);
            }
            (true, None) => {
                fn_ += 1;
                det_sum += 1.0;
            }
            (false, Some(_)) => fp += 1,
            (false, None) => tn += 1,
        }
    }
    let tpr = ratio(tp, tp + fn_);
    let fpr = ratio(fp, fp + tn);
    let positives = tp + fn_;
    let negatives = fp + tn;
    let bal_acc = match (positives, negatives) {
        (0, 0) => 0.0,
        (0, _) => 1.0 - fpr,
        (_, 0) => tpr,
        _ => 0.5 * (tpr + 1.0 - fpr),
    };
    AlphaMetrics {
        alpha,
        tp,
        fp,
        tn,
        fn_,
        tpr,
        fpr,
        precision: ratio(tp, tp + fp),
        f1: ratio(2 * tp, 2 * tp + fp + fn_),
        bal_acc,
        det_time: if positives == 0 {
            0.0
        } else {
            det_sum / positives as f64
        },
    }
}

/// The paper's α-sweep ROC-AUC: trapezoid area under the (FPR, TPR) points sorted by FPR (ties by TPR),
/// with no (0,0) or (1,1) anchors. Fewer than two points give 0.
pub fn alpha_sweep_auc(points: &[(f64, f64)]) -> f64 {
    let mut p = points.to_vec();
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    // `+ 0.0` turns the empty sum's −0 into +0.
    p.windows(2)
        .map(|w| (w[1].0 - w[0].0) * (w[0].1 + w[1].1) * 0.5)
        .sum::<f64>()
        + 0.0
}

/// Cumulative α-sweep ROC-AUC: entry k uses the rows up to and including k (rows in α order).
pub fn cumulative_auc(rows: &[AlphaMetrics]) -> Vec<f64> {
    (0..rows.len())
        .map(|k| {
            let pts: Vec<(f64, f64)> = rows[..=k].iter().map(|r| (r.fpr, r.tpr)).collect();
            alpha_sweep_auc(&pts)
        })
        .collect()
}

/// Rows whose α is in `alphas`.
pub fn select_alphas<'a>(rows: &'a [AlphaMetrics], alphas: &[f64]) -> Vec<&'a AlphaMetrics> {
    rows.iter()
        .filter(|r| alphas.iter().any(|&a| same_alpha(a, r.alpha)))
        .collect()
}

/// α-marginal F1: the mean F1 over [`MARGINAL_ALPHAS`] present in `rows`.
pub fn alpha_marginal_f1(rows: &[AlphaMetrics]) -> f64 {
    let sel = select_alphas(rows, &MARGINAL_ALPHAS);
    if sel.is_empty() {
        return 0.0;
    }
    sel.iter().map(|r| r.f1).sum::<f64>() / sel.len() as f64
}

/// Full-curve α-sweep ROC-AUC over [`MARGINAL_ALPHAS`] (Table 1).
pub fn full_curve_auc(rows: &[AlphaMetrics]) -> f64 {
    let pts: Vec<(f64, f64)> = select_alphas(rows, &MARGINAL_ALPHAS)
        .iter()
        .map(|r| (r.fpr, r.tpr))
        .collect();
    alpha_sweep_auc(&pts)
}

/// SAFE's threshold-sweep ROC-AUC of per-rollout scores (Mann–Whitney, ties count ½).
/// Returns 0.5 when one class is empty.
pub fn threshold_auc(scores: &[f64], failure: &[bool]) -> f64 {
    let n_pos = failure.iter().filter(|&&y| y).count();
    let n_neg = failure.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return 0.5;
    }
    let rank_sum_pos: f64 = average_ranks(scores)
        .iter()
        .zip(failure)
        .filter(|&(_, &y)| y)
        .map(|(r, _)| r)
        .sum();
    let u = rank_sum_pos - (n_pos * (n_pos + 1)) as f64 / 2.0;
    u / (n_pos as f64 * n_neg as f64)
}

/// Average ranks (1-based; tied values share the mean of their ranks). Ranks are whole or
/// half numbers, so sums of them are exact.
pub fn average_ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut out = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for &k in &idx[i..=j] {
            out[k] = r;
        }
        i = j + 1;
    }
    out
}

/// Precision–recall points of the threshold sweep (highest threshold first), one per distinct score.
pub fn pr_curve(scores: &[f64], failure: &[bool]) -> Vec<(f64, f64)> {
    let n_pos = failure.iter().filter(|&&y| y).count();
    if n_pos == 0 {
        return Vec::new();
    }
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut out = Vec::new();
    let mut i = 0;
    while i < idx.len() {
        let s = scores[idx[i]];
        while i < idx.len() && scores[idx[i]] == s {
            if failure[idx[i]] {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
        out.push((tp as f64 / n_pos as f64, tp as f64 / (tp + fp) as f64));
    }
    out
}

/// Interpolated precision (max precision at recall ≥ r) on a recall grid.
pub fn pr_on_grid(curve: &[(f64, f64)], recall_grid: &[f64]) -> Vec<f64> {
    recall_grid
        .iter()
        .map(|&r| {
            curve
                .iter()
                .filter(|p| p.0 >= r - 1e-12)
                .map(|p| p.1)
                .fold(0.0, f64::max)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_confusion() {
        // failures: r0 flagged at t=1 of 4, r1 missed; successes: r2 flagged, r3, r4 clear.
        let failure = [true, true, false, false, false];
        let flags = [Some(1), None, Some(0), None, None];
        let steps = [4, 4, 4, 4, 4];
        let m = alpha_metrics(0.1, &failure, &flags, &steps);
        assert_eq!((m.tp, m.fp, m.tn, m.fn_), (1, 1, 2, 1));
        assert!((m.tpr - 0.5).abs() < 1e-12);
        assert!((m.fpr - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.precision - 0.5).abs() < 1e-12);
        assert!((m.f1 - 2.0 / 4.0).abs() < 1e-12);
        assert!((m.bal_acc - 0.5 * (0.5 + 2.0 / 3.0)).abs() < 1e-12);
        // (1+1)/4 = 0.5 for the detected failure, 1 for the missed one.
        assert!((m.det_time - 0.75).abs() < 1e-12);
    }

    #[test]
    fn always_guess_failure() {
        // p = 3/10 failures; every rollout flagged at its first step.
        let failure: Vec<bool> = (0..10).map(|i| i < 3).collect();
        let flags = vec![Some(0); 10];
        let steps = vec![5; 10];
        let rows: Vec<AlphaMetrics> = ALPHA_GRID
            .iter()
            .map(|&a| alpha_metrics(a, &failure, &flags, &steps))
            .collect();
        let p = 0.3;
        assert!((rows[0].f1 - 2.0 * p / (1.0 + p)).abs() < 1e-12);
        assert!((alpha_marginal_f1(&rows) - 2.0 * p / (1.0 + p)).abs() < 1e-12);
        assert_eq!(full_curve_auc(&rows), 0.0);
        assert!(cumulative_auc(&rows).iter().all(|&a| a == 0.0));
        assert!((rows[0].det_time - 0.2).abs() < 1e-12);
    }

    /// The paper's Sim-π0 C1 F1 column over the α grid: α-marginal F1 over the nine α ∈ {0.1, …, 0.9}
    /// is Table 1's 0.7132.
    #[test]
    fn marginal_f1_reproduces_table_1() {
        let f1 = [
            0.880, 0.845, 0.807, 0.786, 0.769, 0.755, 0.736, 0.729, 0.724, 0.715, 0.704, 0.689,
            0.676, 0.662, 0.652,
        ];
        let rows: Vec<AlphaMetrics> = ALPHA_GRID
            .iter()
            .zip(f1)
            .map(|(&alpha, f1)| AlphaMetrics {
                alpha,
                tp: 0,
                fp: 0,
                tn: 0,
                fn_: 0,
                tpr: 0.0,
                fpr: 0.0,
                precision: 0.0,
                f1,
                bal_acc: 0.0,
                det_time: 0.0,
            })
            .collect();
        assert!((alpha_marginal_f1(&rows) - 0.7132).abs() < 5e-5);
    }

    #[test]
    fn never_flag() {
        let failure = [true, false, false];
        let m = alpha_metrics(0.5, &failure, &[None, None, None], &[3, 3, 3]);
        assert_eq!((m.tp, m.fp, m.tn, m.fn_), (0, 0, 2, 1));
        assert_eq!((m.precision, m.f1, m.tpr, m.fpr), (0.0, 0.0, 0.0, 0.0));
        assert_eq!(m.bal_acc, 0.5);
        assert_eq!(m.det_time, 1.0);
    }

    #[test]
    fn alpha_sweep_auc_hand_case() {
        // Points (0.1,0.5), (0.5,0.9), (0.2,0.6) → sorted; areas 0.1·0.55 + 0.3·0.75 = 0.28.
        let auc = alpha_sweep_auc(&[(0.1, 0.5), (0.5, 0.9), (0.2, 0.6)]);
        assert!((auc - 0.28).abs() < 1e-12);
        assert_eq!(alpha_sweep_auc(&[(0.3, 0.9)]), 0.0);
        let rows: Vec<AlphaMetrics> = [(0.1, 0.5), (0.2, 0.6), (0.5, 0.9)]
            .iter()
            .enumerate()
            .map(|(i, &(fpr, tpr))| AlphaMetrics {
                alpha: MARGINAL_ALPHAS[i],
                tp: 0,
                fp: 0,
                tn: 0,
                fn_: 0,
                tpr,
                fpr,
                precision: 0.0,
                f1: 0.0,
                bal_acc: 0.0,
                det_time: 0.0,
            })
            .collect();
        let cum = cumulative_auc(&rows);
        assert_eq!(cum[0], 0.0);
        assert!((cum[1] - 0.1 * 0.55).abs() < 1e-12);
        assert!((cum[2] - 0.28).abs() < 1e-12);
    }

    #[test]
    fn threshold_auc_cases() {
        let failure = [false, false, true, true];
        assert_eq!(threshold_auc(&[0.1, 0.2, 0.8, 0.9], &failure), 1.0);
        assert_eq!(threshold_auc(&[0.9, 0.8, 0.2, 0.1], &failure), 0.0);
        assert_eq!(threshold_auc(&[0.5; 4], &failure), 0.5);
        // One inversion out of four pairs.
        assert!((threshold_auc(&[0.1, 0.85, 0.8, 0.9], &failure) - 0.75).abs() < 1e-12);
    }

    #[test]
    fn pr_curve_hand_case() {
        let failure = [true, false, true, false];
        let curve = pr_curve(&[0.9, 0.8, 0.7, 0.1], &failure);
        assert_eq!(
            curve,
            vec![(0.5, 1.0), (0.5, 0.5), (1.0, 2.0 / 3.0), (1.0, 0.5)]
        );
        assert_eq!(
            pr_on_grid(&curve, &[0.0, 0.5, 0.75, 1.0]),
            vec![1.0, 1.0, 2.0 / 3.0, 2.0 / 3.0]
        );
    }
}
