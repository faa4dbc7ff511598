//! Labelled hidden-state rollouts: the trainer's input.
//!
//! A [`Dataset`] holds [`RolloutData`] records (id, task, label, split, condition, hidden states and
//! optional end-effector positions and actions). On disk a dataset is a directory:
//!
//! - `manifest.json`: `{"format": "safecast-dataset", "version": 1, "hidden_dim": D, "rollouts": [...]}`,
//!   one entry per rollout with its metadata, `steps` (T), `tokens` (K, only for per-token hidden states),
//!   and `has_ee_pos` / `has_actions`;
//! - `hidden.f32`: every rollout's hidden states, little-endian f32, row-major (T×D or T×K×D), concatenated
//!   in manifest order;
//! - `ee_pos.f32` (T×3) and `actions.f32` (T×7): the same for rollouts that have them.
//!
//! `safecast import npz` writes this layout; the MCAP rollout recorder can build one with
//! [`Dataset::push`] and [`Dataset::write`].

#![warn(missing_docs)]

pub mod from_record;
pub mod npz;
pub mod synth;

use std::collections::BTreeSet;
use std::fmt;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Rollout outcome. Failure is the positive class everywhere.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// The task was accomplished.
    Success,
    /// The task was not accomplished (the positive class).
    Failure,
}

impl Label {
    /// Parses `"success"` or `"failure"`.
    pub fn parse(s: &str) -> Option<Label> {
        match s {
            "success" => Some(Label::Success),
            "failure" => Some(Label::Failure),
            _ => None,
        }
    }

    /// Whether this is the positive class.
    pub fn is_failure(self) -> bool {
        self == Label::Failure
    }
}

/// Which part of the experiment a rollout belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Source-distribution probe training.
    SrcTrain,
    /// Source-distribution conformal calibration.
    SrcCal,
    /// Contrast-set probe training.
    CsTrain,
    /// Contrast-set conformal calibration.
    CsCal,
    /// Deployment evaluation.
    Eval,
}

impl Split {
    /// Every split, in pipeline order.
    pub const ALL: [Split; 5] = [
        Split::SrcTrain,
        Split::SrcCal,
        Split::CsTrain,
        Split::CsCal,
        Split::Eval,
    ];

    /// Parses the snake_case name (`src_train`, …).
    pub fn parse(s: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|x| x.as_str() == s)
    }

    /// The snake_case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Split::SrcTrain => "src_train",
            Split::SrcCal => "src_cal",
            Split::CsTrain => "cs_train",
            Split::CsCal => "cs_cal",
            Split::Eval => "eval",
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Hidden states of one rollout: one row per policy inference, or several tokens per inference.
#[derive(Debug, Clone, PartialEq)]
pub enum Hidden {
    /// T×D, row-major.
    Steps {
        /// T, inferences.
        steps: usize,
        /// D, values per state.
        dim: usize,
        /// T·D values.
        data: Vec<f32>,
    },
    /// T×K×D, row-major (K tokens per inference), pooled to T×D by [`Pooling`].
    Tokens {
        /// T, inferences.
        steps: usize,
        /// K, tokens per inference.
        tokens: usize,
        /// D, values per token.
        dim: usize,
        /// T·K·D values.
        data: Vec<f32>,
    },
}

impl Hidden {
    /// T, the number of inferences.
    pub fn steps(&self) -> usize {
        match self {
            Hidden::Steps { steps, .. } | Hidden::Tokens { steps, .. } => *steps,
        }
    }

    /// D, the hidden dimension.
    pub fn dim(&self) -> usize {
        match self {
            Hidden::Steps { dim, .. } | Hidden::Tokens { dim, .. } => *dim,
        }
    }

    /// K for per-token states, `None` for T×D ones.
    pub fn tokens(&self) -> Option<usize> {
        match self {
            Hidden::Steps { .. } => None,
            Hidden::Tokens { tokens, .. } => Some(*tokens),
        }
    }

