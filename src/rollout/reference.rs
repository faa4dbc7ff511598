//! The embedded **reference policy**: a synthetic stand-in for a VLA, not a VLA.
//!
//! It is the privileged [`ScriptedExpert`] with imperfect, seeded perception whose errors
//! depend on what the cameras and the prompt show, so it succeeds often, fails sometimes, and
//! its failures leave traces in its hidden state. Everything is a pure function of the episode
//! seed, the rendered images, the proprio state and the prompt: same seed, same episode.
//!
//! **Perception.** After the settle steps it renders `agentview` and compares the image
//! statistics with the nominal scene ([`NOMINAL`]): mean brightness, mean colour (chroma of
//! the mean RGB), contrast (mean channel standard deviation) and the fraction of dark pixels
//! (luminance < [`DARK_LUMA`]; the two black bowls are the nominal dark blobs, distractors add
//! more). The visual shift is
//! `v = |Δbrightness|/40 + |Δchroma|/25 + |Δcontrast|/20 + max(0, Δdark)/0.02`
//! (each term after subtracting a dead band of one nominal spread). The estimated target-bowl
//! position is `truth + e` with `e ~ N(0, σ²)` per horizontal axis,
//! `σ = base_error_m · (1 + c · tanh(visual_gain · v / c))` with `c = visual_cap` (× `language_gain`
//! for a non-canonical prompt): σ grows linearly for small shifts and at most `1 + c` fold, so a
//! dark or garish scene makes it fail often but not always.
//! The hand then tracks the expert's reach plan offset by `e`: the grasp misses when `|e|` is
//! larger than the rim grasp tolerates (around a centimetre, less where obstacles crowd the
//! bowl: tasks 1, 3 and 6 fail most). During the lift the offset is ramped
//! out, so the carry is exact relative to wherever the bowl sits in the hand.
//!
//! **Language.** A prompt that is not the task's canonical prompt makes it pick the *other*
//! black bowl with probability `wrong_object_prob` (and scales σ by `language_gain`).
//!
//! **Hidden state.** At every inference (steps 0, k, 2k, …; k = `replan_every`) it emits
//! `h = tanh(W x)` with D = `hidden_dim` (256) and a fixed random projection
//! `W[d][f] ~ N(0, 1/F)` drawn from ChaCha8 seeded with [`PROJECTION_SEED`] (the same for every
//! episode and seed). The F = [`FEATURES`] features are, in order:
//! agentview 4×4 mean-luminance grid (16) and mean RGB (3), the same for `eye_in_hand`
//! (16 + 3), all centred (`v/255 − 0.5`), the 8-D proprio (positions relative to the table
//! centre at z 0.9), the gripper command, the finger opening ×25, and 1. It carries none of the
//! generator's failure causes (σ, the wrong-object flag, the visual shift, the expert's phase):
//! the reference policy is a cheap test fixture, and no README figure comes from it — the
//! default campaign runs the learned policy (`policy::learned`).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::policy::{Hidden, Image, Timing};
use crate::scene::Scene;
use crate::sim::Action;

use super::cameras::{AGENTVIEW, CameraConfig, Cameras, EYE_IN_HAND};
use super::expert::{self, ScriptedExpert};
use super::{ActError, Actor, Decision, InferenceStamp};

/// Luminance below which a pixel counts as dark (0–255).
pub const DARK_LUMA: f64 = 40.0;
/// Seed of the fixed hidden projection.
pub const PROJECTION_SEED: u64 = 0x5AFE_CA57_0000_0001;
/// Number of input features of the hidden projection.
pub const FEATURES: usize = 16 + 3 + 16 + 3 + 8 + 1 + 1 + 1;
/// Gripper-closed steps after which the perception offset is gone (ramped over the lift).
const OFFSET_RAMP_START: usize = 12;
const OFFSET_RAMP_END: usize = 32;

/// Image statistics of an agentview frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageStats {
    /// Mean of R, G, B (0–255).
    pub brightness: f64,
    /// Euclidean distance of the mean RGB from its grey projection (0–255).
    pub chroma: f64,
    /// Mean per-channel standard deviation (0–255).
    pub contrast: f64,
    /// Fraction of pixels with luminance < [`DARK_LUMA`].
    pub dark_fraction: f64,
}

