//! Training: behaviour cloning of action chunks with an L1 loss, plus an auxiliary L1 loss on
//! the privileged object positions. Cosine learning-rate decay, per-epoch checkpoints with the
//! optimiser moments (a rerun resumes at the last finished epoch), a loss curve as PNG, and the
//! final weights with their card.
//!
//! Determinism: shuffling, augmentation and initial weights come from `seed`, and candle's CPU
//! kernels do the same arithmetic in the same order for the same thread count, so two runs on
//! one machine give the same weights.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::Tensor;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::augment::AugmentConfig;
use super::data::{BatchAugment, DemoEpisode, Normaliser, SampleRef, episode_prompts, make_batch};
use super::fused::FusedNet;
use super::model::{Net, NetShape};
use super::optim::{AdamW, AdamWParams};
use super::{CARD_FILE, Card, LearnedError, MODEL_FILE};

/// `[train]` settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seed of initialisation, shuffling and augmentation.
    pub seed: u64,
    /// Passes over the training samples.
    pub epochs: usize,
    /// Samples per optimiser step.
    pub batch_size: usize,
    /// Peak learning rate, reached after the warmup.
    pub learning_rate: f64,
    /// Learning rate at the end of the cosine decay.
    pub min_learning_rate: f64,
    /// Steps of linear warmup.
    pub warmup_steps: usize,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Random shift of each camera, in input pixels (±), after any `augment`.
    pub shift_px: i32,
    /// openpi's image augmentation (`[train.augment]`; absent: none).
    #[serde(skip_serializing_if = "AugmentConfig::is_identity")]
    pub augment: AugmentConfig,
    /// Weight of the auxiliary object-position loss.
    pub aux_weight: f64,
    /// Every n-th episode is held out for the validation loss (0: none).
    pub val_every: usize,
    /// Train on every k-th frame of each episode (1: all).
    pub frame_stride: usize,
    /// Standardise the action targets per dimension. Off by default: actions are already in
    /// [-1, 1], and a dimension whose spread comes from rare large moves (the expert's yaw
    /// flips) would otherwise make its small everyday errors cheap.
    pub normalise_actions: bool,
    /// Start from these weights (a model directory: `model.safetensors` and `card.json` of the
    /// same `[net]` shape) and their normalisation, instead of a seeded initialisation: how a
    /// DAgger round fine-tunes the policy that collected its data.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            epochs: 8,
            batch_size: 64,
            learning_rate: 1e-3,
            min_learning_rate: 2e-5,
            warmup_steps: 200,
            weight_decay: 1e-4,
            shift_px: 2,
            augment: AugmentConfig::default(),
            aux_weight: 0.5,
            val_every: 25,
            frame_stride: 1,
            normalise_actions: false,
            init_from: None,
        }
    }
}

/// A training config file: `[train]` and `[net]`, both optional.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainFile {
    /// Training settings.
    pub train: TrainConfig,
    /// Network shape.
    pub net: NetShape,
}

