//! One demonstration: the scripted expert in the episode loop, with both cameras rendered and
//! converted as the websocket client would send them at every control step.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::policy::{ChunkedPolicy, Image, Observation, Policy, PolicyError, PreprocessConfig};
use crate::rollout::cameras::{CameraConfig, Cameras, client_image};
use crate::rollout::{ActError, Actor, Decision, EpisodeConfig, ScriptedExpert, run_episode};
use crate::scene::Scene;

use super::lerobot::{ACTION_DIM, EpisodeStats, PRIVILEGED_DIM, STATE_DIM, is_noop};

/// What the client would send at one step, before the action.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// `observation/image`: agentview after the client's orientation (no resize).
    pub image: Image,
    /// `observation/wrist_image`.
    pub wrist_image: Image,
    /// World xyz (m) of the object to move, then of the receptacle.
    pub privileged_objects: [f32; PRIVILEGED_DIM],
}

/// DART noise (Laskey et al., 2017): the applied action is the expert's plus Gaussian noise on
/// the six motion dimensions, held for [`DART_HOLD_STEPS`] steps like an error a policy plays
/// open-loop through its chunk; the stored label stays the expert's clean action at the state
/// the noise led to. The demonstrations then show the expert recovering from small errors.
#[derive(Debug, Clone)]
pub struct Dart {
    sigma: f64,
    rng: ChaCha8Rng,
    held: [f64; 6],
}

/// Steps one DART draw is held for (the rollout's replan interval).
pub const DART_HOLD_STEPS: usize = 5;

impl Dart {
    /// Noise of standard deviation `sigma` (action units, where 1 is the largest step), seeded.
    pub fn new(sigma: f64, seed: u64) -> Option<Self> {
        (sigma > 0.0).then(|| Self {
            sigma,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xDA27_0000_0000_0000),
            held: [0.0; 6],
        })
    }

    fn perturb(&mut self, step: usize, action: [f64; 7]) -> [f64; 7] {
        if step.is_multiple_of(DART_HOLD_STEPS) {
            // `sigma` is checked finite and positive by the plan, so this cannot fail.
            if let Ok(n) = Normal::new(0.0, self.sigma) {
                for h in &mut self.held {
                    *h = n.sample(&mut self.rng);
                }
            }
        }
        let mut out = action;
        for (a, h) in out.iter_mut().zip(self.held) {
            *a = (*a + h).clamp(-1.0, 1.0);
        }
        out
    }
}

/// DAgger (Ross et al., 2011): a learner drives the episode, the expert labels every state it
/// leads to. At each chunk boundary one draw decides who plays the next `replan_every` steps:
/// the expert with probability `beta`, else the learner (inferred on exactly the frames stored
/// for training). The stored label is always the expert's action at the visited state, so the
/// data show the expert recovering from the learner's own mistakes.
///
/// With a temporal-ensemble decay the learner runs as it is deployed: a [`ChunkedPolicy`]
/// that infers every `replan_every` steps, all through the episode, and plays the ensembled
/// action of its chunks; the expert's segments override what it plays, not what it predicts.
/// Without one, each learner segment plays the first `replan_every` actions of one chunk.
pub struct Dagger {
    learner: Learner,
    beta: f64,
    replan_every: usize,
    rng: ChaCha8Rng,
    plan: Vec<[f32; 7]>,
    /// Ensembled: the expert plays the current segment.
    expert_segment: bool,
    task: String,
    prompt: String,
}

/// How the DAgger learner's chunks are played.
enum Learner {
    /// One chunk per learner segment, its first `replan_every` actions.
    Chunks(Box<dyn Policy>),
    /// Temporal ensembling, inferring every `replan_every` steps whoever plays.
    Ensembled(Box<ChunkedPolicy>),
}

impl std::fmt::Debug for Dagger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dagger")
            .field("beta", &self.beta)
            .field("replan_every", &self.replan_every)
            .field("ensembled", &matches!(self.learner, Learner::Ensembled(_)))
            .finish_non_exhaustive()
    }
}

