//! `safecast demos`: the scripted expert's demonstrations as a LeRobot v2.1 dataset.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::Outcome;
use crate::demos::{DemoPlan, DemoRequest, DemoSummary};
use crate::render::RenderProfile;
use crate::rollout::cameras::CameraConfig;
use crate::rollout::select::parse_indices;
use crate::rollout::select::select_tasks;
use crate::scene::{INITS_PER_TASK, SeedSpace};
use crate::task::TaskRegistry;

/// Largest demo init index accepted (the demo seed space is not limited to 50).
const MAX_DEMO_INITS: usize = 100_000;

/// Arguments of `safecast demos`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task index, name, `all`, or a list/range of indices (`0..4`, inclusive).
    #[arg(long, default_value = "all")]
    pub task: String,
    /// Scene indices in the seed space: `all` (= 0..49), `0..49` (inclusive), `1,4,7`.
    #[arg(long, default_value = "0..49")]
    pub inits: String,
    /// Convert the successful MCAP rollouts of this directory instead of running the expert
    /// (they need frames at every step: `rollout --record-images --replan 1`).
    #[arg(long)]
    pub from_rollouts: Option<PathBuf>,
    /// Output dataset directory (created; a rerun resumes, a different dataset is refused).
    #[arg(long)]
    pub out: PathBuf,
    /// Render side of both cameras in pixels (stored as rendered, before openpi's resize).
    #[arg(long, default_value_t = 256, value_parser = super::value::px)]
    pub image_size: u32,
    /// Render profile of the cameras.
    #[arg(long, value_enum, default_value_t = RenderProfile::Fast)]
    pub render_profile: RenderProfile,
    /// Where scenes come from: `demo` (disjoint from the evaluation inits) or `eval`.
    #[arg(long, value_enum, default_value_t = SeedSpaceArg::Demo)]
    pub seed_space: SeedSpaceArg,
    /// Drop zero-motion steps (OpenVLA's no-op filter).
    #[arg(long)]
    pub skip_noops: bool,
    /// DART noise: standard deviation (action units) of a Gaussian added to the applied
    /// motion, held for 5 steps; the stored actions stay the expert's labels.
    #[arg(long, default_value_t = 0.0, value_parser = super::value::fraction)]
    pub dart_noise: f64,
    /// DAgger: this policy (`learned:DIR`, `ws://…`) drives and the expert labels every state it
    /// visits; finished episodes are kept whether or not they succeed (docs/demos.md).
    #[arg(long)]
    pub dagger: Option<String>,
    /// DAgger: probability that the expert plays a chunk instead of the learner.
    #[arg(long, default_value_t = 0.5, requires = "dagger", value_parser = super::value::fraction)]
    pub dagger_beta: f64,
    /// DAgger: steps of the learner's chunk played before it is asked again (default: the
    /// learner's own `replan_every`, else 5).
    #[arg(long, requires = "dagger", value_parser = super::value::replan)]
    pub replan: Option<usize>,
    /// DAgger: temporal ensembling of the learner's chunks, a decay m or `off` (default: the
    /// learner's own `temporal_ensemble`, so the learned policy drives ensembled, as deployed).
    #[arg(long, requires = "dagger")]
    pub ensemble: Option<crate::policy::config::Ensemble>,
    /// Run under a perturbation id or pool (each member is its own episode; its prompt is the
    /// task text).
    #[arg(long)]
    pub perturb: Option<String>,
    /// The `--perturbations` directory.
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    /// The `--policy-config` file. Only its `rotate_180` is used: the frames are oriented as
    /// the websocket client with that config sends them.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// The `--jobs` worker count.
    #[command(flatten)]
    pub jobs: super::flags::Jobs,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// The `--robot` arm (its demonstrations are written with the same 8-D state).
    #[command(flatten)]
    pub robot: super::flags::RobotArg,
    /// Step budget per episode.
    #[arg(long, default_value_t = crate::rollout::MAX_STEPS, value_parser = super::value::steps)]
    pub max_steps: usize,
}

/// `--seed-space`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SeedSpaceArg {
    /// The demonstration seed space, disjoint from every evaluation init.
    Demo,
    /// The evaluation inits' own seeds.
    Eval,
}

fn rotate_180(args: &Args) -> anyhow::Result<bool> {
    Ok(args.policy_config.load()?.preprocess.rotate_180)
}

