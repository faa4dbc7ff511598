//! Experiment reports: `metrics.csv`, Table 1 and α-sweep tables (Markdown, CSV, LaTeX), seed-paired
//! tests, probe training records, and plots (PNG and SVG).
//!
//! Files written into the output directory:
//! - `metrics.csv`: `config,seed,alpha,tp,fp,tn,fn,tpr,fpr,precision,f1,bal_acc,det_time`;
//! - `summary.{md,csv,tex}`: per configuration, α-marginal F1, full-curve α-sweep ROC-AUC (`*` marks
//!   Bonferroni significance of the seed-paired t-test against the baseline), SAFE's threshold-sweep
//!   ROC-AUC and detection time, as mean ± sd over seeds, plus the "always guess failure" and
//!   `Clock` rows, and the diagnostics (alarm lead time at α = 0.2, progress proxy);
//! - `f1_by_alpha.{md,csv}` and `roc_by_alpha.{md,csv}`: mean over seeds at each α with ΔC_k against
//!   the baseline (the paper's appendix tables; ROC is the cumulative α-sweep ROC-AUC);
//! - `stats.{md,csv}`: seed-paired t-tests of each configuration against the baseline for α-marginal F1
//!   and full-curve ROC-AUC, Bonferroni over all tests listed;
//! - `probes.csv`: epochs, best epoch, timing and flops of every trained probe;
//! - `horizon.json`: the horizon (matched or whole-episode) and its frozen per-task cut-offs;
//! - `summary_episode.{md,csv}` (matched horizon only): the same table over whole episodes,
//!   labelled as such, never the headline;
//! - `early_warning.csv` and `early_warning.{png,svg}`: ROC-AUC of max over the first k
//!   inferences, per configuration (mean, p10, p90 over seeds);
//! - `f1_vs_alpha`, `roc_vs_alpha`, `pr` as `.png` and `.svg` (mean with p10–p90 bands).

#![warn(missing_docs)]

pub mod early;
pub mod html;
pub mod plots;
pub mod video;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::eval::experiment::{CLOCK, ExperimentResult, RECALL_GRID_STEPS, SeedSummary};
use crate::eval::stats::{
    PairedTest, bonferroni_significant, mean, paired_t_test, percentile, std_dev,
};
use crate::eval::{alpha_marginal_f1, full_curve_auc, same_alpha};

/// A rate as a percentage with one decimal, `-` when undefined.
pub fn pct(r: Option<f64>) -> String {
    r.map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r))
}

/// Report errors.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Writing an output file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Drawing a plot failed.
    #[error("{path}: plotting failed: {message}")]
    Plot {
        /// The plot file.
        path: PathBuf,
        /// The plotting library's error.
        message: String,
    },
}

/// Significance level before Bonferroni correction.
pub const SIGNIFICANCE: f64 = 0.05;

/// A seed-paired comparison against the baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// The configuration compared with the baseline.
    pub config: String,
    /// The metric compared: `roc_auc` (full-curve) or `f1` (α-marginal).
    pub metric: &'static str,
    /// The paired t-test of configuration − baseline over seeds.
    pub test: PairedTest,
    /// Number of tests in the Bonferroni family.
    pub tests: usize,
    /// p · `tests` is below [`SIGNIFICANCE`] (Bonferroni).
    pub significant: bool,
}

/// Mean, p10 and p90 over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    /// Mean over seeds.
    pub mean: f64,
    /// 10th percentile over seeds.
    pub p10: f64,
    /// 90th percentile over seeds.
    pub p90: f64,
}

impl Band {
    /// The band of `v`.
    pub fn of(v: &[f64]) -> Band {
        Band {
            mean: mean(v),
            p10: percentile(v, 10.0),
            p90: percentile(v, 90.0),
        }
    }
}

/// The configuration others are compared with: `C1` if present, else the first.
pub fn baseline(res: &ExperimentResult) -> &str {
    res.configs
        .iter()
        .find(|c| c.as_str() == "C1")
        .or(res.configs.first())
        .map(|s| s.as_str())
        .unwrap_or("C1")
}

fn summaries<'a>(res: &'a ExperimentResult, config: &str) -> Vec<&'a SeedSummary> {
    summaries_in(&res.summaries, config)
}

/// The summaries of `config` in `list`, in seed order.
fn summaries_in<'a>(list: &'a [SeedSummary], config: &str) -> Vec<&'a SeedSummary> {
    let mut v: Vec<&SeedSummary> = list.iter().filter(|s| s.config == config).collect();
    v.sort_by_key(|s| s.seed);
    v
}

