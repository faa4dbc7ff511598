//! `safecast rollout`: run episodes and print one line (or JSON object) per episode.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use indicatif::ProgressStyle;
use serde_json::json;

use crate::cli::Outcome;
use crate::record::{Compression, ImageMode, RecordOptions};
use crate::render::RenderProfile;
use crate::rollout::batch::{
    BatchJob, BatchPlan, Driver, EpisodeResult, PerturbContext, run_batch,
};
use crate::rollout::cameras::CameraConfig;
use crate::rollout::monitor::MonitorSummary;
use crate::rollout::select::{parse_indices, select_tasks};
use crate::rollout::{EpisodeConfig, Label};
use crate::scene::INITS_PER_TASK;
use crate::task::TaskRegistry;

/// Arguments of `safecast rollout`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task index, name, `all`, or a list/range of indices (e.g. `0..4`, inclusive).
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Init index, `all`, or a list/range (`0..9`, inclusive).
    #[arg(long, default_value = "0")]
    pub init: String,
    /// The `--policy` address: the policy (default `scripted`).
    #[command(flatten)]
    pub policy: super::flags::PolicyAddr,
    /// The `--policy-config` file.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// Replan every K steps (overrides the config; default 5).
    #[arg(long, value_parser = super::value::replan)]
    pub replan: Option<usize>,
    /// Temporal ensembling of chunks: a decay m (weight `exp(-m·i)`, i = 0 the oldest
    /// prediction) or `off` (overrides the config and the policy's metadata).
    #[arg(long)]
    pub ensemble: Option<crate::policy::config::Ensemble>,
    /// Seed of seeded policies (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Render side in pixels of both cameras (before the client's resize-with-pad).
    #[arg(long, default_value_t = 256, value_parser = super::value::px)]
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
    /// The `--perturbations` directory.
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    /// Write every episode as `<task>_<init>_<seed>.mcap` into this directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Split name stored in each rollout's metadata.
    #[arg(long, default_value = "src_train")]
    pub split: String,
    /// Also record both camera frames of every inference.
    #[arg(long)]
    pub record_images: bool,
    /// Encoding of recorded frames: `png`, `jpeg` (`foxglove.CompressedImage`) or `raw`
    /// (`foxglove.RawImage`).
    #[arg(long, value_enum, default_value_t = FrameFormat::Png)]
    pub image_format: FrameFormat,
    /// Chunk compression of the `.mcap` files.
    #[arg(long, value_enum, default_value_t = Compression::Zstd)]
    pub compression: Compression,
    /// Store hidden states as f16.
    #[arg(long)]
    pub hidden_f16: bool,
    /// One JSON object per episode on stdout.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: all cores). Each worker holds its own policy connection.
    #[arg(long, value_parser = super::value::jobs)]
    pub jobs: Option<usize>,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// The `--robot` arm.
    #[command(flatten)]
    pub robot: super::flags::RobotArg,
    /// Step budget per episode.
    #[arg(long, default_value_t = crate::rollout::MAX_STEPS, value_parser = super::value::steps)]
    pub max_steps: usize,
    /// Also write the success table (by perturbation and by task, Markdown) to this file.
    #[arg(long)]
    pub table: Option<PathBuf>,
    /// Watch every episode with this saved detector (`docs/monitor.md`): its score and alarm
    /// step go into each record.
    #[arg(long)]
    pub monitor: Option<PathBuf>,
    /// With `--monitor`: end an episode at its first alarm, labelled `stopped` (neither success
    /// nor failure).
    #[arg(long, requires = "monitor")]
    pub stop_on_alarm: bool,
    /// The world (`--world`, `--libero-suite`, `--state`).
    #[command(flatten)]
    pub world: super::flags::WorldArg,
    /// LIBERO world: replay these actions open-loop (CSV, 7 numbers per line) instead of
    /// running a policy.
    #[arg(long)]
    pub actions: Option<PathBuf>,
    /// With --actions: write the trace here (`step,eef_x,eef_y,eef_z,finger_l,finger_r`; row
    /// 0 is the start, each later row is after that step).
    #[arg(long, requires = "actions")]
    pub trace: Option<PathBuf>,
    /// LIBERO world: replay --actions from every state file (`*.json`) in this folder, and
    /// write `<stem>.trace.csv` and `<stem>.objects.json` (object positions at the end) into
    /// --out-dir.
    #[arg(long, requires_all = ["actions", "out_dir"], conflicts_with = "trace")]
    pub states_dir: Option<PathBuf>,
    /// The output folder of --states-dir.
    #[arg(long, requires = "states_dir")]
    pub out_dir: Option<PathBuf>,
}

/// `rollout`'s policy when `--policy` is not given.
const DEFAULT_POLICY: &str = "scripted";

