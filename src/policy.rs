//! The policy hook: a [`Policy`] trait, observations as openpi's LIBERO client builds them,
//! and clients for remote VLAs (openpi websocket, OpenVLA REST) plus in-process policies.
//!
//! Use [`connect`] with an address (`ws://HOST:PORT`, `http://HOST:PORT/act`, or an in-process
//! name such as `scripted-noise`) and wrap the result in a [`ChunkedPolicy`] to replan every
//! k steps, as openpi's LIBERO client does.

#![warn(missing_docs)]

pub mod chunked;
pub mod config;
pub mod learned;
pub mod msgpack_numpy;
pub mod openpi;
pub mod resize;
pub mod rest;
pub mod scripted;
pub mod server;
pub mod tls;
pub mod websocket;

pub use crate::types::{Hidden, Image, Timing};
pub use chunked::{ChunkStep, ChunkedPolicy, InferenceInfo};
pub use config::{PolicyAddress, PolicyConfig, PolicyConfigFile};
pub use resize::resize_with_pad;

/// One observation sent to the policy (openpi LIBERO keys, SPEC §6).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// `observation/image`, already preprocessed by [`preprocess`] if the client wants it.
    pub agentview: Option<Image>,
    /// `observation/wrist_image`.
    pub wrist: Option<Image>,
    /// `observation/state`: eef pos (3), eef axis-angle (3), 2 finger qpos.
    pub state: [f32; 8],
    /// `prompt`.
    pub prompt: String,
}

/// The reply to one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Inference {
    /// The action chunk, `[H, 7]`: Δpos (3), Δaxis-angle (3), gripper.
    pub actions: Vec<[f32; 7]>,
    /// The model's hidden state (embedding), when the server sends one.
    pub hidden: Option<Hidden>,
    /// How long the inference took.
    pub timing: Timing,
}

