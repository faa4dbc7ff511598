//! In-process policies that need no model: `scripted-noise`, a deterministic stand-in that
//! looks only at the observation. `examples/policy_server.py` implements the same math, so the
//! Rust and Python servers agree (bit for bit on actions, to rounding on hidden states).
//!
//! **Actions.** With `p` the eef position from the state and the target
//! `T = (-0.05, 0.10, 1.00)` m, row h of the chunk (H = `horizon`) is
//! `xyz = clip((T - p_h) / 0.05 · 0.5, -1, 1) + 0.1·n`, rotation `0.05·n`, gripper `-1` while
//! `|T - p_h| > 0.03` else `+1`, where `p_{h+1} = p_h + 0.05 · clip(...)` and each `n` is the next
//! uniform draw in [-1, 1) of a SplitMix64 stream seeded with `seed ^ fnv1a64(state f32 LE bytes ‖
//! prompt UTF-8)`. Draw order: row by row, six values per row.
//!
//! **Hidden state** (D = `hidden_dim`): `tanh(W x)` with
//! `x = [mean RGB of agentview / 255 (3), mean RGB of wrist / 255 (3), state (8), 1]` (zeros for a
//! missing image) and `W[d][k] = 0.5 · n`, drawn row-major from SplitMix64 seeded with
//! `seed ^ 0x9E3779B97F4A7C15`.

use super::{Hidden, Image, Inference, Observation, Policy, PolicyConfig, PolicyError, Timing};

/// Names of the in-process policies.
pub const NAMES: &[&str] = &["scripted-noise"];

/// Looks an in-process policy up by name.
pub fn by_name(name: &str, cfg: &PolicyConfig) -> Result<Box<dyn Policy>, PolicyError> {
    match name {
        "scripted-noise" => Ok(Box::new(ScriptedNoise::new(
            cfg.seed,
            cfg.hidden_dim,
            cfg.horizon,
        ))),
        _ => Err(PolicyError::BadAddress {
            address: name.to_string(),
            reason: format!("unknown in-process policy; known: {}", NAMES.join(", ")),
        }),
    }
}

/// SplitMix64 (Steele et al.), chosen because it is a few lines in any language.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// Advances the state and returns the next output.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    pub fn next_signed(&mut self) -> f64 {
        let u = (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
        2.0 * u - 1.0
    }
}

/// FNV-1a, 64 bit (the crate's one stable hash; the prompt embedding uses it from here).
pub use crate::hash::fnv1a64;

/// Target point of the scripted motion (world frame, metres).
pub const TARGET_M: [f64; 3] = [-0.05, 0.10, 1.00];
const STEP_M: f64 = 0.05;
const GAIN: f64 = 0.5;
const POS_NOISE: f64 = 0.1;
const ROT_NOISE: f64 = 0.05;
const CLOSE_RADIUS_M: f64 = 0.03;
const W_SCALE: f64 = 0.5;
const W_SEED_XOR: u64 = 0x9E37_79B9_7F4A_7C15;
/// Input size of the hidden projection.
pub const FEATURES: usize = 15;

/// The deterministic obs-only stand-in policy.
#[derive(Debug, Clone)]
pub struct ScriptedNoise {
    seed: u64,
    horizon: usize,
    hidden_dim: usize,
    /// `hidden_dim × FEATURES`, row-major.
    weights: Vec<f64>,
}

fn mean_rgb(img: Option<&Image>) -> [f64; 3] {
    let Some(img) = img else {
        return [0.0; 3];
    };
    let n = (img.rgb.len() / 3) as u64;
    if n == 0 {
        return [0.0; 3];
    }
    let mut sums = [0u64; 3];
    for px in img.rgb.chunks_exact(3) {
        for c in 0..3 {
            sums[c] += u64::from(px[c]);
        }
    }
    sums.map(|s| s as f64 / n as f64 / 255.0)
}

impl ScriptedNoise {
    /// A policy with seeded weights: `hidden_dim` hidden values, chunks of `horizon` rows (at least 1).
    pub fn new(seed: u64, hidden_dim: usize, horizon: usize) -> Self {
        let mut rng = SplitMix64(seed ^ W_SEED_XOR);
        let weights = (0..hidden_dim * FEATURES)
            .map(|_| W_SCALE * rng.next_signed())
            .collect();
        Self {
            seed,
            horizon: horizon.max(1),
            hidden_dim,
            weights,
        }
    }

