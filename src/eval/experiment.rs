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
//! [[configs]]           # default: C1–C4 below
//! name = "C4"
//! train_contrast = "all"  # none | all | vision | language | joint | family:<name>
//! cal_contrast = "all"
//! ```

use std::collections::BTreeMap;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{ALPHA_GRID, AlphaMetrics, alpha_metrics, cumulative_auc, full_curve_auc};
use crate::conformal::{FcpError, QuantileRule, Threshold, calibrate_grid};
use crate::dataset::{Dataset, RolloutData, Split};
use crate::probe::{PaddedSet, ProbeConfig, ProbeError, TrainReport};

/// Parsed experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Number of seeds.
    pub seeds: usize,
    /// The first seed; seeds are `seed_base`, `seed_base + 1`, ….
    pub seed_base: u64,
    /// α values to calibrate and evaluate at.
    pub alphas: Vec<f64>,
    /// Probe hyperparameters.
    pub probe: ProbeConfig,
    /// Calibration settings.
    pub calibration: CalibrationConfig,
    /// The configurations to compare (default C1–C4).
    pub configs: Vec<ConfigSpec>,
}

/// `[calibration]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// Conformal quantile rule.
    pub rule: QuantileRule,
    /// Share of calibration successes that build the band (split A), in (0, 1).
    pub a_fraction: f64,
    /// Source-calibration successes sampled per seed (0 = all). FCP uses successes only.
    pub source_successes: usize,
    /// Contrast-calibration successes sampled per seed (0 = all).
    pub contrast_successes: usize,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            rule: QuantileRule::Safe,
            a_fraction: 0.3,
            source_successes: 0,
            contrast_successes: 0,
        }
    }
}

/// One `[[configs]]` entry as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigSpec {
    /// Configuration name, e.g. `C4`.
    pub name: String,
    /// Contrast rollouts added to probe training: `none`, `all`, `vision`, `language`, `joint` or `family:<name>`.
    #[serde(default = "none_str")]
    pub train_contrast: String,
    /// Contrast rollouts added to calibration, same values as `train_contrast`.
    #[serde(default = "none_str")]
    pub cal_contrast: String,
}

fn none_str() -> String {
    "none".into()
}

fn spec(name: &str, train: &str, cal: &str) -> ConfigSpec {
    ConfigSpec {
        name: name.into(),
        train_contrast: train.into(),
        cal_contrast: cal.into(),
    }
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            seeds: 30,
            seed_base: 0,
            alphas: ALPHA_GRID.to_vec(),
            probe: ProbeConfig::default(),
            calibration: CalibrationConfig::default(),
            configs: vec![
                spec("C1", "none", "none"),
                spec("C2", "all", "none"),
                spec("C3", "none", "all"),
                spec("C4", "all", "all"),
            ],
        }
    }
}

/// Which contrast-set rollouts a configuration adds.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ContrastFilter {
    /// Every contrast condition.
    All,
    /// Conditions whose every part is a vision family.
    Vision,
    /// Conditions whose every part is `language/…`.
    Language,
    /// Conditions mixing vision and language parts.
    Joint,
    /// Conditions with a part of this family (`lighting`, `language`, …).
    Family(String),
}

impl ContrastFilter {
    /// Parses `none` (→ `None`), `all`, `vision`, `language`, `joint` or `family:<name>`.
    pub fn parse(s: &str) -> Result<Option<ContrastFilter>, String> {
        Ok(Some(match s {
            "none" => return Ok(None),
            "all" => ContrastFilter::All,
            "vision" => ContrastFilter::Vision,
            "language" => ContrastFilter::Language,
            "joint" => ContrastFilter::Joint,
            _ => match s.strip_prefix("family:") {
                Some(f) if !f.is_empty() => ContrastFilter::Family(f.to_string()),
                _ => {
                    return Err(format!(
                        "{s:?} is not none, all, vision, language, joint or family:<name>"
                    ));
                }
            },
        }))
    }

    /// Whether a contrast-set condition passes.
    pub fn matches(&self, condition: &str) -> bool {
        let families: Vec<&str> = condition
            .split('+')
            .map(|p| p.split('/').next().unwrap_or(p))
            .collect();
        let is_lang = |f: &&str| *f == "language";
        match self {
            ContrastFilter::All => true,
            ContrastFilter::Vision => !families.iter().any(is_lang),
            ContrastFilter::Language => families.iter().all(is_lang),
            ContrastFilter::Joint => families.iter().any(is_lang) && !families.iter().all(is_lang),
            ContrastFilter::Family(name) => families.iter().any(|f| f == name),
        }
    }

    fn label(f: &Option<ContrastFilter>) -> String {
        match f {
            None => "source".into(),
            Some(ContrastFilter::All) => "source+contrast".into(),
            Some(ContrastFilter::Vision) => "source+vision".into(),
            Some(ContrastFilter::Language) => "source+language".into(),
            Some(ContrastFilter::Joint) => "source+joint".into(),
            Some(ContrastFilter::Family(n)) => format!("source+family:{n}"),
        }
    }
}

