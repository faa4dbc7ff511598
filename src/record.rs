//! Labelled rollouts on disk: one MCAP file per episode (schemas in `docs/record.md`).
//!
//! [`RolloutWriter`] writes to `<name>.mcap.partial` and renames to `<name>.mcap` in
//! [`RolloutWriter::finish`], so a crash never leaves a file that [`read_rollout`] accepts.
//! An aborted episode is still finished, with label `aborted`.

#![warn(missing_docs)]

pub mod hidden;
pub mod meta;
pub mod monitor;
mod read;
pub mod schema;
pub mod trajectory;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use serde::{Deserialize, Serialize};

use crate::types::{Hidden, Image};

pub use hidden::{HiddenDtype, decode_hidden, encode_hidden};
pub use monitor::{MonitorMeta, MonitorScore, TOPIC_MONITOR};
pub use read::{
    MAX_CHUNK_BYTES, MAX_RECORD_BYTES, list_rollouts, read_rollout, read_rollout_bytes,
};

/// Topic of the per-step channel.
pub const TOPIC_STEP: &str = "/rollout/step";
/// Topic of the hidden-state channel.
pub const TOPIC_HIDDEN: &str = "/rollout/hidden";
/// Topic of the metadata channel (one message, written by `finish`).
pub const TOPIC_META: &str = "/rollout/meta";
/// Camera topics are `/camera/<name>`.
pub const TOPIC_CAMERA_PREFIX: &str = "/camera/";
/// Name of the MCAP metadata record.
pub const METADATA_NAME: &str = "safecast.rollout";
/// Message encoding of the hidden channel.
pub const HIDDEN_ENCODING: &str = "safecast.hidden.v1";
/// Suffix of a file still being written.
pub const PARTIAL_SUFFIX: &str = ".partial";

/// Errors of the recorder.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Reading, writing or renaming the file failed.
    #[error("{path}: {detail}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error, as text.
        detail: String,
    },
    /// The MCAP library rejected the file or a write.
    #[error("{path}: MCAP error: {detail}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The library's error.
        detail: String,
    },
    /// A message does not decode.
    #[error("{path}: bad message on {topic} (#{index}): {detail}")]
    BadMessage {
        /// The rollout file.
        path: PathBuf,
        /// The message's topic.
        topic: String,
        /// Its index among the topic's messages, from 0.
        index: usize,
        /// What is wrong.
        detail: String,
    },
    /// The file has no `/rollout/meta` message (never finished).
    #[error("{path}: no rollout metadata; the file was not finished by safecast")]
    MissingMeta {
        /// The file.
        path: PathBuf,
    },
    /// The file is a `.partial` one, still being written or abandoned.
    #[error("{path}: a `.partial` file is an unfinished rollout")]
    Partial {
        /// The file.
        path: PathBuf,
    },
    /// The path does not end in `.mcap`.
    #[error("{path}: rollout files must end in `.mcap`")]
    BadPath {
        /// The path.
        path: PathBuf,
    },
    /// A camera frame cannot be encoded.
    #[error("{path}: cannot encode the {camera} image: {detail}")]
    Image {
        /// The rollout file.
        path: PathBuf,
        /// The camera's name.
        camera: String,
        /// The encoder's error.
        detail: String,
    },
}

/// Episode label (the one label type, [`crate::types::Label`]).
pub use crate::types::Label;

/// Timing summary of an episode.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RolloutTimings {
    /// Wall time of the whole episode.
    pub wall_secs: f64,
    /// Number of policy inferences.
    pub inferences: u32,
    /// Sum and max of client-side inference times.
    pub infer_ms_total: f64,
    /// Largest client-side inference time, ms.
    pub infer_ms_max: f64,
    /// Sum of server-reported inference times, when the server sends them.
    pub server_ms_total: Option<f64>,
}

impl RolloutTimings {
    /// Adds one inference's timing.
    pub fn add_inference(&mut self, t: &crate::types::Timing) {
        self.inferences += 1;
        self.infer_ms_total += t.infer_ms;
        self.infer_ms_max = self.infer_ms_max.max(t.infer_ms);
        if let Some(s) = t.server_ms {
            *self.server_ms_total.get_or_insert(0.0) += s;
        }
    }
}

