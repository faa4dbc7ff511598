//! Import of rollouts recorded elsewhere: a directory of `.npz` files plus `index.jsonl`.
//!
//! Layout of `DIR`:
//! - one `.npz` per rollout with arrays `hidden` (T×D or T×K×D, float32 or float64), and optionally
//!   `ee_pos` (T×3) and `actions` (T×7);
//! - `index.jsonl`, one JSON object per line:
//!   `{"file": "x.npz", "id": "...", "task": "...", "label": "success"|"failure",
//!     "split": "src_train"|"src_cal"|"cs_train"|"cs_cal"|"eval", "condition": "..."}`.

use std::path::{Path, PathBuf};

use npyz::WriterBuilder;
use serde::{Deserialize, Serialize};

use super::{Dataset, DatasetError, Hidden, Label, RolloutData, Split};

/// Largest `index.jsonl` read.
pub const MAX_INDEX_BYTES: u64 = 64 << 20;
/// Most values one array of a rollout file may hold (512 MiB as float32), checked against the
/// shape in its header before anything is read.
pub const MAX_ARRAY_VALUES: u64 = 1 << 27;

/// One line of `index.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IndexEntry {
    /// The `.npz` file, relative to the directory.
    pub file: String,
    /// Unique rollout id.
    pub id: String,
    /// The task's name.
    pub task: String,
    /// `success` or `failure` (`stopped` entries are skipped).
    pub label: String,
    /// Dataset split, e.g. `src_train`.
    pub split: String,
    /// Condition label, e.g. `source`.
    pub condition: String,
}

/// Reads `DIR/index.jsonl` and every `.npz` it names into a validated [`Dataset`].
pub fn import_dir(dir: &Path) -> Result<Dataset, DatasetError> {
    import_dir_counted(dir).map(|(ds, _)| ds)
}

/// [`import_dir`], also returning how many entries labelled `stopped` (ended by the runtime
/// monitor: neither success nor failure) were left out.
pub fn import_dir_counted(dir: &Path) -> Result<(Dataset, usize), DatasetError> {
    use std::io::Read as _;
    let ipath = dir.join("index.jsonl");
    let io = |source| DatasetError::Io {
        path: ipath.clone(),
        source,
    };
    let mut text = String::new();
    crate::files::open_regular(&ipath)?
        .take(MAX_INDEX_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_INDEX_BYTES {
        return Err(DatasetError::Index {
            path: ipath.clone(),
            line: 1,
            message: format!("the index is larger than {MAX_INDEX_BYTES} bytes"),
        });
    }
    let mut ds = Dataset::new();
    let mut stopped = 0;
    for (n, line) in text.lines().enumerate() {
        let line_no = n + 1;
        if line.trim().is_empty() {
            continue;
        }
        let index_err = |message: String| DatasetError::Index {
            path: ipath.clone(),
            line: line_no,
            message,
        };
        let e: IndexEntry =
            serde_json::from_str(line).map_err(|e| index_err(format!("bad entry: {e}")))?;
        if e.label == "stopped" {
            stopped += 1;
            continue;
        }
        let label = Label::parse(&e.label).ok_or_else(|| {
            index_err(format!(
                "field `label`: unknown label {:?} (expected \"success\" or \"failure\")",
                e.label
            ))
        })?;
        let split = Split::parse(&e.split).ok_or_else(|| {
            index_err(format!(
                "field `split`: unknown split {:?} (expected src_train, src_cal, cs_train, cs_cal or eval)",
                e.split
            ))
        })?;
        let file = dir.join(&e.file);
        let (hidden, ee_pos_m, actions) = read_rollout_npz(&file)?;
        if let Some(d) = ds.hidden_dim()
            && hidden.dim() != d
        {
            return Err(DatasetError::Array {
                file,
                field: "hidden",
                message: format!(
                    "ragged hidden size: D = {}, earlier rollouts have D = {d}",
                    hidden.dim()
                ),
            });
        }
        ds.push(RolloutData {
            id: e.id,
            task: e.task,
            label,
            split,
            condition: e.condition,
            hidden,
            ee_pos_m,
            actions,
        })
        .map_err(|err| match err {
            DatasetError::Field { field, message, .. } if field != "id" => DatasetError::Array {
                file: file.clone(),
                field,
                message,
            },
            other => other,
        })?;
    }
    Ok((ds, stopped))
}

type RolloutArrays = (Hidden, Option<Vec<f32>>, Option<Vec<f32>>);

/// Reads the arrays of one rollout file.
pub fn read_rollout_npz(file: &Path) -> Result<RolloutArrays, DatasetError> {
    let f = crate::files::open_regular(file)?;
    let npz = npyz::npz::NpzArchive::new(std::io::BufReader::new(f)).map_err(|source| {
        DatasetError::Io {
            path: file.to_path_buf(),
            source,
        }
    })?;
    read_rollout_npz_from(npz, file)
}

/// Reads the arrays of one rollout from an open archive; `file` is used in error messages.
pub fn read_rollout_npz_from<R: std::io::Read + std::io::Seek>(
    mut npz: npyz::npz::NpzArchive<R>,
    file: &Path,
) -> Result<RolloutArrays, DatasetError> {
    let arr_err = |field: &'static str, message: String| DatasetError::Array {
        file: file.to_path_buf(),
        field,
        message,
    };
    let (shape, data) = read_array(&mut npz, file, "hidden")?
        .ok_or_else(|| arr_err("hidden", "missing array".into()))?;
    let hidden = match shape.as_slice() {
        [t, d] => Hidden::Steps {
            steps: *t,
            dim: *d,
            data,
        },
        [t, k, d] => Hidden::Tokens {
            steps: *t,
            tokens: *k,
            dim: *d,
            data,
        },
        other => {
            return Err(arr_err(
                "hidden",
                format!("shape {other:?} is not T×D or T×K×D"),
            ));
        }
    };
    if let Some(i) = hidden.data().iter().position(|v| !v.is_finite()) {
        return Err(arr_err("hidden", format!("value {i} is NaN or infinite")));
    }
    let t_n = hidden.steps();
    let mut side = |field: &'static str, width: usize| -> Result<Option<Vec<f32>>, DatasetError> {
        match read_array(&mut npz, file, field)? {
            None => Ok(None),
            Some((shape, data)) => {
                if shape != [t_n, width] {
                    return Err(arr_err(
                        field,
                        format!("shape {shape:?}, expected [{t_n}, {width}] (T from `hidden`)"),
                    ));
                }
                if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                    return Err(arr_err(field, format!("value {i} is NaN or infinite")));
                }
                Ok(Some(data))
            }
        }
    };
    let ee = side("ee_pos", 3)?;
    let actions = side("actions", 7)?;
    Ok((hidden, ee, actions))
}

