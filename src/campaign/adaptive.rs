//! Adaptive contrast sets (issue 24, `docs/adaptive.md`): search a box of parametric
//! perturbations ([`crate::perturb::space`]) where the detector is wrong.
//!
//! `[contrast] strategy = "adaptive"` runs `rounds` rounds of `per_round` rollouts. Round `r`:
//! 1. proposes `per_round` points by the cross-entropy method ([`cem`]), each on the next task
//!    and contrast init in turn;
//! 2. rolls them out;
//! 3. fits the C4 detector (at α = 0.2, the matched horizon) on the source rollouts plus the
//!    contrast rollouts accepted in rounds before `r`, and scores each new rollout by that
//!    detector's error ([`error_score`]);
//! 4. moves the proposal distribution toward high error.
//!
//! Acceptance is the campaign's DTW rejection and budgets over every round's candidates in
//! round order, so the contrast set after round `r` is a prefix of the final one.
//! `strategy = "random"` draws every round uniformly from the same box and scores the same
//! way, which is the fair comparison at an equal rollout budget.
//!
//! State lives in `DIR/adaptive/`: `round_NNN.json` (the proposals) and `scores_NNN.json`
//! (their scores), each written once (create-if-absent), so a run killed at any point, or a
//! shard on another machine, reuses them and proposes exactly what an uninterrupted run
//! would. A shard run does its share of every round it can reach and stops at the first
//! round still waiting for other shards. At the end, `adaptive.jsonl`, the error-per-round
//! plot and the sheet of accepted first frames are written ([`finish`]).

pub mod cem;
mod output;
mod score;

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Deserializer, Serialize, de::Error as _};

pub use output::finish;
pub use score::error_score;

use super::run::{RunContext, RunPlan, needs_run, read_records};
use super::{CampaignConfig, CampaignError, Job, Reporter, Stage};
use crate::eval::experiment::ExperimentPlan;
use crate::perturb::PerturbationSet;
use crate::perturb::space::SearchSpace;
use cem::{Mixture, Scored};
use score::{Fitted, fit_detector, rollouts_with_fit, score_round, source_jobs};

/// Rounds when `rounds` is not given.
pub const DEFAULT_ROUNDS: usize = 4;
/// Points per round when `per_round` is not given (4 × 60 = the default fixed set's 240).
pub const DEFAULT_PER_ROUND: usize = 60;
/// Most rounds.
pub const MAX_ROUNDS: usize = 100;
/// Most points per round.
pub const MAX_PER_ROUND: usize = 10_000;

/// How the contrast set is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strategy {
    /// The listed perturbations on every contrast init (the SAFECAST paper's sets).
    #[default]
    Fixed,
    /// The cross-entropy search of the box toward detector error.
    Adaptive,
    /// Uniform draws from the box, scored but not steered.
    Random,
}

impl Strategy {
    /// Whether this is the fixed list.
    pub fn is_fixed(&self) -> bool {
        *self == Strategy::Fixed
    }

    /// The name in files.
    pub fn name(self) -> &'static str {
        match self {
            Strategy::Fixed => "fixed",
            Strategy::Adaptive => "adaptive",
            Strategy::Random => "random",
        }
    }
}

/// A count of at least 1 (`rounds`, `per_round`), checked while parsing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(transparent)]
pub struct AtLeastOne(pub usize);

impl<'de> Deserialize<'de> for AtLeastOne {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if v < 1 {
            return Err(D::Error::custom(format!("{v} must be at least 1")));
        }
        let v = v as usize;
        if v > MAX_PER_ROUND {
            return Err(D::Error::custom(format!(
                "{v} is over the limit of {MAX_PER_ROUND}"
            )));
        }
        Ok(AtLeastOne(v))
    }
}

impl CampaignConfig {
    /// The search fields agree with the strategy (plan time).
    pub(super) fn check_search(&self) -> Result<(), CampaignError> {
        let c = &self.contrast;
        let field =
            |field: &'static str, message: String| Err(CampaignError::Field { field, message });
        if c.strategy.is_fixed() {
            for (name, given) in [
                ("contrast.rounds", c.rounds.is_some()),
                ("contrast.per_round", c.per_round.is_some()),
                ("contrast.seed", c.seed.is_some()),
                ("contrast.box", c.search_box.is_some()),
            ] {
                if given {
                    return field(
                        name,
                        "is only read with strategy = \"adaptive\" or \"random\"".into(),
                    );
                }
            }
            return Ok(());
        }
        if !c.perturbations.is_empty() {
            return field(
                "contrast.perturbations",
                format!(
                    "strategy = \"{}\" draws its perturbations from contrast.box; leave the list out",
                    c.strategy.name()
                ),
            );
        }
        if c.rounds.is_some_and(|r| r.0 > MAX_ROUNDS) {
            return field(
                "contrast.rounds",
                format!("is over the limit of {MAX_ROUNDS}"),
            );
        }
        Ok(())
    }
}

