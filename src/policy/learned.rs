//! The embedded learned policy: a small visuomotor network trained here by behaviour cloning
//! on the scripted expert's demonstrations (`safecast demos`, then `safecast policy train`).
//!
//! It sees only what a VLA sees — the two camera images, the 8-D state and the prompt of each
//! [`Observation`] — and never the task name, the simulator or any label. It returns a chunk
//! of `horizon` actions and, as its hidden state, its own activations: the fused features
//! before the action head ([`HIDDEN_LAYER`]). The architecture is in [`model`]; the
//! observation features in [`features`].
//!
//! Weights live in a directory holding [`MODEL_FILE`] (safetensors) and [`CARD_FILE`] (JSON:
//! shape, normalisation, training settings and provenance). `--policy learned` loads
//! [`SHIPPED_DIR`]; `--policy learned:DIR` loads another.

pub mod augment;
pub mod bench;
pub mod data;
pub mod features;
pub mod fused;
pub mod gelu;
pub mod lerobot;
pub mod model;
pub mod optim;
pub mod plot;
pub mod train;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use candle_core::Device;

use super::{Hidden, Inference, Observation, Policy, PolicyError, Timing};
use data::{Normaliser, eval_input};
use features::{SmallImage, prompt_features};
use model::{Net, NetShape};

/// Weights file in a model directory.
pub const MODEL_FILE: &str = "model.safetensors";
/// Card file in a model directory.
pub const CARD_FILE: &str = "card.json";
/// Card format tag.
pub const CARD_FORMAT: &str = "safecast-learned-policy/1";
/// The layer whose activations are the hidden state.
pub const HIDDEN_LAYER: &str =
    "fuse2 (GELU of the second fused layer, the input of the action head)";
/// The shipped weights, relative to the repository root.
pub const SHIPPED_DIR: &str = "models/learned";

/// Errors of the learned policy and its trainer.
#[derive(Debug, thiserror::Error)]
pub enum LearnedError {
    /// Reading or writing a file failed.
    #[error("{path}: {detail}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error, as text.
        detail: String,
    },
    /// A training config field is invalid.
    #[error("{path}: field `{field}`: {detail}")]
    Config {
        /// The config file.
        path: String,
        /// The field.
        field: String,
        /// What is wrong.
        detail: String,
    },
    /// The weights or their card do not load or do not match the network.
    #[error("weights {path}: {detail}")]
    Weights {
        /// The weights file or model directory.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// The demonstrations do not load.
    #[error("demonstrations {path}: {detail}")]
    Demos {
        /// The demonstrations' path.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// Training found no usable sample.
    #[error("no training data: {detail}")]
    NoData {
        /// Why.
        detail: String,
    },
    /// A resumed run's checkpoint was written with another config.
    #[error(
        "{path} was written by a run with a different config; use another --out, the same config, or --force to start over"
    )]
    ResumeMismatch {
        /// The output directory.
        path: String,
    },
    /// The output directory holds weights that no resumable run of this config made.
    #[error(
        "{path}: already holds {what} that this run would replace; refusing (pass --force to replace them, or choose another --out)"
    )]
    Exists {
        /// The output directory.
        path: String,
        /// What is there (`model.safetensors, card.json`).
        what: String,
    },
    /// Training was interrupted; the checkpoint allows resuming.
    #[error("stopped after {epochs_done} epochs; rerun the same command to resume")]
    Stopped {
        /// Epochs completed before the stop.
        epochs_done: usize,
    },
    /// The loss became NaN or infinite.
    #[error("training diverged (non-finite loss) in epoch {epoch} at step {step}")]
    Diverged {
        /// The epoch, from 0.
        epoch: usize,
        /// The optimiser step.
        step: u64,
    },
    /// A tensor operation failed.
    #[error("tensor error while {what}: {detail}")]
    Tensor {
        /// What was being done.
        what: &'static str,
        /// The tensor library's error.
        detail: String,
    },
}

