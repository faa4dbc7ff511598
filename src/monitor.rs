//! The runtime monitor: a saved detector ([`crate::detector`]) watching a live policy.
//!
//! [`Watch`] is the loaded detector in its online form; [`EpisodeWatch`] is one episode's state
//! (fixed size, whatever the episode length): each hidden state updates the score s_t, which is
//! compared with the band δ_t. The same core runs in the websocket proxy ([`proxy`],
//! `safecast monitor`) and in simulation (`safecast rollout|campaign --monitor`,
//! [`crate::rollout::monitor`]). See `docs/monitor.md`.
//!
//! The score at inference t depends only on the hidden states up to t, so the alarm raised
//! here is the one `safecast detector score` finds on the recorded episode.

#![warn(missing_docs)]

pub mod alarm_log;
pub mod bench;
pub mod proxy;

use std::path::Path;

use serde_json::json;

use crate::dataset::Pooling;
use crate::detector::{Detector, DetectorError, DetectorInfo};
use crate::policy::Hidden;
use crate::probe::ProbeError;
use crate::probe::online::{OnlineProbe, ProbeState};

/// Reply key: the episode's score s_t at this inference.
pub const KEY_SCORE: &str = "safecast/score";
/// Reply key: the band δ_t at this inference (`inf` when the band never alarms).
pub const KEY_THRESHOLD: &str = "safecast/threshold";
/// Reply key: true once the episode has alarmed (s_τ ≥ δ_τ at some τ ≤ t).
pub const KEY_ALARM: &str = "safecast/alarm";
/// Reply key: the inference index of the episode's first alarm, or nil.
pub const KEY_FIRST_ALARM: &str = "safecast/first_alarm_step";
/// Reply key: this inference's index in its episode (0-based).
pub const KEY_STEP: &str = "safecast/step";
/// Reply key: the episode's index on this connection (0-based).
/// Observation key: when its value changes, a new episode starts (stripped before forwarding).
pub const KEY_EPISODE: &str = "safecast/episode";
/// Reply key: the monitor's id of this client connection (as in the alarm log).
pub const KEY_CONNECTION: &str = "safecast/connection";
/// Metadata key: which detector watches.
pub const KEY_MONITOR: &str = "safecast/monitor";

/// Monitor errors.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    /// The detector directory does not load.
    #[error("detector {dir}: {source}")]
    Detector {
        /// The directory, as given.
        dir: String,
        /// The detector's error.
        #[source]
        source: DetectorError,
    },
    /// A hidden state's shape does not fit the detector.
    #[error("hidden state of shape {shape:?}: the detector takes [{dim}] or [K, {dim}]")]
    HiddenShape {
        /// The shape received.
        shape: Vec<usize>,
        /// The detector's hidden dimension D.
        dim: usize,
    },
    /// Scoring with the probe failed.
    #[error(transparent)]
    Probe(#[from] ProbeError),
    /// `--monitor` with the scripted expert, which has no hidden states.
    #[error("--monitor: the scripted expert has no hidden states to score")]
    NoHiddenStates,
}

/// The rollouts' monitor of `--monitor DIR [--stop-on-alarm]` (none without a `dir`), refused
/// for drivers without hidden states.
pub fn rollout_plan(
    dir: Option<&Path>,
    stop_on_alarm: bool,
    driver: &crate::rollout::batch::Driver,
) -> Result<Option<crate::rollout::monitor::MonitorPlan>, MonitorError> {
    let Some(dir) = dir else { return Ok(None) };
    if *driver == crate::rollout::batch::Driver::Scripted {
        return Err(MonitorError::NoHiddenStates);
    }
    let watch = Watch::load(dir)?;
    Ok(Some(crate::rollout::monitor::MonitorPlan {
        watch: std::sync::Arc::new(watch),
        stop_on_alarm,
    }))
}

/// A loaded detector, ready to watch any number of episodes (shared between connections).
#[derive(Debug)]
pub struct Watch {
    detector: Detector,
    online: OnlineProbe,
    /// Where it was loaded from, as given.
    source: String,
}

/// What one inference gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepScore {
    /// Inference index in the episode.
    pub step: usize,
    /// The detector's failure score.
    pub score: f32,
    /// The band δ_t at this inference (`inf` when it never alarms).
    pub threshold: f64,
    /// The episode has alarmed (now or earlier).
    pub alarm: bool,
    /// Inference index of the episode's first alarm, if any.
    pub first_alarm_step: Option<usize>,
    /// This inference raised the episode's first alarm.
    pub raised: bool,
}

