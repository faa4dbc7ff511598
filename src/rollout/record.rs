//! Writes an [`Episode`] as one labelled MCAP rollout ([`crate::record`], `docs/record.md`).

use std::path::{Path, PathBuf};

use crate::record::{self, RecordError, RecordOptions, RolloutMeta, RolloutTimings, RolloutWriter};

use super::Episode;

/// What the episode was, besides what happened in it.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeInfo {
    /// Episode id.
    pub id: String,
    /// The task's name.
    pub task: String,
    /// The init (placement seed index).
    pub init: usize,
    /// Seed of the scene (placement) and of a seeded policy's episode stream.
    pub seed: u64,
    /// The instruction sent to the policy.
    pub prompt: String,
    /// Perturbations applied to the scene, language or goal (empty for source rollouts).
    pub perturbation_ids: Vec<String>,
    /// The content hash of the perturbation applied (`None` for a source episode).
    pub perturbation_hash: Option<String>,
    /// The URDF robot's label (`None`: the bundled MJCF Panda).
    pub robot: Option<String>,
    /// The trainer's condition label (`source` for source rollouts).
    pub condition: String,
    /// Dataset split (`src_train`, `src_cal`, `cs_train`, `cs_cal`, `eval`).
    pub split: String,
    /// The policy's address.
    pub policy_address: String,
    /// The policy's metadata frame.
    pub policy_metadata: serde_json::Value,
}

/// `<task>_<init>_<seed>.mcap`, with the init zero-padded and the seed in hex.
pub fn file_name(task: &str, init: usize, seed: u64) -> String {
    format!("{task}_{init:02}_{seed:016x}.mcap")
}

/// The metadata of a finished episode.
pub fn rollout_meta(info: &EpisodeInfo, ep: &Episode) -> RolloutMeta {
    let mut timings = RolloutTimings {
        wall_secs: ep.wall_secs,
        ..Default::default()
    };
    for t in &ep.inference_timings {
        timings.add_inference(t);
    }
    RolloutMeta {
        id: info.id.clone(),
        task: info.task.clone(),
        init: info.init as u32,
        seed: info.seed,
        prompt: info.prompt.clone(),
        perturbation_ids: info.perturbation_ids.clone(),
        perturbation_hash: info.perturbation_hash.clone(),
        robot: info.robot.clone(),
        condition: info.condition.clone(),
        split: info.split.clone(),
        policy_address: info.policy_address.clone(),
        policy_metadata: info.policy_metadata.clone(),
        label: ep.label(),
        termination: ep.termination.reason(),
        steps: ep.steps as u32,
        timings,
        monitor: ep.monitor.as_ref().map(|m| m.meta.clone()),
    }
}

/// Writes `ep` to `path` (`.mcap`, via `.mcap.partial`) and returns the final path. Aborted
/// episodes are written and finished like any other, labelled `aborted`.
pub fn write_episode(
    path: &Path,
    info: &EpisodeInfo,
    ep: &Episode,
    opts: RecordOptions,
) -> Result<PathBuf, RecordError> {
    let mut w = RolloutWriter::create(path, opts)?;
    let mut frames = ep.frames.iter().peekable();
    let mut hidden = ep.hidden.iter().peekable();
    let no_scores = Vec::new();
    let mut scores = ep
        .monitor
        .as_ref()
        .map_or(&no_scores, |m| &m.scores)
        .iter()
        .peekable();
    for s in &ep.trace {
        while let Some(f) = frames.next_if(|f| f.step <= s.step) {
            w.write_image(&f.camera, f.step as u32, &f.image)?;
        }
        while let Some(h) = hidden.next_if(|h| h.step <= s.step) {
            let inference = ep
                .inference_steps
                .iter()
                .position(|&i| i == h.step)
                .unwrap_or(0);
            w.write_hidden(h.step as u32, inference as u32, &h.hidden)?;
        }
        while let Some(m) = scores.next_if(|m| m.step as usize <= s.step) {
            w.write_monitor_score(m)?;
        }
        w.write_step(&record::StepRecord {
            step: s.step as u32,
            ee_pos_m: s.ee_pos_m,
            proprio: s.proprio,
            action: s.action.map(|v| v as f32),
        })?;
    }
    // An aborted step may have inferred without being applied.
    for f in frames {
        w.write_image(&f.camera, f.step as u32, &f.image)?;
    }
    for h in hidden {
        let inference = ep
            .inference_steps
            .iter()
            .position(|&i| i == h.step)
            .unwrap_or(0);
        w.write_hidden(h.step as u32, inference as u32, &h.hidden)?;
    }
    for m in scores {
        w.write_monitor_score(m)?;
    }
    w.finish(&rollout_meta(info, ep))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Hidden, Timing};
    use crate::rollout::{HiddenRecord, StepRecord, Termination};

    fn info() -> EpisodeInfo {
        EpisodeInfo {
            id: "t_00_0".into(),
            task: "t".into(),
            init: 0,
            seed: 9,
            prompt: "p".into(),
            perturbation_ids: vec![],
            perturbation_hash: None,
            robot: None,
            condition: "source".into(),
            split: "src_train".into(),
            policy_address: "ws://x".into(),
            policy_metadata: serde_json::json!({"policy": "x"}),
        }
    }

    #[test]
    fn aborted_episodes_are_finished_files_with_their_hidden_states() {
        let mut ep = Episode::ended_before_start(Termination::PolicyError("boom".into()));
        for s in 0..7 {
            ep.trace.push(StepRecord {
                step: s,
                ee_pos_m: [s as f64, 0.0, 1.0],
                proprio: [0.0; 8],
                action: [0.5; 7],
            });
        }
        ep.steps = 7;
        for s in [0, 5] {
            ep.inference_steps.push(s);
            ep.inference_timings.push(Timing {
                infer_ms: 2.0,
                server_ms: None,
            });
            ep.hidden.push(HiddenRecord {
                step: s,
                hidden: Hidden {
                    shape: vec![3],
                    data: vec![s as f32; 3],
                },
            });
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(file_name("t", 0, 9));
        assert_eq!(path.file_name().unwrap(), "t_00_0000000000000009.mcap");
        let out = write_episode(&path, &info(), &ep, RecordOptions::default()).unwrap();
        assert!(!record::partial_path(&path).exists());
        let r = record::read_rollout(&out).unwrap();
        assert_eq!(r.meta.label, record::Label::Aborted);
        assert_eq!(r.meta.termination, "policy_error: boom");
        assert_eq!(r.meta.timings.inferences, 2);
        assert_eq!(r.steps.len(), 7);
        let stamps: Vec<_> = r.hidden.iter().map(|h| (h.step, h.inference)).collect();
        assert_eq!(stamps, vec![(0, 0), (5, 1)]);
    }
}
