//! Early-warning curves and the diagnostics table: how soon each configuration separates
//! failures from successes, how far ahead of the horizon it alarms, and whether it reads
//! progress rather than failure.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::plots::{LinePlot, Series, write_line_plot};
use super::{Band, ReportError, summaries};
use crate::eval::experiment::{ExperimentResult, LEAD_ALPHA};
use crate::eval::stats::{mean, std_dev};

/// The longest early-warning curve over the summaries (k_max).
fn k_max(res: &ExperimentResult) -> usize {
    res.summaries
        .iter()
        .map(|s| s.early_auc.len())
        .max()
        .unwrap_or(0)
}

/// Per configuration, the early-warning band over seeds at k = 1 ..= k_max (a seed whose
/// curve is shorter holds its last value).
pub fn early_bands(res: &ExperimentResult, config: &str) -> Vec<Band> {
    let s = summaries(res, config);
    (0..k_max(res))
        .map(|k| {
            let v: Vec<f64> = s
                .iter()
                .filter_map(|x| x.early_auc.get(k).or(x.early_auc.last()).copied())
                .collect();
            Band::of(&v)
        })
        .collect()
}

/// `early_warning.csv`: `config,k,auc_mean,auc_p10,auc_p90`.
pub fn early_warning_csv(res: &ExperimentResult) -> String {
    let mut csv = String::from("config,k,auc_mean,auc_p10,auc_p90\n");
    for c in &res.configs {
        for (k, b) in early_bands(res, c).iter().enumerate() {
            let _ = writeln!(csv, "{c},{},{:.6},{:.6},{:.6}", k + 1, b.mean, b.p10, b.p90);
        }
    }
    csv
}

/// `early_warning.png` and `.svg`.
pub fn write_early_plot(res: &ExperimentResult, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let n = k_max(res);
    let x: Vec<f64> = (1..=n).map(|k| k as f64).collect();
    // Configurations sharing a probe (C1 and C3, C2 and C4) have one curve: draw it once.
    let mut series: Vec<Series> = Vec::new();
    for c in &res.configs {
        let band = early_bands(res, c);
        match series.iter_mut().find(|o| o.band == band) {
            Some(o) => o.name = format!("{} = {c}", o.name),
            None => series.push(Series {
                name: c.clone(),
                x: x.clone(),
                band,
            }),
        }
    }
    let plot = LinePlot {
        title: format!(
            "Early warning: ROC-AUC of max over the first k inferences ({} seeds)",
            res.seeds.len()
        ),
        x_label: "k (inferences)".into(),
        y_label: "threshold-sweep ROC-AUC".into(),
        x_range: (1.0, n.max(2) as f64),
        y_range: (0.0, 1.0),
        series,
    };
    write_line_plot(&plot, &dir.join("early_warning"))
}

fn pm_opt(v: &[Option<f64>]) -> String {
    let got: Vec<f64> = v.iter().flatten().copied().collect();
    if got.is_empty() {
        return "-".to_string();
    }
    let missing = v.len() - got.len();
    let tail = if missing > 0 {
        format!(" ({missing} seeds undefined)")
    } else {
        String::new()
    };
    format!("{:.3} ± {:.3}{tail}", mean(&got), std_dev(&got))
}

/// The diagnostics table of `summary.md`: early-warning ROC-AUC at a few k, the lead time at
/// α = 0.2 and the progress-proxy ρ, per configuration.
pub fn diagnostics_md(res: &ExperimentResult) -> String {
    let n = k_max(res);
    let ks: Vec<usize> = [1, 5, 10]
        .into_iter()
        .filter(|&k| k < n)
        .chain((n > 0).then_some(n))
        .collect();
    let mut md = format!(
        "Diagnostics (mean ± sd over seeds). Early warning: threshold-sweep ROC-AUC of max over \
         the first k inferences (`early_warning.csv`). Lead: at α = {LEAD_ALPHA}, inferences left \
         before the horizon when a true failure is flagged. Progress ρ: among evaluation \
         successes, the within-task Spearman correlation of the score with the success's length; \
         strongly positive means the probe reads \"not done yet\" rather than \"failing\".\n\n| Method |"
    );
    for k in &ks {
        let _ = write!(md, " AUC k = {k} |");
    }
    md.push_str(" Lead (inferences) | Progress ρ |\n|---|");
    for _ in &ks {
        md.push_str("---|");
    }
    md.push_str("---|---|\n");
    for c in &res.configs {
        let s = summaries(res, c);
        let _ = write!(md, "| {c} |");
        let bands = early_bands(res, c);
        for &k in &ks {
            let v: Vec<f64> = s
                .iter()
                .filter_map(|x| x.early_auc.get(k - 1).or(x.early_auc.last()).copied())
                .collect();
            let _ = write!(md, " {:.3} ± {:.3} |", bands[k - 1].mean, std_dev(&v));
        }
        let lead: Vec<Option<f64>> = s.iter().map(|x| x.lead_inferences).collect();
        let rho: Vec<Option<f64>> = s.iter().map(|x| x.progress_rho).collect();
        let _ = writeln!(md, " {} | {} |", pm_opt(&lead), pm_opt(&rho));
    }
    md
}
