//! The network: one patch encoder per camera with FiLM language conditioning and
//! spatial-softmax keypoints, a fused trunk, and an L1-trained action-chunk head.
//!
//! ```text
//! camera (side² px) ─► 8×8 patches ─► Linear → +pos → FiLM(lang) → GELU → residual MLP
//!                  ─► keypoints: softmax over patches of K maps → expected (x, y) (2K)
//!                  ─► mean token (D)
//! prompt ─► hashed n-grams ─► Linear → tanh (L)        state ─► 11 features ─► Linear → GELU (S)
//! [agent 2K+D, wrist 2K+D, L, S] ─► Linear → GELU → Linear → GELU = hidden (the recorded state)
//! hidden ─► Linear ─► H×7 normalised actions;  hidden ─► Linear ─► 6 (auxiliary, training only)
//! ```
//!
//! Every Linear runs on a 2-D `(rows, features)` tensor: candle's CPU matmul is much faster
//! there than batched 3-D Linear layers (SPEC §11).

use std::collections::BTreeMap;

use candle_core::{D, DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Shape of the network. Stored with the weights; a checkpoint only loads into its own shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetShape {
    /// Input side of each camera image (pixels).
    pub image_px: usize,
    /// Patch side (pixels); `image_px` must be a multiple.
    pub patch_px: usize,
    /// Token width D.
    pub token_dim: usize,
    /// Width of the token MLP.
    pub token_mlp_dim: usize,
    /// Spatial-softmax keypoints per camera.
    pub keypoints: usize,
    /// Hash bins of the prompt features.
    pub prompt_buckets: usize,
    /// Width L of the language embedding.
    pub lang_dim: usize,
    /// Width S of the state embedding.
    pub state_dim: usize,
    /// Width of the fused hidden state.
    pub hidden_dim: usize,
    /// Action chunk length H.
    pub horizon: usize,
}

impl Default for NetShape {
    fn default() -> Self {
        Self {
            image_px: 64,
            patch_px: 8,
            token_dim: 128,
            token_mlp_dim: 256,
            keypoints: 32,
            prompt_buckets: 1024,
            lang_dim: 64,
            state_dim: 64,
            hidden_dim: 512,
            horizon: 10,
        }
    }
}

impl NetShape {
    /// Patches per image.
    pub fn tokens(&self) -> usize {
        let n = self.image_px / self.patch_px.max(1);
        n * n
    }

    /// Values per patch.
    pub fn patch_len(&self) -> usize {
        self.patch_px * self.patch_px * 3
    }

    /// Checks the numbers fit together.
    pub fn check(&self) -> Result<(), String> {
        let positive = [
            ("image_px", self.image_px),
            ("patch_px", self.patch_px),
            ("token_dim", self.token_dim),
            ("token_mlp_dim", self.token_mlp_dim),
            ("keypoints", self.keypoints),
            ("prompt_buckets", self.prompt_buckets),
            ("lang_dim", self.lang_dim),
            ("state_dim", self.state_dim),
            ("hidden_dim", self.hidden_dim),
            ("horizon", self.horizon),
        ];
        for (name, v) in positive {
            if v == 0 || v > 4096 {
                return Err(format!("{name} = {v} is outside 1..=4096"));
            }
        }
        if !self.image_px.is_multiple_of(self.patch_px) {
            return Err(format!(
                "image_px {} is not a multiple of patch_px {}",
                self.image_px, self.patch_px
            ));
        }
        Ok(())
    }

    /// Parameters of the network of this shape (u128: no product overflows).
    pub fn parameter_estimate(&self) -> u128 {
        shapes(self)
            .iter()
            .map(|(_, dims)| dims.iter().map(|&d| d as u128).product::<u128>())
            .sum()
    }

    /// Activations one sample keeps for the backward pass (an estimate: per camera and
    /// token the patch, the token, its FiLM and MLP widths and the keypoint logits; then the
    /// fused layers).
    pub fn activation_estimate(&self) -> u128 {
        let u = |x: usize| x as u128;
        let per_token = u(self.patch_len())
            + 4 * u(self.token_dim)
            + 2 * u(self.token_mlp_dim)
            + 2 * u(self.keypoints);
        2 * u(self.tokens()) * per_token + u(self.fused_dim()) + 4 * u(self.hidden_dim)
    }

    fn camera_dim(&self) -> usize {
        2 * self.keypoints + self.token_dim
    }

    fn fused_dim(&self) -> usize {
        2 * self.camera_dim() + self.lang_dim + self.state_dim
    }
}

/// Width of the auxiliary target (xyz of the object to move and of the receptacle).
pub const AUX_DIM: usize = 6;
/// Names of the two cameras' encoders.
pub const CAMERAS: [&str; 2] = ["agent", "wrist"];

/// One batch of network inputs, already featurised on the host.
#[derive(Debug)]
pub struct NetInput {
    /// Per camera `[B·T, patch_len]`.
    pub patches: [Tensor; 2],
    /// `[B, prompt_buckets]`.
    pub prompt: Tensor,
    /// `[B, 11]`, normalised.
    pub state: Tensor,
}

/// What one forward pass gives.
#[derive(Debug)]
pub struct NetOutput {
    /// `[B, hidden_dim]`: the fused features before the action head.
    pub hidden: Tensor,
    /// `[B, H·7]`, normalised actions.
    pub actions: Tensor,
    /// `[B, 6]`, normalised auxiliary prediction.
    pub aux: Tensor,
}

/// The parameters, by name (sorted, so saving and the optimiser see a fixed order).
#[derive(Debug, Clone)]
pub struct Net {
    /// The network's shape.
    pub shape: NetShape,
    /// Trainable parameters by name.
    pub params: BTreeMap<String, Var>,
    /// `[T, 2]` patch-centre coordinates in [-1, 1].
    grid: Tensor,
}

fn shapes(s: &NetShape) -> Vec<(String, Vec<usize>)> {
    let (d, t) = (s.token_dim, s.tokens());
    let mut v = Vec::new();
    for cam in CAMERAS {
        let p = |n: &str| format!("{cam}.{n}");
        v.push((p("patch.w"), vec![s.patch_len(), d]));
        v.push((p("patch.b"), vec![d]));
        v.push((p("pos"), vec![t, d]));
        v.push((p("film.w"), vec![s.lang_dim, 2 * d]));
        v.push((p("film.b"), vec![2 * d]));
        v.push((p("mlp1.w"), vec![d, s.token_mlp_dim]));
        v.push((p("mlp1.b"), vec![s.token_mlp_dim]));
        v.push((p("mlp2.w"), vec![s.token_mlp_dim, d]));
        v.push((p("mlp2.b"), vec![d]));
        v.push((p("kp.w"), vec![d, s.keypoints]));
        v.push((p("kp.b"), vec![s.keypoints]));
    }
    v.push(("lang.w".into(), vec![s.prompt_buckets, s.lang_dim]));
    v.push(("lang.b".into(), vec![s.lang_dim]));
    v.push((
        "state.w".into(),
        vec![super::features::STATE_FEATURES, s.state_dim],
    ));
    v.push(("state.b".into(), vec![s.state_dim]));
    v.push(("fuse1.w".into(), vec![s.fused_dim(), s.hidden_dim]));
    v.push(("fuse1.b".into(), vec![s.hidden_dim]));
    v.push(("fuse2.w".into(), vec![s.hidden_dim, s.hidden_dim]));
    v.push(("fuse2.b".into(), vec![s.hidden_dim]));
    v.push(("act.w".into(), vec![s.hidden_dim, s.horizon * 7]));
    v.push(("act.b".into(), vec![s.horizon * 7]));
    v.push(("aux.w".into(), vec![s.hidden_dim, AUX_DIM]));
    v.push(("aux.b".into(), vec![AUX_DIM]));
    v
}

#[cfg(test)]
thread_local! {
    /// Tests set this to run candle's own `gelu` (the network before the fused op).
    pub(crate) static CANDLE_GELU: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The network's activation: the fused GELU ([`super::gelu`]), candle's values.
fn act(x: &Tensor) -> candle_core::Result<Tensor> {
    #[cfg(test)]
    if CANDLE_GELU.with(std::cell::Cell::get) {
        return x.gelu();
    }
    super::gelu::gelu(x)
}

fn grid(s: &NetShape) -> candle_core::Result<Tensor> {
    let n = s.image_px / s.patch_px;
    let mut g = Vec::with_capacity(n * n * 2);
    for y in 0..n {
        for x in 0..n {
            let c = |i: usize| (2.0 * i as f32 + 1.0) / n as f32 - 1.0;
            g.push(c(x));
            g.push(c(y));
        }
    }
    Tensor::from_vec(g, (n * n, 2), &Device::Cpu)
}

impl Net {
    /// Fresh weights: uniform ±1/√fan_in for weights, zeros for biases, small positional
    /// embeddings; the same seed gives the same weights.
    pub fn init(shape: NetShape, seed: u64) -> candle_core::Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = BTreeMap::new();
        for (name, dims) in shapes(&shape) {
            let n: usize = dims.iter().product();
            let data: Vec<f32> = if name.ends_with(".b") {
                vec![0.0; n]
            } else {
                let bound = if name.ends_with("pos") {
                    0.02
                } else if name.starts_with("act.") || name.starts_with("aux.") {
                    0.1 / (dims[0] as f32).sqrt()
                } else {
                    1.0 / (dims[0] as f32).sqrt()
                };
                (0..n).map(|_| rng.gen_range(-bound..bound)).collect()
            };
            let t = Tensor::from_vec(data, dims, &Device::Cpu)?;
            params.insert(name, Var::from_tensor(&t)?);
        }
        Ok(Self {
            grid: grid(&shape)?,
            shape,
            params,
        })
    }

    /// Rebuilds a network from named tensors (shapes checked against `shape`).
    pub fn from_tensors(
        shape: NetShape,
        mut tensors: std::collections::HashMap<String, Tensor>,
    ) -> Result<Self, String> {
        shape.check()?;
        let mut params = BTreeMap::new();
        for (name, dims) in shapes(&shape) {
            let t = tensors
                .remove(&name)
                .ok_or_else(|| format!("tensor `{name}` is missing"))?;
            if t.dims() != dims.as_slice() {
                return Err(format!(
                    "tensor `{name}` has shape {:?}; the card's shape needs {dims:?}",
                    t.dims()
                ));
            }
            let t = t.to_dtype(DType::F32).map_err(|e| e.to_string())?;
            params.insert(name, Var::from_tensor(&t).map_err(|e| e.to_string())?);
        }
        Ok(Self {
            grid: grid(&shape).map_err(|e| e.to_string())?,
            shape,
            params,
        })
    }

    /// Number of scalar parameters.
    pub fn parameter_count(&self) -> usize {
        self.params.values().map(|v| v.elem_count()).sum()
    }

    fn p(&self, name: &str) -> candle_core::Result<&Tensor> {
        self.params
            .get(name)
            .map(|v| v.as_tensor())
            .ok_or_else(|| candle_core::Error::Msg(format!("no parameter `{name}`")))
    }

    fn linear(&self, x: &Tensor, prefix: &str) -> candle_core::Result<Tensor> {
        x.matmul(self.p(&format!("{prefix}.w"))?)?
            .broadcast_add(self.p(&format!("{prefix}.b"))?)
    }

    /// One camera: `[B·T, patch_len]` patches and `[B, L]` language → `[B, 2K + D]`.
    fn camera(&self, cam: &str, patches: &Tensor, lang: &Tensor) -> candle_core::Result<Tensor> {
        let s = &self.shape;
        let (t, d) = (s.tokens(), s.token_dim);
        let b = lang.dim(0)?;
        let x = self.linear(patches, &format!("{cam}.patch"))?;
        let x = x
            .reshape((b, t, d))?
            .broadcast_add(self.p(&format!("{cam}.pos"))?)?;
        let film = self.linear(lang, &format!("{cam}.film"))?;
        let gamma = (film.narrow(1, 0, d)? + 1.0)?.unsqueeze(1)?;
        let beta = film.narrow(1, d, d)?.unsqueeze(1)?;
        let x = x.broadcast_mul(&gamma)?.broadcast_add(&beta)?;
        let x = act(&x)?;
        let x = x.reshape((b * t, d))?;
        let h = act(&self.linear(&x, &format!("{cam}.mlp1"))?)?;
        let x = (&x + self.linear(&h, &format!("{cam}.mlp2"))?)?;
        // Spatial softmax: K maps over the T patches, then expected patch coordinates.
        let logits = self.linear(&x, &format!("{cam}.kp"))?;
        let attn = logits
            .reshape((b, t, s.keypoints))?
            .transpose(1, 2)?
            .contiguous()?;
        let attn = candle_nn::ops::softmax(&attn, D::Minus1)?;
        let kp = attn
            .reshape((b * s.keypoints, t))?
            .matmul(&self.grid)?
            .reshape((b, 2 * s.keypoints))?;
        let mean = x.reshape((b, t, d))?.mean(1)?;
        Tensor::cat(&[&kp, &mean], 1)
    }

    /// The forward pass.
    pub fn forward(&self, input: &NetInput) -> candle_core::Result<NetOutput> {
        let lang = self.linear(&input.prompt, "lang")?.tanh()?;
        let agent = self.camera(CAMERAS[0], &input.patches[0], &lang)?;
        let wrist = self.camera(CAMERAS[1], &input.patches[1], &lang)?;
        let state = act(&self.linear(&input.state, "state")?)?;
        let fused = Tensor::cat(&[&agent, &wrist, &lang, &state], 1)?;
        let h = act(&self.linear(&fused, "fuse1")?)?;
        let hidden = act(&self.linear(&h, "fuse2")?)?;
        let actions = self.linear(&hidden, "act")?;
        let aux = self.linear(&hidden, "aux")?;
        Ok(NetOutput {
            hidden,
            actions,
            aux,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(shape: &NetShape, b: usize, value: f32) -> NetInput {
        let dev = Device::Cpu;
        let patches =
            || Tensor::full(value, (b * shape.tokens(), shape.patch_len()), &dev).unwrap();
        NetInput {
            patches: [patches(), patches()],
            prompt: Tensor::full(0.1f32, (b, shape.prompt_buckets), &dev).unwrap(),
            state: Tensor::zeros((b, 11), DType::F32, &dev).unwrap(),
        }
    }

    #[test]
    fn forward_shapes_and_seeded_init() {
        let shape = NetShape {
            prompt_buckets: 64,
            hidden_dim: 32,
            ..NetShape::default()
        };
        let net = Net::init(shape, 3).unwrap();
        let out = net.forward(&input(&shape, 2, 0.2)).unwrap();
        assert_eq!(out.hidden.dims(), [2, 32]);
        assert_eq!(out.actions.dims(), [2, 70]);
        assert_eq!(out.aux.dims(), [2, AUX_DIM]);
        let again = Net::init(shape, 3).unwrap();
        let out2 = again.forward(&input(&shape, 2, 0.2)).unwrap();
        let a: Vec<f32> = out.actions.flatten_all().unwrap().to_vec1().unwrap();
        let b: Vec<f32> = out2.actions.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(a, b);
        let other = Net::init(shape, 4).unwrap();
        let c: Vec<f32> = other
            .forward(&input(&shape, 2, 0.2))
            .unwrap()
            .actions
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_ne!(a, c);
    }
}
