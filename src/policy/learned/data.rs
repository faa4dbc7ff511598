//! Training data in memory: demonstration episodes at the network's input side, the
//! normalisation statistics, and batches made from them.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::augment::{AugmentConfig, sample_seed};
use super::features::{
    STATE_FEATURES, SmallImage, prompt_features, state_features, write_patches, write_unit_patches,
};
use super::model::{AUX_DIM, NetInput, NetShape};

/// One demonstration step.
#[derive(Debug, Clone)]
pub struct DemoFrame {
    /// The agentview image at the network's input size.
    pub agent: SmallImage,
    /// The wrist image at the network's input size.
    pub wrist: SmallImage,
    /// The 8-D `observation/state`.
    pub state: [f32; 8],
    /// The action applied at this step.
    pub action: [f32; 7],
    /// Auxiliary target: xyz of the object to move and of the receptacle (privileged; only a
    /// training target, never an input).
    pub aux: [f32; AUX_DIM],
}

/// One demonstration episode.
#[derive(Debug, Clone)]
pub struct DemoEpisode {
    /// The instruction.
    pub prompt: String,
    /// The steps, in order.
    pub frames: Vec<DemoFrame>,
}

/// Mean and standard deviation per dimension.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stats {
    /// Per-dimension mean.
    pub mean: Vec<f32>,
    /// Per-dimension standard deviation.
    pub std: Vec<f32>,
}

impl Stats {
    fn of<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize) -> Self {
        let mut sum = vec![0f64; dim];
        let mut sq = vec![0f64; dim];
        let mut n = 0f64;
        for r in rows {
            for (k, &x) in r.iter().enumerate().take(dim) {
                sum[k] += f64::from(x);
                sq[k] += f64::from(x) * f64::from(x);
            }
            n += 1.0;
        }
        let n = n.max(1.0);
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let std = sq
            .iter()
            .zip(&mean)
            .map(|(s, m)| ((s / n - m * m).max(0.0).sqrt().max(1e-3)) as f32)
            .collect();
        Self {
            mean: mean.into_iter().map(|m| m as f32).collect(),
            std,
        }
    }

    /// `(x − mean) / std`.
    pub fn normalise(&self, x: &[f32], out: &mut Vec<f32>) {
        for (k, &v) in x.iter().enumerate() {
            out.push((v - self.mean[k]) / self.std[k]);
        }
    }

    /// `x · std + mean`.
    pub fn denormalise(&self, x: f32, k: usize) -> f32 {
        x * self.std[k] + self.mean[k]
    }

    /// True when both vectors have `dim` finite entries and every std is positive.
    pub fn is_valid(&self, dim: usize) -> bool {
        self.mean.len() == dim
            && self.std.len() == dim
            && self.mean.iter().all(|v| v.is_finite())
            && self.std.iter().all(|v| v.is_finite() && *v > 0.0)
    }
}

/// Normalisation of the network's numeric inputs and outputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normaliser {
    /// Statistics of the state features.
    pub state: Stats,
    /// Statistics of the actions.
    pub action: Stats,
    /// Statistics of the auxiliary targets.
    pub aux: Stats,
}

impl Normaliser {
    /// Statistics over every frame of `episodes`; with `actions` false the action block is
    /// the identity (mean 0, std 1).
    pub fn fit(episodes: &[DemoEpisode], actions: bool) -> Self {
        let frames = || episodes.iter().flat_map(|e| e.frames.iter());
        let states: Vec<[f32; STATE_FEATURES]> =
            frames().map(|f| state_features(&f.state)).collect();
        Self {
            state: Stats::of(states.iter().map(|s| s.as_slice()), STATE_FEATURES),
            action: if actions {
                Stats::of(frames().map(|f| f.action.as_slice()), 7)
            } else {
                Stats {
                    mean: vec![0.0; 7],
                    std: vec![1.0; 7],
                }
            },
            aux: Stats::of(frames().map(|f| f.aux.as_slice()), AUX_DIM),
        }
    }

    /// True when every block has the right width and finite numbers.
    pub fn is_valid(&self) -> bool {
        self.state.is_valid(STATE_FEATURES) && self.action.is_valid(7) && self.aux.is_valid(AUX_DIM)
    }
}

