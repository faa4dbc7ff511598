//! SAFE-MLP with hand-written gradients.

use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;

use super::{Batch, Ctx, ProbeError, uniform};

#[derive(Debug, Clone)]
pub(crate) struct Mlp {
    /// [D, H].
    w1: Tensor,
    /// [H].
    b1: Tensor,
    /// [H, 1].
    w2: Tensor,
    /// [1].
    b2: Tensor,
    dim: usize,
    hidden: usize,
}

/// Per-step coefficient c_i·(T_i − t) on valid steps, where c_i = ±w_i/(T_i·B) (+ for success).
/// The data loss is Σ_it p_it·cr_it, since Σ_t s_t = Σ_t p_t·(T_i − t) for the running sum s.
fn coef_r(b: &Batch) -> Result<Tensor, ProbeError> {
    let bn = b.steps.len();
    let t_max = b.mask_host.len() / bn.max(1);
    let mut v = vec![0.0f32; bn * t_max];
    for i in 0..bn {
        let t_i = b.steps[i];
        let sign = if b.failure[i] { -1.0 } else { 1.0 };
        let c = sign * b.weight[i] / (t_i as f32 * bn as f32);
        for t in 0..t_i {
            v[i * t_max + t] = c * (t_i - t) as f32;
        }
    }
    Tensor::from_vec(v, (bn * t_max, 1), &Device::Cpu).ctx("mlp coefficients")
}

impl Mlp {
    pub(crate) fn new(dim: usize, hidden: usize, rng: &mut ChaCha8Rng) -> Result<Self, ProbeError> {
        Ok(Mlp {
            w1: uniform(rng, (dim, hidden), dim)?,
            b1: uniform(rng, (1, hidden), dim)?.flatten_all().ctx("init")?,
            w2: uniform(rng, (hidden, 1), hidden)?,
            b2: uniform(rng, (1, 1), hidden)?.flatten_all().ctx("init")?,
            dim,
            hidden,
        })
    }

    /// A copy with (W1, b1) replaced by `f(W1, b1)`.
    pub(crate) fn with_first_layer(
        &self,
        f: impl Fn(&Tensor, &Tensor) -> candle_core::Result<(Tensor, Tensor)>,
    ) -> candle_core::Result<Self> {
        let (w1, b1) = f(&self.w1, &self.b1)?;
        Ok(Mlp {
            w1,
            b1,
            ..self.clone()
        })
    }

    pub(crate) fn params(&self) -> Vec<&Tensor> {
        vec![&self.w1, &self.b1, &self.w2, &self.b2]
    }

    pub(crate) fn dim(&self) -> usize {
        self.dim
    }