/// A search, resolved from the campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchPlan {
    /// Adaptive or random.
    pub strategy: Strategy,
    /// Rounds.
    pub rounds: usize,
    /// Points per round.
    pub per_round: usize,
    /// The draws' seed.
    pub seed: u64,
    /// The box.
    pub space: SearchSpace,
    /// The campaign's tasks, in order.
    pub tasks: Vec<usize>,
    /// The contrast inits, in order.
    pub inits: Vec<usize>,
}

impl SearchPlan {
    /// The search of `cfg` (`None` for the fixed strategy).
    pub fn of(
        cfg: &CampaignConfig,
        task_count: usize,
    ) -> Result<Option<SearchPlan>, CampaignError> {
        let c = &cfg.contrast;
        if c.strategy.is_fixed() {
            return Ok(None);
        }
        let idx = |field: &'static str, text: &str, n: usize| {
            crate::rollout::select::parse_indices(text, n)
                .map_err(|message| CampaignError::Field { field, message })
        };
        Ok(Some(SearchPlan {
            strategy: c.strategy,
            rounds: c.rounds.map_or(DEFAULT_ROUNDS, |r| r.0),
            per_round: c.per_round.map_or(DEFAULT_PER_ROUND, |r| r.0),
            seed: c.seed.unwrap_or(0),
            space: c
                .search_box
                .as_ref()
                .map_or_else(SearchSpace::default_box, |b| b.space()),
            tasks: idx("tasks", &cfg.tasks, task_count)?,
            inits: idx("contrast.inits", &c.inits, crate::scene::INITS_PER_TASK)?,
        }))
    }

    /// The task and init of the `g`-th point of the whole search (round-robin over tasks,
    /// then inits), so every strategy spends its budget alike on every task.
    fn slot(&self, g: usize) -> (usize, usize) {
        let t = self.tasks.len().max(1);
        let task = self.tasks.get(g % t).copied().unwrap_or(0);
        let init = self
            .inits
            .get((g / t) % self.inits.len().max(1))
            .copied()
            .unwrap_or(0);
        (task, init)
    }

    /// Proposes round `round` from `mixture`; a point already run on its slot is skipped.
    fn propose(&self, mixture: &Mixture, round: usize, earlier: &[Job]) -> RoundFile {
        let started = Instant::now();
        let adaptive = self.strategy == Strategy::Adaptive;
        // Enough spare draws for the rare duplicate.
        let draws = mixture.draw(self.seed, round, 2 * self.per_round + 16, adaptive);
        let mut seen: std::collections::BTreeSet<Job> = earlier.iter().cloned().collect();
        let mut proposals = Vec::with_capacity(self.per_round);
        for d in draws {
            if proposals.len() == self.per_round {
                break;
            }
            let fam = &self.space.families[d.family];
            let point = fam.point(&d.unit);
            let (task, init) = self.slot(round * self.per_round + proposals.len());
            let job = contrast_job(task, init, point.id());
            if !seen.insert(job) {
                continue;
            }
            proposals.push(Proposal {
                index: proposals.len(),
                id: point.id(),
                family: fam.family.name().to_string(),
                family_index: d.family,
                unit: fam.unit(&point),
                uniform: d.uniform,
                task,
                init,
            });
        }
        RoundFile {
            round,
            strategy: self.strategy.name().to_string(),
            seed: self.seed,
            weights: mixture.weights.clone(),
            proposals,
            propose_secs: started.elapsed().as_secs_f64(),
        }
    }
}

fn contrast_job(task: usize, init: usize, id: String) -> Job {
    Job {
        stage: Stage::Contrast,
        task,
        init,
        perturbation: Some(id),
    }
}

/// One proposed point of a round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// Position in the round.
    pub index: usize,
    /// The point's id (a perturbation id).
    pub id: String,
    /// Its family.
    pub family: String,
    /// The family's index in the box.
    pub family_index: usize,
    /// Its unit coordinates in the family's box.
    pub unit: Vec<f64>,
    /// Drawn uniformly rather than from the mixture.
    pub uniform: bool,
    /// The task it runs on.
    pub task: usize,
    /// The init it runs on.
    pub init: usize,
}

