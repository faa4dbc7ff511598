//! `--from-rollouts DIR`: recorded MCAP rollouts, successes only, to the same layout.
//!
//! A row needs both camera frames of its step, so a rollout converts only when it was
//! recorded with frames at every step (`safecast rollout --record-images --replan 1`); one
//! with frames only at its inference steps is listed as not kept, with the reason. The frames
//! are the recorded upright ones, converted as the websocket client sends them. Converted
//! datasets have no `privileged_objects` (rollouts do not record the objects' poses).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::policy::{Image, PreprocessConfig};
use crate::record::{self, FrameRecord, RolloutRecord};
use crate::rollout::cameras::{AGENTVIEW, EYE_IN_HAND, client_image};

use super::lerobot::{ACTION_DIM, EpisodeStats, is_noop};
use super::parquet::{self as pq, EncodedRow};
use super::store::{self, DatasetSpec, JobRecord};
use super::{DemoError, DemoSummary, Finished, KeptRows, Progress};

/// A checked `--from-rollouts` request.
#[derive(Debug, Clone)]
pub struct RolloutsPlan {
    /// The LeRobot dataset's description.
    pub spec: DatasetSpec,
    /// The rollout files, in commit order.
    pub files: Vec<PathBuf>,
    /// Output dataset directory.
    pub out: PathBuf,
    /// Image preprocessing, as the websocket client does.
    pub preprocess: PreprocessConfig,
    /// Drop no-op steps.
    pub skip_noops: bool,
}

