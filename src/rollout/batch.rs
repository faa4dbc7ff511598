//! Batches of episodes: jobs (task, init, perturbation) run on worker threads, each one
//! optionally written as an MCAP rollout. Results come back in job order.
//!
//! Nothing here fails as a whole once the plan is made: a scene that cannot be built, a
//! perturbation that cannot be applied or a policy that cannot be reached ends that job's
//! episode `aborted` with the reason, and the batch goes on.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde_json::{Value, json};

use crate::perturb::PerturbationSet;
use crate::perturb::apply::Prepared;
use crate::policy::{PolicyAddress, PolicyConfig, PolicyError};
use crate::record::RecordOptions;
use crate::scene::{self, AssetLibrary, SceneOptions};
use crate::task::{Task, TaskRegistry};

use super::cameras::CameraConfig;
use super::monitor::{MonitorPlan, MonitoredActor};
use super::record::{EpisodeInfo, write_episode};
use super::{
    Episode, EpisodeConfig, Label, PolicyActor, ReferenceActor, ReferenceConfig, Termination,
    run_episode,
};

/// Which decision-maker runs the episodes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Driver {
    /// The privileged scripted expert (no hidden state).
    Scripted,
    /// The embedded reference policy.
    Reference,
    /// A [`crate::policy::Policy`] opened with [`crate::policy::connect`] per worker.
    Connect(String),
}

impl Driver {
    /// `scripted`, `reference`, or any address [`PolicyAddress::parse`] takes. In-process
    /// names are checked here, so a typo fails before any episode runs.
    pub fn parse(address: &str, cfg: &PolicyConfig) -> Result<Driver, PolicyError> {
        Ok(match address {
            "scripted" => Driver::Scripted,
            "reference" => Driver::Reference,
            other => {
                if let PolicyAddress::InProcess { name } = PolicyAddress::parse(other)? {
                    // Opening checks the name (and loads learned weights once).
                    crate::policy::connect(&name, cfg)?;
                }
                Driver::Connect(other.to_string())
            }
        })
    }
}

/// The perturbations jobs may name, and the suite they resolve against.
#[derive(Debug, Clone)]
pub struct PerturbContext {
    /// The perturbation set.
    pub set: PerturbationSet,
    /// The suite the jobs' tasks come from.
    pub tasks: TaskRegistry,
}

/// Settings shared by every job of a batch.
#[derive(Debug, Clone)]
pub struct BatchPlan {
    /// Which decision-maker runs the episodes.
    pub driver: Driver,
    /// The policy address as given, stored in each record.
    pub address: String,
    /// Policy client settings.
    pub policy_cfg: PolicyConfig,
    /// Cameras rendered for the policy; `None` sends no images.
    pub cameras: Option<CameraConfig>,
    /// Also store the camera frames in each record.
    pub record_images: bool,
    /// Instruction sent instead of each job's prompt.
    pub prompt: Option<String>,
    /// Directory the rollouts are written to (none: nothing is written).
    pub out: Option<PathBuf>,
    /// How records are written.
    pub record_opts: RecordOptions,
    /// Step budget and settle steps.
    pub episode: EpisodeConfig,
    /// Needed when any job names a perturbation.
    pub perturb: Option<PerturbContext>,
    /// The runtime monitor watching every episode (`--monitor`).
    pub monitor: Option<MonitorPlan>,
}

/// One episode to run.
#[derive(Debug, Clone)]
pub struct BatchJob<'a> {
    /// The task.
    pub task: &'a Task,
    /// The init (placement seed index).
    pub init: usize,
    /// Perturbation id applied to this episode.
    pub perturbation: Option<String>,
    /// Split stored in the record's metadata.
    pub split: String,
    /// File stem of the record; default `<task>_<init>_<seed>[__<perturbation>]`.
    pub file_stem: Option<String>,
}

