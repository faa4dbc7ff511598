//! A deployable failure detector: one trained probe and its functional-CP band at one α.
//!
//! [`fit`] trains and calibrates it the way the experiment does for one configuration and
//! seed; [`Detector::scores`] and [`Detector::alarm`] run it on a rollout. [`Detector::save`]
//! writes `probe.safetensors` (the probe with its normalisation folded in) and
//! `detector.json` (everything else); [`Detector::load`] reads them back.
//!
//! A score at inference t depends only on the hidden states up to t, so scoring a finished
//! rollout gives the alarm an online monitor would have raised, at the same step.
//!
//! The detector carries the horizon it was fitted with (`crate::eval::horizon`): under the
//! default matched horizon, the per-task cut-offs frozen from the source training rollouts.
//! Its band is calibrated on curves cut to min(cut-off, T), and [`Detector::evaluate`] and
//! [`Detector::alarm_within_horizon`] read the same part of each rollout. A live monitor keeps
//! alarming past the horizon; [`Detector::within_horizon`] says whether an alarm came before it.
//! [`ClockDetector`] is the same band on the clock score s_t = t + 1, the baseline every
//! alarm table shows.

#![warn(missing_docs)]

pub mod validate;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::conformal::{FcpError, Threshold, calibrate_grid};
use crate::dataset::{Dataset, Pooling, RolloutData, Split};
use crate::eval::experiment::{ExperimentPlan, contrast_ok, freeze_horizon, mix};
use crate::eval::horizon::{Horizon, HorizonError, clock_curve};
use crate::probe::{PaddedSet, ProbeError, ProbeKind};

/// Version of the saved layout.
pub const FORMAT: u32 = 1;
const PROBE_FILE: &str = "probe.safetensors";
const INFO_FILE: &str = "detector.json";