/// Nominal agentview statistics (unperturbed bundled scenes, tasks 0–9, inits 0 and 5, 128 and
/// 256 px `fast`, after settling; measured with `safecast rollout --policy reference --json
/// --max-steps 1`, field `perception`), and the dead band of each statistic (about the spread
/// over those scenes).
pub const NOMINAL: (ImageStats, ImageStats) = (
    ImageStats {
        brightness: 132.3,
        chroma: 38.5,
        contrast: 77.4,
        dark_fraction: 0.10,
    },
    ImageStats {
        brightness: 4.0,
        chroma: 2.0,
        contrast: 1.5,
        dark_fraction: 0.015,
    },
);

impl ImageStats {
    /// Statistics of an RGB image.
    pub fn of(img: &Image) -> Self {
        let n = (img.rgb.len() / 3).max(1) as f64;
        let mut sum = [0f64; 3];
        let mut sq = [0f64; 3];
        let mut dark = 0usize;
        for px in img.rgb.chunks_exact(3) {
            let v = [f64::from(px[0]), f64::from(px[1]), f64::from(px[2])];
            for c in 0..3 {
                sum[c] += v[c];
                sq[c] += v[c] * v[c];
            }
            if 0.299 * v[0] + 0.587 * v[1] + 0.114 * v[2] < DARK_LUMA {
                dark += 1;
            }
        }
        let mean = sum.map(|s| s / n);
        let grey = (mean[0] + mean[1] + mean[2]) / 3.0;
        let chroma = mean.iter().map(|m| (m - grey).powi(2)).sum::<f64>().sqrt();
        let contrast = (0..3)
            .map(|c| (sq[c] / n - mean[c] * mean[c]).max(0.0).sqrt())
            .sum::<f64>()
            / 3.0;
        Self {
            brightness: grey,
            chroma,
            contrast,
            dark_fraction: dark as f64 / n,
        }
    }

    /// The visual shift `v` of these statistics from [`NOMINAL`] (0 for a nominal scene).
    pub fn shift(&self) -> f64 {
        let (nom, band) = NOMINAL;
        let dev = |x: f64, m: f64, b: f64| ((x - m).abs() - b).max(0.0);
        dev(self.brightness, nom.brightness, band.brightness) / 40.0
            + dev(self.chroma, nom.chroma, band.chroma) / 25.0
            + dev(self.contrast, nom.contrast, band.contrast) / 20.0
            + (self.dark_fraction - nom.dark_fraction - band.dark_fraction).max(0.0) / 0.02
    }
}

/// Settings of the reference policy.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceConfig {
    /// Mixed into every episode's perception seed.
    pub seed: u64,
    /// Inference (hidden state) period in steps.
    pub replan_every: usize,
    /// Hidden state size D.
    pub hidden_dim: usize,
    /// Render settings of the perception image.
    pub cameras: CameraConfig,
    /// Return the frames of each inference for recording.
    pub record_images: bool,
    /// σ of the bowl estimate in a nominal scene (m, per horizontal axis).
    pub base_error_m: f64,
    /// Growth of σ per unit of visual shift (for small shifts).
    pub visual_gain: f64,
    /// Largest growth of σ from visual shift: σ ≤ `base_error_m · (1 + visual_cap)`.
    pub visual_cap: f64,
    /// σ factor for a non-canonical prompt.
    pub language_gain: f64,
    /// Chance of targeting the other bowl for a non-canonical prompt.
    pub wrong_object_prob: f64,
}

impl Default for ReferenceConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            replan_every: crate::policy::DEFAULT_REPLAN_EVERY,
            hidden_dim: 256,
            cameras: CameraConfig::default(),
            record_images: false,
            base_error_m: 0.007,
            visual_gain: 1.0,
            visual_cap: 1.5,
            language_gain: 1.5,
            wrong_object_prob: 0.35,
        }
    }
}

