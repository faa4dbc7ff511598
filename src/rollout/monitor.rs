//! The runtime monitor in simulation: `rollout|campaign --monitor DIR [--stop-on-alarm]`.
//!
//! [`MonitoredActor`] wraps any actor whose inferences carry hidden states and scores each one
//! with a [`RuntimeWatch`] (a saved detector, `crate::monitor::Watch`), as the websocket proxy
//! does. [`MonitoredActor::finish`] attaches the scores and the alarm to the episode; with `stop_on_alarm`, the episode is cut at the alarm:
//! the inference that alarmed is kept, its action is not applied, and the label is `stopped`.
//! The simulation plays on past the stop, unrecorded, so that the record can say what the stop
//! prevented (`unstopped_label`): the monitor never changes what the policy sees, so a stopped
//! record is exactly the first steps of the unmonitored one.
//!
//! [`MonitorSummary`] counts, over records, the failures caught before they ended, the
//! successes interrupted, and the lead time from alarm to episode end.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use crate::record::{self, MonitorMeta, MonitorScore, RolloutMeta};
use crate::scene::Scene;
use crate::types::Hidden;

use super::{ActError, Actor, Decision, Episode, Termination};

/// Which detector watches: what a record keeps of it (and a resumed campaign compares).
#[derive(Debug, Clone, PartialEq)]
pub struct WatchIdentity {
    /// Where the detector was loaded from, as given.
    pub source: String,
    /// Configuration it was fitted as (`C1`…`C4` or an ablation).
    pub config: String,
    /// Conformal miscoverage level α of the band.
    pub alpha: f64,
    /// Seed the detector was fitted with.
    pub seed: u64,
}

/// What one inference gave under a runtime watch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchStep {
    /// Inference index in the episode.
    pub step: usize,
    /// The detector's failure score.
    pub score: f32,
    /// The band at this inference (`inf` when it never alarms).
    pub threshold: f64,
    /// The episode has alarmed (now or earlier).
    pub alarm: bool,
    /// This inference raised the episode's first alarm.
    pub raised: bool,
}

/// A runtime failure detector rollouts can run under. The rollout layer defines the hook and
/// [`crate::monitor::Watch`] (a saved detector) implements it, so rollouts do not depend on
/// the detector stack.
pub trait RuntimeWatch: Send + Sync + std::fmt::Debug {
    /// Which detector this is.
    fn identity(&self) -> WatchIdentity;
    /// A fresh episode's scorer.
    fn start_episode(&self) -> Box<dyn EpisodeScorer + '_>;
    /// The matched-horizon cut-off (inferences) of `task`, if the detector has one.
    fn horizon_cutoff(&self, _task: &str) -> Option<usize> {
        None
    }
}

/// One episode's state under a [`RuntimeWatch`].
pub trait EpisodeScorer {
    /// Scores one inference's hidden state.
    fn observe(&mut self, hidden: &Hidden) -> Result<WatchStep, String>;
}

/// The monitor of a batch of episodes.
#[derive(Debug, Clone)]
pub struct MonitorPlan {
    /// The detector.
    pub watch: Arc<dyn RuntimeWatch>,
    /// End the episode (label `stopped`) at the first alarm.
    pub stop_on_alarm: bool,
}

impl MonitorPlan {
    /// The parts of [`MonitorMeta`] that identify this monitor (for resuming campaigns).
    pub fn same_as(&self, m: Option<&MonitorMeta>) -> bool {
        let i = self.watch.identity();
        m.is_some_and(|m| {
            m.detector == i.source
                && m.config == i.config
                && m.alpha == i.alpha
                && m.seed == i.seed
                && m.stop_on_alarm == self.stop_on_alarm
        })
    }
}

/// What the monitor saw in one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMonitor {
    /// The monitor's account, as stored in the record.
    pub meta: MonitorMeta,
    /// One entry per recorded inference.
    pub scores: Vec<MonitorScore>,
}

#[derive(Debug, Clone, Copy)]
struct AlarmPoint {
    inference: usize,
    step: usize,
    goal_holds: Option<bool>,
    at: Instant,
}

/// An actor under the runtime monitor.
pub struct MonitoredActor<'a> {
    inner: &'a mut dyn Actor,
    plan: &'a MonitorPlan,
    task: &'a str,
    episode: Box<dyn EpisodeScorer + 'a>,
    scores: Vec<MonitorScore>,
    alarm: Option<AlarmPoint>,
}

impl<'a> MonitoredActor<'a> {
    /// Wraps `inner`, scoring each of its inferences of a `task` episode with `plan`'s
    /// detector.
    pub fn new(inner: &'a mut dyn Actor, plan: &'a MonitorPlan, task: &'a str) -> Self {
        Self {
            inner,
            task,
            episode: plan.watch.start_episode(),
            plan,
            scores: Vec::new(),
            alarm: None,
        }
    }

