//! The experiment driver: for every seed, train one probe per distinct training set, calibrate functional
//! CP per configuration and α, and evaluate on the `eval` split.
//!
//! Configuration file (TOML, every key optional; defaults shown):
//! ```toml
//! seeds = 30            # number of seeds
//! seed_base = 0         # seeds are seed_base, seed_base+1, …
//! alphas = [0.02, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 0.9]
//! [probe]               # see probe::ProbeConfig
//! kind = "mlp"
//! [calibration]
//! rule = "safe"         # or "finite_sample"
//! a_fraction = 0.3      # share of calibration successes that build the band (split A)
//! source_successes = 0  # per seed, sample this many source successes (0 = all)
//! contrast_successes = 0
//! [eval]
//! horizon = "matched"   # SAFE's matched horizon (crate::eval::horizon), or "episode"
//! unseen_task = "error" # a task without training rollouts: "error" or "shortest"
//! [[configs]]           # default: C1–C4 below
//! name = "C4"
//! train_contrast = "all"  # none | all | vision | language | joint | family:<name>
//! cal_contrast = "all"
//! ```
//!
//! Every figure is computed over the horizon of `[eval]`: under the default matched horizon
//! each rollout's score curve is cut to its first min(cut-off, T) inferences, for calibration
//! and evaluation alike. A [`CLOCK`] row (s_t = elapsed inferences) runs through the same FCP
//! band and metrics. In the matched mode the whole-episode figures are computed too, into
//! [`ExperimentResult::episode_summaries`], for a table labelled as such.

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::early::{early_warning_auc, mean_lead, progress_proxy};
use super::horizon::{Horizon, HorizonError, HorizonMode, clock_curve, max_score};
use super::{AlphaMetrics, alpha_metrics, cumulative_auc, full_curve_auc, same_alpha};
use crate::conformal::{FcpError, Threshold, calibrate_grid};
use crate::dataset::{Dataset, RolloutData, Split};
use crate::probe::{PaddedSet, ProbeError, TrainReport};

mod config;

pub use config::{
    CLOCK, CalibrationConfig, ConfigSpec, ContrastFilter, EvalConfig, ExperimentConfig,
    ExperimentPlan, ResolvedConfig,
};

/// The α of the alarm lead time ([`SeedSummary::lead_inferences`]).
pub const LEAD_ALPHA: f64 = 0.2;

/// Experiment errors.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// A config field is out of range or inconsistent.
    #[error("experiment config field `{field}`: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// The dataset lacks rollouts a configuration needs.
    #[error("configuration {config}: {message}")]
    Data {
        /// The configuration.
        config: String,
        /// What is missing.
        message: String,
    },
    /// Training a probe failed.
    #[error(transparent)]
    Probe(#[from] ProbeError),
    /// The matched horizon cannot be set or applied.
    #[error(transparent)]
    Horizon(#[from] HorizonError),
    /// Functional CP calibration failed.
    #[error("configuration {config}, seed {seed}: {source}")]
    Fcp {
        /// The configuration.
        config: String,
        /// The seed.
        seed: u64,
        /// The calibration error.
        #[source]
        source: FcpError,
    },
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricRow {
    /// Configuration name.
    pub config: String,
    /// The seed.
    pub seed: u64,
    /// The metrics at one α.
    #[serde(flatten)]
    pub m: AlphaMetrics,
}

/// Per configuration and seed summaries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedSummary {
    /// Configuration name.
    pub config: String,
    /// The seed.
    pub seed: u64,
    /// α-marginal F1: mean F1 over [`super::MARGINAL_ALPHAS`].
    pub marginal_f1: f64,
    /// Full-curve α-sweep ROC-AUC.
    pub full_auc: f64,
    /// Cumulative α-sweep ROC-AUC at each α of the plan.
    pub cumulative_auc: Vec<f64>,
    /// Threshold-sweep ROC-AUC of the per-rollout max score.
    pub threshold_auc: f64,
    /// Interpolated precision on [`RECALL_GRID_STEPS`]+1 recall points.
    pub pr_precision: Vec<f64>,
    /// Mean detection time over the α grid (see [`AlphaMetrics::det_time`]; a fraction of
    /// each rollout's horizon).
    pub det_time_mean: f64,
    /// Early warning: threshold-sweep ROC-AUC of max over the first k inferences, k = 1 ….
    pub early_auc: Vec<f64>,
    /// At α = [`LEAD_ALPHA`]: mean inferences left before the horizon when a true failure is
    /// flagged (`None`: none flagged, or α = 0.2 not in the plan).
    pub lead_inferences: Option<f64>,
    /// Progress-proxy check: within-task Spearman ρ between the score and the length of the
    /// successes (`None`: no task with enough successes).
    pub progress_rho: Option<f64>,
}

/// Recall grid resolution of PR curves.
pub const RECALL_GRID_STEPS: usize = 50;

/// One trained probe.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeRecord {
    /// Which training set the probe was trained on, e.g. `source+all`.
    pub training_set: String,
    /// The seed.
    pub seed: u64,
    /// Its training report.
    #[serde(flatten)]
    pub report: TrainReport,
}

