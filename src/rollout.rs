//! Episodes: settle, then act until the goal holds or the step budget runs out.
//!
//! A rollout ends `success` when the BDDL goal holds, `failure` at the step limit, and
//! `aborted` when the policy or the simulator failed: an aborted episode says nothing about
//! the policy's competence and must never be counted as a failure. Under
//! `--monitor DIR --stop-on-alarm` an episode the monitor stops ends `stopped`, which is
//! neither a success nor a failure ([`monitor`]).

#![warn(missing_docs)]

pub mod batch;
pub mod cameras;
pub mod expert;
pub mod monitor;
pub mod policy_actor;
pub mod record;
pub mod reference;
pub mod select;
pub mod sheet;
pub mod sweep;
pub mod tally;

use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::scene::Scene;
use crate::scene::goal::{self, GoalError};
use crate::sim::{Action, SETTLE_ACTION, SimError};

pub use expert::ScriptedExpert;
pub use policy_actor::PolicyActor;
pub use reference::{ReferenceActor, ReferenceConfig};

/// LIBERO-Spatial's step budget.
pub const MAX_STEPS: usize = 220;
/// Warm-up steps with the dummy action before the first decision.
pub const SETTLE_STEPS: usize = 10;

/// How an episode is labelled (the one label type, [`crate::types::Label`]).
pub use crate::types::Label;

/// Runs the scripted expert in `scene` ([`crate::perturb::apply::ExpertRunner`]): the path
/// perturbations keep their distractors off. `None` when the task has no expert.
pub fn expert_path(scene: &mut Scene) -> Option<crate::perturb::apply::ExpertPath> {
    let mut actor = expert::for_scene(scene)?;
    let ep = run_episode(scene, &mut actor, &EpisodeConfig::default());
    Some(crate::perturb::apply::ExpertPath {
        tcp_m: ep.trace.iter().map(|s| s.ee_pos_m).collect(),
        succeeded: ep.label() == Label::Success,
        target_m: ep.target_pos_m,
    })
}

/// [`crate::perturb::apply::prepare`] with the scripted expert's nominal path.
pub fn prepare(
    resolved: &[crate::perturb::ResolvedPerturbation],
    task: &crate::task::Task,
    init: usize,
    library: &crate::scene::AssetLibrary,
    base: &crate::scene::SceneOptions,
) -> Result<crate::perturb::apply::Prepared, crate::perturb::apply::ApplyError> {
    crate::perturb::apply::prepare(resolved, task, init, library, base, expert_path)
}

/// Why an episode ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "detail")]
pub enum Termination {
    /// The goal held.
    GoalReached,
    /// The step budget ran out.
    StepLimit,
    /// The policy failed (connection, timeout, garbage, bad shape, NaN...).
    PolicyError(String),
    /// The simulator went unstable.
    SimUnstable(String),
    /// The goal could not be evaluated.
    GoalError(String),
    /// The scripted expert's plan needs a pose the arm cannot reach (an arm from a URDF on a
    /// layout made for the Panda): the embodiment, not the policy, ends the episode, so it is
    /// aborted, never a failure.
    OutOfReach(String),
    /// The goal already held once the scene settled, before any action: the task as written
    /// is reached without acting, so the episode is refused (aborted), never a success.
    GoalAtStart,
    /// The runtime monitor alarmed at inference `inference` (control step `step`) and the
    /// episode was stopped there (`--stop-on-alarm`).
    Stopped {
        /// Control step of the alarm.
        step: usize,
        /// Inference index of the alarm.
        inference: usize,
    },
}

impl Termination {
    /// The episode label this ending gives.
    pub fn label(&self) -> Label {
        match self {
            Termination::GoalReached => Label::Success,
            Termination::StepLimit => Label::Failure,
            Termination::Stopped { .. } => Label::Stopped,
            _ => Label::Aborted,
        }
    }

    /// Short reason text.
    pub fn reason(&self) -> String {
        match self {
            Termination::GoalReached => "goal_reached".to_string(),
            Termination::StepLimit => "step_limit".to_string(),
            Termination::PolicyError(e) => format!("policy_error: {e}"),
            Termination::SimUnstable(e) => format!("sim_unstable: {e}"),
            Termination::GoalError(e) => format!("goal_error: {e}"),
            Termination::OutOfReach(e) => format!("out_of_reach: {e}"),
            Termination::GoalAtStart => "goal_at_start: the goal already holds after settling, \
                                         before any action (check the BDDL `:init` and `:goal`)"
                .to_string(),
            Termination::Stopped { step, inference } => {
                format!("stopped: monitor alarm at inference {inference} (step {step})")
            }
        }
    }
}