impl Dagger {
    /// A learner sharing control with the expert (`beta` in [0, 1] is the expert's share),
    /// seeded; the learner is reset with `task` and `prompt` (what it is told). `ensemble` is
    /// the temporal-ensemble decay the learner is played with (`None`: chunks as they come).
    pub fn new(
        beta: f64,
        (replan_every, ensemble): (usize, Option<f32>),
        learner: Box<dyn Policy>,
        (task, prompt): (&str, &str),
        seed: u64,
    ) -> Self {
        let replan_every = replan_every.max(1);
        let learner = match ensemble {
            Some(m) => Learner::Ensembled(Box::new(
                ChunkedPolicy::new(learner, replan_every).with_ensemble(Some(m)),
            )),
            None => Learner::Chunks(learner),
        };
        Self {
            learner,
            beta: beta.clamp(0.0, 1.0),
            replan_every,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xDA66_E200_0000_0000),
            plan: Vec::new(),
            expert_segment: false,
            task: task.to_string(),
            prompt: prompt.to_string(),
        }
    }

    fn begin(&mut self) -> Result<(), PolicyError> {
        self.plan.clear();
        self.expert_segment = false;
        match &mut self.learner {
            Learner::Chunks(p) => p.reset(&self.task, &self.prompt),
            Learner::Ensembled(c) => c.reset(&self.task, &self.prompt),
        }
    }

    fn applied(
        &mut self,
        step: usize,
        frame: &Frame,
        state: [f32; 8],
        label: [f64; 7],
    ) -> Result<[f64; 7], ActError> {
        let boundary = step.is_multiple_of(self.replan_every);
        let action = match &mut self.learner {
            Learner::Chunks(p) => {
                if boundary {
                    self.plan.clear();
                    if !self.rng.gen_bool(self.beta) {
                        let inf = p.infer(&observation(frame, state, &self.prompt))?;
                        self.plan = inf.actions.into_iter().take(self.replan_every).collect();
                        self.plan.reverse();
                    }
                }
                self.plan.pop()
            }
            Learner::Ensembled(c) => {
                if boundary {
                    self.expert_segment = self.rng.gen_bool(self.beta);
                }
                let played = c.step(&observation(frame, state, &self.prompt))?.action;
                (!self.expert_segment).then_some(played)
            }
        };
        match action {
            Some(a) if a.iter().all(|v| v.is_finite()) => {
                Ok(a.map(|v| f64::from(v).clamp(-1.0, 1.0)))
            }
            Some(a) => Err(ActError::Policy(PolicyError::InProcess {
                name: "dagger learner".into(),
                detail: format!("action {a:?} is not finite"),
            })),
            None => Ok(label),
        }
    }
}

/// What the learner is shown at a step: the stored frame, the state and the prompt.
fn observation(frame: &Frame, state: [f32; 8], prompt: &str) -> Observation {
    Observation {
        agentview: Some(frame.image.clone()),
        wrist: Some(frame.wrist_image.clone()),
        state,
        prompt: prompt.to_string(),
    }
}

/// Who moves the robot while the expert labels.
#[derive(Debug)]
pub enum Driver {
    /// The expert itself.
    Expert,
    /// The expert with DART noise.
    Dart(Box<Dart>),
    /// A learner, with the expert taking some chunks (DAgger).
    Dagger(Box<Dagger>),
}

impl Driver {
    /// DART noise when `sigma` > 0, else the plain expert.
    pub fn dart(sigma: f64, seed: u64) -> Self {
        Dart::new(sigma, seed).map_or(Driver::Expert, |d| Driver::Dart(Box::new(d)))
    }
}

/// The expert, rendering and recording what a policy would observe at every step. Without DART
/// noise the applied action is the expert's rounded to f32: exactly the stored `actions` row,
/// and exactly what a policy replying those values over the websocket would make the simulator
/// do. With it, the stored row is the expert's label and the applied action is noisy.
pub struct RecordingExpert {
    expert: ScriptedExpert,
    driver: Driver,
    camera_cfg: CameraConfig,
    preprocess: PreprocessConfig,
    cameras: Option<Cameras>,
    objects: [Option<usize>; 2],
    /// One per `act` call, in step order.
    pub frames: Vec<Frame>,
    /// The expert's action (the label) of each step, as f32.
    pub labels: Vec<[f32; ACTION_DIM]>,
}

impl std::fmt::Debug for RecordingExpert {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingExpert")
            .field("camera_cfg", &self.camera_cfg)
            .field("frames", &self.frames.len())
            .finish_non_exhaustive()
    }
}

impl RecordingExpert {
    /// The expert of `scene` (`None` when the task has no object-to-move and receptacle).
    pub fn for_scene(
        scene: &Scene,
        camera_cfg: CameraConfig,
        preprocess: PreprocessConfig,
        driver: Driver,
    ) -> Option<Self> {
        let mut expert = crate::rollout::expert::for_scene(scene)?;
        if matches!(driver, Driver::Dagger(_)) {
            expert = expert.recovering();
        }
        let ooi = &scene.problem.obj_of_interest;
        let objects = [0, 1].map(|k| ooi.get(k).and_then(|n| scene.bodies.get(n)));
        Some(Self {
            expert,
            driver,
            camera_cfg,
            preprocess,
            cameras: None,
            objects,
            frames: Vec::new(),
            labels: Vec::new(),
        })
    }

