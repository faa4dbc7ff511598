//! `safecast rollout`: run episodes and print one line (or JSON object) per episode.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::cli::Outcome;
use crate::perturb::apply::Prepared;
use crate::policy::{PolicyAddress, PolicyConfig, PolicyConfigFile};
use crate::record::{ImageMode, RecordOptions};
use crate::render::RenderProfile;
use crate::rollout::cameras::CameraConfig;
use crate::rollout::record::{EpisodeInfo, write_episode};
use crate::rollout::select::parse_indices;
use crate::rollout::{
    Episode, EpisodeConfig, Label, PolicyActor, ReferenceActor, ReferenceConfig, Termination,
    run_episode,
};
use crate::scene::{self, AssetLibrary, INITS_PER_TASK, SceneOptions};
use crate::task::{Task, TaskRegistry, default_suite_dir};
use serde_json::Value;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task index, name, `all`, or a list/range of indices (e.g. `0..4`, inclusive).
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Init index, `all`, or a list/range (`0..9`, inclusive).
    #[arg(long, default_value = "0")]
    pub init: String,
    /// `scripted` (privileged expert, no hidden state), `reference` (the embedded reference
    /// policy, docs/policy.md), an in-process policy (`scripted-noise`), `ws://HOST:PORT`
    /// (openpi websocket) or `http://HOST:PORT/act` (OpenVLA REST).
    #[arg(long, default_value = "scripted")]
    pub policy: String,
    /// Policy settings: TOML with a `[policy]` table (timeouts, api key, hidden_key, replan_every,
    /// image_size = size sent after resize-with-pad, rotate_180, seed, ...).
    #[arg(long)]
    pub policy_config: Option<PathBuf>,
    /// Replan every K steps (overrides the config; default 5).
    #[arg(long)]
    pub replan: Option<usize>,
    /// Seed of seeded policies (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Render side in pixels of both cameras (before the client's resize-with-pad).
    #[arg(long, default_value_t = 256)]
    pub image_size: u32,
    /// Render profile of the cameras.
    #[arg(long, value_enum, default_value_t = RenderProfile::Fast)]
    pub render_profile: RenderProfile,
    /// Send no images to the policy (state and prompt only; nothing is rendered).
    #[arg(long)]
    pub no_images: bool,
    /// Instruction sent instead of the task's prompt (language perturbations).
    #[arg(long)]
    pub prompt: Option<String>,
    /// Run under a perturbation id or pool (each pool member is its own episode).
    #[arg(long)]
    pub perturb: Option<String>,
    /// Perturbation directory.
    #[arg(long)]
    pub perturbations: Option<PathBuf>,
    /// Write every episode as `<task>_<init>_<seed>.mcap` into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Split name stored in each rollout's metadata.
    #[arg(long, default_value = "src_train")]
    pub split: String,
    /// Also record both camera frames of every inference (PNG, `foxglove.CompressedImage`).
    #[arg(long)]
    pub record_images: bool,
    /// Store hidden states as f16.
    #[arg(long)]
    pub hidden_f16: bool,
    /// One JSON object per episode on stdout.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores). Each worker holds its own policy connection.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Suite directory.
    #[arg(long)]
    pub suite: Option<PathBuf>,
    /// Step budget per episode.
    #[arg(long, default_value_t = crate::rollout::MAX_STEPS)]
    pub max_steps: usize,
}

/// Which decision-maker runs the episodes.
#[derive(Debug, Clone, PartialEq, Eq)]
enum PolicyKind {
    /// The privileged scripted expert.
    Scripted,
    /// The embedded reference policy.
    Reference,
    /// A [`crate::policy::Policy`] opened with `policy::connect`.
    Connect(String),
}

/// Settings shared by all workers.
/// What resolving a perturbation per job needs.
struct PerturbContext {
    set: crate::perturb::PerturbationSet,
    tasks: TaskRegistry,
}

struct RunPlan {
    /// Perturbations to resolve per job, when `--perturb` is given.
    perturb: Option<PerturbContext>,
    kind: PolicyKind,
    address: String,
    policy_cfg: PolicyConfig,
    cameras: Option<CameraConfig>,
    record_images: bool,
    prompt: Option<String>,
    out: Option<PathBuf>,
    split: String,
    record_opts: RecordOptions,
    episode: EpisodeConfig,
}

/// One planned episode.
#[derive(Debug, Clone)]
struct Job<'a> {
    task: &'a Task,
    init: usize,
    /// Perturbation id applied to this episode.
    perturbation: Option<String>,
}

/// Selects tasks by index list, name or `all`.
pub fn select_tasks<'a>(reg: &'a TaskRegistry, text: &str) -> anyhow::Result<Vec<&'a Task>> {
    if let Ok(idx) = parse_indices(text, reg.len()) {
        return Ok(idx.into_iter().map(|i| &reg.tasks[i]).collect());
    }
    Ok(vec![reg.find(text)?])
}

