//! `safecast campaign [CONFIG.toml] --out DIR`: source, contrast and evaluation rollouts, DTW
//! active rejection, the dataset and the C1–C4 experiment, in one resumable run
//! ([`crate::campaign::run()`]; this file only builds its plan and shows its progress).
//!
//! `--shard i/n` runs one share of the rollouts on one machine, and a final run without
//! `--shard` finishes the rest. `--slurm --shards N` submits that as a Slurm job array and a
//! finalize job (`docs/slurm.md`); `safecast campaign status DIR` shows how far it is.

pub mod compare;
pub mod slurm;
pub mod status;

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use crate::campaign::run::{check_policy_server, open_dir, policy_driver};
use crate::campaign::{
    CampaignConfig, Phase, PolicyServerSpec, Reporter, Resolved, RunContext, RunOutcome, RunPlan,
    Shard,
};
use crate::cli::Outcome;
use crate::task::default_suite_dir;

/// Arguments of `safecast campaign`.
#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Campaign TOML (`docs/campaign.md`); default: the small built-in campaign.
    pub config: Option<PathBuf>,
    /// Campaign directory (created; reused to resume).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// The `--policy` address: overrides the config's policy address.
    #[command(flatten)]
    pub policy: super::flags::PolicyAddr,
    /// The `--policy-config` file.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// Run only rollout shard `i/n` (round robin over the plan), then stop.
    #[arg(long)]
    pub shard: Option<String>,
    /// The `--jobs` worker count.
    #[command(flatten)]
    pub jobs: super::flags::Jobs,
    /// Experiment TOML for the trainer (default: SAFE-MLP, C1–C4).
    #[arg(long)]
    pub experiment: Option<PathBuf>,
    /// Seeds of the experiment (overrides the campaign's `seeds`).
    #[arg(long, value_parser = super::value::seeds)]
    pub seeds: Option<usize>,
    /// Stop after rejection and the dataset; train nothing.
    #[arg(long)]
    pub no_experiment: bool,
    /// The `--perturbations` directory.
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// Watch every rollout with this saved detector (`docs/monitor.md`); the summary reports
    /// failures caught, successes interrupted and the lead time. Resume with the same flags.
    #[arg(long)]
    pub monitor: Option<PathBuf>,
    /// With `--monitor`: end each episode at its first alarm, labelled `stopped`.
    #[arg(long, requires = "monitor")]
    pub stop_on_alarm: bool,
    /// Start this policy server for the run (`sh -c`, `{port}` replaced by a free port) and
    /// stop it at the end; the policy address must contain `{port}` too.
    #[arg(long, value_name = "'CMD {port}'")]
    pub policy_server_cmd: Option<String>,
    /// Seconds to wait for the policy server's port to answer.
    #[arg(long, value_name = "SECS", default_value_t = 600.0, value_parser = super::value::secs)]
    pub policy_server_timeout: f64,
    /// Submit the campaign to Slurm: a job array of `--shards` tasks, then a finalize job.
    #[arg(long, requires = "shards", conflicts_with = "shard")]
    pub slurm: bool,
    /// Number of array tasks (shards) for `--slurm`.
    #[arg(long, requires = "slurm", value_parser = super::value::shards)]
    pub shards: Option<usize>,
    /// Extra `#SBATCH` option for both scripts (repeatable), e.g. `--sbatch-arg=--gres=gpu:1`.
    #[arg(
        long = "sbatch-arg",
        value_name = "ARG",
        allow_hyphen_values = true,
        requires = "slurm"
    )]
    pub sbatch_args: Vec<String>,
    /// With `--slurm`: write and print the scripts, submit nothing.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
    /// Keep both cameras' frames of every inference in the records (JPEG), for `safecast
    /// video` and the report's gallery without a replay (needed for a policy behind a server).
    #[arg(long)]
    pub record_images: bool,
    /// With `--slurm`: submit only the shards that still have missing or aborted records.
    #[arg(long, requires = "slurm")]
    pub only_missing: bool,
}

/// The subcommands of `safecast campaign`.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Done, aborted and missing records per stage and shard (and the Slurm jobs' states).
    Status(status::Args),
    /// Contrast strategies of finished campaigns against each other and C1, by search seed.
    Compare(compare::Args),
}