/// An array's shape and its values as f32.
type ShapedArray = (Vec<usize>, Vec<f32>);

fn read_array<R: std::io::Read + std::io::Seek>(
    npz: &mut npyz::npz::NpzArchive<R>,
    file: &Path,
    field: &'static str,
) -> Result<Option<ShapedArray>, DatasetError> {
    let err = |message: String| DatasetError::Array {
        file: file.to_path_buf(),
        field,
        message,
    };
    let Some(npy) = npz.by_name(field).map_err(|e| err(e.to_string()))? else {
        return Ok(None);
    };
    if npy.order() != npyz::Order::C {
        return Err(err("Fortran-ordered arrays are not supported".into()));
    }
    let values = npy
        .shape()
        .iter()
        .try_fold(1u64, |acc, &s| acc.checked_mul(s));
    if values.is_none_or(|n| n > MAX_ARRAY_VALUES) {
        return Err(err(format!(
            "shape {:?} in the header holds more than {MAX_ARRAY_VALUES} values",
            npy.shape()
        )));
    }
    let shape: Vec<usize> = npy.shape().iter().map(|&s| s as usize).collect();
    let dtype = npy.dtype().descr();
    let data: Vec<f32> = match dtype.trim_matches('\'') {
        "<f4" => npy.into_vec::<f32>().map_err(|e| err(e.to_string()))?,
        "<f8" => npy
            .into_vec::<f64>()
            .map_err(|e| err(e.to_string()))?
            .into_iter()
            .map(|v| v as f32)
            .collect(),
        other => return Err(err(format!("dtype {other} is not float32 or float64"))),
    };
    Ok(Some((shape, data)))
}

/// Writes one rollout as `.npz` (float32 arrays `hidden`, optional `ee_pos`, `actions`).
pub fn write_rollout_npz(file: &Path, r: &RolloutData) -> Result<(), DatasetError> {
    let io = |source: std::io::Error| DatasetError::Io {
        path: file.to_path_buf(),
        source,
    };
    let mut npz = npyz::npz::NpzWriter::create(file).map_err(io)?;
    let h = &r.hidden;
    let hshape: Vec<u64> = match h.tokens() {
        None => vec![h.steps() as u64, h.dim() as u64],
        Some(k) => vec![h.steps() as u64, k as u64, h.dim() as u64],
    };
    let mut arrays: Vec<(&str, Vec<u64>, &[f32])> = vec![("hidden", hshape, h.data())];
    if let Some(e) = &r.ee_pos_m {
        arrays.push(("ee_pos", vec![h.steps() as u64, 3], e));
    }
    if let Some(a) = &r.actions {
        arrays.push(("actions", vec![h.steps() as u64, 7], a));
    }
    for (name, shape, data) in arrays {
        let mut w = npz
            .array::<f32>(name, Default::default())
            .map_err(io)?
            .default_dtype()
            .shape(&shape)
            .begin_nd()
            .map_err(io)?;
        w.extend(data.iter().copied()).map_err(io)?;
        w.finish().map_err(io)?;
    }
    Ok(())
}