/// Everything known about an episode once it ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutMeta {
    /// Episode id, e.g. `t0-i1-s2`.
    pub id: String,
    /// The task's name.
    pub task: String,
    /// Initial-state index.
    pub init: u32,
    /// Episode seed.
    pub seed: u64,
    /// The instruction sent to the policy.
    pub prompt: String,
    /// Ids of the perturbations applied; empty for a source episode.
    #[serde(default)]
    pub perturbation_ids: Vec<String>,
    /// [`crate::perturb::PerturbationSet::content_hash`] of the perturbation the episode ran
    /// under, so a resume notices a file edited under the same id; absent for a source episode
    /// and in records that predate it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation_hash: Option<String>,
    /// The arm, when it is not the bundled MJCF Panda: the URDF robot's name and content hash
    /// ([`crate::robot::Robot::label`]), so a resume never mixes robots.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// The trainer's condition label (`source`, `lighting/warm_dim`, `language/passive`, …);
    /// empty in records that predate it.
    #[serde(default)]
    pub condition: String,
    /// Dataset split: `src_train`, `src_cal`, `cs_train`, `cs_cal` or `eval`.
    pub split: String,
    /// The policy's address.
    pub policy_address: String,
    /// The policy's metadata frame.
    #[serde(default)]
    pub policy_metadata: serde_json::Value,
    /// Outcome.
    pub label: Label,
    /// Why the episode ended (`success`, `max_steps`, or the policy error text).
    pub termination: String,
    /// Control steps taken.
    pub steps: u32,
    /// Timing summary.
    #[serde(default)]
    pub timings: RolloutTimings,
    /// The runtime monitor's account, when the episode ran under `--monitor`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub monitor: Option<MonitorMeta>,
}

/// One control step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Control step, from 0.
    pub step: u32,
    /// End-effector position, world frame (m).
    pub ee_pos_m: [f64; 3],
    /// The 8-D state sent to the policy.
    pub proprio: [f32; 8],
    /// The action applied.
    pub action: [f32; 7],
}

/// One hidden state, stamped with the step of its inference.
#[derive(Debug, Clone, PartialEq)]
pub struct HiddenRecord {
    /// Control step of the inference.
    pub step: u32,
    /// 0-based inference index in the episode.
    pub inference: u32,
    /// The hidden state.
    pub hidden: Hidden,
}

/// One camera frame as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameRecord {
    /// The camera's name.
    pub camera: String,
    /// Control step.
    pub step: u32,
    /// `png`, `jpeg` (CompressedImage) or `rgb8` (RawImage).
    pub format: String,
    /// Encoded bytes (PNG/JPEG) or raw RGB.
    pub data: Vec<u8>,
}

/// How camera frames are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageMode {
    /// No frames.
    #[default]
    None,
    /// `foxglove.CompressedImage` with PNG data.
    Png,
    /// `foxglove.CompressedImage` with JPEG data (quality [`JPEG_QUALITY`]): smaller than PNG,
    /// lossy.
    Jpeg,
    /// `foxglove.RawImage`, `rgb8`.
    Raw,
}

/// JPEG quality of [`ImageMode::Jpeg`].
pub const JPEG_QUALITY: u8 = 90;

/// Chunk compression of the written file. Readers (ours, Python's `mcap`, Foxglove) read all three.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Compression {
    /// zstd, MCAP's usual choice.
    #[default]
    Zstd,
    /// LZ4 frames.
    Lz4,
    /// Uncompressed chunks.
    None,
}

impl Compression {
    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::None => None,
        }
    }
}

/// Recorder options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordOptions {
    /// Store hidden states as f16 instead of f32.
    pub hidden_f16: bool,
    /// How camera frames are stored.
    pub images: ImageMode,
    /// Control period, used for log times (step × dt).
    pub control_dt_secs: f64,
    /// Chunk compression.
    pub compression: Compression,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self {
            hidden_f16: false,
            images: ImageMode::None,
            control_dt_secs: 0.05,
            compression: Compression::default(),
        }
    }
}