/// A sample: frame `frame` of episode `episode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleRef {
    /// Index into the episodes.
    pub episode: usize,
    /// Index into that episode's frames.
    pub frame: usize,
}

/// A batch: network inputs and the normalised targets.
#[derive(Debug)]
pub struct Batch {
    /// Network inputs.
    pub input: NetInput,
    /// `[B, H·7]`.
    pub actions: Tensor,
    /// `[B, 6]`.
    pub aux: Tensor,
}

/// Network inputs of observations: `(agent, wrist, state, prompt features)` per row.
pub fn net_input(
    shape: &NetShape,
    norm: &Normaliser,
    rows: &[(&SmallImage, &SmallImage, [f32; 8], &[f32])],
    shifts: &[[i32; 4]],
) -> candle_core::Result<NetInput> {
    let mut parts = InputParts::with_capacity(shape, rows.len());
    for (i, (a, w, s, p)) in rows.iter().enumerate() {
        let sh = shifts.get(i).copied().unwrap_or([0; 4]);
        write_patches(a, shape.patch_px, sh[0], sh[1], &mut parts.agent);
        write_patches(w, shape.patch_px, sh[2], sh[3], &mut parts.wrist);
        parts.push_state_and_prompt(norm, s, p);
    }
    parts.into_input(shape, rows.len())
}

/// The flat buffers a [`NetInput`] is made of, filled row by row.
struct InputParts {
    agent: Vec<f32>,
    wrist: Vec<f32>,
    state: Vec<f32>,
    prompt: Vec<f32>,
}

impl InputParts {
    fn with_capacity(shape: &NetShape, b: usize) -> Self {
        let per = shape.tokens() * shape.patch_len();
        Self {
            agent: Vec::with_capacity(b * per),
            wrist: Vec::with_capacity(b * per),
            state: Vec::with_capacity(b * STATE_FEATURES),
            prompt: Vec::with_capacity(b * shape.prompt_buckets),
        }
    }

    fn push_state_and_prompt(&mut self, norm: &Normaliser, state: &[f32; 8], prompt: &[f32]) {
        norm.state
            .normalise(&state_features(state), &mut self.state);
        self.prompt.extend_from_slice(prompt);
    }

    fn into_input(self, shape: &NetShape, b: usize) -> candle_core::Result<NetInput> {
        let dev = Device::Cpu;
        let rows_t = b * shape.tokens();
        Ok(NetInput {
            patches: [
                Tensor::from_vec(self.agent, (rows_t, shape.patch_len()), &dev)?,
                Tensor::from_vec(self.wrist, (rows_t, shape.patch_len()), &dev)?,
            ],
            prompt: Tensor::from_vec(self.prompt, (b, shape.prompt_buckets), &dev)?,
            state: Tensor::from_vec(self.state, (b, STATE_FEATURES), &dev)?,
        })
    }
}

/// openpi's augmentation of one training batch: the transforms and what seeds each sample's
/// draw (the training seed and the epoch; the sample itself adds its episode and frame).
#[derive(Debug, Clone, Copy)]
pub struct BatchAugment<'a> {
    /// The transforms.
    pub config: &'a AugmentConfig,
    /// The training seed.
    pub seed: u64,
    /// The epoch.
    pub epoch: usize,
    /// No random draw: every agentview image gets the evaluation view
    /// ([`AugmentConfig::eval_view`]) and the wrist image nothing (the held-out loss).
    pub eval: bool,
}

