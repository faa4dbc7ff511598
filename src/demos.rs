//! Demonstrations: the scripted expert's successful episodes as a LeRobot v2.1 dataset in
//! openpi's LIBERO schema (`docs/demos.md`).
//!
//! Each job (task, demo init, perturbation) builds its scene in [`SeedSpace::Demo`] (never an
//! evaluation init), runs the expert with both cameras rendered and converted as the websocket
//! client sends them at every control step, and, when the goal is reached, encodes the frames
//! as PNG on its worker. The calling thread commits finished jobs in job order: it numbers the
//! kept episodes, writes their parquet files (temporary file, then rename) and appends a line
//! to the job ledger, so a rerun resumes after the last committed job. The LeRobot meta files
//! are rewritten from the ledger at the end.

#![warn(missing_docs)]

pub mod bench;
pub mod capture;
pub mod from_rollouts;
pub mod lerobot;
pub mod parquet;
pub mod store;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use crate::perturb::PerturbationSet;
use crate::policy::PreprocessConfig;
use crate::rollout::EpisodeConfig;
use crate::rollout::cameras::CameraConfig;
use crate::scene::{AssetLibrary, SceneOptions, SeedSpace};
use crate::task::{Task, TaskRegistry};

use capture::{RecordingExpert, Row};
use parquet::{EncodedRow, EpisodePlace};
use store::{DatasetSpec, JobRecord, KeptEpisode};

/// Errors of a demonstrations run (a failed episode is not an error: it is counted).
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Writing a parquet file failed.
    #[error("{}: writing parquet: {detail}", path.display())]
    Parquet {
        /// The parquet file.
        path: PathBuf,
        /// The writer's error.
        detail: String,
    },
    /// `--out` holds a dataset made with different settings.
    #[error("refusing --out {}: {detail}", out.display())]
    Different {
        /// The output directory.
        out: PathBuf,
        /// What differs.
        detail: String,
    },
    /// The perturbation does not load or resolve.
    #[error("--perturb {id}: {detail}")]
    Perturb {
        /// The perturbation id or pool.
        id: String,
        /// The error.
        detail: String,
    },
    /// Rollouts to convert do not read.
    #[error("{}: {detail}", path.display())]
    Rollouts {
        /// The rollout file or directory.
        path: PathBuf,
        /// The error.
        detail: String,
    },
    /// The request leaves no job to run; holds why.
    #[error("nothing to do: {0}")]
    Empty(String),
    /// A worker thread could not be started.
    #[error("cannot start a worker thread")]
    Spawn(#[source] std::io::Error),
}

impl DemoError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DemoError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// What to generate, as asked on the command line (checked by [`DemoPlan::new`]).
#[derive(Debug, Clone)]
pub struct DemoRequest {
    /// Tasks to demonstrate.
    pub tasks: Vec<Task>,
    /// Demo inits to run per task.
    pub inits: Vec<usize>,
    /// A perturbation id or pool, with the set it names and the suite it resolves against.
    pub perturb: Option<(String, PerturbationSet, TaskRegistry)>,
    /// Render settings of both cameras.
    pub cameras: CameraConfig,
    /// Rotate images by 180° as openpi's LIBERO client does.
    pub rotate_180: bool,
    /// Which placement seed space; must not be the evaluation one.
    pub seed_space: SeedSpace,
    /// Drop no-op steps, as OpenVLA's LIBERO conversion does.
    pub skip_noops: bool,
    /// DART noise on the applied actions (0 = none; see [`capture::Dart`]).
    pub dart_noise: f64,
    /// DAgger: a learner drives, the expert labels (see [`capture::Dagger`]).
    pub dagger: Option<store::DaggerSpec>,
    /// Step budget per episode.
    pub max_steps: usize,
    /// Output dataset directory.
    pub out: PathBuf,
}

/// One episode to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoJob {
    /// The task.
    pub task: Task,
    /// The demo init.
    pub init: usize,
    /// The perturbation id, if any.
    pub perturbation: Option<String>,
}

impl DemoJob {
    /// The ledger key `<task>/<init>[/<perturbation>]`.
    pub fn key(&self) -> String {
        match &self.perturbation {
            Some(p) => format!("{}/{}/{p}", self.task.name, self.init),
            None => format!("{}/{}", self.task.name, self.init),
        }
    }
}

