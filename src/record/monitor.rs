//! What the runtime monitor (`rollout|campaign --monitor`) adds to a record: one
//! `/monitor/score` message per inference and a `monitor` entry in the metadata.

use serde::{Deserialize, Serialize};

use super::{Label, RecordError, RolloutWriter};

/// Topic of the monitor's per-inference scores.
pub const TOPIC_MONITOR: &str = "/monitor/score";

/// One monitored inference (`/monitor/score`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitorScore {
    /// Control step of the inference.
    pub step: u32,
    /// 0-based inference index in the episode.
    pub inference: u32,
    /// The detector's score s_t.
    pub score: f32,
    /// The band δ_t; `null` when the band never alarms.
    pub threshold: Option<f64>,
    /// The episode has alarmed at this inference or earlier.
    pub alarm: bool,
}

/// The monitor's account of an episode (`monitor` in the rollout metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitorMeta {
    /// The detector directory, as given.
    pub detector: String,
    /// Configuration the detector was fitted as (`C1`…`C4` or an ablation).
    pub config: String,
    /// Conformal miscoverage level α of the band.
    pub alpha: f64,
    /// Seed the detector was fitted with.
    pub seed: u64,
    /// Whether the episode was to end at the first alarm (label `stopped`).
    pub stop_on_alarm: bool,
    /// Inference index of the first alarm.
    pub alarm_inference: Option<u32>,
    /// Control step of that inference.
    pub alarm_control_step: Option<u32>,
    /// What the goal check said at the alarm step, before its action.
    pub goal_at_alarm: Option<bool>,
    /// Highest score of the recorded inferences.
    pub max_score: Option<f32>,
    /// Stopped episodes only: the label the episode got when played on, unrecorded, past the
    /// stop (never the record's label, never counted as success or failure).
    pub unstopped_label: Option<Label>,
    /// Stopped episodes only: the control steps it took when played on.
    pub unstopped_steps: Option<u32>,
    /// The detector's matched-horizon cut-off for this episode's task, in inferences (`None`:
    /// whole-episode detector, or a record made before the field existed). An alarm at an
    /// inference below it came within the horizon the detector was calibrated over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon_inferences: Option<u32>,
}

/// JSON schema of `/monitor/score`.
pub const SCHEMA: &str = r#"{
  "title": "safecast.MonitorScore",
  "type": "object",
  "properties": {
    "step": {"type": "integer", "description": "control step of the inference"},
    "inference": {"type": "integer", "description": "0-based inference index"},
    "score": {"type": "number", "description": "detector score s_t"},
    "threshold": {"type": ["number", "null"], "description": "band delta_t; null never alarms"},
    "alarm": {"type": "boolean", "description": "the episode has alarmed at or before this inference"}
  },
  "required": ["step", "inference", "score", "threshold", "alarm"]
}"#;

impl RolloutWriter {
    /// Appends one monitored inference (the channel is created on first use).
    pub fn write_monitor_score(&mut self, s: &MonitorScore) -> Result<(), RecordError> {
        let partial = self.partial.clone();
        let ch = match self.ch_monitor {
            Some(c) => c,
            None => {
                let mcap_err = |e: mcap::McapError| RecordError::Mcap {
                    path: partial.clone(),
                    detail: e.to_string(),
                };
                let w = self.writer.as_mut().ok_or_else(|| RecordError::Mcap {
                    path: partial.clone(),
                    detail: "writer already finished".into(),
                })?;
                let schema = w
                    .add_schema("safecast.MonitorScore", "jsonschema", SCHEMA.as_bytes())
                    .map_err(mcap_err)?;
                let c = w
                    .add_channel(schema, TOPIC_MONITOR, "json", &Default::default())
                    .map_err(mcap_err)?;
                self.ch_monitor = Some(c);
                c
            }
        };
        let json = serde_json::to_vec(s).map_err(|e| RecordError::Io {
            path: partial,
            detail: e.to_string(),
        })?;
        self.write(ch, s.step, &json)
    }
}