/// One episode's monitor state.
#[derive(Debug, Clone)]
pub struct EpisodeWatch {
    state: ProbeState,
    first_alarm: Option<usize>,
    /// Scratch for pooling per-token states.
    pooled: Vec<f32>,
}

impl crate::rollout::monitor::RuntimeWatch for Watch {
    fn identity(&self) -> crate::rollout::monitor::WatchIdentity {
        let i = self.info();
        crate::rollout::monitor::WatchIdentity {
            source: self.source.clone(),
            config: i.config.clone(),
            alpha: i.alpha,
            seed: i.seed,
        }
    }

    fn start_episode(&self) -> Box<dyn crate::rollout::monitor::EpisodeScorer + '_> {
        Box::new(WatchedEpisode {
            watch: self,
            episode: self.episode(),
        })
    }

    fn horizon_cutoff(&self, task: &str) -> Option<usize> {
        self.detector.horizon().cutoff(task).ok().flatten()
    }
}

/// An [`EpisodeWatch`] with its [`Watch`], as the rollouts' monitor hook.
struct WatchedEpisode<'w> {
    watch: &'w Watch,
    episode: EpisodeWatch,
}

impl crate::rollout::monitor::EpisodeScorer for WatchedEpisode<'_> {
    fn observe(&mut self, hidden: &Hidden) -> Result<crate::rollout::monitor::WatchStep, String> {
        let s = self
            .episode
            .observe(self.watch, hidden)
            .map_err(|e| e.to_string())?;
        Ok(crate::rollout::monitor::WatchStep {
            step: s.step,
            score: s.score,
            threshold: s.threshold,
            alarm: s.alarm,
            raised: s.raised,
        })
    }
}

impl Watch {
    /// Loads the detector saved in `dir` (`safecast detector fit`).
    pub fn load(dir: &Path) -> Result<Watch, MonitorError> {
        let source = dir.display().to_string();
        let detector = Detector::load(dir).map_err(|e| MonitorError::Detector {
            dir: source.clone(),
            source: e,
        })?;
        Self::new(detector, source)
    }

    /// Wraps a detector; `source` names it in metadata and records.
    pub fn new(detector: Detector, source: String) -> Result<Watch, MonitorError> {
        let online = detector
            .online_probe()
            .map_err(|e| MonitorError::Detector {
                dir: source.clone(),
                source: e,
            })?;
        Ok(Watch {
            detector,
            online,
            source,
        })
    }

    /// The detector's saved description.
    pub fn info(&self) -> &DetectorInfo {
        self.detector.info()
    }

    /// Where the detector was loaded from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The band δ_t at inference `t`.
    pub fn threshold_at(&self, t: usize) -> f64 {
        self.detector.threshold_at(t)
    }

    /// A fresh episode.
    pub fn episode(&self) -> EpisodeWatch {
        EpisodeWatch {
            state: self.online.start(),
            first_alarm: None,
            pooled: vec![0.0; self.online.dim()],
        }
    }

    /// Which detector, α and configuration is watching (the metadata entry).
    pub fn describe(&self) -> serde_json::Value {
        let i = self.info();
        json!({
            "detector": self.source,
            "config": i.config,
            "alpha": i.alpha,
            "seed": i.seed,
            "probe": i.kind,
            "pooling": i.pooling,
            "hidden_dim": i.hidden_dim,
            "safecast_version": env!("CARGO_PKG_VERSION"),
        })
    }
}

/// Pools `[K, D]` into `out` (length D) exactly as [`crate::dataset::Hidden::pooled`] does.
fn pool_tokens(data: &[f32], tokens: usize, pooling: Pooling, out: &mut [f32]) {
    let d_n = out.len();
    match pooling {
        Pooling::First => out.copy_from_slice(&data[..d_n]),
        Pooling::Last => out.copy_from_slice(&data[(tokens - 1) * d_n..tokens * d_n]),
        Pooling::Mean => {
            out.fill(0.0);
            for k in 0..tokens {
                for (o, v) in out.iter_mut().zip(&data[k * d_n..(k + 1) * d_n]) {
                    *o += v;
                }
            }
            let inv = 1.0 / tokens as f32;
            out.iter_mut().for_each(|o| *o *= inv);
        }
    }
}

impl EpisodeWatch {
    /// Inferences seen.
    pub fn steps(&self) -> usize {
        self.state.steps
    }

    /// The first alarm's inference index, if any.
    pub fn first_alarm(&self) -> Option<usize> {
        self.first_alarm
    }

