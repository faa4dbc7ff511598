//! The training step without autograd: the network of [`super::model`] written out forward
//! and backward over flat f32 buffers that live from step to step, and AdamW over the same
//! buffers.
//!
//! candle builds a graph of fresh tensors every step and walks it backward; on this small
//! network most of its time goes to allocation, page faults on new buffers and its worker
//! threads waiting on each other (issue 29's profile: the matrix products are 12% of a step).
//! Here every activation the backward pass needs is kept in a buffer sized once, the
//! elementwise work is fused into passes next to the products, and the two cameras, half the
//! work each and independent until the trunk, run side by side on two threads (`rayon::join`)
//! with single-threaded products inside, so no thread waits on a barrier. The products are
//! the `gemm` crate's, as in candle.
//!
//! The function is the network's: the parameter names, shapes and layouts are
//! [`super::model::Net`]'s, a [`FusedNet`] is made from a `Net` and its [`AdamW`] state and
//! written back into them, and its loss, outputs and gradients agree with candle's autograd
//! (the tests bound the difference: `tanh` and `exp` here are vectorised approximations
//! within 3·10⁻⁷, and sums run in another order). Training stays bit-identical per seed: every
//! sum runs in a fixed order whatever the threads.

mod camera;
mod kernel;
mod trunk;

use std::collections::HashMap;

use candle_core::{CpuStorage, Storage, Tensor};

use super::LearnedError;
use super::data::Batch;
use super::features::STATE_FEATURES;
use super::model::{CAMERAS, Net, NetShape};
use super::optim::{AdamW, AdamWParams};
use camera::{CamSlots, CamWork};
use kernel::Threads;

/// One parameter: its values, gradient and AdamW moments.
#[derive(Debug)]
pub(super) struct Slot {
    name: String,
    dims: Vec<usize>,
    pub(super) w: Vec<f32>,
    pub(super) g: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// The sizes of one step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Dims {
    /// Batch.
    pub(super) b: usize,
    /// Patches per image.
    pub(super) t: usize,
    /// Token width.
    pub(super) d: usize,
    /// Token MLP width.
    pub(super) m: usize,
    /// Keypoints.
    pub(super) k: usize,
    /// Values per patch.
    pub(super) p: usize,
    /// Language width.
    pub(super) l: usize,
}

impl Dims {
    /// Width of one camera's output.
    pub(super) fn cam_out(&self) -> usize {
        2 * self.k + self.d
    }
}

/// The parameters outside the cameras.
#[derive(Debug)]
struct TopSlots {
    lang_w: Slot,
    lang_b: Slot,
    state_w: Slot,
    state_b: Slot,
    fuse1_w: Slot,
    fuse1_b: Slot,
    fuse2_w: Slot,
    fuse2_b: Slot,
    act_w: Slot,
    act_b: Slot,
    aux_w: Slot,
    aux_b: Slot,
}

/// The activations and gradients of the trunk, reused from step to step.
#[derive(Debug, Default)]
struct TopWork {
    lang: Vec<f32>,
    state_arg: Vec<f32>,
    state_tanh: Vec<f32>,
    state: Vec<f32>,
    fused: Vec<f32>,
    f1_arg: Vec<f32>,
    f1_tanh: Vec<f32>,
    f1: Vec<f32>,
    f2_arg: Vec<f32>,
    f2_tanh: Vec<f32>,
    hidden: Vec<f32>,
    actions: Vec<f32>,
    aux: Vec<f32>,
    dact: Vec<f32>,
    daux: Vec<f32>,
    dhidden: Vec<f32>,
    df1: Vec<f32>,
    dfused: Vec<f32>,
    dlang: Vec<f32>,
}

/// The network and its optimiser state as flat buffers, with everything one training step
/// needs (see the module docs).
#[derive(Debug)]
pub struct FusedNet {
    shape: NetShape,
    cams: [CamSlots; 2],
    top: TopSlots,
    grid: Vec<f32>,
    cam_work: [CamWork; 2],
    work: TopWork,
    adam: AdamWParams,
    /// AdamW steps taken.
    pub step: u64,
}