    /// Attaches the monitor's account to `ep` and, under `stop_on_alarm`, cuts it at the alarm.
    pub fn finish(self, mut ep: Episode) -> Episode {
        let i = self.plan.watch.identity();
        let mut meta = MonitorMeta {
            detector: i.source,
            config: i.config,
            alpha: i.alpha,
            seed: i.seed,
            stop_on_alarm: self.plan.stop_on_alarm,
            alarm_inference: self.alarm.map(|a| a.inference as u32),
            alarm_control_step: self.alarm.map(|a| a.step as u32),
            goal_at_alarm: self.alarm.and_then(|a| a.goal_holds),
            max_score: None,
            unstopped_label: None,
            unstopped_steps: None,
            horizon_inferences: self
                .plan
                .watch
                .horizon_cutoff(self.task)
                .and_then(|c| u32::try_from(c).ok()),
        };
        let mut scores = self.scores;
        if let (true, Some(a)) = (self.plan.stop_on_alarm, self.alarm) {
            meta.unstopped_label = Some(ep.label());
            meta.unstopped_steps = Some(ep.steps as u32);
            let played_on = a.at.elapsed().as_secs_f64();
            cut(&mut ep, a.step);
            ep.wall_secs = (ep.wall_secs - played_on).max(0.0);
            ep.termination = Termination::Stopped {
                step: a.step,
                inference: a.inference,
            };
            scores.truncate(a.inference + 1);
        }
        meta.max_score = scores.iter().map(|s| s.score).reduce(f32::max);
        ep.monitor = Some(EpisodeMonitor { meta, scores });
        ep
    }
}

/// Keeps what happened before control step `step` (and the inference made at it).
fn cut(ep: &mut Episode, step: usize) {
    ep.trace.truncate(step);
    ep.target_pos_m.truncate(step);
    ep.steps = step;
    ep.hidden.retain(|h| h.step <= step);
    ep.frames.retain(|f| f.step <= step);
    let kept = ep.inference_steps.iter().filter(|&&s| s <= step).count();
    ep.inference_steps.truncate(kept);
    ep.inference_timings.truncate(kept);
}

impl Actor for MonitoredActor<'_> {
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError> {
        self.episode = self.plan.watch.start_episode();
        self.scores.clear();
        self.alarm = None;
        self.inner.begin(scene)
    }

    fn act(&mut self, scene: &mut Scene, step: usize) -> Result<Decision, ActError> {
        let d = self.inner.act(scene, step)?;
        if d.inference.is_none() {
            return Ok(d);
        }
        let hidden = d.hidden.as_ref().ok_or_else(|| {
            ActError::Monitor(format!(
                "the policy sent no hidden state at step {step}; the monitor scores hidden \
                 states (check hidden_key)"
            ))
        })?;
        let s = self.episode.observe(hidden).map_err(ActError::Monitor)?;
        self.scores.push(MonitorScore {
            step: step as u32,
            inference: s.step as u32,
            score: s.score,
            threshold: s.threshold.is_finite().then_some(s.threshold),
            alarm: s.alarm,
        });
        if s.raised {
            self.alarm = Some(AlarmPoint {
                inference: s.step,
                step,
                goal_holds: super::goal_holds(scene).ok(),
                at: Instant::now(),
            });
        }
        Ok(d)
    }
}

/// Monitor outcomes over records (`--monitor` runs).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MonitorSummary {
    /// Monitored records.
    pub episodes: usize,
    /// Episodes that failed, or were stopped and failed when played on.
    pub failures: usize,
    /// Of those, alarmed before they ended.
    pub failures_caught: usize,
    /// Episodes that succeeded, or were stopped and succeeded when played on.
    pub successes: usize,
    /// Of those, alarmed: interrupted under `--stop-on-alarm` (false alarms).
    pub successes_interrupted: usize,
    /// Records labelled `stopped`.
    pub stopped: usize,
    /// Caught failures whose alarm came before the detector's matched horizon (the part of
    /// the episode its band was calibrated over); all of them for a whole-episode detector.
    pub failures_caught_within_horizon: usize,
    /// Interrupted successes whose alarm came before the matched horizon.
    pub successes_interrupted_within_horizon: usize,
    /// Control steps from each caught failure's alarm to the step its episode ended.
    #[serde(skip)]
    pub lead_steps: Vec<u32>,
}

/// Whether a monitored episode's alarm came before its detector's matched horizon (always,
/// for a whole-episode detector).
fn within(m: &MonitorMeta) -> bool {
    match (m.alarm_inference, m.horizon_inferences) {
        (Some(a), Some(h)) => a < h,
        (Some(_), None) => true,
        (None, _) => false,
    }
}

impl MonitorSummary {
    /// Counts one record (unmonitored and aborted ones are skipped).
    pub fn add(&mut self, meta: &RolloutMeta) {
        self.add_episode(meta.label, meta.steps, meta.monitor.as_ref());
    }