    /// Parameter names, in [`Mlp::params`] order.
    pub(crate) const NAMES: [&'static str; 4] = ["w1", "b1", "w2", "b2"];

    /// Rebuilds from parameters in [`Mlp::NAMES`] order (shapes checked).
    pub(crate) fn from_params(p: [Tensor; 4]) -> candle_core::Result<Self> {
        let [w1, b1, w2, b2] = p;
        let (dim, hidden) = w1.dims2()?;
        let ok = b1.dims() == [hidden] && w2.dims() == [hidden, 1] && b2.dims() == [1];
        if !ok {
            return Err(candle_core::Error::Msg(format!(
                "MLP parameter shapes {:?} {:?} {:?} {:?} do not fit together",
                w1.dims(),
                b1.dims(),
                w2.dims(),
                b2.dims()
            )));
        }
        Ok(Mlp {
            w1,
            b1,
            w2,
            b2,
            dim,
            hidden,
        })
    }

    pub(crate) fn params_mut(&mut self) -> Vec<&mut Tensor> {
        vec![&mut self.w1, &mut self.b1, &mut self.w2, &mut self.b2]
    }

    /// Returns (x2 [M, D], z1 [M, H], a [M, H], p [M, 1]).
    fn forward(&self, x: &Tensor) -> candle_core::Result<(Tensor, Tensor, Tensor, Tensor)> {
        let (bn, t_max, _) = x.dims3()?;
        let x2 = x.reshape((bn * t_max, self.dim))?;
        let z1 = x2.matmul(&self.w1)?.broadcast_add(&self.b1)?;
        let a = z1.relu()?;
        let z2 = a.matmul(&self.w2)?.broadcast_add(&self.b2)?;
        let p = candle_nn::ops::sigmoid(&z2)?;
        Ok((x2, z1, a, p))
    }

    pub(crate) fn probs(&self, x: &Tensor) -> Result<Tensor, ProbeError> {
        let (bn, t_max, _) = x.dims3().ctx("mlp probs")?;
        let (_, _, _, p) = self.forward(x).ctx("mlp forward")?;
        p.reshape((bn, t_max)).ctx("mlp probs")
    }

    pub(crate) fn loss(&self, b: &Batch) -> Result<f64, ProbeError> {
        let cr = coef_r(b)?;
        let (_, _, _, p) = self.forward(&b.x).ctx("mlp forward")?;
        (p * cr)
            .and_then(|t| t.sum_all())
            .and_then(|t| t.to_scalar::<f32>())
            .map(f64::from)
            .ctx("mlp loss")
    }

    pub(crate) fn loss_and_grads(
        &self,
        b: &Batch,
        l2: f64,
    ) -> Result<(f64, Vec<Tensor>), ProbeError> {
        let cr = coef_r(b)?;
        (|| -> candle_core::Result<(f64, Vec<Tensor>)> {
            let (x2, z1, a, p) = self.forward(&b.x)?;
            let data = (&p * &cr)?.sum_all()?.to_scalar::<f32>()? as f64;
            let reg = self.w1.sqr()?.sum_all()?.to_scalar::<f32>()? as f64
                + self.w2.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            // dL/dz2 = cr · p(1 − p).
            let dz2 = ((&cr * &p)? * (1.0 - &p)?)?;
            let dw2 = (a.t()?.matmul(&dz2)? + (&self.w2 * (2.0 * l2))?)?;
            let db2 = dz2.sum(0)?;
            let da = dz2.broadcast_mul(&self.w2.t()?)?;
            let relu_mask = z1.gt(0.0)?.to_dtype(candle_core::DType::F32)?;
            let dz1 = (da * relu_mask)?;
            let dw1 = (x2.t()?.matmul(&dz1)? + (&self.w1 * (2.0 * l2))?)?;
            let db1 = dz1.sum(0)?;
            Ok((data + l2 * reg, vec![dw1, db1, dw2, db2]))
        })()
        .ctx("mlp gradient")
    }

    /// Matrix-product flops of one step over `rows` = B·T rows: forward X·W1 and the W1 gradient
    /// (2·M·D·H each), plus the small second layer.
    pub(crate) fn step_flops(&self, rows: usize) -> f64 {
        let (m, d, h) = (rows as f64, self.dim as f64, self.hidden as f64);
        4.0 * m * d * h + 6.0 * m * h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Var;
    use rand::SeedableRng;

    /// The hand-written gradients match candle's autodiff of the same loss.
    #[test]
    fn gradients_match_autodiff() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (bn, t_max, d, h) = (3, 4, 5, 6);
        let mlp = Mlp::new(d, h, &mut rng).unwrap();
        let x = uniform(&mut rng, (bn * t_max, d), 1)
            .unwrap()
            .reshape((bn, t_max, d))
            .unwrap();
        let steps = vec![4, 2, 3];
        let mut mask_host = vec![0.0f32; bn * t_max];
        for (i, &t) in steps.iter().enumerate() {
            mask_host[i * t_max..i * t_max + t].fill(1.0);
        }
        let mask = Tensor::from_vec(mask_host.clone(), (bn, t_max), &Device::Cpu).unwrap();
        let b = Batch {
            x: x.clone(),
            mask_host,
            steps,
            failure: vec![false, true, false],
            weight: vec![1.5, 2.0, 1.5],
        };
        let l2 = 0.1;
        let (loss, grads) = mlp.loss_and_grads(&b, l2).unwrap();
        let vars: Vec<Var> = mlp
            .params()
            .iter()
            .map(|t| Var::from_tensor(t).unwrap())
            .collect();
        let auto = Mlp {
            w1: vars[0].as_tensor().clone(),
            b1: vars[1].as_tensor().clone(),
            w2: vars[2].as_tensor().clone(),
            b2: vars[3].as_tensor().clone(),
            dim: d,
            hidden: h,
        };
        let (_, _, _, p) = auto.forward(&x).unwrap();
        let p = (p.reshape((bn, t_max)).unwrap() * &mask).unwrap();
        let s = p.cumsum(1).unwrap();
        let c: Vec<f32> = (0..bn)
            .map(|i| {
                let sign = if b.failure[i] { -1.0 } else { 1.0 };
                sign * b.weight[i] / (b.steps[i] as f32 * bn as f32)
            })
            .collect();
        let c = Tensor::from_vec(c, (bn, 1), &Device::Cpu).unwrap();
        let data = (s * &mask)
            .unwrap()
            .broadcast_mul(&c)
            .unwrap()
            .sum_all()
            .unwrap();
        let reg = (auto.w1.sqr().unwrap().sum_all().unwrap()
            + auto.w2.sqr().unwrap().sum_all().unwrap())
        .unwrap();
        let total = (data + (reg * l2).unwrap()).unwrap();
        let total_v = total.to_scalar::<f32>().unwrap() as f64;
        assert!(
            (total_v - loss).abs() < 1e-5 * (1.0 + loss.abs()),
            "{total_v} vs {loss}"
        );
        let g = total.backward().unwrap();
        for (k, v) in vars.iter().enumerate() {
            let ga: Vec<f32> = g.get(v).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let gm: Vec<f32> = grads[k].flatten_all().unwrap().to_vec1().unwrap();
            for (a, m) in ga.iter().zip(&gm) {
                assert!(
                    (a - m).abs() < 1e-5,
                    "param {k}: autodiff {a} vs manual {m}"
                );
            }
        }
    }
}