fn tensor_err(what: &'static str) -> impl Fn(String) -> LearnedError {
    move |detail| LearnedError::Tensor { what, detail }
}

fn values(t: &Tensor) -> Result<Vec<f32>, String> {
    t.flatten_all()
        .and_then(|t| t.to_vec1::<f32>())
        .map_err(|e| e.to_string())
}

/// The f32 values of a contiguous CPU tensor, borrowed.
fn host<'a>(guard: &'a Storage, t: &Tensor) -> Result<&'a [f32], String> {
    let (a, b) = t
        .layout()
        .contiguous_offsets()
        .ok_or_else(|| format!("a batch tensor of shape {:?} is not contiguous", t.dims()))?;
    match guard {
        Storage::Cpu(CpuStorage::F32(v)) => Ok(&v[a..b]),
        _ => Err(format!(
            "a batch tensor of shape {:?} is not f32 on the CPU",
            t.dims()
        )),
    }
}

/// The threads of each camera's products: the two cameras run side by side, and a pool of
/// four or more threads lends each of them half.
fn camera_threads() -> Threads {
    match rayon::current_num_threads() {
        n if n >= 4 => Threads::Pool(n / 2),
        _ => Threads::One,
    }
}

impl FusedNet {
    /// The buffers of `net` and of `opt`'s moments and step count.
    pub fn new(net: &Net, opt: &AdamW) -> Result<Self, LearnedError> {
        let moments = opt.tensors();
        let slot = |name: String| -> Result<Slot, String> {
            let var = net
                .params
                .get(&name)
                .ok_or_else(|| format!("no parameter `{name}`"))?;
            let w = values(var.as_tensor())?;
            let moment = |prefix: &str| -> Result<Vec<f32>, String> {
                let key = format!("{prefix}.{name}");
                let t = moments
                    .get(&key)
                    .ok_or_else(|| format!("no optimiser moment `{key}`"))?;
                values(t)
            };
            let (m, v) = (moment("m")?, moment("v")?);
            Ok(Slot {
                dims: var.as_tensor().dims().to_vec(),
                g: vec![0.0; w.len()],
                name,
                w,
                m,
                v,
            })
        };
        let err = tensor_err("fused network");
        let cam = |cam: &str| -> Result<CamSlots, String> {
            let mut out = Vec::with_capacity(CamSlots::NAMES.len());
            for n in CamSlots::NAMES {
                out.push(slot(format!("{cam}.{n}"))?);
            }
            let arr: [Slot; 11] = out
                .try_into()
                .map_err(|_| "camera parameter count".to_string())?;
            Ok(CamSlots::from_slots(arr))
        };
        let cams = [
            cam(CAMERAS[0]).map_err(&err)?,
            cam(CAMERAS[1]).map_err(&err)?,
        ];
        let s = |n: &str| slot(n.to_string()).map_err(&err);
        let top = TopSlots {
            lang_w: s("lang.w")?,
            lang_b: s("lang.b")?,
            state_w: s("state.w")?,
            state_b: s("state.b")?,
            fuse1_w: s("fuse1.w")?,
            fuse1_b: s("fuse1.b")?,
            fuse2_w: s("fuse2.w")?,
            fuse2_b: s("fuse2.b")?,
            act_w: s("act.w")?,
            act_b: s("act.b")?,
            aux_w: s("aux.w")?,
            aux_b: s("aux.b")?,
        };
        let shape = net.shape;
        let n = shape.image_px / shape.patch_px.max(1);
        let grid = (0..n * n)
            .flat_map(|i| {
                let c = |v: usize| (2.0 * v as f32 + 1.0) / n as f32 - 1.0;
                [c(i % n), c(i / n)]
            })
            .collect();
        Ok(Self {
            shape,
            cams,
            top,
            grid,
            cam_work: [CamWork::default(), CamWork::default()],
            work: TopWork::default(),
            adam: opt.params,
            step: opt.step,
        })
    }