/// Wall-clock split of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Timings {
    /// Building padded tensors.
    pub setup_secs: f64,
    /// Probe training (including validation passes).
    pub train_secs: f64,
    /// Scoring calibration and evaluation rollouts.
    pub score_secs: f64,
    /// FCP calibration, flagging and metrics.
    pub fcp_eval_secs: f64,
}

/// Everything a report needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExperimentResult {
    /// Configuration names, in order, then [`CLOCK`].
    pub configs: Vec<String>,
    /// The horizon every figure is computed over (mode and frozen cut-offs).
    pub horizon: Horizon,
    /// α values, in order.
    pub alphas: Vec<f64>,
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// One row per configuration, seed and α.
    pub rows: Vec<MetricRow>,
    /// One summary per configuration and seed.
    pub summaries: Vec<SeedSummary>,
    /// In the matched mode, the same summaries over whole episodes (these read the episode's
    /// length); empty in the whole-episode mode.
    pub episode_summaries: Vec<SeedSummary>,
    /// The "always guess failure" detector on the evaluation set.
    pub always_failure: Vec<AlphaMetrics>,
    /// Fraction of evaluation rollouts that failed.
    pub eval_failure_rate: f64,
    /// Number of evaluation rollouts.
    pub eval_rollouts: usize,
    /// Every trained probe.
    pub probes: Vec<ProbeRecord>,
    /// Wall-clock split.
    pub timings: Timings,
}

/// Progress events.
#[derive(Debug, Clone, Copy)]
pub enum Progress {
    /// Total units: probes × max_epochs is unknown, so units are probes.
    Start {
        /// Number of probes to train.
        probes: usize,
    },
    /// One probe finished an epoch.
    Epoch {
        /// Index of the probe, from 0.
        probe: usize,
        /// The epoch.
        epoch: usize,
    },
    /// One probe finished training.
    ProbeDone {
        /// Index of the probe, from 0.
        probe: usize,
    },
}

pub(crate) fn contrast_ok(r: &RolloutData, split: Split, f: &Option<ContrastFilter>) -> bool {
    match f {
        None => false,
        Some(f) => r.split == split && f.matches(&r.condition),
    }
}

/// Mixes a seed with a small tag into an RNG seed.
pub(crate) fn mix(seed: u64, tag: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ tag.wrapping_mul(0xD1B5_4A32_D192_ED69)
}

/// Score curves of the evaluation and the calibration rollouts under one probe (whole
/// episodes; each figure cuts them to its horizon).
type ScoredSets = (Vec<Vec<f32>>, Vec<Vec<f32>>);

/// How many inferences of each evaluation and calibration rollout a set of figures reads.
struct Lengths {
    eval: Vec<usize>,
    cal: Vec<usize>,
}

