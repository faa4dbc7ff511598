//! The language and state embeddings, the fused trunk, the heads, the loss and AdamW, around
//! the two cameras ([`super::camera`]).

use super::camera;
use super::kernel::{self, Threads, input_grad, linear, linear_grads};
use super::{FusedNet, Input, camera_threads};
use crate::policy::learned::features::STATE_FEATURES;
use crate::policy::learned::model::AUX_DIM;

fn sized(v: &mut Vec<f32>, n: usize) {
    v.resize(n, 0.0);
}

impl FusedNet {
    /// The forward pass, keeping what the backward pass needs.
    pub(super) fn forward(&mut self, input: &Input<'_>, b: usize) -> Result<(), String> {
        let d = self.dims(b);
        let s = self.shape;
        let co = d.cam_out();
        let fused_w = 2 * co + s.lang_dim + s.state_dim;
        let Self {
            cams,
            cam_work,
            work: w,
            grid,
            top,
            ..
        } = self;
        if input.prompt.len() != b * s.prompt_buckets
            || input.patches.iter().any(|p| p.len() != b * d.t * d.p)
        {
            return Err(format!(
                "the batch's inputs do not fit the network ({b} samples, {} prompt values, {} and {} patch values)",
                input.prompt.len(),
                input.patches[0].len(),
                input.patches[1].len()
            ));
        }
        sized(&mut w.lang, b * s.lang_dim);
        linear(
            &mut w.lang,
            input.prompt,
            b,
            &top.lang_w.w,
            &top.lang_b.w,
            Threads::One,
        )?;
        for v in &mut w.lang {
            *v = kernel::tanh(*v);
        }
        let cam_threads = camera_threads();
        let [c0, c1] = &*cams;
        let [w0, w1] = cam_work;
        let lang = &w.lang;
        let (r0, r1) = rayon::join(
            || camera::forward(c0, w0, input.patches[0], lang, &d, grid, cam_threads),
            || camera::forward(c1, w1, input.patches[1], lang, &d, grid, cam_threads),
        );
        r0?;
        r1?;
        for v in [&mut w.state, &mut w.state_arg, &mut w.state_tanh] {
            sized(v, b * s.state_dim);
        }
        linear(
            &mut w.state,
            input.state,
            b,
            &top.state_w.w,
            &top.state_b.w,
            Threads::One,
        )?;
        kernel::gelu_rows(&mut w.state, &mut w.state_arg, &mut w.state_tanh);
        sized(&mut w.fused, b * fused_w);
        for bi in 0..b {
            let row = &mut w.fused[bi * fused_w..(bi + 1) * fused_w];
            let (a, rest) = row.split_at_mut(co);
            let (wr, rest) = rest.split_at_mut(co);
            let (l, st) = rest.split_at_mut(s.lang_dim);
            a.copy_from_slice(&w0.out[bi * co..(bi + 1) * co]);
            wr.copy_from_slice(&w1.out[bi * co..(bi + 1) * co]);
            l.copy_from_slice(&w.lang[bi * s.lang_dim..(bi + 1) * s.lang_dim]);
            st.copy_from_slice(&w.state[bi * s.state_dim..(bi + 1) * s.state_dim]);
        }
        let hd = s.hidden_dim;
        for v in [
            &mut w.f1,
            &mut w.f1_arg,
            &mut w.f1_tanh,
            &mut w.hidden,
            &mut w.f2_arg,
            &mut w.f2_tanh,
        ] {
            sized(v, b * hd);
        }
        linear(
            &mut w.f1,
            &w.fused,
            b,
            &top.fuse1_w.w,
            &top.fuse1_b.w,
            Threads::One,
        )?;
        kernel::gelu_rows(&mut w.f1, &mut w.f1_arg, &mut w.f1_tanh);
        linear(
            &mut w.hidden,
            &w.f1,
            b,
            &top.fuse2_w.w,
            &top.fuse2_b.w,
            Threads::One,
        )?;
        kernel::gelu_rows(&mut w.hidden, &mut w.f2_arg, &mut w.f2_tanh);
        sized(&mut w.actions, b * s.horizon * 7);
        sized(&mut w.aux, b * AUX_DIM);
        linear(
            &mut w.actions,
            &w.hidden,
            b,
            &top.act_w.w,
            &top.act_b.w,
            Threads::One,
        )?;
        linear(
            &mut w.aux,
            &w.hidden,
            b,
            &top.aux_w.w,
            &top.aux_b.w,
            Threads::One,
        )
    }

    /// The loss against the normalised targets, and its gradient with respect to the two
    /// heads' outputs (candle's: `|x|`'s derivative is 1 at 0).
    pub(super) fn loss_grad(
        &mut self,
        actions: &[f32],
        aux: &[f32],
        aux_weight: f32,
        b: usize,
    ) -> Result<f64, String> {
        let w = &mut self.work;
        if actions.len() != w.actions.len() || aux.len() != w.aux.len() {
            return Err(format!(
                "the batch has {} action and {} auxiliary targets for {b} samples",
                actions.len(),
                aux.len()
            ));
        }
        let l1 = |out: &[f32], target: &[f32], grad: &mut Vec<f32>, scale: f32| {
            sized(grad, out.len());
            let n = out.len().max(1) as f32;
            let mut sum = 0.0f64;
            for ((g, o), t) in grad.iter_mut().zip(out).zip(target) {
                let diff = o - t;
                sum += f64::from(diff.abs());
                *g = if diff >= 0.0 { scale / n } else { -scale / n };
            }
            sum / f64::from(n)
        };
        let act = l1(&w.actions, actions, &mut w.dact, 1.0);
        let aux = l1(&w.aux, aux, &mut w.daux, aux_weight);
        Ok(act + f64::from(aux_weight) * aux)
    }

