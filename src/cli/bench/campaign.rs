//! `safecast bench campaign`: the same campaign run once per policy, back to back in one
//! process, so that the wall-time ratio of two policies is measured under the same load. The
//! raw MuJoCo step and render rates of the same scene, measured in the same run, say how much
//! of each wall time the simulation and the cameras alone would take.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::campaign::run::policy_driver;
use crate::campaign::scaling::{
    Workload, campaign_workload, load_average, raw_camera_pairs_per_sec, raw_control_steps_per_sec,
};
use crate::campaign::{Phase, Reporter, Resolved, RunContext, RunOutcome, RunPlan};
use crate::cli::Outcome;
use crate::policy::PolicyConfig;
use crate::render::RenderProfile;
use crate::scene::{AssetLibrary, SceneOptions};

/// Arguments of `safecast bench campaign`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Campaign config (default: the built-in default campaign). `examples/campaign_bench.toml`
    /// is the default campaign's structure at about a quarter of its rollouts.
    pub config: Option<PathBuf>,
    /// Policies to compare, in order; the ratio is each one's wall time over the first's.
    #[arg(long, value_delimiter = ',', default_value = "reference,learned")]
    pub policies: Vec<String>,
    /// Experiment seeds (default: the config's).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Campaign directories go under this directory, one per policy (default: a temporary
    /// directory, removed at the end).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The `--jobs` worker count.
    #[command(flatten)]
    pub jobs: crate::cli::flags::Jobs,
}

/// Wall time per reported phase of one run.
#[derive(Debug, Default)]
struct StageClock {
    started: Option<(Phase, Instant)>,
    rollouts_secs: f64,
    experiment_secs: f64,
}

impl Reporter for StageClock {
    fn stage_start(&mut self, phase: Phase, _items: usize) {
        self.started = Some((phase, Instant::now()));
    }

    fn stage_done(&mut self, phase: Phase) {
        if let Some((p, t0)) = self.started.take() {
            let secs = t0.elapsed().as_secs_f64();
            match (p == phase, phase) {
                (true, Phase::Rollouts) => self.rollouts_secs += secs,
                (true, Phase::Experiment) => self.experiment_secs += secs,
                _ => {}
            }
        }
    }

    fn message(&mut self, _text: &str) {}
}

/// One policy's measured run.
struct Measured {
    policy: String,
    wall_secs: f64,
    clock: StageClock,
    work: Workload,
}

fn run_one(
    args: &Args,
    policy: &str,
    dir: &std::path::Path,
    library: &AssetLibrary,
) -> anyhow::Result<Measured> {
    let mut cfg: crate::campaign::CampaignConfig = crate::cli::load_toml(args.config.as_ref())?;
    cfg.policy = policy.to_string();
    let seeds = args.seeds.unwrap_or(cfg.seeds);
    let campaign = Resolved::new(
        cfg,
        crate::task::default_suite_dir(),
        crate::perturb::default_dir(),
    )?;
    let exp = crate::eval::experiment::ExperimentConfig::default().plan(Some(seeds))?;
    let policy_cfg = PolicyConfig::default();
    // Checks the address before any directory is made.
    policy_driver(&campaign.cfg, &policy_cfg, false)?;
    let jobs = campaign.jobs.clone();
    let plan = RunPlan {
        campaign,
        shard: None,
        policy_cfg,
        monitor: None,
        experiment: Some(exp),
        policy_server: None,
        workers: args.jobs.workers(),
        // The bench times the pipeline; the page (replays, clips) is not part of it.
        record_images: false,
        page: false,
    };
    let out = dir.join(policy.replace([':', '/'], "_"));
    anyhow::ensure!(
        !out.exists(),
        "{} exists: a bench run starts from an empty directory",
        out.display()
    );
    let ctx = RunContext { out: &out, library };
    let mut clock = StageClock::default();
    let t0 = Instant::now();
    let outcome = crate::campaign::run(&plan, &ctx, &mut clock)?;
    let wall_secs = t0.elapsed().as_secs_f64();
    anyhow::ensure!(
        matches!(outcome, RunOutcome::Done { .. }),
        "the campaign did not finish"
    );
    let work = campaign_workload(&jobs, &out).context("reading the bench campaign's records")?;
    Ok(Measured {
        policy: policy.to_string(),
        wall_secs,
        clock,
        work,
    })
}

