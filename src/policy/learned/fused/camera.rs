//! One camera's encoder, forward with its saved activations and backward by hand: patches →
//! Linear + pos → FiLM → GELU → residual MLP → spatial-softmax keypoints and mean token
//! (`model.rs`, `Net::camera`).

use super::kernel::{self, Mat, Threads, input_grad, linear, linear_grads, matmul};
use super::{Dims, Slot};

/// The parameters of one camera (`<cam>.patch.w`, …), each with its gradient and moments.
#[derive(Debug)]
pub(super) struct CamSlots {
    pub(super) patch_w: Slot,
    pub(super) patch_b: Slot,
    pub(super) pos: Slot,
    pub(super) film_w: Slot,
    pub(super) film_b: Slot,
    pub(super) mlp1_w: Slot,
    pub(super) mlp1_b: Slot,
    pub(super) mlp2_w: Slot,
    pub(super) mlp2_b: Slot,
    pub(super) kp_w: Slot,
    pub(super) kp_b: Slot,
}

impl CamSlots {
    /// The names after `<cam>.`, in the order of [`CamSlots::slots_mut`].
    pub(super) const NAMES: [&'static str; 11] = [
        "patch.w", "patch.b", "pos", "film.w", "film.b", "mlp1.w", "mlp1.b", "mlp2.w", "mlp2.b",
        "kp.w", "kp.b",
    ];

    pub(super) fn slots_mut(&mut self) -> [&mut Slot; 11] {
        [
            &mut self.patch_w,
            &mut self.patch_b,
            &mut self.pos,
            &mut self.film_w,
            &mut self.film_b,
            &mut self.mlp1_w,
            &mut self.mlp1_b,
            &mut self.mlp2_w,
            &mut self.mlp2_b,
            &mut self.kp_w,
            &mut self.kp_b,
        ]
    }

    pub(super) fn from_slots(s: [Slot; 11]) -> Self {
        let [
            patch_w,
            patch_b,
            pos,
            film_w,
            film_b,
            mlp1_w,
            mlp1_b,
            mlp2_w,
            mlp2_b,
            kp_w,
            kp_b,
        ] = s;
        Self {
            patch_w,
            patch_b,
            pos,
            film_w,
            film_b,
            mlp1_w,
            mlp1_b,
            mlp2_w,
            mlp2_b,
            kp_w,
            kp_b,
        }
    }
}

/// One camera's activations (rows `b·T + t`), kept from the forward pass for the backward
/// one, and its gradient buffers; reused from step to step.
#[derive(Debug, Default)]
pub(super) struct CamWork {
    /// Patch embedding plus bias and position `[bT, D]`.
    z1: Vec<f32>,
    /// FiLM output, GELU's argument `[bT, D]`, and its tanh.
    u: Vec<f32>,
    u_tanh: Vec<f32>,
    /// Tokens after the GELU `[bT, D]`.
    x: Vec<f32>,
    /// MLP pre-activation `[bT, M]`, its tanh, and the activation.
    h0: Vec<f32>,
    h_tanh: Vec<f32>,
    h: Vec<f32>,
    /// Tokens after the residual MLP `[bT, D]`.
    y: Vec<f32>,
    /// Keypoint logits `[bT, K]`; in the backward pass their gradient.
    logits: Vec<f32>,
    /// Softmax over the patches `[b, K, T]`.
    attn: Vec<f32>,
    /// FiLM `[b, 2D]` (γ − 1, β); in the backward pass its gradient.
    film: Vec<f32>,
    dfilm: Vec<f32>,
    /// The camera's output `[b, 2K + D]`.
    pub(super) out: Vec<f32>,
    /// Gradient buffers `[bT, D]`, `[bT, M]`.
    dy: Vec<f32>,
    dh: Vec<f32>,
    /// This camera's share of the language gradient `[b, L]`.
    pub(super) dlang: Vec<f32>,
}

fn sized(v: &mut Vec<f32>, n: usize) {
    v.resize(n, 0.0);
}

impl CamWork {
    fn size(&mut self, d: &Dims) {
        let bt = d.b * d.t;
        for v in [
            &mut self.z1,
            &mut self.u,
            &mut self.u_tanh,
            &mut self.x,
            &mut self.y,
        ] {
            sized(v, bt * d.d);
        }
        sized(&mut self.dy, bt * d.d);
        for v in [&mut self.h0, &mut self.h_tanh, &mut self.h, &mut self.dh] {
            sized(v, bt * d.m);
        }
        sized(&mut self.logits, bt * d.k);
        sized(&mut self.attn, bt * d.k);
        sized(&mut self.film, d.b * 2 * d.d);
        sized(&mut self.dfilm, d.b * 2 * d.d);
        sized(&mut self.out, d.b * d.cam_out());
        sized(&mut self.dlang, d.b * d.l);
    }
}

