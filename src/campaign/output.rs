//! What a campaign writes and reports besides its records: label counts, `rejection.jsonl`,
//! `conditions.md`, `detector_eval.md` and the monitor summary.

#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use serde_json::json;

use super::{CampaignError, Job, Stage, Verdict};
use crate::dtw::Decision;
use crate::record::{Label, RolloutRecord};
use crate::report::pct;

/// Success / failure / aborted / stopped counts (the last two are neither success nor failure).
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct Counts {
    /// Rollouts labelled `success`.
    pub success: usize,
    /// Rollouts labelled `failure`.
    pub failure: usize,
    /// Rollouts labelled `aborted`.
    pub aborted: usize,
    /// Rollouts labelled `stopped`.
    pub stopped: usize,
}

impl Counts {
    /// Counts one more rollout labelled `label`.
    pub fn add(&mut self, label: Label) {
        match label {
            Label::Success => self.success += 1,
            Label::Failure => self.failure += 1,
            Label::Aborted => self.aborted += 1,
            Label::Stopped => self.stopped += 1,
        }
    }

    /// Successes over successes and failures, `None` when there are neither.
    pub fn success_rate(&self) -> Option<f64> {
        let n = self.success + self.failure;
        (n > 0).then(|| self.success as f64 / n as f64)
    }
}

/// α of the campaign's saved detector.
pub const DETECTOR_ALPHA: f64 = 0.2;

/// Alarm rates per evaluation shift family for each fitted detector.
pub fn detector_table(
    by_config: &[(String, BTreeMap<String, crate::detector::AlarmCounts>)],
    horizon: &str,
) -> String {
    let mut md = format!(
        "Detectors at α = {DETECTOR_ALPHA} (seed 0) on the evaluation rollouts, per shift family: \
         failures alarmed (true positives) / successes alarmed (false alarms). Horizon: \
         {horizon}. `Clock` alarms on elapsed inferences alone (same band, source \
         calibration).\n\n| shift | failures | successes |"
    );
    for (name, _) in by_config {
        md.push_str(&format!(" {name} failures alarmed | {name} false alarms |"));
    }
    md.push_str("\n|---|---|---|");
    md.push_str(&"---|---|".repeat(by_config.len()));
    md.push('\n');
    let Some((_, first)) = by_config.first() else {
        return md;
    };
    let mut total = vec![crate::detector::AlarmCounts::default(); by_config.len()];
    for (family, c0) in first {
        md.push_str(&format!(
            "| {family} | {} | {} |",
            c0.failures, c0.successes
        ));
        for (k, (_, counts)) in by_config.iter().enumerate() {
            let c = counts.get(family).copied().unwrap_or_default();
            md.push_str(&format!(
                " {} | {} |",
                pct(c.true_positive_rate()),
                pct(c.false_positive_rate())
            ));
            let t = &mut total[k];
            t.failures += c.failures;
            t.failures_alarmed += c.failures_alarmed;
            t.successes += c.successes;
            t.successes_alarmed += c.successes_alarmed;
        }
        md.push('\n');
    }
    md.push_str(&format!(
        "| **all** | {} | {} |",
        total[0].failures, total[0].successes
    ));
    for t in &total {
        md.push_str(&format!(
            " {} | {} |",
            pct(t.true_positive_rate()),
            pct(t.false_positive_rate())
        ));
    }
    md.push('\n');
    md
}

/// Success rate per stage and condition, as a Markdown table.
pub fn conditions_table(by_condition: &BTreeMap<(Stage, String), Counts>) -> String {
    let mut md = String::from(
        "| stage | condition | success | failure | aborted | stopped | success rate |\n|---|---|---|---|---|---|---|\n",
    );
    for ((stage, condition), c) in by_condition {
        md.push_str(&format!(
            "| {} | {condition} | {} | {} | {} | {} | {} |\n",
            stage.as_str(),
            c.success,
            c.failure,
            c.aborted,
            c.stopped,
            c.success_rate()
                .map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r))
        ));
    }
    md
}

/// Refuses to resume over a finished record made under another monitor setting (its label
/// and alarm would not mean the same).
pub fn check_monitor(
    path: &Path,
    rec: &RolloutRecord,
    monitor: Option<&crate::rollout::monitor::MonitorPlan>,
) -> Result<(), CampaignError> {
    let same = match monitor {
        None => rec.meta.monitor.is_none(),
        Some(m) => m.same_as(rec.meta.monitor.as_ref()),
    };
    if same {
        return Ok(());
    }
    Err(CampaignError::MonitorMismatch {
        path: path.to_path_buf(),
        recorded: rec
            .meta
            .monitor
            .as_ref()
            .map_or("without a monitor".to_string(), |m| {
                format!(
                    "under monitor {} (stop_on_alarm {})",
                    m.detector, m.stop_on_alarm
                )
            }),
        asked: monitor.map_or("no monitor".to_string(), |m| {
            format!(
                "monitor {} (stop_on_alarm {})",
                m.watch.identity().source,
                m.stop_on_alarm
            )
        }),
    })
}

