//! `safecast rollout`: run episodes and print one line (or JSON object) per episode.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::cli::Outcome;
use crate::rollout::select::parse_indices;
use crate::rollout::{EpisodeConfig, Label, ScriptedExpert, run_episode};
use crate::scene::{self, AssetLibrary, INITS_PER_TASK, SceneOptions};
use crate::task::{Task, TaskRegistry, default_suite_dir};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task index, name, `all`, or a list/range of indices (e.g. `0..4`, inclusive).
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Init index, `all`, or a list/range (`0..9`, inclusive).
    #[arg(long, default_value = "0")]
    pub init: String,
    /// `scripted` (the privileged expert).
    #[arg(long, default_value = "scripted")]
    pub policy: String,
    /// One JSON object per episode on stdout.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Suite directory.
    #[arg(long)]
    pub suite: Option<PathBuf>,
    /// Step budget per episode.
    #[arg(long, default_value_t = crate::rollout::MAX_STEPS)]
    pub max_steps: usize,
}

/// One planned episode.
#[derive(Debug, Clone)]
struct Job<'a> {
    task: &'a Task,
    init: usize,
}

/// Selects tasks by index list, name or `all`.
pub fn select_tasks<'a>(reg: &'a TaskRegistry, text: &str) -> anyhow::Result<Vec<&'a Task>> {
    if let Ok(idx) = parse_indices(text, reg.len()) {
        return Ok(idx.into_iter().map(|i| &reg.tasks[i]).collect());
    }
    Ok(vec![reg.find(text)?])
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load(&args.suite.clone().unwrap_or_else(default_suite_dir))?;
    let tasks = select_tasks(&reg, &args.task)?;
    let inits =
        parse_indices(&args.init, INITS_PER_TASK).map_err(|e| anyhow::anyhow!("--init: {e}"))?;
    if args.policy != "scripted" {
        anyhow::bail!("unknown --policy `{}` (expected `scripted`)", args.policy);
    }
    let jobs: Vec<Job> = tasks
        .iter()
        .flat_map(|t| inits.iter().map(move |&i| Job { task: t, init: i }))
        .collect();
    let library = AssetLibrary::bundled();
    let cfg = EpisodeConfig {
        max_steps: args.max_steps,
        ..EpisodeConfig::default()
    };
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
            let (jobs, next, library, cfg) = (&jobs, &next, &library, &cfg);
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(job) = jobs.get(i) else { break };
                    let line = run_one(library, job, cfg);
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
    Ok(Outcome::Ok)
}

#[derive(Debug, Clone)]
struct EpisodeLine {
    task_index: usize,
    task: String,
    init: usize,
    seed: u64,
    label: Label,
    steps: usize,
    reason: String,
    wall_secs: f64,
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
            "init": self.init,
            "seed": self.seed,
            "label": self.label.as_str(),
            "steps": self.steps,
            "reason": self.reason,
            "wall_secs": self.wall_secs,
        })
        .to_string()
    }
}

fn run_one(library: &AssetLibrary, job: &Job, cfg: &EpisodeConfig) -> EpisodeLine {
    let base = EpisodeLine {
        task_index: job.task.index,
        task: job.task.name.clone(),
        init: job.init,
        seed: scene::init_seed(&job.task.name, job.init),
        label: Label::Aborted,
        steps: 0,
        reason: String::new(),
        wall_secs: 0.0,
    };
    let mut scene = match scene::build(
        library,
        &job.task.name,
        &job.task.problem,
        job.init,
        &SceneOptions::default(),
    ) {
        Ok(s) => s,
        Err(e) => {
            return EpisodeLine {
                reason: format!("scene_error: {e}"),
                ..base
            };
        }
    };
    let (Some(bowl), Some(plate)) = (
        job.task
            .problem
            .obj_of_interest
            .first()
            .and_then(|n| scene.bodies.get(n)),
        job.task
            .problem
            .obj_of_interest
            .get(1)
            .and_then(|n| scene.bodies.get(n)),
    ) else {
        return EpisodeLine {
            reason: "scene_error: the task needs two objects of interest (bowl, plate)".to_string(),
            ..base
        };
    };
    let mut expert = ScriptedExpert::new(bowl, plate);
    let ep = run_episode(&mut scene, &mut expert, cfg);
    EpisodeLine {
        seed: scene.seed,
        label: ep.label(),
        steps: ep.steps,
        reason: ep.termination.reason(),
        wall_secs: ep.wall_secs,
        ..base
    }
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
