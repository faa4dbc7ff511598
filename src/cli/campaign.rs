//! `safecast campaign [CONFIG.toml] --out DIR`: source, contrast and evaluation rollouts, DTW
//! active rejection, the dataset and the C1–C4 experiment, in one resumable run.
//!
//! `DIR` holds `campaign.toml` (the config used), `rollouts/<stem>.mcap` (one per planned job),
//! `rejection.jsonl`, `dataset/`, `report/` and `summary.json`. A rerun skips every job whose
//! finished record is already there and reruns aborted ones; `--shard i/n` runs one share of
//! the rollouts on one machine, and a final run without `--shard` finishes the rest.
//! `--slurm --shards N` submits that as a Slurm job array and a finalize job
//! (`docs/slurm.md`); `safecast campaign status DIR` shows how far it is.

mod output;
pub mod slurm;
pub mod status;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use crate::campaign::server::{PORT_PLACEHOLDER, PolicyServerProcess};
use crate::campaign::{CampaignConfig, Candidate, Job, Shard, Stage, Verdict, reject};
use crate::cli::Outcome;
use crate::dataset::from_record::{Conversion, convert};
use crate::dataset::{Dataset, Split};
use crate::dtw::Decision;
use crate::policy::{PolicyConfig, PolicyConfigFile};
use crate::record::{ImageMode, Label, RecordOptions, RolloutRecord};
use crate::render::RenderProfile;
use crate::rollout::batch::{BatchJob, BatchPlan, Driver, PerturbContext, run_batch};
use crate::rollout::cameras::CameraConfig;
use crate::rollout::monitor::MonitorPlan;
use crate::rollout::{EpisodeConfig, MAX_STEPS};
use crate::scene::AssetLibrary;
use crate::task::{TaskRegistry, default_suite_dir};

use output::{
    Counts, DETECTOR_ALPHA, check_monitor, conditions_table, detector_table, monitor_summary,
    print_stages, write_rejection,
};

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// Campaign TOML (`docs/campaign.md`); default: the small built-in campaign.
    pub config: Option<PathBuf>,
    /// Campaign directory (created; reused to resume).
    #[arg(long, required = true)]
    pub out: Option<PathBuf>,
    /// Policy address, overriding the config's (`reference`, `ws://HOST:PORT`, …).
    #[arg(long)]
    pub policy: Option<String>,
    /// Policy settings (TOML with a `[policy]` table, as for `rollout`).
    #[arg(long)]
    pub policy_config: Option<PathBuf>,
    /// Run only rollout shard `i/n` (round robin over the plan), then stop.
    #[arg(long)]
    pub shard: Option<String>,
    #[command(flatten)]
    pub jobs: super::flags::Jobs,
    /// Experiment TOML for the trainer (default: SAFE-MLP, C1–C4).
    #[arg(long)]
    pub experiment: Option<PathBuf>,
    /// Seeds of the experiment (overrides the campaign's `seeds`).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Stop after rejection and the dataset; train nothing.
    #[arg(long)]
    pub no_experiment: bool,
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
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
    #[arg(long, value_name = "SECS", default_value_t = 600.0)]
    pub policy_server_timeout: f64,
    /// Submit the campaign to Slurm: a job array of `--shards` tasks, then a finalize job.
    #[arg(long, requires = "shards", conflicts_with = "shard")]
    pub slurm: bool,
    /// Number of array tasks (shards) for `--slurm`.
    #[arg(long, requires = "slurm")]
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
    /// With `--slurm`: submit only the shards that still have missing or aborted records.
    #[arg(long, requires = "slurm")]
    pub only_missing: bool,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Done, aborted and missing records per stage and shard (and the Slurm jobs' states).
    Status(status::Args),
}

/// A campaign's config and plan, resolved against the suite and the perturbations.
pub(crate) struct Loaded {
    pub cfg: CampaignConfig,
    pub reg: TaskRegistry,
    pub set: crate::perturb::PerturbationSet,
    pub jobs: Vec<Job>,
    pub suite_dir: PathBuf,
    pub perturbations_dir: PathBuf,
}