/// What a job's record must say about itself to be reused by a resume.
#[derive(Debug, Clone, Copy)]
pub struct JobIdentity<'a> {
    /// The job.
    pub job: &'a Job,
    /// The task's name in the campaign's suite.
    pub task: &'a str,
    /// The content hash of the job's perturbation now (`None` for a source job).
    pub perturbation_hash: Option<&'a str>,
    /// The policy address the records must name; `None` when a campaign-started server picks
    /// its port per run, so the address cannot be compared.
    pub policy: Option<&'a str>,
    /// The URDF robot's label the records must name (`None`: the bundled MJCF Panda).
    pub robot: Option<&'a str>,
}

/// Checks that the record at `path` is the one `want`'s job would write: its id (the job's
/// stem), task, init, split and policy, and, when the record stores one, the content hash of
/// its perturbation. A record copied in from elsewhere, or made under a perturbation file
/// since edited, is refused, naming the file and the field; nothing is overwritten.
pub fn check_identity(
    path: &Path,
    rec: &RolloutRecord,
    want: &JobIdentity<'_>,
) -> Result<(), CampaignError> {
    let m = &rec.meta;
    let foreign = |field: &'static str, expected: String, found: String| {
        Err(CampaignError::ForeignRecord {
            path: path.to_path_buf(),
            field,
            expected,
            found,
        })
    };
    let stem = want.job.stem();
    if m.id != stem {
        return foreign("id", stem, m.id.clone());
    }
    if m.task != want.task {
        return foreign("task", want.task.to_string(), m.task.clone());
    }
    if m.init as usize != want.job.init {
        return foreign("init", want.job.init.to_string(), m.init.to_string());
    }
    if m.split != want.job.stage.as_str() {
        return foreign(
            "split",
            want.job.stage.as_str().to_string(),
            m.split.clone(),
        );
    }
    if let Some(policy) = want.policy
        && m.policy_address != policy
    {
        return foreign(
            "policy_address",
            policy.to_string(),
            m.policy_address.clone(),
        );
    }
    if m.robot.as_deref() != want.robot {
        let name = |r: Option<&str>| r.unwrap_or("the MJCF Panda").to_string();
        return foreign("robot", name(want.robot), name(m.robot.as_deref()));
    }
    match (want.perturbation_hash, m.perturbation_hash.as_deref()) {
        (Some(now), Some(then)) if now != then => Err(CampaignError::StalePerturbation {
            path: path.to_path_buf(),
            id: want.job.perturbation.clone().unwrap_or_default(),
            recorded: then.to_string(),
            now: now.to_string(),
        }),
        (None, Some(then)) => foreign("perturbation_hash", "none".to_string(), then.to_string()),
        _ => Ok(()),
    }
}

/// The monitor's outcomes per stage and overall, as text lines and as JSON.
pub fn monitor_summary(
    jobs: &[Job],
    records: &[RolloutRecord],
    m: &crate::rollout::monitor::MonitorPlan,
) -> (String, serde_json::Value) {
    use crate::rollout::monitor::MonitorSummary;
    let dt = 1.0 / crate::sim::CONTROL_HZ;
    let mut all = MonitorSummary::default();
    let mut by_stage = BTreeMap::<Stage, MonitorSummary>::new();
    for (job, rec) in jobs.iter().zip(records) {
        all.add(&rec.meta);
        by_stage.entry(job.stage).or_default().add(&rec.meta);
    }
    let mut text = String::new();
    for (stage, s) in &by_stage {
        text.push_str(&format!("{:<9} {}\n", stage.as_str(), s.text(dt)));
    }
    text.push_str(&format!("all       {}", all.text(dt)));
    let i = m.watch.identity();
    let mut j = all.json(dt);
    j["detector"] = json!(i.source);
    j["config"] = json!(i.config);
    j["alpha"] = json!(i.alpha);
    j["stop_on_alarm"] = json!(m.stop_on_alarm);
    j["stages"] = by_stage
        .iter()
        .map(|(s, v)| (s.as_str().to_string(), v.json(dt)))
        .collect::<serde_json::Map<_, _>>()
        .into();
    (text, j)
}

/// One line per stage: its label counts and success rate.
pub fn stages_text(by_stage: &BTreeMap<Stage, Counts>) -> String {
    let mut lines = Vec::new();
    for (stage, c) in by_stage {
        lines.push(format!(
            "{:<9} {:>4} success {:>4} failure {:>3} aborted {:>3} stopped  success rate {}",
            stage.as_str(),
            c.success,
            c.failure,
            c.aborted,
            c.stopped,
            c.success_rate()
                .map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r))
        ));
    }
    lines.join("\n")
}

/// Writes one JSON line per contrast candidate: its job, decision, DTW distance and split.
pub fn write_rejection(path: &Path, verdicts: &[Verdict]) -> Result<(), CampaignError> {
    let io = |what| move |source| CampaignError::io(what, path, source);
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io("creating"))?);
    for v in verdicts {
        let (decision, distance) = match v.decision {
            Decision::Accepted { min_distance } => ("accepted", min_distance),
            Decision::TooClose { distance, .. } => ("too_close", Some(distance)),
            Decision::PoolFull => ("pool_full", None),
        };
        let line = json!({
            "stem": v.job.stem(), "task": v.job.task, "init": v.job.init,
            "perturbation": v.job.perturbation, "decision": decision,
            "distance": distance, "split": v.split,
        });
        writeln!(f, "{line}").map_err(io("writing"))?;
    }
    f.flush().map_err(io("writing"))
}