/// A checked request: the dataset spec and the job list.
#[derive(Debug, Clone)]
pub struct DemoPlan {
    /// The LeRobot dataset's description.
    pub spec: DatasetSpec,
    /// The jobs, in commit order.
    pub jobs: Vec<DemoJob>,
    /// Output dataset directory.
    pub out: PathBuf,
    /// Render settings of both cameras.
    pub cameras: CameraConfig,
    /// Image preprocessing, as the websocket client does.
    pub preprocess: PreprocessConfig,
    /// Which placement seed space.
    pub seed_space: SeedSpace,
    /// Step budget and settle steps.
    pub episode: EpisodeConfig,
    /// Drop no-op steps.
    pub skip_noops: bool,
    /// DART noise on the applied actions (0 = none).
    pub dart_noise: f64,
    /// DAgger settings, if a learner drives.
    pub dagger: Option<store::DaggerSpec>,
    /// The perturbation set and suite, when any job is perturbed.
    pub perturb: Option<(PerturbationSet, TaskRegistry)>,
}

impl DemoPlan {
    /// Expands the request (a pool runs each member on each init) and checks it.
    pub fn new(req: DemoRequest) -> Result<Self, DemoError> {
        if req.tasks.is_empty() || req.inits.is_empty() {
            return Err(DemoError::Empty("no task or no init selected".into()));
        }
        if req.cameras.size_px == 0 {
            return Err(DemoError::Empty("--image-size must be at least 1".into()));
        }
        if !(0.0..=1.0).contains(&req.dart_noise) {
            return Err(DemoError::Empty(format!(
                "--dart-noise must be in [0, 1] (action units), not {}",
                req.dart_noise
            )));
        }
        if let Some(d) = &req.dagger {
            if !(0.0..=1.0).contains(&d.beta) {
                return Err(DemoError::Empty(format!(
                    "--dagger-beta must be in [0, 1], not {}",
                    d.beta
                )));
            }
            if req.dart_noise > 0.0 {
                return Err(DemoError::Empty(
                    "--dart-noise and --dagger are exclusive: the learner makes the errors".into(),
                ));
            }
            if let Some(e) = &d.ensemble
                && let Err(why) = e.parse::<crate::policy::config::Ensemble>()
            {
                return Err(DemoError::Empty(format!("--ensemble {e}: {why}")));
            }
            if let Some(k) = d.replan_every
                && !(1..=crate::policy::MAX_CHUNK_ROWS).contains(&k)
            {
                return Err(DemoError::Empty(format!(
                    "--replan must be in 1..={}, not {k}",
                    crate::policy::MAX_CHUNK_ROWS,
                )));
            }
        }
        let (perturb_id, members, perturb) = match req.perturb {
            None => (None, vec![None], None),
            Some((id, set, reg)) => {
                let members: Vec<Option<String>> = set
                    .expand(&id)
                    .map_err(|e| DemoError::Perturb {
                        id: id.clone(),
                        detail: e.to_string(),
                    })?
                    .into_iter()
                    .map(|p| Some(p.id().to_string()))
                    .collect();
                (Some(id), members, Some((set, reg)))
            }
        };
        let mut jobs = Vec::new();
        for task in &req.tasks {
            for &init in &req.inits {
                for m in &members {
                    jobs.push(DemoJob {
                        task: task.clone(),
                        init,
                        perturbation: m.clone(),
                    });
                }
            }
        }
        let spec = DatasetSpec {
            format: store::FORMAT.to_string(),
            source: store::SOURCE_EXPERT.to_string(),
            tasks: req.tasks.iter().map(|t| t.name.clone()).collect(),
            inits: req.inits.clone(),
            perturb: perturb_id,
            members: members.iter().flatten().cloned().collect(),
            image_size_px: req.cameras.size_px,
            render_profile: format!("{:?}", req.cameras.profile).to_lowercase(),
            rotate_180: req.rotate_180,
            seed_space: req.seed_space.as_str().to_string(),
            skip_noops: req.skip_noops,
            dart_noise: req.dart_noise,
            dagger: req.dagger.clone(),
            max_steps: req.max_steps,
            robot: None,
            rollouts: Vec::new(),
        };
        Ok(Self {
            spec,
            jobs,
            out: req.out,
            cameras: req.cameras,
            preprocess: PreprocessConfig {
                rotate_180: req.rotate_180,
                size: None,
            },
            seed_space: req.seed_space,
            episode: EpisodeConfig {
                max_steps: req.max_steps,
                ..EpisodeConfig::default()
            },
            skip_noops: req.skip_noops,
            dart_noise: req.dart_noise,
            dagger: req.dagger,
            perturb,
        })
    }
}