impl TrainFile {
    /// Checks ranges; `path` names the file in errors.
    pub fn check(&self, path: &str) -> Result<(), LearnedError> {
        let t = &self.train;
        let bad = |field: &str, why: String| LearnedError::Config {
            path: path.to_string(),
            field: field.to_string(),
            detail: why,
        };
        self.net.check().map_err(|e| bad("net", e))?;
        if !(1..=100_000).contains(&t.epochs) {
            return Err(bad(
                "train.epochs",
                format!("{} is outside 1..=100000", t.epochs),
            ));
        }
        if !(1..=4096).contains(&t.batch_size) {
            return Err(bad(
                "train.batch_size",
                format!("{} is outside 1..=4096", t.batch_size),
            ));
        }
        for (f, v) in [
            ("train.learning_rate", t.learning_rate),
            ("train.min_learning_rate", t.min_learning_rate),
            ("train.weight_decay", t.weight_decay),
            ("train.aux_weight", t.aux_weight),
        ] {
            if !v.is_finite() || !(0.0..=10.0).contains(&v) {
                return Err(bad(f, format!("{v} is not a finite number in [0, 10]")));
            }
        }
        if t.learning_rate == 0.0 {
            return Err(bad(
                "train.learning_rate",
                "is 0: training would not change the weights".into(),
            ));
        }
        if t.min_learning_rate > t.learning_rate {
            return Err(bad(
                "train.min_learning_rate",
                format!(
                    "{} is above train.learning_rate = {}",
                    t.min_learning_rate, t.learning_rate
                ),
            ));
        }
        let need = self.memory_estimate_bytes();
        if need > MAX_TRAIN_BYTES as u128 {
            return Err(bad(
                "net",
                format!(
                    "needs about {} of memory ({} parameters with their gradients and AdamW \
                     moments, activations of a batch of {}); the limit is {}",
                    gib(need),
                    self.net.parameter_estimate(),
                    t.batch_size,
                    gib(MAX_TRAIN_BYTES as u128)
                ),
            ));
        }
        if !(0..=16).contains(&t.shift_px) {
            return Err(bad(
                "train.shift_px",
                format!("{} is outside 0..=16", t.shift_px),
            ));
        }
        t.augment.check().map_err(|(f, why)| bad(f, why))?;
        if !(1..=1000).contains(&t.frame_stride) {
            return Err(bad(
                "train.frame_stride",
                format!("{} is outside 1..=1000", t.frame_stride),
            ));
        }
        Ok(())
    }
}

/// The most memory a training run may be planned to need (issue 28): 32 GiB.
pub const MAX_TRAIN_BYTES: u64 = 32 << 30;

fn gib(bytes: u128) -> String {
    format!("{:.1} GiB", bytes as f64 / f64::from(1u32 << 30))
}

impl TrainFile {
    /// Bytes a run of this config needs, estimated at plan time: f32 weights, gradients
    /// and two AdamW moments, plus a batch's activations kept for the backward pass (×2 for
    /// their gradients).
    pub fn memory_estimate_bytes(&self) -> u128 {
        let params = self.net.parameter_estimate();
        let acts = self.net.activation_estimate() * self.train.batch_size as u128;
        4 * (4 * params + 2 * acts)
    }
}

/// Reports training progress (the CLI draws a bar; tests stay quiet).
pub trait TrainProgress {
    /// A new epoch of `steps` optimiser steps begins.
    fn epoch(&mut self, epoch: usize, epochs: usize, steps: usize);
    /// One optimiser step finished.
    fn step(&mut self, loss: f64, samples_per_sec: f64);
    /// An epoch finished with its mean training and validation loss.
    fn epoch_done(&mut self, epoch: usize, train_loss: f64, val_loss: Option<f64>);
    /// Asked after each checkpoint: true stops the run there (a rerun resumes).
    fn stop(&self) -> bool {
        false
    }
}

/// A [`TrainProgress`] that reports nothing.
pub struct Quiet;

impl TrainProgress for Quiet {
    fn epoch(&mut self, _: usize, _: usize, _: usize) {}
    fn step(&mut self, _: f64, _: f64) {}
    fn epoch_done(&mut self, _: usize, _: f64, _: Option<f64>) {}
}

/// Where training stands, saved beside each checkpoint.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// The config the run started with; a resume must use the same.
    pub config: TrainFile,
    /// Epochs finished.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub optimiser_steps: u64,
    /// Normalisation statistics, fitted once at the start.
    pub norm: Normaliser,
    /// Mean training loss of each finished epoch, and every logged step `(step, loss)`.
    pub epoch_train_loss: Vec<f64>,
    /// Validation loss of each finished epoch (`None` without held-out episodes).
    pub epoch_val_loss: Vec<Option<f64>>,
    /// Logged `(step, loss)` points, each the mean of a few steps.
    pub step_loss: Vec<(u64, f64)>,
    /// Wall time spent so far, over all sessions of this run.
    pub wall_secs: f64,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// The output directory.
    pub out: PathBuf,
    /// The final training state.
    pub state: TrainState,
    /// Training samples (frames).
    pub train_samples: usize,
    /// Validation samples (frames).
    pub val_samples: usize,
    /// Epochs already done when this session started (0 for a fresh run).
    pub resumed_from_epoch: usize,
}

