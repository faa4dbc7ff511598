//! One step at a time: the probe's score s_t from the hidden states up to t, for a monitor
//! that sees one inference per call.
//!
//! [`OnlineProbe`] holds the saved probe's weights (the input normalisation folded in, as in
//! [`Probe::to_tensors`]) as plain `f32` vectors; [`OnlineProbe::step`] advances a
//! [`ProbeState`] by one hidden vector with no allocation. The arithmetic is the same as
//! [`Probe::score`] (running sum of sigmoid outputs for SAFE-MLP, the recurrence for SAFE-LSTM),
//! summed in a different order by the matrix kernels, so scores agree to float rounding.

use std::collections::HashMap;

use candle_core::Tensor;

use super::{Ctx, Probe, ProbeError, ProbeKind};

/// A probe evaluated one inference at a time.
#[derive(Debug, Clone)]
pub struct OnlineProbe {
    kind: ProbeKind,
    dim: usize,
    /// H (MLP hidden width, or LSTM units).
    units: usize,
    /// MLP: W1 [D, H]; LSTM: W_ih [D, 4H]. Row-major.
    w_in: Vec<f32>,
    /// MLP: b1 [H]; LSTM: b [4H].
    b_in: Vec<f32>,
    /// LSTM only: W_hh [H, 4H].
    w_hh: Vec<f32>,
    /// MLP: w2 [H]; LSTM: w_o [H].
    w_out: Vec<f32>,
    b_out: f32,
}

/// The per-episode state of an [`OnlineProbe`]: fixed size, whatever the episode length.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeState {
    /// Inferences seen.
    pub steps: usize,
    /// MLP: Σ p_τ so far.
    sum: f32,
    /// LSTM hidden and cell state [H].
    h: Vec<f32>,
    c: Vec<f32>,
    /// Scratch: pre-activations [H] or [4H].
    z: Vec<f32>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn host(t: &HashMap<String, Tensor>, name: &str) -> Result<Vec<f32>, ProbeError> {
    t.get(name)
        .ok_or_else(|| ProbeError::MissingTensor {
            name: name.to_string(),
        })?
        .flatten_all()
        .and_then(|v| v.to_vec1::<f32>())
        .ctx("online probe weights")
}

/// z += Σ_i x_i · W[i, :] for a row-major W [x.len(), z.len()].
fn add_vec_mat(z: &mut [f32], x: &[f32], w: &[f32]) {
    let n = z.len();
    for (xi, row) in x.iter().zip(w.chunks_exact(n)) {
        for (zj, wj) in z.iter_mut().zip(row) {
            *zj += xi * wj;
        }
    }
}

impl OnlineProbe {
    /// The online form of `probe`.
    pub fn new(probe: &Probe) -> Result<Self, ProbeError> {
        let t: HashMap<String, Tensor> = probe.to_tensors()?.into_iter().collect();
        let kind = probe.kind();
        let dim = probe.input_dim();
        let (w_in, b_in, w_hh, w_out, b_out) = match kind {
            ProbeKind::Mlp => (
                host(&t, "w1")?,
                host(&t, "b1")?,
                Vec::new(),
                host(&t, "w2")?,
                host(&t, "b2")?,
            ),
            ProbeKind::Lstm => (
                host(&t, "w_ih")?,
                host(&t, "b")?,
                host(&t, "w_hh")?,
                host(&t, "w_o")?,
                host(&t, "b_o")?,
            ),
        };
        let gates = match kind {
            ProbeKind::Mlp => 1,
            ProbeKind::Lstm => 4,
        };
        let units = w_out.len();
        let shapes_ok = w_in.len() == dim * gates * units
            && b_in.len() == gates * units
            && b_out.len() == 1
            && (kind == ProbeKind::Mlp || w_hh.len() == units * 4 * units);
        if !shapes_ok || units == 0 {
            return Err(ProbeError::MissingTensor {
                name: format!("{kind:?} weights of consistent shapes (D = {dim}, H = {units})"),
            });
        }
        Ok(Self {
            kind,
            dim,
            units,
            w_in,
            b_in,
            w_hh,
            w_out,
            b_out: b_out[0],
        })
    }