/// Detector errors.
#[derive(Debug, thiserror::Error)]
pub enum DetectorError {
    /// The plan has no configuration of this name.
    #[error("no configuration `{name}` (have: {have})")]
    NoConfig {
        /// The name asked for.
        name: String,
        /// The plan's configuration names, comma-separated.
        have: String,
    },
    /// α is outside (0, 1).
    #[error("α = {alpha} is not in (0, 1)")]
    BadAlpha {
        /// The α given.
        alpha: f64,
    },
    /// The dataset has no rollouts of a kind fitting needs.
    #[error("{what}: the dataset has none")]
    NoData {
        /// Which rollouts, e.g. `training rollouts`.
        what: &'static str,
    },
    /// Every training rollout has the same label: a probe cannot learn to tell them apart.
    #[error(
        "the {rollouts} training rollouts are all labelled {label}; a detector needs successes and failures"
    )]
    OneClass {
        /// Training rollouts.
        rollouts: usize,
        /// Their one label.
        label: &'static str,
    },
    /// A rollout's hidden dimension differs from the detector's.
    #[error("rollout {id}: hidden states are {got}-d, the detector takes {want}-d")]
    Dim {
        /// The rollout's id.
        id: String,
        /// Its hidden dimension.
        got: usize,
        /// The detector's.
        want: usize,
    },
    /// Reading or writing a detector file failed.
    #[error("{path}: {detail}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// `detector.json` has another format version.
    #[error("{path}: format {got}, this build reads format {FORMAT}")]
    Format {
        /// The file.
        path: PathBuf,
        /// Its format version.
        got: u32,
    },
    /// A field of `detector.json` holds a value no fitted detector has.
    #[error("{path}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A shared file guard refused (an existing output, a special file).
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    /// Training the probe failed.
    #[error(transparent)]
    Probe(#[from] ProbeError),
    /// Functional CP calibration failed.
    #[error(transparent)]
    Fcp(#[from] FcpError),
    /// The matched horizon cannot be set or applied.
    #[error(transparent)]
    Horizon(#[from] HorizonError),
}

/// What `detector.json` holds besides the probe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorInfo {
    /// Saved-layout version, [`FORMAT`].
    pub format: u32,
    /// Configuration it was fitted as (`C1`…`C4` or an ablation).
    pub config: String,
    /// Seed of the probe's training and the calibration split.
    pub seed: u64,
    /// Miscoverage level α of the band.
    pub alpha: f64,
    /// Probe architecture.
    pub kind: ProbeKind,
    /// How per-token hidden states are pooled.
    pub pooling: Pooling,
    /// Hidden dimension D the probe takes.
    pub hidden_dim: usize,
    /// Band δ_t = μ_t + q·σ_t per inference step; `q = null` never alarms.
    pub band_mu: Vec<f64>,
    /// Band standard deviation σ_t per inference step.
    pub band_sigma: Vec<f64>,
    /// Band quantile q; `None` never alarms.
    pub band_q: Option<f64>,
    /// Rollouts the probe was trained on.
    pub train_rollouts: usize,
    /// Calibration successes that built the band.
    pub calibration_successes: usize,
    /// The horizon the band was calibrated over and alarm tables read: `matched` with the
    /// per-task cut-offs (inferences) frozen from the source training rollouts, or `episode`.
    /// Files written before it existed load as `episode`, which is how they were fitted.
    #[serde(default = "Horizon::episode")]
    pub horizon: Horizon,
}

impl DetectorInfo {
    /// Reads and validates ([`DetectorInfo::validate`]) a `detector.json`.
    pub fn read(path: &Path) -> Result<DetectorInfo, DetectorError> {
        let io = |e: &dyn std::fmt::Display| DetectorError::Io {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        let text = crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)
            .map_err(|e| io(&e.detail()))?;
        Self::parse(&text, path)
    }

    /// Parses and validates the text of a `detector.json` (`path` names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<DetectorInfo, DetectorError> {
        let info: DetectorInfo = serde_json::from_str(text).map_err(|e| DetectorError::Io {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        info.validate(path)?;
        Ok(info)
    }
}

/// The overwrite check of `detector fit --out` (issue 28): a directory that already holds a
/// detector's files is refused, naming them, unless `force`.
pub fn check_out(dir: &Path, force: bool) -> Result<(), DetectorError> {
    let what =
        crate::files::present(dir, &[INFO_FILE, PROBE_FILE]).map(|w| format!("a detector ({w})"));
    Ok(crate::files::refuse_existing(dir, what, force)?)
}

/// How a detector did on a set of labelled rollouts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct AlarmCounts {
    /// Failed rollouts in the set.
    pub failures: usize,
    /// Failed rollouts the detector alarmed on.
    pub failures_alarmed: usize,
    /// Successful rollouts in the set.
    pub successes: usize,
    /// Successful rollouts the detector alarmed on (false alarms).
    pub successes_alarmed: usize,
    /// Σ alarm step / inferences over the alarmed failures.
    pub detection_fraction_sum: f64,
}

impl AlarmCounts {
    /// Counts one rollout of `inferences` steps with its first alarm.
    pub fn add(&mut self, failure: bool, alarm: Option<usize>, inferences: usize) {
        if failure {
            self.failures += 1;
            if let Some(t) = alarm {
                self.failures_alarmed += 1;
                self.detection_fraction_sum += t as f64 / inferences.max(1) as f64;
            }
        } else {
            self.successes += 1;
            self.successes_alarmed += alarm.is_some() as usize;
        }
    }

    /// Fraction of failures alarmed.
    pub fn true_positive_rate(&self) -> Option<f64> {
        (self.failures > 0).then(|| self.failures_alarmed as f64 / self.failures as f64)
    }

    /// Fraction of successes alarmed (FCP bounds it by α when the shift is covered).
    pub fn false_positive_rate(&self) -> Option<f64> {
        (self.successes > 0).then(|| self.successes_alarmed as f64 / self.successes as f64)
    }

    /// Mean alarm time of the alarmed failures, as a fraction of their length.
    pub fn mean_detection_fraction(&self) -> Option<f64> {
        (self.failures_alarmed > 0)
            .then(|| self.detection_fraction_sum / self.failures_alarmed as f64)
    }
}

/// A probe and its band.
#[derive(Debug, Clone)]
pub struct Detector {
    probe: crate::probe::Probe,
    threshold: Threshold,
    info: DetectorInfo,
}

/// Trains the probe of configuration `config` with `seed` on its training split (source plus
/// the configuration's contrast rollouts) and calibrates the band at `alpha` on its
/// calibration successes, as [`crate::eval::experiment::run`] does.
pub fn fit(
    ds: &Dataset,
    plan: &ExperimentPlan,
    config: &str,
    seed: u64,
    alpha: f64,
    on_epoch: impl FnMut(usize),
) -> Result<Detector, DetectorError> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(DetectorError::BadAlpha { alpha });
    }
    let c = plan
        .configs
        .iter()
        .find(|c| c.name == config)
        .ok_or_else(|| DetectorError::NoConfig {
            name: config.to_string(),
            have: plan
                .configs
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
    let rollouts = ds.rollouts();
    let train: Vec<&RolloutData> = rollouts
        .iter()
        .filter(|r| r.split == Split::SrcTrain || contrast_ok(r, Split::CsTrain, &c.train))
        .collect();
    if train.is_empty() {
        return Err(DetectorError::NoData {
            what: "training rollouts",
        });
    }
    let failures = train.iter().filter(|r| r.label.is_failure()).count();
    if failures == 0 || failures == train.len() {
        return Err(DetectorError::OneClass {
            rollouts: train.len(),
            label: if failures == 0 { "success" } else { "failure" },
        });
    }
    let cal: Vec<&RolloutData> = rollouts
        .iter()
        .filter(|r| {
            !r.label.is_failure()
                && (r.split == Split::SrcCal || contrast_ok(r, Split::CsCal, &c.cal))
        })
        .collect();
    if cal.len() < 2 {
        return Err(DetectorError::NoData {
            what: "successful calibration rollouts (at least 2)",
        });
    }
    let horizon = freeze_horizon(ds.rollouts(), plan)?;
    let pooling = plan.probe.pooling;
    let train_set = PaddedSet::from_rollouts(&train, pooling)?;
    let rows: Vec<usize> = (0..train_set.n).collect();
    let (probe, _) = crate::probe::train(&train_set, &rows, &plan.probe, mix(seed, 1), on_epoch)?;
    let cal_set = PaddedSet::from_rollouts(&cal, pooling)?;
    let cal_rows: Vec<usize> = (0..cal_set.n).collect();
    let curves = probe.score(&cal_set, &cal_rows)?;
    let threshold = calibrate_cut(&horizon, &cal, &curves, plan, seed, alpha)?;
    let info = DetectorInfo {
        format: FORMAT,
        config: config.to_string(),
        seed,
        alpha,
        kind: probe.kind(),
        pooling,
        hidden_dim: train_set.dim,
        band_mu: threshold.mu.clone(),
        band_sigma: threshold.sigma.clone(),
        band_q: threshold.q.is_finite().then_some(threshold.q),
        train_rollouts: train.len(),
        calibration_successes: cal.len(),
        horizon,
    };
    Ok(Detector {
        probe,
        threshold,
        info,
    })
}

/// Calibrates the band at `alpha` on the calibration curves cut to their horizon, with the
/// A/B split the experiment uses for `seed`.
fn calibrate_cut(
    horizon: &Horizon,
    cal: &[&RolloutData],
    curves: &[Vec<f32>],
    plan: &ExperimentPlan,
    seed: u64,
    alpha: f64,
) -> Result<Threshold, DetectorError> {
    let refs = cal
        .iter()
        .zip(curves)
        .map(|(r, c)| horizon.truncate(&r.task, c))
        .collect::<Result<Vec<&[f32]>, _>>()?;
    let mut rng = ChaCha8Rng::seed_from_u64(mix(seed, 1000));
    let mut th = calibrate_grid(
        &refs,
        &[alpha],
        plan.calibration.a_fraction,
        plan.calibration.rule,
        &mut rng,
    )?;
    Ok(th.remove(0))
}

/// The successful source-calibration rollouts of `ds` (what C1 and the clock calibrate on).
fn source_calibration(ds: &Dataset) -> Vec<&RolloutData> {
    ds.rollouts()
        .iter()
        .filter(|r| r.split == Split::SrcCal && !r.label.is_failure())
        .collect()
}

/// Alarm counts per group: `alarm` gives each rollout's first alarm and scored length.
fn count_by_group<'a>(
    rollouts: impl IntoIterator<Item = &'a RolloutData>,
    group: impl Fn(&RolloutData) -> String,
    mut alarm: impl FnMut(&RolloutData) -> Result<(Option<usize>, usize), DetectorError>,
) -> Result<std::collections::BTreeMap<String, AlarmCounts>, DetectorError> {
    let mut out = std::collections::BTreeMap::<String, AlarmCounts>::new();
    for r in rollouts {
        let (a, len) = alarm(r)?;
        out.entry(group(r))
            .or_default()
            .add(r.label.is_failure(), a, len);
    }
    Ok(out)
}