    /// The backward pass: every slot's gradient.
    pub(super) fn backward(&mut self, input: &Input<'_>, b: usize) -> Result<(), String> {
        let d = self.dims(b);
        let s = self.shape;
        let co = d.cam_out();
        let fused_w = 2 * co + s.lang_dim + s.state_dim;
        let hd = s.hidden_dim;
        let Self {
            cams,
            cam_work,
            work: w,
            grid,
            top,
            ..
        } = self;
        linear_grads(
            &mut top.act_w.g,
            &mut top.act_b.g,
            &w.hidden,
            &w.dact,
            b,
            Threads::One,
        )?;
        linear_grads(
            &mut top.aux_w.g,
            &mut top.aux_b.g,
            &w.hidden,
            &w.daux,
            b,
            Threads::One,
        )?;
        sized(&mut w.dhidden, b * hd);
        input_grad(
            &mut w.dhidden,
            &w.dact,
            &top.act_w.w,
            b,
            false,
            Threads::One,
        )?;
        input_grad(&mut w.dhidden, &w.daux, &top.aux_w.w, b, true, Threads::One)?;
        kernel::gelu_backward(&mut w.dhidden, &w.f2_arg, &w.f2_tanh);
        linear_grads(
            &mut top.fuse2_w.g,
            &mut top.fuse2_b.g,
            &w.f1,
            &w.dhidden,
            b,
            Threads::One,
        )?;
        sized(&mut w.df1, b * hd);
        input_grad(
            &mut w.df1,
            &w.dhidden,
            &top.fuse2_w.w,
            b,
            false,
            Threads::One,
        )?;
        kernel::gelu_backward(&mut w.df1, &w.f1_arg, &w.f1_tanh);
        linear_grads(
            &mut top.fuse1_w.g,
            &mut top.fuse1_b.g,
            &w.fused,
            &w.df1,
            b,
            Threads::One,
        )?;
        sized(&mut w.dfused, b * fused_w);
        input_grad(
            &mut w.dfused,
            &w.df1,
            &top.fuse1_w.w,
            b,
            false,
            Threads::One,
        )?;
        // The state embedding's gradient, reusing its activation buffer (no longer needed).
        let sd = s.state_dim;
        for bi in 0..b {
            let from = &w.dfused[bi * fused_w + 2 * co + s.lang_dim..(bi + 1) * fused_w];
            w.state[bi * sd..(bi + 1) * sd].copy_from_slice(from);
        }
        kernel::gelu_backward(&mut w.state, &w.state_arg, &w.state_tanh);
        linear_grads(
            &mut top.state_w.g,
            &mut top.state_b.g,
            input.state,
            &w.state,
            b,
            Threads::One,
        )?;
        debug_assert_eq!(top.state_w.g.len(), STATE_FEATURES * sd);
        let cam_threads = camera_threads();
        let [c0, c1] = cams;
        let [w0, w1] = cam_work;
        let (lang, dfused) = (&w.lang, &w.dfused);
        let (r0, r1) = rayon::join(
            || {
                let g = (dfused.as_slice(), fused_w, 0);
                camera::backward(c0, w0, g, input.patches[0], lang, &d, grid, cam_threads)
            },
            || {
                let g = (dfused.as_slice(), fused_w, co);
                camera::backward(c1, w1, g, input.patches[1], lang, &d, grid, cam_threads)
            },
        );
        r0?;
        r1?;
        let l = s.lang_dim;
        sized(&mut w.dlang, b * l);
        for bi in 0..b {
            for j in 0..l {
                let i = bi * l + j;
                let g = w.dfused[bi * fused_w + 2 * co + j] + w0.dlang[i] + w1.dlang[i];
                w.dlang[i] = g * (1.0 - w.lang[i] * w.lang[i]);
            }
        }
        linear_grads(
            &mut top.lang_w.g,
            &mut top.lang_b.g,
            input.prompt,
            &w.dlang,
            b,
            Threads::One,
        )
    }

    /// One AdamW update of every slot from its gradient (the formulas of
    /// [`crate::policy::learned::optim::AdamW::step`]; biases and positions are not decayed).
    pub(super) fn adamw(&mut self, lr: f64) {
        self.step += 1;
        let p = self.adam;
        let t = self.step as i32;
        let scale_m = (1.0 / (1.0 - p.beta1.powi(t))) as f32;
        let scale_v = (1.0 / (1.0 - p.beta2.powi(t))) as f32;
        let (b1, b2) = (p.beta1 as f32, p.beta2 as f32);
        let (c1, c2) = ((1.0 - p.beta1) as f32, (1.0 - p.beta2) as f32);
        let (eps, lr32) = (p.eps as f32, lr as f32);
        for slot in self.slots_mut() {
            let decay = if slot.name.ends_with(".w") {
                p.weight_decay
            } else {
                0.0
            };
            let shrink = (1.0 - lr * decay) as f32;
            for (((w, g), m), v) in slot
                .w
                .iter_mut()
                .zip(&slot.g)
                .zip(slot.m.iter_mut())
                .zip(slot.v.iter_mut())
            {
                *m = *m * b1 + g * c1;
                *v = *v * b2 + g * g * c2;
                let update = (*m * scale_m) / ((*v * scale_v).sqrt() + eps);
                *w = *w * shrink - update * lr32;
            }
        }
    }
}