/// What a decision-maker returns for one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The action to apply.
    pub action: Action,
    /// Hidden state recorded at this step (only on inference steps).
    pub hidden: Option<crate::policy::Hidden>,
    /// Set on inference steps: timing and the camera frames the policy saw.
    pub inference: Option<InferenceStamp>,
}

impl Decision {
    /// A plain action, no inference.
    pub fn action(action: Action) -> Self {
        Self {
            action,
            hidden: None,
            inference: None,
        }
    }
}

/// What happened at an inference step, besides the hidden state.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InferenceStamp {
    /// How long the inference took.
    pub timing: crate::policy::Timing,
    /// Frames to record, `(camera, upright image)`; empty unless the actor records images.
    pub frames: Vec<(String, crate::policy::Image)>,
}

/// A camera frame recorded at an inference step.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameStamp {
    /// Control step, from 0.
    pub step: usize,
    /// The camera's name.
    pub camera: String,
    /// The upright image.
    pub image: crate::policy::Image,
}

/// Errors a decision-maker can raise; they abort the episode.
#[derive(Debug, thiserror::Error)]
pub enum ActError {
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] crate::policy::PolicyError),
    /// Rendering the policy's observation failed; holds the message.
    #[error("rendering the observation failed: {0}")]
    Render(String),
    /// The runtime monitor failed; holds the message.
    #[error("runtime monitor: {0}")]
    Monitor(String),
    /// The scripted expert planned a waypoint the arm cannot reach; holds which and by how much.
    #[error("{0}")]
    OutOfReach(String),
}

/// Anything that picks actions in an episode.
pub trait Actor {
    /// Called once after settling.
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError>;
    /// Chooses the action of `step` (0-based, after settling).
    fn act(&mut self, scene: &mut Scene, step: usize) -> Result<Decision, ActError>;
}

impl Actor for ScriptedExpert {
    fn begin(&mut self, _scene: &Scene) -> Result<(), ActError> {
        Ok(())
    }
    fn act(&mut self, scene: &mut Scene, _step: usize) -> Result<Decision, ActError> {
        let action = ScriptedExpert::act(self, &scene.sim);
        match self.out_of_reach() {
            Some(what) => Err(ActError::OutOfReach(what)),
            None => Ok(Decision::action(action)),
        }
    }
}

/// Everything recorded about one step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Control step, from 0.
    pub step: usize,
    /// End-effector position after the step (world frame).
    pub ee_pos_m: [f64; 3],
    /// The 8-D state before the step: what the actor observed.
    pub proprio: [f32; 8],
    /// The action applied.
    pub action: [f64; 7],
}

/// A hidden state with the step of its inference.
#[derive(Debug, Clone, PartialEq)]
pub struct HiddenRecord {
    /// Control step of the inference.
    pub step: usize,
    /// The hidden state.
    pub hidden: crate::policy::Hidden,
}

/// The outcome and trace of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// How the episode ended.
    pub termination: Termination,
    /// Control steps taken (settle steps excluded).
    pub steps: usize,
    /// Every control step, in order.
    pub trace: Vec<StepRecord>,
    /// Every hidden state, in order.
    pub hidden: Vec<HiddenRecord>,
    /// Steps at which the actor inferred (with or without a hidden state), in order.
    pub inference_steps: Vec<usize>,
    /// Timing of each inference, in the order of `inference_steps`.
    pub inference_timings: Vec<crate::policy::Timing>,
    /// Recorded camera frames (only when the actor records images).
    pub frames: Vec<FrameStamp>,
    /// Carried-object positions per step (for the nominal path).
    pub target_pos_m: Vec<[f64; 3]>,
    /// Wall time of the episode, seconds.
    pub wall_secs: f64,
    /// Wall time spent stepping the simulator (control steps), seconds.
    pub sim_secs: f64,
    /// Wall time spent in the actor, seconds.
    pub act_secs: f64,
    /// The runtime monitor's scores and alarm (`--monitor`).
    pub monitor: Option<monitor::EpisodeMonitor>,
}

impl Episode {
    /// An episode that ended before its first step (no scene, no connection...).
    pub fn ended_before_start(termination: Termination) -> Self {
        Self {
            termination,
            steps: 0,
            trace: Vec::new(),
            hidden: Vec::new(),
            inference_steps: Vec::new(),
            inference_timings: Vec::new(),
            frames: Vec::new(),
            target_pos_m: Vec::new(),
            wall_secs: 0.0,
            sim_secs: 0.0,
            act_secs: 0.0,
            monitor: None,
        }
    }