/// The clock baseline as a detector: the score s_t = t + 1 (elapsed inferences) through the
/// same FCP band, calibrated on the source calibration successes over the same horizon. What
/// it catches, it catches by the episode's length alone.
#[derive(Debug, Clone)]
pub struct ClockDetector {
    threshold: Threshold,
    horizon: Horizon,
}

impl ClockDetector {
    /// Calibrates the clock band at `alpha` with `seed`'s A/B split, on the source
    /// calibration successes of `ds`, over `plan`'s horizon.
    pub fn fit(
        ds: &Dataset,
        plan: &ExperimentPlan,
        seed: u64,
        alpha: f64,
    ) -> Result<ClockDetector, DetectorError> {
        if !(alpha > 0.0 && alpha < 1.0) {
            return Err(DetectorError::BadAlpha { alpha });
        }
        let horizon = freeze_horizon(ds.rollouts(), plan)?;
        let cal = source_calibration(ds);
        if cal.len() < 2 {
            return Err(DetectorError::NoData {
                what: "successful source-calibration rollouts (at least 2)",
            });
        }
        let curves: Vec<Vec<f32>> = cal.iter().map(|r| clock_curve(r.steps())).collect();
        let threshold = calibrate_cut(&horizon, &cal, &curves, plan, seed, alpha)?;
        Ok(ClockDetector { threshold, horizon })
    }

