//! GELU (tanh approximation) as a fused candle op: the forward pass computes the activation
//! and keeps `tanh` of its argument in the same pass; the backward pass computes the gradient
//! from the saved input and that `tanh` in one more pass, with no transcendental call.
//!
//! candle 0.11's own `Tensor::gelu` forward is
//! `0.5·x·(1 + tanh(√(2/π)·x·(1 + 0.044715·x²)))` in f32 (`candle-core/src/op.rs`, `Gelu::f32`,
//! `√(2/π)` as the f32 constant `0.797_884_56`); [`gelu`] evaluates exactly that expression, in
//! the same order, so its forward values are candle's bit for bit and the shipped weights give
//! the same actions. Its backward pass (`backprop.rs`) builds a dozen tensors: two scalar
//! `powf` calls, `tanh` again, and each intermediate in a fresh buffer. Here the derivative
//!
//! ```text
//! d/dx gelu(x) = 0.5·(1 + t) + 0.5·x·(1 − t²)·√(2/π)·(1 + 3·0.044715·x²),
//! t = tanh(√(2/π)·x·(1 + 0.044715·x²))
//! ```
//!
//! is one loop over `(grad, x, t)`. It is the exact derivative of the forward; candle's uses
//! six-digit constants (`0.797885`, `0.0356774`, `0.0535161`, `0.398942`), so gradients differ
//! from candle's in about the sixth digit (the tests bound it) and training is deterministic
//! per seed as before, with slightly different bits than with candle's backward.

use std::sync::{Arc, OnceLock};

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, DType, Layout, Shape, Tensor};

/// candle 0.11's `SQRT_TWO_OVER_PI_F32` (`op.rs`), literally.
#[allow(clippy::excessive_precision)]
pub(super) const SQRT_TWO_OVER_PI: f32 = 0.797_884_560_802_865_355_879_892_119_868_763_73;
/// The cubic coefficient of the tanh approximation.
pub(super) const CUBIC: f32 = 0.044715;

/// The forward value and the `tanh` it used, exactly as candle's `Gelu::f32` computes it.
#[inline(always)]
fn forward_one(v: f32) -> (f32, f32) {
    let t = f32::tanh(SQRT_TWO_OVER_PI * v * (1.0 + CUBIC * v * v));
    (0.5 * v * (1.0 + t), t)
}

/// The derivative at `x` given `t = tanh(...)` of the forward pass.
#[inline(always)]
pub(super) fn derivative(x: f32, t: f32) -> f32 {
    0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * SQRT_TWO_OVER_PI * (1.0 + 3.0 * CUBIC * x * x)
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> candle_core::Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(v) => v.as_slice(),
        _ => {
            return Err(candle_core::Error::Msg(format!(
                "fused gelu: {what} is {:?}, not f32",
                s.dtype()
            )));
        }
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => Err(candle_core::Error::Msg(format!(
            "fused gelu: {what} is not contiguous"
        ))),
    }
}

/// The forward op; `saved` receives `tanh` of each argument for the backward pass.
struct GeluOp {
    saved: Arc<OnceLock<Vec<f32>>>,
}

impl CustomOp1 for GeluOp {
    fn name(&self) -> &'static str {
        "fused-gelu"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l, "the input")?;
        let mut y = Vec::with_capacity(x.len());
        let mut t = Vec::with_capacity(x.len());
        for &v in x {
            let (a, b) = forward_one(v);
            y.push(a);
            t.push(b);
        }
        // A second forward through the same op (never done) would keep the first tanh.
        let _ = self.saved.set(t);
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let grad = grad.contiguous()?;
        let arg = arg.contiguous()?;
        let g = grad.apply_op2_no_bwd(
            &arg,
            &GeluBwd {
                saved: Arc::clone(&self.saved),
            },
        )?;
        Ok(Some(g))
    }
}

/// The backward op: `(grad, x)` → `grad · gelu'(x)`, from the saved `tanh` when it fits.
struct GeluBwd {
    saved: Arc<OnceLock<Vec<f32>>>,
}