    /// Scores one inference's hidden state (`[D]`, or `[K, D]` pooled as the detector was).
    pub fn observe(&mut self, watch: &Watch, hidden: &Hidden) -> Result<StepScore, MonitorError> {
        let dim = watch.online.dim();
        let score = match hidden.shape.as_slice() {
            [d] if *d == dim && hidden.data.len() == dim => {
                watch.online.step(&mut self.state, &hidden.data)?
            }
            [k, d] if *k >= 1 && *d == dim && hidden.data.len() == k * d => {
                pool_tokens(&hidden.data, *k, watch.info().pooling, &mut self.pooled);
                watch.online.step(&mut self.state, &self.pooled)?
            }
            _ => {
                return Err(MonitorError::HiddenShape {
                    shape: hidden.shape.clone(),
                    dim,
                });
            }
        };
        let step = self.state.steps - 1;
        let threshold = watch.threshold_at(step);
        let raised = self.first_alarm.is_none() && f64::from(score) >= threshold;
        if raised {
            self.first_alarm = Some(step);
        }
        Ok(StepScore {
            step,
            score,
            threshold,
            alarm: self.first_alarm.is_some(),
            first_alarm_step: self.first_alarm,
            raised,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synth::SynthSpec;
    use crate::dataset::{RolloutData, Split};
    use crate::eval::experiment::ExperimentConfig;

    pub(crate) fn demo_watch(alpha: f64) -> (Watch, crate::dataset::Dataset) {
        let mut cfg = ExperimentConfig {
            seeds: 1,
            ..ExperimentConfig::default()
        };
        cfg.probe.hidden_units = 16;
        cfg.probe.max_epochs = 30;
        let plan = cfg.plan(None).unwrap();
        let ds = SynthSpec::demo(5).generate().unwrap();
        let det = crate::detector::fit(&ds, &plan, "C4", 0, alpha, |_| {}).unwrap();
        (Watch::new(det, "demo".into()).unwrap(), ds)
    }

    /// Watching an episode one hidden state at a time gives the alarm step the batch
    /// detector finds on the whole rollout, for every evaluation rollout.
    #[test]
    fn online_alarms_equal_batch_alarms() {
        let (watch, ds) = demo_watch(0.2);
        let eval: Vec<&RolloutData> = ds
            .rollouts()
            .iter()
            .filter(|r| r.split == Split::Eval)
            .collect();
        let mut alarms = 0;
        for r in eval {
            let batch = watch.detector.scores(r).unwrap();
            let want = watch.detector.alarm(&batch);
            let mut ep = watch.episode();
            let d = r.hidden.dim();
            let pooled = r.hidden.pooled(watch.info().pooling);
            let mut got = None;
            for (t, x) in pooled.chunks_exact(d).enumerate() {
                let h = Hidden {
                    shape: vec![d],
                    data: x.to_vec(),
                };
                let s = ep.observe(&watch, &h).unwrap();
                assert_eq!(s.step, t);
                assert!((s.score - batch[t]).abs() <= 1e-4 * batch[t].abs().max(1.0));
                assert_eq!(s.raised, got.is_none() && s.alarm);
                if s.raised {
                    got = Some(t);
                }
                assert_eq!(s.first_alarm_step, got);
            }
            assert_eq!(got, want, "{}", r.id);
            alarms += got.is_some() as usize;
        }
        assert!(
            alarms > 0,
            "the demo detector should alarm on some rollouts"
        );
    }

    #[test]
    fn tokens_are_pooled_and_bad_shapes_refused() {
        let (watch, _) = demo_watch(0.2);
        let d = watch.info().hidden_dim;
        let mut a = watch.episode();
        let mut b = watch.episode();
        let row: Vec<f32> = (0..d).map(|i| (i as f32 * 0.1).sin()).collect();
        // Two identical tokens pool (mean) to the row itself.
        let tokens = Hidden {
            shape: vec![2, d],
            data: row.iter().chain(&row).copied().collect(),
        };
        let flat = Hidden {
            shape: vec![d],
            data: row,
        };
        assert_eq!(
            a.observe(&watch, &tokens).unwrap().score,
            b.observe(&watch, &flat).unwrap().score
        );
        let bad = Hidden {
            shape: vec![d + 1],
            data: vec![0.0; d + 1],
        };
        let e = a.observe(&watch, &bad).unwrap_err();
        assert!(e.to_string().contains(&format!("[{d}]")), "{e}");
        assert_eq!(a.steps(), 1, "a refused state does not advance the episode");
    }
}