    /// Alarm counts per group, over each rollout's horizon.
    pub fn evaluate<'a>(
        &self,
        rollouts: impl IntoIterator<Item = &'a RolloutData>,
        group: impl Fn(&RolloutData) -> String,
    ) -> Result<std::collections::BTreeMap<String, AlarmCounts>, DetectorError> {
        count_by_group(rollouts, group, |r| {
            let len = self.horizon.length(&r.task, r.steps())?;
            Ok((self.threshold.first_flag(&clock_curve(len)), len))
        })
    }
}

impl Detector {
    /// What `detector.json` holds.
    pub fn info(&self) -> &DetectorInfo {
        &self.info
    }

    /// The probe in its one-inference-at-a-time form (for a live monitor).
    pub fn online_probe(&self) -> Result<crate::probe::online::OnlineProbe, DetectorError> {
        Ok(crate::probe::online::OnlineProbe::new(&self.probe)?)
    }

    /// The band δ_t at inference step `t`.
    pub fn threshold_at(&self, t: usize) -> f64 {
        self.threshold.at(t)
    }

    /// Inferences the band was calibrated over (past them δ keeps its last value).
    pub fn band_len(&self) -> usize {
        self.threshold.mu.len()
    }

    /// The score curve s_t of one rollout (one value per inference).
    pub fn scores(&self, r: &RolloutData) -> Result<Vec<f32>, DetectorError> {
        if r.hidden.dim() != self.info.hidden_dim {
            return Err(DetectorError::Dim {
                id: r.id.clone(),
                got: r.hidden.dim(),
                want: self.info.hidden_dim,
            });
        }
        let set = PaddedSet::from_rollouts(&[r], self.info.pooling)?;
        Ok(self.probe.score(&set, &[0])?.remove(0))
    }

