//! Campaigns: which rollouts to run for source, contrast and evaluation sets, how to split
//! them, shard them over machines, resume them, and reject near-duplicates by DTW.
//!
//! Two stages, as everywhere: [`CampaignConfig`] only parses (`deny_unknown_fields`), and
//! [`CampaignConfig::plan`] resolves it against the suite and the perturbation set into an
//! ordered list of [`Job`]s. Planning and rejection are pure; [`run::run`] runs a planned campaign
//! stage by stage, telling a [`Reporter`] how far it is.

#![warn(missing_docs)]

pub mod adaptive;
pub mod compare;
pub mod gallery;
pub mod output;
pub mod page;
pub mod replay;
pub mod run;
pub mod scaling;
pub mod server;
pub mod slurm;
pub mod status;

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub mod lock;

use crate::dtw::{ActiveRejection, Decision, OutcomePool, Point, RejectionParams};
use crate::rollout::select::parse_indices;
use crate::scene::INITS_PER_TASK;

pub use run::{
    Phase, PolicyServerSpec, Reporter, Resolved, RunContext, RunOutcome, RunPlan, Silent, run,
};

/// Errors of campaign planning.
#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    /// The `[robot]` arm does not load.
    #[error("campaign `[robot]`: {0}")]
    Robot(#[from] crate::robot::RobotError),
    /// The `[robot]` arm does not compose (e.g. its home search failed).
    #[error("campaign `[robot]`: {0}")]
    RobotScene(#[from] crate::scene::SceneError),
    /// A campaign field is invalid.
    #[error("campaign field `{field}`: {message}")]
    Field {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A `--shard` value is not `i/n` with 0 ≤ i < n; holds it.
    #[error("shard `{0}` is not of the form i/n with 0 <= i < n")]
    Shard(String),
    /// A perturbation does not load or resolve.
    #[error(transparent)]
    Perturb(#[from] crate::perturb::PerturbError),
    /// Contrast selection by DTW distance failed.
    #[error(transparent)]
    Dtw(#[from] crate::dtw::DtwError),
    /// The suite does not load or a task is unknown.
    #[error(transparent)]
    Task(#[from] crate::task::TaskError),
    /// The output directory lock cannot be taken.
    #[error(transparent)]
    Lock(#[from] lock::LockError),
    /// The policy server command failed.
    #[error(transparent)]
    Server(#[from] server::ServerError),
    /// The policy address or config is invalid.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// The experiment failed.
    #[error(transparent)]
    Experiment(#[from] crate::eval::experiment::ExperimentError),
    /// Fitting or saving the detector failed.
    #[error(transparent)]
    Detector(#[from] crate::detector::DetectorError),
    /// Writing or reading campaign JSON failed.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A file operation failed.
    #[error("{what} {}", path.display())]
    Io {
        /// What was being done, e.g. `creating`.
        what: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// Serialising the campaign TOML failed.
    #[error("serialising the campaign")]
    TomlWrite(#[source] toml::ser::Error),
    /// A campaign TOML does not parse.
    #[error("parsing {}", path.display())]
    TomlRead {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        source: toml::de::Error,
    },
    /// Resuming into a directory written by a different campaign.
    #[error(
        "{} was written by a different campaign (it differs in {fields}); resume with the same \
         rollouts or use a new --out",
        path.display()
    )]
    Changed {
        /// The campaign file in the output directory.
        path: PathBuf,
        /// The fields that differ, comma-separated.
        fields: String,
    },
    /// Resuming with a different runtime monitor than the existing rollouts were recorded under.
    #[error(
        "{} was recorded {recorded}, this run asks for {asked}; resume with the same --monitor \
         and --stop-on-alarm, or use a new --out",
        path.display()
    )]
    MonitorMismatch {
        /// The record that differs.
        path: PathBuf,
        /// The monitor it was recorded under.
        recorded: String,
        /// The monitor this run asks for.
        asked: String,
    },
    /// A record under a job's file name is not that job's (copied in from another campaign or
    /// task suite).
    #[error(
        "{} is not this job's record: its `{field}` is `{found}`, the job's is `{expected}`; \
         move it away (the job then runs again) or use a new --out",
        path.display()
    )]
    ForeignRecord {
        /// The record.
        path: PathBuf,
        /// The metadata field that differs.
        field: &'static str,
        /// The job's value.
        expected: String,
        /// The record's value.
        found: String,
    },
    /// A record was made under a perturbation file that has since been edited.
    #[error(
        "{} was recorded under perturbation `{id}` with content hash {recorded}, and the file \
         now hashes to {now}: it was edited since; remove the records of `{id}` to rerun them \
         under the new content, or use a new --out",
        path.display()
    )]
    StalePerturbation {
        /// The record.
        path: PathBuf,
        /// The perturbation id.
        id: String,
        /// The hash the record stores.
        recorded: String,
        /// The hash of the file now.
        now: String,
    },
    /// A job's rollout file does not read.
    #[error("reading {} (job {stem})", path.display())]
    Record {
        /// The rollout file.
        path: PathBuf,
        /// The job's file stem.
        stem: String,
        /// The reader's error.
        source: Box<crate::record::RecordError>,
    },
    /// A rollout cannot become a dataset row.
    #[error("converting {stem}")]
    Convert {
        /// The job's file stem.
        stem: String,
        /// The conversion error.
        source: Box<crate::dataset::from_record::ConvertError>,
    },
    /// A row is rejected by the dataset.
    #[error("adding {stem}")]
    AddRow {
        /// The job's file stem.
        stem: String,
        /// The dataset's error.
        source: Box<crate::dataset::DatasetError>,
    },
    /// Writing the dataset failed.
    #[error("writing {}", dir.display())]
    WriteDataset {
        /// The dataset directory.
        dir: PathBuf,
        /// The dataset's error.
        source: Box<crate::dataset::DatasetError>,
    },
    /// Writing the report failed.
    #[error("writing report to {}", dir.display())]
    Report {
        /// The report directory.
        dir: PathBuf,
        /// The report's error.
        source: Box<crate::report::ReportError>,
    },
    /// A contact sheet of a contrast set cannot be built.
    #[error("contact sheet of contrast `{id}`")]
    Sheet {
        /// The perturbation's id.
        id: String,
        /// The frame error.
        source: Box<crate::rollout::sheet::FrameError>,
    },
    /// Saving a contact sheet failed.
    #[error(transparent)]
    SaveSheet(#[from] crate::render::sheet::SheetError),
    /// Writing rollout files failed; holds the message.
    #[error("writing rollout files failed: {0}")]
    WriteRollouts(String),
    /// Every rollout was aborted by a policy fault: the dataset is empty because the policy
    /// server refused or failed every episode.
    #[error(
        "all {aborted} rollouts were aborted by the policy (`{policy}`), so the dataset is \
         empty; the first one ({first_id}) ended with: {first_reason}"
    )]
    AllAborted {
        /// Aborted rollouts.
        aborted: usize,
        /// The policy address.
        policy: String,
        /// The first aborted rollout's id.
        first_id: String,
        /// Its termination (the policy error).
        first_reason: String,
    },
    /// No rollout can enter the dataset.
    #[error(
        "no labelled rollout with hidden states for the dataset ({no_hidden} without them, \
         {stopped} stopped by the monitor, {aborted} aborted by the policy): policy `{policy}` \
         must send hidden states (`reference` or a server that sends them), and a monitor must \
         not stop every episode"
    )]
    NoDataset {
        /// Rollouts aborted by a policy fault.
        aborted: usize,
        /// Labelled rollouts without hidden states.
        no_hidden: usize,
        /// Rollouts stopped by the monitor.
        stopped: usize,
        /// The policy address.
        policy: String,
    },
    /// The `scripted` expert was asked to run a campaign; it has no hidden states.
    #[error(
        "policy `scripted` (the privileged expert) records no hidden states, which a \
         campaign's dataset needs; use `learned`, `reference` or a server that sends them"
    )]
    ScriptedPolicy,
    /// `--policy-server-cmd` is given but the command or the address lacks `{port}`.
    #[error(
        "with --policy-server-cmd both the command (`{command}`) and the policy address \
         (`{policy}`) need a `{{port}}` placeholder, e.g. `ws://127.0.0.1:{{port}}`"
    )]
    ServerPlaceholder {
        /// The server command.
        command: String,
        /// The policy address.
        policy: String,
    },
    /// The address has a `{port}` placeholder but no `--policy-server-cmd` is given.
    #[error(
        "policy address `{policy}` has a `{{port}}` placeholder, which only --policy-server-cmd \
         fills in"
    )]
    StrayPlaceholder {
        /// The policy address.
        policy: String,
    },
}

