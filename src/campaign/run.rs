//! Running a planned campaign in a directory, one function per stage: rollouts, reading the
//! records back, active rejection, the dataset, and the C1–C4 experiment with the deployable
//! detector.
//!
//! `DIR` holds `campaign.toml` (the config used), `rollouts/<stem>.mcap` (one per planned job),
//! `rejection.jsonl`, `dataset/`, `report/` and `summary.json`. A rerun skips every job whose
//! finished record is already there and reruns aborted ones; a shard run (`RunPlan::shard`)
//! runs one share of the rollouts and stops, and a final run without a shard finishes the rest.
//!
//! How far it is goes to a [`Reporter`] (stage start, per-item progress, stage done, status
//! lines); the caller decides how to show it.

#![warn(missing_docs)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::json;

use super::lock::CampaignLock;
use super::output::{
    Counts, DETECTOR_ALPHA, JobIdentity, check_identity, check_monitor, conditions_table,
    detector_table, monitor_summary, stages_text, write_rejection,
};
use super::server::{PORT_PLACEHOLDER, PolicyServerProcess};
use super::{CampaignConfig, CampaignError, Candidate, Job, Shard, Stage, Verdict, reject};
use crate::dataset::from_record::{Conversion, convert};
use crate::dataset::{Dataset, Split};
use crate::dtw::Decision;
use crate::eval::experiment::{ExperimentPlan, Progress};
use crate::perturb::PerturbationSet;
use crate::policy::PolicyConfig;
use crate::record::{ImageMode, Label, RecordOptions, RolloutRecord};
use crate::render::RenderProfile;
use crate::rollout::batch::{BatchJob, BatchPlan, Driver, PerturbContext, run_batch};
use crate::rollout::cameras::CameraConfig;
use crate::rollout::monitor::MonitorPlan;
use crate::rollout::sheet::{SheetSpec, variations_sheet};
use crate::rollout::{EpisodeConfig, MAX_STEPS};
use crate::scene::AssetLibrary;
use crate::task::TaskRegistry;

/// The parts of a run, as a [`Reporter`] sees them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// One contact sheet of a contrast entry's variations (items: tiles).
    Sheet,
    /// The rollouts still to run (items: rollouts).
    Rollouts,
    /// Training and evaluating the experiment's probes (items: probes).
    Experiment,
}

/// Where a run tells how far it is. Every method but [`Reporter::message`] does nothing by
/// default.
pub trait Reporter {
    /// `phase` starts with `items` units of work.
    fn stage_start(&mut self, phase: Phase, items: usize) {
        let _ = (phase, items);
    }
    /// `done` of `total` units of `phase` are finished; `label` says what happened last
    /// (empty when nothing new).
    fn progress(&mut self, phase: Phase, done: usize, total: usize, label: &str) {
        let _ = (phase, done, total, label);
    }
    /// `phase` is over.
    fn stage_done(&mut self, phase: Phase) {
        let _ = phase;
    }
    /// A status line (or several, separated by newlines) for the user.
    fn message(&mut self, text: &str);
    /// A result for the reader (a table, the report); by default a [`Reporter::message`].
    fn table(&mut self, text: &str) {
        self.message(text);
    }
}

/// A reporter that shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Reporter for Silent {
    fn message(&mut self, _text: &str) {}
}

/// A campaign's config and plan, resolved against the suite and the perturbations.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// The config, as parsed (with any command-line override).
    pub cfg: CampaignConfig,
    /// The task suite.
    pub reg: TaskRegistry,
    /// The perturbations.
    pub set: PerturbationSet,
    /// The planned rollouts, in plan order.
    pub jobs: Vec<Job>,
    /// Where the suite was loaded from.
    pub suite_dir: PathBuf,
    /// Where the perturbations were loaded from.
    pub perturbations_dir: PathBuf,
}