/// A configuration after resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedConfig {
    /// Configuration name.
    pub name: String,
    /// Contrast rollouts added to training; `None` for source only.
    pub train: Option<ContrastFilter>,
    /// Contrast rollouts added to calibration; `None` for source only.
    pub cal: Option<ContrastFilter>,
}

/// Everything needed to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentPlan {
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// α values, sorted and deduplicated.
    pub alphas: Vec<f64>,
    /// Probe hyperparameters.
    pub probe: ProbeConfig,
    /// Calibration settings.
    pub calibration: CalibrationConfig,
    /// The configurations.
    pub configs: Vec<ResolvedConfig>,
}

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

impl ExperimentConfig {
    /// Resolves names, filters and ranges; `seeds` overrides the file's seed count.
    pub fn plan(&self, seeds: Option<usize>) -> Result<ExperimentPlan, ExperimentError> {
        let bad = |field: &'static str, message: String| ExperimentError::Config { field, message };
        let n = seeds.unwrap_or(self.seeds);
        if n == 0 {
            return Err(bad("seeds", "must be > 0".into()));
        }
        if self.alphas.is_empty() {
            return Err(bad("alphas", "is empty".into()));
        }
        if let Some(a) = self.alphas.iter().find(|a| !(**a > 0.0 && **a < 1.0)) {
            return Err(bad("alphas", format!("{a} is outside (0, 1)")));
        }
        let mut alphas = self.alphas.clone();
        alphas.sort_by(f64::total_cmp);
        alphas.dedup_by(|a, b| super::same_alpha(*a, *b));
        if !(self.calibration.a_fraction > 0.0 && self.calibration.a_fraction < 1.0) {
            return Err(bad("calibration.a_fraction", "must be in (0, 1)".into()));
        }
        self.probe.validate()?;
        if self.configs.is_empty() {
            return Err(bad("configs", "is empty".into()));
        }
        let mut names = std::collections::BTreeSet::new();
        let mut configs = Vec::new();
        for c in &self.configs {
            if !names.insert(c.name.clone()) {
                return Err(bad("configs.name", format!("{:?} appears twice", c.name)));
            }
            let f = |s: &str, field| {
                ContrastFilter::parse(s).map_err(|m| bad(field, format!("{}: {m}", c.name)))
            };
            configs.push(ResolvedConfig {
                name: c.name.clone(),
                train: f(&c.train_contrast, "configs.train_contrast")?,
                cal: f(&c.cal_contrast, "configs.cal_contrast")?,
            });
        }
        Ok(ExperimentPlan {
            seeds: (0..n as u64).map(|s| self.seed_base + s).collect(),
            alphas,
            probe: self.probe.clone(),
            calibration: self.calibration.clone(),
            configs,
        })
    }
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
    /// Mean detection time over the α grid (see [`AlphaMetrics::det_time`]).
    pub det_time_mean: f64,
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
    /// Configuration names, in order.
    pub configs: Vec<String>,
    /// α values, in order.
    pub alphas: Vec<f64>,
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// One row per configuration, seed and α.
    pub rows: Vec<MetricRow>,
    /// One summary per configuration and seed.
    pub summaries: Vec<SeedSummary>,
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

/// Score curves of the evaluation and the calibration rollouts under one probe.
type ScoredSets = (Vec<Vec<f32>>, Vec<Vec<f32>>);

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
    let cal_set = PaddedSet::from_rollouts(&cal_members, plan.probe.pooling)?;
    let eval_set = PaddedSet::from_rollouts(&eval_members, plan.probe.pooling)?;
    // Calibration pools per configuration: (source success rows, contrast success rows).
    let pools = calibration_pools(plan, &cal_members, &cal_set)?;
    let mut timings = Timings {
        setup_secs: t_setup.elapsed().as_secs_f64(),
        ..Timings::default()
    };
    let eval_rows: Vec<usize> = (0..eval_set.n).collect();
    let cal_rows: Vec<usize> = (0..cal_set.n).collect();
    let n_fail = eval_set.failure.iter().filter(|&&f| f).count();
    let always_failure = always_failure_metrics(plan, &eval_set);
    let recall_grid: Vec<f64> = (0..=RECALL_GRID_STEPS)
        .map(|k| k as f64 / RECALL_GRID_STEPS as f64)
        .collect();

