//! Import of rollouts recorded elsewhere: a directory of `.npz` files plus `index.jsonl`.
//!
//! Layout of `DIR`:
//! - one `.npz` per rollout with arrays `hidden` (T×D or T×K×D, float32 or float64), and optionally
//!   `ee_pos` (T×3) and `actions` (T×7);
//! - `index.jsonl`, one JSON object per line:
//!   `{"file": "x.npz", "id": "...", "task": "...", "label": "success"|"failure",
//!     "split": "src_train"|"src_cal"|"cs_train"|"cs_cal"|"eval", "condition": "..."}`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Dataset, DatasetError, Hidden, Label, RolloutData, Split};

pub mod npy;
pub mod zip;

/// Largest `index.jsonl` read.
pub const MAX_INDEX_BYTES: u64 = 64 << 20;
/// Most values one array of a rollout file may hold (512 MiB as float32), checked against the
/// shape in its header before anything is read.
pub const MAX_ARRAY_VALUES: u64 = 1 << 27;
/// Largest `.npz` file read (it is read whole): twice the largest float64 array.
pub const MAX_NPZ_BYTES: u64 = 2 * 8 * MAX_ARRAY_VALUES;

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

/// Reads the arrays of one rollout file (at most [`MAX_NPZ_BYTES`]).
pub fn read_rollout_npz(file: &Path) -> Result<RolloutArrays, DatasetError> {
    let bytes = crate::files::read_capped(file, MAX_NPZ_BYTES)?;
    read_rollout_npz_bytes(&bytes, file)
}

/// Reads the arrays of one rollout from the bytes of an `.npz` file; `file` is used in error
/// messages.
pub fn read_rollout_npz_bytes(bytes: &[u8], file: &Path) -> Result<RolloutArrays, DatasetError> {
    let npz = zip::Archive::new(bytes).map_err(|message| DatasetError::Io {
        path: file.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidData, message),
    })?;
    let arr_err = |field: &'static str, message: String| DatasetError::Array {
        file: file.to_path_buf(),
        field,
        message,
    };
    let (shape, data) = read_array(&npz, file, "hidden")?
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
    let side = |field: &'static str, width: usize| -> Result<Option<Vec<f32>>, DatasetError> {
        match read_array(&npz, file, field)? {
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

/// The array `field` (member `<field>.npy`) of `npz`, `None` when there is no such member.
/// The shape in its header is checked against [`MAX_ARRAY_VALUES`] before the member is
/// decompressed, and bounds how much of it is.
fn read_array(
    npz: &zip::Archive<'_>,
    file: &Path,
    field: &'static str,
) -> Result<Option<ShapedArray>, DatasetError> {
    let err = |message: String| DatasetError::Array {
        file: file.to_path_buf(),
        field,
        message,
    };
    let name = format!("{field}.npy");
    let Some(entry) = npz.find(&name).map_err(err)? else {
        return Ok(None);
    };
    let head = npz
        .prefix(
            &entry,
            &name,
            npy::MAX_PREAMBLE_BYTES + npy::MAX_HEADER_BYTES,
        )
        .map_err(err)?;
    let header = npy::parse_header(&head).map_err(err)?;
    drop(head);
    if header.fortran_order {
        return Err(err("Fortran-ordered arrays are not supported".into()));
    }
    let too_many = || {
        err(format!(
            "shape {:?} in the header holds more than {MAX_ARRAY_VALUES} values",
            header.shape
        ))
    };
    if header.values().is_none_or(|n| n > MAX_ARRAY_VALUES) {
        return Err(too_many());
    }
    let total = npy::total_len(&header).ok_or_else(too_many)?;
    let bytes = npz.read(&entry, &name, total).map_err(err)?;
    let data = npy::decode_f32(&bytes, &header).map_err(err)?;
    let shape = header
        .shape
        .iter()
        .map(|&s| usize::try_from(s))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| too_many())?;
    Ok(Some((shape, data)))
}

/// Writes one rollout as `.npz` (float32 arrays `hidden`, optional `ee_pos`, `actions`; a
/// stored zip of NPY 1.0 members, as `np.savez` writes). The file is written as
/// `<file>.partial` and renamed when complete, so `file` is never half-written.
pub fn write_rollout_npz(file: &Path, r: &RolloutData) -> Result<(), DatasetError> {
    let partial = crate::record::partial_path(file);
    let written = write_members(&partial, file, r).and_then(|()| {
        std::fs::rename(&partial, file).map_err(|source| DatasetError::Io {
            path: file.to_path_buf(),
            source,
        })
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&partial);
    }
    written
}

