//! Speed figures of the learned policy: training samples/s and inference latency, on
//! synthetic frames of the real input size (the figures are printed by `safecast bench
//! learned`, never asserted).

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::LearnedError;
use super::augment::AugmentConfig;
use super::data::{
    BatchAugment, DemoEpisode, DemoFrame, Normaliser, SampleRef, episode_prompts, make_batch,
};
use super::features::SmallImage;
use super::model::{AUX_DIM, Net, NetShape};
use super::optim::{AdamW, AdamWParams};
use crate::policy::{Image, Observation};

fn tensor_err(what: &'static str) -> impl Fn(candle_core::Error) -> LearnedError {
    move |e| LearnedError::Tensor {
        what,
        detail: e.to_string(),
    }
}

/// The state of the inference observations (also `benches/torch_peer.py`'s).
const BENCH_STATE: [f32; 8] = [-0.2, 0.0, 1.1, 3.1, 0.0, 0.0, 0.04, -0.04];
/// The prompt of the inference observations (also `benches/torch_peer.py`'s).
const BENCH_PROMPT: &str = "pick up the black bowl on the stove and place it on the plate";

/// Noise frames of the given side, so nothing is constant.
fn noise_episode(px: usize, frames: usize, rng: &mut ChaCha8Rng) -> DemoEpisode {
    use rand::Rng;
    let mut img = || SmallImage {
        side_px: px,
        rgb: (0..px * px * 3).map(|_| rng.r#gen::<u8>()).collect(),
    };
    let frames = (0..frames)
        .map(|t| DemoFrame {
            agent: img(),
            wrist: img(),
            state: [t as f32 * 0.01, 0.0, 1.0, 3.1, 0.0, 0.0, 0.04, -0.04],
            action: [0.1 * t as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            aux: [0.0; AUX_DIM],
        })
        .collect();
    DemoEpisode {
        prompt: "pick up the black bowl and place it on the plate".into(),
        frames,
    }
}

/// How a training step runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrainPath {
    /// [`super::fused::FusedNet`]: what `safecast train` runs.
    Fused,
    /// candle's autograd and [`AdamW`] on tensors (the path before the fused one).
    Candle,
}

/// Training throughput (samples/s, median over `steps` optimiser steps after 2 warm-up
/// steps, each from featurising the batch to the updated weights) of a network of `shape`
/// at batch size `batch`.
pub fn training_samples_per_sec(
    shape: NetShape,
    batch: usize,
    steps: usize,
    augment: &AugmentConfig,
    path: TrainPath,
) -> Result<f64, LearnedError> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let eps = vec![noise_episode(shape.image_px, batch.max(1), &mut rng)];
    let norm = Normaliser::fit(&eps, false);
    let prompts = episode_prompts(&eps, &shape);
    let net = Net::init(shape, 0).map_err(tensor_err("init"))?;
    let mut opt = AdamW::new(&net.params, AdamWParams::default()).map_err(tensor_err("opt"))?;
    let mut fused = super::fused::FusedNet::new(&net, &opt)?;
    let samples: Vec<SampleRef> = (0..batch)
        .map(|f| SampleRef {
            episode: 0,
            frame: f,
        })
        .collect();
    let mut times = Vec::new();
    for i in 0..steps + 2 {
        let t0 = Instant::now();
        let aug = BatchAugment {
            config: augment,
            seed: 0,
            epoch: i,
            eval: false,
        };
        let shift = if augment.is_identity() { 2 } else { 0 };
        let b = make_batch(
            &eps,
            &prompts,
            &samples,
            &shape,
            &norm,
            shift,
            Some(&aug),
            &mut rng,
        )
        .map_err(tensor_err("batch"))?;
        match path {
            TrainPath::Fused => {
                fused.step(&b, 0.5, 1e-4)?;
            }
            TrainPath::Candle => {
                let loss = super::train::loss(&net, &b, 0.5).map_err(tensor_err("loss"))?;
                let g = loss.backward().map_err(tensor_err("backward"))?;
                opt.step(&net.params, &g, 1e-4)
                    .map_err(tensor_err("step"))?;
            }
        }
        if i >= 2 {
            times.push(t0.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
    Ok(batch as f64 / median)
}

/// Inference latencies (ms, sorted) of `model` on `n` observations with `image_px` images.
pub fn inference_ms(
    model: &super::Model,
    image_px: u32,
    n: usize,
) -> Result<Vec<f64>, LearnedError> {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut img = || {
        use rand::Rng;
        Image {
            width: image_px,
            height: image_px,
            rgb: (0..image_px * image_px * 3)
                .map(|_| rng.r#gen::<u8>())
                .collect(),
        }
    };
    let obs = Observation {
        agentview: Some(img()),
        wrist: Some(img()),
        state: BENCH_STATE,
        prompt: BENCH_PROMPT.into(),
    };
    let mut out = Vec::with_capacity(n);
    for _ in 0..n + 3 {
        let t0 = Instant::now();
        model.act(&obs)?;
        out.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    out.drain(..3);
    out.sort_by(f64::total_cmp);
    Ok(out)
}

/// The actions of `model` on the check observation of the PyTorch peer bench: images at the
/// input side (so no resize) with byte `i` of the agent image `(7i + 3) mod 256` and of the
/// wrist image `(13i + 5) mod 256`, the state and prompt of [`inference_ms`].
pub fn check_actions(model: &super::Model) -> Result<Vec<Vec<f32>>, LearnedError> {
    let px = model.card.net.image_px as u32;
    let img = |mul: u64, add: u64| Image {
        width: px,
        height: px,
        rgb: (0..u64::from(px * px * 3))
            .map(|i| ((i * mul + add) % 256) as u8)
            .collect(),
    };
    let obs = Observation {
        agentview: Some(img(7, 3)),
        wrist: Some(img(13, 5)),
        state: BENCH_STATE,
        prompt: BENCH_PROMPT.into(),
    };
    let (actions, _) = model.act(&obs)?;
    Ok(actions.iter().map(|a| a.to_vec()).collect())
}
