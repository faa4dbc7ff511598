//! SAFE-LSTM: one LSTM layer, Linear(H, 1), sigmoid; BCE at every step (failure = 1).
//!
//! The input projection X·W_ih for all steps is one large matrix product; its weight gradient is
//! computed by hand from candle's gradient of the projected inputs, and the recurrence is
//! differentiated by candle.

use candle_core::{Device, IndexOp, Tensor, Var};
use rand_chacha::ChaCha8Rng;

use super::{Batch, Ctx, ProbeError, uniform};

#[derive(Debug, Clone)]
pub(crate) struct Lstm {
    /// [D, 4H], gates in order input, forget, cell, output.
    w_ih: Tensor,
    /// [4H].
    b: Tensor,
    /// [H, 4H].
    w_hh: Tensor,
    /// [H, 1].
    w_o: Tensor,
    /// [1].
    b_o: Tensor,
    dim: usize,
    hidden: usize,
}

impl Lstm {
    pub(crate) fn new(dim: usize, hidden: usize, rng: &mut ChaCha8Rng) -> Result<Self, ProbeError> {
        Ok(Lstm {
            w_ih: uniform(rng, (dim, 4 * hidden), hidden)?,
            b: uniform(rng, (1, 4 * hidden), hidden)?
                .flatten_all()
                .ctx("init")?,
            w_hh: uniform(rng, (hidden, 4 * hidden), hidden)?,
            w_o: uniform(rng, (hidden, 1), hidden)?,
            b_o: uniform(rng, (1, 1), hidden)?.flatten_all().ctx("init")?,
            dim,
            hidden,
        })
    }

    /// A copy with (W_ih, b) replaced by `f(W_ih, b)`.
    pub(crate) fn with_first_layer(
        &self,
        f: impl Fn(&Tensor, &Tensor) -> candle_core::Result<(Tensor, Tensor)>,
    ) -> candle_core::Result<Self> {
        let (w_ih, b) = f(&self.w_ih, &self.b)?;
        Ok(Lstm {
            w_ih,
            b,
            ..self.clone()
        })
    }

    pub(crate) fn params(&self) -> Vec<&Tensor> {
        vec![&self.w_ih, &self.b, &self.w_hh, &self.w_o, &self.b_o]
    }

    pub(crate) fn dim(&self) -> usize {
        self.dim
    }

