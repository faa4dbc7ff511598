//! The LeRobot v2.1 layout in openpi's LIBERO schema: the feature table, `meta/info.json`,
//! `meta/tasks.jsonl`, `meta/episodes.jsonl`, `meta/episodes_stats.jsonl` and the per-episode
//! statistics. Pure: builds JSON values; [`super::store`] writes them.

use serde_json::{Value, json};

/// `codebase_version` of the layout written.
pub const CODEBASE_VERSION: &str = "v2.1";
/// `robot_type` (openpi's LIBERO conversion).
pub const ROBOT_TYPE: &str = "panda";
/// Frames per second: one frame per 20 Hz control step.
pub const FPS: u32 = 20;
/// Episodes per `data/chunk-NNN` folder (LeRobot's default).
pub const CHUNKS_SIZE: usize = 1000;
/// The data path template.
pub const DATA_PATH: &str = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet";
/// Width of `state` (`sim.proprio()`: eef xyz, eef axis-angle, two finger joints).
pub const STATE_DIM: usize = 8;
/// Width of `actions` (Δpos, Δaxis-angle, gripper; LIBERO's convention).
pub const ACTION_DIM: usize = 7;
/// Width of `privileged_objects` (xyz of the object to move, then of the receptacle).
pub const PRIVILEGED_DIM: usize = 6;

/// The two image features, in column order.
pub const IMAGE_FEATURES: [&str; 2] = ["image", "wrist_image"];
/// The float vector features, with their widths, in column order.
pub const VECTOR_FEATURES: [(&str, usize); 3] = [
    ("state", STATE_DIM),
    ("actions", ACTION_DIM),
    ("privileged_objects", PRIVILEGED_DIM),
];
/// The vector features of a dataset: `privileged_objects` only when the simulator state is
/// known (the expert's demonstrations, not converted rollouts).
pub fn vector_features(privileged: bool) -> &'static [(&'static str, usize)] {
    if privileged {
        &VECTOR_FEATURES
    } else {
        &VECTOR_FEATURES[..2]
    }
}

/// The index features (one value per frame), in column order, with their dtypes.
pub const INDEX_FEATURES: [(&str, &str); 5] = [
    ("timestamp", "float32"),
    ("frame_index", "int64"),
    ("episode_index", "int64"),
    ("index", "int64"),
    ("task_index", "int64"),
];

/// The relative path of an episode's parquet file.
pub fn episode_path(episode_index: usize) -> String {
    format!(
        "data/chunk-{:03}/episode_{:06}.parquet",
        episode_index / CHUNKS_SIZE,
        episode_index
    )
}

/// The `features` table of `info.json` for square images of side `size_px`.
pub fn features(size_px: u32, privileged: bool) -> Value {
    let mut f = serde_json::Map::new();
    for name in IMAGE_FEATURES {
        f.insert(
            name.to_string(),
            json!({"dtype": "image", "shape": [size_px, size_px, 3],
                   "names": ["height", "width", "channel"]}),
        );
    }
    for &(name, dim) in vector_features(privileged) {
        f.insert(
            name.to_string(),
            json!({"dtype": "float32", "shape": [dim], "names": [name]}),
        );
    }
    for (name, dtype) in INDEX_FEATURES {
        f.insert(
            name.to_string(),
            json!({"dtype": dtype, "shape": [1], "names": null}),
        );
    }
    Value::Object(f)
}

/// Totals of a finished dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Totals {
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Frames over all episodes.
    pub frames: usize,
    /// Distinct task prompts.
    pub tasks: usize,
}

/// `meta/info.json`.
pub fn info(size_px: u32, privileged: bool, totals: Totals) -> Value {
    json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": ROBOT_TYPE,
        "total_episodes": totals.episodes,
        "total_frames": totals.frames,
        "total_tasks": totals.tasks,
        "total_videos": 0,
        "total_chunks": totals.episodes.div_ceil(CHUNKS_SIZE),
        "chunks_size": CHUNKS_SIZE,
        "fps": FPS,
        "splits": {"train": format!("0:{}", totals.episodes)},
        "data_path": DATA_PATH,
        "video_path": null,
        "features": features(size_px, privileged),
    })
}

/// The `huggingface` schema metadata of each parquet file: the `datasets` features, so that
/// `datasets` reads the image columns as `Image` without being told.
pub fn hf_features_metadata(privileged: bool) -> Value {
    let mut f = serde_json::Map::new();
    for name in IMAGE_FEATURES {
        f.insert(name.to_string(), json!({"_type": "Image"}));
    }
    for &(name, dim) in vector_features(privileged) {
        f.insert(
            name.to_string(),
            json!({"feature": {"dtype": "float32", "_type": "Value"}, "length": dim,
                   "_type": "Sequence"}),
        );
    }
    for (name, dtype) in INDEX_FEATURES {
        f.insert(name.to_string(), json!({"dtype": dtype, "_type": "Value"}));
    }
    json!({"info": {"features": Value::Object(f)}})
}