fn load_text() -> String {
    load_average().map_or("unknown".to_string(), |l| {
        format!("{:.2} {:.2} {:.2}", l[0], l[1], l[2])
    })
}

/// Runs `safecast bench campaign`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    anyhow::ensure!(!args.policies.is_empty(), "--policies is empty");
    let library = AssetLibrary::bundled();
    let tmp = tempdir_under(args.out.as_deref())?;
    println!(
        "campaign bench: {} on {} worker(s), load average {}",
        args.config
            .as_ref()
            .map_or("the default campaign".to_string(), |p| p
                .display()
                .to_string()),
        args.jobs.workers(),
        load_text()
    );

    // Raw MuJoCo on one thread, same scene as the first rollout (task 0, init 0).
    let reg = crate::task::TaskRegistry::load_default()?;
    let first = reg.tasks.first().context("the suite has no task")?;
    let mut scene = crate::scene::build(
        &library,
        &first.name,
        &first.problem,
        0,
        &SceneOptions::default(),
    )
    .context("building the raw-rate scene")?;
    let raw_steps = raw_control_steps_per_sec(&mut scene, 1000);
    let raw_pairs = raw_camera_pairs_per_sec(&mut scene, 128, RenderProfile::Fast, 100)?;
    println!(
        "raw on 1 thread: {raw_steps:.0} control steps/s (mj_step x {}), {raw_pairs:.1} camera pairs/s (128 px fast)",
        crate::sim::SUBSTEPS
    );

    let mut runs = Vec::new();
    for policy in &args.policies {
        let m = run_one(&args, policy, &tmp.path, &library)
            .with_context(|| format!("the bench campaign with --policy {policy}"))?;
        let w = &m.work;
        let raw_secs = w.control_steps as f64 / raw_steps + w.inferences as f64 / raw_pairs;
        println!(
            "{:<12} {:>8.1} s wall (rollouts {:.1} s, experiment {:.1} s, rest {:.1} s); {} episodes, {} successes, {} control steps, {} inferences; raw MuJoCo step + render of the same work {:.1} s on 1 thread = {:.3} of wall x workers; load average {}",
            m.policy,
            m.wall_secs,
            m.clock.rollouts_secs,
            m.clock.experiment_secs,
            m.wall_secs - m.clock.rollouts_secs - m.clock.experiment_secs,
            w.episodes,
            w.successes,
            w.control_steps,
            w.inferences,
            raw_secs,
            raw_secs / (m.wall_secs * args.jobs.workers() as f64),
            load_text()
        );
        runs.push(m);
    }
    if let Some(base) = runs.first() {
        for m in &runs[1..] {
            println!(
                "ratio {} / {}: {:.2}x wall, {:.2}x rollouts",
                m.policy,
                base.policy,
                m.wall_secs / base.wall_secs,
                m.clock.rollouts_secs / base.clock.rollouts_secs.max(1e-9)
            );
        }
    }
    Ok(Outcome::Ok)
}

/// A directory for the bench's campaigns: under `parent` (kept), or a fresh temporary one
/// (removed on drop).
struct BenchDir {
    path: PathBuf,
    remove: bool,
}

impl Drop for BenchDir {
    fn drop(&mut self) {
        if self.remove {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

fn tempdir_under(parent: Option<&std::path::Path>) -> anyhow::Result<BenchDir> {
    if let Some(p) = parent {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
        return Ok(BenchDir {
            path: p.to_path_buf(),
            remove: false,
        });
    }
    let path = std::env::temp_dir().join(format!("safecast-bench-campaign-{}", std::process::id()));
    std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
    Ok(BenchDir { path, remove: true })
}