    /// The raw values, row-major.
    pub fn data(&self) -> &[f32] {
        match self {
            Hidden::Steps { data, .. } | Hidden::Tokens { data, .. } => data,
        }
    }

    /// The T×D matrix (row-major) after pooling per-token states; plain T×D states are borrowed.
    pub fn pooled(&self, pooling: Pooling) -> std::borrow::Cow<'_, [f32]> {
        match self {
            Hidden::Steps { data, .. } => std::borrow::Cow::Borrowed(data),
            Hidden::Tokens {
                steps,
                tokens,
                dim,
                data,
            } => {
                let (t_n, k_n, d_n) = (*steps, *tokens, *dim);
                let mut out = vec![0.0f32; t_n * d_n];
                if k_n == 0 || data.len() < t_n * k_n * d_n {
                    return std::borrow::Cow::Owned(out);
                }
                for t in 0..t_n {
                    let row = &mut out[t * d_n..(t + 1) * d_n];
                    let block = &data[t * k_n * d_n..(t + 1) * k_n * d_n];
                    match pooling {
                        Pooling::First => row.copy_from_slice(&block[..d_n]),
                        Pooling::Last => row.copy_from_slice(&block[(k_n - 1) * d_n..]),
                        Pooling::Mean => {
                            for k in 0..k_n {
                                for (o, v) in row.iter_mut().zip(&block[k * d_n..(k + 1) * d_n]) {
                                    *o += v;
                                }
                            }
                            let inv = 1.0 / k_n as f32;
                            row.iter_mut().for_each(|o| *o *= inv);
                        }
                    }
                }
                std::borrow::Cow::Owned(out)
            }
        }
    }
}

/// How per-token hidden states (T×K×D) become one vector per inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pooling {
    /// Mean over the tokens.
    #[default]
    Mean,
    /// The first token.
    First,
    /// The last token.
    Last,
}

/// One labelled rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutData {
    /// Unique rollout id.
    pub id: String,
    /// The task's name.
    pub task: String,
    /// Outcome.
    pub label: Label,
    /// Which part of the experiment it belongs to.
    pub split: Split,
    /// `"source"` for source-distribution rollouts, else `family/variant`, several joined by `+`
    /// (e.g. `"lighting/warm_dim"`, `"language/passive"`, `"lighting/warm_dim+language/passive"`).
    pub condition: String,
    /// Hidden states, one row (or K tokens) per inference.
    pub hidden: Hidden,
    /// End-effector positions, T×3 row-major, metres.
    pub ee_pos_m: Option<Vec<f32>>,
    /// Actions, T×7 row-major.
    pub actions: Option<Vec<f32>>,
}

impl RolloutData {
    /// T, the number of inferences.
    pub fn steps(&self) -> usize {
        self.hidden.steps()
    }
}