/// Running min, max, sum and sum of squares of a vector feature (f64 accumulators).
#[derive(Debug, Clone, PartialEq)]
pub struct VectorStats {
    /// Per-dimension minimum.
    pub min: Vec<f64>,
    /// Per-dimension maximum.
    pub max: Vec<f64>,
    /// Per-dimension sum.
    pub sum: Vec<f64>,
    /// Per-dimension sum of squares.
    pub sum_sq: Vec<f64>,
    /// Vectors accumulated.
    pub count: u64,
}

impl VectorStats {
    /// Empty statistics of width `dim`.
    pub fn new(dim: usize) -> Self {
        Self {
            min: vec![f64::INFINITY; dim],
            max: vec![f64::NEG_INFINITY; dim],
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            count: 0,
        }
    }

    /// Adds one sample (its width must be the stats' width; extra values are ignored).
    pub fn push(&mut self, v: &[f64]) {
        for (k, x) in v.iter().enumerate().take(self.sum.len()) {
            self.min[k] = self.min[k].min(*x);
            self.max[k] = self.max[k].max(*x);
            self.sum[k] += x;
            self.sum_sq[k] += x * x;
        }
        self.count += 1;
    }

    /// Merges another accumulator of the same width.
    pub fn merge(&mut self, o: &VectorStats) {
        for k in 0..self.sum.len().min(o.sum.len()) {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
            self.sum[k] += o.sum[k];
            self.sum_sq[k] += o.sum_sq[k];
        }
        self.count += o.count;
    }

    fn mean_std(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.count.max(1) as f64;
        let mean: Vec<f64> = self.sum.iter().map(|s| s / n).collect();
        let std = self
            .sum_sq
            .iter()
            .zip(&mean)
            .map(|(q, m)| (q / n - m * m).max(0.0).sqrt())
            .collect();
        (mean, std)
    }

    /// LeRobot's `{min, max, mean, std, count}` with each statistic a vector.
    pub fn to_json(&self) -> Value {
        let (mean, std) = self.mean_std();
        json!({"min": self.min, "max": self.max, "mean": mean, "std": std, "count": [self.count]})
    }

    /// The image form: per channel, shape `[3][1][1]`, pixel values scaled to [0, 1];
    /// `count` is the number of frames (`pixels_per_frame` samples each).
    pub fn to_image_json(&self, pixels_per_frame: u64) -> Value {
        let (mean, std) = self.mean_std();
        let shape = |v: &[f64]| -> Value { v.iter().map(|x| json!([[x / 255.0]])).collect() };
        json!({
            "min": shape(&self.min),
            "max": shape(&self.max),
            "mean": shape(&mean),
            "std": shape(&std),
            "count": [self.count / pixels_per_frame.max(1)],
        })
    }
}

/// Per-episode statistics of every feature.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeStats {
    /// Per-channel pixel statistics of `image` and `wrist_image` (0–255 values).
    pub images: [VectorStats; 2],
    /// Pixels per frame of the images.
    pub pixels_per_frame: u64,
    /// `state`, `actions` and, when present, `privileged_objects`.
    pub vectors: Vec<VectorStats>,
}

impl EpisodeStats {
    /// Empty statistics for images of `pixels_per_frame` pixels.
    pub fn new(pixels_per_frame: u64, privileged: bool) -> Self {
        Self {
            images: [VectorStats::new(3), VectorStats::new(3)],
            pixels_per_frame,
            vectors: vector_features(privileged)
                .iter()
                .map(|(_, d)| VectorStats::new(*d))
                .collect(),
        }
    }

    /// Adds the pixels of one RGB frame of camera `camera` (0 = image, 1 = wrist_image).
    pub fn push_image(&mut self, camera: usize, rgb: &[u8]) {
        let Some(s) = self.images.get_mut(camera) else {
            return;
        };
        let mut part = VectorStats::new(3);
        let mut min = [255u8; 3];
        let mut max = [0u8; 3];
        let mut sum = [0u64; 3];
        let mut sq = [0u64; 3];
        for px in rgb.chunks_exact(3) {
            for c in 0..3 {
                let v = px[c];
                min[c] = min[c].min(v);
                max[c] = max[c].max(v);
                sum[c] += u64::from(v);
                sq[c] += u64::from(v) * u64::from(v);
            }
        }
        for c in 0..3 {
            part.min[c] = f64::from(min[c]);
            part.max[c] = f64::from(max[c]);
            part.sum[c] = sum[c] as f64;
            part.sum_sq[c] = sq[c] as f64;
        }
        part.count = (rgb.len() / 3) as u64;
        s.merge(&part);
    }

