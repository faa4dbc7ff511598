//! Synthetic labelled rollouts for tests, benchmarks and the example report.
//!
//! Model of one rollout `i` with condition `c`, step `t` of `T_i`:
//! `h_t = ε_t + (a_i + signal·y_i·r_t)·u_fail + shift·w_c`, where the ramp
//! `r_t = max(0, t + 1 − onset)/(T_i − onset)` grows after the onset, `ε_t ~ N(0, I_D)`,
//! `a_i ~ N(0, rollout_sd²)` is a per-rollout offset, `y_i = 1` for failures, `u_fail` a fixed unit
//! direction, and `w_c = 0.8·u_fail + 0.6·v_c` a unit shift direction per non-source condition (`v_c`
//! random, nearly orthogonal to `u_fail`). A shifted success therefore looks partly like a failure to a
//! probe that never saw the shift, which is what contrast-set data fixes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{Dataset, DatasetError, Hidden, Label, RolloutData, Split};

/// One block of rollouts with the same split and condition.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthGroup {
    /// Split of the block's rollouts.
    pub split: Split,
    /// Condition label, `source` for the source distribution.
    pub condition: String,
    /// Rollouts labelled `success`.
    pub successes: usize,
    /// Rollouts labelled `failure`.
    pub failures: usize,
}

/// Parameters of the generator.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSpec {
    /// Hidden dimension D.
    pub dim: usize,
    /// Maximum rollout length T.
    pub steps: usize,
    /// Minimum rollout length (lengths are uniform in `min_steps..=steps`).
    pub min_steps: usize,
    /// Lengths of failed rollouts, uniform in this inclusive range (`None`: as successes).
    /// Failures that run longer than successes, as they do when they run to a step cap,
    /// let a whole-episode score read the clock.
    pub failure_steps: Option<(usize, usize)>,
    /// Inferences before the failure signal starts to grow.
    pub onset: usize,
    /// Failure signal at the last step, in noise standard deviations along `u_fail`.
    pub signal: f32,
    /// Shift magnitude of non-source conditions.
    pub shift: f32,
    /// Standard deviation of the per-rollout offset along `u_fail`.
    pub rollout_sd: f32,
    /// Seed of all random draws.
    pub seed: u64,
    /// The blocks to generate, in order.
    pub groups: Vec<SynthGroup>,
}

fn group(split: Split, condition: &str, successes: usize, failures: usize) -> SynthGroup {
    SynthGroup {
        split,
        condition: condition.to_string(),
        successes,
        failures,
    }
}

/// Contrast conditions used by the presets: vision, language and joint.
pub const PRESET_CONDITIONS: [&str; 3] = [
    "lighting/warm_dim",
    "language/passive",
    "lighting/warm_dim+language/passive",
];

impl SynthSpec {
    /// Paper-sized data (SPEC §5): 1,024-d, 44 inferences, source 436/16 train and 45/5 cal,
    /// contrast 72/15 train and 53/37 cal, 2,400 evaluation rollouts (a quarter source, the rest shifted).
    pub fn paper(seed: u64) -> SynthSpec {
        let mut groups = vec![
            group(Split::SrcTrain, "source", 436, 16),
            group(Split::SrcCal, "source", 45, 5),
            group(Split::Eval, "source", 400, 200),
        ];
        let (train, cal) = ([(24, 5), (24, 5), (24, 5)], [(18, 13), (18, 12), (17, 12)]);
        for (k, c) in PRESET_CONDITIONS.iter().enumerate() {
            groups.push(group(Split::CsTrain, c, train[k].0, train[k].1));
            groups.push(group(Split::CsCal, c, cal[k].0, cal[k].1));
            groups.push(group(Split::Eval, c, 380, 220));
        }
        SynthSpec {
            dim: 1024,
            steps: 44,
            min_steps: 44,
            failure_steps: None,
            onset: 0,
            signal: 2.0,
            shift: 2.0,
            rollout_sd: 0.5,
            seed,
            groups,
        }
    }

    /// Multiplies the training and calibration counts by `factor` (evaluation unchanged).
    pub fn scale_train_cal(mut self, factor: f64) -> SynthSpec {
        for g in &mut self.groups {
            if g.split != Split::Eval {
                g.successes = (g.successes as f64 * factor).round() as usize;
                g.failures = (g.failures as f64 * factor).round() as usize;
            }
        }
        self
    }