/// Network inputs of training samples augmented per sample (the agentview camera gets the
/// crop, rotation and colour jitter, the wrist camera the colour jitter only), then shifted.
/// The samples are split between the threads candle trains with; each sample's draw depends
/// on its own seed only, so the batch is the same whatever the split.
fn augmented_input(
    shape: &NetShape,
    norm: &Normaliser,
    rows: &[(&SmallImage, &SmallImage, [f32; 8], &[f32])],
    shifts: &[[i32; 4]],
    samples: &[SampleRef],
    aug: &BatchAugment<'_>,
) -> candle_core::Result<NetInput> {
    let threads = candle_core::utils::get_num_threads().clamp(1, 8);
    let per = rows.len().div_ceil(threads).max(1);
    let cameras = |lo: usize| {
        let mut agent = Vec::new();
        let mut wrist = Vec::new();
        let mut buf = Vec::new();
        let hi = (lo + per).min(rows.len());
        for i in lo..hi {
            let (a, w, _, _) = rows[i];
            let sh = shifts.get(i).copied().unwrap_or([0; 4]);
            let at = samples[i];
            let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(sample_seed(
                aug.seed, aug.epoch, at.episode, at.frame,
            ));
            aug.config
                .draw(a.side_px, true, &mut rng)
                .apply(a, &mut buf);
            write_unit_patches(&buf, a.side_px, shape.patch_px, sh[0], sh[1], &mut agent);
            aug.config
                .draw(w.side_px, false, &mut rng)
                .apply(w, &mut buf);
            write_unit_patches(&buf, w.side_px, shape.patch_px, sh[2], sh[3], &mut wrist);
        }
        (agent, wrist)
    };
    let starts: Vec<usize> = (0..rows.len()).step_by(per).collect();
    let pieces: Vec<(Vec<f32>, Vec<f32>)> = if starts.len() <= 1 {
        starts.iter().map(|&lo| cameras(lo)).collect()
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = starts
                .iter()
                .map(|&lo| scope.spawn(move || cameras(lo)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect()
        })
    };
    let mut parts = InputParts::with_capacity(shape, rows.len());
    for (agent, wrist) in pieces {
        parts.agent.extend_from_slice(&agent);
        parts.wrist.extend_from_slice(&wrist);
    }
    for (_, _, s, p) in rows {
        parts.push_state_and_prompt(norm, s, p);
    }
    parts.into_input(shape, rows.len())
}

/// [`net_input`] of observations for a network trained with `augment`: the agentview image
/// in its evaluation view ([`AugmentConfig::eval_view`]), everything else as is. The same as
/// [`net_input`] when the training did not crop.
pub fn eval_input(
    shape: &NetShape,
    norm: &Normaliser,
    rows: &[(&SmallImage, &SmallImage, [f32; 8], &[f32])],
    augment: &AugmentConfig,
) -> candle_core::Result<NetInput> {
    if !augment.has_eval_view(shape.image_px) {
        return net_input(shape, norm, rows, &[]);
    }
    let mut parts = InputParts::with_capacity(shape, rows.len());
    let mut buf = Vec::new();
    for (a, w, s, p) in rows {
        augment.eval_view(a.side_px).apply(a, &mut buf);
        write_unit_patches(&buf, a.side_px, shape.patch_px, 0, 0, &mut parts.agent);
        write_patches(w, shape.patch_px, 0, 0, &mut parts.wrist);
        parts.push_state_and_prompt(norm, s, p);
    }
    parts.into_input(shape, rows.len())
}

/// Prompt features of every episode, computed once.
pub fn episode_prompts(episodes: &[DemoEpisode], shape: &NetShape) -> Vec<Vec<f32>> {
    episodes
        .iter()
        .map(|e| prompt_features(&e.prompt, shape.prompt_buckets))
        .collect()
}