/// Loads the config (or the built-in one), the suite and the perturbations, and plans.
pub(crate) fn load(
    config: Option<&PathBuf>,
    suite: Option<&PathBuf>,
    perturbations: Option<&PathBuf>,
    policy: Option<&String>,
) -> anyhow::Result<Loaded> {
    let mut cfg: CampaignConfig = super::load_toml(config)?;
    if let Some(p) = policy {
        cfg.policy = p.clone();
    }
    let suite_dir = suite.cloned().unwrap_or_else(default_suite_dir);
    let reg = TaskRegistry::load(&suite_dir)?;
    let perturbations_dir = perturbations
        .cloned()
        .unwrap_or_else(crate::perturb::default_dir);
    let set = crate::perturb::PerturbationSet::load_dir(&perturbations_dir)?;
    let expand = |id: &str| {
        Ok(set
            .expand(id)?
            .into_iter()
            .map(|p| p.id().to_string())
            .collect())
    };
    let jobs = cfg.plan(reg.len(), &expand)?;
    Ok(Loaded {
        cfg,
        reg,
        set,
        jobs,
        suite_dir,
        perturbations_dir,
    })
}

/// Writes `campaign.toml`, or checks that the directory was made by a campaign with the same
/// rollouts. Fields that only steer rejection and training (budgets, τ, seeds, …) may change:
/// every run recomputes those from the records, so a corrected config can always finish a
/// directory. The file is replaced atomically, so a kill never leaves it half-written.
fn pin_config(dir: &Path, cfg: &CampaignConfig) -> anyhow::Result<()> {
    let path = dir.join("campaign.toml");
    let text = toml::to_string(cfg).context("serialising the campaign")?;
    if path.exists() {
        let old = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let old: CampaignConfig =
            toml::from_str(&old).with_context(|| format!("parsing {}", path.display()))?;
        let differ = old.rollout_fields_differing(cfg);
        anyhow::ensure!(
            differ.is_empty(),
            "{} was written by a different campaign (it differs in {}); resume with the same \
             rollouts or use a new --out",
            path.display(),
            differ.join(", ")
        );
        if &old == cfg {
            return Ok(());
        }
        println!(
            "campaign: {} updated (rejection or training settings changed; records are reused)",
            path.display()
        );
    }
    let tmp = dir.join(".campaign.toml.tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .with_context(|| format!("writing {}", path.display()))
}

fn progress(len: usize, quiet: bool, what: &str) -> anyhow::Result<ProgressBar> {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(len as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} {what} ({{eta}} left) {{msg}}"
        ))
        .context("progress template")?,
    );
    Ok(bar)
}