/// The forward pass of one camera: `patches` `[bT, P]`, `lang` `[b, L]` → `w.out`.
pub(super) fn forward(
    p: &CamSlots,
    w: &mut CamWork,
    patches: &[f32],
    lang: &[f32],
    d: &Dims,
    grid: &[f32],
    threads: Threads,
) -> Result<(), String> {
    w.size(d);
    let (b, t, dd, m) = (d.b, d.t, d.d, d.m);
    let bt = b * t;
    matmul(
        &mut w.z1,
        Mat::new(patches, bt, d.p),
        Mat::new(&p.patch_w.w, d.p, dd),
        false,
        threads,
    )?;
    linear(&mut w.film, lang, b, &p.film_w.w, &p.film_b.w, threads)?;
    for bi in 0..b {
        let film = &w.film[bi * 2 * dd..(bi + 1) * 2 * dd];
        let (gamma, beta) = film.split_at(dd);
        for ti in 0..t {
            let r = (bi * t + ti) * dd..(bi * t + ti + 1) * dd;
            let pos = &p.pos.w[ti * dd..(ti + 1) * dd];
            let z1 = &mut w.z1[r.clone()];
            let u = &mut w.u[r.clone()];
            let u_tanh = &mut w.u_tanh[r.clone()];
            let x = &mut w.x[r];
            for j in 0..dd {
                let z = z1[j] + p.patch_b.w[j] + pos[j];
                z1[j] = z;
                u[j] = z * (gamma[j] + 1.0) + beta[j];
                (x[j], u_tanh[j]) = kernel::gelu(u[j]);
            }
        }
    }
    linear(&mut w.h, &w.x, bt, &p.mlp1_w.w, &p.mlp1_b.w, threads)?;
    kernel::gelu_rows(&mut w.h, &mut w.h0, &mut w.h_tanh);
    w.y.copy_from_slice(&w.x);
    matmul(
        &mut w.y,
        Mat::new(&w.h, bt, m),
        Mat::new(&p.mlp2_w.w, m, dd),
        true,
        threads,
    )?;
    kernel::add_rows(&mut w.y, &p.mlp2_b.w);
    linear(&mut w.logits, &w.y, bt, &p.kp_w.w, &p.kp_b.w, threads)?;
    keypoints(w, d, grid);
    Ok(())
}

/// The spatial softmax (over the T patches, per keypoint map), the expected patch
/// coordinates, and the mean token, into `w.out`.
fn keypoints(w: &mut CamWork, d: &Dims, grid: &[f32]) {
    let (t, dd, k) = (d.t, d.d, d.k);
    let width = d.cam_out();
    for bi in 0..d.b {
        let out = &mut w.out[bi * width..(bi + 1) * width];
        for kk in 0..k {
            let a = &mut w.attn[(bi * k + kk) * t..(bi * k + kk + 1) * t];
            let logit = |ti: usize| w.logits[(bi * t + ti) * k + kk];
            let max = (0..t).map(logit).fold(f32::NEG_INFINITY, f32::max);
            let mut sum = 0.0f32;
            for (ti, v) in a.iter_mut().enumerate() {
                *v = kernel::exp(logit(ti) - max);
                sum += *v;
            }
            let (mut gx, mut gy) = (0.0f32, 0.0f32);
            for (ti, v) in a.iter_mut().enumerate() {
                *v /= sum;
                gx += *v * grid[2 * ti];
                gy += *v * grid[2 * ti + 1];
            }
            out[2 * kk] = gx;
            out[2 * kk + 1] = gy;
        }
        let mean = &mut out[2 * k..];
        mean.fill(0.0);
        for ti in 0..t {
            let y = &w.y[(bi * t + ti) * dd..(bi * t + ti + 1) * dd];
            for (m, v) in mean.iter_mut().zip(y) {
                *m += v;
            }
        }
        for m in mean {
            *m /= t as f32;
        }
    }
}

