//! AdamW with decoupled weight decay, its moments kept by name so a checkpoint can store and
//! restore them (candle-nn's optimiser keeps its state private).

use std::collections::{BTreeMap, HashMap};

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

/// AdamW hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWParams {
    /// First-moment decay rate.
    pub beta1: f64,
    /// Second-moment decay rate.
    pub beta2: f64,
    /// Added to the denominator for stability.
    pub eps: f64,
    /// Decoupled weight decay, scaled by the learning rate; applied to weights (`.w`) only.
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 1e-4,
        }
    }
}

/// The optimiser state: first and second moments per parameter, and the step count.
#[derive(Debug)]
pub struct AdamW {
    /// The hyper-parameters.
    pub params: AdamWParams,
    /// Steps taken.
    pub step: u64,
    moments: BTreeMap<String, (Tensor, Tensor)>,
}

impl AdamW {
    /// Zero moments for every parameter.
    pub fn new(vars: &BTreeMap<String, Var>, params: AdamWParams) -> candle_core::Result<Self> {
        let mut moments = BTreeMap::new();
        for (name, v) in vars {
            let z = v.as_tensor().zeros_like()?;
            moments.insert(name.clone(), (z.clone(), z));
        }
        Ok(Self {
            params,
            step: 0,
            moments,
        })
    }

    /// One update at learning rate `lr`. Biases and positional embeddings are not decayed.
    pub fn step(
        &mut self,
        vars: &BTreeMap<String, Var>,
        grads: &GradStore,
        lr: f64,
    ) -> candle_core::Result<()> {
        self.step += 1;
        let p = self.params;
        let t = self.step as i32;
        let scale_m = 1.0 / (1.0 - p.beta1.powi(t));
        let scale_v = 1.0 / (1.0 - p.beta2.powi(t));
        for (name, var) in vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let Some((m, v)) = self.moments.get_mut(name) else {
                continue;
            };
            let next_m = ((&*m * p.beta1)? + (g * (1.0 - p.beta1))?)?;
            let next_v = ((&*v * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?;
            let update = ((&next_m * scale_m)? / ((&next_v * scale_v)?.sqrt()? + p.eps)?)?;
            let decay = if name.ends_with(".w") {
                p.weight_decay
            } else {
                0.0
            };
            let theta = (var.as_tensor() * (1.0 - lr * decay))?;
            var.set(&(theta - (update * lr)?)?)?;
            // Detached: a gradient carries the step's graph, which would otherwise be kept
            // alive by the moments from one step to the next.
            *m = next_m.detach();
            *v = next_v.detach();
        }
        Ok(())
    }

    /// The moments as named tensors (`m.<name>`, `v.<name>`), for a checkpoint.
    pub fn tensors(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for (name, (m, v)) in &self.moments {
            out.insert(format!("m.{name}"), m.clone());
            out.insert(format!("v.{name}"), v.clone());
        }
        out
    }

    /// Restores moments saved by [`AdamW::tensors`]; shapes must match.
    pub fn restore(&mut self, tensors: &HashMap<String, Tensor>, step: u64) -> Result<(), String> {
        for (name, (m, v)) in self.moments.iter_mut() {
            for (prefix, slot) in [("m", &mut *m), ("v", &mut *v)] {
                let key = format!("{prefix}.{name}");
                let t = tensors
                    .get(&key)
                    .ok_or_else(|| format!("checkpoint has no `{key}`"))?;
                if t.dims() != slot.dims() {
                    return Err(format!("checkpoint `{key}` has shape {:?}", t.dims()));
                }
                *slot = t.clone();
            }
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn adamw_minimises_a_quadratic() {
        let x = Var::from_tensor(&Tensor::new(&[3.0f32, -2.0], &Device::Cpu).unwrap()).unwrap();
        let mut vars = BTreeMap::new();
        vars.insert("x.w".to_string(), x.clone());
        let mut opt = AdamW::new(&vars, AdamWParams::default()).unwrap();
        for _ in 0..500 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&vars, &g, 0.05).unwrap();
        }
        let v: Vec<f32> = x.as_tensor().to_vec1().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
        assert_eq!(opt.step, 500);
        let saved = opt.tensors();
        let mut other = AdamW::new(&vars, AdamWParams::default()).unwrap();
        other.restore(&saved, 500).unwrap();
        assert_eq!(other.step, 500);
    }
}