    /// Input width D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The state before an episode's first inference.
    pub fn start(&self) -> ProbeState {
        let lstm = self.kind == ProbeKind::Lstm;
        let h = if lstm { self.units } else { 0 };
        ProbeState {
            steps: 0,
            sum: 0.0,
            h: vec![0.0; h],
            c: vec![0.0; h],
            z: vec![0.0; self.b_in.len()],
        }
    }

    /// Feeds one pooled hidden vector (length D) and returns the score s_t of this inference.
    pub fn step(&self, state: &mut ProbeState, x: &[f32]) -> Result<f32, ProbeError> {
        if x.len() != self.dim {
            return Err(ProbeError::Shape {
                index: state.steps,
                message: format!(
                    "hidden vector has {} values, the probe takes {}",
                    x.len(),
                    self.dim
                ),
            });
        }
        state.z.copy_from_slice(&self.b_in);
        add_vec_mat(&mut state.z, x, &self.w_in);
        let score = match self.kind {
            ProbeKind::Mlp => {
                let z2: f32 = state
                    .z
                    .iter()
                    .zip(&self.w_out)
                    .map(|(z, w)| z.max(0.0) * w)
                    .sum::<f32>()
                    + self.b_out;
                state.sum += sigmoid(z2);
                state.sum
            }
            ProbeKind::Lstm => {
                let h_n = self.units;
                add_vec_mat(&mut state.z, &state.h, &self.w_hh);
                for j in 0..h_n {
                    let i_g = sigmoid(state.z[j]);
                    let f_g = sigmoid(state.z[h_n + j]);
                    let c_g = state.z[2 * h_n + j].tanh();
                    let o_g = sigmoid(state.z[3 * h_n + j]);
                    state.c[j] = f_g * state.c[j] + i_g * c_g;
                    state.h[j] = o_g * state.c[j].tanh();
                }
                let z: f32 = state
                    .h
                    .iter()
                    .zip(&self.w_out)
                    .map(|(h, w)| h * w)
                    .sum::<f32>()
                    + self.b_out;
                sigmoid(z)
            }
        };
        state.steps += 1;
        Ok(score)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::synth::SynthSpec;
    use crate::dataset::{Pooling, RolloutData};
    use crate::probe::{PaddedSet, ProbeConfig, train};

    fn check(kind: ProbeKind) {
        let ds = SynthSpec::demo(3).generate().unwrap();
        let rows: Vec<&RolloutData> = ds.rollouts().iter().take(40).collect();
        let set = PaddedSet::from_rollouts(&rows, Pooling::Mean).unwrap();
        let cfg = ProbeConfig {
            kind,
            hidden_units: 8,
            max_epochs: 5,
            min_epochs: 1,
            ..ProbeConfig::default()
        };
        let idx: Vec<usize> = (0..set.n).collect();
        let (probe, _) = train(&set, &idx, &cfg, 1, |_| {}).unwrap();
        let batch = probe.score(&set, &idx).unwrap();
        let online = OnlineProbe::new(&probe).unwrap();
        for (r, curve) in rows.iter().zip(&batch) {
            let pooled = r.hidden.pooled(Pooling::Mean);
            let mut st = online.start();
            for (t, x) in pooled.chunks_exact(r.hidden.dim()).enumerate() {
                let s = online.step(&mut st, x).unwrap();
                let want = curve[t];
                assert!(
                    (s - want).abs() <= 1e-4 * want.abs().max(1.0),
                    "{kind:?} {} t={t}: {s} vs {want}",
                    r.id
                );
            }
            assert_eq!(st.steps, curve.len());
        }
        let mut st = online.start();
        assert!(online.step(&mut st, &[0.0; 3]).is_err());
    }

    /// Step-by-step scores equal the batch scores of the same probe, for both kinds.
    #[test]
    fn online_scores_match_batch_scores() {
        check(ProbeKind::Mlp);
        check(ProbeKind::Lstm);
    }
}