impl Lengths {
    fn of(
        h: &Horizon,
        eval: &[&RolloutData],
        cal: &[&RolloutData],
    ) -> Result<Lengths, HorizonError> {
        let len = |rs: &[&RolloutData]| -> Result<Vec<usize>, HorizonError> {
            rs.iter().map(|r| h.length(&r.task, r.steps())).collect()
        };
        Ok(Lengths {
            eval: len(eval)?,
            cal: len(cal)?,
        })
    }
}

/// What every configuration is evaluated against.
struct EvalContext<'a> {
    plan: &'a ExperimentPlan,
    eval_set: &'a PaddedSet,
    eval_tasks: Vec<&'a str>,
    recall_grid: Vec<f64>,
}

/// Freezes the horizon from the source training rollouts (SPEC §5).
pub(crate) fn freeze_horizon(
    rollouts: &[RolloutData],
    plan: &ExperimentPlan,
) -> Result<Horizon, HorizonError> {
    Horizon::freeze(
        plan.eval.horizon,
        plan.eval.unseen_task,
        rollouts
            .iter()
            .filter(|r| r.split == Split::SrcTrain)
            .map(|r| (r.task.as_str(), r.steps())),
    )
}

/// Runs the plan on `ds`.
pub fn run(
    ds: &Dataset,
    plan: &ExperimentPlan,
    mut progress: impl FnMut(Progress),
) -> Result<ExperimentResult, ExperimentError> {
    let t_setup = std::time::Instant::now();
    let rollouts = ds.rollouts();
    // Distinct training sets.
    let (train_keys, train_sets) = training_sets(rollouts, plan)?;
    let cal_members: Vec<&RolloutData> = rollouts
        .iter()
        .filter(|r| matches!(r.split, Split::SrcCal | Split::CsCal))
        .collect();
    let eval_members: Vec<&RolloutData> =
        rollouts.iter().filter(|r| r.split == Split::Eval).collect();
    if eval_members.is_empty() {
        return Err(data_err("all", "the dataset has no `eval` rollouts".into()));
    }
    let horizon = freeze_horizon(rollouts, plan)?;
    let matched = Lengths::of(&horizon, &eval_members, &cal_members)?;
    let whole = (horizon.mode == HorizonMode::Matched)
        .then(|| Lengths::of(&Horizon::episode(), &eval_members, &cal_members))
        .transpose()?;
    let cal_set = PaddedSet::from_rollouts(&cal_members, plan.probe.pooling)?;
    let eval_set = PaddedSet::from_rollouts(&eval_members, plan.probe.pooling)?;
    // Calibration pools per configuration: (source success rows, contrast success rows).
    let clock = ResolvedConfig {
        name: CLOCK.to_string(),
        train: None,
        cal: None,
    };
    let mut configs: Vec<&ResolvedConfig> = plan.configs.iter().collect();
    configs.push(&clock);
    let pools = calibration_pools(&configs, &cal_members, &cal_set)?;
    let clock_curves: ScoredSets = (
        eval_set.steps.iter().map(|&t| clock_curve(t)).collect(),
        cal_set.steps.iter().map(|&t| clock_curve(t)).collect(),
    );
    let mut timings = Timings {
        setup_secs: t_setup.elapsed().as_secs_f64(),
        ..Timings::default()
    };
    let eval_rows: Vec<usize> = (0..eval_set.n).collect();
    let cal_rows: Vec<usize> = (0..cal_set.n).collect();
    let n_fail = eval_set.failure.iter().filter(|&&f| f).count();
    let always_failure = always_failure_metrics(plan, &eval_set, &matched.eval);
    let ctx = EvalContext {
        plan,
        eval_set: &eval_set,
        eval_tasks: eval_members.iter().map(|r| r.task.as_str()).collect(),
        recall_grid: (0..=RECALL_GRID_STEPS)
            .map(|k| k as f64 / RECALL_GRID_STEPS as f64)
            .collect(),
    };

    progress(Progress::Start {
        probes: plan.seeds.len() * train_sets.len(),
    });
    let mut rows = Vec::new();
    let mut summaries = Vec::new();
    let mut episode_summaries = Vec::new();
    let mut probes = Vec::new();
    let mut probe_idx = 0;
    for &seed in &plan.seeds {
        // Train and score each distinct training set once.
        let mut scored: Vec<ScoredSets> = Vec::new();
        for (k, (label, set)) in train_sets.iter().enumerate() {
            let t0 = std::time::Instant::now();
            let all: Vec<usize> = (0..set.n).collect();
            let p = probe_idx;
            let (probe, report) =
                crate::probe::train(set, &all, &plan.probe, mix(seed, k as u64 + 1), |epoch| {
                    progress(Progress::Epoch { probe: p, epoch })
                })?;
            timings.train_secs += t0.elapsed().as_secs_f64();
            progress(Progress::ProbeDone { probe: probe_idx });
            probe_idx += 1;
            probes.push(ProbeRecord {
                training_set: label.clone(),
                seed,
                report,
            });
            let t1 = std::time::Instant::now();
            let e = probe.score(&eval_set, &eval_rows)?;
            let c = probe.score(&cal_set, &cal_rows)?;
            timings.score_secs += t1.elapsed().as_secs_f64();
            scored.push((e, c));
        }
        let t2 = std::time::Instant::now();
        for (ci, c) in configs.iter().enumerate() {
            let curves = match train_keys.get(&c.train) {
                Some(&k) if c.name != CLOCK => &scored[k],
                _ => &clock_curves,
            };
            let (summary, config_rows) =
                evaluate_config(&ctx, c, seed, curves, &pools[ci], &matched)?;
            summaries.push(summary);
            rows.extend(config_rows);
            if let Some(whole) = &whole {
                episode_summaries
                    .push(evaluate_config(&ctx, c, seed, curves, &pools[ci], whole)?.0);
            }
        }
        timings.fcp_eval_secs += t2.elapsed().as_secs_f64();
    }
    Ok(ExperimentResult {
        configs: configs.iter().map(|c| c.name.clone()).collect(),
        horizon,
        alphas: plan.alphas.clone(),
        seeds: plan.seeds.clone(),
        rows,
        summaries,
        episode_summaries,
        always_failure,
        eval_failure_rate: n_fail as f64 / eval_set.n as f64,
        eval_rollouts: eval_set.n,
        probes,
        timings,
    })
}