    /// Counts one episode from its label, steps and monitor account.
    pub fn add_episode(&mut self, label: record::Label, steps: u32, m: Option<&MonitorMeta>) {
        let Some(m) = m else { return };
        self.episodes += 1;
        let (outcome, end) = match label {
            record::Label::Stopped => {
                self.stopped += 1;
                (m.unstopped_label, m.unstopped_steps)
            }
            l => (Some(l), Some(steps)),
        };
        match outcome {
            Some(record::Label::Failure) => {
                self.failures += 1;
                if let (Some(t), Some(end)) = (m.alarm_control_step, end) {
                    self.failures_caught += 1;
                    self.failures_caught_within_horizon += within(m) as usize;
                    self.lead_steps.push(end.saturating_sub(t));
                }
            }
            Some(record::Label::Success) => {
                self.successes += 1;
                if m.alarm_control_step.is_some() {
                    self.successes_interrupted += 1;
                    self.successes_interrupted_within_horizon += within(m) as usize;
                }
            }
            _ => {}
        }
    }

    /// Median control steps from alarm to episode end over the caught failures.
    pub fn median_lead_steps(&self) -> Option<f64> {
        let mut v = self.lead_steps.clone();
        if v.is_empty() {
            return None;
        }
        v.sort_unstable();
        let n = v.len();
        Some(if n % 2 == 1 {
            f64::from(v[n / 2])
        } else {
            (f64::from(v[n / 2 - 1]) + f64::from(v[n / 2])) / 2.0
        })
    }

    /// JSON with the median lead time in steps and seconds (`control_dt_secs` per step).
    pub fn json(&self, control_dt_secs: f64) -> serde_json::Value {
        let mut j = serde_json::to_value(self).unwrap_or_default();
        let lead = self.median_lead_steps();
        j["median_lead_steps"] = serde_json::json!(lead);
        j["median_lead_secs"] = serde_json::json!(lead.map(|s| s * control_dt_secs));
        j
    }

    /// One line for people.
    pub fn text(&self, control_dt_secs: f64) -> String {
        let lead = self.median_lead_steps().map_or("-".to_string(), |s| {
            format!("{s} steps ({:.2} s)", s * control_dt_secs)
        });
        format!(
            "monitor: {}/{} failures caught before they ended ({} before the matched horizon), \
             {}/{} successes interrupted ({} before the matched horizon), {} stopped; median \
             lead time {lead}",
            self.failures_caught,
            self.failures,
            self.failures_caught_within_horizon,
            self.successes_interrupted,
            self.successes,
            self.successes_interrupted_within_horizon,
            self.stopped
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::Label;

    fn meta(label: Label, steps: u32, m: Option<MonitorMeta>) -> RolloutMeta {
        RolloutMeta {
            id: "x".into(),
            task: "t".into(),
            init: 0,
            seed: 0,
            prompt: "p".into(),
            perturbation_ids: vec![],
            perturbation_hash: None,
            robot: None,
            condition: String::new(),
            split: "eval".into(),
            policy_address: "p".into(),
            policy_metadata: serde_json::Value::Null,
            label,
            termination: String::new(),
            steps,
            timings: Default::default(),
            monitor: m,
        }
    }

    fn mon(alarm_step: Option<u32>, unstopped: Option<(Label, u32)>) -> MonitorMeta {
        MonitorMeta {
            detector: "d".into(),
            config: "C4".into(),
            alpha: 0.2,
            seed: 0,
            stop_on_alarm: unstopped.is_some(),
            alarm_inference: alarm_step.map(|s| s / 5),
            alarm_control_step: alarm_step,
            goal_at_alarm: alarm_step.map(|_| false),
            max_score: Some(1.0),
            unstopped_label: unstopped.map(|u| u.0),
            unstopped_steps: unstopped.map(|u| u.1),
            horizon_inferences: Some(15),
        }
    }

    /// Stopped records count by what they did when played on; the lead time runs from the
    /// alarm to the natural end; aborted and unmonitored records count nowhere.
    #[test]
    fn summary_counts_caught_failures_interrupted_successes_and_lead() {
        let mut s = MonitorSummary::default();
        s.add(&meta(Label::Failure, 220, Some(mon(Some(100), None))));
        s.add(&meta(Label::Failure, 220, Some(mon(None, None))));
        s.add(&meta(Label::Success, 90, Some(mon(None, None))));
        s.add(&meta(Label::Success, 80, Some(mon(Some(40), None))));
        s.add(&meta(
            Label::Stopped,
            60,
            Some(mon(Some(60), Some((Label::Failure, 220)))),
        ));
        s.add(&meta(
            Label::Stopped,
            20,
            Some(mon(Some(20), Some((Label::Success, 70)))),
        ));
        s.add(&meta(Label::Aborted, 3, Some(mon(None, None))));
        s.add(&meta(Label::Failure, 220, None));
        assert_eq!(s.episodes, 7);
        assert_eq!((s.failures, s.failures_caught), (3, 2));
        assert_eq!((s.successes, s.successes_interrupted), (3, 2));
        assert_eq!(s.stopped, 2);
        // Alarms at inferences 20 and 12 (failures), 8 and 4 (successes); horizon 15.
        assert_eq!(s.failures_caught_within_horizon, 1);
        assert_eq!(s.successes_interrupted_within_horizon, 2);
        assert_eq!(s.median_lead_steps(), Some(140.0)); // (120 + 160) / 2
        let j = s.json(0.05);
        assert_eq!(j["median_lead_secs"], 7.0);
        assert!(
            s.text(0.05).contains("2/3 failures caught"),
            "{}",
            s.text(0.05)
        );
    }
}