impl Resolved {
    /// Loads the suite and the perturbations and plans `cfg`'s rollouts.
    pub fn new(
        cfg: CampaignConfig,
        suite_dir: PathBuf,
        perturbations_dir: PathBuf,
    ) -> Result<Resolved, CampaignError> {
        let reg = TaskRegistry::load(&suite_dir)?;
        let set = PerturbationSet::load_dir(&perturbations_dir)?;
        let expand = |id: &str| {
            Ok(set
                .expand(id)?
                .into_iter()
                .map(|p| p.id().to_string())
                .collect())
        };
        let jobs = cfg.plan(reg.len(), &expand)?;
        Ok(Resolved {
            cfg,
            reg,
            set,
            jobs,
            suite_dir,
            perturbations_dir,
        })
    }
}

/// A policy server started for the run (`sh -c COMMAND`, `{port}` replaced by a free port).
#[derive(Debug, Clone)]
pub struct PolicyServerSpec {
    /// The command, with a `{port}` placeholder.
    pub command: String,
    /// How long to wait for its port to answer.
    pub timeout: Duration,
}

/// Everything one run does, checked before the first rollout.
#[derive(Debug)]
pub struct RunPlan {
    /// The campaign and its planned rollouts.
    pub campaign: Resolved,
    /// Run only this share of the rollouts, then stop.
    pub shard: Option<Shard>,
    /// The policy settings (timeouts, preprocessing, …).
    pub policy_cfg: PolicyConfig,
    /// Watch every rollout with this detector.
    pub monitor: Option<MonitorPlan>,
    /// The trainer experiment; `None` stops after rejection and the dataset.
    pub experiment: Option<ExperimentPlan>,
    /// A policy server to start for the rollouts and stop after them.
    pub policy_server: Option<PolicyServerSpec>,
    /// Rollout worker threads.
    pub workers: usize,
    /// Keep both cameras' frames of every inference in the records (JPEG; `--record-images`).
    pub record_images: bool,
    /// Write the web page (`report/index.html`, [`super::page`]) at the end.
    pub page: bool,
}

/// Where a run happens.
#[derive(Debug, Clone, Copy)]
pub struct RunContext<'a> {
    /// The campaign directory (created; reused to resume).
    pub out: &'a Path,
    /// The scene assets.
    pub library: &'a AssetLibrary,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    /// The shard's rollouts are in; a run without a shard finishes the campaign.
    ShardDone(Shard),
    /// Everything is done.
    Done {
        /// What `summary.json` holds.
        summary: serde_json::Value,
    },
}

/// Checks the `{port}` placeholders: the policy address has one exactly when a policy server
/// command (which must have one too) is given.
pub fn check_policy_server(policy: &str, command: Option<&str>) -> Result<(), CampaignError> {
    let uses_port = policy.contains(PORT_PLACEHOLDER);
    match command {
        Some(cmd) if !(cmd.contains(PORT_PLACEHOLDER) && uses_port) => {
            Err(CampaignError::ServerPlaceholder {
                command: cmd.to_string(),
                policy: policy.to_string(),
            })
        }
        None if uses_port => Err(CampaignError::StrayPlaceholder {
            policy: policy.to_string(),
        }),
        _ => Ok(()),
    }
}

/// The driver of the campaign's policy, parsed before any episode runs (a policy server's
/// address is only known once it runs: then the address as given), refusing the scripted
/// expert, which records no hidden states.
pub fn policy_driver(
    cfg: &CampaignConfig,
    policy_cfg: &PolicyConfig,
    with_server: bool,
) -> Result<Driver, CampaignError> {
    if with_server {
        return Ok(Driver::Connect(cfg.policy.clone()));
    }
    let driver = Driver::parse(&cfg.policy, policy_cfg)?;
    if driver == Driver::Scripted {
        return Err(CampaignError::ScriptedPolicy);
    }
    Ok(driver)
}

