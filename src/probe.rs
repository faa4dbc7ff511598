//! SAFE's failure probes (SPEC §5) on candle, CPU, f32.
//!
//! - SAFE-MLP: Linear(D, H) → ReLU → Linear(H, 1) → sigmoid; score s_t = running sum of the outputs;
//!   loss per step +s_t (success) / −s_t (failure), rollout means class-weighted by N/(n_c+1),
//!   plus λ·‖W‖² on the weights. Gradients are written out by hand (candle's autodiff would also
//!   compute the unused gradient of the input batch, a third of the work).
//! - SAFE-LSTM: one LSTM layer of H units, Linear(H, 1), sigmoid; s_t = p_t, BCE at every step
//!   (failure = 1), plus λ·‖W‖²; candle autodiff through the recurrence, the input projection's weight
//!   gradient by hand.
//!
//! Training batches all rollouts of a set into one padded [N, T, D] tensor with a [N, T] mask, and steps
//! Adam (lr 1e-3) over mini-batches of `batch_rollouts` rollouts. Early stopping: a stratified
//! `val_fraction` of the training rollouts is held out; after each epoch the validation loss (without
//! L2) is computed; training stops when it has not improved by more than `min_delta`·max(|best|, 1e-3)
//! for `patience` epochs (never before `min_epochs`, never after `max_epochs`), and the weights of the
//! best epoch are kept.

#![warn(missing_docs)]

mod lstm;
mod mlp;
pub mod online;

use candle_core::{Device, Tensor};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::{Label, Pooling, RolloutData};

/// Which probe architecture.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProbeKind {
    /// SAFE-MLP: per-step MLP, score the running sum of its outputs.
    #[default]
    Mlp,
    /// SAFE-LSTM: an LSTM over the steps, score its per-step output.
    Lstm,
}

/// Probe hyperparameters (`[probe]` in the experiment TOML). Defaults follow SAFE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProbeConfig {
    /// Architecture.
    pub kind: ProbeKind,
    /// Hidden width H (256).
    pub hidden_units: usize,
    /// Adam learning rate (1e-3).
    pub learning_rate: f64,
    /// λ of the L2 penalty on weights (1e-2; SAFE sweeps 1e-3…1).
    pub l2_lambda: f64,
    /// Upper bound on epochs (1000).
    pub max_epochs: usize,
    /// No early stop before this many epochs (10).
    pub min_epochs: usize,
    /// Epochs without validation improvement before stopping (10).
    pub patience: usize,
    /// Relative improvement that counts (1e-3).
    pub min_delta: f64,
    /// Rollouts per mini-batch (64); 0 means full batch.
    pub batch_rollouts: usize,
    /// Fraction of training rollouts held out for early stopping, stratified by label (0.2).
    pub val_fraction: f64,
    /// Z-normalise features with the training rollouts' per-dimension mean and sd (true).
    pub z_normalize: bool,
    /// Pooling of per-token hidden states (mean).
    pub pooling: Pooling,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        ProbeConfig {
            kind: ProbeKind::Mlp,
            hidden_units: 256,
            learning_rate: 1e-3,
            l2_lambda: 1e-2,
            max_epochs: 1000,
            min_epochs: 10,
            patience: 10,
            min_delta: 1e-3,
            batch_rollouts: 64,
            val_fraction: 0.2,
            z_normalize: true,
            pooling: Pooling::Mean,
        }
    }
}

impl ProbeConfig {
    /// Checks ranges (the "resolve" step after parsing).
    pub fn validate(&self) -> Result<(), ProbeError> {
        let bad = |field: &'static str, message: &str| {
            Err(ProbeError::Config {
                field,
                message: message.to_string(),
            })
        };
        if self.hidden_units == 0 {
            return bad("hidden_units", "must be > 0");
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate", "must be a positive number");
        }
        if !(self.l2_lambda >= 0.0 && self.l2_lambda.is_finite()) {
            return bad("l2_lambda", "must be ≥ 0");
        }
        if self.max_epochs == 0 {
            return bad("max_epochs", "must be > 0");
        }
        if self.min_epochs > self.max_epochs {
            return Err(ProbeError::Config {
                field: "min_epochs",
                message: format!(
                    "{} is more than max_epochs = {}",
                    self.min_epochs, self.max_epochs
                ),
            });
        }
        if !(0.0..0.9).contains(&self.val_fraction) {
            return bad("val_fraction", "must be in [0, 0.9)");
        }
        if self.min_delta.is_nan() || self.min_delta < 0.0 {
            return bad("min_delta", "must be ≥ 0");
        }
        Ok(())
    }
}