    /// Parameter names, in [`Lstm::params`] order.
    pub(crate) const NAMES: [&'static str; 5] = ["w_ih", "b", "w_hh", "w_o", "b_o"];

    /// Rebuilds from parameters in [`Lstm::NAMES`] order (shapes checked).
    pub(crate) fn from_params(p: [Tensor; 5]) -> candle_core::Result<Self> {
        let [w_ih, b, w_hh, w_o, b_o] = p;
        let (dim, four_h) = w_ih.dims2()?;
        let hidden = four_h / 4;
        let ok = four_h % 4 == 0
            && b.dims() == [four_h]
            && w_hh.dims() == [hidden, four_h]
            && w_o.dims() == [hidden, 1]
            && b_o.dims() == [1];
        if !ok {
            return Err(candle_core::Error::Msg(format!(
                "LSTM parameter shapes {:?} {:?} {:?} {:?} {:?} do not fit together",
                w_ih.dims(),
                b.dims(),
                w_hh.dims(),
                w_o.dims(),
                b_o.dims()
            )));
        }
        Ok(Lstm {
            w_ih,
            b,
            w_hh,
            w_o,
            b_o,
            dim,
            hidden,
        })
    }

    pub(crate) fn params_mut(&mut self) -> Vec<&mut Tensor> {
        vec![
            &mut self.w_ih,
            &mut self.b,
            &mut self.w_hh,
            &mut self.w_o,
            &mut self.b_o,
        ]
    }

    fn project(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (bn, t_max, _) = x.dims3()?;
        x.reshape((bn * t_max, self.dim))?
            .matmul(&self.w_ih)?
            .broadcast_add(&self.b)?
            .reshape((bn, t_max, 4 * self.hidden))
    }

    /// Logits [B, T] from projected inputs [B, T, 4H].
    fn recur(
        &self,
        xp: &Tensor,
        w_hh: &Tensor,
        w_o: &Tensor,
        b_o: &Tensor,
    ) -> candle_core::Result<Tensor> {
        let (bn, t_max, _) = xp.dims3()?;
        let h_n = self.hidden;
        let mut h = Tensor::zeros((bn, h_n), candle_core::DType::F32, &Device::Cpu)?;
        let mut c = h.clone();
        let mut hs = Vec::with_capacity(t_max);
        for t in 0..t_max {
            let g = (xp.i((.., t, ..))? + h.matmul(w_hh)?)?;
            let i_g = candle_nn::ops::sigmoid(&g.narrow(1, 0, h_n)?)?;
            let f_g = candle_nn::ops::sigmoid(&g.narrow(1, h_n, h_n)?)?;
            let c_g = g.narrow(1, 2 * h_n, h_n)?.tanh()?;
            let o_g = candle_nn::ops::sigmoid(&g.narrow(1, 3 * h_n, h_n)?)?;
            c = ((f_g * &c)? + (i_g * c_g)?)?;
            h = (o_g * c.tanh()?)?;
            hs.push(h.clone());
        }
        let hs = Tensor::stack(&hs, 1)?.reshape((bn * t_max, h_n))?;
        hs.matmul(w_o)?.broadcast_add(b_o)?.reshape((bn, t_max))
    }

    fn logits(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let xp = self.project(x)?;
        self.recur(&xp, &self.w_hh, &self.w_o, &self.b_o)
    }

    pub(crate) fn probs(&self, x: &Tensor) -> Result<Tensor, ProbeError> {
        self.logits(x)
            .and_then(|z| candle_nn::ops::sigmoid(&z))
            .ctx("lstm forward")
    }

    /// Σ_i (1/(T_i·B)) Σ_{t<T_i} BCE(z_it, y_i).
    fn bce(z: &Tensor, b: &Batch) -> candle_core::Result<Tensor> {
        let bn = b.steps.len();
        let t_max = b.mask_host.len() / bn.max(1);
        let mut coef = vec![0.0f32; bn * t_max];
        let mut target = vec![0.0f32; bn * t_max];
        for i in 0..bn {
            for t in 0..b.steps[i] {
                coef[i * t_max + t] = 1.0 / (b.steps[i] as f32 * bn as f32);
                target[i * t_max + t] = if b.failure[i] { 1.0 } else { 0.0 };
            }
        }
        let coef = Tensor::from_vec(coef, (bn, t_max), &Device::Cpu)?;
        let y = Tensor::from_vec(target, (bn, t_max), &Device::Cpu)?;
        // Stable BCE with logits: max(z, 0) − z·y + log(1 + e^(−|z|)).
        let l = ((z.relu()? - (z * &y)?)? + ((z.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
        (l * coef)?.sum_all()
    }

    pub(crate) fn loss(&self, b: &Batch) -> Result<f64, ProbeError> {
        self.logits(&b.x)
            .and_then(|z| Self::bce(&z, b))
            .and_then(|l| l.to_scalar::<f32>())
            .map(f64::from)
            .ctx("lstm loss")
    }

    pub(crate) fn loss_and_grads(
        &self,
        b: &Batch,
        l2: f64,
    ) -> Result<(f64, Vec<Tensor>), ProbeError> {
        (|| -> candle_core::Result<(f64, Vec<Tensor>)> {
            let (bn, t_max, _) = b.x.dims3()?;
            let xp = Var::from_tensor(&self.project(&b.x)?)?;
            let w_hh = Var::from_tensor(&self.w_hh)?;
            let w_o = Var::from_tensor(&self.w_o)?;
            let b_o = Var::from_tensor(&self.b_o)?;
            let z = self.recur(xp.as_tensor(), &w_hh, &w_o, &b_o)?;
            let data = Self::bce(&z, b)?;
            let reg = (w_hh.sqr()?.sum_all()? + w_o.sqr()?.sum_all()?)?;
            let loss = (data + (reg * l2)?)?;
            let ih_reg = self.w_ih.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            let value = loss.to_scalar::<f32>()? as f64 + l2 * ih_reg;
            let g = loss.backward()?;
            let zero_like = |t: &Tensor| t.zeros_like();
            let g_xp = match g.get(&xp) {
                Some(t) => t.reshape((bn * t_max, 4 * self.hidden))?,
                None => Tensor::zeros(
                    (bn * t_max, 4 * self.hidden),
                    candle_core::DType::F32,
                    &Device::Cpu,
                )?,
            };
            let x2 = b.x.reshape((bn * t_max, self.dim))?;
            let g_ih = (x2.t()?.matmul(&g_xp)? + (&self.w_ih * (2.0 * l2))?)?;
            let g_b = g_xp.sum(0)?;
            let g_hh = g
                .get(&w_hh)
                .cloned()
                .map_or_else(|| zero_like(&self.w_hh), Ok)?;
            let g_o = g
                .get(&w_o)
                .cloned()
                .map_or_else(|| zero_like(&self.w_o), Ok)?;
            let g_bo = g
                .get(&b_o)
                .cloned()
                .map_or_else(|| zero_like(&self.b_o), Ok)?;
            Ok((value, vec![g_ih, g_b, g_hh, g_o, g_bo]))
        })()
        .ctx("lstm gradient")
    }

    /// Input projection forward and weight gradient (2·M·D·4H each), plus the recurrence
    /// (forward and two backward products, 2·M·H·4H each).
    pub(crate) fn step_flops(&self, rows: usize) -> f64 {
        let (m, d, h) = (rows as f64, self.dim as f64, self.hidden as f64);
        4.0 * m * d * 4.0 * h + 6.0 * m * h * 4.0 * h
    }
}