/// Progress after each committed job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Jobs finished (resumed ones included) and in total.
    pub done: usize,
    /// Jobs in total.
    pub total: usize,
    /// Jobs finished by an earlier run.
    pub resumed: usize,
    /// Episodes kept so far.
    pub kept: usize,
}

/// Keep counts of one task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TaskKeep {
    /// Episodes kept.
    pub kept: usize,
    /// Jobs run.
    pub jobs: usize,
}

/// What a run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSummary {
    /// Output dataset directory.
    pub out: PathBuf,
    /// Dataset totals (episodes, frames, tasks).
    pub totals: lerobot::Totals,
    /// Per task name, in suite order of first appearance.
    pub per_task: Vec<(String, TaskKeep)>,
    /// Jobs not kept: (job key, label, reason).
    pub dropped: Vec<(String, String, String)>,
    /// Jobs finished by an earlier run.
    pub resumed: usize,
    /// Parquet bytes of every kept episode (resumed ones included).
    pub bytes: u64,
    /// Steps dropped as no-ops, over all kept episodes.
    pub noops_dropped: usize,
}

/// What a worker hands back for one job.
struct Finished {
    record: JobRecord,
    kept: Option<KeptRows>,
}

/// A kept episode before it is numbered: its task text, encoded rows and statistics.
struct KeptRows {
    task: String,
    rows: Vec<EncodedRow>,
    stats: lerobot::EpisodeStats,
    noops_dropped: usize,
}

/// Runs the plan on `workers` threads; `on_progress` is called on the calling thread after each
/// committed job.
pub fn run(
    library: &AssetLibrary,
    plan: &DemoPlan,
    workers: usize,
    on_progress: impl FnMut(Progress),
) -> Result<DemoSummary, DemoError> {
    let keys: Vec<String> = plan.jobs.iter().map(DemoJob::key).collect();
    let spec = DatasetSpec {
        robot: library.robot().map(crate::robot::Robot::label),
        ..plan.spec.clone()
    };
    run_jobs(
        &plan.out,
        &spec,
        &keys,
        workers,
        |j| run_job(library, plan, &plan.jobs[j]),
        on_progress,
    )
}

/// Runs jobs `keys[k]` (those not in the ledger yet) with `work(k)` on `workers` threads and
/// commits them in job order; then writes the meta files.
fn run_jobs(
    out: &Path,
    spec: &DatasetSpec,
    keys: &[String],
    workers: usize,
    work: impl Fn(usize) -> Finished + Sync,
    mut on_progress: impl FnMut(Progress),
) -> Result<DemoSummary, DemoError> {
    let mut ledger = store::open(out, spec, keys)?;
    let resumed = ledger.len();
    let todo: Vec<usize> = (resumed..keys.len()).collect();
    let mut committer = Committer::new(out, &ledger);
    on_progress(committer.progress(ledger.len(), keys.len(), resumed));
    let workers = workers.max(1).min(todo.len().max(1));
    let next = AtomicUsize::new(0);
    // Bounded: a worker waits while `workers` finished episodes wait to be committed.
    let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, Finished)>(workers);
    let mut failure: Option<DemoError> = None;
    std::thread::scope(|s| {
        let mut handles = Vec::with_capacity(workers);
        for k in 0..workers {
            let tx = tx.clone();
            let (next, todo, work) = (&next, &todo, &work);
            let spawned = std::thread::Builder::new()
                .name(format!("demos-worker-{k}"))
                .spawn_scoped(s, move || {
                    while let Some(&j) = todo.get(next.fetch_add(1, Ordering::SeqCst)) {
                        if tx.send((j, work(j))).is_err() {
                            break;
                        }
                    }
                });
            match spawned {
                Ok(h) => handles.push(h),
                // The started workers share the jobs; with none, nothing would run.
                Err(e) if handles.is_empty() && k + 1 == workers => {
                    failure = Some(DemoError::Spawn(e))
                }
                Err(_) => {}
            }
        }
        drop(tx);
        // Commit in job order; later jobs wait in `pending` for the earlier ones.
        let mut pending: BTreeMap<usize, Finished> = BTreeMap::new();
        for (j, f) in rx {
            if failure.is_some() {
                continue;
            }
            pending.insert(j, f);
            while let Some(f) = pending.remove(&ledger.len()) {
                match committer.commit(f) {
                    Ok(rec) => ledger.push(rec),
                    Err(e) => {
                        failure = Some(e);
                        // Hand out no more work; the running episodes end on their own.
                        next.store(usize::MAX / 2, Ordering::SeqCst);
                        break;
                    }
                }
                on_progress(committer.progress(ledger.len(), keys.len(), resumed));
            }
        }
        // The workers rendered: wait for their exit, not just their closures' end.
        crate::render::threads::join_all(handles);
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let totals = store::write_meta(out, spec, &ledger)?;
    Ok(summarize(out, &ledger, totals, resumed))
}

fn summarize(
    out: &Path,
    ledger: &[JobRecord],
    totals: lerobot::Totals,
    resumed: usize,
) -> DemoSummary {
    let mut per_task: Vec<(String, TaskKeep)> = Vec::new();
    let mut dropped = Vec::new();
    let (mut bytes, mut noops) = (0, 0);
    for r in ledger {
        let i = match per_task.iter().position(|(n, _)| n == &r.task_name) {
            Some(i) => i,
            None => {
                per_task.push((r.task_name.clone(), TaskKeep::default()));
                per_task.len() - 1
            }
        };
        per_task[i].1.jobs += 1;
        match &r.kept {
            Some(k) => {
                per_task[i].1.kept += 1;
                bytes += k.bytes;
                noops += k.noops_dropped;
            }
            None => dropped.push((r.job.clone(), r.label.clone(), r.reason.clone())),
        }
    }
    DemoSummary {
        out: out.to_path_buf(),
        totals,
        per_task,
        dropped,
        resumed,
        bytes,
        noops_dropped: noops,
    }
}

/// Numbers kept episodes and writes them, in job order.
struct Committer<'a> {
    out: &'a Path,
    episodes: usize,
    frames: usize,
    /// Task text → task index, in order of first appearance.
    tasks: Vec<String>,
}

