//! The dataset directory: what it was made from (`meta/safecast.json`), the job ledger that
//! makes a rerun resume (`meta/safecast_jobs.jsonl`), and the LeRobot meta files written from
//! the ledger at the end of every run.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::DemoError;
use super::lerobot::{self, Totals};

/// `meta/safecast.json`: what the dataset is made from. A rerun into the same directory must
/// describe the same dataset.
pub const SPEC_FILE: &str = "meta/safecast.json";
/// One JSON line per finished job, in job order.
pub const LEDGER_FILE: &str = "meta/safecast_jobs.jsonl";
/// [`DatasetSpec::source`] of the expert's demonstrations (the only source with
/// `privileged_objects`).
pub const SOURCE_EXPERT: &str = "expert";
/// [`DatasetSpec::source`] of converted rollouts.
pub const SOURCE_ROLLOUTS: &str = "rollouts";
/// Format tag of [`SPEC_FILE`].
pub const FORMAT: &str = "safecast-demos/1";

/// What a dataset is made from (everything that changes its content).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSpec {
    /// Format tag, [`FORMAT`].
    pub format: String,
    /// `expert`, or `rollouts` for `--from-rollouts`.
    pub source: String,
    /// Task names, in order.
    pub tasks: Vec<String>,
    /// Demo inits run per task.
    pub inits: Vec<usize>,
    /// `--perturb` as given, and the member ids it expands to.
    pub perturb: Option<String>,
    /// The member ids `perturb` expands to.
    pub members: Vec<String>,
    /// Side of both camera images, pixels.
    pub image_size_px: u32,
    /// Render profile name, e.g. `fast`.
    pub render_profile: String,
    /// `PreprocessConfig::rotate_180` of the frames (openpi's client rotation).
    pub rotate_180: bool,
    /// Seed space of the scenes (`demo` unless asked otherwise).
    pub seed_space: String,
    /// No-op steps were dropped.
    pub skip_noops: bool,
    /// DART noise of the applied actions (absent when 0, as in datasets made before it).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dart_noise: f64,
    /// DAgger's learner (absent for the expert's own demonstrations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dagger: Option<DaggerSpec>,
    /// Step budget per episode.
    pub max_steps: usize,
    /// The URDF robot's label (absent for the bundled MJCF Panda, as in datasets made before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// For `--from-rollouts`: the rollout files, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub rollouts: Vec<String>,
}

/// DAgger's settings: who drives, and how often the expert takes over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaggerSpec {
    /// The learner's address (`learned:DIR`, `ws://…`).
    pub policy: String,
    /// Probability that the expert plays a chunk.
    pub beta: f64,
    /// Steps per chunk (`None`: the learner's own `replan_every`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replan_every: Option<usize>,
    /// Temporal ensembling of the learner's chunks as given to `--ensemble` (`off` or a decay;
    /// `None`: the learner's own `temporal_ensemble`). Datasets made before it have none and
    /// played chunks as they came.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<String>,
}

/// A kept episode, as the ledger records it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeptEpisode {
    /// The episode's index in the dataset.
    pub episode_index: usize,
    /// Global index of its first frame.
    pub first_index: usize,
    /// Frames in the episode.
    pub length: usize,
    /// The task text (prompt) and its index in `tasks.jsonl`.
    pub task: String,
    /// Index of the task in `tasks.jsonl`.
    pub task_index: usize,
    /// Steps dropped as no-ops.
    pub noops_dropped: usize,
    /// Size of the episode's parquet file, bytes.
    pub bytes: u64,
    /// The `stats` object of `episodes_stats.jsonl`.
    pub stats: Value,
}

/// One finished job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobRecord {
    /// `<task>/<init>[/<perturbation>]` (or the rollout file name).
    pub job: String,
    /// The task's name.
    pub task_name: String,
    /// The init.
    pub init: usize,
    /// The episode seed.
    pub seed: u64,
    /// The perturbation id, if any.
    pub perturbation: Option<String>,
    /// Outcome label, e.g. `success`.
    pub label: String,
    /// Why the episode ended.
    pub reason: String,
    /// Control steps run.
    pub steps: usize,
    /// Wall time, seconds.
    pub wall_secs: f64,
    /// The kept episode; `None` when the job was dropped.
    pub kept: Option<KeptEpisode>,
    /// Aborted by a policy fault (a `--dagger` learner that failed or could not be reached):
    /// a resume runs the job again instead of keeping the abort.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub policy_fault: bool,
}