/// Probe errors.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    /// A config field is out of range.
    #[error("probe config field `{field}`: {message}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A rollout's hidden states have the wrong shape.
    #[error("rollout {index}: {message}")]
    Shape {
        /// The rollout's index in the input.
        index: usize,
        /// What is wrong.
        message: String,
    },
    /// A set that must hold rollouts is empty.
    #[error("{what}: no rollouts")]
    Empty {
        /// Which set.
        what: &'static str,
    },
    /// A saved probe lacks a tensor.
    #[error("saved probe: tensor `{name}` is missing")]
    MissingTensor {
        /// The tensor's name.
        name: String,
    },
    /// A candle tensor operation failed.
    #[error("tensor operation failed in {context}: {source}")]
    Candle {
        /// Which operation.
        context: &'static str,
        /// candle's error.
        #[source]
        source: candle_core::Error,
    },
}

pub(crate) trait Ctx<T> {
    fn ctx(self, context: &'static str) -> Result<T, ProbeError>;
}

impl<T> Ctx<T> for candle_core::Result<T> {
    fn ctx(self, context: &'static str) -> Result<T, ProbeError> {
        self.map_err(|source| ProbeError::Candle { context, source })
    }
}

/// Rollouts batched into a padded [N, T, D] tensor (zeros past each rollout's end) with labels.
#[derive(Debug, Clone)]
pub struct PaddedSet {
    /// N, rollouts.
    pub n: usize,
    /// T, the longest rollout's length.
    pub t_max: usize,
    /// D, the hidden dimension.
    pub dim: usize,
    /// [N, T, D] f32.
    pub x: Tensor,
    /// Steps per rollout.
    pub steps: Vec<usize>,
    /// Per rollout: labelled failure.
    pub failure: Vec<bool>,
}

/// The most memory probe training may be planned to need (issue 28): 32 GiB.
pub const MAX_TRAIN_BYTES: u64 = 32 << 30;

/// Bytes training a probe of `kind` with `hidden_units` on `rows` rollouts of `t_max` steps
/// of `dim` values needs, estimated: f32 weights, gradients and two Adam moments, plus the
/// hidden activations of every step (four gate-widths for an LSTM, ×2 for the backward pass).
pub fn memory_estimate_bytes(
    kind: ProbeKind,
    hidden_units: usize,
    dim: usize,
    rows: usize,
    t_max: usize,
) -> u128 {
    let (h, d) = (hidden_units as u128, dim as u128);
    let (params, width) = match kind {
        ProbeKind::Mlp => (d * h + 2 * h + 1, h),
        ProbeKind::Lstm => (4 * h * (d + h) + 9 * h + 1, 4 * h),
    };
    4 * (4 * params + 2 * rows as u128 * t_max as u128 * width)
}

/// The most values a padded set may hold (N × T_max × D; 4 GiB of f32).
pub const MAX_PADDED_VALUES: usize = 1 << 30;

impl PaddedSet {
    /// Pads pooled hidden states of `rollouts`; refuses a set over [`MAX_PADDED_VALUES`].
    pub fn from_rollouts(rollouts: &[&RolloutData], pooling: Pooling) -> Result<Self, ProbeError> {
        let n = rollouts.len();
        let t_max = rollouts.iter().map(|r| r.steps()).max().unwrap_or(0);
        let dim = rollouts.first().map(|r| r.hidden.dim()).unwrap_or(0);
        let values = n
            .checked_mul(t_max)
            .and_then(|x| x.checked_mul(dim))
            .filter(|&v| v <= MAX_PADDED_VALUES)
            .ok_or_else(|| ProbeError::Shape {
                index: 0,
                message: format!(
                    "{n} rollouts padded to the longest, {t_max} steps × D = {dim}, exceed \
                     {MAX_PADDED_VALUES} values ({} GiB)",
                    MAX_PADDED_VALUES >> 28
                ),
            })?;
        let mut data = vec![0.0f32; values];
        for (i, r) in rollouts.iter().enumerate() {
            let pooled = r.hidden.pooled(pooling);
            if r.hidden.dim() != dim || pooled.len() != r.steps() * dim {
                return Err(ProbeError::Shape {
                    index: i,
                    message: format!(
                        "hidden is {}×{} after pooling, expected D = {dim}",
                        r.steps(),
                        r.hidden.dim()
                    ),
                });
            }
            let len = (r.steps() * dim).min(t_max * dim);
            data[i * t_max * dim..i * t_max * dim + len].copy_from_slice(&pooled[..len]);
        }
        let x = Tensor::from_vec(data, (n, t_max, dim), &Device::Cpu).ctx("padding")?;
        Ok(PaddedSet {
            n,
            t_max,
            dim,
            x,
            steps: rollouts.iter().map(|r| r.steps()).collect(),
            failure: rollouts.iter().map(|r| r.label == Label::Failure).collect(),
        })
    }