/// A rollout read back.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutRecord {
    /// The episode's metadata.
    pub meta: RolloutMeta,
    /// Every control step, in order.
    pub steps: Vec<StepRecord>,
    /// Every hidden state, in order.
    pub hidden: Vec<HiddenRecord>,
    /// Every stored camera frame, in order.
    pub frames: Vec<FrameRecord>,
    /// The runtime monitor's score per inference (`--monitor`), in order.
    pub monitor_scores: Vec<MonitorScore>,
    /// Message count per topic.
    pub message_counts: BTreeMap<String, u64>,
}

/// `<final>.partial`.
pub fn partial_path(final_path: &Path) -> PathBuf {
    let mut s = final_path.as_os_str().to_owned();
    s.push(PARTIAL_SUFFIX);
    PathBuf::from(s)
}

type McapWriter = mcap::Writer<BufWriter<File>>;

/// Writes one rollout.
pub struct RolloutWriter {
    final_path: PathBuf,
    partial: PathBuf,
    writer: Option<McapWriter>,
    opts: RecordOptions,
    ch_step: u16,
    ch_hidden: u16,
    ch_meta: u16,
    cameras: BTreeMap<String, u16>,
    image_schema: u16,
    /// `/monitor/score`, created on first use.
    ch_monitor: Option<u16>,
    sequence: u32,
    /// Set once the file has its final name; until then, dropping removes the partial file.
    finished: bool,
}

impl RolloutWriter {
    /// Starts `<path>.partial`; `path` must end in `.mcap`.
    pub fn create(path: &Path, opts: RecordOptions) -> Result<Self, RecordError> {
        if path.extension().is_none_or(|e| e != "mcap") {
            return Err(RecordError::BadPath {
                path: path.to_path_buf(),
            });
        }
        let partial = partial_path(path);
        let file = File::create(&partial).map_err(|e| RecordError::Io {
            path: partial.clone(),
            detail: error_chain(&e),
        })?;
        let mcap_err = |e: mcap::McapError| RecordError::Mcap {
            path: partial.clone(),
            detail: error_chain(&e),
        };
        let mut w = mcap::WriteOptions::new()
            .compression(opts.compression.mcap())
            .profile("")
            .library(concat!("safecast ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let no_meta = BTreeMap::new();
        let s_step = w
            .add_schema("safecast.Step", "jsonschema", schema::STEP.as_bytes())
            .map_err(mcap_err)?;
        let s_meta = w
            .add_schema(
                "safecast.RolloutMeta",
                "jsonschema",
                schema::META.as_bytes(),
            )
            .map_err(mcap_err)?;
        let ch_step = w
            .add_channel(s_step, TOPIC_STEP, "json", &no_meta)
            .map_err(mcap_err)?;
        let dtype = if opts.hidden_f16 {
            HiddenDtype::F16
        } else {
            HiddenDtype::F32
        };
        let hidden_meta: BTreeMap<String, String> = [
            ("dtype".to_string(), dtype.name().to_string()),
            (
                "layout".to_string(),
                "u32 step, u32 inference, u8 dtype (0 f32, 1 f16), u8 ndim, u16 0, ndim x u32 dims, values; little-endian".to_string(),
            ),
        ]
        .into_iter()
        .collect();
        let ch_hidden = w
            .add_channel(0, TOPIC_HIDDEN, HIDDEN_ENCODING, &hidden_meta)
            .map_err(mcap_err)?;
        let ch_meta = w
            .add_channel(s_meta, TOPIC_META, "json", &no_meta)
            .map_err(mcap_err)?;
        let image_schema = match opts.images {
            ImageMode::None => 0,
            ImageMode::Png | ImageMode::Jpeg => w
                .add_schema(
                    "foxglove.CompressedImage",
                    "jsonschema",
                    schema::COMPRESSED_IMAGE.as_bytes(),
                )
                .map_err(mcap_err)?,
            ImageMode::Raw => w
                .add_schema(
                    "foxglove.RawImage",
                    "jsonschema",
                    schema::RAW_IMAGE.as_bytes(),
                )
                .map_err(mcap_err)?,
        };
        Ok(Self {
            final_path: path.to_path_buf(),
            partial,
            writer: Some(w),
            opts,
            ch_step,
            ch_hidden,
            ch_meta,
            cameras: BTreeMap::new(),
            image_schema,
            ch_monitor: None,
            sequence: 0,
            finished: false,
        })
    }

    /// The path the finished file will have.
    pub fn final_path(&self) -> &Path {
        &self.final_path
    }

    fn time_ns(&self, step: u32) -> u64 {
        (f64::from(step) * self.opts.control_dt_secs * 1e9).round() as u64
    }

    fn write(&mut self, channel: u16, step: u32, data: &[u8]) -> Result<(), RecordError> {
        let t = self.time_ns(step);
        let seq = self.sequence;
        self.sequence += 1;
        let partial = self.partial.clone();
        let w = self.writer.as_mut().ok_or_else(|| RecordError::Mcap {
            path: partial.clone(),
            detail: "writer already finished".into(),
        })?;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: seq,
                log_time: t,
                publish_time: t,
            },
            data,
        )
        .map_err(|e| RecordError::Mcap {
            path: partial,
            detail: error_chain(&e),
        })
    }