/// Loads the config (or the built-in one), the suite and the perturbations, and plans.
pub(crate) fn load(
    config: Option<&PathBuf>,
    suite: Option<&PathBuf>,
    perturbations: Option<&PathBuf>,
    policy: Option<&String>,
) -> anyhow::Result<Resolved> {
    let mut cfg: CampaignConfig = super::load_toml(config)?;
    if let (Some(robot), Some(path)) = (cfg.robot.take(), config) {
        let mut robot = robot.relative_to(path);
        robot.urdf = std::path::absolute(&robot.urdf)?;
        robot.package_path = robot.package_path.map(std::path::absolute).transpose()?;
        cfg.robot = Some(robot);
    }
    if let Some(p) = policy {
        cfg.policy = p.clone();
    }
    let suite_dir = suite.cloned().unwrap_or_else(default_suite_dir);
    let perturbations_dir = perturbations
        .cloned()
        .unwrap_or_else(crate::perturb::default_dir);
    Ok(Resolved::new(cfg, suite_dir, perturbations_dir)?)
}

/// Progress bars (stderr) for the stages of a run, status lines as INFO logs (stderr),
/// tables on stdout.
struct Bars {
    bar: Option<ProgressBar>,
}

impl Bars {
    fn style(phase: Phase) -> ProgressStyle {
        let template = match phase {
            Phase::Sheet => "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} variations {msg}",
            Phase::Rollouts => {
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} rollouts ({eta} left) {msg}"
            }
            Phase::Experiment => "{elapsed_precise} probes {pos}/{len} {bar:30} {msg}",
        };
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar())
    }
}

impl Reporter for Bars {
    fn stage_start(&mut self, phase: Phase, items: usize) {
        let bar = super::log::bar(items as u64);
        bar.set_style(Self::style(phase));
        if let Some(old) = self.bar.replace(bar) {
            old.finish_and_clear();
        }
    }

    fn progress(&mut self, _phase: Phase, done: usize, total: usize, label: &str) {
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64);
            bar.set_position(done as u64);
            if !label.is_empty() {
                bar.set_message(label.to_string());
            }
        }
    }

    fn stage_done(&mut self, _phase: Phase) {
        if let Some(bar) = self.bar.take() {
            bar.finish_and_clear();
        }
    }

    fn message(&mut self, text: &str) {
        tracing::info!("{text}");
    }

    fn table(&mut self, text: &str) {
        super::log::suspend(|| println!("{text}"));
    }
}

/// Runs `safecast campaign`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        Some(Command::Status(a)) => return status::run(a),
        Some(Command::Compare(a)) => return compare::run(a),
        None => {}
    }
    let out = args.out.clone().context("--out DIR is required")?;
    let campaign = load(
        args.config.as_ref(),
        args.suite.suite.as_ref(),
        args.perturbations.perturbations.as_ref(),
        args.policy.policy.as_ref(),
    )?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    // Everything that can be checked before the first rollout is checked here, so a bad
    // config never reaches the directory.
    let exp: crate::eval::experiment::ExperimentConfig =
        super::load_toml(args.experiment.as_ref())?;
    let exp_plan = exp.plan(Some(args.seeds.unwrap_or(campaign.cfg.seeds)))?;
    check_policy_server(&campaign.cfg.policy, args.policy_server_cmd.as_deref())?;
    let mut bars = Bars { bar: None };
    if args.slurm {
        let _lock = open_dir(&out, &campaign.cfg, shard, &mut bars)?;
        return slurm::run(&args, &out, &campaign);
    }
    let library = campaign.cfg.library()?;
    let policy_cfg = args.policy_config.load()?;
    let driver = policy_driver(&campaign.cfg, &policy_cfg, args.policy_server_cmd.is_some())?;
    let monitor =
        crate::monitor::rollout_plan(args.monitor.as_deref(), args.stop_on_alarm, &driver)?;
    let plan = RunPlan {
        campaign,
        shard,
        policy_cfg,
        monitor,
        experiment: (!args.no_experiment).then_some(exp_plan),
        policy_server: args
            .policy_server_cmd
            .clone()
            .map(|command| PolicyServerSpec {
                command,
                timeout: crate::policy::config::duration(args.policy_server_timeout),
            }),
        workers: args.jobs.workers(),
        record_images: args.record_images,
        page: true,
    };
    let ctx = RunContext {
        out: &out,
        library: &library,
    };
    match crate::campaign::run(&plan, &ctx, &mut bars)? {
        RunOutcome::ShardDone(s) => println!(
            "shard {}/{} done; run again without --shard once every shard is in",
            s.index, s.count
        ),
        RunOutcome::Done { .. } => println!("campaign done: {}", out.display()),
    }
    Ok(Outcome::Ok)
}