    /// [N, T] mask: 1 where a step exists.
    fn mask_rows(&self, rows: &[usize]) -> Vec<f32> {
        let mut m = vec![0.0f32; rows.len() * self.t_max];
        for (k, &i) in rows.iter().enumerate() {
            m[k * self.t_max..k * self.t_max + self.steps[i]].fill(1.0);
        }
        m
    }

    fn select(&self, rows: &[usize]) -> Result<Tensor, ProbeError> {
        // Consecutive rows are a zero-copy view.
        if let (Some(&first), Some(&last)) = (rows.first(), rows.last())
            && last + 1 == first + rows.len()
            && rows.windows(2).all(|w| w[1] == w[0] + 1)
        {
            return self.x.narrow(0, first, rows.len()).ctx("batch view");
        }
        let idx: Vec<u32> = rows.iter().map(|&i| i as u32).collect();
        let idx = Tensor::from_vec(idx, rows.len(), &Device::Cpu).ctx("batch index")?;
        self.x.index_select(&idx, 0).ctx("batch select")
    }
}

/// Per-dimension affine normalisation x ↦ (x − mean)/sd.
#[derive(Debug, Clone)]
pub struct Normalizer {
    mean: Tensor,
    inv_sd: Tensor,
}

impl Normalizer {
    /// Statistics over the valid steps of `rows` of `set`.
    fn fit(set: &PaddedSet, rows: &[usize]) -> Result<Self, ProbeError> {
        let d_n = set.dim;
        let mut sum = vec![0.0f64; d_n];
        let mut sq = vec![0.0f64; d_n];
        let mut count = 0usize;
        for chunk in rows.chunks(128) {
            let xb = set.select(chunk)?;
            let v: Vec<f32> = xb
                .flatten_all()
                .ctx("normaliser")?
                .to_vec1()
                .ctx("normaliser")?;
            for (k, &i) in chunk.iter().enumerate() {
                for t in 0..set.steps[i] {
                    let row = &v[(k * set.t_max + t) * d_n..(k * set.t_max + t + 1) * d_n];
                    for j in 0..d_n {
                        let x = row[j] as f64;
                        sum[j] += x;
                        sq[j] += x * x;
                    }
                }
                count += set.steps[i];
            }
        }
        let c = count.max(1) as f64;
        let mean: Vec<f32> = sum.iter().map(|s| (s / c) as f32).collect();
        let inv_sd: Vec<f32> = sum
            .iter()
            .zip(&sq)
            .map(|(s, q)| {
                let m = s / c;
                let var = (q / c - m * m).max(0.0);
                (1.0 / var.sqrt().max(1e-6)) as f32
            })
            .collect();
        Ok(Normalizer {
            mean: Tensor::from_vec(mean, d_n, &Device::Cpu).ctx("normaliser")?,
            inv_sd: Tensor::from_vec(inv_sd, d_n, &Device::Cpu).ctx("normaliser")?,
        })
    }