/// How recorded frames are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameFormat {
    /// PNG (`foxglove.CompressedImage`).
    Png,
    /// JPEG (`foxglove.CompressedImage`).
    Jpeg,
    /// Raw RGB8 (`foxglove.RawImage`).
    Raw,
}

impl FrameFormat {
    fn mode(self) -> ImageMode {
        match self {
            FrameFormat::Png => ImageMode::Png,
            FrameFormat::Jpeg => ImageMode::Jpeg,
            FrameFormat::Raw => ImageMode::Raw,
        }
    }
}

fn plan(args: &Args) -> anyhow::Result<BatchPlan> {
    let mut policy_cfg = args.policy_config.load()?;
    if let Some(k) = args.replan {
        anyhow::ensure!(k >= 1, "--replan must be at least 1");
        policy_cfg.replan_every = Some(k);
    }
    if let Some(e) = args.ensemble {
        policy_cfg.ensemble = Some(e);
    }
    if let Some(s) = args.seed {
        policy_cfg.seed = s;
    }
    let address = args.policy.or(DEFAULT_POLICY);
    let driver = Driver::parse(&address, &policy_cfg)?;
    let monitor =
        crate::monitor::rollout_plan(args.monitor.as_deref(), args.stop_on_alarm, &driver)?;
    anyhow::ensure!(args.image_size >= 1, "--image-size must be at least 1");
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(BatchPlan {
        perturb: None,
        monitor,
        driver,
        address,
        cameras: (!args.no_images).then_some(CameraConfig {
            size_px: args.image_size,
            profile: args.render_profile,
        }),
        record_images: args.record_images && !args.no_images,
        prompt: args.prompt.clone(),
        out: args.out.clone(),
        record_opts: RecordOptions {
            hidden_f16: args.hidden_f16,
            images: if args.record_images {
                args.image_format.mode()
            } else {
                ImageMode::None
            },
            control_dt_secs: 1.0 / crate::sim::CONTROL_HZ,
            compression: args.compression,
        },
        episode: EpisodeConfig {
            max_steps: args.max_steps,
            ..EpisodeConfig::default()
        },
        policy_cfg,
    })
}

/// Runs `safecast rollout`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    if args.world.is_libero()? {
        return run_libero(&args);
    }
    anyhow::ensure!(args.actions.is_none(), "--actions needs --world libero");
    let reg = TaskRegistry::load(&args.suite.dir())?;
    let tasks = select_tasks(&reg, &args.task)?;
    let inits =
        parse_indices(&args.init, INITS_PER_TASK).map_err(|e| anyhow::anyhow!("--init: {e}"))?;
    let mut plan = plan(&args)?;
    // Perturbation members: a pool expands to one episode per member.
    let members: Vec<Option<String>> = match &args.perturb {
        None => vec![None],
        Some(id) => {
            let dir = args.perturbations.dir();
            let mut set = crate::perturb::PerturbationSet::load_dir(&dir)?;
            set.ensure_point(id)
                .with_context(|| format!("--perturb {id}"))?;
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
    let split = &args.split;
    let jobs: Vec<BatchJob> = tasks
        .iter()
        .flat_map(|t| inits.iter().map(move |&i| (t, i)))
        .flat_map(|(task, init)| {
            members.iter().map(move |p| BatchJob {
                task,
                init,
                perturbation: p.clone(),
                split: split.clone(),
                file_stem: None,
            })
        })
        .collect();
    let library = args.robot.library()?;
    if args.json {
        super::log::hide_progress();
    }
    let bar = super::log::bar(jobs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} episodes ({eta} left)",
        )
        .context("progress template")?,
    );
    // Lines are printed in job order as soon as every earlier job is done.
    let mut done: Vec<Option<String>> = vec![None; jobs.len()];
    let mut printed = 0;
    let lines = run_batch(
        &library,
        &jobs,
        &plan,
        crate::rollout::batch::worker_count(args.jobs),
        |i, r| {
            bar.inc(1);
            done[i] = Some(if args.json {
                r.json().to_string()
            } else {
                r.text()
            });
            while let Some(Some(text)) = done.get(printed) {
                super::log::suspend(|| {
                    let _ = writeln!(std::io::stdout().lock(), "{text}");
                });
                printed += 1;
            }
        },
    );
    bar.finish_and_clear();
    print_summary(&lines, args.json);
    if let Some(path) = &args.table {
        let md = crate::rollout::tally::Tally::of(&lines).markdown();
        std::fs::write(path, md).with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(bad) = lines.iter().find(|l| l.write_error.is_some()) {
        anyhow::bail!(
            "writing rollout files failed: {}",
            bad.write_error.clone().unwrap_or_default()
        );
    }
    Ok(Outcome::Ok)
}