impl CampaignError {
    /// An I/O error while `what`-ing (`creating`, `writing`, …) `path`.
    pub fn io(what: &'static str, path: &std::path::Path, source: std::io::Error) -> Self {
        CampaignError::Io {
            what,
            path: path.to_path_buf(),
            source,
        }
    }
}

/// The source (unperturbed) rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceConfig {
    /// Inits for probe training (`src_train`).
    pub train_inits: String,
    /// Inits for calibration (`src_cal`).
    pub cal_inits: String,
}

/// The contrast-set rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContrastConfig {
    /// How the contrast set is chosen: the listed perturbations (`fixed`, the default) or a
    /// search of `box` (`adaptive`, `random`; `docs/adaptive.md`).
    #[serde(default, skip_serializing_if = "adaptive::Strategy::is_fixed")]
    pub strategy: adaptive::Strategy,
    /// Perturbation ids or pools whose members are run (`fixed` only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub perturbations: Vec<String>,
    /// Inits each member is run on.
    pub inits: String,
    /// Accepted successes per task (K_succ).
    pub budget_success: usize,
    /// Accepted failures per task (K_fail).
    pub budget_failure: usize,
    /// DTW rejection threshold τ on the normalised distance.
    pub tau: f64,
    /// FastDTW radius.
    pub radius: usize,
    /// Every k-th accepted rollout of a pool goes to `cs_cal`, the rest to `cs_train`.
    pub cal_every: usize,
    /// Search rounds (`adaptive`, `random`; default [`adaptive::DEFAULT_ROUNDS`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rounds: Option<adaptive::AtLeastOne>,
    /// Points proposed and rolled out per round (default [`adaptive::DEFAULT_PER_ROUND`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_round: Option<adaptive::AtLeastOne>,
    /// Seed of the search's draws (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The parametric box searched (default: every family at its documented range).
    #[serde(rename = "box", default, skip_serializing_if = "Option::is_none")]
    pub search_box: Option<crate::perturb::space::BoxConfig>,
}