    /// Appends one control step.
    pub fn write_step(&mut self, s: &StepRecord) -> Result<(), RecordError> {
        let json = serde_json::to_vec(s).map_err(|e| RecordError::Io {
            path: self.partial.clone(),
            detail: e.to_string(),
        })?;
        self.write(self.ch_step, s.step, &json)
    }

    /// Appends a hidden state produced by inference `inference` at control step `step`.
    pub fn write_hidden(
        &mut self,
        step: u32,
        inference: u32,
        hidden: &Hidden,
    ) -> Result<(), RecordError> {
        let dtype = if self.opts.hidden_f16 {
            HiddenDtype::F16
        } else {
            HiddenDtype::F32
        };
        let bytes = encode_hidden(step, inference, hidden, dtype).map_err(|detail| {
            RecordError::BadMessage {
                path: self.partial.clone(),
                topic: TOPIC_HIDDEN.into(),
                index: inference as usize,
                detail,
            }
        })?;
        self.write(self.ch_hidden, step, &bytes)
    }

    /// Appends a camera frame (ignored when images are off).
    pub fn write_image(&mut self, camera: &str, step: u32, img: &Image) -> Result<(), RecordError> {
        if self.opts.images == ImageMode::None {
            return Ok(());
        }
        let ch = match self.cameras.get(camera) {
            Some(&c) => c,
            None => {
                let topic = format!("{TOPIC_CAMERA_PREFIX}{camera}");
                let partial = self.partial.clone();
                let schema = self.image_schema;
                let w = self.writer.as_mut().ok_or_else(|| RecordError::Mcap {
                    path: partial.clone(),
                    detail: "writer already finished".into(),
                })?;
                let ch_meta: BTreeMap<String, String> = [(
                    "control_dt_secs".to_string(),
                    self.opts.control_dt_secs.to_string(),
                )]
                .into_iter()
                .collect();
                let c = w
                    .add_channel(schema, &topic, "json", &ch_meta)
                    .map_err(|e| RecordError::Mcap {
                        path: partial,
                        detail: error_chain(&e),
                    })?;
                self.cameras.insert(camera.to_string(), c);
                c
            }
        };
        let t = self.time_ns(step);
        let ts = serde_json::json!({"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000});
        let b64 = base64::engine::general_purpose::STANDARD;
        let msg = match self.opts.images {
            ImageMode::Png | ImageMode::Jpeg => {
                let jpeg = self.opts.images == ImageMode::Jpeg;
                let format = if jpeg { "jpeg" } else { "png" };
                let bytes = encode_image(img, jpeg);
                let bytes = bytes.map_err(|detail| RecordError::Image {
                    path: self.partial.clone(),
                    camera: camera.to_string(),
                    detail,
                })?;
                serde_json::json!({"timestamp": ts, "frame_id": camera, "format": format, "data": b64.encode(bytes)})
            }
            _ => serde_json::json!({
                "timestamp": ts, "frame_id": camera, "width": img.width, "height": img.height,
                "encoding": "rgb8", "step": img.width * 3, "data": b64.encode(&img.rgb),
            }),
        };
        self.write(ch, step, msg.to_string().as_bytes())
    }

    /// Writes the metadata (record and `/rollout/meta` message), closes the file and renames it
    /// to its final name. Returns that path.
    pub fn finish(mut self, meta: &RolloutMeta) -> Result<PathBuf, RecordError> {
        let json = serde_json::to_string(meta).map_err(|e| RecordError::Io {
            path: self.partial.clone(),
            detail: e.to_string(),
        })?;
        self.write(self.ch_meta, meta.steps, json.as_bytes())?;
        let partial = self.partial.clone();
        let mcap_err = |e: mcap::McapError| RecordError::Mcap {
            path: partial.clone(),
            detail: error_chain(&e),
        };
        let mut w = self.writer.take().ok_or_else(|| RecordError::Mcap {
            path: partial.clone(),
            detail: "writer already finished".into(),
        })?;
        let mut fields: BTreeMap<String, String> = BTreeMap::new();
        fields.insert("json".into(), json);
        fields.insert("id".into(), meta.id.clone());
        fields.insert("task".into(), meta.task.clone());
        fields.insert("label".into(), meta.label.as_str().into());
        fields.insert("termination".into(), meta.termination.clone());
        fields.insert("steps".into(), meta.steps.to_string());
        fields.insert("split".into(), meta.split.clone());
        w.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: fields,
        })
        .map_err(mcap_err)?;
        w.finish().map_err(mcap_err)?;
        let mut inner = w.into_inner();
        use std::io::Write as _;
        inner.flush().map_err(|e| RecordError::Io {
            path: partial.clone(),
            detail: error_chain(&e),
        })?;
        let file = inner.into_inner().map_err(|e| RecordError::Io {
            path: partial.clone(),
            detail: error_chain(e.error()),
        })?;
        file.sync_all().map_err(|e| RecordError::Io {
            path: partial.clone(),
            detail: error_chain(&e),
        })?;
        drop(file);
        std::fs::rename(&partial, &self.final_path).map_err(|e| RecordError::Io {
            path: self.final_path.clone(),
            detail: format!("cannot rename from {}: {e}", partial.display()),
        })?;
        self.finished = true;
        Ok(self.final_path.clone())
    }
}

