//! Replaying recorded campaign episodes in-process, to get their camera frames back.
//!
//! An episode is a function of its task, init, perturbation and in-process policy (and its
//! seed), so running the job again gives the same episode. A replay runs the job as the
//! campaign did ([`super::run::batch_plan`]), but with every inference's camera frames kept
//! and without a monitor, into a scratch directory; then it reads the replay's record back and
//! compares it with the original: label, steps and the end-effector path bit for bit
//! ([`ReplayCheck`]). Policies behind a server may not be deterministic and are never replayed.

#![warn(missing_docs)]

use std::path::{Path, PathBuf};

use super::{Job, Resolved, RunPlan};
use crate::policy::{PolicyAddress, PolicyConfig};
use crate::record::{FrameRecord, ImageMode, Label, RolloutRecord};
use crate::rollout::batch::{BatchJob, run_batch};
use crate::scene::AssetLibrary;
use crate::types::Image;

/// How a replay compares with its record.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayCheck {
    /// The record's stem.
    pub stem: String,
    /// Label of the record and of the replay.
    pub label: (Label, Label),
    /// Control steps of the record and of the replay.
    pub steps: (u32, u32),
    /// First control step whose end-effector position differs in any bit (or where one path
    /// ends before the other); `None` when the paths are identical.
    pub ee_first_difference: Option<usize>,
}

impl ReplayCheck {
    /// Compares a replay with its record.
    pub fn of(original: &RolloutRecord, replay: &RolloutRecord) -> ReplayCheck {
        let a: Vec<[u64; 3]> = original.steps.iter().map(|s| bits(s.ee_pos_m)).collect();
        let b: Vec<[u64; 3]> = replay.steps.iter().map(|s| bits(s.ee_pos_m)).collect();
        let ee_first_difference = (0..a.len().max(b.len())).find(|&k| a.get(k) != b.get(k));
        ReplayCheck {
            stem: original.meta.id.clone(),
            label: (original.meta.label, replay.meta.label),
            steps: (original.meta.steps, replay.meta.steps),
            ee_first_difference,
        }
    }

    /// Same label, same steps and the same end-effector path, bit for bit.
    pub fn matches(&self) -> bool {
        self.label.0 == self.label.1
            && self.steps.0 == self.steps.1
            && self.ee_first_difference.is_none()
    }

    /// One line: what matched or what differed.
    pub fn text(&self) -> String {
        if self.matches() {
            return format!(
                "{}: replay matches (label {}, {} steps, end-effector path bit for bit)",
                self.stem,
                self.label.0.as_str(),
                self.steps.0
            );
        }
        let mut parts = Vec::new();
        if self.label.0 != self.label.1 {
            parts.push(format!(
                "label {} recorded, {} replayed",
                self.label.0.as_str(),
                self.label.1.as_str()
            ));
        }
        if self.steps.0 != self.steps.1 {
            parts.push(format!(
                "{} steps recorded, {} replayed",
                self.steps.0, self.steps.1
            ));
        }
        if let Some(k) = self.ee_first_difference {
            parts.push(format!("end-effector path differs from step {k}"));
        }
        format!("{}: replay differs: {}", self.stem, parts.join("; "))
    }
}

fn bits(p: [f64; 3]) -> [u64; 3] {
    p.map(f64::to_bits)
}

/// Why a policy cannot be replayed here, or `None` when it can: only in-process policies
/// (`reference`, `learned`, …) are replayed.
pub fn not_replayable(policy: &str) -> Option<String> {
    if policy == "reference" {
        return None;
    }
    match PolicyAddress::parse(policy) {
        Ok(PolicyAddress::InProcess { .. }) => None,
        Ok(_) => Some(format!(
            "policy `{policy}` runs behind a server, so its episodes are not replayed (a server need not be deterministic)"
        )),
        Err(e) => Some(format!("policy `{policy}`: {e}")),
    }
}

/// One episode replayed: its new record and how it compares with the original.
#[derive(Debug, Clone)]
pub struct Replayed {
    /// The replay's record, with the camera frames of every inference.
    pub record: RolloutRecord,
    /// The comparison with the original.
    pub check: ReplayCheck,
}

/// Replays `jobs` (with their original records) on `workers` threads in `scratch` (created;
/// each replay's file is removed once read), with `policy_cfg` as the policy settings. One
/// result per job, in order; an error names the job.
pub fn replay(
    campaign: &Resolved,
    policy_cfg: &PolicyConfig,
    library: &AssetLibrary,
    jobs: &[(&Job, &RolloutRecord)],
    scratch: &Path,
    workers: usize,
) -> Vec<Result<Replayed, String>> {
    let mut out: Vec<Option<Result<Replayed, String>>> = vec![None; jobs.len()];
    replay_each(
        campaign,
        policy_cfg,
        library,
        jobs,
        scratch,
        workers,
        |i, r| {
            out[i] = Some(r);
        },
    );
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| Err("not replayed".to_string())))
        .collect()
}