    /// The first inference step whose score reaches the band, if any, over the whole curve
    /// (what a live monitor raises).
    pub fn alarm(&self, scores: &[f32]) -> Option<usize> {
        self.threshold.first_flag(scores)
    }

    /// The horizon the detector was fitted with.
    pub fn horizon(&self) -> &Horizon {
        &self.info.horizon
    }

    /// How many of a `task` rollout's `inferences` the detector's figures read.
    pub fn scored_length(&self, task: &str, inferences: usize) -> Result<usize, DetectorError> {
        Ok(self.info.horizon.length(task, inferences)?)
    }

    /// Whether an alarm at inference `alarm` of a `task` episode came before the horizon
    /// (always true in the whole-episode mode).
    pub fn within_horizon(&self, task: &str, alarm: usize) -> Result<bool, DetectorError> {
        Ok(self.info.horizon.cutoff(task)?.is_none_or(|c| alarm < c))
    }

    /// The first alarm within the horizon of a `task` rollout, and the scored length.
    pub fn alarm_within_horizon(
        &self,
        task: &str,
        scores: &[f32],
    ) -> Result<(Option<usize>, usize), DetectorError> {
        let cut = self.info.horizon.truncate(task, scores)?;
        Ok((self.threshold.first_flag(cut), cut.len()))
    }