impl<'a> Committer<'a> {
    fn new(out: &'a Path, ledger: &[JobRecord]) -> Self {
        let mut c = Self {
            out,
            episodes: 0,
            frames: 0,
            tasks: Vec::new(),
        };
        for k in ledger.iter().filter_map(|r| r.kept.as_ref()) {
            c.episodes += 1;
            c.frames += k.length;
            if !c.tasks.contains(&k.task) {
                c.tasks.push(k.task.clone());
            }
        }
        c
    }

    fn progress(&self, done: usize, total: usize, resumed: usize) -> Progress {
        Progress {
            done,
            total,
            resumed,
            kept: self.episodes,
        }
    }

    fn commit(&mut self, f: Finished) -> Result<JobRecord, DemoError> {
        let mut rec = f.record;
        if let Some(KeptRows {
            task,
            rows,
            stats,
            noops_dropped,
        }) = f.kept
        {
            let task_index = match self.tasks.iter().position(|t| t == &task) {
                Some(i) => i,
                None => {
                    self.tasks.push(task.clone());
                    self.tasks.len() - 1
                }
            };
            let place = EpisodePlace {
                episode_index: self.episodes,
                first_index: self.frames,
                task_index,
            };
            let path = store::episode_file(self.out, place.episode_index);
            let bytes = parquet::write_episode(&path, &rows, place)?;
            rec.kept = Some(KeptEpisode {
                episode_index: place.episode_index,
                first_index: place.first_index,
                length: rows.len(),
                task,
                task_index,
                noops_dropped,
                bytes,
                stats: stats.to_json(
                    rows.len(),
                    place.episode_index,
                    place.first_index,
                    task_index,
                ),
            });
            self.episodes += 1;
            self.frames += rows.len();
        }
        store::append(self.out, &rec)?;
        Ok(rec)
    }
}

/// Builds the job's scene (perturbed if asked) in the plan's seed space; returns the scene and
/// the task text (the perturbed prompt under a language perturbation).
fn build_scene(
    library: &AssetLibrary,
    plan: &DemoPlan,
    job: &DemoJob,
) -> Result<(crate::scene::Scene, String), String> {
    let base = SceneOptions {
        seed_space: plan.seed_space,
        ..SceneOptions::default()
    };
    match (&job.perturbation, &plan.perturb) {
        (None, _) => {
            crate::scene::build(library, &job.task.name, &job.task.problem, job.init, &base)
                .map(|s| (s, job.task.prompt().to_string()))
                .map_err(|e| format!("scene: {e}"))
        }
        (Some(id), None) => Err(format!("perturbation {id}: no perturbation set was loaded")),
        (Some(id), Some((set, reg))) => {
            let resolved = crate::perturb::apply::resolve_id(
                set,
                id,
                &job.task,
                reg,
                library.root(),
                job.init,
            )
            .map_err(|e| format!("perturbation {id}: {e}"))?;
            let prepared = crate::rollout::prepare(&resolved, &job.task, job.init, library, &base)
                .map_err(|e| format!("perturbation {id}: {e}"))?;
            let scene = prepared
                .build(library, &job.task, job.init)
                .map_err(|e| format!("perturbation {id}: {e}"))?;
            Ok((scene, prepared.prompt.clone()))
        }
    }
}