/// The rollout directory of a campaign directory.
pub fn rollouts_dir(out: &Path) -> PathBuf {
    out.join("rollouts")
}

/// The record file of `job`.
pub fn record_path(rollouts_dir: &Path, job: &Job) -> PathBuf {
    rollouts_dir.join(format!("{}.mcap", job.stem()))
}

/// Makes `out/rollouts/`, takes the directory's lock (a shard's lock for a shard run) and pins
/// the config ([`pin_config`]). The lock is held until the returned value is dropped.
pub fn open_dir(
    out: &Path,
    cfg: &CampaignConfig,
    shard: Option<Shard>,
    reporter: &mut dyn Reporter,
) -> Result<CampaignLock, CampaignError> {
    let rollouts = rollouts_dir(out);
    std::fs::create_dir_all(&rollouts)
        .map_err(|source| CampaignError::io("creating", &rollouts, source))?;
    let lock = super::lock::acquire(out, shard.map(|s| (s.index, s.count)))?;
    if let Some(stale) = &lock.took_over {
        reporter.message(&format!(
            "campaign: took over the stale lock of {stale}, which no longer runs"
        ));
    }
    pin_config(out, cfg, reporter)?;
    Ok(lock)
}

/// Writes `campaign.toml`, or checks that the directory was made by a campaign with the same
/// rollouts. Fields that only steer rejection and training (budgets, τ, seeds, …) may change:
/// every run recomputes those from the records, so a corrected config can always finish a
/// directory. The file is replaced atomically, so a kill never leaves it half-written.
pub fn pin_config(
    dir: &Path,
    cfg: &CampaignConfig,
    reporter: &mut dyn Reporter,
) -> Result<(), CampaignError> {
    let path = dir.join("campaign.toml");
    let text = toml::to_string(cfg).map_err(CampaignError::TomlWrite)?;
    if path.exists() {
        let old = std::fs::read_to_string(&path)
            .map_err(|source| CampaignError::io("reading", &path, source))?;
        let old: CampaignConfig =
            toml::from_str(&old).map_err(|source| CampaignError::TomlRead {
                path: path.clone(),
                source,
            })?;
        let differ = old.rollout_fields_differing(cfg);
        if !differ.is_empty() {
            return Err(CampaignError::Changed {
                path,
                fields: differ.join(", "),
            });
        }
        if &old == cfg {
            return Ok(());
        }
        reporter.message(&format!(
            "campaign: {} updated (rejection or training settings changed; records are reused)",
            path.display()
        ));
    }
    let tmp = dir.join(".campaign.toml.tmp");
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(|source| CampaignError::io("writing", &path, source))
}