impl CustomOp2 for GeluBwd {
    fn name(&self) -> &'static str {
        "fused-gelu-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let g = f32_slice(s1, l1, "the gradient")?;
        let x = f32_slice(s2, l2, "the input")?;
        if g.len() != x.len() {
            return Err(candle_core::Error::Msg(format!(
                "fused gelu: gradient of {} values for {} inputs",
                g.len(),
                x.len()
            )));
        }
        let out: Vec<f32> = match self.saved.get() {
            Some(t) if t.len() == x.len() => g
                .iter()
                .zip(x)
                .zip(t)
                .map(|((&g, &x), &t)| g * derivative(x, t))
                .collect(),
            _ => g
                .iter()
                .zip(x)
                .map(|(&g, &x)| g * derivative(x, forward_one(x).1))
                .collect(),
        };
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// GELU (tanh approximation): candle's forward values, fused backward. Tensors other than f32
/// go to candle's own `gelu`.
pub fn gelu(x: &Tensor) -> candle_core::Result<Tensor> {
    if x.dtype() != DType::F32 {
        return x.gelu();
    }
    let op = GeluOp {
        saved: Arc::new(OnceLock::new()),
    };
    if x.is_contiguous() {
        x.apply_op1(op)
    } else {
        x.contiguous()?.apply_op1(op)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn inputs() -> Vec<f32> {
        let mut v: Vec<f32> = (-2000..=2000).map(|i| i as f32 * 0.005).collect();
        v.extend([
            0.0, -0.0, 1e-30, -1e-30, 1e-6, 30.0, -30.0, 100.0, -100.0, 0.5, -3.7,
        ]);
        v
    }

    #[test]
    fn the_forward_is_candles_gelu_bit_for_bit() {
        let v = inputs();
        let n = v.len();
        let x = Tensor::from_vec(v, n, &Device::Cpu).unwrap();
        let ours: Vec<f32> = gelu(&x).unwrap().to_vec1().unwrap();
        let theirs: Vec<f32> = x.gelu().unwrap().to_vec1().unwrap();
        for (a, b) in ours.iter().zip(&theirs) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b}");
        }
        // A non-contiguous input gives the same values as its contiguous copy.
        let m = Tensor::from_vec(
            (0..12).map(|i| i as f32 - 6.0).collect(),
            (3, 4),
            &Device::Cpu,
        )
        .unwrap();
        let t = m.t().unwrap();
        let a: Vec<f32> = gelu(&t).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = t.gelu().unwrap().flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(a, b);
    }

    /// Gradient of `sum(w ⊙ gelu(x))` with respect to `x`, by the given activation.
    fn grad_of(v: &[f32], act: impl Fn(&Tensor) -> candle_core::Result<Tensor>) -> Vec<f32> {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::from_vec(v.to_vec(), v.len(), &dev).unwrap()).unwrap();
        let w: Vec<f32> = (0..v.len()).map(|i| 0.5 + (i % 7) as f32 * 0.25).collect();
        let w = Tensor::from_vec(w, v.len(), &dev).unwrap();
        let loss = (act(x.as_tensor()).unwrap() * &w)
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        grads.get(x.as_tensor()).unwrap().to_vec1().unwrap()
    }

    #[test]
    fn the_backward_matches_candles_and_finite_differences() {
        let v = inputs();
        let ours = grad_of(&v, gelu);
        let theirs = grad_of(&v, |x| x.gelu());
        let scale = |i: usize| 0.5 + (i % 7) as f64 * 0.25;
        for (i, (&x, (&a, &b))) in v.iter().zip(ours.iter().zip(&theirs)).enumerate() {
            // candle's six-digit constants: agreement to ~1e-5 of the weight.
            let tol = 2e-5 * scale(i);
            assert!(
                (f64::from(a) - f64::from(b)).abs() <= tol,
                "x = {x}: ours {a}, candle's {b}"
            );
            // Against a central difference of the f64 formula.
            let f = |x: f64| {
                let c = (2.0 / std::f64::consts::PI).sqrt();
                0.5 * x * (1.0 + (c * x * (1.0 + 0.044715 * x * x)).tanh())
            };
            let (x, h) = (f64::from(x), 1e-5);
            let fd = (f(x + h) - f(x - h)) / (2.0 * h) * scale(i);
            assert!(
                (f64::from(a) - fd).abs() <= 1e-5 * scale(i) * (1.0 + fd.abs()),
                "x = {x}: ours {a}, finite difference {fd}"
            );
        }
    }

    #[test]
    fn the_backward_without_a_saved_tanh_recomputes_it() {
        let x = Tensor::from_vec(vec![-1.5f32, 0.0, 0.7, 2.0], 4, &Device::Cpu).unwrap();
        let g = Tensor::ones(4, DType::F32, &Device::Cpu).unwrap();
        let empty = GeluBwd {
            saved: Arc::new(OnceLock::new()),
        };
        let a: Vec<f32> = g.apply_op2_no_bwd(&x, &empty).unwrap().to_vec1().unwrap();
        let saved = Arc::new(OnceLock::new());
        let _ = x
            .apply_op1_no_bwd(&GeluOp {
                saved: Arc::clone(&saved),
            })
            .unwrap();
        let b: Vec<f32> = g
            .apply_op2_no_bwd(&x, &GeluBwd { saved })
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(a, b);
    }
}