/// The backward pass of one camera, given the gradient of its output (`dout`, row `bi` at
/// `dout[bi·stride + offset..]`): writes every gradient of `p` and `w.dlang`.
#[allow(clippy::too_many_arguments)]
pub(super) fn backward(
    p: &mut CamSlots,
    w: &mut CamWork,
    dout: (&[f32], usize, usize),
    patches: &[f32],
    lang: &[f32],
    d: &Dims,
    grid: &[f32],
    threads: Threads,
) -> Result<(), String> {
    let (b, t, dd, k) = (d.b, d.t, d.d, d.k);
    let bt = b * t;
    let (dout, stride, offset) = dout;
    keypoints_backward(w, d, grid, |bi| {
        &dout[bi * stride + offset..][..d.cam_out()]
    });
    // w.logits now holds dL.
    linear_grads(&mut p.kp_w.g, &mut p.kp_b.g, &w.y, &w.logits, bt, threads)?;
    input_grad(&mut w.dy, &w.logits, &p.kp_w.w, bt, false, threads)?;
    for bi in 0..b {
        let dmean = &dout[bi * stride + offset + 2 * k..][..dd];
        for ti in 0..t {
            let row = &mut w.dy[(bi * t + ti) * dd..(bi * t + ti + 1) * dd];
            for (g, dm) in row.iter_mut().zip(dmean) {
                *g += dm / t as f32;
            }
        }
    }
    linear_grads(&mut p.mlp2_w.g, &mut p.mlp2_b.g, &w.h, &w.dy, bt, threads)?;
    input_grad(&mut w.dh, &w.dy, &p.mlp2_w.w, bt, false, threads)?;
    kernel::gelu_backward(&mut w.dh, &w.h0, &w.h_tanh);
    linear_grads(&mut p.mlp1_w.g, &mut p.mlp1_b.g, &w.x, &w.dh, bt, threads)?;
    // dy becomes the gradient of the tokens after the GELU: the residual plus the MLP's.
    input_grad(&mut w.dy, &w.dh, &p.mlp1_w.w, bt, true, threads)?;
    kernel::gelu_backward(&mut w.dy, &w.u, &w.u_tanh);
    film_backward(p, w, d);
    linear_grads(
        &mut p.patch_w.g,
        &mut p.patch_b.g,
        patches,
        &w.dy,
        bt,
        threads,
    )?;
    linear_grads(&mut p.film_w.g, &mut p.film_b.g, lang, &w.dfilm, b, threads)?;
    input_grad(&mut w.dlang, &w.dfilm, &p.film_w.w, b, false, threads)
}

/// Through the mean token and the spatial softmax: the keypoint logits' gradient into
/// `w.logits` (the mean token's part is added to `dy` by the caller).
fn keypoints_backward<'a>(
    w: &mut CamWork,
    d: &Dims,
    grid: &[f32],
    dout: impl Fn(usize) -> &'a [f32],
) {
    let (t, k) = (d.t, d.k);
    for bi in 0..d.b {
        let g = dout(bi);
        for kk in 0..k {
            let a = &w.attn[(bi * k + kk) * t..(bi * k + kk + 1) * t];
            let (gx, gy) = (g[2 * kk], g[2 * kk + 1]);
            let da = |ti: usize| gx * grid[2 * ti] + gy * grid[2 * ti + 1];
            let dot: f32 = a.iter().enumerate().map(|(ti, &v)| v * da(ti)).sum();
            for (ti, &v) in a.iter().enumerate() {
                w.logits[(bi * t + ti) * k + kk] = v * (da(ti) - dot);
            }
        }
    }
}

/// Through FiLM: `dy` (the gradient of FiLM's output) gives γ's and β's gradients in
/// `w.dfilm`, then becomes the gradient of the patch embedding; `pos` gets its gradient.
fn film_backward(p: &mut CamSlots, w: &mut CamWork, d: &Dims) {
    let (t, dd) = (d.t, d.d);
    w.dfilm.fill(0.0);
    p.pos.g.fill(0.0);
    for bi in 0..d.b {
        let film = &w.film[bi * 2 * dd..(bi + 1) * 2 * dd];
        let (dgamma, dbeta) = w.dfilm[bi * 2 * dd..(bi + 1) * 2 * dd].split_at_mut(dd);
        for ti in 0..t {
            let r = (bi * t + ti) * dd..(bi * t + ti + 1) * dd;
            let z1 = &w.z1[r.clone()];
            let du = &mut w.dy[r];
            let dpos = &mut p.pos.g[ti * dd..(ti + 1) * dd];
            for j in 0..dd {
                dgamma[j] += du[j] * z1[j];
                dbeta[j] += du[j];
                du[j] *= film[j] + 1.0;
                dpos[j] += du[j];
            }
        }
    }
}