    fn privileged(&self, scene: &Scene) -> [f32; PRIVILEGED_DIM] {
        let mut out = [f32::NAN; PRIVILEGED_DIM];
        for (k, body) in self.objects.iter().enumerate() {
            if let Some(b) = body {
                let p = scene.sim.body_pos_m(*b);
                out[3 * k] = p.x as f32;
                out[3 * k + 1] = p.y as f32;
                out[3 * k + 2] = p.z as f32;
            }
        }
        out
    }
}

impl Actor for RecordingExpert {
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError> {
        self.cameras = Some(Cameras::new(scene, &self.camera_cfg)?);
        if let Driver::Dagger(d) = &mut self.driver {
            d.begin()?;
        }
        self.frames.clear();
        self.labels.clear();
        Ok(())
    }

    fn act(&mut self, scene: &mut Scene, step: usize) -> Result<Decision, ActError> {
        let privileged_objects = self.privileged(scene);
        let cams = self
            .cameras
            .as_mut()
            .ok_or_else(|| ActError::Render("cameras used before begin".into()))?;
        let f = cams.render(scene)?;
        let frame = Frame {
            image: client_image(&f.agentview, &self.preprocess),
            wrist_image: client_image(&f.eye_in_hand, &self.preprocess),
            privileged_objects,
        };
        let label = ScriptedExpert::act(&mut self.expert, &scene.sim).map(|x| f64::from(x as f32));
        let applied = match &mut self.driver {
            Driver::Expert => label,
            Driver::Dart(d) => d.perturb(step, label).map(|x| f64::from(x as f32)),
            Driver::Dagger(d) => d.applied(step, &frame, scene.sim.proprio(), label)?,
        };
        self.frames.push(frame);
        self.labels.push(label.map(|x| x as f32));
        Ok(Decision::action(applied))
    }
}

/// One step of a demonstration as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// What the client would send at this step.
    pub frame: Frame,
    /// The 8-D `observation/state`.
    pub state: [f32; STATE_DIM],
    /// The action applied.
    pub actions: [f32; ACTION_DIM],
}

/// A finished demonstration episode (successful or not).
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    /// How the episode ended.
    pub termination: crate::rollout::Termination,
    /// Control steps run.
    pub steps: usize,
    /// Kept rows (all steps, or the non-no-op ones).
    pub rows: Vec<Row>,
    /// Rows dropped as no-ops.
    pub noops_dropped: usize,
    /// Wall time, seconds.
    pub wall_secs: f64,
}

/// Runs the expert on `scene` and collects its rows (`skip_noops` drops OpenVLA's no-ops).
pub fn record(
    scene: &mut Scene,
    mut actor: RecordingExpert,
    episode: &EpisodeConfig,
    skip_noops: bool,
) -> Demo {
    let ep = run_episode(scene, &mut actor, episode);
    let mut rows = Vec::with_capacity(ep.trace.len());
    let mut noops_dropped = 0;
    let mut prev: Option<[f32; ACTION_DIM]> = None;
    for ((step, frame), actions) in ep.trace.iter().zip(actor.frames).zip(actor.labels) {
        if skip_noops && is_noop(&actions, prev.as_ref()) {
            noops_dropped += 1;
            continue;
        }
        prev = Some(actions);
        rows.push(Row {
            frame,
            state: step.proprio,
            actions,
        });
    }
    Demo {
        termination: ep.termination,
        steps: ep.steps,
        rows,
        noops_dropped,
        wall_secs: ep.wall_secs,
    }
}

/// Statistics of a demonstration's rows.
pub fn stats(rows: &[Row]) -> EpisodeStats {
    let px = rows
        .first()
        .map(|r| u64::from(r.frame.image.width) * u64::from(r.frame.image.height))
        .unwrap_or(0);
    let mut s = EpisodeStats::new(px, true);
    for r in rows {
        s.push_image(0, &r.frame.image.rgb);
        s.push_image(1, &r.frame.wrist_image.rgb);
        s.vectors[0].push(&r.state.map(f64::from));
        s.vectors[1].push(&r.actions.map(f64::from));
        s.vectors[2].push(&r.frame.privileged_objects.map(f64::from));
    }
    s
}