/// The dummy action sent during the settle steps: no motion, gripper open.
pub const DUMMY_ACTION: [f32; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
/// Settle steps with [`DUMMY_ACTION`] before the first inference.
pub const SETTLE_STEPS: usize = 10;
/// Default replanning period (steps).
pub const DEFAULT_REPLAN_EVERY: usize = 5;
/// Most rows an action chunk may have (LIBERO episodes are 220 steps; openpi chunks are
/// 10–50 rows). Longer chunks abort the episode.
pub const MAX_CHUNK_ROWS: usize = 1024;
/// Most values a hidden state may hold (`D` or `K × D`; OpenVLA's is 4096, pi0's 1024 per
/// token). Larger ones abort the episode.
pub const MAX_HIDDEN_VALUES: usize = 1 << 21;

/// Errors from policies. Every variant aborts the episode (label `aborted`, never `failure`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    /// No connection could be made within the retry budget.
    #[error("cannot connect to policy server {address} after {attempts} attempt(s): {detail}")]
    Connect {
        /// The server address.
        address: String,
        /// Attempts made.
        attempts: u32,
        /// The last attempt's error.
        detail: String,
    },
    /// The server did not answer in time.
    #[error("policy server {address} did not answer within {timeout_secs} s while {phase}")]
    Timeout {
        /// The server address.
        address: String,
        /// What the client was waiting for, e.g. `waiting for the reply`.
        phase: &'static str,
        /// The timeout, seconds.
        timeout_secs: f64,
    },
    /// The server closed the connection without a usable reply.
    #[error("policy server {address} closed the connection (code {code:?}): {reason}")]
    Closed {
        /// The server address.
        address: String,
        /// The websocket close code, if any.
        code: Option<u16>,
        /// The close reason.
        reason: String,
    },
    /// The server sent an error message (openpi sends a traceback before closing).
    #[error("policy server {address} reported an error (close code {close_code:?}):\n{message}")]
    ServerError {
        /// The server address.
        address: String,
        /// The server's message.
        message: String,
        /// The websocket close code that followed, if any.
        close_code: Option<u16>,
    },
    /// A reply does not decode or lacks required keys.
    #[error("malformed reply from {address}: {detail}")]
    Malformed {
        /// The server address.
        address: String,
        /// What is wrong.
        detail: String,
    },
    /// The actions are not `[H, 7]` (or `[7]`) with H ≥ 1.
    #[error("policy returned actions of shape {shape:?}; expected [H, 7] (or [7]) with H >= 1")]
    ActionShape {
        /// The shape received.
        shape: Vec<usize>,
    },
    /// An action value is NaN or infinite.
    #[error("policy returned a non-finite action at chunk row {row}, dimension {dim}")]
    NonFiniteAction {
        /// Chunk row.
        row: usize,
        /// Action dimension, 0–6.
        dim: usize,
    },
    /// The chunk has more rows than [`MAX_CHUNK_ROWS`].
    #[error("policy returned an action chunk of {rows} rows; the limit is {limit}")]
    ChunkTooLong {
        /// Rows received.
        rows: usize,
        /// The limit.
        limit: usize,
    },
    /// The hidden state is malformed or larger than [`MAX_HIDDEN_VALUES`].
    #[error("policy returned a bad hidden state: {detail}")]
    BadHidden {
        /// What is wrong.
        detail: String,
    },
    /// A received frame exceeds the size limit.
    #[error("a frame of {size} bytes exceeds the limit of {limit} bytes")]
    FrameTooLarge {
        /// The limit, bytes.
        limit: usize,
        /// The frame's size, bytes.
        size: usize,
    },
    /// A policy address does not parse or names nothing known.
    #[error("bad policy address `{address}`: {reason}")]
    BadAddress {
        /// The address as given.
        address: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A policy config file cannot be read or is invalid.
    #[error("policy config {path}: {detail}")]
    Config {
        /// The config file.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// A REST policy answered with a non-success HTTP status.
    #[error("HTTP {status} from {url}: {body}")]
    Http {
        /// The request URL.
        url: String,
        /// The HTTP status code.
        status: u16,
        /// The response body.
        body: String,
    },
    /// Reading from or writing to the connection failed.
    #[error("I/O with {address}: {detail}")]
    Io {
        /// The server address.
        address: String,
        /// The I/O error, as text.
        detail: String,
    },
    /// The observation cannot be sent (e.g. a missing or mis-sized image).
    #[error("bad observation: {detail}")]
    BadObservation {
        /// What is wrong.
        detail: String,
    },
    /// An in-process policy failed.
    #[error("in-process policy `{name}` failed: {detail}")]
    InProcess {
        /// The policy's name.
        name: String,
        /// Its error.
        detail: String,
    },
}

/// A policy: `reset` at the start of an episode, then `infer` per replanning step.
pub trait Policy: Send {
    /// What the policy says about itself (openpi's metadata frame for remote policies).
    fn metadata(&self) -> serde_json::Value;
    /// Starts an episode.
    fn reset(&mut self, task: &str, prompt: &str) -> Result<(), PolicyError>;
    /// One inference: an action chunk, maybe a hidden state, and timing.
    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError>;
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn metadata(&self) -> serde_json::Value {
        (**self).metadata()
    }
    fn reset(&mut self, task: &str, prompt: &str) -> Result<(), PolicyError> {
        (**self).reset(task, prompt)
    }
    fn infer(&mut self, obs: &Observation) -> Result<Inference, PolicyError> {
        (**self).infer(obs)
    }
}

/// Axis-angle (rotation vector) of a unit quaternion in (x, y, z, w) order, exactly as
/// robosuite's `quat2axisangle` (which openpi's LIBERO client uses for the state).
pub fn axis_angle_from_quat_xyzw(q: [f64; 4]) -> [f64; 3] {
    let w = q[3].clamp(-1.0, 1.0);
    let den = (1.0 - w * w).sqrt();
    if den == 0.0 {
        return [0.0; 3];
    }
    let k = 2.0 * w.acos() / den;
    [q[0] * k, q[1] * k, q[2] * k]
}

/// The 8-D LIBERO state: eef position (m), eef axis-angle, the two finger joint positions.
/// MuJoCo stores quaternions as (w, x, y, z): pass `[x, y, z, w]`.
pub fn libero_state(
    eef_pos_m: [f64; 3],
    eef_quat_xyzw: [f64; 4],
    finger_qpos_m: [f64; 2],
) -> [f32; 8] {
    let aa = axis_angle_from_quat_xyzw(eef_quat_xyzw);
    [
        eef_pos_m[0] as f32,
        eef_pos_m[1] as f32,
        eef_pos_m[2] as f32,
        aa[0] as f32,
        aa[1] as f32,
        aa[2] as f32,
        finger_qpos_m[0] as f32,
        finger_qpos_m[1] as f32,
    ]
}

/// Checks an action array: shape `[H, 7]` or `[7]`, H ≥ 1, all values finite.
pub fn actions_from_array(shape: &[usize], values: &[f32]) -> Result<Vec<[f32; 7]>, PolicyError> {
    let rows = check_action_shape(shape)?;
    if values.len() != rows * 7 {
        return Err(PolicyError::ActionShape {
            shape: shape.to_vec(),
        });
    }
    let mut out = Vec::with_capacity(rows);
    for (row, chunk) in values.chunks_exact(7).enumerate() {
        let mut a = [0f32; 7];
        for (dim, (dst, &v)) in a.iter_mut().zip(chunk).enumerate() {
            if !v.is_finite() {
                return Err(PolicyError::NonFiniteAction { row, dim });
            }
            *dst = v;
        }
        out.push(a);
    }
    Ok(out)
}

/// The rows of an action array of `shape`: `[7]` or `[H, 7]` with 1 ≤ H ≤ [`MAX_CHUNK_ROWS`].
/// Checked before any value is converted.
pub fn check_action_shape(shape: &[usize]) -> Result<usize, PolicyError> {
    let rows = match shape {
        [7] => 1,
        [h, 7] if *h >= 1 => *h,
        _ => {
            return Err(PolicyError::ActionShape {
                shape: shape.to_vec(),
            });
        }
    };
    if rows > MAX_CHUNK_ROWS {
        return Err(PolicyError::ChunkTooLong {
            rows,
            limit: MAX_CHUNK_ROWS,
        });
    }
    Ok(rows)
}

/// Checks a hidden state's shape before its values are converted: `[D]` or `[K, D]`, at
/// least one and at most [`MAX_HIDDEN_VALUES`] values.
pub fn check_hidden_shape(shape: &[usize]) -> Result<usize, String> {
    let n = shape
        .iter()
        .try_fold(1usize, |acc, &s| acc.checked_mul(s))
        .unwrap_or(usize::MAX);
    if !(1..=2).contains(&shape.len()) || n == 0 {
        return Err(format!(
            "hidden state of shape {shape:?}; expected [D] or [K, D] with D, K >= 1"
        ));
    }
    if n > MAX_HIDDEN_VALUES {
        return Err(format!(
            "hidden state of shape {shape:?} holds {n} values; the limit is {MAX_HIDDEN_VALUES}"
        ));
    }
    Ok(n)
}

/// Checks a hidden state: shape `[D]` or `[K, D]` matching the data length, every value finite.
pub fn hidden_from_array(shape: &[usize], data: Vec<f32>) -> Result<Hidden, String> {
    let n = check_hidden_shape(shape)?;
    if n != data.len() {
        return Err(format!(
            "hidden state of shape {shape:?} with {} values; expected [D] or [K, D]",
            data.len()
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "hidden state value {i} of shape {shape:?} is {} (NaN or infinite)",
            data[i]
        ));
    }
    Ok(Hidden {
        shape: shape.to_vec(),
        data,
    })
}

/// Image preprocessing of openpi's LIBERO client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PreprocessConfig {
    /// Rotate by 180° (`img[::-1, ::-1]`).
    pub rotate_180: bool,
    /// Resize with padding to a square of this side; `None` keeps the size.
    pub size: Option<u32>,
}

impl Default for PreprocessConfig {
    fn default() -> Self {
        Self {
            rotate_180: true,
            size: Some(224),
        }
    }
}

/// Rotates 180° and resizes with padding, as openpi's LIBERO example does.
pub fn preprocess(img: &Image, cfg: &PreprocessConfig) -> Image {
    let rotated = if cfg.rotate_180 {
        rotate_180(img)
    } else {
        img.clone()
    };
    match cfg.size {
        Some(s) => resize_with_pad(&rotated, s, s),
        None => rotated,
    }
}

/// Rotates an image by 180°.
pub fn rotate_180(img: &Image) -> Image {
    let mut rgb = Vec::with_capacity(img.rgb.len());
    for px in img.rgb.chunks_exact(3).rev() {
        rgb.extend_from_slice(px);
    }
    Image {
        width: img.width,
        height: img.height,
        rgb,
    }
}

/// Opens a policy from an address: `ws://HOST:PORT[/path]` or `wss://…` (openpi websocket),
/// `http://HOST:PORT/act` or `https://…` (OpenVLA REST), or an in-process name
/// (`scripted-noise`).
pub fn connect(address: &str, cfg: &PolicyConfig) -> Result<Box<dyn Policy>, PolicyError> {
    let policy = open_policy(address, cfg)?;
    if tracing::enabled!(tracing::Level::DEBUG) {
        let mut metadata = policy.metadata().to_string();
        if metadata.len() > 400 {
            let cut = (0..=400)
                .rev()
                .find(|&i| metadata.is_char_boundary(i))
                .unwrap_or(0);
            metadata.truncate(cut);
            metadata.push('…');
        }
        tracing::debug!(address, %metadata, "policy connection opened");
    }
    Ok(policy)
}

/// [`connect`] without the log line.
fn open_policy(address: &str, cfg: &PolicyConfig) -> Result<Box<dyn Policy>, PolicyError> {
    match PolicyAddress::parse(address)? {
        PolicyAddress::WebSocket { .. } => {
            Ok(Box::new(websocket::WebSocketPolicy::connect(address, cfg)?))
        }
        PolicyAddress::Rest { url } => Ok(Box::new(rest::RestPolicy::new(&url, cfg)?)),
        PolicyAddress::InProcess { name } if learned::is_learned_name(&name) => {
            Ok(Box::new(learned::LearnedPolicy::open(&name)?))
        }
        PolicyAddress::InProcess { name } => scripted::by_name(&name, cfg),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Image {
        let mut rgb = Vec::new();
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[(x * 255 / w.max(1)) as u8, (y * 255 / h.max(1)) as u8, 7]);
            }
        }
        Image {
            width: w,
            height: h,
            rgb,
        }
    }

    #[test]
    fn rotate_is_a_180_flip() {
        let img = gradient(3, 2);
        let r = rotate_180(&img);
        // Pixel (x, y) lands at (w-1-x, h-1-y).
        for y in 0..2usize {
            for x in 0..3usize {
                let src = &img.rgb[(y * 3 + x) * 3..][..3];
                let dst = &r.rgb[((1 - y) * 3 + (2 - x)) * 3..][..3];
                assert_eq!(src, dst);
            }
        }
        assert_eq!(rotate_180(&r), img);
    }

    #[test]
    fn resize_with_pad_keeps_aspect_and_pads() {
        let img = gradient(256, 128);
        let out = resize_with_pad(&img, 224, 224);
        assert_eq!((out.width, out.height), (224, 224));
        // Content is 224×112 centred: rows 0..56 and 168..224 are black.
        let px = |x: usize, y: usize| &out.rgb[(y * 224 + x) * 3..][..3];
        assert_eq!(px(100, 10), &[0, 0, 0]);
        assert_eq!(px(100, 200), &[0, 0, 0]);
        assert_eq!(px(100, 100)[2], 7, "a constant channel stays constant");
        // Horizontal gradient is preserved roughly.
        assert!(px(10, 100)[0] < px(200, 100)[0]);
    }

    #[test]
    fn same_size_is_identity_and_constant_images_stay_constant() {
        let img = gradient(224, 224);
        assert_eq!(resize_with_pad(&img, 224, 224), img);
        let flat = Image {
            width: 128,
            height: 128,
            rgb: vec![100; 128 * 128 * 3],
        };
        let up = resize_with_pad(&flat, 224, 224);
        assert!(up.rgb.iter().all(|&v| v == 100));
    }

    #[test]
    fn axis_angle_of_quaternions() {
        assert_eq!(axis_angle_from_quat_xyzw([0.0, 0.0, 0.0, 1.0]), [0.0; 3]);
        // 90° about z: q = (0, 0, sin 45°, cos 45°) -> (0, 0, π/2).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let aa = axis_angle_from_quat_xyzw([0.0, 0.0, h, h]);
        assert!(aa[0].abs() < 1e-12 && aa[1].abs() < 1e-12);
        assert!((aa[2] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // 180° about x (the LIBERO gripper-down orientation): (π, 0, 0).
        let aa = axis_angle_from_quat_xyzw([1.0, 0.0, 0.0, 0.0]);
        assert!((aa[0] - std::f64::consts::PI).abs() < 1e-12);
        let s = libero_state([0.1, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0], [0.04, -0.04]);
        assert_eq!(s[0], 0.1);
        assert_eq!(s[7], -0.04);
    }

    #[test]
    fn action_checks() {
        assert_eq!(actions_from_array(&[7], &[0.0; 7]).unwrap().len(), 1);
        assert_eq!(actions_from_array(&[2, 7], &[0.5; 14]).unwrap()[1][6], 0.5);
        assert_eq!(
            actions_from_array(&[2, 6], &[0.0; 12]),
            Err(PolicyError::ActionShape { shape: vec![2, 6] })
        );
        let mut v = [0.0; 14];
        v[9] = f32::NAN;
        assert_eq!(
            actions_from_array(&[2, 7], &v),
            Err(PolicyError::NonFiniteAction { row: 1, dim: 2 })
        );
    }
}