/// Writes the arrays of `r` to `path`; `file` (the final name) is named in array errors.
fn write_members(path: &Path, file: &Path, r: &RolloutData) -> Result<(), DatasetError> {
    let io = |source: std::io::Error| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    };
    let h = &r.hidden;
    let hshape = match h.tokens() {
        None => vec![h.steps(), h.dim()],
        Some(k) => vec![h.steps(), k, h.dim()],
    };
    let mut arrays: Vec<(&'static str, Vec<usize>, &[f32])> = vec![("hidden", hshape, h.data())];
    if let Some(e) = &r.ee_pos_m {
        arrays.push(("ee_pos", vec![h.steps(), 3], e));
    }
    if let Some(a) = &r.actions {
        arrays.push(("actions", vec![h.steps(), 7], a));
    }
    let out = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut npz = zip::StoredWriter::new(out);
    let zip_err = |field: &'static str, e: zip::WriteError| match e {
        zip::WriteError::Io(source) => io(source),
        zip::WriteError::TooLarge(message) => DatasetError::Array {
            file: file.to_path_buf(),
            field,
            message,
        },
    };
    for (field, shape, data) in arrays {
        let bytes = npy::encode_f32(&shape, data).map_err(|message| DatasetError::Array {
            file: file.to_path_buf(),
            field,
            message,
        })?;
        npz.add(&format!("{field}.npy"), &bytes)
            .map_err(|e| zip_err(field, e))?;
    }
    let out = npz.finish().map_err(|e| zip_err("hidden", e))?;
    out.into_inner().map_err(|e| io(e.into_error()))?;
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
            let f = std::fs::File::create(dir.path().join("b.npz")).unwrap();
            let mut npz = zip::StoredWriter::new(f);
            let ee = npy::encode_f32(&[1, 3], &[0.0; 3]).unwrap();
            npz.add("ee_pos.npy", &ee).unwrap();
            npz.finish().unwrap();
        }
        let e = import_dir(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("b.npz") && e.contains("`hidden`") && e.contains("missing"),
            "{e}"
        );
    }

    /// A zip of `members` (name, NPY bytes), deflated or stored, built with the writer's
    /// format but compressing by hand.
    fn npz_of(members: &[(&str, Vec<u8>)], deflate: bool) -> Vec<u8> {
        if !deflate {
            let mut w = zip::StoredWriter::new(Vec::new());
            for (name, data) in members {
                w.add(name, data).unwrap();
            }
            return w.finish().unwrap();
        }
        // Rewrite a stored archive member by member: method 8 and the compressed bytes.
        let (mut out, mut cd) = (Vec::new(), Vec::new());
        for (name, data) in members {
            let packed = miniz_oxide::deflate::compress_to_vec(data, 6);
            let mut local = Vec::new();
            local.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
            for v in [20u16, 0, 8, 0, 0x21] {
                local.extend_from_slice(&v.to_le_bytes());
            }
            for v in [
                crc32fast::hash(data),
                packed.len() as u32,
                data.len() as u32,
            ] {
                local.extend_from_slice(&v.to_le_bytes());
            }
            local.extend_from_slice(&(name.len() as u16).to_le_bytes());
            local.extend_from_slice(&0u16.to_le_bytes());
            cd.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
            cd.extend_from_slice(&20u16.to_le_bytes());
            cd.extend_from_slice(&local[4..28]);
            cd.extend_from_slice(&[0; 12]);
            cd.extend_from_slice(&(out.len() as u32).to_le_bytes());
            cd.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&local);
            out.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&packed);
        }
        let at = out.len() as u32;
        out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
        let n = members.len() as u16;
        for v in [0u16, 0, n, n] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&(cd.len() as u32).to_le_bytes());
        out.extend_from_slice(&at.to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        [&out[..at as usize], &cd, &out[at as usize..]].concat()
    }

    fn npy_f8(shape: &str, values: &[f64]) -> Vec<u8> {
        npy_as("<f8", "False", shape, values)
    }

    /// An NPY file whose header says `descr`, `fortran` and `shape`, holding `values`.
    fn npy_as(descr: &str, fortran: &str, shape: &str, values: &[f64]) -> Vec<u8> {
        let dict =
            format!("{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': {shape}, }}\n");
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        out.extend_from_slice(dict.as_bytes());
        for v in values {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    #[test]
    fn write_then_read_round_trips_steps_and_tokens() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = sample("r", Split::Eval, 4);
        let file = dir.path().join("r.npz");
        write_rollout_npz(&file, &r).unwrap();
        assert!(!crate::record::partial_path(&file).exists());
        let (h, ee, act) = read_rollout_npz(&file).unwrap();
        assert_eq!(
            (h, ee, act),
            (r.hidden.clone(), r.ee_pos_m.clone(), r.actions.clone())
        );
        r.hidden = Hidden::Tokens {
            steps: 3,
            tokens: 2,
            dim: 5,
            data: (0..30).map(|x| (x as f32).sin()).collect(),
        };
        r.ee_pos_m = None;
        write_rollout_npz(&file, &r).unwrap();
        let (h, ee, act) = read_rollout_npz(&file).unwrap();
        assert_eq!((h, ee, act), (r.hidden.clone(), None, r.actions.clone()));
        // A failed write leaves neither the final file nor the partial one.
        let missing = dir.path().join("no/such/dir/x.npz");
        assert!(write_rollout_npz(&missing, &r).is_err());
        assert!(!crate::record::partial_path(&missing).exists());
    }

    #[test]
    fn stored_and_deflated_float64_archives_read() {
        let hidden: Vec<f64> = (0..24).map(|x| x as f64 / 3.0).collect();
        let members = [
            ("hidden.npy", npy_f8("(2, 3, 4)", &hidden)),
            ("ee_pos.npy", npy_f8("(2, 3)", &[0.5; 6])),
            ("other.npy", b"not an array at all".to_vec()),
        ];
        for deflate in [false, true] {
            let bytes = npz_of(&members, deflate);
            let (h, ee, act) = read_rollout_npz_bytes(&bytes, Path::new("x.npz")).unwrap();
            let want: Vec<f32> = hidden.iter().map(|&v| v as f32).collect();
            assert_eq!(
                h,
                Hidden::Tokens {
                    steps: 2,
                    tokens: 3,
                    dim: 4,
                    data: want
                }
            );
            assert_eq!((ee, act), (Some(vec![0.5; 6]), None));
        }
    }

    #[test]
    fn malformed_archives_name_the_file_and_array() {
        let file = Path::new("bad.npz");
        let err = |bytes: &[u8]| read_rollout_npz_bytes(bytes, file).unwrap_err().to_string();
        let e = err(b"PK\x03\x04 garbage");
        assert!(e.contains("bad.npz") && e.contains("not a zip"), "{e}");
        let good = npz_of(&[("hidden.npy", npy_f8("(2, 2)", &[1.0; 4]))], true);
        for cut in 0..good.len() {
            let _ = err(&good[..cut]);
        }
        // The stored archive with a flipped data byte: the CRC names the member.
        let mut bad = npz_of(&[("hidden.npy", npy_f8("(2, 2)", &[1.0; 4]))], false);
        let last = bad.len() - 22 - 46 - 10 - 1;
        bad[last] ^= 0x40;
        let e = err(&bad);
        assert!(
            e.contains("bad.npz") && e.contains("`hidden`") && e.contains("CRC-32"),
            "{e}"
        );
        // Fortran order, a dtype we do not read, data shorter than the shape.
        let fortran = npy_as("<f8", "True", "(2, 2)", &[1.0; 4]);
        let e = err(&npz_of(&[("hidden.npy", fortran)], false));
        assert!(e.contains("Fortran-ordered"), "{e}");
        let int = npy_as("<i8", "False", "(2, 2)", &[0.0; 4]);
        let e = err(&npz_of(&[("hidden.npy", int)], true));
        assert!(
            e.contains("`hidden`") && e.contains("\"<i8\" is not float32"),
            "{e}"
        );
        let e = err(&npz_of(
            &[("hidden.npy", npy_f8("(2, 3)", &[1.0; 4]))],
            false,
        ));
        assert!(e.contains("`hidden`") && e.contains("needs 48"), "{e}");
        let e = err(&npz_of(
            &[
                ("hidden.npy", npy_f8("(2, 2)", &[1.0; 4])),
                ("actions.npy", npy_f8("(2, 7)", &[])),
            ],
            true,
        ));
        assert!(e.contains("`actions`") && e.contains("needs 112"), "{e}");
    }

    #[test]
    fn a_deflated_bomb_is_refused_from_its_header() {
        let file = Path::new("bomb.npz");
        // A header claiming 2^40 × 4096 values over a few bytes: refused before inflating.
        let e = read_rollout_npz_bytes(
            &npz_of(
                &[("hidden.npy", npy_f8("(1099511627776, 4096)", &[0.0]))],
                true,
            ),
            file,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("bomb.npz") && e.contains("holds more than 134217728 values"),
            "{e}"
        );
        // A member of 64 MiB of zeros behind a header claiming 2 × 2 values: inflating stops
        // at the header's size (and the directory's size must agree with it).
        let mut npy = npy_f8("(2, 2)", &[0.0; 4]);
        npy.resize(64 << 20, 0);
        let bytes = npz_of(&[("hidden.npy", npy)], true);
        assert!(bytes.len() < 1 << 20);
        let e = read_rollout_npz_bytes(&bytes, file)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`hidden`") && e.contains("at most 102 accepted"),
            "{e}"
        );
    }
}