/// What the reference policy perceived at the start of an episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Perception {
    /// Mean grey level of the agentview image, 0–255.
    pub brightness: f64,
    /// Chroma of its mean RGB, 0–255 scale.
    pub chroma: f64,
    /// Contrast: mean channel standard deviation, 0–255 scale.
    pub contrast: f64,
    /// Fraction of pixels darker than [`DARK_LUMA`].
    pub dark_fraction: f64,
    /// The visual shift `v` from the nominal scene (module docs).
    pub visual_shift: f64,
    /// The prompt is the task's canonical prompt.
    pub canonical_prompt: bool,
    /// σ of the bowl estimate per horizontal axis, metres.
    pub sigma_m: f64,
    /// The drawn estimate error `e` (x, y), metres.
    pub error_m: [f64; 2],
    /// The policy went for the other black bowl.
    pub wrong_object: bool,
}

/// The reference actor (see the module docs).
pub struct ReferenceActor {
    cfg: ReferenceConfig,
    canonical: bool,
    episode_seed: u64,
    /// `hidden_dim × FEATURES`, row-major.
    projection: Vec<f32>,
    cameras: Option<Cameras>,
    expert: Option<ScriptedExpert>,
    perception: Option<Perception>,
    closed_steps: usize,
    released: bool,
    last_gripper: f64,
}

impl std::fmt::Debug for ReferenceActor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceActor")
            .field("cfg", &self.cfg)
            .field("perception", &self.perception)
            .finish_non_exhaustive()
    }
}

/// The fixed hidden projection, `dim × FEATURES` row-major.
pub fn projection(dim: usize) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(PROJECTION_SEED);
    let scale = 1.0 / (FEATURES as f64).sqrt();
    (0..dim * FEATURES)
        .map(|_| {
            let z: f64 = StandardNormal.sample(&mut rng);
            (z * scale * 2.0) as f32
        })
        .collect()
}

/// 4×4 grid of mean luminance (centred, /255) and the centred mean RGB.
fn pooled(img: &Image, out: &mut Vec<f64>) {
    let (w, h) = (img.width as usize, img.height as usize);
    let mut cells = [0f64; 16];
    let mut counts = [0usize; 16];
    let mut rgb = [0f64; 3];
    if w > 0 && h > 0 && img.is_consistent() {
        for y in 0..h {
            for x in 0..w {
                let p = &img.rgb[(y * w + x) * 3..][..3];
                let l = 0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2]);
                let c = (y * 4 / h) * 4 + x * 4 / w;
                cells[c] += l;
                counts[c] += 1;
                for k in 0..3 {
                    rgb[k] += f64::from(p[k]);
                }
            }
        }
    }
    for (s, n) in cells.iter().zip(counts) {
        out.push(s / n.max(1) as f64 / 255.0 - 0.5);
    }
    let n = (w * h).max(1) as f64;
    for v in rgb {
        out.push(v / n / 255.0 - 0.5);
    }
}

impl ReferenceActor {
    /// An actor for one episode: `canonical_prompt` is the task's prompt, `prompt` the one
    /// given, `episode_seed` the scene seed (mixed with `cfg.seed`).
    pub fn new(
        cfg: ReferenceConfig,
        canonical_prompt: &str,
        prompt: &str,
        episode_seed: u64,
    ) -> Self {
        let norm = |s: &str| {
            s.split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
                .to_lowercase()
        };
        let projection = projection(cfg.hidden_dim);
        Self {
            canonical: norm(canonical_prompt) == norm(prompt),
            episode_seed: episode_seed ^ cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15),
            projection,
            cfg,
            cameras: None,
            expert: None,
            perception: None,
            closed_steps: 0,
            released: false,
            last_gripper: -1.0,
        }
    }

    /// What the policy says about itself (stored as the rollout's policy metadata).
    pub fn metadata(&self) -> serde_json::Value {
        serde_json::json!({
            "policy": "reference",
            "kind": "synthetic stand-in (privileged scripted expert with seeded, image- and prompt-dependent perception error); not a VLA",
            "seed": self.cfg.seed,
            "hidden_dim": self.cfg.hidden_dim,
            "replan_every": self.cfg.replan_every,
            "base_error_m": self.cfg.base_error_m,
            "visual_gain": self.cfg.visual_gain,
            "visual_cap": self.cfg.visual_cap,
            "language_gain": self.cfg.language_gain,
            "wrong_object_prob": self.cfg.wrong_object_prob,
            "image_size_px": self.cfg.cameras.size_px,
        })
    }

    /// The perception of the current episode (after `begin`).
    pub fn perception(&self) -> Option<&Perception> {
        self.perception.as_ref()
    }

    fn offset_weight(&self) -> f64 {
        if self.closed_steps <= OFFSET_RAMP_START {
            1.0
        } else if self.closed_steps >= OFFSET_RAMP_END {
            0.0
        } else {
            1.0 - (self.closed_steps - OFFSET_RAMP_START) as f64
                / (OFFSET_RAMP_END - OFFSET_RAMP_START) as f64
        }
    }

    fn hidden(&self, scene: &Scene, agentview: &Image, wrist: &Image) -> Hidden {
        let mut x = Vec::with_capacity(FEATURES);
        pooled(agentview, &mut x);
        pooled(wrist, &mut x);
        let s = scene.sim.proprio();
        let rel = [f64::from(s[0]), f64::from(s[1]), f64::from(s[2]) - 0.9];
        x.extend(rel);
        x.extend(s[3..].iter().map(|&v| f64::from(v)));
        // Only what a policy could observe or has just commanded: no phase, noise level,
        // wrong-object flag or visual shift (the generator's own failure causes).
        let f = scene.sim.finger_qpos();
        x.push(self.last_gripper);
        x.push((f[0] + f[1]).abs() * 25.0);
        x.push(1.0);
        let data = self
            .projection
            .chunks_exact(FEATURES)
            .map(|row| {
                let z: f64 = row.iter().zip(&x).map(|(w, v)| f64::from(*w) * v).sum();
                z.tanh() as f32
            })
            .collect();
        Hidden {
            shape: vec![self.cfg.hidden_dim],
            data,
        }
    }
}