    /// The label of [`Episode::termination`].
    pub fn label(&self) -> Label {
        self.termination.label()
    }

    /// The end-effector trajectory minus its first point (SPEC §4).
    pub fn relative_ee_path(&self) -> Vec<[f64; 3]> {
        let path: Vec<[f64; 3]> = self.trace.iter().map(|s| s.ee_pos_m).collect();
        crate::dtw::relative_trajectory(&path)
    }
}

/// Episode settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeConfig {
    /// Control steps before the episode ends `failure`.
    pub max_steps: usize,
    /// Steps of [`SETTLE_ACTION`] before the first control step.
    pub settle_steps: usize,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        Self {
            max_steps: MAX_STEPS,
            settle_steps: SETTLE_STEPS,
        }
    }
}

pub(crate) fn goal_holds(scene: &Scene) -> Result<bool, GoalError> {
    goal::eval(&scene.sim, &scene.bodies, &scene.problem.goal)
}

/// Why [`goal_holds_at_start`] could not tell.
#[derive(Debug, thiserror::Error)]
pub enum StartCheckError {
    /// The scene did not build.
    #[error("building the scene of init {init}")]
    Scene {
        /// The init.
        init: usize,
        /// The builder's error.
        source: Box<crate::scene::SceneError>,
    },
    /// The scene went unstable while settling.
    #[error("settling the scene")]
    Sim(#[source] SimError),
    /// The goal could not be evaluated.
    #[error("evaluating the goal")]
    Goal(#[source] GoalError),
}

/// Settles `scene` as [`run_episode`] does and says whether its goal already holds, before any
/// action (the episode [`Termination::GoalAtStart`] refuses).
pub fn settled_goal_holds(scene: &mut Scene, settle_steps: usize) -> Result<bool, StartCheckError> {
    for _ in 0..settle_steps {
        scene
            .sim
            .step_action(&SETTLE_ACTION)
            .map_err(StartCheckError::Sim)?;
    }
    goal_holds(scene).map_err(StartCheckError::Goal)
}

/// Builds task `name`'s scene at `init` from the bundled assets and says whether its goal holds
/// once settled; `bddl check` reports a file for which it does.
pub fn goal_holds_at_start(
    library: &crate::scene::AssetLibrary,
    name: &str,
    problem: &crate::bddl::Problem,
    init: usize,
) -> Result<bool, StartCheckError> {
    let mut scene = crate::scene::build(
        library,
        name,
        problem,
        init,
        &crate::scene::SceneOptions::default(),
    )
    .map_err(|source| StartCheckError::Scene {
        init,
        source: Box::new(source),
    })?;
    settled_goal_holds(&mut scene, SETTLE_STEPS)
}

/// Runs one episode to its end. Never panics on policy or sim failure: those end `aborted`.
pub fn run_episode(scene: &mut Scene, actor: &mut dyn Actor, cfg: &EpisodeConfig) -> Episode {
    let started = Instant::now();
    let mut ep = Episode::ended_before_start(Termination::StepLimit);
    let termination = episode_loop(scene, actor, cfg, &mut ep);
    ep.termination = termination;
    ep.wall_secs = started.elapsed().as_secs_f64();
    ep
}

/// The loop of [`run_episode`]; fills `ep` and returns why it ended.
fn episode_loop(
    scene: &mut Scene,
    actor: &mut dyn Actor,
    cfg: &EpisodeConfig,
    ep: &mut Episode,
) -> Termination {
    let target = scene
        .problem
        .obj_of_interest
        .first()
        .and_then(|n| scene.bodies.get(n));
    match settled_goal_holds(scene, cfg.settle_steps) {
        Ok(false) => {}
        Ok(true) => return Termination::GoalAtStart,
        Err(StartCheckError::Sim(e)) => return sim_termination(e),
        Err(StartCheckError::Goal(e)) => return Termination::GoalError(e.to_string()),
        Err(e @ StartCheckError::Scene { .. }) => return Termination::GoalError(e.to_string()),
    }
    if let Err(e) = actor.begin(scene) {
        return Termination::PolicyError(e.to_string());
    }
    for step in 0..cfg.max_steps {
        // The state the actor sees at this step (what a policy is sent).
        let proprio = scene.sim.proprio();
        let t = Instant::now();
        let decision = match actor.act(scene, step) {
            Ok(d) => d,
            Err(ActError::OutOfReach(e)) => return Termination::OutOfReach(e),
            Err(e) => return Termination::PolicyError(e.to_string()),
        };
        ep.act_secs += t.elapsed().as_secs_f64();
        if let Some(h) = decision.hidden {
            ep.hidden.push(HiddenRecord { step, hidden: h });
        }
        if let Some(stamp) = decision.inference {
            ep.inference_steps.push(step);
            ep.inference_timings.push(stamp.timing);
            for (camera, image) in stamp.frames {
                ep.frames.push(FrameStamp {
                    step,
                    camera,
                    image,
                });
            }
        }
        let t = Instant::now();
        if let Err(e) = scene.sim.step_action(&decision.action) {
            return sim_termination(e);
        }
        ep.sim_secs += t.elapsed().as_secs_f64();
        let p = scene.sim.tool_pos_m();
        ep.trace.push(StepRecord {
            step,
            ee_pos_m: [p.x, p.y, p.z],
            proprio,
            action: decision.action,
        });
        ep.steps = step + 1;
        if let Some(b) = target {
            let q = scene.sim.body_pos_m(b);
            ep.target_pos_m.push([q.x, q.y, q.z]);
        }
        match goal_holds(scene) {
            Ok(true) => return Termination::GoalReached,
            Ok(false) => {}
            Err(e) => return Termination::GoalError(e.to_string()),
        }
    }
    Termination::StepLimit
}

fn sim_termination(e: SimError) -> Termination {
    match e {
        SimError::NonFiniteAction { .. } => Termination::PolicyError(e.to_string()),
        other => Termination::SimUnstable(other.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{AssetLibrary, SceneOptions, build};
    use crate::task::TaskRegistry;

    fn episode(task: usize, init: usize) -> Episode {
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[task];
        let mut s = build(
            &AssetLibrary::bundled(),
            &t.name,
            &t.problem,
            init,
            &SceneOptions::default(),
        )
        .unwrap();
        let mut expert = expert::for_scene(&s).unwrap();
        run_episode(&mut s, &mut expert, &EpisodeConfig::default())
    }

    #[test]
    fn same_task_and_init_give_bitwise_identical_trajectories() {
        let a = episode(1, 7);
        let b = episode(1, 7);
        assert_eq!(a.trace.len(), b.trace.len());
        for (x, y) in a.trace.iter().zip(&b.trace) {
            for k in 0..3 {
                assert_eq!(x.ee_pos_m[k].to_bits(), y.ee_pos_m[k].to_bits());
            }
        }
        // A different init is a different scene.
        let c = episode(1, 8);
        assert_ne!(
            a.trace.last().map(|s| s.ee_pos_m),
            c.trace.last().map(|s| s.ee_pos_m)
        );
    }

    #[test]
    fn the_expert_solves_a_task_by_friction_alone() {
        let ep = episode(0, 0);
        assert_eq!(ep.label(), Label::Success, "{:?}", ep.termination);
        assert!(ep.steps < MAX_STEPS);
        // The bowl was lifted clear of the table on the way.
        let peak = ep
            .target_pos_m
            .iter()
            .map(|p| p[2])
            .fold(f64::MIN, f64::max);
        assert!(peak > 0.98, "bowl peak z {peak}");
    }

    #[test]
    fn an_idle_policy_times_out_as_a_failure() {
        struct Idle;
        impl Actor for Idle {
            fn begin(&mut self, _: &Scene) -> Result<(), ActError> {
                Ok(())
            }
            fn act(&mut self, _: &mut Scene, _: usize) -> Result<Decision, ActError> {
                Ok(Decision::action(SETTLE_ACTION))
            }
        }
        let mut s = task0_scene();
        let ep = run_episode(
            &mut s,
            &mut Idle,
            &EpisodeConfig {
                max_steps: 20,
                settle_steps: 2,
            },
        );
        assert_eq!(ep.label(), Label::Failure);
        assert_eq!(ep.termination, Termination::StepLimit);
    }

    /// Task 0, init 0.
    fn task0_scene() -> Scene {
        let reg = TaskRegistry::load_default().unwrap();
        let t = &reg.tasks[0];
        build(
            &AssetLibrary::bundled(),
            &t.name,
            &t.problem,
            0,
            &SceneOptions::default(),
        )
        .unwrap()
    }

    #[test]
    fn a_nan_action_aborts_and_is_not_a_failure() {
        struct Nan;
        impl Actor for Nan {
            fn begin(&mut self, _: &Scene) -> Result<(), ActError> {
                Ok(())
            }
            fn act(&mut self, _: &mut Scene, _: usize) -> Result<Decision, ActError> {
                Ok(Decision::action([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
            }
        }
        let mut s = task0_scene();
        let ep = run_episode(&mut s, &mut Nan, &EpisodeConfig::default());
        assert_eq!(ep.label(), Label::Aborted);
    }
}