/// Errors reading, writing or validating datasets.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file does not parse or has the wrong shape.
    #[error("{path}: bad JSON: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A line of an `index.jsonl` is invalid.
    #[error("{path}: line {line}: {message}")]
    Index {
        /// The index file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A rollout field is invalid (shape, NaN, duplicate id, D mismatch).
    #[error("rollout {id}: field `{field}`: {message}")]
    Field {
        /// The rollout's id.
        id: String,
        /// The field.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// An array of an imported `.npz` file is invalid.
    #[error("{file}: array `{field}`: {message}")]
    Array {
        /// The `.npz` file.
        file: PathBuf,
        /// The array.
        field: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A size the manifest claims for a rollout does not fit the bytes of its array file.
    #[error("{path}: rollout {id}: field `{field}`: {message}")]
    Claim {
        /// The manifest.
        path: PathBuf,
        /// The rollout's id.
        id: String,
        /// The field whose claim does not fit (`steps`, …).
        field: String,
        /// The product and the bytes present.
        message: String,
    },
    /// A shared file guard refused (an existing output, a special file).
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    /// The manifest's format or version is not the one this build reads.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// A set of rollouts with a common hidden dimension D.
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    rollouts: Vec<RolloutData>,
    ids: BTreeSet<String>,
}

/// Manifest entry for one rollout (on-disk metadata).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ManifestRollout {
    id: String,
    task: String,
    label: Label,
    split: Split,
    condition: String,
    steps: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tokens: Option<usize>,
    has_ee_pos: bool,
    has_actions: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    format: String,
    version: u32,
    hidden_dim: Option<usize>,
    rollouts: Vec<ManifestRollout>,
}

const FORMAT: &str = "safecast-dataset";
const VERSION: u32 = 1;

fn field_err(id: &str, field: &'static str, message: impl Into<String>) -> DatasetError {
    DatasetError::Field {
        id: id.to_string(),
        field,
        message: message.into(),
    }
}

/// The files of a dataset directory.
pub const FILES: [&str; 4] = ["manifest.json", "hidden.f32", "ee_pos.f32", "actions.f32"];

/// The overwrite check of every `--out` a dataset is written to (issue 28): a directory that
/// already holds a dataset's files (or an `import npz` directory's `index.jsonl`) is refused,
/// naming them, unless `force`.
pub fn check_out(dir: &Path, force: bool) -> Result<(), DatasetError> {
    let mut names = FILES.to_vec();
    names.push("index.jsonl");
    let what = crate::files::present(dir, &names).map(|w| format!("a dataset ({w})"));
    Ok(crate::files::refuse_existing(dir, what, force)?)
}

/// Checks one rollout on its own: shapes, finiteness, non-empty.
pub fn validate_rollout(r: &RolloutData) -> Result<(), DatasetError> {
    let id = r.id.as_str();
    if id.is_empty() {
        return Err(field_err(id, "id", "is empty"));
    }
    let (t_n, d_n) = (r.hidden.steps(), r.hidden.dim());
    if t_n == 0 {
        return Err(field_err(id, "hidden", "has no steps (T = 0)"));
    }
    if d_n == 0 {
        return Err(field_err(id, "hidden", "has D = 0"));
    }
    let expect = t_n
        .checked_mul(r.hidden.tokens().unwrap_or(1))
        .and_then(|x| x.checked_mul(d_n));
    if expect != Some(r.hidden.data().len()) {
        let expect = expect.map_or("more than usize::MAX".to_string(), |e| e.to_string());
        return Err(field_err(
            id,
            "hidden",
            format!("has {} values, shape needs {expect}", r.hidden.data().len()),
        ));
    }
    if r.hidden.tokens() == Some(0) {
        return Err(field_err(id, "hidden", "has K = 0 tokens"));
    }
    if let Some(i) = r.hidden.data().iter().position(|v| !v.is_finite()) {
        return Err(field_err(
            id,
            "hidden",
            format!("value {i} is not finite (NaN or infinity)"),
        ));
    }
    for (field, arr, width) in [
        ("ee_pos", &r.ee_pos_m, 3usize),
        ("actions", &r.actions, 7usize),
    ] {
        if let Some(a) = arr {
            if Some(a.len()) != t_n.checked_mul(width) {
                return Err(field_err(
                    id,
                    field,
                    format!(
                        "has {} values, expected T×{width} = {}",
                        a.len(),
                        t_n.saturating_mul(width)
                    ),
                ));
            }
            if let Some(i) = a.iter().position(|v| !v.is_finite()) {
                return Err(field_err(id, field, format!("value {i} is not finite")));
            }
        }
    }
    Ok(())
}

impl Dataset {
    /// An empty dataset.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a rollout after validating it (shape, NaN, unique id, same D as the others).
    pub fn push(&mut self, r: RolloutData) -> Result<(), DatasetError> {
        validate_rollout(&r)?;
        if let Some(d) = self.hidden_dim()
            && r.hidden.dim() != d
        {
            return Err(field_err(
                &r.id,
                "hidden",
                format!("has D = {}, other rollouts have D = {d}", r.hidden.dim()),
            ));
        }
        if !self.ids.insert(r.id.clone()) {
            return Err(field_err(&r.id, "id", "is not unique"));
        }
        self.rollouts.push(r);
        Ok(())
    }

    /// The rollouts, in insertion order.
    pub fn rollouts(&self) -> &[RolloutData] {
        &self.rollouts
    }

    /// Number of rollouts.
    pub fn len(&self) -> usize {
        self.rollouts.len()
    }

    /// Whether the dataset is empty.
    pub fn is_empty(&self) -> bool {
        self.rollouts.is_empty()
    }

    /// The common hidden dimension D, if any rollout is present.
    pub fn hidden_dim(&self) -> Option<usize> {
        self.rollouts.first().map(|r| r.hidden.dim())
    }

    /// Indices of the rollouts in `split`.
    pub fn indices(&self, split: Split) -> Vec<usize> {
        (0..self.rollouts.len())
            .filter(|&i| self.rollouts[i].split == split)
            .collect()
    }

    /// Writes the directory layout described in the module docs (creating `dir`).
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| DatasetError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let manifest = Manifest {
            format: FORMAT.to_string(),
            version: VERSION,
            hidden_dim: self.hidden_dim(),
            rollouts: self
                .rollouts
                .iter()
                .map(|r| ManifestRollout {
                    id: r.id.clone(),
                    task: r.task.clone(),
                    label: r.label,
                    split: r.split,
                    condition: r.condition.clone(),
                    steps: r.steps(),
                    tokens: r.hidden.tokens(),
                    has_ee_pos: r.ee_pos_m.is_some(),
                    has_actions: r.actions.is_some(),
                })
                .collect(),
        };
        let mpath = dir.join("manifest.json");
        let text =
            serde_json::to_string_pretty(&manifest).map_err(|source| DatasetError::Json {
                path: mpath.clone(),
                source,
            })?;
        std::fs::write(&mpath, text).map_err(io(&mpath))?;
        type Pick = fn(&RolloutData) -> Option<&[f32]>;
        let arrays: [(&str, Pick); 3] = [
            ("hidden.f32", |r| Some(r.hidden.data())),
            ("ee_pos.f32", |r| r.ee_pos_m.as_deref()),
            ("actions.f32", |r| r.actions.as_deref()),
        ];
        for (name, pick) in arrays {
            let path = dir.join(name);
            let file = std::fs::File::create(&path).map_err(io(&path))?;
            let mut w = BufWriter::new(file);
            for r in &self.rollouts {
                if let Some(a) = pick(r) {
                    write_f32s(&mut w, a).map_err(io(&path))?;
                }
            }
            w.flush().map_err(io(&path))?;
        }
        Ok(())
    }

    /// Reads a dataset directory written by [`Dataset::write`].
    ///
    /// Every size the manifest claims (`steps`, `tokens`, `hidden_dim`) is multiplied with
    /// checked arithmetic and compared with the bytes left in its array file before anything
    /// is allocated; an array file with bytes after the last rollout is refused too.
    pub fn read(dir: &Path) -> Result<Dataset, DatasetError> {
        let mpath = dir.join("manifest.json");
        let text = crate::files::read_to_string_capped(&mpath, crate::files::MAX_META_BYTES)
            .map_err(|e| file_err(&mpath, e))?;
        let arrays = [
            ArrayFile::open(dir, "hidden.f32")?,
            ArrayFile::open(dir, "ee_pos.f32")?,
            ArrayFile::open(dir, "actions.f32")?,
        ];
        Self::decode(&text, &mpath, arrays)
    }

    /// [`Dataset::read`] on a manifest's text (`mpath` names it) and its three array streams,
    /// each with its length in bytes.
    pub(crate) fn decode(
        text: &str,
        mpath: &Path,
        mut arrays: [ArrayFile; 3],
    ) -> Result<Dataset, DatasetError> {
        let mpath = mpath.to_path_buf();
        let manifest: Manifest =
            serde_json::from_str(text).map_err(|source| DatasetError::Json {
                path: mpath.clone(),
                source,
            })?;
        if manifest.format != FORMAT || manifest.version != VERSION {
            return Err(DatasetError::Format {
                path: mpath,
                message: format!(
                    "format {:?} version {} is not {FORMAT:?} version {VERSION}",
                    manifest.format, manifest.version
                ),
            });
        }
        let d_n = manifest.hidden_dim.unwrap_or(0);
        let mut ds = Dataset::new();
        for m in manifest.rollouts {
            let claim = |factors: &[(&'static str, u64)]| Claim {
                manifest: &mpath,
                id: &m.id,
                factors: factors.to_vec(),
            };
            let (t, d) = (m.steps as u64, d_n as u64);
            let data = match m.tokens {
                None => arrays[0].take(claim(&[("steps", t), ("hidden_dim", d)]))?,
                Some(k) => arrays[0].take(claim(&[
                    ("steps", t),
                    ("tokens", k as u64),
                    ("hidden_dim", d),
                ]))?,
            };
            let hidden = match m.tokens {
                None => Hidden::Steps {
                    steps: m.steps,
                    dim: d_n,
                    data,
                },
                Some(tokens) => Hidden::Tokens {
                    steps: m.steps,
                    tokens,
                    dim: d_n,
                    data,
                },
            };
            let ee_pos_m = if m.has_ee_pos {
                Some(arrays[1].take(claim(&[("steps", t), ("xyz", 3)]))?)
            } else {
                None
            };
            let actions = if m.has_actions {
                Some(arrays[2].take(claim(&[("steps", t), ("action", 7)]))?)
            } else {
                None
            };
            ds.push(RolloutData {
                id: m.id,
                task: m.task,
                label: m.label,
                split: m.split,
                condition: m.condition,
                hidden,
                ee_pos_m,
                actions,
            })
            .map_err(|e| DatasetError::Format {
                path: mpath.clone(),
                message: e.to_string(),
            })?;
        }
        for a in &arrays {
            a.check_consumed(&mpath)?;
        }
        Ok(ds)
    }
}

fn file_err(path: &Path, e: crate::files::FileError) -> DatasetError {
    match e {
        crate::files::FileError::Io { path, source } => DatasetError::Io { path, source },
        other => DatasetError::Format {
            path: path.to_path_buf(),
            message: other.to_string(),
        },
    }
}

/// The sizes one manifest entry claims for one array.
struct Claim<'a> {
    manifest: &'a Path,
    id: &'a str,
    factors: Vec<(&'static str, u64)>,
}

/// One of a dataset's `.f32` array files, with the bytes not yet read.
pub(crate) struct ArrayFile {
    path: PathBuf,
    reader: Box<dyn Read>,
    left: u64,
}

impl ArrayFile {
    fn open(dir: &Path, name: &str) -> Result<Self, DatasetError> {
        let path = dir.join(name);
        let f = crate::files::open_regular(&path).map_err(|e| file_err(&path, e))?;
        let left = crate::files::len_of(&f, &path).map_err(|e| file_err(&path, e))?;
        Ok(Self::new(path, Box::new(BufReader::new(f)), left))
    }

    /// A stream of `len` bytes named `path`.
    pub(crate) fn new(path: PathBuf, reader: Box<dyn Read>, len: u64) -> Self {
        Self {
            path,
            reader,
            left: len,
        }
    }

    /// Reads the values `claim` asks for, after checking that they are present.
    fn take(&mut self, claim: Claim<'_>) -> Result<Vec<f32>, DatasetError> {
        let name = self.path.file_name().unwrap_or_default().to_string_lossy();
        let what = crate::files::describe_claim(&claim.factors, 4);
        let field = claim.factors.first().map_or("steps", |f| f.0);
        let bad = |message: String| DatasetError::Claim {
            path: claim.manifest.to_path_buf(),
            id: claim.id.to_string(),
            field: field.to_string(),
            message,
        };
        let bytes = crate::files::claimed_bytes(&claim.factors, 4)
            .ok_or_else(|| bad(format!("{what} overflows")))?;
        if bytes > self.left {
            return Err(bad(format!(
                "{what} = {bytes} bytes of {name}, but only {} bytes are left in it",
                self.left
            )));
        }
        self.left -= bytes;
        read_f32s(&mut self.reader, bytes as usize / 4, &self.path)
    }

    fn check_consumed(&self, manifest: &Path) -> Result<(), DatasetError> {
        if self.left == 0 {
            return Ok(());
        }
        Err(DatasetError::Format {
            path: self.path.clone(),
            message: format!(
                "{} bytes after the last rollout {} names; the file and the manifest disagree",
                self.left,
                manifest.display()
            ),
        })
    }
}

fn write_f32s(w: &mut impl Write, a: &[f32]) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(a.len() * 4);
    for v in a {
        buf.extend_from_slice(&v.to_le_bytes());
    }
    w.write_all(&buf)
}

