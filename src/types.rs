//! Small types every layer shares: camera images, hidden states, inference timings and the
//! episode label. The bottom layer: it depends on no other module of the crate.

#![warn(missing_docs)]

use serde::{Deserialize, Serialize};

/// An RGB image, row-major H×W×3 u8.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The pixels, row-major, 3 bytes each.
    pub rgb: Vec<u8>,
}

impl Image {
    /// A black image.
    pub fn black(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            rgb: vec![0; width as usize * height as usize * 3],
        }
    }

    /// True when the buffer length matches width × height × 3.
    pub fn is_consistent(&self) -> bool {
        self.rgb.len() == self.width as usize * self.height as usize * 3
    }
}

/// A hidden state: a vector `[D]` or per-token states `[K, D]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Hidden {
    /// `[D]` or `[K, D]`.
    pub shape: Vec<usize>,
    /// The values, row-major; as many as the shape's product.
    pub data: Vec<f32>,
}

/// Timing of one inference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timing {
    /// Wall time of the call as the client saw it (ms).
    pub infer_ms: f64,
    /// The server's own figure (`policy_timing.infer_ms`), when it sends one.
    pub server_ms: Option<f64>,
}

/// How an episode is labelled. `Aborted` (the policy or the simulator failed) is never counted
/// as a failure; `Stopped` (ended by the runtime monitor's alarm) is never counted as a success
/// or a failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// The goal held within the step budget.
    Success,
    /// The step budget ran out.
    Failure,
    /// The policy or the simulator failed.
    Aborted,
    /// The runtime monitor alarmed and ended the episode.
    Stopped,
}

impl Label {
    /// The label as written in records and summaries.
    pub fn as_str(self) -> &'static str {
        match self {
            Label::Success => "success",
            Label::Failure => "failure",
            Label::Aborted => "aborted",
            Label::Stopped => "stopped",
        }
    }
}