/// The evaluation rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Perturbation ids or pools (e.g. `eval_suite`); `source` runs the unperturbed scene.
    pub perturbations: Vec<String>,
    /// Inits each evaluation perturbation is run on.
    pub inits: String,
}

/// A whole campaign, as parsed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignConfig {
    /// Policy address (`learned`, `learned:DIR`, `reference`, `ws://…`, …).
    pub policy: String,
    /// Tasks: `all`, indices or ranges.
    pub tasks: String,
    /// Source rollouts.
    pub source: SourceConfig,
    /// Contrast-set rollouts.
    pub contrast: ContrastConfig,
    /// Evaluation rollouts.
    pub eval: EvalConfig,
    /// Seeds of the trainer experiment.
    pub seeds: usize,
    /// Side in pixels of both camera frames.
    #[serde(default = "default_image_size")]
    pub image_size: u32,
    /// The arm, when it is not the bundled MJCF Panda (`[robot]`, docs/robots.md); its paths
    /// are relative to the campaign file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::robot::RobotConfig>,
}

impl CampaignConfig {
    /// The asset library the campaign's scenes are composed from: the bundled one, with the
    /// `[robot]` arm when there is one.
    pub fn library(&self) -> Result<crate::scene::AssetLibrary, CampaignError> {
        let library = crate::scene::AssetLibrary::bundled();
        match &self.robot {
            None => Ok(library),
            Some(cfg) => {
                let robot = crate::robot::from_config(cfg, &cfg.urdf)?;
                Ok(library.with_robot(robot)?)
            }
        }
    }
}