    /// Applies to a [B, T, D] batch (padding rows are masked later, so they need not stay 0).
    fn apply(&self, x: &Tensor) -> Result<Tensor, ProbeError> {
        x.broadcast_sub(&self.mean)
            .and_then(|y| y.broadcast_mul(&self.inv_sd))
            .ctx("normalise")
    }
}

/// What happened during training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrainReport {
    /// Epochs run (early stopping may end before the budget).
    pub epochs: usize,
    /// Epoch with the lowest validation loss, whose weights are kept.
    pub best_epoch: usize,
    /// That validation loss.
    pub best_val_loss: f64,
    /// Rollouts trained on.
    pub train_rollouts: usize,
    /// Rollouts held out for early stopping.
    pub val_rollouts: usize,
    /// Seconds spent in optimisation steps (excluding validation).
    pub step_secs: f64,
    /// Seconds including validation.
    pub total_secs: f64,
    /// Floating-point operations of the optimisation steps (matrix products, counted analytically).
    pub step_flops: f64,
}

/// A trained probe: scores rollouts.
#[derive(Debug, Clone)]
pub struct Probe {
    model: Model,
    norm: Option<Normalizer>,
}

#[derive(Debug, Clone)]
enum Model {
    Mlp(mlp::Mlp),
    Lstm(lstm::Lstm),
}

/// Batch handed to a model step: normalised inputs, mask and per-rollout coefficients.
pub(crate) struct Batch {
    /// [B, T, D].
    pub x: Tensor,
    pub mask_host: Vec<f32>,
    pub steps: Vec<usize>,
    pub failure: Vec<bool>,
    /// Class weight per rollout, N/(n_c+1) with counts of the training rows.
    pub weight: Vec<f32>,
}

fn class_weights(failure: &[bool]) -> (f32, f32) {
    let n = failure.len() as f32;
    let n_fail = failure.iter().filter(|&&f| f).count() as f32;
    (n / (n - n_fail + 1.0), n / (n_fail + 1.0))
}

fn make_batch(
    set: &PaddedSet,
    rows: &[usize],
    norm: Option<&Normalizer>,
    weights: (f32, f32),
) -> Result<Batch, ProbeError> {
    let x = set.select(rows)?;
    let x = match norm {
        Some(n) => n.apply(&x)?,
        None => x,
    };
    let mask_host = set.mask_rows(rows);
    let failure: Vec<bool> = rows.iter().map(|&i| set.failure[i]).collect();
    Ok(Batch {
        x,
        mask_host,
        steps: rows.iter().map(|&i| set.steps[i]).collect(),
        weight: failure
            .iter()
            .map(|&f| if f { weights.1 } else { weights.0 })
            .collect(),
        failure,
    })
}

/// Stratified train/validation split of `rows`.
fn stratified_split(
    set: &PaddedSet,
    rows: &[usize],
    frac: f64,
    rng: &mut ChaCha8Rng,
) -> (Vec<usize>, Vec<usize>) {
    let mut train = Vec::new();
    let mut val = Vec::new();
    for class in [false, true] {
        let mut c: Vec<usize> = rows
            .iter()
            .copied()
            .filter(|&i| set.failure[i] == class)
            .collect();
        c.shuffle(rng);
        let k = if c.len() >= 2 {
            ((frac * c.len() as f64).round() as usize).min(c.len() - 1)
        } else {
            0
        };
        val.extend_from_slice(&c[..k]);
        train.extend_from_slice(&c[k..]);
    }
    train.sort_unstable();
    val.sort_unstable();
    (train, val)
}

