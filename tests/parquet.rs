//! safecast's parquet reader and writer against pyarrow, the writer behind LeRobot and Hugging
//! Face datasets: files pyarrow writes under every common setting read back value for value,
//! and the episodes `safecast demos` writes read back in pyarrow as written.

mod common;

use std::path::Path;

use common::python_with;
use safecast::parquet::read::File;
use serde_json::Value;

fn run(py: &Path, args: &[&std::ffi::OsStr]) -> String {
    common::run_py_script(py, "parquet_peer.py", args)
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn floats(v: &Value) -> Vec<Vec<f32>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect()
        })
        .collect()
}

#[test]
fn files_pyarrow_writes_read_back_value_for_value() {
    let Some(py) = python_with(&["pyarrow"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let text = run(&py, &["write".as_ref(), dir.path().as_os_str()]);
    let mut files = 0;
    for line in text.lines() {
        let want: Value = serde_json::from_str(line).unwrap();
        let name = want["file"].as_str().unwrap();
        let settings = &want["settings"];
        let bytes = std::fs::read(dir.path().join(name)).unwrap();
        let f = File::parse(&bytes).unwrap_or_else(|e| panic!("{name} {settings}: {e}"));
        let values = &want["values"];
        let rows = values["index"].as_array().unwrap().len();
        assert_eq!(f.num_rows(), rows as u64, "{name}");
        let col = |i: Option<usize>| {
            f.column(i.unwrap())
                .unwrap_or_else(|e| panic!("{name} {settings}: {e}"))
        };
        for cam in ["image", "wrist_image"] {
            let c = col(f.leaf(&[cam, "bytes"]));
            let got: Vec<String> = c
                .byte_rows()
                .unwrap()
                .into_iter()
                .map(|b| hex(b.unwrap()))
                .collect();
            let want: Vec<String> = serde_json::from_value(values[cam].clone()).unwrap();
            assert_eq!(got, want, "{name} {settings} {cam}");
            let path = col(f.leaf(&[cam, "path"]));
            assert!(path.byte_rows().unwrap().iter().all(Option::is_none));
        }
        for vec in ["state", "actions"] {
            let c = col(f.single_leaf(vec));
            let got: Vec<Vec<f32>> = c
                .float_lists()
                .unwrap()
                .into_iter()
                .map(<[f32]>::to_vec)
                .collect();
            assert_eq!(got, floats(&values[vec]), "{name} {settings} {vec}");
        }
        for int in ["frame_index", "episode_index", "index", "task_index"] {
            let got: Vec<i64> = col(f.leaf(&[int]))
                .int_rows()
                .unwrap()
                .into_iter()
                .map(Option::unwrap)
                .collect();
            let want: Vec<i64> = serde_json::from_value(values[int].clone()).unwrap();
            assert_eq!(got, want, "{name} {settings} {int}");
        }
        let ts = col(f.leaf(&["timestamp"]));
        let idx = ts.scalar_rows().unwrap();
        let safecast::parquet::Values::Float(v) = &ts.values else {
            panic!("{name}: timestamp is not FLOAT");
        };
        for (r, i) in idx.iter().enumerate() {
            let w = values["timestamp"][r].as_f64().unwrap() as f32;
            assert_eq!(v[i.unwrap()], w, "{name} timestamp row {r}");
        }
        files += 1;
    }
    // 3 codecs × dictionary on/off × 2 page versions, and 2 of small pages and row groups.
    assert_eq!(files, 14, "{text}");
}

#[test]
fn pyarrow_reads_the_episodes_safecast_writes() {
    use safecast::demos::parquet::{EncodedRow, EpisodePlace, encode_png, write_episode};
    let Some(py) = python_with(&["pyarrow"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode_000002.parquet");
    let pngs: Vec<Vec<u8>> = (0..3)
        .map(|k| encode_png(&safecast::policy::Image::black(4 + k, 4)).unwrap())
        .collect();
    // 130 frames: three row groups of up to 64.
    let rows: Vec<EncodedRow> = (0..130)
        .map(|r| EncodedRow {
            png: [pngs[r % 3].clone(), pngs[(r + 1) % 3].clone()],
            vectors: vec![
                (0..8).map(|k| r as f32 + k as f32 / 4.0).collect(),
                (0..7).map(|k| -(r as f32) * k as f32).collect(),
            ],
        })
        .collect();
    let place = EpisodePlace {
        episode_index: 2,
        first_index: 500,
        task_index: 1,
    };
    write_episode(&path, &rows, place).unwrap();
    let got: Value = serde_json::from_str(&run(&py, &["read".as_ref(), path.as_os_str()])).unwrap();
    assert_eq!(got["rows"], 130);
    // The `ARROW:schema` metadata gives back the types `datasets` writes: parquet alone would
    // read the vectors as `list<element: float>`.
    let types = &got["types"];
    assert_eq!(types["state"], "fixed_size_list<element: float>[8]");
    assert_eq!(types["actions"], "fixed_size_list<element: float>[7]");
    assert_eq!(types["image"], "struct<bytes: binary, path: string>");
    assert_eq!(types["timestamp"], "float");
    assert_eq!(types["index"], "int64");
    let v = &got["values"];
    assert_eq!(
        floats(&v["state"]),
        rows.iter()
            .map(|r| r.vectors[0].clone())
            .collect::<Vec<_>>()
    );
    assert_eq!(
        floats(&v["actions"]),
        rows.iter()
            .map(|r| r.vectors[1].clone())
            .collect::<Vec<_>>()
    );
    let index: Vec<i64> = serde_json::from_value(v["index"].clone()).unwrap();
    assert_eq!(index, (500..630).collect::<Vec<i64>>());
    let cams: Vec<String> = serde_json::from_value(v["wrist_image"].clone()).unwrap();
    for (r, h) in cams.iter().enumerate() {
        assert_eq!(*h, hex(&rows[r].png[1]), "row {r}");
    }
    let task: Vec<i64> = serde_json::from_value(v["task_index"].clone()).unwrap();
    assert!(task.iter().all(|&t| t == 1));
}