    progress(Progress::Start {
        probes: plan.seeds.len() * train_sets.len(),
    });
    let mut rows = Vec::new();
    let mut summaries = Vec::new();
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
        for (ci, c) in plan.configs.iter().enumerate() {
            let (summary, config_rows) = evaluate_config(
                plan,
                c,
                seed,
                &scored[train_keys[&c.train]],
                &pools[ci],
                &eval_set,
                &recall_grid,
            )?;
            summaries.push(summary);
            rows.extend(config_rows);
        }
        timings.fcp_eval_secs += t2.elapsed().as_secs_f64();
    }
    Ok(ExperimentResult {
        configs: plan.configs.iter().map(|c| c.name.clone()).collect(),
        alphas: plan.alphas.clone(),
        seeds: plan.seeds.clone(),
        rows,
        summaries,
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
    plan: &ExperimentPlan,
    cal_members: &[&RolloutData],
    cal_set: &PaddedSet,
) -> Result<Vec<CalibrationPool>, ExperimentError> {
    let mut pools = Vec::new();
    for c in &plan.configs {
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

/// The "always guess failure" baseline at every α.
fn always_failure_metrics(plan: &ExperimentPlan, eval_set: &PaddedSet) -> Vec<AlphaMetrics> {
    plan.alphas
        .iter()
        .map(|&a| {
            let th = Threshold::always_flag(a);
            let flags: Vec<Option<usize>> = eval_set
                .steps
                .iter()
                .map(|&t| th.first_flag(&vec![0.0; t]))
                .collect();
            alpha_metrics(a, &eval_set.failure, &flags, &eval_set.steps)
        })
        .collect()
}

/// Calibrates configuration `c` for one seed on its pool and evaluates it: its summary and its
/// per-α rows.
fn evaluate_config(
    plan: &ExperimentPlan,
    c: &ResolvedConfig,
    seed: u64,
    scored: &ScoredSets,
    pool: &CalibrationPool,
    eval_set: &PaddedSet,
    recall_grid: &[f64],
) -> Result<(SeedSummary, Vec<MetricRow>), ExperimentError> {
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
    let curves: Vec<&[f32]> = members.iter().map(|&i| cal_curves[i].as_slice()).collect();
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
    let metrics: Vec<AlphaMetrics> = thresholds
        .iter()
        .map(|th| {
            let flags: Vec<Option<usize>> =
                eval_curves.iter().map(|cv| th.first_flag(cv)).collect();
            alpha_metrics(th.alpha, &eval_set.failure, &flags, &eval_set.steps)
        })
        .collect();
    let max_scores: Vec<f64> = eval_curves
        .iter()
        .map(|cv| cv.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64)
        .collect();
    let pr = super::pr_curve(&max_scores, &eval_set.failure);
    let summary = SeedSummary {
        config: c.name.clone(),
        seed,
        marginal_f1: super::alpha_marginal_f1(&metrics),
        full_auc: full_curve_auc(&metrics),
        cumulative_auc: cumulative_auc(&metrics),
        threshold_auc: super::threshold_auc(&max_scores, &eval_set.failure),
        pr_precision: super::pr_on_grid(&pr, recall_grid),
        det_time_mean: metrics.iter().map(|m| m.det_time).sum::<f64>()
            / metrics.len().max(1) as f64,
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
    use crate::eval::stats::mean;

    #[test]
    fn filters_by_modality() {
        let v = ContrastFilter::parse("vision").unwrap().unwrap();
        let l = ContrastFilter::parse("language").unwrap().unwrap();
        let j = ContrastFilter::parse("joint").unwrap().unwrap();
        let f = ContrastFilter::parse("family:lighting").unwrap().unwrap();
        let (vis, lang, both) = (
            "lighting/warm_dim",
            "language/passive",
            "lighting/warm_dim+language/passive",
        );
        assert!(v.matches(vis) && !v.matches(lang) && !v.matches(both));
        assert!(!l.matches(vis) && l.matches(lang) && !l.matches(both));
        assert!(!j.matches(vis) && !j.matches(lang) && j.matches(both));
        assert!(f.matches(vis) && !f.matches(lang) && f.matches(both));
        assert_eq!(ContrastFilter::parse("none").unwrap(), None);
        assert!(ContrastFilter::parse("visual").is_err());
    }

    #[test]
    fn config_parses_and_rejects_unknown_fields() {
        let cfg: ExperimentConfig = toml::from_str(
            "seeds = 3\n[probe]\nhidden_units = 8\n[[configs]]\nname = \"C4v\"\ntrain_contrast = \"vision\"\ncal_contrast = \"vision\"\n",
        )
        .unwrap();
        let plan = cfg.plan(None).unwrap();
        assert_eq!(plan.seeds, vec![0, 1, 2]);
        assert_eq!(plan.configs[0].train, Some(ContrastFilter::Vision));
        assert_eq!(plan.alphas.len(), ALPHA_GRID.len());
        assert!(toml::from_str::<ExperimentConfig>("seed = 3\n").is_err());
        // The config a run writes back parses to the same value.
        let written = toml::to_string(&ExperimentConfig::default()).unwrap();
        assert_eq!(
            toml::from_str::<ExperimentConfig>(&written).unwrap(),
            ExperimentConfig::default()
        );
        let bad: ExperimentConfig =
            toml::from_str("[[configs]]\nname = \"x\"\ntrain_contrast = \"visual\"\n").unwrap();
        let e = bad.plan(None).unwrap_err().to_string();
        assert!(e.contains("train_contrast") && e.contains("visual"), "{e}");
    }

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
        assert_eq!(res.rows.len(), 4 * 3 * ALPHA_GRID.len());
        // The baseline: always guessing failure.
        let p = res.eval_failure_rate;
        assert!((res.always_failure[0].f1 - 2.0 * p / (1.0 + p)).abs() < 1e-12);
    }
}