const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
const STATE_FILE: &str = "train_state.json";
/// File name of the loss curve.
pub const LOSS_CURVE_FILE: &str = "loss.png";
/// Steps averaged into one point of the step-loss log.
const LOG_EVERY: u64 = 25;

fn learning_rate(cfg: &TrainConfig, step: u64, total: u64) -> f64 {
    let warm = cfg.warmup_steps as u64;
    if step < warm {
        return cfg.learning_rate * (step + 1) as f64 / warm as f64;
    }
    let span = total.saturating_sub(warm).max(1) as f64;
    let t = ((step - warm) as f64 / span).min(1.0);
    let cos = 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
    cfg.min_learning_rate + (cfg.learning_rate - cfg.min_learning_rate) * cos
}

fn samples(episodes: &[DemoEpisode], cfg: &TrainConfig, val: bool) -> Vec<SampleRef> {
    let mut out = Vec::new();
    for (e, ep) in episodes.iter().enumerate() {
        let held_out = cfg.val_every > 0 && e % cfg.val_every == cfg.val_every - 1;
        if held_out != val {
            continue;
        }
        for f in (0..ep.frames.len()).step_by(cfg.frame_stride.max(1)) {
            out.push(SampleRef {
                episode: e,
                frame: f,
            });
        }
    }
    out
}

/// L1 loss of a batch: actions, plus `aux_weight` × auxiliary.
pub(super) fn loss(
    net: &Net,
    batch: &super::data::Batch,
    aux_weight: f64,
) -> candle_core::Result<Tensor> {
    let out = net.forward(&batch.input)?;
    let act = (out.actions - &batch.actions)?.abs()?.mean_all()?;
    let aux = (out.aux - &batch.aux)?.abs()?.mean_all()?;
    act + (aux * aux_weight)?
}

fn validation_loss(
    net: &Net,
    episodes: &[DemoEpisode],
    prompts: &[Vec<f32>],
    val: &[SampleRef],
    file: &TrainFile,
    norm: &Normaliser,
) -> candle_core::Result<Option<f64>> {
    if val.is_empty() {
        return Ok(None);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut sum, mut n) = (0.0, 0.0);
    for chunk in val.chunks(file.train.batch_size) {
        // The held-out frames are seen as at inference: the evaluation view, no draw.
        let view = BatchAugment {
            config: &file.train.augment,
            seed: 0,
            epoch: 0,
            eval: true,
        };
        let b = make_batch(
            episodes,
            prompts,
            chunk,
            &file.net,
            norm,
            0,
            Some(&view),
            &mut rng,
        )?;
        let l = loss(net, &b, file.train.aux_weight)?.to_scalar::<f32>()?;
        sum += f64::from(l) * chunk.len() as f64;
        n += chunk.len() as f64;
    }
    Ok(Some(sum / n))
}