/// What a model directory says about its weights.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Card {
    /// Card format tag; must equal [`CARD_FORMAT`].
    pub format: String,
    /// The network's shape.
    pub net: NetShape,
    /// Feature and action normalisation statistics of the training data.
    pub norm: Normaliser,
    /// The training config that produced the weights.
    pub train: train::TrainConfig,
    /// Number of trainable parameters.
    pub parameters: usize,
    /// Which layer's activations are the hidden state ([`HIDDEN_LAYER`]).
    pub hidden_layer: String,
    /// Training samples (frames).
    pub train_samples: usize,
    /// Validation samples (frames).
    pub val_samples: usize,
    /// Mean training loss of the last epoch.
    pub final_train_loss: Option<f64>,
    /// Mean validation loss of the last epoch.
    pub final_val_loss: Option<f64>,
    /// Training wall time, seconds.
    pub wall_secs: f64,
    /// The command, the data and anything else about where the weights came from.
    pub provenance: serde_json::Value,
    /// Measured success rates, added after evaluation (`null` until then).
    pub evaluation: serde_json::Value,
}

impl Card {
    /// Reads a card.
    pub fn load(path: &Path) -> Result<Self, LearnedError> {
        let text = crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)
            .map_err(|e| LearnedError::Io {
                path: path.display().to_string(),
                detail: e.detail(),
            })?;
        let card: Card = serde_json::from_str(&text).map_err(|e| LearnedError::Weights {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        if card.format != CARD_FORMAT {
            return Err(LearnedError::Weights {
                path: path.display().to_string(),
                detail: format!("format `{}`; expected `{CARD_FORMAT}`", card.format),
            });
        }
        card.net.check().map_err(|detail| LearnedError::Weights {
            path: path.display().to_string(),
            detail,
        })?;
        if !card.norm.is_valid() {
            return Err(LearnedError::Weights {
                path: path.display().to_string(),
                detail: "normalisation statistics of the wrong width or not finite".into(),
            });
        }
        Ok(card)
    }

    /// Writes the card (pretty JSON, atomically).
    pub fn save(&self, path: &Path) -> Result<(), LearnedError> {
        let json = serde_json::to_vec_pretty(self).map_err(|e| LearnedError::Io {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        train::write_atomic(path, &json)
    }
}

thread_local! {
    /// A one-thread pool per calling thread, for [`on_one_thread`] (`None` if the thread could
    /// not be made; the forward pass then runs on the caller's pool).
    static ONE_THREAD: Option<rayon::ThreadPool> =
        rayon::ThreadPoolBuilder::new().num_threads(1).build().ok();
}

/// Runs `f` where rayon (and so candle's matmuls) sees one thread.
fn on_one_thread<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_num_threads() <= 1 {
        return f();
    }
    ONE_THREAD.with(|pool| match pool {
        Some(pool) => pool.install(f),
        None => f(),
    })
}

/// Loaded weights: the network and its card. Shared read-only between policies.
#[derive(Debug)]
pub struct Model {
    /// The model directory.
    pub dir: PathBuf,
    /// Its card.
    pub card: Card,
    net: Net,
}

impl Model {
    /// Loads `dir/model.safetensors` and `dir/card.json`.
    pub fn load(dir: &Path) -> Result<Self, LearnedError> {
        let card = Card::load(&dir.join(CARD_FILE))?;
        let wpath = dir.join(MODEL_FILE);
        let tensors = candle_core::safetensors::load(&wpath, &Device::Cpu).map_err(|e| {
            LearnedError::Weights {
                path: wpath.display().to_string(),
                detail: e.to_string(),
            }
        })?;
        let net = Net::from_tensors(card.net, tensors).map_err(|detail| LearnedError::Weights {
            path: wpath.display().to_string(),
            detail,
        })?;
        Ok(Self {
            dir: dir.to_path_buf(),
            card,
            net,
        })
    }

    /// A seeded, untrained network of `shape` with identity normalisation: what `bench
    /// learned --shape` times (never a policy anyone should run).
    pub fn untrained(shape: NetShape) -> Result<Self, LearnedError> {
        let net = Net::init(shape, 0).map_err(|e| LearnedError::Tensor {
            what: "initialising an untrained network",
            detail: e.to_string(),
        })?;
        let identity = |dim: usize| data::Stats {
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
        };
        let card = Card {
            format: CARD_FORMAT.to_string(),
            net: shape,
            norm: Normaliser {
                state: identity(features::STATE_FEATURES),
                action: identity(7),
                aux: identity(model::AUX_DIM),
            },
            train: train::TrainConfig::default(),
            parameters: net.parameter_count(),
            hidden_layer: HIDDEN_LAYER.to_string(),
            train_samples: 0,
            val_samples: 0,
            final_train_loss: None,
            final_val_loss: None,
            wall_secs: 0.0,
            provenance: serde_json::Value::Null,
            evaluation: serde_json::Value::Null,
        };
        Ok(Self {
            dir: PathBuf::from("(untrained)"),
            card,
            net,
        })
    }

    /// Action chunk `[H][7]` (clamped to [-1, 1]) and hidden state of one observation.
    pub fn act(&self, obs: &Observation) -> Result<(Vec<[f32; 7]>, Vec<f32>), LearnedError> {
        let shape = &self.card.net;
        let px = shape.image_px;
        let small = |img: &Option<super::Image>| match img {
            Some(i) if i.is_consistent() && i.width > 0 && i.height > 0 => {
                SmallImage::from_image(i, px)
            }
            _ => SmallImage::black(px),
        };
        let (agent, wrist) = (small(&obs.agentview), small(&obs.wrist));
        self.act_small(&agent, &wrist, obs.state, &obs.prompt)
    }

    /// [`Model::act`] on images already at the input side.
    ///
    /// The forward pass runs on one thread: at batch 1 candle's matmuls split into pieces
    /// too small for a second thread to pay (issue 29: at 2 threads the p90 latency was above
    /// PyTorch's), and rollouts that run side by side keep to their own cores. gemm splits
    /// over output tiles only, so the values are the same bits either way (tested).
    pub fn act_small(
        &self,
        agent: &SmallImage,
        wrist: &SmallImage,
        state: [f32; 8],
        prompt: &str,
    ) -> Result<(Vec<[f32; 7]>, Vec<f32>), LearnedError> {
        let shape = &self.card.net;
        let prompt = prompt_features(prompt, shape.prompt_buckets);
        let err = |what| {
            move |e: candle_core::Error| LearnedError::Tensor {
                what,
                detail: e.to_string(),
            }
        };
        // Weights trained on random crops see the centred crop (their evaluation view).
        let input = eval_input(
            shape,
            &self.card.norm,
            &[(agent, wrist, state, prompt.as_slice())],
            &self.card.train.augment,
        )
        .map_err(err("featurising"))?;
        let out = on_one_thread(|| self.net.forward(&input)).map_err(err("inference"))?;
        let hidden: Vec<f32> = out
            .hidden
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .map_err(err("reading the hidden state"))?;
        let flat: Vec<f32> = out
            .actions
            .flatten_all()
            .and_then(|t| t.to_vec1())
            .map_err(err("reading the actions"))?;
        let actions = flat
            .chunks_exact(7)
            .map(|row| {
                let mut a = [0f32; 7];
                for (k, v) in a.iter_mut().enumerate() {
                    *v = self
                        .card
                        .norm
                        .action
                        .denormalise(row[k], k)
                        .clamp(-1.0, 1.0);
                }
                a
            })
            .collect();
        Ok((actions, hidden))
    }
}

/// Where `learned` (no directory) loads from: `models/learned` under the working directory
/// if it exists there, else under the source tree.
pub fn shipped_dir() -> PathBuf {
    shipped(SHIPPED_DIR)
}

/// Where the shipped weights of session 7 load from (`--policy learned-noaug`): behaviour
/// cloning with a ±2 px shift and no colour augmentation, kept as the colour-brittle policy.
pub const NOAUG_DIR: &str = "models/learned-noaug";

/// A shipped model directory (`models/…`): under the working directory if it is there, else
/// under the source tree.
pub fn shipped(rel: &str) -> PathBuf {
    let local = PathBuf::from(rel);
    if local.join(CARD_FILE).is_file() {
        return local;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

/// The in-process names of the learned policy: `learned`, `learned-noaug` and `learned:DIR`.
pub fn is_learned_name(name: &str) -> bool {
    name == "learned" || name == "learned-noaug" || name.starts_with("learned:")
}

/// Loads a model once per directory per process (workers share it).
pub fn cached_model(dir: &Path) -> Result<Arc<Model>, LearnedError> {
    static CACHE: OnceLock<Mutex<Vec<Arc<Model>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
    let mut guard = cache.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(m) = guard.iter().find(|m| m.dir == dir) {
        return Ok(m.clone());
    }
    let m = Arc::new(Model::load(dir)?);
    guard.push(m.clone());
    Ok(m)
}

/// Steps of each chunk the learned policy asks to be played (its metadata's `replan_every`,
/// which clients use unless configured otherwise). Played 5 steps open-loop without
/// ensembling its chunks drift; with [`TEMPORAL_ENSEMBLE`] replanning every 5 steps does as
/// well as every 2 (docs/learned.md).
pub const REPLAN_EVERY: usize = 5;

/// Temporal-ensemble decay the learned policy asks for (its metadata's `temporal_ensemble`,
/// ACT's m): each step plays the mean of every chunk's prediction for it, weight `exp(-m·i)`
/// with i = 0 the oldest. On 100 source episodes it took the shipped weights from 38 to 79
/// successes, and the DAgger weights d3 from 47 to 86 (docs/learned.md).
pub const TEMPORAL_ENSEMBLE: f32 = 0.01;

/// The learned policy behind the [`Policy`] trait.
#[derive(Debug, Clone)]
pub struct LearnedPolicy {
    model: Arc<Model>,
}

impl LearnedPolicy {
    /// Wraps loaded weights.
    pub fn new(model: Arc<Model>) -> Self {
        Self { model }
    }

    /// Opens `learned` (the shipped weights), `learned-noaug` (the session-7 weights,
    /// trained without colour augmentation) or `learned:DIR`.
    pub fn open(name: &str) -> Result<Self, PolicyError> {
        let dir = match name.strip_prefix("learned:") {
            Some(d) if !d.is_empty() => PathBuf::from(d),
            _ if name == "learned-noaug" => shipped(NOAUG_DIR),
            _ => shipped_dir(),
        };
        let model = cached_model(&dir).map_err(|e| PolicyError::InProcess {
            name: name.to_string(),
            detail: e.to_string(),
        })?;
        Ok(Self::new(model))
    }

    /// The loaded weights.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl Policy for LearnedPolicy {
    fn metadata(&self) -> serde_json::Value {
        let c = &self.model.card;
        serde_json::json!({
            "policy": "learned",
            "weights": self.model.dir.display().to_string(),
            "parameters": c.parameters,
            "hidden_layer": c.hidden_layer,
            "hidden_dim": c.net.hidden_dim,
            "action_horizon": c.net.horizon,
            "replan_every": REPLAN_EVERY,
            "temporal_ensemble": TEMPORAL_ENSEMBLE,
            "image_px": c.net.image_px,
        })
    }

    /// Starts an episode. The task name is ignored: the policy knows only its observations.
    fn reset(&mut self, _task: &str, _prompt: &str) -> Result<(), PolicyError> {
        Ok(())
    }

    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        let t0 = Instant::now();
        let (actions, hidden) = self.model.act(obs).map_err(|e| PolicyError::InProcess {
            name: "learned".into(),
            detail: e.to_string(),
        })?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        Ok(Inference {
            actions,
            hidden: Some(Hidden {
                shape: vec![hidden.len()],
                data: hidden,
            }),
            timing: Timing {
                infer_ms: ms,
                server_ms: Some(ms),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Image;

    #[test]
    fn the_forward_pass_on_one_thread_gives_the_bits_of_candles_threaded_one() {
        let m = Model::untrained(NetShape::default()).unwrap();
        let img = |k: u32| Image {
            width: 80,
            height: 60,
            rgb: (0..80 * 60 * 3)
                .map(|i| ((i * k + 7) % 251) as u8)
                .collect(),
        };
        let obs = Observation {
            agentview: Some(img(3)),
            wrist: Some(img(5)),
            state: [0.1, -0.2, 1.0, 3.0, 0.1, 0.0, 0.04, -0.04],
            prompt: "put the bowl on the plate".into(),
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        // Inside a 2-thread pool `act` moves the forward pass to its one-thread pool; the
        // network called directly there splits candle's matmuls over both threads.
        let (actions, hidden) = pool.install(|| m.act(&obs)).unwrap();
        let shape = &m.card.net;
        let agent = SmallImage::from_image(obs.agentview.as_ref().unwrap(), shape.image_px);
        let wrist = SmallImage::from_image(obs.wrist.as_ref().unwrap(), shape.image_px);
        let prompt = prompt_features(&obs.prompt, shape.prompt_buckets);
        let input = eval_input(
            shape,
            &m.card.norm,
            &[(&agent, &wrist, obs.state, prompt.as_slice())],
            &m.card.train.augment,
        )
        .unwrap();
        let threaded = pool.install(|| {
            assert_eq!(rayon::current_num_threads(), 2);
            m.net.forward(&input).unwrap()
        });
        let want: Vec<f32> = threaded.hidden.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(hidden, want);
        assert_eq!(actions.len(), shape.horizon);
    }

    /// A model directory with fresh (one-epoch) weights of a small shape, trained with `train`
    /// on top of the small test defaults.
    fn small_model_with(train: train::TrainConfig) -> (tempfile::TempDir, Model) {
        let dir = tempfile::tempdir().unwrap();
        let eps = train::training_tests::synthetic(2, 8, 32);
        let file = train::TrainFile {
            train,
            net: NetShape {
                image_px: 32,
                hidden_dim: 64,
                prompt_buckets: 64,
                ..NetShape::default()
            },
        };
        train::train(
            &eps,
            &file,
            dir.path(),
            serde_json::json!({}),
            &mut train::Quiet,
        )
        .unwrap();
        let m = Model::load(dir.path()).unwrap();
        (dir, m)
    }

    fn small_train() -> train::TrainConfig {
        train::TrainConfig {
            epochs: 1,
            batch_size: 8,
            val_every: 0,
            ..train::TrainConfig::default()
        }
    }

    /// A model directory with fresh (untrained) weights of a small shape.
    fn fresh_model() -> (tempfile::TempDir, Arc<Model>) {
        let (dir, m) = small_model_with(small_train());
        (dir, Arc::new(m))
    }

    fn obs(prompt: &str) -> Observation {
        let img = |v: u8| Image {
            width: 128,
            height: 128,
            rgb: (0..128 * 128 * 3).map(|i| (i % 7) as u8 * v).collect(),
        };
        Observation {
            agentview: Some(img(20)),
            wrist: Some(img(30)),
            state: [-0.2, 0.0, 1.1, 3.1, 0.0, 0.0, 0.04, -0.04],
            prompt: prompt.into(),
        }
    }

    #[test]
    fn augmentation_is_off_at_inference() {
        // Weights trained with openpi's augmentation answer an observation the same every
        // time, and the same as the same weights whose card says no augmentation.
        let (_dir, mut m) = small_model_with(train::TrainConfig {
            shift_px: 0,
            augment: augment::AugmentConfig::openpi(),
            ..small_train()
        });
        assert_eq!(m.card.train.augment, augment::AugmentConfig::openpi());
        let o = obs("pick up the bowl");
        let first = m.act(&o).unwrap();
        assert_eq!(first, m.act(&o).unwrap());
        // No rotation and no colour jitter at inference: a card without them acts the same.
        m.card.train.augment = augment::AugmentConfig {
            crop_scale: 0.95,
            ..augment::AugmentConfig::default()
        };
        assert_eq!(first, m.act(&o).unwrap());
        // The crop is the centred evaluation view: without it the network sees another image.
        m.card.train.augment = augment::AugmentConfig::default();
        assert_ne!(first.1, m.act(&o).unwrap().1);
    }

    #[test]
    fn the_task_name_does_not_change_the_actions() {
        let (_d, m) = fresh_model();
        let mut a = LearnedPolicy::new(m.clone());
        let mut b = LearnedPolicy::new(m);
        a.reset("pick_up_the_black_bowl_on_the_stove", "pick up the bowl")
            .unwrap();
        b.reset("some_other_task_entirely", "pick up the bowl")
            .unwrap();
        let o = obs("pick up the bowl");
        let (ia, ib) = (a.infer(&o).unwrap(), b.infer(&o).unwrap());
        assert_eq!(ia.actions, ib.actions);
        assert_eq!(ia.hidden, ib.hidden);
        // It does look at the observation: another prompt or another image moves the output.
        let other = a.infer(&obs("put the zorblax in the drawer")).unwrap();
        assert_ne!(other.hidden, ia.hidden);
        let mut dark = obs("pick up the bowl");
        dark.agentview = Some(Image::black(128, 128));
        assert_ne!(a.infer(&dark).unwrap().hidden, ia.hidden);
    }

    #[test]
    fn outputs_are_chunks_with_a_hidden_state_and_missing_cameras_do_not_fail() {
        let (_d, m) = fresh_model();
        let mut p = LearnedPolicy::new(m.clone());
        let mut o = obs("");
        o.wrist = None;
        o.agentview = Some(Image {
            width: 3,
            height: 5,
            rgb: vec![1; 7],
        });
        let inf = p.infer(&o).unwrap();
        assert_eq!(inf.actions.len(), m.card.net.horizon);
        assert!(
            inf.actions
                .iter()
                .flatten()
                .all(|v| (-1.0..=1.0).contains(v))
        );
        let h = inf.hidden.unwrap();
        assert_eq!(h.shape, vec![m.card.net.hidden_dim]);
        assert!(h.data.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_damaged_model_directory_is_a_clear_error() {
        let (d, _) = fresh_model();
        std::fs::write(d.path().join(MODEL_FILE), b"not safetensors").unwrap();
        let e = Model::load(d.path()).unwrap_err().to_string();
        assert!(e.contains("model.safetensors"), "{e}");
        std::fs::write(d.path().join(CARD_FILE), b"{}").unwrap();
        let e = Model::load(d.path()).unwrap_err().to_string();
        assert!(e.contains("card.json"), "{e}");
        let e = LearnedPolicy::open("learned:/nonexistent/dir")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/dir"), "{e}");
    }

    /// The shipped weights on rendered frames (crops of `docs/contact_sheet.png`, at several
    /// sizes and aspect ratios): the f32 resize and the fused GELU give the actions and hidden
    /// states of the f64 resize and candle's `gelu`, bit for bit.
    #[test]
    fn the_shipped_weights_give_the_same_actions_as_before_the_f32_resize_and_fused_gelu() {
        let m = Model::load(&shipped_dir()).unwrap();
        let sheet_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/contact_sheet.png");
        let sheet = image::open(sheet_path).unwrap().to_rgb8();
        let crop = |x: u32, y: u32, w: u32, h: u32| Image {
            width: w,
            height: h,
            rgb: image::imageops::crop_imm(&sheet, x, y, w, h)
                .to_image()
                .into_raw(),
        };
        let px = m.card.net.image_px as u32;
        let cases = [
            ((0, 0, 256, 256), (300, 400, 256, 256)),
            ((10, 20, 224, 224), (170, 180, 224, 224)),
            ((0, 300, 160, 160), (165, 300, 160, 160)),
            ((50, 600, 320, 240), (200, 100, 128, 128)),
            ((400, 500, 256, 200), (30, 700, 64, 64)),
        ];
        for (a, w) in cases {
            let (agent, wrist) = (crop(a.0, a.1, a.2, a.3), crop(w.0, w.1, w.2, w.3));
            let o = Observation {
                agentview: Some(agent.clone()),
                wrist: Some(wrist.clone()),
                state: [-0.2, 0.05, 1.1, 3.1, 0.1, 0.0, 0.03, -0.03],
                prompt: "pick up the black bowl between the plate and the ramekin and place it on the plate".into(),
            };
            let new = m.act(&o).unwrap();
            let old_small = |img: &Image| SmallImage {
                side_px: px as usize,
                rgb: crate::policy::resize::reference_resize_with_pad(img, px, px).rgb,
            };
            model::CANDLE_GELU.with(|c| c.set(true));
            let old = m
                .act_small(&old_small(&agent), &old_small(&wrist), o.state, &o.prompt)
                .unwrap();
            model::CANDLE_GELU.with(|c| c.set(false));
            let max_diff = new
                .0
                .iter()
                .flatten()
                .zip(old.0.iter().flatten())
                .map(|(x, y)| (x - y).abs())
                .fold(0f32, f32::max);
            assert!(
                max_diff <= 1e-5,
                "{a:?}/{w:?}: actions differ by {max_diff}"
            );
            assert_eq!(new, old, "{a:?}/{w:?}: not bit for bit");
        }
    }

    /// The learned policy sees observations only: no path of this module reaches the
    /// simulator, the scene or the episode loop.
    #[test]
    fn the_module_does_not_depend_on_scene_sim_or_rollout() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/policy");
        let mut files = vec![root.join("learned.rs")];
        let mut dirs = vec![root.join("learned")];
        while let Some(dir) = dirs.pop() {
            for e in std::fs::read_dir(dir).unwrap() {
                let path = e.unwrap().path();
                if path.is_dir() {
                    dirs.push(path);
                } else {
                    files.push(path);
                }
            }
        }
        files.sort();
        assert!(files.len() >= 5);
        assert!(files.iter().any(|f| f.ends_with("learned/fused/camera.rs")));
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            // Spelled at run time, so this test's own text does not match.
            for module in ["scene", "sim", "rollout", "render"] {
                for banned in [
                    format!("crate::{module}"),
                    format!("super::super::{module}"),
                ] {
                    assert!(!text.contains(&banned), "{} uses {banned}", f.display());
                }
            }
            assert!(
                !text.contains(&["mujoco", "_rs"].concat()),
                "{}",
                f.display()
            );
        }
    }
}