fn default_image_size() -> u32 {
    128
}

impl Default for CampaignConfig {
    /// A small campaign that runs end to end on a 2-core CPU machine in minutes.
    fn default() -> Self {
        Self {
            policy: "learned".to_string(),
            tasks: "all".to_string(),
            source: SourceConfig {
                train_inits: "0..9".to_string(),
                cal_inits: "10..14".to_string(),
            },
            contrast: ContrastConfig {
                perturbations: vec!["combined_vision_language".to_string()],
                inits: "15..17".to_string(),
                budget_success: 6,
                budget_failure: 6,
                tau: 0.02,
                radius: 1,
                cal_every: 3,
                strategy: adaptive::Strategy::Fixed,
                rounds: None,
                per_round: None,
                seed: None,
                search_box: None,
            },
            eval: EvalConfig {
                perturbations: vec!["source".to_string(), "eval_suite".to_string()],
                inits: "40".to_string(),
            },
            seeds: 10,
            image_size: default_image_size(),
            robot: None,
        }
    }
}

/// Which set a rollout belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Source rollouts for probe training.
    SrcTrain,
    /// Source rollouts for calibration.
    SrcCal,
    /// A contrast candidate; its split (cs_train / cs_cal) is decided after rejection.
    Contrast,
    /// Evaluation rollouts.
    Eval,
}

impl Stage {
    /// The name written into each record's `split` (`contrast` until rejection decides).
    pub fn as_str(self) -> &'static str {
        match self {
            Stage::SrcTrain => "src_train",
            Stage::SrcCal => "src_cal",
            Stage::Contrast => "contrast",
            Stage::Eval => "eval",
        }
    }
}

/// One rollout to run.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Job {
    /// Which set the rollout belongs to.
    pub stage: Stage,
    /// Task index.
    pub task: usize,
    /// The init (placement seed index).
    pub init: usize,
    /// Perturbation id, `None` for the source scene.
    pub perturbation: Option<String>,
}

impl Job {
    /// A stable file stem for the job's record.
    pub fn stem(&self) -> String {
        let p = self.perturbation.as_deref().unwrap_or("source");
        let stage = self.stage.as_str();
        format!(
            "{stage}__t{:02}__i{:02}__{}",
            self.task,
            self.init,
            p.replace('/', "-")
        )
    }

    /// Condition label for the trainer (`source` or the perturbation id).
    pub fn condition(&self) -> String {
        self.perturbation
            .clone()
            .unwrap_or_else(|| "source".to_string())
    }
}

/// A shard `i/n` of a job list (round robin, so shards get similar work).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard's index, from 0.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// Parses `i/n` with 0 ≤ i < n.
    pub fn parse(text: &str) -> Result<Shard, CampaignError> {
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| CampaignError::Shard(text.to_string()))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| CampaignError::Shard(text.to_string()))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| CampaignError::Shard(text.to_string()))?;
        if count == 0 || index >= count {
            return Err(CampaignError::Shard(text.to_string()));
        }
        Ok(Shard { index, count })
    }

    /// Whether job number `k` of the plan belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

/// Largest `contrast.tau` (m): end-effector paths are a metre or so long.
pub const MAX_TAU: f64 = 10.0;
/// Most trainer seeds.
pub const MAX_SEEDS: usize = 1000;

fn indices(field: &'static str, text: &str, count: usize) -> Result<Vec<usize>, CampaignError> {
    parse_indices(text, count).map_err(|message| CampaignError::Field { field, message })
}