/// Runs the campaign of `plan` in `ctx.out`: opens the directory ([`open_dir`]), runs the
/// rollouts still missing, and, unless this is a shard run, reads every record back, rejects,
/// writes the dataset, trains and evaluates, and writes `summary.json`.
pub fn run(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    reporter: &mut dyn Reporter,
) -> Result<RunOutcome, CampaignError> {
    let cfg = &plan.campaign.cfg;
    let _lock = open_dir(ctx.out, cfg, plan.shard, reporter)?;
    let mut secs = serde_json::Map::new();
    timed(&mut secs, "rollouts", || rollout_stage(plan, ctx, reporter))?;
    let mut all_jobs = plan.campaign.jobs.clone();
    let mut search_summary = None;
    let mut search = None;
    if !cfg.contrast.strategy.is_fixed() {
        match timed(&mut secs, "search", || {
            super::adaptive::run_search(plan, ctx, reporter)
        })? {
            super::adaptive::SearchOutcome::Done(done) => {
                all_jobs.extend(done.jobs.iter().cloned());
                search = Some(done);
            }
            super::adaptive::SearchOutcome::Waiting { round } => {
                let Some(s) = plan.shard else {
                    return Err(CampaignError::Field {
                        field: "contrast.rounds",
                        message: format!("round {round} is incomplete after the run"),
                    });
                };
                reporter.message(&format!(
                    "search: round {round} waits for the other shards' rollouts"
                ));
                return Ok(RunOutcome::ShardDone(s));
            }
        }
    }
    if let Some(s) = plan.shard {
        return Ok(RunOutcome::ShardDone(s));
    }
    let jobs = &all_jobs;
    let records = timed(&mut secs, "records", || {
        read_records(jobs, &rollouts_dir(ctx.out))
    })?;
    let (by_stage, by_condition) = tally(jobs, &records);
    let verdicts = timed(&mut secs, "rejection", || {
        rejection_stage(cfg, jobs, &records, ctx.out)
    })?;
    let ds = timed(&mut secs, "dataset", || {
        dataset_stage(cfg, jobs, &records, &verdicts, ctx.out, reporter)
    })?;

    if let Some(done) = &search {
        let value = super::adaptive::finish(plan, ctx, done, &verdicts, reporter)?;
        secs.insert("search_outputs".into(), json!(value.get("outputs_secs")));
        search_summary = Some(value);
    }
    let accepted = verdicts.iter().filter(|v| v.split.is_some()).count();
    let mut summary = json!({
        "search": search_summary,
        "jobs": jobs.len(),
        "policy": cfg.policy,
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
    reporter.table(&stages_text(&by_stage));
    if let Some(m) = &plan.monitor {
        let (text, value) = monitor_summary(jobs, &records, m);
        reporter.table(&text);
        summary["monitor"] = value;
    }
    write_file(
        &ctx.out.join("conditions.md"),
        &conditions_table(&by_condition),
    )?;
    if let Some(exp) = &plan.experiment {
        timed(&mut secs, "experiment", || {
            experiment_stage(&ds, exp, ctx.out, &mut summary, reporter)
        })?;
    }
    summary["stage_secs"] = secs.into();
    write_file(
        &ctx.out.join("summary.json"),
        &serde_json::to_string_pretty(&summary)?,
    )?;
    super::page::after_campaign(plan, ctx, reporter);
    Ok(RunOutcome::Done { summary })
}

/// Runs one stage of [`run`], logging its start and end (INFO) with its wall time, which it
/// adds to `times` (seconds, by stage).
fn timed<T>(
    times: &mut serde_json::Map<String, serde_json::Value>,
    stage: &str,
    f: impl FnOnce() -> Result<T, CampaignError>,
) -> Result<T, CampaignError> {
    tracing::info!(stage, "stage {stage} started");
    let started = std::time::Instant::now();
    let out = f();
    let secs = started.elapsed().as_secs_f64();
    times.insert(stage.to_string(), json!(secs));
    match &out {
        Ok(_) => tracing::info!(stage, secs, "stage {stage} finished in {secs:.1} s"),
        Err(e) => tracing::debug!(stage, secs, error = %e, "stage {stage} failed"),
    }
    out
}

fn write_file(path: &Path, text: &str) -> Result<(), CampaignError> {
    std::fs::write(path, text).map_err(|source| CampaignError::io("writing", path, source))
}

/// The end-effector path of a record, minus its first point (DTW compares shapes).
pub(super) fn relative_path(rec: &RolloutRecord) -> Vec<[f64; 3]> {
    let path: Vec<[f64; 3]> = rec.steps.iter().map(|s| s.ee_pos_m).collect();
    crate::dtw::relative_trajectory(&path)
}

/// Stage 1: runs every owned job without a finished, non-aborted record (a finished record
/// made under another monitor setting stops the run). Shard 0 (or a whole run) first draws
/// the contrast sheets.
fn rollout_stage(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    reporter: &mut dyn Reporter,
) -> Result<(), CampaignError> {
    let Resolved { cfg, jobs, set, .. } = &plan.campaign;
    let shard = plan.shard;
    if shard.is_none_or(|s| s.index == 0) {
        write_sheets(&plan.campaign, ctx, reporter)?;
    }
    let mut todo: Vec<&Job> = Vec::new();
    for (k, job) in jobs.iter().enumerate() {
        if shard.is_none_or(|s| s.owns(k)) && needs_run(plan, ctx, job, set)? {
            todo.push(job);
        }
    }
    reporter.message(&format!(
        "campaign: {} jobs planned ({} to run now{}), policy {}",
        jobs.len(),
        todo.len(),
        shard.map_or(String::new(), |s| format!(
            ", shard {}/{}",
            s.index, s.count
        )),
        cfg.policy
    ));
    let ran = run_rollouts(plan, ctx, &todo, set, reporter)?;
    for (stage, c) in &ran {
        reporter.message(&format!(
            "ran {:<9} {} success, {} failure, {} aborted, {} stopped",
            stage.as_str(),
            c.success,
            c.failure,
            c.aborted,
            c.stopped
        ));
    }
    Ok(())
}

/// Whether `job` has no finished, non-aborted record yet. A finished record made under another
/// monitor setting, or that is not this job's (task, perturbation content, policy, arm), stops
/// the run.
pub(super) fn needs_run(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    job: &Job,
    set: &PerturbationSet,
) -> Result<bool, CampaignError> {
    let Resolved { cfg, reg, .. } = &plan.campaign;
    let path = record_path(&rollouts_dir(ctx.out), job);
    match crate::record::read_rollout(&path) {
        Ok(rec) if rec.meta.label != Label::Aborted => {
            check_monitor(&path, &rec, plan.monitor.as_ref())?;
            let hash = job.perturbation.as_deref().map(|id| set.content_hash(id));
            let hash = hash.transpose()?;
            let robot = ctx.library.robot().map(crate::robot::Robot::label);
            let identity = JobIdentity {
                robot: robot.as_deref(),
                job,
                task: &reg.tasks[job.task].name,
                perturbation_hash: hash.as_deref(),
                policy: plan.policy_server.is_none().then_some(cfg.policy.as_str()),
            };
            check_identity(&path, &rec, &identity)?;
            Ok(false)
        }
        _ => Ok(true),
    }
}

/// The batch settings of a campaign's rollouts against the policy at `address`, written to
/// `rollouts_dir` (also what [`super::replay`] replays with).
pub fn batch_plan(
    plan: &RunPlan,
    address: String,
    rollouts_dir: &Path,
) -> Result<BatchPlan, CampaignError> {
    batch_plan_with(plan, address, rollouts_dir, &plan.campaign.set)
}

/// [`batch_plan`] with the perturbations of `set` (the campaign's plus a search's points).
pub fn batch_plan_with(
    plan: &RunPlan,
    address: String,
    rollouts_dir: &Path,
    set: &PerturbationSet,
) -> Result<BatchPlan, CampaignError> {
    let Resolved { cfg, reg, .. } = &plan.campaign;
    Ok(BatchPlan {
        monitor: plan.monitor.clone(),
        driver: Driver::parse(&address, &plan.policy_cfg)?,
        address,
        policy_cfg: plan.policy_cfg.clone(),
        cameras: Some(CameraConfig {
            size_px: cfg.image_size,
            profile: RenderProfile::Fast,
        }),
        record_images: plan.record_images,
        prompt: None,
        out: Some(rollouts_dir.to_path_buf()),
        record_opts: RecordOptions {
            hidden_f16: false,
            images: if plan.record_images {
                ImageMode::Jpeg
            } else {
                ImageMode::None
            },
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
    })
}

/// Runs the rollouts of `todo` (starting the policy server first when there is one) and
/// counts their labels per stage.
pub(super) fn run_rollouts(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    todo: &[&Job],
    set: &PerturbationSet,
    reporter: &mut dyn Reporter,
) -> Result<BTreeMap<Stage, Counts>, CampaignError> {
    let Resolved { cfg, reg, .. } = &plan.campaign;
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
    let server = match &plan.policy_server {
        Some(spec) => {
            let server = PolicyServerProcess::start(&spec.command, &cfg.policy, spec.timeout)?;
            reporter.message(&format!(
                "policy server: pid {} answered on {} after {:.1} s",
                server.pid(),
                server.address,
                server.startup_secs
            ));
            Some(server)
        }
        None => None,
    };
    let address = server
        .as_ref()
        .map_or_else(|| cfg.policy.clone(), |s| s.address.clone());
    let batch_plan = batch_plan_with(plan, address, &rollouts_dir(ctx.out), set)?;
    reporter.stage_start(Phase::Rollouts, batch.len());
    let mut done = 0;
    let results = run_batch(ctx.library, &batch, &batch_plan, plan.workers, |i, r| {
        ran.entry(todo[i].stage).or_default().add(r.label);
        done += 1;
        let label = format!("{} {}", todo[i].stem(), r.label.as_str());
        reporter.progress(Phase::Rollouts, done, batch.len(), &label);
    });
    reporter.stage_done(Phase::Rollouts);
    drop(server);
    if let Some(bad) = results.iter().find(|r| r.write_error.is_some()) {
        return Err(CampaignError::WriteRollouts(
            bad.write_error.clone().unwrap_or_default(),
        ));
    }
    Ok(ran)
}

/// Stage 2: every planned job's record, in plan order; the plan must be complete.
pub(super) fn read_records(
    jobs: &[Job],
    rollouts_dir: &Path,
) -> Result<Vec<RolloutRecord>, CampaignError> {
    let mut records = Vec::with_capacity(jobs.len());
    for job in jobs {
        let path = record_path(rollouts_dir, job);
        let rec = crate::record::read_rollout(&path).map_err(|source| CampaignError::Record {
            path: path.clone(),
            stem: job.stem(),
            source: Box::new(source),
        })?;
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

/// Stage 3: active rejection over the contrast candidates, in plan order (aborted and
/// stopped ones are out); writes `rejection.jsonl`.
fn rejection_stage(
    cfg: &CampaignConfig,
    jobs: &[Job],
    records: &[RolloutRecord],
    out: &Path,
) -> Result<Vec<Verdict>, CampaignError> {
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

/// The dataset rows of a campaign's records, and what could not become one.
pub(super) struct Rows<'a> {
    /// One row per labelled rollout with hidden states.
    pub ds: Dataset,
    /// The rollouts aborted by the policy.
    pub aborted: Vec<&'a RolloutRecord>,
    /// Labelled rollouts without hidden states.
    pub no_hidden: usize,
    /// Rollouts stopped by the monitor.
    pub stopped: usize,
}

/// The rows of the source rollouts, the accepted contrast rollouts (split by `verdicts`) and,
/// with `with_eval`, the evaluation rollouts.
pub(super) fn rows<'a>(
    jobs: &[Job],
    records: &'a [RolloutRecord],
    verdicts: &[Verdict],
    with_eval: bool,
) -> Result<Rows<'a>, CampaignError> {
    let split_of: BTreeMap<&Job, &'static str> = verdicts
        .iter()
        .filter_map(|v| v.split.map(|s| (&v.job, s)))
        .collect();
    let mut out = Rows {
        ds: Dataset::new(),
        aborted: Vec::new(),
        no_hidden: 0,
        stopped: 0,
    };
    for (job, rec) in jobs.iter().zip(records) {
        let split = match job.stage {
            Stage::SrcTrain => Split::SrcTrain,
            Stage::SrcCal => Split::SrcCal,
            Stage::Eval if with_eval => Split::Eval,
            Stage::Eval => continue,
            Stage::Contrast => match split_of.get(job) {
                Some(&"cs_cal") => Split::CsCal,
                Some(_) => Split::CsTrain,
                None => continue,
            },
        };
        let converted =
            convert(rec, Some(split), None).map_err(|source| CampaignError::Convert {
                stem: job.stem(),
                source: Box::new(source),
            })?;
        match converted {
            Conversion::Row(row) => out.ds.push(*row).map_err(|source| CampaignError::AddRow {
                stem: job.stem(),
                source: Box::new(source),
            })?,
            Conversion::Aborted => out.aborted.push(rec),
            Conversion::Stopped => out.stopped += 1,
            Conversion::NoHidden => out.no_hidden += 1,
        }
    }
    Ok(out)
}

/// Stage 4: the dataset, one row per labelled rollout with hidden states; written to
/// `dataset/`.
fn dataset_stage(
    cfg: &CampaignConfig,
    jobs: &[Job],
    records: &[RolloutRecord],
    verdicts: &[Verdict],
    out: &Path,
    reporter: &mut dyn Reporter,
) -> Result<Dataset, CampaignError> {
    let Rows {
        ds,
        aborted,
        no_hidden,
        stopped,
    } = rows(jobs, records, verdicts, true)?;
    let count = |f: fn(&Verdict) -> bool| verdicts.iter().filter(|v| f(v)).count();
    reporter.message(&format!(
        "contrast: {} candidates, {} accepted ({} too close, {} over budget)",
        verdicts.len(),
        count(|v| v.split.is_some()),
        count(|v| matches!(v.decision, Decision::TooClose { .. })),
        count(|v| v.decision == Decision::PoolFull),
    ));
    if ds.is_empty() {
        if let Some(first) = aborted.first()
            && no_hidden == 0
            && stopped == 0
        {
            return Err(CampaignError::AllAborted {
                aborted: aborted.len(),
                policy: cfg.policy.clone(),
                first_id: first.meta.id.clone(),
                first_reason: first.meta.termination.clone(),
            });
        }
        return Err(CampaignError::NoDataset {
            aborted: aborted.len(),
            no_hidden,
            stopped,
            policy: cfg.policy.clone(),
        });
    }
    let ds_dir = out.join("dataset");
    ds.write(&ds_dir)
        .map_err(|source| CampaignError::WriteDataset {
            dir: ds_dir.clone(),
            source: Box::new(source),
        })?;
    reporter.message(&format!(
        "dataset: {} rollouts in {}",
        ds.len(),
        ds_dir.display()
    ));
    Ok(ds)
}

/// Stage 5: trains, calibrates and evaluates the experiment's configurations, writes
/// `report/`, and saves the deployable detector with its per-shift alarm table.
fn experiment_stage(
    ds: &Dataset,
    exp_plan: &ExperimentPlan,
    out: &Path,
    summary: &mut serde_json::Value,
    reporter: &mut dyn Reporter,
) -> Result<(), CampaignError> {
    let (mut done, mut total) = (0, 0);
    let res = crate::eval::experiment::run(ds, exp_plan, |p| match p {
        Progress::Start { probes } => {
            total = probes;
            reporter.stage_start(Phase::Experiment, probes);
        }
        Progress::Epoch { probe, epoch } => reporter.progress(
            Phase::Experiment,
            done,
            total,
            &format!("probe {probe} epoch {epoch}"),
        ),
        Progress::ProbeDone { .. } => {
            done += 1;
            reporter.progress(Phase::Experiment, done, total, "");
        }
    })?;
    reporter.stage_done(Phase::Experiment);
    let report_dir = out.join("report");
    crate::report::write_report(&res, &report_dir, false).map_err(|source| {
        CampaignError::Report {
            dir: report_dir.clone(),
            source: Box::new(source),
        }
    })?;
    let md_path = report_dir.join("summary.md");
    let md = std::fs::read_to_string(&md_path)
        .map_err(|source| CampaignError::io("reading", &md_path, source))?;
    reporter.table(&md);
    summary["report"] = json!(report_dir.display().to_string());
    summary["train_secs"] = json!(res.timings.train_secs);
    deploy_detector(ds, exp_plan, out, summary, reporter)
}

/// The deployable detector: C4 (or the last configuration) at α = 0.2, seed 0, saved to
/// `detector/`, and how it and the first configuration (C1, SAFE) alarm under each evaluation
/// shift (`detector_eval.md`).
fn deploy_detector(
    ds: &Dataset,
    exp_plan: &ExperimentPlan,
    out: &Path,
    summary: &mut serde_json::Value,
    reporter: &mut dyn Reporter,
) -> Result<(), CampaignError> {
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
    let family = |r: &crate::dataset::RolloutData| {
        r.condition
            .split('/')
            .next()
            .unwrap_or("source")
            .to_string()
    };
    let mut by_config = Vec::new();
    let mut horizon = String::new();
    for name in &compared {
        let det = match crate::detector::fit(ds, exp_plan, name, 0, DETECTOR_ALPHA, |_| {}) {
            Err(e @ crate::detector::DetectorError::OneClass { .. }) => {
                reporter.message(&format!("detector: {name} not fitted: {e}"));
                continue;
            }
            other => other?,
        };
        let counts = det.evaluate(eval_rows.iter().copied(), family)?;
        horizon = det.horizon().describe();
        if *name == deploy {
            let det_dir = out.join("detector");
            det.save(&det_dir)?;
            reporter.message(&format!(
                "detector: {deploy} at α = {DETECTOR_ALPHA} saved to {} (`safecast detector score --detector {} ROLLOUTS`)",
                det_dir.display(),
                det_dir.display()
            ));
            summary["detector"] = json!(det_dir.display().to_string());
        }
        by_config.push((name.to_string(), counts));
    }
    match crate::detector::ClockDetector::fit(ds, exp_plan, 0, DETECTOR_ALPHA) {
        Ok(clock) => by_config.push((
            crate::eval::experiment::CLOCK.to_string(),
            clock.evaluate(eval_rows.iter().copied(), family)?,
        )),
        Err(e @ crate::detector::DetectorError::NoData { .. }) => {
            reporter.message(&format!("detector: the clock baseline not fitted: {e}"));
        }
        Err(e) => return Err(e.into()),
    }
    let table = detector_table(&by_config, &horizon);
    write_file(&out.join("detector_eval.md"), &table)?;
    reporter.table(&table);
    Ok(())
}

/// `contrast_<id>.png` per contrast entry: the first agentview frame of the first contrast
/// job's task and init under every member, so one sees what the contrast set shows the policy.
fn write_sheets(
    campaign: &Resolved,
    ctx: &RunContext<'_>,
    reporter: &mut dyn Reporter,
) -> Result<(), CampaignError> {
    let Resolved { cfg, reg, set, .. } = campaign;
    let Some(first) = campaign.jobs.iter().find(|j| j.stage == Stage::Contrast) else {
        return Ok(());
    };
    for id in &cfg.contrast.perturbations {
        let path = ctx.out.join(format!("contrast_{id}.png"));
        if path.exists() {
            continue;
        }
        let spec = SheetSpec {
            pool: id,
            task: &reg.tasks[first.task],
            init: first.init,
            camera: "agentview",
            size: 160,
            profile: RenderProfile::Exact,
            columns: 5,
        };
        let mut started = false;
        let sheet = variations_sheet(set, reg, ctx.library, &spec, |done, total| {
            if !started {
                reporter.stage_start(Phase::Sheet, total);
                started = true;
            }
            reporter.progress(Phase::Sheet, done, total, id);
        })
        .map_err(|source| CampaignError::Sheet {
            id: id.clone(),
            source: Box::new(source),
        })?;
        reporter.stage_done(Phase::Sheet);
        sheet.save(&path)?;
        reporter.message(&format!("contrast variations: {}", path.display()));
    }
    Ok(())
}

#[cfg(test)]
mod tests;