/// Trains a probe on `rows` of `set` with seed `seed`; `on_epoch` is called after every epoch.
pub fn train(
    set: &PaddedSet,
    rows: &[usize],
    cfg: &ProbeConfig,
    seed: u64,
    mut on_epoch: impl FnMut(usize),
) -> Result<(Probe, TrainReport), ProbeError> {
    cfg.validate()?;
    if rows.is_empty() {
        return Err(ProbeError::Empty {
            what: "probe training set",
        });
    }
    let need = memory_estimate_bytes(cfg.kind, cfg.hidden_units, set.dim, rows.len(), set.t_max);
    if need > MAX_TRAIN_BYTES as u128 {
        return Err(ProbeError::Config {
            field: "hidden_units",
            message: format!(
                "{} units on {}-d states ({} rollouts × {} steps) need about {:.1} GiB; the limit is {} GiB",
                cfg.hidden_units,
                set.dim,
                rows.len(),
                set.t_max,
                need as f64 / f64::from(1u32 << 30),
                MAX_TRAIN_BYTES >> 30
            ),
        });
    }
    let t0 = std::time::Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (train_rows, val_rows) = stratified_split(set, rows, cfg.val_fraction, &mut rng);
    let norm = if cfg.z_normalize {
        Some(Normalizer::fit(set, &train_rows)?)
    } else {
        None
    };
    // Normalise the whole set once; batches are then plain row selections.
    let normed;
    let set = match &norm {
        Some(n) => {
            normed = PaddedSet {
                x: n.apply(&set.x)?,
                ..set.clone()
            };
            &normed
        }
        None => set,
    };
    let train_failure: Vec<bool> = train_rows.iter().map(|&i| set.failure[i]).collect();
    let weights = class_weights(&train_failure);
    let mut model = match cfg.kind {
        ProbeKind::Mlp => Model::Mlp(mlp::Mlp::new(set.dim, cfg.hidden_units, &mut rng)?),
        ProbeKind::Lstm => Model::Lstm(lstm::Lstm::new(set.dim, cfg.hidden_units, &mut rng)?),
    };
    let mut adam = Adam::new(cfg.learning_rate, model.params().len());
    let val_set = if val_rows.is_empty() {
        None
    } else {
        let val_failure: Vec<bool> = val_rows.iter().map(|&i| set.failure[i]).collect();
        Some(make_batch(
            set,
            &val_rows,
            None,
            class_weights(&val_failure),
        )?)
    };
    let batch = if cfg.batch_rollouts == 0 {
        train_rows.len()
    } else {
        cfg.batch_rollouts
    };
    let mut best = (f64::INFINITY, 0usize, model.clone());
    let mut step_secs = 0.0;
    let mut step_flops = 0.0;
    let mut epochs = 0;
    let mut order = train_rows.clone();
    for epoch in 1..=cfg.max_epochs {
        epochs = epoch;
        order.shuffle(&mut rng);
        let mut train_loss = 0.0;
        for chunk in order.chunks(batch) {
            let b = make_batch(set, chunk, None, weights)?;
            let ts = std::time::Instant::now();
            let (loss, grads) = model.loss_and_grads(&b, cfg.l2_lambda)?;
            adam.step(model.params_mut(), &grads)?;
            step_secs += ts.elapsed().as_secs_f64();
            step_flops += model.step_flops(chunk.len() * set.t_max);
            train_loss += loss * chunk.len() as f64;
        }
        train_loss /= order.len() as f64;
        let val_loss = match &val_set {
            Some(v) => model.loss(v)?,
            None => train_loss,
        };
        on_epoch(epoch);
        let tol = cfg.min_delta * best.0.abs().clamp(1e-3, f64::MAX);
        if !best.0.is_finite() || val_loss < best.0 - tol {
            best = (val_loss, epoch, model.clone());
        } else if epoch >= cfg.min_epochs && epoch - best.1 >= cfg.patience {
            break;
        }
        if !val_loss.is_finite() {
            break;
        }
    }
    let report = TrainReport {
        epochs,
        best_epoch: best.1,
        best_val_loss: best.0,
        train_rollouts: train_rows.len(),
        val_rollouts: val_rows.len(),
        step_secs,
        total_secs: t0.elapsed().as_secs_f64(),
        step_flops,
    };
    Ok((
        Probe {
            model: best.2,
            norm,
        },
        report,
    ))
}