/// `round_NNN.json`: a round's proposals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundFile {
    /// The round.
    pub round: usize,
    /// `adaptive` or `random`.
    pub strategy: String,
    /// The draws' seed.
    pub seed: u64,
    /// The family weights the round drew from.
    pub weights: Vec<f64>,
    /// The points.
    pub proposals: Vec<Proposal>,
    /// Wall time of proposing.
    pub propose_secs: f64,
}

/// The detector error of one rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Position in the round.
    pub index: usize,
    /// The rollout's label.
    pub label: String,
    /// Whether the detector alarmed within the horizon (`None`: not scored).
    pub alarm: Option<bool>,
    /// max over the horizon of (score − band).
    pub margin: Option<f64>,
    /// The error in [0, 1] ([`error_score`]).
    pub error: Option<f64>,
}

/// `scores_NNN.json`: a round's scores and the detector they came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreFile {
    /// The round.
    pub round: usize,
    /// The configuration fitted (`C4`), or why none was.
    pub detector: String,
    /// Training rollouts of the detector.
    pub train_rollouts: usize,
    /// Contrast rollouts accepted before this round (in its training and calibration).
    pub contrast_accepted: usize,
    /// One per proposal.
    pub scores: Vec<Score>,
    /// Wall time of this round's rollouts in the process that scored it (`None`: they ran in
    /// another process or another shard).
    pub rollout_secs: Option<f64>,
    /// Wall time of the detector's training and calibration.
    pub fit_secs: f64,
    /// Wall time of reading the records, fitting and scoring (fitting included).
    pub score_secs: f64,
}

/// How a search run ended.
#[derive(Debug)]
pub enum SearchOutcome {
    /// Every round is rolled out and scored.
    Done(SearchDone),
    /// This round still waits for rollouts of other shards.
    Waiting {
        /// The round.
        round: usize,
    },
}

/// A finished search.
#[derive(Debug)]
pub struct SearchDone {
    /// The search.
    pub search: SearchPlan,
    /// Every contrast job, in round order.
    pub jobs: Vec<Job>,
    /// Every round's proposals and scores.
    pub rounds: Vec<(RoundFile, ScoreFile)>,
    /// The campaign's perturbations plus the points.
    pub set: PerturbationSet,
}

/// Writes `value` to `path` unless it exists, then returns what `path` holds: the first
/// writer wins, atomically (a hard link of a complete temporary file).
fn create_or_read<T: Serialize + for<'de> Deserialize<'de>>(
    path: &Path,
    make: impl FnOnce() -> Result<T, CampaignError>,
) -> Result<T, CampaignError> {
    let read = |path: &Path| -> Result<T, CampaignError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| CampaignError::io("reading", path, source))?;
        Ok(serde_json::from_str(&text)?)
    };
    if path.exists() {
        return read(path);
    }
    let value = make()?;
    let tmp = path.with_extension(format!("tmp.{}", std::process::id()));
    std::fs::write(&tmp, serde_json::to_string_pretty(&value)?)
        .map_err(|source| CampaignError::io("writing", &tmp, source))?;
    let linked = std::fs::hard_link(&tmp, path);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => Ok(value),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => read(path),
        Err(source) => Err(CampaignError::io("writing", path, source)),
    }
}

/// The search's directory in a campaign directory.
pub fn search_dir(out: &Path) -> PathBuf {
    out.join("adaptive")
}

/// The experiment plan the per-round detector is fitted with: the run's, or the default one.
fn detector_plan(plan: &RunPlan) -> Result<ExperimentPlan, CampaignError> {
    match &plan.experiment {
        Some(p) => Ok(p.clone()),
        None => Ok(crate::eval::experiment::ExperimentConfig::default().plan(Some(1))?),
    }
}