fn per_seed(res: &ExperimentResult, config: &str, f: fn(&SeedSummary) -> f64) -> Vec<f64> {
    summaries(res, config).into_iter().map(f).collect()
}

/// F1 per seed at α (seed order).
fn f1_at(res: &ExperimentResult, config: &str, alpha: f64) -> Vec<f64> {
    let mut v: Vec<(u64, f64)> = res
        .rows
        .iter()
        .filter(|r| r.config == config && same_alpha(r.m.alpha, alpha))
        .map(|r| (r.seed, r.m.f1))
        .collect();
    v.sort_by_key(|x| x.0);
    v.into_iter().map(|x| x.1).collect()
}

/// F1 band per α, for plots.
pub fn f1_bands(res: &ExperimentResult, config: &str) -> Vec<Band> {
    res.alphas
        .iter()
        .map(|&a| Band::of(&f1_at(res, config, a)))
        .collect()
}

/// Cumulative α-sweep ROC-AUC band per α.
pub fn roc_bands(res: &ExperimentResult, config: &str) -> Vec<Band> {
    let s = summaries(res, config);
    (0..res.alphas.len())
        .map(|k| Band::of(&s.iter().map(|x| x.cumulative_auc[k]).collect::<Vec<_>>()))
        .collect()
}

/// Interpolated-precision band per recall grid point.
pub fn pr_bands(res: &ExperimentResult, config: &str) -> Vec<Band> {
    let s = summaries(res, config);
    (0..=RECALL_GRID_STEPS)
        .map(|k| Band::of(&s.iter().map(|x| x.pr_precision[k]).collect::<Vec<_>>()))
        .collect()
}

/// Picks one number out of a seed summary.
type SummaryField = fn(&SeedSummary) -> f64;