    /// The action chunk for an observation.
    pub fn actions(&self, obs: &Observation) -> Vec<[f32; 7]> {
        let mut key = Vec::with_capacity(32 + obs.prompt.len());
        for v in obs.state {
            key.extend_from_slice(&v.to_le_bytes());
        }
        key.extend_from_slice(obs.prompt.as_bytes());
        let mut rng = SplitMix64(self.seed ^ fnv1a64(&key));
        let mut p = [
            f64::from(obs.state[0]),
            f64::from(obs.state[1]),
            f64::from(obs.state[2]),
        ];
        (0..self.horizon)
            .map(|_| {
                let mut a = [0f32; 7];
                let mut dist2 = 0.0;
                let mut cmd = [0f64; 3];
                for k in 0..3 {
                    let err = TARGET_M[k] - p[k];
                    dist2 += err * err;
                    cmd[k] = (err / STEP_M * GAIN).clamp(-1.0, 1.0);
                }
                for k in 0..3 {
                    a[k] = (cmd[k] + POS_NOISE * rng.next_signed()) as f32;
                }
                for slot in a.iter_mut().take(6).skip(3) {
                    *slot = (ROT_NOISE * rng.next_signed()) as f32;
                }
                a[6] = if dist2.sqrt() > CLOSE_RADIUS_M {
                    -1.0
                } else {
                    1.0
                };
                for k in 0..3 {
                    p[k] += STEP_M * cmd[k];
                }
                a
            })
            .collect()
    }

    /// The hidden vector for an observation.
    pub fn hidden(&self, obs: &Observation) -> Hidden {
        let mut x = [0f64; FEATURES];
        x[..3].copy_from_slice(&mean_rgb(obs.agentview.as_ref()));
        x[3..6].copy_from_slice(&mean_rgb(obs.wrist.as_ref()));
        for (dst, &s) in x[6..14].iter_mut().zip(&obs.state) {
            *dst = f64::from(s);
        }
        x[14] = 1.0;
        let data = self
            .weights
            .chunks_exact(FEATURES)
            .map(|row| {
                let z: f64 = row.iter().zip(&x).map(|(w, v)| w * v).sum();
                z.tanh() as f32
            })
            .collect();
        Hidden {
            shape: vec![self.hidden_dim],
            data,
        }
    }
}

impl Policy for ScriptedNoise {
    fn metadata(&self) -> serde_json::Value {
        serde_json::json!({
            "policy": "scripted-noise",
            "seed": self.seed,
            "hidden_dim": self.hidden_dim,
            "horizon": self.horizon,
            "action_dim": 7,
        })
    }

    fn reset(&mut self, _task: &str, _prompt: &str) -> Result<(), PolicyError> {
        Ok(())
    }

    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        let t0 = std::time::Instant::now();
        let actions = self.actions(obs);
        let hidden = Some(self.hidden(obs));
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        Ok(Inference {
            actions,
            hidden,
            timing: Timing {
                infer_ms: ms,
                server_ms: None,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(x: f32) -> Observation {
        Observation {
            agentview: Some(Image {
                width: 2,
                height: 2,
                rgb: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0],
            }),
            wrist: None,
            state: [x, 0.0, 1.2, 3.1, 0.0, 0.0, 0.04, -0.04],
            prompt: "put the bowl on the plate".into(),
        }
    }

    #[test]
    fn splitmix_reference_values() {
        // Reference values of SplitMix64 seeded with 0 (Vigna's splitmix64.c).
        let mut r = SplitMix64(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(fnv1a64(b""), 0xCBF2_9CE4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xAF63_DC4C_8601_EC8C);
    }

    #[test]
    fn deterministic_and_obs_dependent() {
        let p = ScriptedNoise::new(3, 64, 10);
        let q = ScriptedNoise::new(3, 64, 10);
        assert_eq!(p.actions(&obs(-0.2)), q.actions(&obs(-0.2)));
        assert_eq!(p.hidden(&obs(-0.2)), q.hidden(&obs(-0.2)));
        assert_ne!(p.actions(&obs(-0.2)), p.actions(&obs(-0.1)));
        assert_ne!(p.hidden(&obs(-0.2)), p.hidden(&obs(-0.1)));
        assert_ne!(
            ScriptedNoise::new(4, 64, 10).hidden(&obs(-0.2)),
            p.hidden(&obs(-0.2))
        );
        let h = p.hidden(&obs(-0.2));
        assert_eq!(h.shape, vec![64]);
        assert!(h.data.iter().all(|v| v.abs() < 1.0));
    }

    #[test]
    fn moves_toward_target() {
        let p = ScriptedNoise::new(0, 8, 10);
        let o = obs(-0.3); // target x is -0.05: move +x
        let a = p.actions(&o);
        assert_eq!(a.len(), 10);
        assert!(a[0][0] > 0.5);
        assert!(a[0][2] < -0.5, "z 1.2 -> 1.0 moves down");
        assert_eq!(a[0][6], -1.0);
    }
}
