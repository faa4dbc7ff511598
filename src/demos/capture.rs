//! One demonstration: the scripted expert in the episode loop, with both cameras rendered and
//! converted as the websocket client would send them at every control step.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::policy::{Image, PreprocessConfig};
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

/// The expert, rendering and recording what a policy would observe at every step. Without DART
/// noise the applied action is the expert's rounded to f32: exactly the stored `actions` row,
/// and exactly what a policy replying those values over the websocket would make the simulator
/// do. With it, the stored row is the expert's label and the applied action is noisy.
pub struct RecordingExpert {
    expert: ScriptedExpert,
    dart: Option<Dart>,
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
        dart: Option<Dart>,
    ) -> Option<Self> {
        let expert = crate::rollout::expert::for_scene(scene)?;
        let ooi = &scene.problem.obj_of_interest;
        let objects = [0, 1].map(|k| ooi.get(k).and_then(|n| scene.bodies.get(n)));
        Some(Self {
            expert,
            dart,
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
        self.frames.push(Frame {
            image: client_image(&f.agentview, &self.preprocess),
            wrist_image: client_image(&f.eye_in_hand, &self.preprocess),
            privileged_objects,
        });
        let label = ScriptedExpert::act(&mut self.expert, &scene.sim).map(|x| f64::from(x as f32));
        self.labels.push(label.map(|x| x as f32));
        let applied = match &mut self.dart {
            Some(d) => d.perturb(step, label).map(|x| f64::from(x as f32)),
            None => label,
        };
        Ok(Decision::action(applied))
    }
}

/// One step of a demonstration as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub frame: Frame,
    pub state: [f32; STATE_DIM],
    pub actions: [f32; ACTION_DIM],
}

/// A finished demonstration episode (successful or not).
#[derive(Debug, Clone, PartialEq)]
pub struct Demo {
    pub termination: crate::rollout::Termination,
    /// Control steps run.
    pub steps: usize,
    /// Kept rows (all steps, or the non-no-op ones).
    pub rows: Vec<Row>,
    /// Rows dropped as no-ops.
    pub noops_dropped: usize,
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