fn print_summary(lines: &[EpisodeResult], json: bool) {
    let n = lines.len();
    let count = |l: Label| lines.iter().filter(|x| x.label == l).count();
    let (s, f, a, st) = (
        count(Label::Success),
        count(Label::Failure),
        count(Label::Aborted),
        count(Label::Stopped),
    );
    // Stopped episodes are neither successes nor failures: out of the rate.
    let judged = n - st;
    let rate = if judged > 0 {
        s as f64 / judged as f64
    } else {
        0.0
    };
    let mut monitor = MonitorSummary::default();
    for l in lines {
        monitor.add_episode(l.label, l.steps as u32, l.monitor.as_ref());
    }
    let dt = 1.0 / crate::sim::CONTROL_HZ;
    if json {
        let mut j = json!({"summary": true, "episodes": n, "success": s, "failure": f, "aborted": a,
                           "stopped": st, "success_rate": rate});
        if monitor.episodes > 0 {
            j["monitor"] = monitor.json(dt);
        }
        println!("{j}");
    } else {
        println!(
            "summary: {s}/{judged} success ({:.1}%), {f} failure, {a} aborted, {st} stopped",
            100.0 * rate
        );
        if monitor.episodes > 0 {
            println!("{}", monitor.text(dt));
        }
    }
}

/// `safecast rollout --world libero --actions A.csv [--trace T.csv]`: an open-loop replay in
/// LIBERO's world, from `--state` or from `--task`/`--init`.
fn run_libero(args: &Args) -> anyhow::Result<Outcome> {
    use crate::scene::libero::{self, replay};
    let Some(actions_path) = &args.actions else {
        anyhow::bail!(
            "in the LIBERO world, rollout replays --actions A.csv (policy rollouts come with the LIBERO default)"
        );
    };
    let actions = replay::read_actions(actions_path)?;
    let lib = libero::LiberoRoot::locate()?;
    if let (Some(dir), Some(out)) = (&args.states_dir, &args.out_dir) {
        return replay_states(&lib, dir, out, &actions);
    }
    // A state file names its own task; --task and --init then do not apply.
    let (task, init) = match args.world.state {
        Some(_) => (0, 0),
        None => (
            args.task
                .parse()
                .context("--task in the LIBERO world is one task index of --libero-suite")?,
            args.init
                .parse()
                .context("--init in the LIBERO world is one init index")?,
        ),
    };
    let (_, mut sim) = libero::start(
        &lib,
        &args.world.libero_suite,
        task,
        init,
        args.world.state.as_deref(),
        7,
    )?;
    let rows = replay::replay(&mut sim, &actions)
        .with_context(|| format!("replaying {}", actions_path.display()))?;
    if let Some(trace) = &args.trace {
        replay::write_trace(trace, &rows)?;
    }
    if let (Some(first), Some(last)) = (rows.first(), rows.last()) {
        println!(
            "replayed {} actions: eef ({:.4}, {:.4}, {:.4}) -> ({:.4}, {:.4}, {:.4}) m, fingers ({:.4}, {:.4}) m",
            actions.len(),
            first.eef_x,
            first.eef_y,
            first.eef_z,
            last.eef_x,
            last.eef_y,
            last.eef_z,
            last.finger_l,
            last.finger_r
        );
    }
    Ok(Outcome::Ok)
}

/// `--states-dir`: replays the actions from every state file of a folder.
fn replay_states(
    lib: &crate::scene::libero::LiberoRoot,
    dir: &std::path::Path,
    out: &std::path::Path,
    actions: &[crate::sim::Action],
) -> anyhow::Result<Outcome> {
    use crate::scene::libero::{StateFile, TaskCache, replay};
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    anyhow::ensure!(
        !files.is_empty(),
        "{}: no state files (*.json)",
        dir.display()
    );
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut cache = TaskCache::default();
    let bar = super::log::bar(files.len() as u64);
    for path in &files {
        let file = StateFile::read(path)?;
        let task = cache.get(lib, &file.suite, file.task)?;
        let mut sim = task.sim_at_state(&file, path)?;
        let rows = replay::replay(&mut sim, actions)
            .with_context(|| format!("replaying from {}", path.display()))?;
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        replay::write_trace(&out.join(format!("{stem}.trace.csv")), &rows)?;
        let objects = serde_json::to_string(&replay::object_positions(&sim, task))?;
        let obj_path = out.join(format!("{stem}.objects.json"));
        std::fs::write(&obj_path, objects)
            .with_context(|| format!("cannot write {}", obj_path.display()))?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "replayed {} actions from {} states into {}",
        actions.len(),
        files.len(),
        out.display()
    );
    Ok(Outcome::Ok)
}