/// [`replay`], handing each job's result (with its index) to `on_done` on the calling thread
/// as soon as it is in, while the workers go on (one renderer per worker for all its jobs).
pub fn replay_each(
    campaign: &Resolved,
    policy_cfg: &PolicyConfig,
    library: &AssetLibrary,
    jobs: &[(&Job, &RolloutRecord)],
    scratch: &Path,
    workers: usize,
    mut on_done: impl FnMut(usize, Result<Replayed, String>),
) {
    let fail_all = |why: String, on_done: &mut dyn FnMut(usize, Result<Replayed, String>)| {
        for i in 0..jobs.len() {
            on_done(i, Err(why.clone()));
        }
    };
    if let Some(why) = not_replayable(&campaign.cfg.policy) {
        return fail_all(why, &mut on_done);
    }
    if let Err(e) = std::fs::create_dir_all(scratch) {
        return fail_all(format!("{}: {e}", scratch.display()), &mut on_done);
    }
    let plan = RunPlan {
        campaign: campaign.clone(),
        shard: None,
        policy_cfg: policy_cfg.clone(),
        monitor: None,
        experiment: None,
        policy_server: None,
        workers,
        record_images: true,
        page: false,
    };
    let mut batch_plan = match super::run::batch_plan(&plan, campaign.cfg.policy.clone(), scratch) {
        Ok(p) => p,
        Err(e) => return fail_all(e.to_string(), &mut on_done),
    };
    batch_plan.record_opts.images = ImageMode::Raw;
    batch_plan.record_opts.compression = crate::record::Compression::None;
    let batch: Vec<BatchJob> = jobs
        .iter()
        .map(|(j, _)| BatchJob {
            task: &campaign.reg.tasks[j.task],
            init: j.init,
            perturbation: j.perturbation.clone(),
            split: j.stage.as_str().to_string(),
            file_stem: Some(j.stem()),
        })
        .collect();
    run_batch(library, &batch, &batch_plan, workers, |i, r| {
        let (job, original) = jobs[i];
        let result = match &r.file {
            None => Err(format!(
                "{}: replay not written: {}",
                job.stem(),
                r.write_error.clone().unwrap_or_default()
            )),
            Some(path) => {
                let record =
                    crate::record::read_rollout(path).map_err(|e| format!("{}: {e}", job.stem()));
                let _ = std::fs::remove_file(path);
                record.map(|record| Replayed {
                    check: ReplayCheck::of(original, &record),
                    record,
                })
            }
        };
        on_done(i, result);
    });
}

/// The scratch directory of replays under `report_dir`.
pub fn scratch_dir(report_dir: &Path) -> PathBuf {
    report_dir.join(".replay")
}

/// Decodes a stored frame: PNG or JPEG, or raw `rgb8` of a square camera.
pub fn decode_frame(f: &FrameRecord) -> Result<Image, String> {
    if f.format == "rgb8" {
        let px = f.data.len() / 3;
        let side = (px as f64).sqrt().round() as u32;
        if !f.data.len().is_multiple_of(3) || (side as usize * side as usize) != px {
            return Err(format!(
                "camera {} step {}: raw frame of {} bytes is not a square RGB image",
                f.camera,
                f.step,
                f.data.len()
            ));
        }
        return Ok(Image {
            width: side,
            height: side,
            rgb: f.data.clone(),
        });
    }
    let img = image::load_from_memory(&f.data)
        .map_err(|e| format!("camera {} step {}: {e}", f.camera, f.step))?
        .to_rgb8();
    Ok(Image {
        width: img.width(),
        height: img.height(),
        rgb: img.into_raw(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_process_policies_replay_and_servers_do_not() {
        assert_eq!(not_replayable("reference"), None);
        assert_eq!(not_replayable("learned"), None);
        let why = not_replayable("ws://127.0.0.1:8000").unwrap();
        assert!(why.contains("behind a server"), "{why}");
        assert!(not_replayable("http://h:1/act").is_some());
    }

    #[test]
    fn raw_frames_must_be_square() {
        let f = |n: usize| FrameRecord {
            camera: "agentview".into(),
            step: 3,
            format: "rgb8".into(),
            data: vec![7; n],
        };
        let img = decode_frame(&f(4 * 4 * 3)).unwrap();
        assert_eq!((img.width, img.height), (4, 4));
        let e = decode_frame(&f(4 * 5 * 3)).unwrap_err();
        assert!(e.contains("agentview") && e.contains("square"), "{e}");
    }
}