fn data_err(config: &str, message: String) -> ExperimentError {
    ExperimentError::Data {
        config: config.to_string(),
        message,
    }
}

/// A training-set key: each configuration's contrast filter, numbered in first-use order.
type TrainKeys = BTreeMap<Option<ContrastFilter>, usize>;

/// The distinct training sets of the plan (source train plus each config's contrast rows), in
/// first-use order, with their labels.
fn training_sets(
    rollouts: &[RolloutData],
    plan: &ExperimentPlan,
) -> Result<(TrainKeys, Vec<(String, PaddedSet)>), ExperimentError> {
    let mut train_keys: TrainKeys = BTreeMap::new();
    for c in &plan.configs {
        let next = train_keys.len();
        train_keys.entry(c.train.clone()).or_insert(next);
    }
    let mut train_sets: Vec<(String, PaddedSet)> = vec![];
    let mut key_order: Vec<Option<ContrastFilter>> = train_keys.keys().cloned().collect();
    key_order.sort_by_key(|k| train_keys[k]);
    for key in &key_order {
        let members: Vec<&RolloutData> = rollouts
            .iter()
            .filter(|r| r.split == Split::SrcTrain || contrast_ok(r, Split::CsTrain, key))
            .collect();
        if members.is_empty() {
            let who = plan
                .configs
                .iter()
                .find(|c| &c.train == key)
                .map(|c| c.name.clone())
                .unwrap_or_default();
            return Err(data_err(&who, "no training rollouts".into()));
        }
        train_sets.push((
            ContrastFilter::label(key),
            PaddedSet::from_rollouts(&members, plan.probe.pooling)?,
        ));
    }
    Ok((train_keys, train_sets))
}

