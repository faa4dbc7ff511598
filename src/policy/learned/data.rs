//! Training data in memory: demonstration episodes at the network's input side, the
//! normalisation statistics, and batches made from them.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::features::{STATE_FEATURES, SmallImage, prompt_features, state_features, write_patches};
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
    let b = rows.len();
    let per = shape.tokens() * shape.patch_len();
    let mut agent = Vec::with_capacity(b * per);
    let mut wrist = Vec::with_capacity(b * per);
    let mut state = Vec::with_capacity(b * STATE_FEATURES);
    let mut prompt = Vec::with_capacity(b * shape.prompt_buckets);
    for (i, (a, w, s, p)) in rows.iter().enumerate() {
        let sh = shifts.get(i).copied().unwrap_or([0; 4]);
        write_patches(a, shape.patch_px, sh[0], sh[1], &mut agent);
        write_patches(w, shape.patch_px, sh[2], sh[3], &mut wrist);
        norm.state.normalise(&state_features(s), &mut state);
        prompt.extend_from_slice(p);
    }
    let dev = Device::Cpu;
    let rows_t = b * shape.tokens();
    Ok(NetInput {
        patches: [
            Tensor::from_vec(agent, (rows_t, shape.patch_len()), &dev)?,
            Tensor::from_vec(wrist, (rows_t, shape.patch_len()), &dev)?,
        ],
        prompt: Tensor::from_vec(prompt, (b, shape.prompt_buckets), &dev)?,
        state: Tensor::from_vec(state, (b, STATE_FEATURES), &dev)?,
    })
}

/// Prompt features of every episode, computed once.
pub fn episode_prompts(episodes: &[DemoEpisode], shape: &NetShape) -> Vec<Vec<f32>> {
    episodes
        .iter()
        .map(|e| prompt_features(&e.prompt, shape.prompt_buckets))
        .collect()
}

/// Builds a batch. With `shift_px > 0` each camera of each sample is shifted by a random
/// whole number of pixels in `[-shift_px, shift_px]` (pad-and-crop augmentation).
pub fn make_batch(
    episodes: &[DemoEpisode],
    prompts: &[Vec<f32>],
    samples: &[SampleRef],
    shape: &NetShape,
    norm: &Normaliser,
    shift_px: i32,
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
    let input = net_input(shape, norm, &rows, &shifts)?;
    let b = samples.len();
    let dev = Device::Cpu;
    Ok(Batch {
        input,
        actions: Tensor::from_vec(actions, (b, shape.horizon * 7), &dev)?,
        aux: Tensor::from_vec(aux, (b, AUX_DIM), &dev)?,
    })
}