/// Builds a batch. With `augment` (and not the identity) each sample's images get openpi's
/// augmentation ([`BatchAugment`]); then, with `shift_px > 0`, each camera of each sample is
/// shifted by a random whole number of pixels in `[-shift_px, shift_px]` (pad-and-crop).
#[allow(clippy::too_many_arguments)]
pub fn make_batch(
    episodes: &[DemoEpisode],
    prompts: &[Vec<f32>],
    samples: &[SampleRef],
    shape: &NetShape,
    norm: &Normaliser,
    shift_px: i32,
    augment: Option<&BatchAugment<'_>>,
    rng: &mut ChaCha8Rng,
) -> candle_core::Result<Batch> {
    let mut rows = Vec::with_capacity(samples.len());
    let mut shifts = Vec::with_capacity(samples.len());
    let mut actions = Vec::with_capacity(samples.len() * shape.horizon * 7);
    let mut aux = Vec::with_capacity(samples.len() * AUX_DIM);
    for s in samples {
        let ep = &episodes[s.episode];
        let f = &ep.frames[s.frame];
        rows.push((&f.agent, &f.wrist, f.state, prompts[s.episode].as_slice()));
        let mut sh = [0i32; 4];
        if shift_px > 0 {
            for v in &mut sh {
                *v = rng.gen_range(-shift_px..=shift_px);
            }
        }
        shifts.push(sh);
        // The chunk: this step's action and the next H − 1, the last one repeated past the end.
        for h in 0..shape.horizon {
            let k = (s.frame + h).min(ep.frames.len() - 1);
            norm.action.normalise(&ep.frames[k].action, &mut actions);
        }
        norm.aux.normalise(&f.aux, &mut aux);
    }
    let input = match augment {
        Some(aug) if aug.eval && !aug.config.has_eval_view(shape.image_px) => {
            net_input(shape, norm, &rows, &shifts)?
        }
        Some(aug) if !aug.config.is_identity() => {
            augmented_input(shape, norm, &rows, &shifts, samples, aug)?
        }
        _ => net_input(shape, norm, &rows, &shifts)?,
    };
    let b = samples.len();
    let dev = Device::Cpu;
    Ok(Batch {
        input,
        actions: Tensor::from_vec(actions, (b, shape.horizon * 7), &dev)?,
        aux: Tensor::from_vec(aux, (b, AUX_DIM), &dev)?,
    })
}
#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    use crate::policy::learned::train::training_tests::synthetic;

    fn batch_patches(
        eps: &[DemoEpisode],
        samples: &[SampleRef],
        cfg: Option<&AugmentConfig>,
        epoch: usize,
    ) -> [Vec<f32>; 2] {
        let shape = NetShape {
            image_px: 16,
            patch_px: 4,
            ..NetShape::default()
        };
        let norm = Normaliser::fit(eps, false);
        let prompts = episode_prompts(eps, &shape);
        let aug = cfg.map(|config| BatchAugment {
            config,
            seed: 5,
            epoch,
            eval: false,
        });
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = make_batch(
            eps,
            &prompts,
            samples,
            &shape,
            &norm,
            0,
            aug.as_ref(),
            &mut rng,
        )
        .expect("batch");
        let rows = |t: &Tensor| {
            t.flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .expect("values")
        };
        [rows(&b.input.patches[0]), rows(&b.input.patches[1])]
    }

    fn refs(frames: &[usize]) -> Vec<SampleRef> {
        frames
            .iter()
            .map(|&f| SampleRef {
                episode: 1,
                frame: f,
            })
            .collect()
    }

    #[test]
    fn geometric_transforms_leave_the_wrist_camera_alone() {
        let eps = synthetic(2, 8, 16);
        let samples = refs(&[0, 3, 5]);
        let geometric = AugmentConfig {
            crop_scale: 0.8,
            rotate_deg: 20.0,
            ..AugmentConfig::default()
        };
        let [agent0, wrist0] = batch_patches(&eps, &samples, None, 0);
        let [agent, wrist] = batch_patches(&eps, &samples, Some(&geometric), 0);
        assert_ne!(agent, agent0, "the agentview camera is cropped and rotated");
        assert_eq!(wrist, wrist0, "the wrist camera is not");
        let colour = AugmentConfig {
            brightness: 0.3,
            ..AugmentConfig::default()
        };
        let [_, wrist] = batch_patches(&eps, &samples, Some(&colour), 0);
        assert_ne!(wrist, wrist0, "the wrist camera gets the colour jitter");
    }

    #[test]
    fn a_sample_is_augmented_the_same_in_any_batch_and_anew_each_epoch() {
        let eps = synthetic(2, 8, 16);
        let cfg = AugmentConfig::openpi();
        let [a, _] = batch_patches(&eps, &refs(&[2, 6]), Some(&cfg), 1);
        let [b, _] = batch_patches(&eps, &refs(&[6, 2, 4]), Some(&cfg), 1);
        let per = a.len() / 2;
        assert_eq!(a[..per], b[per..2 * per], "frame 2 alike in both batches");
        assert_eq!(a[per..], b[..per], "frame 6 alike in both batches");
        let [c, _] = batch_patches(&eps, &refs(&[2, 6]), Some(&cfg), 2);
        assert_ne!(a, c, "another epoch draws anew");
        // The identity config is the unaugmented batch, to the bit.
        let [d, _] = batch_patches(&eps, &refs(&[2, 6]), Some(&AugmentConfig::default()), 1);
        let [e, _] = batch_patches(&eps, &refs(&[2, 6]), None, 1);
        assert_eq!(d, e);
    }
}