/// Runs the search of `plan` ([`SearchPlan`]) as far as it can.
pub fn run_search(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    reporter: &mut dyn Reporter,
) -> Result<SearchOutcome, CampaignError> {
    let cfg = &plan.campaign.cfg;
    let Some(search) = SearchPlan::of(cfg, plan.campaign.reg.len())? else {
        return Err(CampaignError::Field {
            field: "contrast.strategy",
            message: "is fixed; there is nothing to search".into(),
        });
    };
    let dir = search_dir(ctx.out);
    std::fs::create_dir_all(&dir).map_err(|source| CampaignError::io("creating", &dir, source))?;
    let exp_plan = detector_plan(plan)?;
    let dims: Vec<usize> = search
        .space
        .families
        .iter()
        .map(|f| f.ranges.len())
        .collect();
    let mut mixture = Mixture::new(&dims);
    let mut set = plan.campaign.set.clone();
    let mut history: Vec<Scored> = Vec::new();
    let mut state = Fitted::default();
    let mut rounds = Vec::with_capacity(search.rounds);
    for r in 0..search.rounds {
        let round = create_or_read(&dir.join(format!("round_{r:03}.json")), || {
            Ok(search.propose(&mixture, r, &state.jobs))
        })?;
        let round_jobs: Vec<Job> = round
            .proposals
            .iter()
            .map(|p| contrast_job(p.task, p.init, p.id.clone()))
            .collect();
        for p in &round.proposals {
            set.ensure_point(&p.id)?;
        }
        let mut todo = Vec::new();
        for (k, job) in round_jobs.iter().enumerate() {
            if plan.shard.is_none_or(|s| s.owns(k)) && needs_run(plan, ctx, job, &set)? {
                todo.push(job);
            }
        }
        let rollouts = super::run::rollouts_dir(ctx.out);
        let have = |j: &Job| super::run::record_path(&rollouts, j).exists();
        let scores_path = dir.join(format!("scores_{r:03}.json"));
        // The round's detector reads only earlier rounds, so it trains while this round's
        // rollouts run (when the source is complete and the round is not scored yet).
        let prep = Instant::now();
        let early = if !scores_path.exists() && source_jobs(plan).all(|j| have(&j)) {
            Some(state.dataset(plan, ctx)?)
        } else {
            None
        };
        let prep_secs = prep.elapsed().as_secs_f64();
        if !todo.is_empty() {
            reporter.message(&format!(
                "search round {r} of {}: {} of {} rollouts to run",
                search.rounds,
                todo.len(),
                round_jobs.len()
            ));
        }
        let fit_in = early.as_ref().map(|(ds, _)| ds);
        let ran = rollouts_with_fit(
            plan,
            ctx,
            &todo,
            &set,
            fit_in,
            &exp_plan,
            search.seed,
            reporter,
        )?;
        let ran_secs =
            (!todo.is_empty() && todo.len() == round_jobs.len()).then_some(ran.rollout_secs);
        if !(source_jobs(plan).all(|j| have(&j)) && round_jobs.iter().all(have)) {
            return Ok(SearchOutcome::Waiting { round: r });
        }
        let round_records = read_records(&round_jobs, &rollouts)?;
        let scores = create_or_read(&scores_path, || {
            let started = Instant::now();
            let (fit, accepted) = match (ran.fit, &early) {
                (Some(fit), Some((_, accepted))) => (fit?, *accepted),
                _ => {
                    let (ds, accepted) = state.dataset(plan, ctx)?;
                    (fit_detector(&ds, &exp_plan, search.seed)?, accepted)
                }
            };
            let mut s = score_round(&fit, accepted, r, &round_records)?;
            s.rollout_secs = ran_secs;
            s.score_secs = prep_secs + ran.fit_wait_secs + started.elapsed().as_secs_f64();
            Ok(s)
        })?;
        reporter.message(&round_line(&search, &round, &scores));
        for (p, s) in round.proposals.iter().zip(&scores.scores) {
            if let Some(error) = s.error {
                history.push(Scored {
                    family: p.family_index,
                    unit: p.unit.clone(),
                    error,
                });
            }
        }
        if search.strategy == Strategy::Adaptive {
            mixture.update(&history);
        }
        state.add(round_jobs, &round_records)?;
        rounds.push((round, scores));
    }
    Ok(SearchOutcome::Done(SearchDone {
        jobs: state.jobs,
        search,
        rounds,
        set,
    }))
}

/// One status line per round: its mean error and error rates.
fn round_line(search: &SearchPlan, round: &RoundFile, scores: &ScoreFile) -> String {
    let e: Vec<f64> = scores.scores.iter().filter_map(|s| s.error).collect();
    let mean = if e.is_empty() {
        f64::NAN
    } else {
        e.iter().sum::<f64>() / e.len() as f64
    };
    let wrong = e.iter().filter(|&&x| x >= 1.0).count();
    format!(
        "search round {} of {} ({}): {} points, detector {} on {} rollouts ({} contrast); mean error {mean:.3}, {wrong} wrong of {}",
        round.round,
        search.rounds,
        search.strategy.name(),
        round.proposals.len(),
        scores.detector,
        scores.train_rollouts,
        scores.contrast_accepted,
        e.len()
    )
}