/// What happened in one job.
#[derive(Debug, Clone)]
pub struct EpisodeResult {
    /// The perturbation applied, if any.
    pub perturbation: Option<String>,
    /// The task's index in the suite.
    pub task_index: usize,
    /// The task's name.
    pub task: String,
    /// The init (placement seed index).
    pub init: usize,
    /// The episode seed.
    pub seed: u64,
    /// Outcome.
    pub label: Label,
    /// Control steps taken.
    pub steps: usize,
    /// Why the episode ended ([`Termination::reason`]).
    pub reason: String,
    /// Wall time, seconds.
    pub wall_secs: f64,
    /// Policy inferences made.
    pub inferences: usize,
    /// Under `--monitor`: the monitor's account (alarm, stop, what the stop prevented).
    pub monitor: Option<crate::record::MonitorMeta>,
    /// The reference policy's perception of the episode (`null` for other drivers).
    pub perception: Value,
    /// The record written, if any.
    pub file: Option<PathBuf>,
    /// Why the record could not be written.
    pub write_error: Option<String>,
}

impl EpisodeResult {
    /// One human-readable line.
    pub fn text(&self) -> String {
        let alarm = match self
            .monitor
            .as_ref()
            .and_then(|m| m.alarm_inference.zip(m.alarm_control_step))
        {
            Some((i, s)) => format!(" (monitor alarm at inference {i}, step {s})"),
            None => String::new(),
        };
        format!(
            "task {:>2} init {:>2} steps {:>3} {:<8} {}{alarm}",
            self.task_index,
            self.init,
            self.steps,
            self.label.as_str(),
            self.reason
        )
    }

    /// One JSON object.
    pub fn json(&self) -> Value {
        json!({
            "task": self.task,
            "task_index": self.task_index,
            "perturbation": self.perturbation,
            "init": self.init,
            "seed": self.seed,
            "label": self.label.as_str(),
            "steps": self.steps,
            "reason": self.reason,
            "wall_secs": self.wall_secs,
            "inferences": self.inferences,
            "monitor": self.monitor,
            "perception": self.perception,
            "file": self.file.as_ref().map(|p| p.display().to_string()),
            "write_error": self.write_error,
        })
    }
}

/// Worker threads: `jobs` when given, else all cores (at least 1).
pub fn worker_count(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
    .max(1)
}

/// Runs `jobs` on `workers` threads named `rollout-worker-K` (each with its own renderer and
/// policy connection). `on_result` sees each result on the calling thread as soon as it is in,
/// with its job index; the returned results are in job order. Results come through a channel
/// of `workers` slots, so a slow `on_result` holds the workers back instead of piling results
/// up. Should no worker thread start, the calling thread runs the jobs itself.
pub fn run_batch(
    library: &AssetLibrary,
    jobs: &[BatchJob<'_>],
    plan: &BatchPlan,
    workers: usize,
    mut on_result: impl FnMut(usize, &EpisodeResult),
) -> Vec<EpisodeResult> {
    let workers = workers.max(1).min(jobs.len().max(1));
    let next = AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::sync_channel(workers);
    let mut results: Vec<Option<EpisodeResult>> = vec![None; jobs.len()];
    std::thread::scope(|s| {
        let mut handles = Vec::with_capacity(workers);
        for k in 0..workers {
            let tx = tx.clone();
            let next = &next;
            // A worker that cannot start leaves its share to the others (or to the fallback
            // below).
            let spawned = std::thread::Builder::new()
                .name(format!("rollout-worker-{k}"))
                .spawn_scoped(s, move || {
                    // One GL context for all of this worker's episodes (dropped at the end).
                    let _contexts = crate::render::gl::ReuseScope::open();
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        let Some(job) = jobs.get(i) else { break };
                        let result = run_job(library, job, plan);
                        if tx.send((i, result)).is_err() {
                            break;
                        }
                    }
                });
            if let Ok(h) = spawned {
                handles.push(h);
            }
        }
        drop(tx);
        for (i, result) in rx {
            on_result(i, &result);
            results[i] = Some(result);
        }
        // The workers rendered: wait for their exit, not just their closures' end.
        crate::render::threads::join_all(handles);
    });
    for (i, slot) in results.iter_mut().enumerate() {
        if slot.is_none() {
            let result = run_job(library, &jobs[i], plan);
            on_result(i, &result);
            *slot = Some(result);
        }
    }
    results.into_iter().flatten().collect()
}