/// Runs one job on a worker thread.
fn run_job(library: &AssetLibrary, plan: &DemoPlan, job: &DemoJob) -> Finished {
    let mut record = JobRecord {
        job: job.key(),
        task_name: job.task.name.clone(),
        init: job.init,
        seed: plan.seed_space.seed(&job.task.name, job.init),
        perturbation: job.perturbation.clone(),
        label: "aborted".to_string(),
        reason: String::new(),
        steps: 0,
        wall_secs: 0.0,
        kept: None,
        policy_fault: false,
    };
    let aborted = |mut record: JobRecord, reason: String| {
        record.reason = reason;
        Finished { record, kept: None }
    };
    let (mut scene, task_text) = match build_scene(library, plan, job) {
        Ok(s) => s,
        Err(e) => return aborted(record, e),
    };
    record.seed = scene.seed;
    let driver = match &plan.dagger {
        None => capture::Driver::dart(plan.dart_noise, scene.seed),
        Some(d) => {
            let cfg = crate::policy::PolicyConfig {
                replan_every: d.replan_every,
                ensemble: d.ensemble.as_deref().and_then(|e| e.parse().ok()),
                ..crate::policy::PolicyConfig::default()
            };
            match crate::policy::connect(&d.policy, &cfg) {
                Ok(learner) => capture::Driver::Dagger(Box::new(capture::Dagger::new(
                    d.beta,
                    (
                        cfg.replan_for(&learner.metadata()),
                        cfg.ensemble_for(&learner.metadata()),
                    ),
                    learner,
                    (&job.task.name, &task_text),
                    scene.seed,
                ))),
                Err(e) => {
                    record.policy_fault = true;
                    return aborted(record, format!("dagger learner {}: {e}", d.policy));
                }
            }
        }
    };
    let Some(actor) = RecordingExpert::for_scene(&scene, plan.cameras, plan.preprocess, driver)
    else {
        return aborted(
            record,
            "the task has no object to move and receptacle".into(),
        );
    };
    let demo = capture::record(&mut scene, actor, &plan.episode, plan.skip_noops);
    record.label = demo.termination.label().as_str().to_string();
    record.reason = demo.termination.reason();
    record.steps = demo.steps;
    record.wall_secs = demo.wall_secs;
    // Under DAgger an aborted episode is the learner's fault (the expert never errs): a
    // resume retries it.
    record.policy_fault =
        plan.dagger.is_some() && demo.termination.label() == crate::rollout::Label::Aborted;
    // The expert's own episodes are kept when they succeed; DAgger keeps every finished one
    // (its labels are the expert's whatever the learner did), never an aborted one.
    let keep = match plan.dagger {
        None => demo.termination.label() == crate::rollout::Label::Success,
        Some(_) => demo.termination.label() != crate::rollout::Label::Aborted,
    };
    if !keep {
        return Finished { record, kept: None };
    }
    let stats = capture::stats(&demo.rows);
    match encode_rows(&demo.rows) {
        Ok(rows) => Finished {
            record,
            kept: Some(KeptRows {
                task: task_text,
                rows,
                stats,
                noops_dropped: demo.noops_dropped,
            }),
        },
        Err(e) => {
            let mut f = aborted(record, format!("encoding: {e}"));
            f.record.label = "aborted".into();
            f
        }
    }
}