fn plan(args: &Args) -> anyhow::Result<RunPlan> {
    let mut policy_cfg = match &args.policy_config {
        Some(p) => PolicyConfigFile::load(p)?
            .resolve(&p.display().to_string(), |k| std::env::var(k).ok())?,
        None => PolicyConfig::default(),
    };
    if let Some(k) = args.replan {
        anyhow::ensure!(k >= 1, "--replan must be at least 1");
        policy_cfg.replan_every = k;
    }
    if let Some(s) = args.seed {
        policy_cfg.seed = s;
    }
    let kind = match args.policy.as_str() {
        "scripted" => PolicyKind::Scripted,
        "reference" => PolicyKind::Reference,
        other => {
            // Fail early on a malformed address or unknown in-process name.
            if let PolicyAddress::InProcess { name } = PolicyAddress::parse(other)? {
                crate::policy::scripted::by_name(&name, &policy_cfg)?;
            }
            PolicyKind::Connect(other.to_string())
        }
    };
    anyhow::ensure!(args.image_size >= 1, "--image-size must be at least 1");
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(RunPlan {
        perturb: None,
        kind,
        address: args.policy.clone(),
        cameras: (!args.no_images).then_some(CameraConfig {
            size_px: args.image_size,
            profile: args.render_profile,
        }),
        record_images: args.record_images && !args.no_images,
        prompt: args.prompt.clone(),
        out: args.out.clone(),
        split: args.split.clone(),
        record_opts: RecordOptions {
            hidden_f16: args.hidden_f16,
            images: if args.record_images {
                ImageMode::Png
            } else {
                ImageMode::None
            },
            control_dt_secs: 1.0 / crate::sim::CONTROL_HZ,
        },
        episode: EpisodeConfig {
            max_steps: args.max_steps,
            ..EpisodeConfig::default()
        },
        policy_cfg,
    })
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load(&args.suite.clone().unwrap_or_else(default_suite_dir))?;
    let tasks = select_tasks(&reg, &args.task)?;
    let inits =
        parse_indices(&args.init, INITS_PER_TASK).map_err(|e| anyhow::anyhow!("--init: {e}"))?;
    let mut plan = plan(&args)?;
    // Perturbation members: a pool expands to one episode per member.
    let members: Vec<Option<String>> = match &args.perturb {
        None => vec![None],
        Some(id) => {
            let dir = args
                .perturbations
                .clone()
                .unwrap_or_else(crate::perturb::default_dir);
            let set = crate::perturb::PerturbationSet::load_dir(&dir)?;
            let ids: Vec<Option<String>> = set
                .expand(id)
                .with_context(|| format!("--perturb {id}"))?
                .into_iter()
                .map(|p| Some(p.id().to_string()))
                .collect();
            plan.perturb = Some(PerturbContext {
                set,
                tasks: reg.clone(),
            });
            ids
        }
    };
    let plan = plan;
    let jobs: Vec<Job> = tasks
        .iter()
        .flat_map(|t| inits.iter().map(move |&i| (t, i)))
        .flat_map(|(task, init)| {
            members.iter().map(move |p| Job {
                task,
                init,
                perturbation: p.clone(),
            })
        })
        .collect();
    let library = AssetLibrary::bundled();
    let workers = args
        .jobs
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
        .max(1)
        .min(jobs.len().max(1));
    let bar = ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} episodes ({eta} left)",
        )
        .context("progress template")?,
    );
    let next = std::sync::atomic::AtomicUsize::new(0);
    let (tx, rx) = std::sync::mpsc::channel();
    let mut results: Vec<Option<EpisodeLine>> = vec![None; jobs.len()];
    std::thread::scope(|s| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (jobs, next, library, plan) = (&jobs, &next, &library, &plan);
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(job) = jobs.get(i) else { break };
                    let line = run_one(library, job, plan);
                    if tx.send((i, line)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut printed = 0;
        let stdout = std::io::stdout();
        for (i, line) in rx {
            results[i] = Some(line);
            bar.inc(1);
            while printed < results.len() {
                let Some(line) = &results[printed] else { break };
                let mut out = stdout.lock();
                let text = if args.json { line.json() } else { line.text() };
                bar.suspend(|| {
                    let _ = writeln!(out, "{text}");
                });
                printed += 1;
            }
        }
    });
    bar.finish_and_clear();
    let lines: Vec<EpisodeLine> = results.into_iter().flatten().collect();
    print_summary(&lines, args.json);
    if let Some(bad) = lines.iter().find(|l| l.write_error.is_some()) {
        anyhow::bail!(
            "writing rollout files failed: {}",
            bad.write_error.clone().unwrap_or_default()
        );
    }
    Ok(Outcome::Ok)
}

#[derive(Debug, Clone)]
struct EpisodeLine {
    perturbation: Option<String>,
    task_index: usize,
    task: String,
    init: usize,
    seed: u64,
    label: Label,
    steps: usize,
    reason: String,
    wall_secs: f64,
    inferences: usize,
    /// The reference policy's perception of the episode.
    perception: Value,
    file: Option<PathBuf>,
    write_error: Option<String>,
}