/// The other object of the same type as `target` among the problem's objects, if any.
fn other_of_same_type(scene: &Scene, target: &str) -> Option<usize> {
    let objects = &scene.problem.objects;
    let kind = &objects.iter().find(|d| d.name == target)?.type_name;
    let other = objects
        .iter()
        .find(|d| &d.type_name == kind && d.name != target)?;
    scene.bodies.get(&other.name)
}

impl ReferenceActor {
    /// Perceives the scene from the first agentview frame: draws the estimate error and,
    /// for a non-canonical prompt, maybe the wrong bowl.
    fn perceive(&mut self, scene: &Scene, agentview: &Image) -> Result<(), ActError> {
        let stats = ImageStats::of(agentview);
        let v = stats.shift();
        let mut rng = ChaCha8Rng::seed_from_u64(self.episode_seed);
        let cap = self.cfg.visual_cap.max(f64::MIN_POSITIVE);
        let mut sigma =
            self.cfg.base_error_m * (1.0 + cap * (self.cfg.visual_gain * v / cap).tanh());
        let mut wrong = false;
        if !self.canonical {
            sigma *= self.cfg.language_gain;
            wrong = rng.gen_bool(self.cfg.wrong_object_prob.clamp(0.0, 1.0));
        }
        let ex: f64 = StandardNormal.sample(&mut rng);
        let ey: f64 = StandardNormal.sample(&mut rng);
        let mut expert = expert::for_scene(scene).ok_or_else(|| {
            ActError::Render("the task needs two objects of interest (bowl, plate)".into())
        })?;
        if wrong {
            let target = scene
                .problem
                .obj_of_interest
                .first()
                .cloned()
                .unwrap_or_default();
            let plate = scene
                .problem
                .obj_of_interest
                .get(1)
                .and_then(|n| scene.bodies.get(n));
            match (other_of_same_type(scene, &target), plate) {
                (Some(other), Some(plate)) => {
                    let p = scene.sim.body_pos_m(other);
                    let axis = expert::choose_axis([p.x, p.y], &[], None);
                    expert = ScriptedExpert::new(other, plate, axis);
                }
                _ => wrong = false,
            }
        }
        self.perception = Some(Perception {
            brightness: stats.brightness,
            chroma: stats.chroma,
            contrast: stats.contrast,
            dark_fraction: stats.dark_fraction,
            visual_shift: v,
            canonical_prompt: self.canonical,
            sigma_m: sigma,
            error_m: [sigma * ex, sigma * ey],
            wrong_object: wrong,
        });
        self.expert = Some(expert);
        Ok(())
    }
}

impl Actor for ReferenceActor {
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError> {
        // The renderer is bound to this scene's model; perception happens on the first frame.
        self.cameras = Some(Cameras::new(scene, &self.cfg.cameras)?);
        self.expert = None;
        self.perception = None;
        self.closed_steps = 0;
        self.released = false;
        self.last_gripper = -1.0;
        Ok(())
    }