fn ctx(what: &'static str) -> impl Fn(candle_core::Error) -> LearnedError {
    move |e| LearnedError::Tensor {
        what,
        detail: e.to_string(),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> LearnedError + '_ {
    move |e| LearnedError::Io {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LearnedError> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn save_tensors(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<(), LearnedError> {
    let tmp = path.with_extension("partial");
    candle_core::safetensors::save(tensors, &tmp).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        LearnedError::Io {
            path: tmp.display().to_string(),
            detail: format!("saving tensors: {e}"),
        }
    })?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

fn net_tensors(net: &Net) -> HashMap<String, Tensor> {
    net.params
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
        .collect()
}

fn checkpoint(out: &Path, net: &Net, opt: &AdamW, state: &TrainState) -> Result<(), LearnedError> {
    let mut tensors = net_tensors(net);
    for (k, v) in opt.tensors() {
        tensors.insert(format!("opt.{k}"), v);
    }
    save_tensors(&out.join(CHECKPOINT_FILE), &tensors)?;
    let json = serde_json::to_vec_pretty(state).map_err(|e| LearnedError::Io {
        path: out.join(STATE_FILE).display().to_string(),
        detail: e.to_string(),
    })?;
    write_atomic(&out.join(STATE_FILE), &json)
}

/// Writes the weights and their card (`samples`: training and held-out frame counts).
fn export(
    out: &Path,
    net: &Net,
    file: &TrainFile,
    state: &TrainState,
    samples: (usize, usize),
    provenance: &serde_json::Value,
) -> Result<(), LearnedError> {
    save_tensors(&out.join(MODEL_FILE), &net_tensors(net))?;
    let card = Card {
        format: super::CARD_FORMAT.to_string(),
        net: file.net,
        norm: state.norm.clone(),
        train: file.train.clone(),
        parameters: net.parameter_count(),
        hidden_layer: super::HIDDEN_LAYER.to_string(),
        train_samples: samples.0,
        val_samples: samples.1,
        final_train_loss: state.epoch_train_loss.last().copied(),
        final_val_loss: state.epoch_val_loss.last().copied().flatten(),
        wall_secs: state.wall_secs,
        provenance: provenance.clone(),
        evaluation: serde_json::Value::Null,
    };
    card.save(&out.join(CARD_FILE))
}

/// What `out` holds of a finished or running training, for the overwrite check.
const OUTPUT_FILES: [&str; 5] = [
    MODEL_FILE,
    CARD_FILE,
    CHECKPOINT_FILE,
    STATE_FILE,
    LOSS_CURVE_FILE,
];

/// The overwrite check of `policy train --out` (issue 28), before anything is loaded: an
/// output directory with a checkpoint of the same config is resumed; one with weights but no
/// such checkpoint (finished weights, the shipped ones, another config's run) is refused,
/// naming what is there, unless `force`, which removes the old run's files so training
/// starts over.
pub fn check_out(out: &Path, file: &TrainFile, force: bool) -> Result<(), LearnedError> {
    let Some(what) = crate::files::present(out, &OUTPUT_FILES) else {
        return Ok(());
    };
    let state_path = out.join(STATE_FILE);
    let state = crate::files::read_to_string_capped(&state_path, crate::files::MAX_META_BYTES)
        .ok()
        .and_then(|t| serde_json::from_str::<TrainState>(&t).ok());
    match state {
        Some(s) if &s.config == file && out.join(CHECKPOINT_FILE).is_file() => return Ok(()),
        Some(_) if !force => {
            return Err(LearnedError::ResumeMismatch {
                path: state_path.display().to_string(),
            });
        }
        _ => {}
    }
    if !force {
        return Err(LearnedError::Exists {
            path: out.display().to_string(),
            what,
        });
    }
    for name in OUTPUT_FILES {
        let p = out.join(name);
        if std::fs::symlink_metadata(&p).is_ok() {
            std::fs::remove_file(&p).map_err(io(&p))?;
        }
    }
    Ok(())
}

/// Loads a checkpoint made by an earlier run with the same config, if there is one.
fn resume(out: &Path, file: &TrainFile) -> Result<Option<(Net, AdamW, TrainState)>, LearnedError> {
    let state_path = out.join(STATE_FILE);
    let Ok(text) = std::fs::read_to_string(&state_path) else {
        return Ok(None);
    };
    let state: TrainState = serde_json::from_str(&text).map_err(|e| LearnedError::Io {
        path: state_path.display().to_string(),
        detail: e.to_string(),
    })?;
    if &state.config != file {
        return Err(LearnedError::ResumeMismatch {
            path: state_path.display().to_string(),
        });
    }
    let ck = out.join(CHECKPOINT_FILE);
    crate::files::check_regular(&ck).map_err(|e| LearnedError::Weights {
        path: ck.display().to_string(),
        detail: e.detail(),
    })?;
    let mut tensors =
        candle_core::safetensors::load(&ck, &candle_core::Device::Cpu).map_err(|e| {
            LearnedError::Weights {
                path: ck.display().to_string(),
                detail: format!(
                    "the checkpoint does not load ({e}); it may be truncated: remove it and \
                 {STATE_FILE} to start over, or pass --force"
                ),
            }
        })?;
    let opt_tensors: HashMap<String, Tensor> = tensors
        .iter()
        .filter_map(|(k, v)| k.strip_prefix("opt.").map(|s| (s.to_string(), v.clone())))
        .collect();
    tensors.retain(|k, _| !k.starts_with("opt."));
    let net = Net::from_tensors(file.net, tensors).map_err(|detail| LearnedError::Weights {
        path: ck.display().to_string(),
        detail,
    })?;
    let mut opt = AdamW::new(&net.params, adam_params(&file.train)).map_err(ctx("optimiser"))?;
    opt.restore(&opt_tensors, state.optimiser_steps)
        .map_err(|detail| LearnedError::Weights {
            path: ck.display().to_string(),
            detail,
        })?;
    Ok(Some((net, opt, state)))
}

/// The weights and normalisation a fresh run starts from: `init_from`'s, or seeded ones.
fn initial(episodes: &[DemoEpisode], file: &TrainFile) -> Result<(Net, Normaliser), LearnedError> {
    let cfg = &file.train;
    let Some(dir) = &cfg.init_from else {
        let net = Net::init(file.net, cfg.seed).map_err(ctx("initialising"))?;
        return Ok((net, Normaliser::fit(episodes, cfg.normalise_actions)));
    };
    let model = super::Model::load(dir)?;
    if model.card.net != file.net {
        return Err(LearnedError::Config {
            path: dir.join(CARD_FILE).display().to_string(),
            field: "train.init_from".into(),
            detail: format!(
                "{} has the net shape {:?}, but [net] asks for {:?}",
                dir.display(),
                model.card.net,
                file.net
            ),
        });
    }
    Ok((model.net, model.card.norm))
}

fn adam_params(cfg: &TrainConfig) -> AdamWParams {
    AdamWParams {
        weight_decay: cfg.weight_decay,
        ..AdamWParams::default()
    }
}

/// The run's starting point: the checkpoint in `out` if there is one (with the epoch it
/// reached), else fresh (or `init_from`) weights, a new optimiser and an empty state.
fn start(
    episodes: &[DemoEpisode],
    file: &TrainFile,
    out: &Path,
) -> Result<(Net, AdamW, TrainState, usize), LearnedError> {
    let cfg = &file.train;
    Ok(match resume(out, file)? {
        Some((n, o, s)) => {
            let e = s.epochs_done;
            (n, o, s, e)
        }
        None => {
            let (net, norm) = initial(episodes, file)?;
            let opt = AdamW::new(&net.params, adam_params(cfg)).map_err(ctx("optimiser"))?;
            let state = TrainState {
                config: file.clone(),
                epochs_done: 0,
                optimiser_steps: 0,
                norm,
                epoch_train_loss: Vec::new(),
                epoch_val_loss: Vec::new(),
                step_loss: Vec::new(),
                wall_secs: 0.0,
            };
            (net, opt, state, 0)
        }
    })
}

/// Trains on `episodes` into `out` (created), resuming from a checkpoint there. `describe`
/// fills the card's provenance (command, data).
pub fn train(
    episodes: &[DemoEpisode],
    file: &TrainFile,
    out: &Path,
    provenance: serde_json::Value,
    progress: &mut dyn TrainProgress,
) -> Result<TrainReport, LearnedError> {
    file.check("config")?;
    check_out(out, file, false)?;
    std::fs::create_dir_all(out).map_err(io(out))?;
    let cfg = &file.train;
    let train_set = samples(episodes, cfg, false);
    let val_set = samples(episodes, cfg, true);
    if train_set.is_empty() {
        return Err(LearnedError::NoData {
            detail: "no training frames (every episode held out, or none given)".into(),
        });
    }
    let (net, mut opt, mut state, resumed_from) = start(episodes, file, out)?;
    // The steps run on the fused network; `net` and `opt` are written back each epoch.
    let mut fused = FusedNet::new(&net, &opt)?;
    if !state.norm.is_valid() {
        return Err(LearnedError::NoData {
            detail: "the demonstrations give non-finite normalisation statistics".into(),
        });
    }
    let prompts = episode_prompts(episodes, &file.net);
    let steps_per_epoch = train_set.len().div_ceil(cfg.batch_size) as u64;
    let total_steps = steps_per_epoch * cfg.epochs as u64;
    let samples = (train_set.len(), val_set.len());
    let export_now =
        |net: &Net, state: &TrainState| export(out, net, file, state, samples, &provenance);
    for epoch in state.epochs_done..cfg.epochs {
        let started = Instant::now();
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ (0x5EED_0000 + epoch as u64));
        let mut order = train_set.clone();
        order.shuffle(&mut rng);
        progress.epoch(epoch, cfg.epochs, steps_per_epoch as usize);
        let augment = BatchAugment {
            config: &cfg.augment,
            seed: cfg.seed,
            epoch,
            eval: false,
        };
        let (mut sum, mut log_sum, mut log_n) = (0.0, 0.0, 0u64);
        for chunk in order.chunks(cfg.batch_size) {
            let t0 = Instant::now();
            let batch = make_batch(
                episodes,
                &prompts,
                chunk,
                &file.net,
                &state.norm,
                cfg.shift_px,
                Some(&augment),
                &mut rng,
            )
            .map_err(ctx("making a batch"))?;
            let lr = learning_rate(cfg, fused.step, total_steps);
            let lv = fused.step(&batch, cfg.aux_weight, lr)?;
            if !lv.is_finite() {
                return Err(LearnedError::Diverged {
                    epoch,
                    step: fused.step,
                });
            }
            sum += lv * chunk.len() as f64;
            log_sum += lv;
            log_n += 1;
            if fused.step % LOG_EVERY == 0 {
                state.step_loss.push((fused.step, log_sum / log_n as f64));
                (log_sum, log_n) = (0.0, 0);
            }
            progress.step(
                lv,
                chunk.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            );
        }
        let train_loss = sum / train_set.len() as f64;
        fused.write_back(&net, &mut opt)?;
        let val_loss = validation_loss(&net, episodes, &prompts, &val_set, file, &state.norm)
            .map_err(ctx("validation"))?;
        state.epochs_done = epoch + 1;
        state.optimiser_steps = opt.step;
        state.epoch_train_loss.push(train_loss);
        state.epoch_val_loss.push(val_loss);
        state.wall_secs += started.elapsed().as_secs_f64();
        checkpoint(out, &net, &opt, &state)?;
        // The weights so far are usable (and evaluable) while the next epoch trains.
        export_now(&net, &state)?;
        super::plot::loss_curve(&state, &out.join(LOSS_CURVE_FILE))?;
        progress.epoch_done(epoch, train_loss, val_loss);
        tracing::info!(
            epoch = epoch + 1,
            epochs = cfg.epochs,
            train_loss,
            val_loss,
            secs = started.elapsed().as_secs_f64(),
            "epoch {}: train loss {train_loss:.4}, held-out loss {}",
            epoch + 1,
            val_loss.map_or("-".to_string(), |v| format!("{v:.4}"))
        );
        if progress.stop() && state.epochs_done < cfg.epochs {
            return Err(LearnedError::Stopped {
                epochs_done: state.epochs_done,
            });
        }
    }
    if state.epochs_done == resumed_from {
        // Nothing trained in this run (all epochs were done): write the weights anyway.
        export_now(&net, &state)?;
    }
    Ok(TrainReport {
        out: out.to_path_buf(),
        state,
        train_samples: train_set.len(),
        val_samples: val_set.len(),
        resumed_from_epoch: resumed_from,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learning_rate_warms_up_then_decays() {
        let cfg = TrainConfig {
            warmup_steps: 10,
            ..TrainConfig::default()
        };
        assert!(learning_rate(&cfg, 0, 100) < learning_rate(&cfg, 9, 100));
        assert!((learning_rate(&cfg, 10, 100) - cfg.learning_rate).abs() < 1e-12);
        assert!((learning_rate(&cfg, 100, 100) - cfg.min_learning_rate).abs() < 1e-12);
    }
}

#[cfg(test)]
pub(crate) mod training_tests {
    use super::*;
    use crate::policy::learned::data::DemoFrame;
    use crate::policy::learned::features::SmallImage;

    /// Episodes whose action depends on the image brightness and the prompt, so the network
    /// has something to learn from both.
    pub(crate) fn synthetic(episodes: usize, frames: usize, px: usize) -> Vec<DemoEpisode> {
        (0..episodes)
            .map(|e| {
                let left = e % 2 == 0;
                DemoEpisode {
                    prompt: if left { "go left" } else { "go right" }.to_string(),
                    frames: (0..frames)
                        .map(|t| {
                            let v = ((t * 255) / frames.max(1)) as u8;
                            let img = SmallImage {
                                side_px: px,
                                rgb: vec![v; px * px * 3],
                            };
                            let x = t as f32 / frames as f32;
                            DemoFrame {
                                agent: img.clone(),
                                wrist: img,
                                state: [x, 0.0, 1.0, 3.1, 0.0, 0.0, 0.04, -0.04],
                                action: [if left { -x } else { x }, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0],
                                aux: [x, 0.1, 0.9, 0.2, 0.0, 0.9],
                            }
                        })
                        .collect(),
                }
            })
            .collect()
    }

    fn tiny() -> TrainFile {
        TrainFile {
            train: TrainConfig {
                epochs: 6,
                batch_size: 16,
                learning_rate: 3e-3,
                warmup_steps: 5,
                val_every: 0,
                ..TrainConfig::default()
            },
            net: NetShape {
                image_px: 16,
                patch_px: 8,
                token_dim: 16,
                token_mlp_dim: 16,
                keypoints: 4,
                prompt_buckets: 32,
                lang_dim: 8,
                state_dim: 8,
                hidden_dim: 32,
                horizon: 4,
            },
        }
    }

    #[test]
    fn augmented_training_gives_the_same_weights_for_the_same_seed_and_others_for_another() {
        let eps = synthetic(6, 24, 16);
        let mut file = tiny();
        file.train.epochs = 2;
        file.train.shift_px = 0;
        file.train.val_every = 3;
        file.train.augment = AugmentConfig::openpi();
        let run = |file: &TrainFile| {
            let dir = tempfile::tempdir().unwrap();
            let r = train(&eps, file, dir.path(), serde_json::json!({}), &mut Quiet).unwrap();
            (r, std::fs::read(dir.path().join(MODEL_FILE)).unwrap())
        };
        let (r1, w1) = run(&file);
        let (r2, w2) = run(&file);
        assert_eq!(w1, w2, "same config and seed: bit-identical weights");
        assert_eq!(r1.state.epoch_train_loss, r2.state.epoch_train_loss);
        // The held-out loss is computed on the evaluation view, with no draw.
        assert!(r1.state.epoch_val_loss.iter().all(|v| v.is_some()));
        let mut other = file.clone();
        other.train.seed = 1;
        assert_ne!(run(&other).1, w1, "another seed gives other weights");
        // Without the augmentation the weights differ too: it was applied.
        let mut plain = file.clone();
        plain.train.augment = AugmentConfig::default();
        assert_ne!(run(&plain).1, w1);
    }

    #[test]
    fn training_on_a_tiny_subset_lowers_the_loss_and_resumes() {
        let eps = synthetic(8, 40, 16);
        let dir = tempfile::tempdir().unwrap();
        let file = tiny();
        let r = train(&eps, &file, dir.path(), serde_json::json!({}), &mut Quiet).unwrap();
        let l = &r.state.epoch_train_loss;
        assert_eq!(l.len(), 6);
        assert!(l[5] < 0.7 * l[0], "loss did not fall: {l:?}");
        assert!(dir.path().join(LOSS_CURVE_FILE).is_file());
        // Same seed, fresh directory: the same weights, bit for bit.
        let dir2 = tempfile::tempdir().unwrap();
        let r2 = train(&eps, &file, dir2.path(), serde_json::json!({}), &mut Quiet).unwrap();
        assert_eq!(r.state.epoch_train_loss, r2.state.epoch_train_loss);
        let a = std::fs::read(dir.path().join(MODEL_FILE)).unwrap();
        assert_eq!(a, std::fs::read(dir2.path().join(MODEL_FILE)).unwrap());
        // Stopped after 3 epochs, then resumed: the same weights as uninterrupted.
        struct StopAt3(usize);
        impl TrainProgress for StopAt3 {
            fn epoch(&mut self, _: usize, _: usize, _: usize) {}
            fn step(&mut self, _: f64, _: f64) {}
            fn epoch_done(&mut self, e: usize, _: f64, _: Option<f64>) {
                self.0 = e + 1;
            }
            fn stop(&self) -> bool {
                self.0 == 3
            }
        }
        let dir3 = tempfile::tempdir().unwrap();
        assert!(matches!(
            train(
                &eps,
                &file,
                dir3.path(),
                serde_json::json!({}),
                &mut StopAt3(0)
            ),
            Err(LearnedError::Stopped { epochs_done: 3 })
        ));
        let r3 = train(&eps, &file, dir3.path(), serde_json::json!({}), &mut Quiet).unwrap();
        assert_eq!(r3.resumed_from_epoch, 3);
        assert_eq!(r3.state.epoch_train_loss, r.state.epoch_train_loss);
        assert_eq!(a, std::fs::read(dir3.path().join(MODEL_FILE)).unwrap());
        // A different config is refused, not silently mixed in.
        let mut other = file.clone();
        other.train.learning_rate *= 2.0;
        assert!(matches!(
            train(&eps, &other, dir3.path(), serde_json::json!({}), &mut Quiet),
            Err(LearnedError::ResumeMismatch { .. })
        ));
    }

    #[test]
    fn init_from_continues_from_the_given_weights_and_checks_their_shape() {
        let eps = synthetic(8, 40, 16);
        let base = tempfile::tempdir().unwrap();
        let file = tiny();
        let r = train(&eps, &file, base.path(), serde_json::json!({}), &mut Quiet).unwrap();
        let mut ft = file.clone();
        ft.train.epochs = 1;
        ft.train.init_from = Some(base.path().to_path_buf());
        let dir = tempfile::tempdir().unwrap();
        let f = train(&eps, &ft, dir.path(), serde_json::json!({}), &mut Quiet).unwrap();
        // Its first epoch starts where the base run ended, far below a fresh first epoch.
        let (fresh_first, base_last) = (r.state.epoch_train_loss[0], r.state.epoch_train_loss[5]);
        let ft_first = f.state.epoch_train_loss[0];
        assert!(
            ft_first < 0.5 * (fresh_first + base_last),
            "{ft_first} vs {fresh_first}/{base_last}"
        );
        assert_eq!(f.state.norm, r.state.norm);
        // Another net shape is refused, naming the field.
        let mut wrong = ft.clone();
        wrong.net.hidden_dim += 8;
        let e = train(
            &eps,
            &wrong,
            tempfile::tempdir().unwrap().path(),
            serde_json::json!({}),
            &mut Quiet,
        )
        .unwrap_err();
        assert!(e.to_string().contains("train.init_from"), "{e}");
    }
}