/// Calibration rows of one configuration: (source success rows, contrast success rows).
type CalibrationPool = (Vec<usize>, Vec<usize>);

/// Calibration pools per configuration.
fn calibration_pools(
    configs: &[&ResolvedConfig],
    cal_members: &[&RolloutData],
    cal_set: &PaddedSet,
) -> Result<Vec<CalibrationPool>, ExperimentError> {
    let mut pools = Vec::new();
    for c in configs {
        let src: Vec<usize> = (0..cal_members.len())
            .filter(|&i| cal_members[i].split == Split::SrcCal && !cal_set.failure[i])
            .collect();
        let cs: Vec<usize> = (0..cal_members.len())
            .filter(|&i| contrast_ok(cal_members[i], Split::CsCal, &c.cal) && !cal_set.failure[i])
            .collect();
        if src.len() + cs.len() < 2 {
            return Err(data_err(
                &c.name,
                format!(
                    "needs at least 2 successful calibration rollouts, has {}",
                    src.len() + cs.len()
                ),
            ));
        }
        pools.push((src, cs));
    }
    Ok(pools)
}

/// The "always guess failure" baseline at every α, over each rollout's horizon `lengths`.
fn always_failure_metrics(
    plan: &ExperimentPlan,
    eval_set: &PaddedSet,
    lengths: &[usize],
) -> Vec<AlphaMetrics> {
    plan.alphas
        .iter()
        .map(|&a| {
            let th = Threshold::always_flag(a);
            let flags: Vec<Option<usize>> = lengths
                .iter()
                .map(|&t| th.first_flag(&vec![0.0; t]))
                .collect();
            alpha_metrics(a, &eval_set.failure, &flags, lengths)
        })
        .collect()
}