impl CampaignConfig {
    /// Resolves the config into jobs. `expand` maps an id or pool to perturbation ids.
    pub fn plan(
        &self,
        task_count: usize,
        expand: &dyn Fn(&str) -> Result<Vec<String>, CampaignError>,
    ) -> Result<Vec<Job>, CampaignError> {
        let tasks = indices("tasks", &self.tasks, task_count)?;
        let train = indices(
            "source.train_inits",
            &self.source.train_inits,
            INITS_PER_TASK,
        )?;
        let cal = indices("source.cal_inits", &self.source.cal_inits, INITS_PER_TASK)?;
        if let Some(i) = train.iter().find(|i| cal.contains(i)) {
            return Err(CampaignError::Field {
                field: "source.cal_inits",
                message: format!("init {i} is also a training init"),
            });
        }
        let cs_inits = indices("contrast.inits", &self.contrast.inits, INITS_PER_TASK)?;
        let eval_inits = indices("eval.inits", &self.eval.inits, INITS_PER_TASK)?;
        for (field, inits) in [("contrast.inits", &cs_inits), ("eval.inits", &eval_inits)] {
            if let Some(i) = inits.iter().find(|i| train.contains(i) || cal.contains(i)) {
                return Err(CampaignError::Field {
                    field,
                    message: format!("init {i} is also a source init; held-out inits must differ"),
                });
            }
        }
        self.check_numbers()?;
        self.check_search()?;
        let expand_all = |ids: &[String]| -> Result<Vec<Option<String>>, CampaignError> {
            let mut out = Vec::new();
            for id in ids {
                if id == "source" {
                    out.push(None);
                } else {
                    out.extend(expand(id)?.into_iter().map(Some));
                }
            }
            Ok(out)
        };
        let cs = expand_all(&self.contrast.perturbations)?;
        let ev = expand_all(&self.eval.perturbations)?;
        let searched = !self.contrast.strategy.is_fixed();
        for (field, ids, expanded) in [
            ("contrast.perturbations", &self.contrast.perturbations, &cs),
            ("eval.perturbations", &self.eval.perturbations, &ev),
        ] {
            if ids.is_empty() && !(searched && field == "contrast.perturbations") {
                return Err(CampaignError::Field {
                    field,
                    message: "is empty; list at least one perturbation, pool or `source`".into(),
                });
            }
            let mut seen = std::collections::BTreeSet::new();
            if let Some(dup) = expanded.iter().find(|p| !seen.insert(*p)) {
                return Err(CampaignError::Field {
                    field,
                    message: format!(
                        "`{}` is listed twice (directly or through a pool); each would overwrite the other's records",
                        dup.as_deref().unwrap_or("source")
                    ),
                });
            }
        }
        let mut jobs = Vec::new();
        for &task in &tasks {
            for (stage, inits) in [(Stage::SrcTrain, &train), (Stage::SrcCal, &cal)] {
                for &init in inits {
                    jobs.push(Job {
                        stage,
                        task,
                        init,
                        perturbation: None,
                    });
                }
            }
            for p in &cs {
                for &init in &cs_inits {
                    jobs.push(Job {
                        stage: Stage::Contrast,
                        task,
                        init,
                        perturbation: p.clone(),
                    });
                }
            }
            for p in &ev {
                for &init in &eval_inits {
                    jobs.push(Job {
                        stage: Stage::Eval,
                        task,
                        init,
                        perturbation: p.clone(),
                    });
                }
            }
        }
        Ok(jobs)
    }

    /// The numeric fields against their documented ranges (see `docs/campaign.md`).
    fn check_numbers(&self) -> Result<(), CampaignError> {
        let field =
            |field: &'static str, message: String| Err(CampaignError::Field { field, message });
        let c = &self.contrast;
        if c.cal_every == 0 {
            return field("contrast.cal_every", "must be at least 1".to_string());
        }
        if !(16..=512).contains(&self.image_size) {
            return field(
                "image_size",
                format!(
                    "{} px is outside 16..=512 (the scenes' offscreen buffer)",
                    self.image_size
                ),
            );
        }
        if !(0.0..=MAX_TAU).contains(&c.tau) {
            return field(
                "contrast.tau",
                format!("{} is not a distance in [0, {MAX_TAU}] m", c.tau),
            );
        }
        if c.radius > crate::dtw::MAX_RADIUS {
            return field(
                "contrast.radius",
                format!(
                    "{} is over the limit of {}",
                    c.radius,
                    crate::dtw::MAX_RADIUS
                ),
            );
        }
        for (name, budget) in [
            ("contrast.budget_success", c.budget_success),
            ("contrast.budget_failure", c.budget_failure),
        ] {
            if budget == 0 {
                return field(
                    name,
                    "must be at least 1 (a pool of 0 accepts nothing)".into(),
                );
            }
        }
        if !(1..=MAX_SEEDS).contains(&self.seeds) {
            return field(
                "seeds",
                format!("{} is outside 1..={MAX_SEEDS}", self.seeds),
            );
        }
        Ok(())
    }