/// Opens `out` for `spec`: creates it, or checks that it holds the same dataset and returns
/// the jobs already finished (a prefix of the job list, checked against `job_keys`).
pub fn open(
    out: &Path,
    spec: &DatasetSpec,
    job_keys: &[String],
) -> Result<Vec<JobRecord>, DemoError> {
    let spec_path = out.join(SPEC_FILE);
    if spec_path.exists() {
        let text = std::fs::read_to_string(&spec_path).map_err(|e| DemoError::io(&spec_path, e))?;
        let old: DatasetSpec = serde_json::from_str(&text).map_err(|e| DemoError::Different {
            out: out.to_path_buf(),
            detail: format!("{}: {e}", spec_path.display()),
        })?;
        if &old != spec {
            return Err(DemoError::Different {
                out: out.to_path_buf(),
                detail: spec_difference(&old, spec),
            });
        }
        return read_ledger(out, job_keys);
    }
    if out.exists() {
        let non_empty = std::fs::read_dir(out)
            .map_err(|e| DemoError::io(out, e))?
            .next()
            .is_some();
        if non_empty {
            return Err(DemoError::Different {
                out: out.to_path_buf(),
                detail: format!("it is not empty and has no {SPEC_FILE}"),
            });
        }
    }
    let meta = out.join("meta");
    std::fs::create_dir_all(&meta).map_err(|e| DemoError::io(&meta, e))?;
    let text =
        serde_json::to_string_pretty(spec).map_err(|e| DemoError::io(&spec_path, e.into()))?;
    write_atomic(&spec_path, text.as_bytes())?;
    Ok(Vec::new())
}

/// The first field in which two specs differ, for the refusal message.
fn spec_difference(old: &DatasetSpec, new: &DatasetSpec) -> String {
    let (a, b) = (
        serde_json::to_value(old).unwrap_or(Value::Null),
        serde_json::to_value(new).unwrap_or(Value::Null),
    );
    if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
        let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
        keys.sort();
        keys.dedup();
        for k in keys {
            if a.get(k) != b.get(k) {
                let short = |v: Option<&Value>| {
                    let s = v.map(|v| v.to_string()).unwrap_or_else(|| "none".into());
                    if s.chars().count() > 80 {
                        format!("{}…", s.chars().take(80).collect::<String>())
                    } else {
                        s
                    }
                };
                return format!(
                    "it holds a different dataset: `{k}` is {} there, {} here",
                    short(a.get(k)),
                    short(b.get(k))
                );
            }
        }
    }
    "it holds a different dataset".to_string()
}

/// Reads the ledger; a torn last line (an interrupted append) is dropped. A kept episode
/// whose parquet file is missing or not the size the ledger recorded (truncated, replaced),
/// and a job aborted by a policy fault, end the prefix there (from that job on, jobs run
/// again).
fn read_ledger(out: &Path, job_keys: &[String]) -> Result<Vec<JobRecord>, DemoError> {
    let path = out.join(LEDGER_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(DemoError::io(&path, e)),
    };
    let mut done = Vec::new();
    for (line_no, line) in text.lines().enumerate() {
        let Ok(rec) = serde_json::from_str::<JobRecord>(line) else {
            break;
        };
        let expected = job_keys.get(line_no);
        if expected != Some(&rec.job) {
            return Err(DemoError::Different {
                out: out.to_path_buf(),
                detail: format!(
                    "{}:{}: job `{}` is not job {} of this plan",
                    path.display(),
                    line_no + 1,
                    rec.job,
                    line_no
                ),
            });
        }
        if rec.policy_fault {
            break;
        }
        if let Some(k) = &rec.kept {
            let file = out.join(lerobot::episode_path(k.episode_index));
            let size = std::fs::symlink_metadata(&file)
                .ok()
                .filter(|m| m.file_type().is_file())
                .map(|m| m.len());
            if size != Some(k.bytes) {
                tracing::info!(
                    "{}: {} bytes, the ledger recorded {}; job `{}` runs again",
                    file.display(),
                    size.map_or("missing".to_string(), |s| s.to_string()),
                    k.bytes,
                    rec.job
                );
                break;
            }
        }
        done.push(rec);
    }
    // Rewrite the ledger as exactly the accepted prefix before appending to it.
    let mut clean = String::new();
    for r in &done {
        clean.push_str(&serde_json::to_string(r).map_err(|e| DemoError::io(&path, e.into()))?);
        clean.push('\n');
    }
    write_atomic(&path, clean.as_bytes())?;
    Ok(done)
}