    /// The `stats` object of an `episodes_stats.jsonl` line. The index columns of the
    /// episode are given as (timestamps, frame indices, episode index, first global index,
    /// task index).
    pub fn to_json(
        &self,
        frames: usize,
        episode_index: usize,
        first_index: usize,
        task_index: usize,
    ) -> Value {
        let mut m = serde_json::Map::new();
        for (k, name) in IMAGE_FEATURES.iter().enumerate() {
            m.insert(
                name.to_string(),
                self.images[k].to_image_json(self.pixels_per_frame),
            );
        }
        for (k, s) in self.vectors.iter().enumerate() {
            m.insert(VECTOR_FEATURES[k].0.to_string(), s.to_json());
        }
        let mut ts = VectorStats::new(1);
        let mut fi = VectorStats::new(1);
        let mut ep = VectorStats::new(1);
        let mut ix = VectorStats::new(1);
        let mut ti = VectorStats::new(1);
        for f in 0..frames {
            ts.push(&[f64::from(timestamp(f))]);
            fi.push(&[f as f64]);
            ep.push(&[episode_index as f64]);
            ix.push(&[(first_index + f) as f64]);
            ti.push(&[task_index as f64]);
        }
        for (name, s) in [
            ("timestamp", ts),
            ("frame_index", fi),
            ("episode_index", ep),
            ("index", ix),
            ("task_index", ti),
        ] {
            m.insert(name.to_string(), s.to_json());
        }
        Value::Object(m)
    }
}

/// The timestamp of frame `frame_index` (seconds, as the float32 column stores it).
pub fn timestamp(frame_index: usize) -> f32 {
    (frame_index as f64 / f64::from(FPS)) as f32
}

/// OpenVLA's no-op test: the motion part of `action` is (near) zero and the gripper command is
/// unchanged from the previous kept action (or there is none).
pub fn is_noop(action: &[f32; ACTION_DIM], prev_kept: Option<&[f32; ACTION_DIM]>) -> bool {
    const THRESHOLD: f64 = 1e-4;
    let norm = action[..6]
        .iter()
        .map(|a| f64::from(*a).powi(2))
        .sum::<f64>()
        .sqrt();
    match prev_kept {
        None => norm < THRESHOLD,
        Some(p) => norm < THRESHOLD && action[6] == p[6],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_has_every_v21_key_and_the_openpi_features() {
        let v = info(
            256,
            true,
            Totals {
                episodes: 3,
                frames: 30,
                tasks: 2,
            },
        );
        for k in [
            "codebase_version",
            "robot_type",
            "total_episodes",
            "total_frames",
            "total_tasks",
            "total_videos",
            "total_chunks",
            "chunks_size",
            "fps",
            "splits",
            "data_path",
            "video_path",
            "features",
        ] {
            assert!(v.get(k).is_some(), "{k}");
        }
        assert_eq!(v["features"]["image"]["shape"], json!([256, 256, 3]));
        assert_eq!(v["features"]["state"]["shape"], json!([8]));
        assert_eq!(v["features"]["actions"]["shape"], json!([7]));
        assert_eq!(v["splits"]["train"], "0:3");
        assert_eq!(v["total_chunks"], 1);
        assert_eq!(episode_path(1234), "data/chunk-001/episode_001234.parquet");
    }

    #[test]
    fn stats_are_population_moments() {
        let mut s = VectorStats::new(2);
        s.push(&[1.0, -1.0]);
        s.push(&[3.0, -1.0]);
        let j = s.to_json();
        assert_eq!(j["mean"], json!([2.0, -1.0]));
        assert_eq!(j["std"], json!([1.0, 0.0]));
        assert_eq!(j["min"], json!([1.0, -1.0]));
        assert_eq!(j["count"], json!([2]));
        let mut e = EpisodeStats::new(2, true);
        e.push_image(0, &[0, 255, 10, 255, 255, 30]);
        let im = e.images[0].to_image_json(2);
        assert_eq!(im["mean"][2], json!([[20.0 / 255.0]]));
        assert_eq!(im["count"], json!([1]));
    }

    #[test]
    fn noops_follow_openvla() {
        let still = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let moving = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        assert!(is_noop(&still, None));
        assert!(is_noop(&still, Some(&moving)));
        assert!(!is_noop(&moving, None));
        // A gripper change is not a no-op.
        assert!(!is_noop(&still, Some(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])));
    }
}