impl Probe {
    /// The architecture.
    pub fn kind(&self) -> ProbeKind {
        match self.model {
            Model::Mlp(_) => ProbeKind::Mlp,
            Model::Lstm(_) => ProbeKind::Lstm,
        }
    }

    /// The probe as named tensors, the input normalisation folded into the first layer, so
    /// that [`Probe::from_tensors`] scores raw hidden states exactly as this probe does.
    pub fn to_tensors(&self) -> Result<Vec<(String, Tensor)>, ProbeError> {
        let model = match &self.norm {
            Some(n) => self.model.fold_input(n)?,
            None => self.model.clone(),
        };
        let names: &[&str] = match &model {
            Model::Mlp(_) => &mlp::Mlp::NAMES,
            Model::Lstm(_) => &lstm::Lstm::NAMES,
        };
        Ok(names
            .iter()
            .zip(model.params())
            .map(|(n, t)| (n.to_string(), t.clone()))
            .collect())
    }

    /// Rebuilds a probe saved with [`Probe::to_tensors`].
    pub fn from_tensors(
        kind: ProbeKind,
        tensors: &std::collections::HashMap<String, Tensor>,
    ) -> Result<Probe, ProbeError> {
        fn take<const N: usize>(
            names: [&str; N],
            tensors: &std::collections::HashMap<String, Tensor>,
        ) -> Result<[Tensor; N], ProbeError> {
            let mut out = Vec::with_capacity(N);
            for name in names {
                let t = tensors.get(name).ok_or_else(|| ProbeError::MissingTensor {
                    name: name.to_string(),
                })?;
                out.push(t.to_dtype(candle_core::DType::F32).ctx("saved probe")?);
            }
            out.try_into().map_err(|_| ProbeError::MissingTensor {
                name: names.join(", "),
            })
        }
        let model = match kind {
            ProbeKind::Mlp => Model::Mlp(
                mlp::Mlp::from_params(take(mlp::Mlp::NAMES, tensors)?).ctx("saved probe")?,
            ),
            ProbeKind::Lstm => Model::Lstm(
                lstm::Lstm::from_params(take(lstm::Lstm::NAMES, tensors)?).ctx("saved probe")?,
            ),
        };
        Ok(Probe { model, norm: None })
    }

    /// Input width D.
    pub fn input_dim(&self) -> usize {
        match &self.model {
            Model::Mlp(m) => m.dim(),
            Model::Lstm(m) => m.dim(),
        }
    }

    /// Score curves s_t for `rows` of `set` (each of its rollout's length).
    pub fn score(&self, set: &PaddedSet, rows: &[usize]) -> Result<Vec<Vec<f32>>, ProbeError> {
        // Fold the normalisation into the first layer instead of normalising every input.
        let model = match &self.norm {
            Some(n) => self.model.fold_input(n)?,
            None => self.model.clone(),
        };
        let mut out = Vec::with_capacity(rows.len());
        for chunk in rows.chunks(256) {
            let x = set.select(chunk)?;
            let p = model.probs_x(&x)?;
            let p: Vec<f32> = p.flatten_all().ctx("score")?.to_vec1().ctx("score")?;
            for (k, &i) in chunk.iter().enumerate() {
                let t_n = set.steps[i];
                let row = &p[k * set.t_max..k * set.t_max + t_n];
                out.push(match self.model {
                    Model::Mlp(_) => row
                        .iter()
                        .scan(0.0f32, |acc, &v| {
                            *acc += v;
                            Some(*acc)
                        })
                        .collect(),
                    Model::Lstm(_) => row.to_vec(),
                });
            }
        }
        Ok(out)
    }
}

impl Model {
    fn params(&self) -> Vec<&Tensor> {
        match self {
            Model::Mlp(m) => m.params(),
            Model::Lstm(m) => m.params(),
        }
    }

    fn params_mut(&mut self) -> Vec<&mut Tensor> {
        match self {
            Model::Mlp(m) => m.params_mut(),
            Model::Lstm(m) => m.params_mut(),
        }
    }