/// Appends one record to the ledger (flushed before returning).
pub fn append(out: &Path, rec: &JobRecord) -> Result<(), DemoError> {
    let path = out.join(LEDGER_FILE);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| DemoError::io(&path, e))?;
    let mut line = serde_json::to_string(rec).map_err(|e| DemoError::io(&path, e.into()))?;
    line.push('\n');
    f.write_all(line.as_bytes())
        .and_then(|_| f.sync_data())
        .map_err(|e| DemoError::io(&path, e))
}

/// Writes `bytes` to `path` through `path.partial` and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DemoError> {
    let partial = super::parquet::partial_path(path);
    std::fs::write(&partial, bytes).map_err(|e| DemoError::io(&partial, e))?;
    std::fs::rename(&partial, path).map_err(|e| DemoError::io(path, e))
}

fn jsonl(values: impl Iterator<Item = Value>) -> String {
    let mut s = String::new();
    for v in values {
        s.push_str(&v.to_string());
        s.push('\n');
    }
    s
}

/// Writes `info.json`, `tasks.jsonl`, `episodes.jsonl` and `episodes_stats.jsonl` from the
/// ledger. Returns the totals.
pub fn write_meta(
    out: &Path,
    spec: &DatasetSpec,
    ledger: &[JobRecord],
) -> Result<Totals, DemoError> {
    let kept: Vec<(&JobRecord, &KeptEpisode)> = ledger
        .iter()
        .filter_map(|r| Some((r, r.kept.as_ref()?)))
        .collect();
    let mut tasks: Vec<(usize, &str)> = kept
        .iter()
        .map(|(_, k)| (k.task_index, k.task.as_str()))
        .collect();
    tasks.sort();
    tasks.dedup();
    let totals = Totals {
        episodes: kept.len(),
        frames: kept.iter().map(|(_, k)| k.length).sum(),
        tasks: tasks.len(),
    };
    let meta = out.join("meta");
    let tasks_text = jsonl(
        tasks
            .iter()
            .map(|(i, t)| json!({"task_index": i, "task": t})),
    );
    write_atomic(&meta.join("tasks.jsonl"), tasks_text.as_bytes())?;
    let episodes = jsonl(kept.iter().map(|(r, k)| {
        json!({
            "episode_index": k.episode_index,
            "tasks": [k.task],
            "length": k.length,
            "task_name": r.task_name,
            "init": r.init,
            "seed_space": spec.seed_space,
            "seed": r.seed,
            "perturbation": r.perturbation,
            "noops_dropped": k.noops_dropped,
        })
    }));
    write_atomic(&meta.join("episodes.jsonl"), episodes.as_bytes())?;
    let stats = jsonl(
        kept.iter()
            .map(|(_, k)| json!({"episode_index": k.episode_index, "stats": k.stats})),
    );
    write_atomic(&meta.join("episodes_stats.jsonl"), stats.as_bytes())?;
    let robot_type = spec
        .robot
        .as_deref()
        .and_then(|label| label.split_whitespace().next())
        .unwrap_or(lerobot::ROBOT_TYPE);
    let mut info = lerobot::info(spec.image_size_px, spec.source == SOURCE_EXPERT, totals);
    info["robot_type"] = json!(robot_type);
    let text = serde_json::to_string_pretty(&info).map_err(|e| DemoError::io(&meta, e.into()))?;
    write_atomic(&meta.join("info.json"), text.as_bytes())?;
    Ok(totals)
}

/// The parquet path of an episode under `out`.
pub fn episode_file(out: &Path, episode_index: usize) -> PathBuf {
    out.join(lerobot::episode_path(episode_index))
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}