fn request(args: &Args) -> anyhow::Result<DemoRequest> {
    let reg = TaskRegistry::load(&args.suite.dir())?;
    let tasks = select_tasks(&reg, &args.task)?
        .into_iter()
        .cloned()
        .collect();
    let seed_space = match args.seed_space {
        SeedSpaceArg::Demo => SeedSpace::Demo,
        SeedSpaceArg::Eval => SeedSpace::Eval,
    };
    let bound = match seed_space {
        SeedSpace::Demo if !args.inits.trim().eq_ignore_ascii_case("all") => MAX_DEMO_INITS,
        _ => INITS_PER_TASK,
    };
    let inits = parse_indices(&args.inits, bound).map_err(|e| anyhow::anyhow!("--inits: {e}"))?;
    let rotate_180 = rotate_180(args)?;
    let perturb = match &args.perturb {
        None => None,
        Some(id) => {
            let dir = args.perturbations.dir();
            let set = crate::perturb::PerturbationSet::load_dir(&dir)?;
            Some((id.clone(), set, reg.clone()))
        }
    };
    anyhow::ensure!(args.image_size >= 1, "--image-size must be at least 1");
    Ok(DemoRequest {
        tasks,
        inits,
        perturb,
        cameras: CameraConfig {
            size_px: args.image_size,
            profile: args.render_profile,
        },
        rotate_180,
        seed_space,
        skip_noops: args.skip_noops,
        dart_noise: args.dart_noise,
        dagger: args
            .dagger
            .as_ref()
            .map(|p| crate::demos::store::DaggerSpec {
                policy: p.clone(),
                beta: args.dagger_beta,
                replan_every: args.replan,
                ensemble: args.ensemble.map(|e| e.to_string()),
            }),
        max_steps: args.max_steps,
        out: args.out.clone(),
    })
}

fn progress_bar(len: usize) -> anyhow::Result<ProgressBar> {
    let bar = super::log::bar(len as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} episodes, {per_sec}, {eta} left, {msg}",
        )
        .context("progress template")?,
    );
    Ok(bar)
}

/// Runs `safecast demos`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let started = Instant::now();
    let workers = args.jobs.workers();
    let mut first = true;
    let mut on_progress = |bar: &ProgressBar, p: crate::demos::Progress| {
        bar.set_position(p.done as u64);
        bar.set_message(format!("{} kept", p.kept));
        if first {
            // Jobs resumed from an earlier run do not count toward the rate.
            bar.reset();
            bar.set_position(p.done as u64);
            first = false;
        }
    };
    let summary = if let Some(dir) = &args.from_rollouts {
        let plan = crate::demos::from_rollouts::RolloutsPlan::new(
            dir,
            args.out.clone(),
            rotate_180(&args)?,
            args.skip_noops,
        )?;
        let bar = progress_bar(plan.files.len())?;
        let s = crate::demos::from_rollouts::run(&plan, workers, |p| on_progress(&bar, p));
        bar.finish_and_clear();
        s
    } else {
        let plan = DemoPlan::new(request(&args)?)?;
        let bar = progress_bar(plan.jobs.len())?;
        let s = crate::demos::run(&args.robot.library()?, &plan, workers, |p| {
            on_progress(&bar, p)
        });
        bar.finish_and_clear();
        s
    };
    let summary = summary?;
    print_summary(&summary, started.elapsed().as_secs_f64());
    Ok(Outcome::Ok)
}

fn print_summary(s: &DemoSummary, wall_secs: f64) {
    for (task, k) in &s.per_task {
        println!(
            "{:>3}/{:<3} kept ({:5.1}%)  {task}",
            k.kept,
            k.jobs,
            100.0 * k.kept as f64 / k.jobs.max(1) as f64
        );
    }
    for (job, label, reason) in &s.dropped {
        println!("not kept: {job} {label} {reason}");
    }
    println!(
        "dataset {}: {} episodes, {} frames, {} tasks, {:.1} MiB of parquet, {} no-ops dropped, \
         {} jobs resumed, {:.1} s",
        s.out.display(),
        s.totals.episodes,
        s.totals.frames,
        s.totals.tasks,
        s.bytes as f64 / (1024.0 * 1024.0),
        s.noops_dropped,
        s.resumed,
        wall_secs
    );
}
