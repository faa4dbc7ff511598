//! [`PolicyActor`]: drives a [`Policy`] (remote VLA or in-process) inside [`super::run_episode`].
//!
//! Per control step the actor builds the openpi LIBERO observation: on inference steps it
//! renders `agentview` and `eye_in_hand` and converts them as openpi's client does (see
//! [`super::cameras`]); the 8-D state is `sim.proprio()` (eef pos, eef axis-angle, two finger
//! qpos) and the prompt is the episode's. The [`ChunkedPolicy`] replans every k steps, so
//! images are rendered only at steps 0, k, 2k, … (earlier when a chunk is shorter than k);
//! on the other steps the buffered action is played and nothing is rendered.

use crate::policy::{
    ChunkedPolicy, Observation, Policy, PolicyConfig, PolicyError, PreprocessConfig,
};
use crate::scene::Scene;

use super::cameras::{AGENTVIEW, CameraConfig, Cameras, EYE_IN_HAND, client_image};
use super::{ActError, Actor, Decision, InferenceStamp};

/// A policy in the episode loop.
pub struct PolicyActor {
    policy: ChunkedPolicy,
    replan_every: usize,
    preprocess: PreprocessConfig,
    /// `None`: send no images (state and prompt only).
    camera_cfg: Option<CameraConfig>,
    cameras: Option<Cameras>,
    record_images: bool,
    prompt: String,
    next_inference: usize,
}

impl std::fmt::Debug for PolicyActor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyActor")
            .field("replan_every", &self.replan_every)
            .field("camera_cfg", &self.camera_cfg)
            .field("prompt", &self.prompt)
            .finish_non_exhaustive()
    }
}

impl PolicyActor {
    /// Wraps `policy`, replanning every [`PolicyConfig::replan_for`] steps and preprocessing images with
    /// `cfg.preprocess`. `cameras: None` sends no images. `record_images` returns the upright
    /// frames of each inference in [`InferenceStamp::frames`].
    pub fn new(
        policy: Box<dyn Policy>,
        cfg: &PolicyConfig,
        cameras: Option<CameraConfig>,
        record_images: bool,
    ) -> Self {
        let metadata = policy.metadata();
        let replan_every = cfg.replan_for(&metadata);
        let ensemble = cfg.ensemble_for(&metadata);
        Self {
            policy: ChunkedPolicy::new(policy, replan_every).with_ensemble(ensemble),
            replan_every,
            preprocess: cfg.preprocess,
            camera_cfg: cameras,
            cameras: None,
            record_images,
            prompt: String::new(),
            next_inference: 0,
        }
    }

    /// Starts an episode of `task` with instruction `prompt`.
    pub fn reset(&mut self, task: &str, prompt: &str) -> Result<(), PolicyError> {
        self.prompt = prompt.to_string();
        self.next_inference = 0;
        self.policy.reset(task, prompt)
    }

    /// The policy's metadata (openpi's metadata frame for remote policies).
    pub fn metadata(&self) -> serde_json::Value {
        self.policy.metadata()
    }
}

impl Actor for PolicyActor {
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError> {
        self.next_inference = 0;
        // The renderer is bound to this scene's model, so it is made per episode.
        self.cameras = match &self.camera_cfg {
            Some(c) => Some(Cameras::new(scene, c)?),
            None => None,
        };
        Ok(())
    }

    fn act(&mut self, scene: &mut Scene, step: usize) -> Result<Decision, ActError> {
        let infers = step >= self.next_inference;
        let mut obs = Observation {
            agentview: None,
            wrist: None,
            state: scene.sim.proprio(),
            prompt: self.prompt.clone(),
        };
        let mut frames = Vec::new();
        if infers && let Some(cams) = self.cameras.as_mut() {
            let f = cams.render(scene)?;
            obs.agentview = Some(client_image(&f.agentview, &self.preprocess));
            obs.wrist = Some(client_image(&f.eye_in_hand, &self.preprocess));
            if self.record_images {
                frames.push((AGENTVIEW.to_string(), f.agentview));
                frames.push((EYE_IN_HAND.to_string(), f.eye_in_hand));
            }
        }
        let out = self.policy.step(&obs)?;
        let mut decision = Decision::action(out.action.map(f64::from));
        if let Some(info) = out.inference {
            // ChunkedPolicy plays min(H, k) actions of each chunk.
            self.next_inference = step + info.chunk_len.min(self.replan_every);
            decision.hidden = info.hidden;
            decision.inference = Some(InferenceStamp {
                timing: info.timing,
                frames,
            });
        }
        Ok(decision)
    }
}