/// Resolves and applies a job's perturbation once (`None` for a source job).
fn prepare_job(
    library: &AssetLibrary,
    job: &BatchJob<'_>,
    plan: &BatchPlan,
) -> Option<Result<Prepared, String>> {
    let id = job.perturbation.as_ref()?;
    let Some(ctx) = &plan.perturb else {
        return Some(Err(format!(
            "perturbation {id}: no perturbation set was loaded"
        )));
    };
    let resolved = crate::perturb::apply::resolve_id(
        &ctx.set,
        id,
        job.task,
        &ctx.tasks,
        library.root(),
        job.init,
    );
    let prepared = resolved.map_err(|e| e.to_string()).and_then(|r| {
        super::prepare(&r, job.task, job.init, library, &SceneOptions::default())
            .map_err(|e| e.to_string())
    });
    Some(prepared.map_err(|e| format!("perturbation {id}: {e}")))
}

/// Builds the scene and the actor of one job and runs the episode.
fn play(
    library: &AssetLibrary,
    job: &BatchJob<'_>,
    plan: &BatchPlan,
    prompt: &str,
    prepared: Option<&Result<Prepared, String>>,
) -> (Episode, u64, Value) {
    let seed = scene::init_seed(&job.task.name, job.init);
    let aborted = |t: Termination| Episode::ended_before_start(t);
    let built = match prepared {
        Some(Ok(p)) => p
            .build(library, job.task, job.init)
            .map_err(|e| e.to_string()),
        Some(Err(e)) => Err(e.clone()),
        None => scene::build(
            library,
            &job.task.name,
            &job.task.problem,
            job.init,
            &SceneOptions::default(),
        )
        .map_err(|e| e.to_string()),
    };
    let mut scene = match built {
        Ok(s) => s,
        Err(e) => {
            return (
                aborted(Termination::SimUnstable(format!("scene: {e}"))),
                seed,
                Value::Null,
            );
        }
    };
    let seed = scene.seed;
    match &plan.driver {
        Driver::Scripted => {
            let Some(mut expert) = super::expert::for_scene(&scene) else {
                return (
                    aborted(Termination::SimUnstable(
                        "scene: the task needs two objects of interest (bowl, plate)".into(),
                    )),
                    seed,
                    Value::Null,
                );
            };
            let ep = run_episode(&mut scene, &mut expert, &plan.episode);
            (ep, seed, json!({"policy": "scripted"}))
        }
        Driver::Reference => {
            let cfg = ReferenceConfig {
                seed: plan.policy_cfg.seed,
                replan_every: plan
                    .policy_cfg
                    .replan_every
                    .unwrap_or(crate::policy::DEFAULT_REPLAN_EVERY),
                cameras: plan.cameras.unwrap_or_default(),
                record_images: plan.record_images,
                ..ReferenceConfig::default()
            };
            let mut actor = ReferenceActor::new(cfg, job.task.prompt(), prompt, seed);
            let mut meta = actor.metadata();
            let ep = run_watched(&mut scene, &mut actor, plan, &job.task.name);
            // What it perceived in this episode (image statistics, σ, the drawn error).
            meta["perception"] = serde_json::to_value(actor.perception()).unwrap_or(Value::Null);
            (ep, seed, meta)
        }
        Driver::Connect(address) => {
            let policy = match crate::policy::connect(address, &plan.policy_cfg) {
                Ok(p) => p,
                Err(e) => {
                    return (
                        aborted(Termination::PolicyError(e.to_string())),
                        seed,
                        Value::Null,
                    );
                }
            };
            let mut actor =
                PolicyActor::new(policy, &plan.policy_cfg, plan.cameras, plan.record_images);
            let meta = actor.metadata();
            if let Err(e) = actor.reset(&job.task.name, prompt) {
                return (aborted(Termination::PolicyError(e.to_string())), seed, meta);
            }
            let ep = run_watched(&mut scene, &mut actor, plan, &job.task.name);
            (ep, seed, meta)
        }
    }
}