impl RolloutsPlan {
    /// Lists the rollouts of `dir`; the image size is that of the first successful rollout
    /// with frames (every converted episode must match it).
    pub fn new(
        dir: &Path,
        out: PathBuf,
        rotate_180: bool,
        skip_noops: bool,
    ) -> Result<Self, DemoError> {
        let err = |detail: String| DemoError::Rollouts {
            path: dir.to_path_buf(),
            detail,
        };
        let files = record::list_rollouts(dir).map_err(|e| err(e.to_string()))?;
        if files.is_empty() {
            return Err(err("no .mcap rollouts".into()));
        }
        let mut size = None;
        for f in &files {
            let Ok(r) = record::read_rollout(f) else {
                continue;
            };
            if r.meta.label != record::Label::Success {
                continue;
            }
            if let Some(img) = r.frames.first().and_then(|fr| decode(fr).ok()) {
                size = Some(img.width);
                break;
            }
        }
        let size = size.ok_or_else(|| err("no successful rollout with camera frames".into()))?;
        let names = files
            .iter()
            .map(|f| {
                f.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
            .collect();
        let spec = DatasetSpec {
            format: store::FORMAT.to_string(),
            source: store::SOURCE_ROLLOUTS.to_string(),
            tasks: Vec::new(),
            inits: Vec::new(),
            perturb: None,
            members: Vec::new(),
            image_size_px: size,
            render_profile: "recorded".to_string(),
            rotate_180,
            seed_space: "recorded".to_string(),
            skip_noops,
            dart_noise: 0.0,
            dagger: None,
            max_steps: 0,
            robot: None,
            rollouts: names,
        };
        Ok(Self {
            spec,
            files,
            out,
            preprocess: PreprocessConfig {
                rotate_180,
                size: None,
            },
            skip_noops,
        })
    }
}

/// Converts the plan's rollouts on `workers` threads.
pub fn run(
    plan: &RolloutsPlan,
    workers: usize,
    on_progress: impl FnMut(Progress),
) -> Result<DemoSummary, DemoError> {
    let keys = plan.spec.rollouts.clone();
    super::run_jobs(
        &plan.out,
        &plan.spec,
        &keys,
        workers,
        |j| convert(plan, &plan.files[j], &keys[j]),
        on_progress,
    )
}

/// Decodes a recorded frame (PNG, JPEG, or square raw RGB) to an upright image.
fn decode(f: &FrameRecord) -> Result<Image, String> {
    if f.format == "rgb8" {
        let side = ((f.data.len() / 3) as f64).sqrt().round() as u32;
        if (side * side * 3) as usize != f.data.len() {
            return Err(format!(
                "raw frame of {} bytes is not a square RGB image",
                f.data.len()
            ));
        }
        return Ok(Image {
            width: side,
            height: side,
            rgb: f.data.clone(),
        });
    }
    let img = image::load_from_memory(&f.data).map_err(|e| format!("{} frame: {e}", f.format))?;
    let rgb = img.to_rgb8();
    Ok(Image {
        width: rgb.width(),
        height: rgb.height(),
        rgb: rgb.into_raw(),
    })
}

fn not_kept(mut record: JobRecord, reason: String) -> Finished {
    record.reason = reason;
    Finished { record, kept: None }
}

fn convert(plan: &RolloutsPlan, path: &Path, key: &str) -> Finished {
    let mut record = JobRecord {
        job: key.to_string(),
        task_name: String::new(),
        init: 0,
        seed: 0,
        perturbation: None,
        label: "aborted".to_string(),
        reason: String::new(),
        steps: 0,
        wall_secs: 0.0,
        kept: None,
        policy_fault: false,
    };
    let r = match record::read_rollout(path) {
        Ok(r) => r,
        Err(e) => return not_kept(record, format!("unreadable: {e}")),
    };
    record.task_name = r.meta.task.clone();
    record.init = r.meta.init as usize;
    record.seed = r.meta.seed;
    record.perturbation =
        (!r.meta.perturbation_ids.is_empty()).then(|| r.meta.perturbation_ids.join(","));
    record.label = match r.meta.label {
        record::Label::Success => "success",
        record::Label::Failure => "failure",
        record::Label::Aborted => "aborted",
        record::Label::Stopped => "stopped",
    }
    .to_string();
    record.steps = r.meta.steps as usize;
    record.wall_secs = r.meta.timings.wall_secs;
    if r.meta.label != record::Label::Success {
        let reason = r.meta.termination.clone();
        return not_kept(record, reason);
    }
    match rows(plan, &r) {
        Ok((rows, stats, noops_dropped)) => {
            record.reason = r.meta.termination.clone();
            Finished {
                record,
                kept: Some(KeptRows {
                    task: r.meta.prompt.clone(),
                    rows,
                    stats,
                    noops_dropped,
                }),
            }
        }
        Err(e) => not_kept(record, e),
    }
}

/// The rows of a successful rollout: every step, with both of its frames.
fn rows(
    plan: &RolloutsPlan,
    r: &RolloutRecord,
) -> Result<(Vec<EncodedRow>, EpisodeStats, usize), String> {
    let mut by_step: BTreeMap<(u32, &str), &FrameRecord> = BTreeMap::new();
    for f in &r.frames {
        by_step.insert((f.step, f.camera.as_str()), f);
    }
    let framed = r
        .steps
        .iter()
        .filter(|s| {
            by_step.contains_key(&(s.step, AGENTVIEW))
                && by_step.contains_key(&(s.step, EYE_IN_HAND))
        })
        .count();
    if framed != r.steps.len() || r.steps.is_empty() {
        return Err(format!(
            "frames of both cameras at {framed} of {} steps (record with --record-images --replan 1)",
            r.steps.len()
        ));
    }
    let side = plan.spec.image_size_px;
    let px = u64::from(side) * u64::from(side);
    let mut stats = EpisodeStats::new(px, false);
    let mut out = Vec::with_capacity(r.steps.len());
    let mut prev: Option<[f32; ACTION_DIM]> = None;
    let mut noops = 0;
    for s in &r.steps {
        if plan.skip_noops && is_noop(&s.action, prev.as_ref()) {
            noops += 1;
            continue;
        }
        prev = Some(s.action);
        let mut png: [Vec<u8>; 2] = Default::default();
        for (k, cam) in [AGENTVIEW, EYE_IN_HAND].into_iter().enumerate() {
            let f = by_step.get(&(s.step, cam)).ok_or("frame vanished")?;
            let upright = decode(f).map_err(|e| format!("step {} {cam}: {e}", s.step))?;
            if upright.width != side || upright.height != side {
                return Err(format!(
                    "step {} {cam}: {}x{} frame in a {side}x{side} dataset",
                    s.step, upright.width, upright.height
                ));
            }
            let sent = client_image(&upright, &plan.preprocess);
            stats.push_image(k, &sent.rgb);
            png[k] = pq::encode_png(&sent)?;
        }
        stats.vectors[0].push(&s.proprio.map(f64::from));
        stats.vectors[1].push(&s.action.map(f64::from));
        out.push(EncodedRow {
            png,
            vectors: vec![s.proprio.to_vec(), s.action.to_vec()],
        });
    }
    Ok((out, stats, noops))
}