/// PNG-encodes the frames of each row.
pub fn encode_rows(rows: &[Row]) -> Result<Vec<EncodedRow>, String> {
    rows.iter()
        .map(|r| {
            Ok(EncodedRow {
                png: [
                    parquet::encode_png(&r.frame.image)?,
                    parquet::encode_png(&r.frame.wrist_image)?,
                ],
                vectors: vec![
                    r.state.to_vec(),
                    r.actions.to_vec(),
                    r.frame.privileged_objects.to_vec(),
                ],
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use super::*;
    use crate::scene::{INITS_PER_TASK, build::candidate_seeds, demo_seed, init_seed};

    /// Every placement seed an evaluation init of `task` may use (its base and resamples).
    fn eval_seeds(task: &str) -> BTreeSet<u64> {
        (0..INITS_PER_TASK)
            .flat_map(|i| candidate_seeds(init_seed(task, i)))
            .collect()
    }

    #[test]
    fn no_demo_scene_equals_an_eval_init() {
        let reg = TaskRegistry::load_default().unwrap();
        // No seed of the first 1 000 demo scenes of any task is a seed any evaluation init
        // of any task may draw.
        let eval: BTreeSet<u64> = reg.tasks.iter().flat_map(|t| eval_seeds(&t.name)).collect();
        for t in &reg.tasks {
            for i in 0..1_000 {
                for s in candidate_seeds(demo_seed(&t.name, i)) {
                    assert!(!eval.contains(&s), "task {} demo {i} seed {s}", t.index);
                }
            }
        }
        // And the built scenes differ: the demo scenes of task 0 against all 50 of its inits.
        let t = &reg.tasks[0];
        let lib = AssetLibrary::bundled();
        let demo_opts = SceneOptions {
            seed_space: SeedSpace::Demo,
            ..SceneOptions::default()
        };
        let poses = |s: &crate::scene::Scene| -> Vec<f64> {
            let mut v = Vec::new();
            for name in &s.problem.obj_of_interest {
                let p = s.sim.body_pos_m(s.bodies.get(name).unwrap());
                v.extend([p.x, p.y, p.z]);
            }
            v
        };
        let eval_poses: Vec<Vec<f64>> = (0..INITS_PER_TASK)
            .map(|i| {
                poses(
                    &crate::scene::build(&lib, &t.name, &t.problem, i, &SceneOptions::default())
                        .unwrap(),
                )
            })
            .collect();
        for d in 0..5 {
            let s = crate::scene::build(&lib, &t.name, &t.problem, d, &demo_opts).unwrap();
            assert!(!eval.contains(&s.seed));
            let p = poses(&s);
            for (i, e) in eval_poses.iter().enumerate() {
                let dist = p
                    .iter()
                    .zip(e)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(dist > 1e-3, "demo {d} is eval init {i} ({dist} m)");
            }
        }
    }

    #[test]
    fn a_demo_records_what_the_client_sees_before_each_action() {
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[0];
        let opts = SceneOptions {
            seed_space: SeedSpace::Demo,
            ..SceneOptions::default()
        };
        let mut scene =
            crate::scene::build(&AssetLibrary::bundled(), &t.name, &t.problem, 0, &opts).unwrap();
        let cams = CameraConfig {
            size_px: 32,
            ..CameraConfig::default()
        };
        let pre = PreprocessConfig {
            rotate_180: true,
            size: None,
        };
        let actor = RecordingExpert::for_scene(&scene, cams, pre, capture::Driver::Expert).unwrap();
        let demo = capture::record(&mut scene, actor, &EpisodeConfig::default(), false);
        assert_eq!(demo.termination.label(), crate::rollout::Label::Success);
        assert_eq!(demo.rows.len(), demo.steps);
        let first = &demo.rows[0];
        assert_eq!(
            (first.frame.image.width, first.frame.image.height),
            (32, 32)
        );
        // The bowl starts on the table and ends on the plate, where the privileged xyz say.
        let z0 = first.frame.privileged_objects[2];
        assert!((0.88..0.95).contains(&z0), "bowl z {z0}");
        let last = demo.rows.last().unwrap().frame.privileged_objects;
        let dxy = ((last[0] - last[3]).powi(2) + (last[1] - last[4]).powi(2)).sqrt();
        assert!(dxy < 0.06, "bowl {dxy} m from the plate centre");
        // Stored actions are f32 and in LIBERO's range; the gripper closes at some point.
        assert!(
            demo.rows
                .iter()
                .all(|r| r.actions.iter().all(|a| a.abs() <= 1.0))
        );
        assert!(demo.rows.iter().any(|r| r.actions[6] == 1.0));
        // The encoded rows decode back to the same pixels.
        let enc = encode_rows(&demo.rows[..2]).unwrap();
        let back = image::load_from_memory(&enc[1].png[1]).unwrap().to_rgb8();
        assert_eq!(back.as_raw(), &demo.rows[1].frame.wrist_image.rgb);
    }
}