    /// The fields that decide which rollouts are run and how (tasks, inits, perturbations,
    /// policy, image size) and differ between `self` and `other`. The others (budgets, τ,
    /// radius, `cal_every`, seeds) only steer rejection and training, which every run
    /// recomputes from the records, so they may change between runs of one directory.
    pub fn rollout_fields_differing(&self, other: &CampaignConfig) -> Vec<&'static str> {
        let (a, b) = (self, other);
        [
            ("policy", a.policy == b.policy),
            ("tasks", a.tasks == b.tasks),
            ("image_size", a.image_size == b.image_size),
            ("source", a.source == b.source),
            (
                "contrast.perturbations",
                a.contrast.perturbations == b.contrast.perturbations,
            ),
            (
                "contrast.strategy",
                a.contrast.strategy == b.contrast.strategy,
            ),
            (
                "contrast.rounds, per_round, seed or box",
                a.contrast.rounds == b.contrast.rounds
                    && a.contrast.per_round == b.contrast.per_round
                    && a.contrast.seed == b.contrast.seed
                    && a.contrast.search_box == b.contrast.search_box,
            ),
            (
                // A search's later rounds depend on what earlier rounds accepted.
                "contrast budgets, tau, radius or cal_every (they steer a search's rounds)",
                a.contrast.strategy.is_fixed()
                    || a.contrast.budget_success == b.contrast.budget_success
                        && a.contrast.budget_failure == b.contrast.budget_failure
                        && a.contrast.tau == b.contrast.tau
                        && a.contrast.radius == b.contrast.radius
                        && a.contrast.cal_every == b.contrast.cal_every,
            ),
            ("contrast.inits", a.contrast.inits == b.contrast.inits),
            ("eval", a.eval == b.eval),
        ]
        .into_iter()
        .filter_map(|(name, same)| (!same).then_some(name))
        .collect()
    }

    /// Rejection parameters of the contrast stage.
    pub fn rejection(&self) -> RejectionParams {
        RejectionParams {
            k_success: self.contrast.budget_success,
            k_failure: self.contrast.budget_failure,
            tau: self.contrast.tau,
            radius: self.contrast.radius,
        }
    }
}

/// A finished contrast candidate, offered to the rejection pools in plan order.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The job that ran.
    pub job: Job,
    /// The episode succeeded.
    pub success: bool,
    /// End-effector path minus its first point.
    pub trajectory: Vec<Point>,
}

/// Where a contrast candidate ended up.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// The candidate's job.
    pub job: Job,
    /// Accepted or rejected, and why.
    pub decision: Decision,
    /// `Some("cs_train" | "cs_cal")` when accepted.
    pub split: Option<&'static str>,
}

/// Runs active rejection over candidates (already in plan order) and assigns splits:
/// every `cal_every`-th accepted rollout of a (task, outcome) pool is calibration data.
pub fn reject(
    candidates: &[Candidate],
    params: RejectionParams,
    cal_every: usize,
) -> Result<Vec<Verdict>, CampaignError> {
    let mut rej = ActiveRejection::new(params);
    let mut accepted: BTreeMap<(usize, OutcomePool), usize> = BTreeMap::new();
    let mut out = Vec::with_capacity(candidates.len());
    for c in candidates {
        let pool = if c.success {
            OutcomePool::Success
        } else {
            OutcomePool::Failure
        };
        let decision = rej.offer(&format!("task{}", c.job.task), pool, c.trajectory.clone())?;
        let split = if decision.is_accepted() {
            let n = accepted.entry((c.job.task, pool)).or_insert(0);
            *n += 1;
            Some(if n.is_multiple_of(cal_every.max(1)) {
                "cs_cal"
            } else {
                "cs_train"
            })
        } else {
            None
        };
        out.push(Verdict {
            job: c.job.clone(),
            decision,
            split,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests;