    /// Small data for tests and the example report: 32-d, up to 30 steps.
    pub fn demo(seed: u64) -> SynthSpec {
        let mut groups = vec![
            group(Split::SrcTrain, "source", 120, 40),
            group(Split::SrcCal, "source", 60, 10),
            group(Split::Eval, "source", 60, 30),
        ];
        for c in PRESET_CONDITIONS {
            groups.push(group(Split::CsTrain, c, 20, 10));
            groups.push(group(Split::CsCal, c, 20, 5));
            groups.push(group(Split::Eval, c, 60, 30));
        }
        SynthSpec {
            dim: 32,
            steps: 30,
            min_steps: 24,
            failure_steps: None,
            onset: 0,
            signal: 3.0,
            shift: 2.0,
            rollout_sd: 0.5,
            seed,
            groups,
        }
    }

    /// No information in the hidden states: success and failure draw them from one
    /// distribution, and only the length differs, as in LIBERO: successes end after 18–33
    /// inferences, failures run to the cap of 44. Any detection figure above chance on this
    /// data reads the episode's length.
    pub fn no_signal(seed: u64) -> SynthSpec {
        SynthSpec {
            steps: 33,
            min_steps: 18,
            failure_steps: Some((44, 44)),
            signal: 0.0,
            shift: 0.0,
            ..SynthSpec::demo(seed)
        }
    }

    /// The lengths of [`SynthSpec::no_signal`], with a real failure signal that grows after
    /// inference 4 of each failure: 0.2 noise sd per inference, 2.8 sd by inference 18 (the
    /// shortest success), 8 sd at the cap.
    pub fn onset(seed: u64) -> SynthSpec {
        SynthSpec {
            signal: 8.0,
            onset: 4,
            ..SynthSpec::no_signal(seed)
        }
    }

    /// Generates the dataset (deterministic in `seed`).
    pub fn generate(&self) -> Result<Dataset, DatasetError> {
        let d_n = self.dim;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let u_fail = unit(&random_vec(&mut rng, d_n));
        let mut ds = Dataset::new();
        for (g_idx, g) in self.groups.iter().enumerate() {
            let shift_dir = if g.condition == "source" {
                None
            } else {
                let mut crng =
                    ChaCha8Rng::seed_from_u64(self.seed ^ crate::hash::fnv1a64_str(&g.condition));
                let v = unit(&random_vec(&mut crng, d_n));
                Some(unit(
                    &u_fail
                        .iter()
                        .zip(&v)
                        .map(|(u, v)| 0.8 * u + 0.6 * v)
                        .collect::<Vec<_>>(),
                ))
            };
            let labels = std::iter::repeat_n(Label::Success, g.successes)
                .chain(std::iter::repeat_n(Label::Failure, g.failures));
            for (n, label) in labels.enumerate() {
                let (lo, hi) = match (label.is_failure(), self.failure_steps) {
                    (true, Some(range)) => range,
                    _ => (self.min_steps, self.steps),
                };
                let t_n = rng.gen_range(lo.max(1)..=hi.max(lo).max(1));
                let a_i: f32 = self.rollout_sd * rng.sample::<f32, _>(StandardNormal);
                let mut data = vec![0.0f32; t_n * d_n];
                let ramp_len = t_n.saturating_sub(self.onset).max(1) as f32;
                for t in 0..t_n {
                    let along = a_i
                        + if label.is_failure() {
                            self.signal * (t + 1).saturating_sub(self.onset) as f32 / ramp_len
                        } else {
                            0.0
                        };
                    let row = &mut data[t * d_n..(t + 1) * d_n];
                    for (j, x) in row.iter_mut().enumerate() {
                        let noise: f32 = StandardNormal.sample(&mut rng);
                        let mut v = noise + along * u_fail[j];
                        if let Some(w) = &shift_dir {
                            v += self.shift * w[j];
                        }
                        *x = v;
                    }
                }
                ds.push(RolloutData {
                    id: format!("{}-{g_idx}-{n}", g.split),
                    task: format!("task{}", n % 3),
                    label,
                    split: g.split,
                    condition: g.condition.clone(),
                    hidden: Hidden::Steps {
                        steps: t_n,
                        dim: d_n,
                        data,
                    },
                    ee_pos_m: None,
                    actions: None,
                })?;
            }
        }
        Ok(ds)
    }
}

fn random_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.sample(StandardNormal)).collect()
}

fn unit(v: &[f32]) -> Vec<f32> {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter().map(|x| x / norm).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_is_deterministic_and_sized() {
        let a = SynthSpec::demo(3).generate().unwrap();
        let b = SynthSpec::demo(3).generate().unwrap();
        assert_eq!(a.rollouts(), b.rollouts());
        let total: usize = SynthSpec::demo(3)
            .groups
            .iter()
            .map(|g| g.successes + g.failures)
            .sum();
        assert_eq!(a.len(), total);
        assert_eq!(a.hidden_dim(), Some(32));
    }
}