    fn loss_and_grads(&self, b: &Batch, l2: f64) -> Result<(f64, Vec<Tensor>), ProbeError> {
        match self {
            Model::Mlp(m) => m.loss_and_grads(b, l2),
            Model::Lstm(m) => m.loss_and_grads(b, l2),
        }
    }

    /// Data loss without L2.
    fn loss(&self, b: &Batch) -> Result<f64, ProbeError> {
        match self {
            Model::Mlp(m) => m.loss(b),
            Model::Lstm(m) => m.loss(b),
        }
    }

    /// Per-step sigmoid outputs [B, T] of a [B, T, D] input.
    fn probs_x(&self, x: &Tensor) -> Result<Tensor, ProbeError> {
        match self {
            Model::Mlp(m) => m.probs(x),
            Model::Lstm(m) => m.probs(x),
        }
    }

    /// The same model on raw inputs: (x − mean)·inv_sd folded into the first layer's weights and bias.
    fn fold_input(&self, n: &Normalizer) -> Result<Model, ProbeError> {
        let fold = |w: &Tensor, b: &Tensor| -> candle_core::Result<(Tensor, Tensor)> {
            let d = n.inv_sd.dim(0)?;
            let w2 = w.broadcast_mul(&n.inv_sd.reshape((d, 1))?)?;
            let shift = (n.mean.neg()? * &n.inv_sd)?.reshape((1, d))?;
            let b2 = (b + shift.matmul(w)?.flatten_all()?)?;
            Ok((w2, b2))
        };
        Ok(match self {
            Model::Mlp(m) => Model::Mlp(m.with_first_layer(fold).ctx("fold normalisation")?),
            Model::Lstm(m) => Model::Lstm(m.with_first_layer(fold).ctx("fold normalisation")?),
        })
    }

    fn step_flops(&self, rows: usize) -> f64 {
        match self {
            Model::Mlp(m) => m.step_flops(rows),
            Model::Lstm(m) => m.step_flops(rows),
        }
    }
}

/// Uniform(−1/√fan_in, 1/√fan_in) tensor (PyTorch's default Linear init), seeded.
pub(crate) fn uniform(
    rng: &mut ChaCha8Rng,
    shape: (usize, usize),
    fan_in: usize,
) -> Result<Tensor, ProbeError> {
    let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
    let v: Vec<f32> = (0..shape.0 * shape.1)
        .map(|_| rng.gen_range(-bound..bound))
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu).ctx("init")
}

/// Adam (β = 0.9, 0.999, ε = 1e-8) over plain tensors.
struct Adam {
    lr: f64,
    t: i32,
    m: Vec<Option<Tensor>>,
    v: Vec<Option<Tensor>>,
}

impl Adam {
    fn new(lr: f64, n: usize) -> Self {
        Adam {
            lr,
            t: 0,
            m: vec![None; n],
            v: vec![None; n],
        }
    }

    fn step(&mut self, params: Vec<&mut Tensor>, grads: &[Tensor]) -> Result<(), ProbeError> {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        const EPS: f64 = 1e-8;
        self.t += 1;
        let c1 = 1.0 - B1.powi(self.t);
        let c2 = 1.0 - B2.powi(self.t);
        for (k, (p, g)) in params.into_iter().zip(grads).enumerate() {
            let upd = (|| -> candle_core::Result<(Tensor, Tensor, Tensor)> {
                let m = match &self.m[k] {
                    Some(m) => ((m * B1)? + (g * (1.0 - B1))?)?,
                    None => (g * (1.0 - B1))?,
                };
                let g2 = g.sqr()?;
                let v = match &self.v[k] {
                    Some(v) => ((v * B2)? + (g2 * (1.0 - B2))?)?,
                    None => (g2 * (1.0 - B2))?,
                };
                let denom = ((&v / c2)?.sqrt()? + EPS)?;
                let step = ((&m / c1)? / denom)?;
                let new_p = (&*p - (step * self.lr)?)?;
                Ok((m, v, new_p))
            })()
            .ctx("adam")?;
            self.m[k] = Some(upd.0);
            self.v[k] = Some(upd.1);
            *p = upd.2;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