/// Writes a whole dataset as an import directory (`<id>.npz` files plus `index.jsonl`).
pub fn export_dir(ds: &Dataset, dir: &Path) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir).map_err(|source| DatasetError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut index = String::new();
    for r in ds.rollouts() {
        let file = format!("{}.npz", sanitize(&r.id));
        write_rollout_npz(&dir.join(&file), r)?;
        let entry = IndexEntry {
            file,
            id: r.id.clone(),
            task: r.task.clone(),
            label: match r.label {
                Label::Success => "success".into(),
                Label::Failure => "failure".into(),
            },
            split: r.split.as_str().into(),
            condition: r.condition.clone(),
        };
        let ipath: PathBuf = dir.join("index.jsonl");
        index.push_str(
            &serde_json::to_string(&entry).map_err(|source| DatasetError::Json {
                path: ipath,
                source,
            })?,
        );
        index.push('\n');
    }
    let ipath = dir.join("index.jsonl");
    std::fs::write(&ipath, index).map_err(|source| DatasetError::Io {
        path: ipath,
        source,
    })
}

fn sanitize(id: &str) -> String {
    id.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(id: &str, split: Split, d: usize) -> RolloutData {
        RolloutData {
            id: id.into(),
            task: "task0".into(),
            label: Label::Success,
            split,
            condition: "source".into(),
            hidden: Hidden::Steps {
                steps: 3,
                dim: d,
                data: (0..3 * d).map(|x| x as f32 * 0.5).collect(),
            },
            ee_pos_m: Some(vec![0.1; 9]),
            actions: Some(vec![0.2; 21]),
        }
    }

    #[test]
    fn export_import_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut ds = Dataset::new();
        ds.push(sample("r/1", Split::SrcTrain, 4)).unwrap();
        ds.push(sample("r2", Split::Eval, 4)).unwrap();
        export_dir(&ds, dir.path()).unwrap();
        let back = import_dir(dir.path()).unwrap();
        assert_eq!(back.rollouts(), ds.rollouts());
        // An entry labelled `stopped` (the runtime monitor ended it) is neither a success nor
        // a failure: left out and counted, even though its file is fine.
        write_rollout_npz(&dir.path().join("s.npz"), &sample("s", Split::Eval, 4)).unwrap();
        let base = std::fs::read_to_string(dir.path().join("index.jsonl")).unwrap();
        let line = r#"{"file":"s.npz","id":"s","task":"t","label":"stopped","split":"eval","condition":"source"}"#;
        std::fs::write(dir.path().join("index.jsonl"), format!("{base}{line}\n")).unwrap();
        let (back, stopped) = import_dir_counted(dir.path()).unwrap();
        assert_eq!(back.rollouts(), ds.rollouts());
        assert_eq!(stopped, 1);
    }

    #[test]
    fn bad_inputs_name_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let mut ds = Dataset::new();
        ds.push(sample("a", Split::SrcTrain, 4)).unwrap();
        export_dir(&ds, dir.path()).unwrap();
        // Ragged D.
        write_rollout_npz(&dir.path().join("b.npz"), &sample("b", Split::Eval, 5)).unwrap();
        let base = std::fs::read_to_string(dir.path().join("index.jsonl")).unwrap();
        let line_b = r#"{"file":"b.npz","id":"b","task":"t","label":"failure","split":"eval","condition":"source"}"#;
        std::fs::write(dir.path().join("index.jsonl"), format!("{base}{line_b}\n")).unwrap();
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("b.npz") && e.contains("`hidden`") && e.contains("ragged"),
            "{e}"
        );
        // Unknown label / split.
        let bad = line_b.replace("\"failure\"", "\"meh\"");
        std::fs::write(dir.path().join("index.jsonl"), format!("{base}{bad}\n")).unwrap();
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("`label`") && e.contains("meh"),
            "{e}"
        );
        let bad = line_b.replace("\"eval\"", "\"test\"");
        std::fs::write(dir.path().join("index.jsonl"), format!("{base}{bad}\n")).unwrap();
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("`split`") && e.contains("test"), "{e}");
        // NaN.
        let mut nan = sample("b", Split::Eval, 4);
        if let Hidden::Steps { data, .. } = &mut nan.hidden {
            data[5] = f32::NAN;
        }
        write_rollout_npz(&dir.path().join("b.npz"), &nan).unwrap();
        std::fs::write(dir.path().join("index.jsonl"), format!("{base}{line_b}\n")).unwrap();
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(e.contains("b.npz") && e.contains("NaN"), "{e}");
        // Missing array.
        {
            let mut npz = npyz::npz::NpzWriter::create(dir.path().join("b.npz")).unwrap();
            let mut w = npz
                .array::<f32>("ee_pos", Default::default())
                .unwrap()
                .default_dtype()
                .shape(&[1, 3])
                .begin_nd()
                .unwrap();
            w.extend([0.0f32; 3]).unwrap();
            w.finish().unwrap();
        }
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("b.npz") && e.contains("`hidden`") && e.contains("missing"),
            "{e}"
        );
    }
}