/// Seed-paired t-tests of every configuration against the baseline, Bonferroni over all of them.
pub fn comparisons(res: &ExperimentResult) -> Vec<Comparison> {
    let base = baseline(res);
    let metrics: [(&'static str, SummaryField); 2] =
        [("roc_auc", |s| s.full_auc), ("f1", |s| s.marginal_f1)];
    // The clock baseline is shown beside the probes, not tested against them.
    let others: Vec<&String> = res
        .configs
        .iter()
        .filter(|c| c.as_str() != base && c.as_str() != CLOCK)
        .collect();
    let tests = others.len() * metrics.len();
    let mut out = Vec::new();
    for c in others {
        for (metric, f) in metrics {
            if let Some(test) = paired_t_test(&per_seed(res, c, f), &per_seed(res, base, f)) {
                out.push(Comparison {
                    config: c.clone(),
                    metric,
                    test,
                    tests,
                    significant: bonferroni_significant(test.p, tests, SIGNIFICANCE),
                });
            }
        }
    }
    out
}

fn write(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn pm(v: &[f64]) -> String {
    format!("{:.4} ± {:.4}", mean(v), std_dev(v))
}

/// Table 1 rows: (method, F1 values, ROC values, threshold AUC values, det-time values, significant).
struct Table1Row {
    method: String,
    f1: Vec<f64>,
    roc: Vec<f64>,
    tau: Vec<f64>,
    det: Vec<f64>,
    star: bool,
}

fn table1(res: &ExperimentResult, list: &[SeedSummary], cmp: &[Comparison]) -> Vec<Table1Row> {
    let per_seed = |c: &str, f: fn(&SeedSummary) -> f64| -> Vec<f64> {
        summaries_in(list, c).into_iter().map(f).collect()
    };
    let mut rows = vec![Table1Row {
        method: "Always guess failure".into(),
        f1: vec![alpha_marginal_f1(&res.always_failure)],
        roc: vec![full_curve_auc(&res.always_failure)],
        tau: vec![0.5],
        det: vec![
            res.always_failure
                .first()
                .map(|m| m.det_time)
                .unwrap_or(0.0),
        ],
        star: false,
    }];
    for c in &res.configs {
        rows.push(Table1Row {
            method: c.clone(),
            f1: per_seed(c, |s| s.marginal_f1),
            roc: per_seed(c, |s| s.full_auc),
            tau: per_seed(c, |s| s.threshold_auc),
            det: per_seed(c, |s| s.det_time_mean),
            star: cmp
                .iter()
                .any(|x| &x.config == c && x.metric == "roc_auc" && x.significant),
        });
    }
    rows
}

/// Writes every report file into `dir` (created if missing). Returns the paths written.
pub fn write_report(
    res: &ExperimentResult,
    dir: &Path,
    latex: bool,
) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let mut emit = |name: &str, text: String| -> Result<(), ReportError> {
        let p = dir.join(name);
        write(&p, &text)?;
        written.push(p);
        Ok(())
    };
    emit("metrics.csv", metrics_csv(res))?;

    let cmp = comparisons(res);
    let base = baseline(res).to_string();
    let heading = format!("Horizon: {}.", res.horizon.describe());
    let (mut md, csv, tex) = summary_tables(res, &res.summaries, &cmp, &base, &heading);
    md.push('\n');
    md.push_str(&early::diagnostics_md(res));
    emit("summary.md", md)?;
    emit("summary.csv", csv)?;
    if latex {
        emit("summary.tex", tex)?;
    }
    if !res.episode_summaries.is_empty() {
        let heading = "**Whole-episode figures, not the headline.** Each rollout is scored over \
                       all its inferences. Failures that run to the step cap then score higher \
                       for their length alone; compare the `Clock` row.";
        let (md, csv, _) = summary_tables(res, &res.episode_summaries, &[], &base, heading);
        emit("summary_episode.md", md)?;
        emit("summary_episode.csv", csv)?;
    }
    let horizon_json = serde_json::to_string_pretty(&res.horizon).unwrap_or_default();
    emit("horizon.json", horizon_json + "\n")?;
    emit("early_warning.csv", early::early_warning_csv(res))?;

    let (md, csv) = alpha_sweep_tables(res, &base, "F1", &|c| f1_bands(res, c));
    emit("f1_by_alpha.md", md)?;
    emit("f1_by_alpha.csv", csv)?;
    let (md, csv) = alpha_sweep_tables(res, &base, "Cumulative ROC-AUC", &|c| roc_bands(res, c));
    emit("roc_by_alpha.md", md)?;
    emit("roc_by_alpha.csv", csv)?;

    let (md, csv) = stats_tables(&cmp, &base);
    emit("stats.md", md)?;
    emit("stats.csv", csv)?;
    emit("probes.csv", probes_csv(res))?;

    written.extend(plots::write_plots(res, dir)?);
    Ok(written)
}

/// `metrics.csv`: one row per config, seed and α.
fn metrics_csv(res: &ExperimentResult) -> String {
    let mut s =
        String::from("config,seed,alpha,tp,fp,tn,fn,tpr,fpr,precision,f1,bal_acc,det_time\n");
    for r in &res.rows {
        let m = &r.m;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
            r.config,
            r.seed,
            m.alpha,
            m.tp,
            m.fp,
            m.tn,
            m.fn_,
            m.tpr,
            m.fpr,
            m.precision,
            m.f1,
            m.bal_acc,
            m.det_time
        );
    }
    s
}

/// Table 1 as `summary.md`, `summary.csv` and `summary.tex`.
fn summary_tables(
    res: &ExperimentResult,
    list: &[SeedSummary],
    cmp: &[Comparison],
    base: &str,
    heading: &str,
) -> (String, String, String) {
    let t1 = table1(res, list, cmp);
    let mut md = format!(
        "{heading}\n\nAveraged over α ∈ {{0.1, …, 0.9}} and {} seeds; {} evaluation rollouts, failure rate {:.4}. \
         `*`: seed-paired t-test of ROC-AUC against {base}, Bonferroni-significant at {SIGNIFICANCE}. \
         `{CLOCK}`: the score s_t = elapsed inferences through the same band and metrics; a probe \
         that does not beat it reads the episode's length, not its hidden state.\n\n\
         | Method | F1 | ROC-AUC (α sweep) | ROC-AUC (threshold sweep) | Detection time |\n|---|---|---|---|---|\n",
        res.seeds.len(),
        res.eval_rollouts,
        res.eval_failure_rate
    );
    let mut csv = String::from(
        "method,f1_mean,f1_sd,roc_auc_mean,roc_auc_sd,roc_significant,threshold_auc_mean,threshold_auc_sd,det_time_mean\n",
    );
    let mut tex = String::from(
        "\\begin{tabular}{lcccc}\n\\toprule\nMethod & F1 & ROC-AUC & Threshold ROC-AUC & Det. time \\\\\n\\midrule\n",
    );
    for r in &t1 {
        let star = if r.star { "*" } else { "" };
        let _ = writeln!(
            md,
            "| {} | {} | {}{star} | {} | {:.4} |",
            r.method,
            pm(&r.f1),
            pm(&r.roc),
            pm(&r.tau),
            mean(&r.det)
        );
        let _ = writeln!(
            csv,
            "{},{:.6},{:.6},{:.6},{:.6},{},{:.6},{:.6},{:.6}",
            r.method,
            mean(&r.f1),
            std_dev(&r.f1),
            mean(&r.roc),
            std_dev(&r.roc),
            r.star,
            mean(&r.tau),
            std_dev(&r.tau),
            mean(&r.det)
        );
        let _ = writeln!(
            tex,
            "{} & {:.4} & {:.4}{} & {:.4} & {:.4} \\\\",
            r.method.replace('_', "\\_"),
            mean(&r.f1),
            mean(&r.roc),
            if r.star { "$^*$" } else { "" },
            mean(&r.tau),
            mean(&r.det)
        );
    }
    tex.push_str("\\bottomrule\n\\end{tabular}\n");
    (md, csv, tex)
}

/// A metric against α (`*_by_alpha.md` and `.csv`), with each config's difference to `base`.
fn alpha_sweep_tables(
    res: &ExperimentResult,
    base: &str,
    name: &str,
    bands: &dyn Fn(&str) -> Vec<Band>,
) -> (String, String) {
    let others: Vec<&String> = res.configs.iter().filter(|c| **c != base).collect();
    let by: Vec<Vec<Band>> = res.configs.iter().map(|c| bands(c)).collect();
    let bi = res.configs.iter().position(|c| *c == base).unwrap_or(0);
    let mut md = format!(
        "{name} vs α, mean over {} seeds; Δ is against {base}.\n\n| α |",
        res.seeds.len()
    );
    let mut csv = String::from("alpha");
    for c in &res.configs {
        let _ = write!(md, " {c} |");
        let _ = write!(csv, ",{c}");
    }
    for c in &others {
        let _ = write!(md, " Δ{c} |");
        let _ = write!(csv, ",delta_{c}");
    }
    md.push_str("\n|---|");
    for _ in 0..res.configs.len() + others.len() {
        md.push_str("---|");
    }
    md.push('\n');
    csv.push('\n');
    for (k, a) in res.alphas.iter().enumerate() {
        let _ = write!(md, "| {a:.2} |");
        let _ = write!(csv, "{a}");
        for b in &by {
            let _ = write!(md, " {:.3} |", b[k].mean);
            let _ = write!(csv, ",{:.6}", b[k].mean);
        }
        for (ci, c) in res.configs.iter().enumerate() {
            if *c == base {
                continue;
            }
            let d = by[ci][k].mean - by[bi][k].mean;
            let _ = write!(md, " {d:+.3} |");
            let _ = write!(csv, ",{d:.6}");
        }
        md.push('\n');
        csv.push('\n');
    }
    (md, csv)
}

/// The seed-paired tests against `base` as `stats.md` and `stats.csv`.
fn stats_tables(cmp: &[Comparison], base: &str) -> (String, String) {
    let mut md = format!(
        "Seed-paired t-tests against {base} (other − {base}); Bonferroni over m = {} tests at {SIGNIFICANCE}.\n\n\
         | Comparison | Metric | Mean diff | t | p | Significant |\n|---|---|---|---|---|---|\n",
        cmp.first().map(|c| c.tests).unwrap_or(0)
    );
    let mut csv = String::from("config,baseline,metric,n,mean_diff,t,p,tests,significant\n");
    for c in cmp {
        let _ = writeln!(
            md,
            "| {} vs {base} | {} | {:+.4} | {:.3} | {:.3e} | {} |",
            c.config,
            c.metric,
            c.test.mean_diff,
            c.test.t,
            c.test.p,
            if c.significant { "yes" } else { "no" }
        );
        let _ = writeln!(
            csv,
            "{},{base},{},{},{:.6},{:.6},{:.6e},{},{}",
            c.config,
            c.metric,
            c.test.n,
            c.test.mean_diff,
            c.test.t,
            c.test.p,
            c.tests,
            c.significant
        );
    }
    (md, csv)
}

/// `probes.csv`: each trained probe's training report.
fn probes_csv(res: &ExperimentResult) -> String {
    let mut csv = String::from(
        "training_set,seed,epochs,best_epoch,best_val_loss,train_rollouts,val_rollouts,step_secs,total_secs,step_gflop\n",
    );
    for p in &res.probes {
        let r = &p.report;
        let _ = writeln!(
            csv,
            "{},{},{},{},{:.6},{},{},{:.4},{:.4},{:.3}",
            p.training_set,
            p.seed,
            r.epochs,
            r.best_epoch,
            r.best_val_loss,
            r.train_rollouts,
            r.val_rollouts,
            r.step_secs,
            r.total_secs,
            r.step_flops / 1e9
        );
    }
    csv
}