/// An error with its sources, naming a full disk (ENOSPC) outright: the MCAP writer's own
/// message ("I/O error from writing ...") hides it.
pub fn error_chain(e: &(dyn std::error::Error + 'static)) -> String {
    let mut text = e.to_string();
    let mut disk_full = false;
    let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = cur {
        if let Some(io) = err.downcast_ref::<std::io::Error>()
            && (io.raw_os_error() == Some(28) || io.kind() == std::io::ErrorKind::StorageFull)
        {
            disk_full = true;
        }
        if let Some(src) = err.source() {
            text.push_str(&format!(": {src}"));
        }
        cur = err.source();
    }
    if disk_full {
        text.push_str(" (ENOSPC: the disk is full; free space and rerun)");
    }
    text
}

impl Drop for RolloutWriter {
    /// A writer dropped before [`RolloutWriter::finish`] (an error, a full disk) removes its
    /// `.partial` file, so nothing half-written is left behind. A killed process leaves it;
    /// the next writer of the same record truncates and reuses it.
    fn drop(&mut self) {
        if !self.finished {
            drop(self.writer.take());
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

fn check_rgb(img: &Image) -> Result<(), String> {
    if img.is_consistent() {
        return Ok(());
    }
    Err(format!(
        "{} bytes for {}x{} RGB",
        img.rgb.len(),
        img.width,
        img.height
    ))
}

/// PNG or JPEG ([`JPEG_QUALITY`]) bytes of an RGB image.
fn encode_image(img: &Image, jpeg: bool) -> Result<Vec<u8>, String> {
    use image::ImageEncoder as _;
    check_rgb(img)?;
    let mut out = Vec::new();
    let (w, h, rgb) = (img.width, img.height, image::ExtendedColorType::Rgb8);
    let done = if jpeg {
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, JPEG_QUALITY)
            .encode(&img.rgb, w, h, rgb)
    } else {
        image::codecs::png::PngEncoder::new(&mut out).write_image(&img.rgb, w, h, rgb)
    };
    done.map_err(|e| e.to_string())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample_meta(label: Label, steps: u32) -> RolloutMeta {
        RolloutMeta {
            id: "task0-init3-seed7".into(),
            task: "task0".into(),
            init: 3,
            seed: 7,
            prompt: "pick up the black bowl".into(),
            perturbation_ids: vec![],
            perturbation_hash: None,
            robot: None,
            condition: String::new(),
            split: "train".into(),
            policy_address: "scripted-noise".into(),
            policy_metadata: serde_json::json!({"policy": "scripted-noise"}),
            label,
            termination: "max_steps".into(),
            steps,
            timings: RolloutTimings {
                wall_secs: 1.5,
                inferences: 2,
                ..Default::default()
            },
            monitor: None,
        }
    }

    fn write_sample(dir: &Path, opts: RecordOptions) -> PathBuf {
        let path = dir.join("r.mcap");
        let mut w = RolloutWriter::create(&path, opts).unwrap();
        for s in 0..10u32 {
            w.write_step(&StepRecord {
                step: s,
                ee_pos_m: [f64::from(s) * 0.01, 0.0, 1.0],
                proprio: [0.5; 8],
                action: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
            })
            .unwrap();
            if s % 5 == 0 {
                let h = Hidden {
                    shape: vec![4],
                    data: vec![s as f32, 0.5, -0.25, 1.0],
                };
                w.write_hidden(s, s / 5, &h).unwrap();
                w.write_image("agentview", s, &Image::black(4, 4)).unwrap();
            }
        }
        assert!(partial_path(&path).exists());
        assert!(!path.exists());
        let out = w.finish(&sample_meta(Label::Success, 10)).unwrap();
        assert!(!partial_path(&path).exists());
        out
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_sample(
            dir.path(),
            RecordOptions {
                images: ImageMode::Png,
                ..Default::default()
            },
        );
        let r = read_rollout(&path).unwrap();
        assert_eq!(r.meta, sample_meta(Label::Success, 10));
        assert_eq!(r.steps.len(), 10);
        assert_eq!(r.steps[3].ee_pos_m, [0.03, 0.0, 1.0]);
        assert_eq!(r.hidden.len(), 2);
        assert_eq!(r.hidden[1].step, 5);
        assert_eq!(r.hidden[1].inference, 1);
        assert_eq!(r.hidden[1].hidden.data, vec![5.0, 0.5, -0.25, 1.0]);
        assert_eq!(r.frames.len(), 2);
        assert_eq!(&r.frames[0].data[1..4], b"PNG");
        assert_eq!(r.message_counts[TOPIC_STEP], 10);
        assert_eq!(r.message_counts[TOPIC_META], 1);
    }

    #[test]
    fn f16_hidden_round_trips_within_rounding() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_sample(
            dir.path(),
            RecordOptions {
                hidden_f16: true,
                ..Default::default()
            },
        );
        let r = read_rollout(&path).unwrap();
        assert_eq!(r.hidden[0].hidden.data, vec![0.0, 0.5, -0.25, 1.0]);
        assert!(r.frames.is_empty());
    }

    #[test]
    fn unfinished_files_are_not_rollouts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.mcap");
        {
            let mut w = RolloutWriter::create(&path, RecordOptions::default()).unwrap();
            w.write_step(&StepRecord {
                step: 0,
                ee_pos_m: [0.0; 3],
                proprio: [0.0; 8],
                action: [0.0; 7],
            })
            .unwrap();
            // Dropped without finish (an error): the partial file goes with it.
        }
        assert!(!path.exists());
        let partial = partial_path(&path);
        assert!(!partial.exists());
        // A crash mid-episode (no destructor runs) leaves it.
        let w = RolloutWriter::create(&path, RecordOptions::default()).unwrap();
        std::mem::forget(w);
        assert!(partial.exists());
        assert!(matches!(
            read_rollout(&partial),
            Err(RecordError::Partial { .. })
        ));
        // Even renamed by hand, it is no rollout.
        std::fs::rename(&partial, &path).unwrap();
        assert!(read_rollout(&path).is_err());
        assert!(matches!(
            RolloutWriter::create(&dir.path().join("y.bin"), RecordOptions::default()),
            Err(RecordError::BadPath { .. })
        ));
    }

    #[test]
    fn list_skips_partial() {
        let dir = tempfile::tempdir().unwrap();
        write_sample(dir.path(), RecordOptions::default());
        let _w =
            RolloutWriter::create(&dir.path().join("b.mcap"), RecordOptions::default()).unwrap();
        let l = list_rollouts(dir.path()).unwrap();
        assert_eq!(l, vec![dir.path().join("r.mcap")]);
    }
}
