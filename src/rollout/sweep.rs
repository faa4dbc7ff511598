//! Distractor sweeps: place a distractor perturbation over tasks × inits, check that every
//! settled distractor leaves the nominal path and the other objects clear, and run the
//! scripted expert in the perturbed scene.

use std::path::Path;

use super::{EpisodeConfig, Label, expert, prepare};
use crate::perturb::PerturbationSet;
use crate::perturb::apply::{ApplyError, Violation, check_clear, resolve_id};
use crate::rollout;
use crate::scene::{AssetLibrary, SceneOptions};
use crate::task::TaskRegistry;

/// Tolerance of the settled clearance check (m): closer than this counts as touching.
pub const CHECK_TOLERANCE_M: f64 = 0.002;

/// One task × init of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepCase {
    /// Task index.
    pub task: usize,
    /// The init (placement seed index).
    pub init: usize,
    /// Distractors placed.
    pub distractors: usize,
    /// Settled distractors that touch the nominal path or another object.
    pub violations: Vec<Violation>,
    /// The expert succeeded in the perturbed scene (`false` when it was not run).
    pub success: bool,
    /// The expert succeeded in the source scene.
    pub nominal_success: bool,
    /// How the expert's episode ended (`goal_reached`, `step_limit`, ...; empty when not run).
    pub termination: String,
    /// What went wrong when the expert failed, read from the target's path.
    pub cause: Option<FailureCause>,
}

/// Why a scripted-expert episode failed, read from the carried object's path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FailureCause {
    /// The object never rose [`LIFTED_M`] above where it started: the grasp missed or slipped.
    NotLifted,
    /// It was lifted, then ended less than half of [`LIFTED_M`] above its start height: dropped,
    /// or set down off the goal lower than it started (a bowl that starts on the cabinet or the
    /// stove ends lower wherever it is put down).
    Dropped,
    /// It was lifted and ended higher than that, but the goal does not hold (held, resting on
    /// the plate's rim, on another object, tipped).
    NotPlaced,
    /// The episode did not end by the step limit (simulator unstable, goal error).
    Other,
}

/// Height (m) the target must rise above its start to count as lifted.
pub const LIFTED_M: f64 = 0.03;

impl FailureCause {
    /// Classifies a failed episode from the target's positions per step.
    pub fn of(ep: &rollout::Episode) -> FailureCause {
        if !matches!(ep.termination, rollout::Termination::StepLimit) {
            return FailureCause::Other;
        }
        let Some(start) = ep.target_pos_m.first() else {
            return FailureCause::Other;
        };
        let top = ep
            .target_pos_m
            .iter()
            .map(|p| p[2])
            .fold(f64::MIN, f64::max);
        let end = ep.target_pos_m.last().map_or(start[2], |p| p[2]);
        if top < start[2] + LIFTED_M {
            FailureCause::NotLifted
        } else if end < start[2] + LIFTED_M * 0.5 {
            FailureCause::Dropped
        } else {
            FailureCause::NotPlaced
        }
    }

    /// A short name for tables.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureCause::NotLifted => "not lifted",
            FailureCause::Dropped => "dropped",
            FailureCause::NotPlaced => "not placed",
            FailureCause::Other => "other",
        }
    }
}

/// Per-task totals of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SweepRow {
    /// Task index.
    pub task: usize,
    /// Cases run.
    pub cases: usize,
    /// Distractors placed, over all cases.
    pub distractors: usize,
    /// Violations, over all cases.
    pub violations: usize,
    /// Cases where the expert succeeded in the perturbed scene.
    pub success: usize,
    /// Cases where the expert succeeded in the source scene.
    pub nominal_success: usize,
}

/// Runs one case; `run_expert` also runs the scripted expert in the perturbed scene.
pub fn run_case(
    set: &PerturbationSet,
    reg: &TaskRegistry,
    assets_root: &Path,
    id: &str,
    (task, init): (usize, usize),
    run_expert: bool,
) -> Result<SweepCase, ApplyError> {
    let library = AssetLibrary::new(assets_root);
    let t = &reg.tasks[task];
    let resolved = resolve_id(set, id, t, reg, assets_root, init)?;
    let p = prepare(&resolved, t, init, &library, &SceneOptions::default())?;
    let mut scene = p.build(&library, t, init)?;
    let violations = check_clear(&scene, &p, CHECK_TOLERANCE_M);
    let (mut success, mut termination, mut cause) = (false, String::new(), None);
    if run_expert {
        let mut actor = expert::for_scene(&scene).ok_or_else(|| ApplyError::NoExpert {
            task: t.name.clone(),
            init,
        })?;
        let ep = rollout::run_episode(&mut scene, &mut actor, &EpisodeConfig::default());
        success = ep.label() == Label::Success;
        termination = ep.termination.reason();
        cause = (!success).then(|| FailureCause::of(&ep));
    }
    Ok(SweepCase {
        task,
        init,
        distractors: p.distractors.len(),
        violations,
        success,
        nominal_success: p.nominal.as_ref().is_some_and(|n| n.expert_succeeded),
        termination,
        cause,
    })
}

/// Runs every (task, init) on `threads` threads, in a fixed order; `tick` is called after
/// each case (for progress bars).
#[allow(clippy::too_many_arguments)]
pub fn run(
    set: &PerturbationSet,
    reg: &TaskRegistry,
    assets_root: &Path,
    id: &str,
    cases: &[(usize, usize)],
    run_expert: bool,
    threads: usize,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<SweepCase>, ApplyError> {
    let threads = threads.max(1);
    let per = cases.len().div_ceil(threads).max(1);
    let results: Vec<Result<Vec<SweepCase>, ApplyError>> = std::thread::scope(|s| {
        let handles: Vec<_> = cases
            .chunks(per)
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|&(task, init)| {
                            let r = run_case(set, reg, assets_root, id, (task, init), run_expert);
                            tick();
                            r
                        })
                        .collect::<Result<Vec<_>, _>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(ApplyError::NoExpert {
                        task: "a sweep thread panicked".into(),
                        init: 0,
                    })
                })
            })
            .collect()
    });
    let mut out = Vec::with_capacity(cases.len());
    for r in results {
        out.extend(r?);
    }
    Ok(out)
}

/// Totals per task, sorted by task.
pub fn table(cases: &[SweepCase]) -> Vec<SweepRow> {
    let mut rows: std::collections::BTreeMap<usize, SweepRow> = Default::default();
    for c in cases {
        let r = rows.entry(c.task).or_insert(SweepRow {
            task: c.task,
            ..Default::default()
        });
        r.cases += 1;
        r.distractors += c.distractors;
        r.violations += c.violations.len();
        r.success += usize::from(c.success);
        r.nominal_success += usize::from(c.nominal_success);
    }
    rows.into_values().collect()
}