/// Runs one episode, under the plan's monitor if it has one.
fn run_watched(
    scene: &mut scene::Scene,
    actor: &mut dyn super::Actor,
    plan: &BatchPlan,
    task: &str,
) -> Episode {
    match &plan.monitor {
        None => run_episode(scene, actor, &plan.episode),
        Some(m) => {
            let mut watched = MonitoredActor::new(actor, m, task);
            let ep = run_episode(scene, &mut watched, &plan.episode);
            watched.finish(ep)
        }
    }
}

/// The content hash of the job's perturbation, as its record stores it (`None` for a source
/// job, or when the perturbation is unknown: that job is aborted before it begins).
pub fn perturbation_hash(plan: &BatchPlan, job: &BatchJob<'_>) -> Option<String> {
    let id = job.perturbation.as_ref()?;
    plan.perturb.as_ref()?.set.content_hash(id).ok()
}

/// Runs one job and writes its record.
pub fn run_job(library: &AssetLibrary, job: &BatchJob<'_>, plan: &BatchPlan) -> EpisodeResult {
    let prepared = prepare_job(library, job, plan);
    let (job_prompt, perturbation_ids, condition) = match &prepared {
        Some(Ok(p)) => (p.prompt.clone(), p.ids.clone(), p.condition.clone()),
        // Aborted before it began: the condition is unknown, the id says what was asked.
        Some(Err(_)) => (
            job.task.prompt().to_string(),
            job.perturbation.iter().cloned().collect(),
            job.perturbation.clone().unwrap_or_default(),
        ),
        None => (
            job.task.prompt().to_string(),
            Vec::new(),
            "source".to_string(),
        ),
    };
    let prompt = plan.prompt.clone().unwrap_or(job_prompt);
    let (ep, seed, policy_metadata) = play(library, job, plan, &prompt, prepared.as_ref());
    let mut result = EpisodeResult {
        task_index: job.task.index,
        task: job.task.name.clone(),
        init: job.init,
        seed,
        label: ep.label(),
        steps: ep.steps,
        reason: ep.termination.reason(),
        wall_secs: ep.wall_secs,
        inferences: ep.inference_steps.len(),
        monitor: ep.monitor.as_ref().map(|m| m.meta.clone()),
        perception: policy_metadata
            .get("perception")
            .cloned()
            .unwrap_or(Value::Null),
        file: None,
        write_error: None,
        perturbation: job.perturbation.clone(),
    };
    if let Some(dir) = &plan.out {
        let stem = job.file_stem.clone().unwrap_or_else(|| {
            let name = super::record::file_name(&job.task.name, job.init, seed);
            let stem = name.trim_end_matches(".mcap").to_string();
            match &job.perturbation {
                Some(p) => format!("{stem}__{p}"),
                None => stem,
            }
        });
        let info = EpisodeInfo {
            id: stem.clone(),
            task: job.task.name.clone(),
            init: job.init,
            seed,
            prompt,
            perturbation_ids,
            perturbation_hash: perturbation_hash(plan, job),
            robot: library.robot().map(crate::robot::Robot::label),
            condition,
            split: job.split.clone(),
            policy_address: plan.address.clone(),
            policy_metadata,
        };
        match write_episode(
            &dir.join(format!("{stem}.mcap")),
            &info,
            &ep,
            plan.record_opts,
        ) {
            Ok(p) => result.file = Some(p),
            Err(e) => result.write_error = Some(e.to_string()),
        }
    }
    tracing::debug!(
        task = %result.task,
        init = result.init,
        seed = result.seed,
        perturbation = result.perturbation.as_deref().unwrap_or("source"),
        label = result.label.as_str(),
        steps = result.steps,
        wall_secs = result.wall_secs,
        reason = %result.reason,
        "episode done"
    );
    result
}