fn read_f32s(r: &mut impl Read, n: usize, path: &Path) -> Result<Vec<f32>, DatasetError> {
    let mut buf = vec![0u8; n * 4];
    r.read_exact(&mut buf).map_err(|source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(buf
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rollout(id: &str, d: usize, v: f32) -> RolloutData {
        RolloutData {
            id: id.into(),
            task: "t".into(),
            label: Label::Failure,
            split: Split::Eval,
            condition: "source".into(),
            hidden: Hidden::Steps {
                steps: 2,
                dim: d,
                data: vec![v; 2 * d],
            },
            ee_pos_m: Some(vec![0.5; 6]),
            actions: None,
        }
    }

    #[test]
    fn write_read_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut ds = Dataset::new();
        ds.push(rollout("a", 3, 1.0)).unwrap();
        let mut b = rollout("b", 3, 2.0);
        b.hidden = Hidden::Tokens {
            steps: 2,
            tokens: 2,
            dim: 3,
            data: (0..12).map(|x| x as f32).collect(),
        };
        b.ee_pos_m = None;
        b.actions = Some(vec![0.25; 14]);
        ds.push(b).unwrap();
        ds.write(dir.path()).unwrap();
        let back = Dataset::read(dir.path()).unwrap();
        assert_eq!(back.rollouts(), ds.rollouts());
    }

    #[test]
    fn push_rejects_bad_rollouts() {
        let mut ds = Dataset::new();
        ds.push(rollout("a", 3, 1.0)).unwrap();
        let e = ds.push(rollout("b", 4, 1.0)).unwrap_err().to_string();
        assert!(e.contains("rollout b") && e.contains("D = 4"), "{e}");
        let e = ds.push(rollout("a", 3, 1.0)).unwrap_err().to_string();
        assert!(e.contains("not unique"), "{e}");
        let e = ds.push(rollout("c", 3, f32::NAN)).unwrap_err().to_string();
        assert!(e.contains("`hidden`") && e.contains("not finite"), "{e}");
    }

    #[test]
    fn pooling_mean_first_last() {
        let h = Hidden::Tokens {
            steps: 1,
            tokens: 2,
            dim: 2,
            data: vec![1.0, 2.0, 3.0, 6.0],
        };
        assert_eq!(&*h.pooled(Pooling::Mean), &[2.0, 4.0]);
        assert_eq!(&*h.pooled(Pooling::First), &[1.0, 2.0]);
        assert_eq!(&*h.pooled(Pooling::Last), &[3.0, 6.0]);
    }
}