    fn slots_mut(&mut self) -> Vec<&mut Slot> {
        let [a, b] = &mut self.cams;
        let t = &mut self.top;
        let mut out: Vec<&mut Slot> = a.slots_mut().into_iter().collect();
        out.extend(b.slots_mut());
        out.extend([
            &mut t.lang_w,
            &mut t.lang_b,
            &mut t.state_w,
            &mut t.state_b,
            &mut t.fuse1_w,
            &mut t.fuse1_b,
            &mut t.fuse2_w,
            &mut t.fuse2_b,
            &mut t.act_w,
            &mut t.act_b,
            &mut t.aux_w,
            &mut t.aux_b,
        ]);
        out
    }

    /// Writes the weights into `net`'s variables and the moments and step count into `opt`.
    pub fn write_back(&mut self, net: &Net, opt: &mut AdamW) -> Result<(), LearnedError> {
        let step = self.step;
        let mut moments = HashMap::new();
        let err = |e: candle_core::Error| LearnedError::Tensor {
            what: "writing the fused network back",
            detail: e.to_string(),
        };
        let dev = candle_core::Device::Cpu;
        for s in self.slots_mut() {
            let var = net
                .params
                .get(&s.name)
                .ok_or_else(|| LearnedError::Tensor {
                    what: "writing the fused network back",
                    detail: format!("no parameter `{}`", s.name),
                })?;
            var.set(&Tensor::from_slice(&s.w, s.dims.as_slice(), &dev).map_err(err)?)
                .map_err(err)?;
            for (prefix, data) in [("m", &s.m), ("v", &s.v)] {
                let t = Tensor::from_slice(data, s.dims.as_slice(), &dev).map_err(err)?;
                moments.insert(format!("{prefix}.{}", s.name), t);
            }
        }
        opt.restore(&moments, step)
            .map_err(tensor_err("writing the optimiser back"))
    }

    fn dims(&self, b: usize) -> Dims {
        let s = &self.shape;
        Dims {
            b,
            t: s.tokens(),
            d: s.token_dim,
            m: s.token_mlp_dim,
            k: s.keypoints,
            p: s.patch_len(),
            l: s.lang_dim,
        }
    }

    /// One training step on `batch` at learning rate `lr`: forward, the L1 loss (actions
    /// plus `aux_weight` × auxiliary, as `train.rs`), backward and AdamW. Returns the loss.
    pub fn step(&mut self, batch: &Batch, aux_weight: f64, lr: f64) -> Result<f64, LearnedError> {
        let loss = self.forward_backward(batch, aux_weight)?;
        self.adamw(lr);
        Ok(loss)
    }

    /// Forward, loss and backward: the gradients are left in the slots.
    fn forward_backward(&mut self, batch: &Batch, aux_weight: f64) -> Result<f64, LearnedError> {
        let tensors = [
            &batch.input.patches[0],
            &batch.input.patches[1],
            &batch.input.prompt,
            &batch.input.state,
            &batch.actions,
            &batch.aux,
        ];
        let guards: Vec<_> = tensors.iter().map(|t| t.storage_and_layout().0).collect();
        let err = tensor_err("fused training step");
        let mut v = Vec::with_capacity(tensors.len());
        for (g, t) in guards.iter().zip(tensors) {
            v.push(host(g, t).map_err(&err)?);
        }
        let input = Input {
            patches: [v[0], v[1]],
            prompt: v[2],
            state: v[3],
        };
        let b = input.state.len() / STATE_FEATURES;
        self.forward(&input, b).map_err(&err)?;
        let loss = self
            .loss_grad(v[4], v[5], aux_weight as f32, b)
            .map_err(&err)?;
        self.backward(&input, b).map_err(&err)?;
        Ok(loss)
    }
}

/// Borrowed network inputs (the layouts of [`super::model::NetInput`]).
struct Input<'a> {
    patches: [&'a [f32]; 2],
    prompt: &'a [f32],
    state: &'a [f32],
}

#[cfg(test)]
mod tests;