    /// Alarm counts per group of `rollouts` (`group` names each rollout's group), sorted by
    /// group, each rollout read over its horizon.
    pub fn evaluate<'a>(
        &self,
        rollouts: impl IntoIterator<Item = &'a RolloutData>,
        group: impl Fn(&RolloutData) -> String,
    ) -> Result<std::collections::BTreeMap<String, AlarmCounts>, DetectorError> {
        count_by_group(rollouts, group, |r| {
            let s = self.scores(r)?;
            self.alarm_within_horizon(&r.task, &s)
        })
    }

    /// Writes `dir/probe.safetensors` and `dir/detector.json`.
    pub fn save(&self, dir: &Path) -> Result<(), DetectorError> {
        let io = |path: &Path, e: &dyn std::fmt::Display| DetectorError::Io {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        std::fs::create_dir_all(dir).map_err(|e| io(dir, &e))?;
        let tensors: HashMap<String, Tensor> = self.probe.to_tensors()?.into_iter().collect();
        let probe_path = dir.join(PROBE_FILE);
        candle_core::safetensors::save(&tensors, &probe_path).map_err(|e| io(&probe_path, &e))?;
        let info_path = dir.join(INFO_FILE);
        let json = serde_json::to_string_pretty(&self.info).map_err(|e| io(&info_path, &e))?;
        std::fs::write(&info_path, json).map_err(|e| io(&info_path, &e))
    }

    /// Reads a detector written by [`Detector::save`].
    pub fn load(dir: &Path) -> Result<Detector, DetectorError> {
        let io = |path: &Path, e: &dyn std::fmt::Display| DetectorError::Io {
            path: path.to_path_buf(),
            detail: e.to_string(),
        };
        let info_path = dir.join(INFO_FILE);
        let info = DetectorInfo::read(&info_path)?;
        let probe_path = dir.join(PROBE_FILE);
        crate::files::check_regular(&probe_path).map_err(|e| io(&probe_path, &e.detail()))?;
        let tensors = candle_core::safetensors::load(&probe_path, &Device::Cpu)
            .map_err(|e| io(&probe_path, &e))?;
        let probe = crate::probe::Probe::from_tensors(info.kind, &tensors)
            .map_err(|e| io(&probe_path, &e))?;
        if probe.input_dim() != info.hidden_dim {
            return Err(io(
                &probe_path,
                &format!(
                    "probe takes {}-d input, detector.json says {}",
                    probe.input_dim(),
                    info.hidden_dim
                ),
            ));
        }
        let threshold = Threshold {
            alpha: info.alpha,
            mu: info.band_mu.clone(),
            sigma: info.band_sigma.clone(),
            q: info.band_q.unwrap_or(f64::INFINITY),
        };
        Ok(Detector {
            probe,
            threshold,
            info,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synth::SynthSpec;
    use crate::eval::experiment::ExperimentConfig;

    fn plan() -> ExperimentPlan {
        let mut cfg = ExperimentConfig {
            seeds: 1,
            ..ExperimentConfig::default()
        };
        cfg.probe.hidden_units = 16;
        cfg.probe.max_epochs = 30;
        cfg.plan(None).unwrap()
    }

    /// A saved and loaded detector scores exactly like the fitted one, and it separates the
    /// synthetic failures from the successes better than chance.
    #[test]
    fn fit_save_load_scores_alike_and_detects() {
        let ds = SynthSpec::demo(5).generate().unwrap();
        let det = fit(&ds, &plan(), "C4", 0, 0.2, |_| {}).unwrap();
        let dir = tempfile::tempdir().unwrap();
        det.save(dir.path()).unwrap();
        let back = Detector::load(dir.path()).unwrap();
        assert_eq!(back.info(), det.info());
        let eval: Vec<&RolloutData> = ds
            .rollouts()
            .iter()
            .filter(|r| r.split == Split::Eval)
            .collect();
        let (mut tp, mut fp, mut n_fail, mut n_succ) = (0, 0, 0, 0);
        for r in &eval {
            let a = det.scores(r).unwrap();
            let b = back.scores(r).unwrap();
            assert_eq!(a.len(), r.steps());
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() <= 1e-4 * x.abs().max(1.0), "{x} vs {y}");
            }
            let alarmed = det.alarm(&a).is_some();
            assert_eq!(alarmed, back.alarm(&b).is_some());
            if r.label.is_failure() {
                n_fail += 1;
                tp += alarmed as usize;
            } else {
                n_succ += 1;
                fp += alarmed as usize;
            }
        }
        let tpr = tp as f64 / n_fail as f64;
        let fpr = fp as f64 / n_succ as f64;
        assert!(tpr > fpr + 0.2, "TPR {tpr:.2} vs FPR {fpr:.2}");
    }

    /// The saved detector carries the cut-offs frozen from the source training rollouts,
    /// reads each rollout only up to min(cut-off, T), and a file without them loads as a
    /// whole-episode detector.
    #[test]
    fn horizon_is_frozen_saved_and_applied() {
        let ds = SynthSpec::no_signal(2).generate().unwrap();
        let det = fit(&ds, &plan(), "C1", 0, 0.2, |_| {}).unwrap();
        let h = det.horizon();
        assert_eq!(h.mode, crate::eval::horizon::HorizonMode::Matched);
        for (task, &c) in &h.cutoffs {
            let shortest = ds
                .rollouts()
                .iter()
                .filter(|r| r.split == Split::SrcTrain && &r.task == task)
                .map(|r| r.steps())
                .min();
            assert_eq!(Some(c), shortest, "{task}");
        }
        let (task, &cut) = h.cutoffs.iter().next().unwrap();
        assert!(det.band_len() <= h.cutoffs.values().copied().max().unwrap());
        // A failure runs to 44 inferences: only its first `cut` are read.
        let r = ds
            .rollouts()
            .iter()
            .find(|r| r.split == Split::Eval && r.label.is_failure() && &r.task == task)
            .unwrap();
        let s = det.scores(r).unwrap();
        assert_eq!(s.len(), 44);
        let (alarm, len) = det.alarm_within_horizon(task, &s).unwrap();
        assert_eq!(len, cut);
        assert!(alarm.is_none_or(|a| a < cut));
        assert!(det.within_horizon(task, cut - 1).unwrap());
        assert!(!det.within_horizon(task, cut).unwrap());
        let dir = tempfile::tempdir().unwrap();
        det.save(dir.path()).unwrap();
        let back = Detector::load(dir.path()).unwrap();
        assert_eq!(back.horizon(), h);
        // An older file (no `horizon`) loads as whole-episode.
        let path = dir.path().join(INFO_FILE);
        let mut j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        j.as_object_mut().unwrap().remove("horizon");
        std::fs::write(&path, j.to_string()).unwrap();
        let old = Detector::load(dir.path()).unwrap();
        assert_eq!(old.horizon(), &Horizon::episode());
        assert_eq!(old.alarm_within_horizon(task, &s).unwrap().1, 44);
    }

    /// The clock baseline alarms on elapsed inferences alone: at the matched horizon every
    /// rollout at least as long as its cut-off looks the same to it.
    #[test]
    fn clock_detector_reads_only_length() {
        let ds = SynthSpec::no_signal(2).generate().unwrap();
        let clock = ClockDetector::fit(&ds, &plan(), 0, 0.2).unwrap();
        let eval: Vec<&RolloutData> = ds
            .rollouts()
            .iter()
            .filter(|r| r.split == Split::Eval)
            .collect();
        let counts = clock
            .evaluate(eval.iter().copied(), |_| "all".into())
            .unwrap();
        let c = counts["all"];
        assert_eq!(c.failures + c.successes, eval.len());
        // Failures (all 44 long) are alarmed exactly like full-length successes.
        let tpr = c.true_positive_rate().unwrap();
        let fpr = c.false_positive_rate().unwrap();
        assert!(tpr <= fpr + 0.15, "TPR {tpr} FPR {fpr}");
        let mut whole = plan();
        whole.eval.horizon = crate::eval::horizon::HorizonMode::Episode;
        let clock = ClockDetector::fit(&ds, &whole, 0, 0.2).unwrap();
        let c = clock
            .evaluate(eval.iter().copied(), |_| "all".into())
            .unwrap()["all"];
        // Over whole episodes the clock catches every failure.
        assert_eq!(c.true_positive_rate(), Some(1.0));
    }

    #[test]
    fn bad_requests_and_files_are_errors() {
        let ds = SynthSpec::demo(5).generate().unwrap();
        let e = fit(&ds, &plan(), "C9", 0, 0.2, |_| {}).unwrap_err();
        assert!(
            e.to_string().contains("C9") && e.to_string().contains("C4"),
            "{e}"
        );
        assert!(matches!(
            fit(&ds, &plan(), "C1", 0, 1.5, |_| {}),
            Err(DetectorError::BadAlpha { .. })
        ));
        let dir = tempfile::tempdir().unwrap();
        let e = Detector::load(dir.path()).unwrap_err();
        assert!(e.to_string().contains("detector.json"), "{e}");
        let det = fit(&ds, &plan(), "C1", 0, 0.2, |_| {}).unwrap();
        det.save(dir.path()).unwrap();
        let info = std::fs::read_to_string(dir.path().join(INFO_FILE)).unwrap();
        std::fs::write(
            dir.path().join(INFO_FILE),
            info.replace("\"format\": 1", "\"format\": 7"),
        )
        .unwrap();
        assert!(matches!(
            Detector::load(dir.path()),
            Err(DetectorError::Format { got: 7, .. })
        ));
    }
}