    fn act(&mut self, scene: &mut Scene, step: usize) -> Result<Decision, ActError> {
        let k = self.cfg.replan_every.max(1);
        let mut stamp = None;
        let mut hidden = None;
        if step.is_multiple_of(k) {
            let t0 = std::time::Instant::now();
            let cams = self
                .cameras
                .as_mut()
                .ok_or_else(|| ActError::Render("act before begin".into()))?;
            let f = cams.render(scene)?;
            if self.perception.is_none() {
                self.perceive(scene, &f.agentview)?;
            }
            hidden = Some(self.hidden(scene, &f.agentview, &f.eye_in_hand));
            let frames = if self.cfg.record_images {
                vec![
                    (AGENTVIEW.to_string(), f.agentview),
                    (EYE_IN_HAND.to_string(), f.eye_in_hand),
                ]
            } else {
                Vec::new()
            };
            stamp = Some(InferenceStamp {
                timing: Timing {
                    infer_ms: t0.elapsed().as_secs_f64() * 1e3,
                    server_ms: None,
                },
                frames,
            });
        }
        let w = self.offset_weight();
        let shift_m = match &self.perception {
            Some(p) if w > 0.0 => nalgebra::Vector3::new(p.error_m[0], p.error_m[1], 0.0) * w,
            _ => nalgebra::Vector3::zeros(),
        };
        let expert = self
            .expert
            .as_mut()
            .ok_or_else(|| ActError::Render("act before begin".into()))?;
        // The expert servoes to the plan as it perceives it: shifted by w·e.
        let a: Action = expert.act_shifted(&scene.sim, shift_m);
        let g = a[6];
        if g > 0.5 {
            self.closed_steps += 1;
        } else if self.closed_steps > 0 && g < -0.5 {
            self.released = true;
        }
        self.last_gripper = g;
        Ok(Decision {
            action: a,
            hidden,
            inference: stamp,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat(rgb: [u8; 3], dark_every: usize) -> Image {
        let n = 64 * 64;
        let mut data = Vec::with_capacity(n * 3);
        for i in 0..n {
            if dark_every > 0 && i % dark_every == 0 {
                data.extend_from_slice(&[5, 5, 5]);
            } else {
                data.extend_from_slice(&rgb);
            }
        }
        Image {
            width: 64,
            height: 64,
            rgb: data,
        }
    }

    #[test]
    fn visual_shift_grows_with_lighting_colour_and_dark_blobs() {
        let nom = NOMINAL.0;
        let at_nominal = ImageStats {
            brightness: nom.brightness + 1.0,
            ..nom
        };
        assert_eq!(at_nominal.shift(), 0.0);
        let dim = ImageStats {
            brightness: nom.brightness - 44.0,
            ..nom
        };
        assert!((dim.shift() - 1.0).abs() < 1e-9);
        let cluttered = ImageStats {
            dark_fraction: nom.dark_fraction + 0.055,
            ..nom
        };
        assert!((cluttered.shift() - 2.0).abs() < 1e-9);
        // Statistics of real pixels: a red flat image has a large chroma, dark pixels count.
        let red = ImageStats::of(&flat([200, 40, 40], 0));
        assert!(red.chroma > 70.0 && red.dark_fraction == 0.0);
        let spotted = ImageStats::of(&flat([120, 120, 120], 4));
        assert!((spotted.dark_fraction - 0.25).abs() < 1e-9);
        assert!(spotted.contrast > 40.0);
    }

    #[test]
    fn the_projection_is_fixed_and_the_prompt_check_ignores_case_and_spacing() {
        assert_eq!(projection(8), projection(8));
        assert_eq!(projection(256).len(), 256 * FEATURES);
        let a = ReferenceActor::new(
            ReferenceConfig::default(),
            "Pick up  the bowl",
            "pick up the bowl",
            1,
        );
        assert!(a.canonical);
        let b = ReferenceActor::new(
            ReferenceConfig::default(),
            "pick up the bowl",
            "lift the bowl",
            1,
        );
        assert!(!b.canonical);
        assert_eq!(a.metadata()["hidden_dim"], 256);
    }
}