/// The end-effector path of a record, minus its first point (DTW compares shapes).
fn relative_path(rec: &RolloutRecord) -> Vec<[f64; 3]> {
    let path: Vec<[f64; 3]> = rec.steps.iter().map(|s| s.ee_pos_m).collect();
    crate::dtw::relative_trajectory(&path)
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    if let Some(Command::Status(a)) = args.command {
        return status::run(a);
    }
    let out = args.out.clone().context("--out DIR is required")?;
    let loaded = load(
        args.config.as_ref(),
        args.suite.suite.as_ref(),
        args.perturbations.perturbations.as_ref(),
        args.policy.as_ref(),
    )?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    // Everything that can be checked before the first rollout is checked here, so a bad
    // config never reaches the directory.
    let exp_plan = check_before_start(&args, &loaded.cfg)?;

    let out = &out;
    let rollouts_dir = out.join("rollouts");
    std::fs::create_dir_all(&rollouts_dir)
        .with_context(|| format!("creating {}", rollouts_dir.display()))?;
    let lock = crate::campaign::lock::acquire(out, shard.map(|s| (s.index, s.count)))?;
    if let Some(stale) = &lock.took_over {
        println!("campaign: took over the stale lock of {stale}, which no longer runs");
    }
    pin_config(out, &loaded.cfg)?;

    if args.slurm {
        return slurm::run(&args, out, &loaded);
    }

    // 1. Rollouts.
    let monitor = rollout_stage(&args, &loaded, shard, out, &rollouts_dir)?;
    if let Some(s) = shard {
        println!(
            "shard {}/{} done; run again without --shard once every shard is in",
            s.index, s.count
        );
        return Ok(Outcome::Ok);
    }
    let jobs = &loaded.jobs;
    // 2. Read every record back; the plan must be complete.
    let records = read_records(jobs, &rollouts_dir)?;
    let (by_stage, by_condition) = tally(jobs, &records);
    // 3. Active rejection over the contrast candidates.
    let verdicts = rejection_stage(&loaded.cfg, jobs, &records, out)?;
    // 4. The dataset.
    let ds = dataset_stage(&loaded.cfg, jobs, &records, &verdicts, out)?;

    let accepted = verdicts.iter().filter(|v| v.split.is_some()).count();
    let mut summary = json!({
        "jobs": jobs.len(),
        "policy": loaded.cfg.policy,
        "stages": by_stage.iter().map(|(s, c)| (s.as_str().to_string(), json!({
            "success": c.success, "failure": c.failure, "aborted": c.aborted,
            "stopped": c.stopped, "success_rate": c.success_rate(),
        }))).collect::<serde_json::Map<_, _>>(),
        "conditions": by_condition.iter().map(|((s, cond), c)| json!({
            "stage": s.as_str(), "condition": cond, "success": c.success,
            "failure": c.failure, "aborted": c.aborted, "stopped": c.stopped,
            "success_rate": c.success_rate(),
        })).collect::<Vec<_>>(),
        "contrast_candidates": verdicts.len(),
        "contrast_accepted": accepted,
        "dataset_rollouts": ds.len(),
    });
    print_stages(&by_stage);
    if let Some(m) = &monitor {
        summary["monitor"] = monitor_summary(jobs, &records, m);
    }
    let path = out.join("conditions.md");
    std::fs::write(&path, conditions_table(&by_condition))
        .with_context(|| format!("writing {}", path.display()))?;

    // 5. Train, calibrate and evaluate C1–C4.
    if !args.no_experiment {
        experiment_stage(&ds, &exp_plan, args.quiet, out, &mut summary)?;
    }
    let path = out.join("summary.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("writing {}", path.display()))?;
    println!("campaign done: {}", out.display());
    Ok(Outcome::Ok)
}

/// The experiment plan, and the policy-server flags checked against the policy address.
fn check_before_start(
    args: &Args,
    cfg: &CampaignConfig,
) -> anyhow::Result<crate::eval::experiment::ExperimentPlan> {
    let exp: crate::eval::experiment::ExperimentConfig =
        super::load_toml(args.experiment.as_ref())?;
    let exp_plan = exp.plan(Some(args.seeds.unwrap_or(cfg.seeds)))?;
    let uses_port = cfg.policy.contains(PORT_PLACEHOLDER);
    match &args.policy_server_cmd {
        Some(cmd) => anyhow::ensure!(
            cmd.contains(PORT_PLACEHOLDER) && uses_port,
            "with --policy-server-cmd both the command (`{cmd}`) and the policy address (`{}`) \
             need a `{PORT_PLACEHOLDER}` placeholder, e.g. `ws://127.0.0.1:{PORT_PLACEHOLDER}`",
            cfg.policy
        ),
        None => anyhow::ensure!(
            !uses_port,
            "policy address `{}` has a `{PORT_PLACEHOLDER}` placeholder, which only \
             --policy-server-cmd fills in",
            cfg.policy
        ),
    }
    Ok(exp_plan)
}

/// The record file of `job`.
fn record_path(rollouts_dir: &Path, job: &Job) -> PathBuf {
    rollouts_dir.join(format!("{}.mcap", job.stem()))
}

/// Stage 1: runs every owned job without a finished, non-aborted record (a finished record
/// made under another monitor setting stops the run). Returns the monitor plan.
fn rollout_stage(
    args: &Args,
    loaded: &Loaded,
    shard: Option<Shard>,
    out: &Path,
    rollouts_dir: &Path,
) -> anyhow::Result<Option<MonitorPlan>> {
    let Loaded {
        cfg,
        reg,
        set,
        jobs,
        ..
    } = loaded;
    let policy_cfg = match &args.policy_config {
        Some(p) => PolicyConfigFile::load(p)?
            .resolve(&p.display().to_string(), |k| std::env::var(k).ok())?,
        None => PolicyConfig::default(),
    };
    let parsed = if args.policy_server_cmd.is_none() {
        // Fail on a bad address before any episode runs.
        Some(Driver::parse(&cfg.policy, &policy_cfg)?)
    } else {
        None
    };
    anyhow::ensure!(
        parsed != Some(Driver::Scripted),
        "policy `scripted` (the privileged expert) records no hidden states, which a campaign's \
         dataset needs; use `learned`, `reference` or a server that sends them"
    );
    let monitor = super::rollout::monitor_plan(
        args.monitor.as_deref(),
        args.stop_on_alarm,
        parsed
            .as_ref()
            .unwrap_or(&Driver::Connect(cfg.policy.clone())),
    )?;
    let library = AssetLibrary::bundled();
    if shard.is_none_or(|s| s.index == 0) {
        write_sheets(cfg, set, reg, &library, out, jobs)?;
    }
    let mut todo: Vec<&Job> = Vec::new();
    for (k, job) in jobs.iter().enumerate() {
        if !shard.is_none_or(|s| s.owns(k)) {
            continue;
        }
        let path = record_path(rollouts_dir, job);
        match crate::record::read_rollout(&path) {
            Ok(rec) if rec.meta.label != Label::Aborted => {
                check_monitor(&path, &rec, monitor.as_ref())?
            }
            _ => todo.push(job),
        }
    }
    println!(
        "campaign: {} jobs planned ({} to run now{}), policy {}",
        jobs.len(),
        todo.len(),
        shard.map_or(String::new(), |s| format!(
            ", shard {}/{}",
            s.index, s.count
        )),
        cfg.policy
    );
    let ran = run_rollouts(
        args,
        loaded,
        &library,
        rollouts_dir,
        &todo,
        policy_cfg,
        monitor.clone(),
    )?;
    for (stage, c) in &ran {
        println!(
            "ran {:<9} {} success, {} failure, {} aborted, {} stopped",
            stage.as_str(),
            c.success,
            c.failure,
            c.aborted,
            c.stopped
        );
    }
    Ok(monitor)
}

/// Stage 2: every planned job's record, in plan order.
fn read_records(jobs: &[Job], rollouts_dir: &Path) -> anyhow::Result<Vec<RolloutRecord>> {
    let mut records = Vec::with_capacity(jobs.len());
    for job in jobs {
        let path = record_path(rollouts_dir, job);
        let rec = crate::record::read_rollout(&path)
            .with_context(|| format!("reading {} (job {})", path.display(), job.stem()))?;
        records.push(rec);
    }
    Ok(records)
}

/// Label counts per stage and per (stage, condition).
type Tally = (BTreeMap<Stage, Counts>, BTreeMap<(Stage, String), Counts>);

/// Counts the records' labels per stage and per condition.
fn tally(jobs: &[Job], records: &[RolloutRecord]) -> Tally {
    let mut by_stage = BTreeMap::<Stage, Counts>::new();
    let mut by_condition = BTreeMap::<(Stage, String), Counts>::new();
    for (job, rec) in jobs.iter().zip(records) {
        by_stage.entry(job.stage).or_default().add(rec.meta.label);
        let condition = if rec.meta.condition.is_empty() {
            job.condition()
        } else {
            rec.meta.condition.clone()
        };
        by_condition
            .entry((job.stage, condition))
            .or_default()
            .add(rec.meta.label);
    }
    (by_stage, by_condition)
}

/// Stage 3: active rejection over the contrast candidates, in plan order (aborted ones are
/// out); writes `rejection.jsonl`.
fn rejection_stage(
    cfg: &CampaignConfig,
    jobs: &[Job],
    records: &[RolloutRecord],
    out: &Path,
) -> anyhow::Result<Vec<Verdict>> {
    let candidates: Vec<Candidate> = jobs
        .iter()
        .zip(records)
        .filter(|(j, r)| {
            j.stage == Stage::Contrast && matches!(r.meta.label, Label::Success | Label::Failure)
        })
        .map(|(j, r)| Candidate {
            job: j.clone(),
            success: r.meta.label == Label::Success,
            trajectory: relative_path(r),
        })
        .collect();
    let verdicts = reject(&candidates, cfg.rejection(), cfg.contrast.cal_every)?;
    write_rejection(&out.join("rejection.jsonl"), &verdicts)?;
    Ok(verdicts)
}

/// Stage 4: the dataset, one row per labelled rollout with hidden states; written to
/// `dataset/`.
fn dataset_stage(
    cfg: &CampaignConfig,
    jobs: &[Job],
    records: &[RolloutRecord],
    verdicts: &[Verdict],
    out: &Path,
) -> anyhow::Result<Dataset> {
    let split_of: BTreeMap<&Job, &'static str> = verdicts
        .iter()
        .filter_map(|v| v.split.map(|s| (&v.job, s)))
        .collect();
    let mut ds = Dataset::new();
    let (mut no_hidden, mut stopped) = (0usize, 0usize);
    for (job, rec) in jobs.iter().zip(records) {
        let split = match job.stage {
            Stage::SrcTrain => Split::SrcTrain,
            Stage::SrcCal => Split::SrcCal,
            Stage::Eval => Split::Eval,
            Stage::Contrast => match split_of.get(job) {
                Some(&"cs_cal") => Split::CsCal,
                Some(_) => Split::CsTrain,
                None => continue,
            },
        };
        match convert(rec, Some(split), None)
            .with_context(|| format!("converting {}", job.stem()))?
        {
            Conversion::Row(row) => ds
                .push(*row)
                .with_context(|| format!("adding {}", job.stem()))?,
            Conversion::Aborted => {}
            Conversion::Stopped => stopped += 1,
            Conversion::NoHidden => no_hidden += 1,
        }
    }
    let accepted = verdicts.iter().filter(|v| v.split.is_some()).count();
    println!(
        "contrast: {} candidates, {accepted} accepted ({} too close, {} over budget)",
        verdicts.len(),
        verdicts
            .iter()
            .filter(|v| matches!(v.decision, Decision::TooClose { .. }))
            .count(),
        verdicts
            .iter()
            .filter(|v| v.decision == Decision::PoolFull)
            .count()
    );
    anyhow::ensure!(
        !ds.is_empty(),
        "no labelled rollout with hidden states for the dataset ({no_hidden} without them, \
         {stopped} stopped by the monitor): policy `{}` must send hidden states (`reference` or \
         a server that sends them), and a monitor must not stop every episode",
        cfg.policy
    );
    let ds_dir = out.join("dataset");
    ds.write(&ds_dir)
        .with_context(|| format!("writing {}", ds_dir.display()))?;
    println!("dataset: {} rollouts in {}", ds.len(), ds_dir.display());
    Ok(ds)
}

/// Stage 5: trains, calibrates and evaluates the experiment's configurations, writes
/// `report/`, and saves the deployable detector with its per-shift alarm table.
fn experiment_stage(
    ds: &Dataset,
    exp_plan: &crate::eval::experiment::ExperimentPlan,
    quiet: bool,
    out: &Path,
    summary: &mut serde_json::Value,
) -> anyhow::Result<()> {
    let res = crate::eval::experiment::run(ds, exp_plan, super::experiment::progress_bar(quiet))?;
    let report_dir = out.join("report");
    crate::report::write_report(&res, &report_dir, false)
        .with_context(|| format!("writing report to {}", report_dir.display()))?;
    let md = std::fs::read_to_string(report_dir.join("summary.md"))
        .with_context(|| format!("reading {}", report_dir.join("summary.md").display()))?;
    println!("{md}");
    summary["report"] = json!(report_dir.display().to_string());
    summary["train_secs"] = json!(res.timings.train_secs);
    // The deployable detector: C4 (or the last configuration) at α = 0.2, seed 0, and
    // how it and the first configuration (C1, SAFE) alarm under each evaluation shift.
    let names: Vec<&str> = exp_plan.configs.iter().map(|c| c.name.as_str()).collect();
    let deploy = names
        .iter()
        .find(|&&n| n == "C4")
        .or(names.last())
        .copied()
        .unwrap_or("C1");
    let mut compared = vec![names.first().copied().unwrap_or("C1")];
    if deploy != compared[0] {
        compared.push(deploy);
    }
    let eval_rows: Vec<&crate::dataset::RolloutData> = ds
        .rollouts()
        .iter()
        .filter(|r| r.split == Split::Eval)
        .collect();
    let mut by_config = Vec::new();
    for name in &compared {
        let det = crate::detector::fit(ds, exp_plan, name, 0, DETECTOR_ALPHA, |_| {})?;
        let counts = det.evaluate(eval_rows.iter().copied(), |r| {
            r.condition
                .split('/')
                .next()
                .unwrap_or("source")
                .to_string()
        })?;
        if *name == deploy {
            let det_dir = out.join("detector");
            det.save(&det_dir)?;
            println!(
                "detector: {deploy} at α = {DETECTOR_ALPHA} saved to {} (`safecast detector score --detector {} ROLLOUTS`)",
                det_dir.display(),
                det_dir.display()
            );
            summary["detector"] = json!(det_dir.display().to_string());
        }
        by_config.push((name.to_string(), counts));
    }
    let table = detector_table(&by_config);
    let path = out.join("detector_eval.md");
    std::fs::write(&path, &table).with_context(|| format!("writing {}", path.display()))?;
    println!("{table}");
    Ok(())
}

/// Runs the rollouts of `todo` (starting the policy server first when there is one) and
/// counts their labels per stage.
fn run_rollouts(
    args: &Args,
    loaded: &Loaded,
    library: &AssetLibrary,
    rollouts_dir: &Path,
    todo: &[&Job],
    policy_cfg: PolicyConfig,
    monitor: Option<MonitorPlan>,
) -> anyhow::Result<BTreeMap<Stage, Counts>> {
    let Loaded { cfg, reg, set, .. } = loaded;
    let mut ran = BTreeMap::<Stage, Counts>::new();
    if todo.is_empty() {
        return Ok(ran);
    }
    let batch: Vec<BatchJob> = todo
        .iter()
        .map(|j| BatchJob {
            task: &reg.tasks[j.task],
            init: j.init,
            perturbation: j.perturbation.clone(),
            split: j.stage.as_str().to_string(),
            file_stem: Some(j.stem()),
        })
        .collect();
    // The policy server of this run (there is something to run); stopped on drop.
    let server = match &args.policy_server_cmd {
        Some(cmd) => {
            let timeout = std::time::Duration::from_secs_f64(args.policy_server_timeout.max(0.0));
            let server = PolicyServerProcess::start(cmd, &cfg.policy, timeout)?;
            println!(
                "policy server: pid {} answered on {} after {:.1} s",
                server.pid(),
                server.address,
                server.startup_secs
            );
            Some(server)
        }
        _ => None,
    };
    let address = server
        .as_ref()
        .map_or_else(|| cfg.policy.clone(), |s| s.address.clone());
    let plan = BatchPlan {
        monitor,
        driver: Driver::parse(&address, &policy_cfg)?,
        address,
        policy_cfg,
        cameras: Some(CameraConfig {
            size_px: cfg.image_size,
            profile: RenderProfile::Fast,
        }),
        record_images: false,
        prompt: None,
        out: Some(rollouts_dir.to_path_buf()),
        record_opts: RecordOptions {
            hidden_f16: false,
            images: ImageMode::None,
            control_dt_secs: 1.0 / crate::sim::CONTROL_HZ,
            compression: crate::record::Compression::Zstd,
        },
        episode: EpisodeConfig {
            max_steps: MAX_STEPS,
            ..EpisodeConfig::default()
        },
        perturb: Some(PerturbContext {
            set: set.clone(),
            tasks: reg.clone(),
        }),
    };
    let bar = progress(batch.len(), args.quiet, "rollouts")?;
    let results = run_batch(library, &batch, &plan, args.jobs.workers(), |i, r| {
        ran.entry(todo[i].stage).or_default().add(r.label);
        bar.inc(1);
        bar.set_message(format!("{} {}", todo[i].stem(), r.label.as_str()));
    });
    bar.finish_and_clear();
    drop(server);
    if let Some(bad) = results.iter().find(|r| r.write_error.is_some()) {
        anyhow::bail!(
            "writing rollout files failed: {}",
            bad.write_error.clone().unwrap_or_default()
        );
    }
    Ok(ran)
}

/// `contrast_<id>.png` per contrast entry: the first agentview frame of the first contrast job's
/// task and init under every member, so one sees what the contrast set shows the policy.
fn write_sheets(
    cfg: &CampaignConfig,
    set: &crate::perturb::PerturbationSet,
    reg: &TaskRegistry,
    library: &AssetLibrary,
    out: &Path,
    jobs: &[Job],
) -> anyhow::Result<()> {
    let Some(first) = jobs.iter().find(|j| j.stage == Stage::Contrast) else {
        return Ok(());
    };
    for id in &cfg.contrast.perturbations {
        let path = out.join(format!("contrast_{id}.png"));
        if path.exists() {
            continue;
        }
        let sheet = super::render::variations_sheet(
            set,
            reg,
            library.root(),
            id,
            &reg.tasks[first.task],
            first.init,
            "agentview",
            160,
            RenderProfile::Quality,
            5,
        )
        .with_context(|| format!("contact sheet of contrast `{id}`"))?;
        sheet
            .save(&path)
            .with_context(|| format!("writing {}", path.display()))?;
        println!("contrast variations: {}", path.display());
    }
    Ok(())
}