/// Calibrates configuration `c` for one seed on its pool and evaluates it, every curve cut to
/// `len`: its summary and its per-α rows.
fn evaluate_config(
    ctx: &EvalContext<'_>,
    c: &ResolvedConfig,
    seed: u64,
    scored: &ScoredSets,
    pool: &CalibrationPool,
    len: &Lengths,
) -> Result<(SeedSummary, Vec<MetricRow>), ExperimentError> {
    let plan = ctx.plan;
    let (eval_curves, cal_curves) = scored;
    let (src, cs) = pool;
    // Same seed and pool → same subsample and A/B split across configurations.
    let pool_tag = match &c.cal {
        None => 0,
        Some(f) => 1 + (crate::hash::fnv1a64_str(&format!("{f:?}")) & 0xffff),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 1000 + pool_tag));
    let mut pick = |rows: &[usize], n: usize| -> Vec<usize> {
        let mut r = rows.to_vec();
        if n > 0 && n < r.len() {
            r.shuffle(&mut rng);
            r.truncate(n);
            r.sort_unstable();
        }
        r
    };
    let mut members = pick(src, plan.calibration.source_successes);
    members.extend(pick(cs, plan.calibration.contrast_successes));
    let curves: Vec<&[f32]> = members
        .iter()
        .map(|&i| &cal_curves[i][..len.cal[i]])
        .collect();
    let thresholds = calibrate_grid(
        &curves,
        &plan.alphas,
        plan.calibration.a_fraction,
        plan.calibration.rule,
        &mut rng,
    )
    .map_err(|source| ExperimentError::Fcp {
        config: c.name.clone(),
        seed,
        source,
    })?;
    let eval: Vec<&[f32]> = eval_curves
        .iter()
        .zip(&len.eval)
        .map(|(cv, &h)| &cv[..h])
        .collect();
    let failure = &ctx.eval_set.failure;
    let mut lead = None;
    let metrics: Vec<AlphaMetrics> = thresholds
        .iter()
        .map(|th| {
            let flags: Vec<Option<usize>> = eval.iter().map(|cv| th.first_flag(cv)).collect();
            if same_alpha(th.alpha, LEAD_ALPHA) {
                lead = mean_lead(failure, &flags, &len.eval);
            }
            alpha_metrics(th.alpha, failure, &flags, &len.eval)
        })
        .collect();
    let max_scores: Vec<f64> = eval.iter().map(|cv| max_score(cv)).collect();
    let pr = super::pr_curve(&max_scores, failure);
    let k_max = len.eval.iter().copied().max().unwrap_or(0);
    let summary = SeedSummary {
        config: c.name.clone(),
        seed,
        marginal_f1: super::alpha_marginal_f1(&metrics),
        full_auc: full_curve_auc(&metrics),
        cumulative_auc: cumulative_auc(&metrics),
        threshold_auc: super::threshold_auc(&max_scores, failure),
        pr_precision: super::pr_on_grid(&pr, &ctx.recall_grid),
        det_time_mean: metrics.iter().map(|m| m.det_time).sum::<f64>()
            / metrics.len().max(1) as f64,
        early_auc: early_warning_auc(&eval, failure, k_max),
        lead_inferences: lead,
        progress_rho: progress_proxy(&ctx.eval_tasks, failure, &max_scores, &ctx.eval_set.steps),
    };
    let rows = metrics
        .into_iter()
        .map(|m| MetricRow {
            config: c.name.clone(),
            seed,
            m,
        })
        .collect();
    Ok((summary, rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synth::SynthSpec;
    use crate::eval::ALPHA_GRID;
    use crate::eval::stats::mean;

    /// On a shift that only contrast-set data covers, SAFECAST (C4) beats SAFE (C1).
    #[test]
    fn c4_beats_c1_under_contrast_covered_shift() {
        let mut spec = SynthSpec::demo(21);
        // Evaluate on shifted conditions only.
        spec.groups
            .retain(|g| !(g.split == Split::Eval && g.condition == "source"));
        let ds = spec.generate().unwrap();
        let mut cfg = ExperimentConfig {
            seeds: 3,
            ..ExperimentConfig::default()
        };
        cfg.probe.hidden_units = 32;
        cfg.probe.max_epochs = 40;
        cfg.probe.patience = 8;
        let plan = cfg.plan(None).unwrap();
        let res = run(&ds, &plan, |_| {}).unwrap();
        let get = |name: &str, f: fn(&SeedSummary) -> f64| -> f64 {
            mean(
                &res.summaries
                    .iter()
                    .filter(|s| s.config == name)
                    .map(f)
                    .collect::<Vec<_>>(),
            )
        };
        let (f1_c1, f1_c4) = (get("C1", |s| s.marginal_f1), get("C4", |s| s.marginal_f1));
        let (auc_c1, auc_c4) = (get("C1", |s| s.full_auc), get("C4", |s| s.full_auc));
        assert!(f1_c4 > f1_c1 + 0.02, "F1 C1 {f1_c1} C4 {f1_c4}");
        assert!(auc_c4 > auc_c1, "AUC C1 {auc_c1} C4 {auc_c4}");
        // C1 and C3 share a probe, so their threshold-sweep AUCs agree seed by seed.
        let tau = |name: &str| -> Vec<f64> {
            res.summaries
                .iter()
                .filter(|s| s.config == name)
                .map(|s| s.threshold_auc)
                .collect()
        };
        assert_eq!(tau("C1"), tau("C3"));
        assert_eq!(res.probes.len(), 3 * 2);
        // C1–C4 and the clock, 3 seeds, every α.
        assert_eq!(res.rows.len(), 5 * 3 * ALPHA_GRID.len());
        assert_eq!(res.configs.last().map(String::as_str), Some(CLOCK));
        // The baseline: always guessing failure.
        let p = res.eval_failure_rate;
        assert!((res.always_failure[0].f1 - 2.0 * p / (1.0 + p)).abs() < 1e-12);
    }

    fn small_plan(seeds: usize) -> ExperimentPlan {
        let mut cfg = ExperimentConfig {
            seeds,
            ..ExperimentConfig::default()
        };
        cfg.probe.hidden_units = 16;
        cfg.probe.max_epochs = 30;
        cfg.probe.patience = 6;
        cfg.plan(None).unwrap()
    }

    fn mean_of(list: &[SeedSummary], name: &str, f: fn(&SeedSummary) -> f64) -> f64 {
        mean(
            &list
                .iter()
                .filter(|s| s.config == name)
                .map(f)
                .collect::<Vec<_>>(),
        )
    }

    /// Mean over seeds and the α grid of TPR − FPR.
    fn mean_gap(res: &ExperimentResult, name: &str) -> f64 {
        mean(
            &res.rows
                .iter()
                .filter(|r| r.config == name)
                .map(|r| r.m.tpr - r.m.fpr)
                .collect::<Vec<_>>(),
        )
    }

    /// Hidden states with no information, failures longer: under the matched horizon neither
    /// C1 nor the clock finds anything, while over whole episodes the clock is perfect.
    #[test]
    fn matched_horizon_does_not_read_the_clock() {
        let ds = SynthSpec::no_signal(3).generate().unwrap();
        let res = run(&ds, &small_plan(3), |_| {}).unwrap();
        let auc = |list: &[SeedSummary], name| mean_of(list, name, |s| s.threshold_auc);
        assert!(
            auc(&res.summaries, "C1") <= 0.60,
            "{}",
            auc(&res.summaries, "C1")
        );
        assert!(mean_gap(&res, "C1") <= 0.10, "{}", mean_gap(&res, "C1"));
        assert!(
            auc(&res.summaries, CLOCK) <= 0.60,
            "{}",
            auc(&res.summaries, CLOCK)
        );
        // What the whole episode would have said: the clock separates perfectly.
        assert_eq!(auc(&res.episode_summaries, CLOCK), 1.0);
        assert!(auc(&res.episode_summaries, "C1") > 0.9);
        // The cut-offs are the shortest source-training rollout per task.
        for (task, &c) in &res.horizon.cutoffs {
            let min = ds
                .rollouts()
                .iter()
                .filter(|r| r.split == Split::SrcTrain && &r.task == task)
                .map(|r| r.steps())
                .min();
            assert_eq!(min, Some(c), "{task}");
        }
    }

    /// A failure direction that grows after an onset: C1 still detects at the matched horizon.
    #[test]
    fn matched_horizon_keeps_a_real_signal() {
        let ds = SynthSpec::onset(3).generate().unwrap();
        let res = run(&ds, &small_plan(2), |_| {}).unwrap();
        let tpr: Vec<f64> = res
            .rows
            .iter()
            .filter(|r| r.config == "C1" && same_alpha(r.m.alpha, 0.3))
            .map(|r| r.m.tpr)
            .collect();
        assert!(mean(&tpr) >= 0.7, "TPR at α = 0.3: {tpr:?}");
        assert!(mean_of(&res.summaries, "C1", |s| s.threshold_auc) > 0.8);
        // The early-warning curve starts near chance (before the onset) and rises.
        let early: Vec<&Vec<f64>> = res
            .summaries
            .iter()
            .filter(|s| s.config == "C1")
            .map(|s| &s.early_auc)
            .collect();
        for e in early {
            assert!(e[0] < 0.7 && e[e.len() - 1] > 0.8, "{e:?}");
        }
    }

    #[test]
    fn episode_mode_has_no_cutoffs_and_no_second_table() {
        let ds = SynthSpec::no_signal(4).generate().unwrap();
        let mut plan = small_plan(1);
        plan.eval.horizon = HorizonMode::Episode;
        let res = run(&ds, &plan, |_| {}).unwrap();
        assert!(res.horizon.cutoffs.is_empty());
        assert!(res.episode_summaries.is_empty());
        // Whole episodes: the clock reads the failures' length.
        assert_eq!(mean_of(&res.summaries, CLOCK, |s| s.threshold_auc), 1.0);
    }
}
