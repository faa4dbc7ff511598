//! One demonstration: the scripted expert in the episode loop, with both cameras rendered and
//! converted as the websocket client would send them at every control step.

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

/// The expert, rendering and recording what a policy would observe at every step. The applied
/// action is the expert's rounded to f32: exactly the stored `actions` row, and exactly what a
/// policy replying those values over the websocket would make the simulator do.
pub struct RecordingExpert {
    expert: ScriptedExpert,
    camera_cfg: CameraConfig,
    preprocess: PreprocessConfig,
    cameras: Option<Cameras>,
    objects: [Option<usize>; 2],
    /// One per `act` call, in step order.
    pub frames: Vec<Frame>,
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
    ) -> Option<Self> {
        let expert = crate::rollout::expert::for_scene(scene)?;
        let ooi = &scene.problem.obj_of_interest;
        let objects = [0, 1].map(|k| ooi.get(k).and_then(|n| scene.bodies.get(n)));
        Some(Self {
            expert,
            camera_cfg,
            preprocess,
            cameras: None,
            objects,
            frames: Vec::new(),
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
        Ok(())
    }

    fn act(&mut self, scene: &mut Scene, _step: usize) -> Result<Decision, ActError> {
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
        let a = ScriptedExpert::act(&mut self.expert, &scene.sim);
        Ok(Decision::action(a.map(|x| f64::from(x as f32))))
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
    for (step, frame) in ep.trace.iter().zip(actor.frames) {
        let actions = step.action.map(|a| a as f32);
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