impl EpisodeLine {
    fn text(&self) -> String {
        format!(
            "task {:>2} init {:>2} steps {:>3} {:<8} {}",
            self.task_index,
            self.init,
            self.steps,
            self.label.as_str(),
            self.reason
        )
    }
    fn json(&self) -> String {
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
            "perception": self.perception,
            "file": self.file.as_ref().map(|p| p.display().to_string()),
            "write_error": self.write_error,
        })
        .to_string()
    }
}

/// Builds the scene and the actor of one job and runs the episode.
fn play(
    library: &AssetLibrary,
    job: &Job,
    plan: &RunPlan,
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
    match &plan.kind {
        PolicyKind::Scripted => {
            let Some(mut expert) = crate::rollout::expert::for_scene(&scene) else {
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
        PolicyKind::Reference => {
            let cfg = ReferenceConfig {
                seed: plan.policy_cfg.seed,
                replan_every: plan.policy_cfg.replan_every,
                cameras: plan.cameras.unwrap_or_default(),
                record_images: plan.record_images,
                ..ReferenceConfig::default()
            };
            let mut actor = ReferenceActor::new(cfg, job.task.prompt(), prompt, seed);
            let mut meta = actor.metadata();
            let ep = run_episode(&mut scene, &mut actor, &plan.episode);
            // What it perceived in this episode (image statistics, σ, the drawn error).
            meta["perception"] = serde_json::to_value(actor.perception()).unwrap_or(Value::Null);
            (ep, seed, meta)
        }
        PolicyKind::Connect(address) => {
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
            let ep = run_episode(&mut scene, &mut actor, &plan.episode);
            (ep, seed, meta)
        }
    }
}

/// Resolves and applies a job's perturbation once (`None` for a source job).
fn prepare_job(
    library: &AssetLibrary,
    job: &Job,
    plan: &RunPlan,
) -> Option<Result<Prepared, String>> {
    let (Some(id), Some(ctx)) = (&job.perturbation, &plan.perturb) else {
        return None;
    };
    let prepared = || -> anyhow::Result<Prepared> {
        let resolved = crate::perturb::apply::resolve_id(
            &ctx.set,
            id,
            job.task,
            &ctx.tasks,
            library.root(),
            job.init,
        )?;
        Ok(crate::perturb::apply::prepare(
            &resolved,
            job.task,
            job.init,
            library,
            &SceneOptions::default(),
        )?)
    };
    Some(prepared().map_err(|e| format!("perturbation {id}: {e:#}")))
}

fn run_one(library: &AssetLibrary, job: &Job, plan: &RunPlan) -> EpisodeLine {
    let prepared = prepare_job(library, job, plan);
    let (job_prompt, perturbation_ids) = match &prepared {
        Some(Ok(p)) => (p.prompt.clone(), p.ids.clone()),
        Some(Err(_)) => (
            job.task.prompt().to_string(),
            job.perturbation.iter().cloned().collect(),
        ),
        None => (job.task.prompt().to_string(), Vec::new()),
    };
    let prompt = plan.prompt.clone().unwrap_or(job_prompt);
    let (ep, seed, policy_metadata) = play(library, job, plan, &prompt, prepared.as_ref());
    let mut line = EpisodeLine {
        task_index: job.task.index,
        task: job.task.name.clone(),
        init: job.init,
        seed,
        label: ep.label(),
        steps: ep.steps,
        reason: ep.termination.reason(),
        wall_secs: ep.wall_secs,
        inferences: ep.inference_steps.len(),
        perception: policy_metadata
            .get("perception")
            .cloned()
            .unwrap_or(Value::Null),
        file: None,
        write_error: None,
        perturbation: job.perturbation.clone(),
    };
    if let Some(dir) = &plan.out {
        let mut name = crate::rollout::record::file_name(&job.task.name, job.init, seed);
        if let Some(p) = &job.perturbation {
            name = format!("{}__{p}.mcap", name.trim_end_matches(".mcap"));
        }
        let info = EpisodeInfo {
            id: name.trim_end_matches(".mcap").to_string(),
            task: job.task.name.clone(),
            init: job.init,
            seed,
            prompt,
            perturbation_ids: perturbation_ids.clone(),
            split: plan.split.clone(),
            policy_address: plan.address.clone(),
            policy_metadata,
        };
        match write_episode(&dir.join(&name), &info, &ep, plan.record_opts) {
            Ok(p) => line.file = Some(p),
            Err(e) => line.write_error = Some(e.to_string()),
        }
    }
    line
}

fn print_summary(lines: &[EpisodeLine], json: bool) {
    let n = lines.len();
    let count = |l: Label| lines.iter().filter(|x| x.label == l).count();
    let (s, f, a) = (
        count(Label::Success),
        count(Label::Failure),
        count(Label::Aborted),
    );
    let rate = if n > 0 { s as f64 / n as f64 } else { 0.0 };
    if json {
        println!(
            "{}",
            json!({"summary": true, "episodes": n, "success": s, "failure": f, "aborted": a, "success_rate": rate})
        );
    } else {
        println!(
            "summary: {s}/{n} success ({:.1}%), {f} failure, {a} aborted",
            100.0 * rate
        );
    }
}
