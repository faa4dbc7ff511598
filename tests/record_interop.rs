//! Rollout files: written by `safecast::record`, opened by Python's `mcap` reader
//! (`tests/mcap_check.py`), and read back by `safecast dtw` (the real binary).

use std::path::{Path, PathBuf};
use std::process::Command;

use safecast::dtw::{fastdtw, relative_trajectory};
use safecast::policy::{Hidden, Image};
use safecast::record::{
    Compression, ImageMode, Label, RecordOptions, RolloutMeta, RolloutTimings, RolloutWriter,
    StepRecord, partial_path, read_rollout,
};

mod common;

use common::python;

fn meta(label: Label, steps: u32) -> RolloutMeta {
    RolloutMeta {
        id: "t0-i1-s2".into(),
        task: "t0".into(),
        init: 1,
        seed: 2,
        prompt: "pick up the black bowl".into(),
        perturbation_ids: vec![],
        perturbation_hash: None,
        robot: None,
        condition: String::new(),
        split: "train".into(),
        policy_address: "ws://127.0.0.1:8000".into(),
        policy_metadata: serde_json::json!({"policy": "scripted-noise"}),
        label,
        termination: if label == Label::Aborted {
            "policy server closed".into()
        } else {
            "max_steps".into()
        },
        steps,
        timings: RolloutTimings::default(),
        monitor: None,
    }
}

/// Writes a rollout of `steps` steps moving along `dir`, one hidden state every 5 steps.
fn write(path: &Path, steps: u32, dir: [f64; 3], opts: RecordOptions) -> PathBuf {
    let mut w = RolloutWriter::create(path, opts).unwrap();
    for s in 0..steps {
        let t = f64::from(s) * 0.01;
        w.write_step(&StepRecord {
            step: s,
            ee_pos_m: [-0.2 + dir[0] * t, dir[1] * t, 1.1 + dir[2] * t],
            proprio: [0.0; 8],
            action: [0.2, 0.0, -0.1, 0.0, 0.0, 0.0, -1.0],
        })
        .unwrap();
        if s % 5 == 0 {
            let h = Hidden {
                shape: vec![2, 3],
                data: vec![s as f32; 6],
            };
            w.write_hidden(s, s / 5, &h).unwrap();
            w.write_image("agentview", s, &Image::black(8, 8)).unwrap();
            w.write_image("wrist", s, &Image::black(8, 8)).unwrap();
        }
    }
    w.finish(&meta(Label::Success, steps)).unwrap()
}

fn check_with_python(path: &Path, opts: RecordOptions) {
    // `python()` fails the test under CI=true and prints a SKIP line locally.
    let Some(py) = python() else { return };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_check.py");
    let out = Command::new(py).arg(script).arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ours = read_rollout(path).unwrap();
    // Same channels and message counts as we wrote.
    let chans = seen["channels"].as_object().unwrap();
    let mut py_counts: Vec<(String, u64)> = chans
        .iter()
        .map(|(k, v)| (k.clone(), v["count"].as_u64().unwrap()))
        .collect();
    py_counts.sort();
    let rust_counts: Vec<(String, u64)> = ours.message_counts.clone().into_iter().collect();
    assert_eq!(py_counts, rust_counts);
    assert_eq!(chans["/rollout/step"]["count"], 22);
    assert_eq!(chans["/rollout/hidden"]["count"], 5);
    assert_eq!(chans["/rollout/meta"]["count"], 1);
    assert_eq!(chans["/rollout/step"]["schema_name"], "safecast.Step");
    assert_eq!(chans["/rollout/step"]["schema_encoding"], "jsonschema");
    assert_eq!(
        chans["/rollout/hidden"]["message_encoding"],
        "safecast.hidden.v1"
    );
    // Hidden stamps decoded by Python from the documented layout.
    let steps: Vec<u64> = seen["hidden"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, vec![0, 5, 10, 15, 20]);
    assert_eq!(seen["hidden"][2]["shape"], serde_json::json!([2, 3]));
    assert_eq!(seen["hidden"][2]["first"], 10.0);
    // Metadata record.
    let m = &seen["metadata"]["safecast.rollout"];
    assert_eq!(m["label"], "success");
    assert_eq!(m["steps"], "22");
    let j: RolloutMeta = serde_json::from_str(m["json"].as_str().unwrap()).unwrap();
    assert_eq!(j, ours.meta);
    // Chunk compression as written.
    let want = match opts.compression {
        Compression::Zstd => "zstd",
        Compression::Lz4 => "lz4",
        Compression::None => "",
    };
    assert_eq!(seen["compression"], serde_json::json!([want]));
    // Images.
    match opts.images {
        ImageMode::Jpeg => {
            let imgs = &seen["images"]["/camera/agentview"];
            assert_eq!(imgs.as_array().unwrap().len(), 5);
            assert_eq!(imgs[0]["format"], "jpeg");
            assert_eq!(imgs[0]["jpeg"], true);
            assert_eq!(&ours.frames[0].data[..2], b"\xff\xd8");
        }
        ImageMode::Png => {
            let imgs = &seen["images"]["/camera/agentview"];
            assert_eq!(imgs.as_array().unwrap().len(), 5);
            assert_eq!(imgs[0]["format"], "png");
            assert_eq!(imgs[0]["png"], true);
            assert_eq!(
                chans["/camera/wrist"]["schema_name"],
                "foxglove.CompressedImage"
            );
        }
        ImageMode::Raw => {
            let imgs = &seen["images"]["/camera/wrist"];
            assert_eq!(imgs[0]["format"], "rgb8");
            assert_eq!(imgs[0]["bytes"], 8 * 8 * 3);
            assert_eq!(chans["/camera/wrist"]["schema_name"], "foxglove.RawImage");
        }
        ImageMode::None => assert!(!chans.contains_key("/camera/agentview")),
    }
}

#[test]
fn python_mcap_reader_sees_our_channels_png() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecordOptions {
        images: ImageMode::Png,
        ..Default::default()
    };
    let p = write(&dir.path().join("a.mcap"), 22, [1.0, 0.0, 0.0], opts);
    check_with_python(&p, opts);
}

#[test]
fn python_mcap_reader_sees_our_channels_raw_f16() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecordOptions {
        images: ImageMode::Raw,
        hidden_f16: true,
        compression: Compression::None,
        ..Default::default()
    };
    let p = write(&dir.path().join("a.mcap"), 22, [1.0, 0.0, 0.0], opts);
    check_with_python(&p, opts);
}

#[test]
fn python_mcap_reader_sees_our_channels_jpeg_lz4() {
    let dir = tempfile::tempdir().unwrap();
    let opts = RecordOptions {
        images: ImageMode::Jpeg,
        compression: Compression::Lz4,
        ..Default::default()
    };
    let p = write(&dir.path().join("a.mcap"), 22, [1.0, 0.0, 0.0], opts);
    check_with_python(&p, opts);
}

/// A file Python's `mcap` writer made with its defaults (zstd chunks) is read by ours.
#[test]
fn python_written_zstd_file_is_readable() {
    // `python()` fails the test under CI=true and prints a SKIP line locally.
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let ours = write(
        &dir.path().join("a.mcap"),
        12,
        [1.0, 0.0, 0.0],
        RecordOptions::default(),
    );
    let copy = dir.path().join("b.mcap");
    let script = r#"
import sys
from mcap.reader import make_reader
from mcap.writer import Writer
src, dst = sys.argv[1], sys.argv[2]
with open(src, "rb") as f, open(dst, "wb") as g:
    r = make_reader(f)
    s = r.get_summary()
    w = Writer(g)
    w.start(profile="", library="python-copy")
    sid = {k: w.register_schema(v.name, v.encoding, v.data) for k, v in s.schemas.items()}
    cid = {k: w.register_channel(c.topic, c.message_encoding, sid.get(c.schema_id, 0), c.metadata) for k, c in s.channels.items()}
    for schema, channel, m in r.iter_messages():
        w.add_message(cid[channel.id], m.log_time, m.data, m.publish_time, m.sequence)
    for md in r.iter_metadata():
        w.add_metadata(md.name, md.metadata)
    w.finish()
with open(dst, "rb") as g:
    print(sorted({c.compression for c in make_reader(g).get_summary().chunk_indexes}))
"#;
    let out = Command::new(py)
        .args(["-c", script])
        .arg(&ours)
        .arg(&copy)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("zstd"));
    let a = read_rollout(&ours).unwrap();
    let b = read_rollout(&copy).unwrap();
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.steps, b.steps);
    assert_eq!(a.hidden, b.hidden);
}

#[test]
fn aborted_rollout_is_finished_and_labelled() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ab.mcap");
    let mut w = RolloutWriter::create(&path, RecordOptions::default()).unwrap();
    w.write_step(&StepRecord {
        step: 0,
        ee_pos_m: [0.0; 3],
        proprio: [0.0; 8],
        action: [0.0; 7],
    })
    .unwrap();
    assert!(partial_path(&path).exists() && !path.exists());
    w.finish(&meta(Label::Aborted, 1)).unwrap();
    let r = read_rollout(&path).unwrap();
    assert_eq!(r.meta.label, Label::Aborted);
    assert_eq!(r.meta.termination, "policy server closed");
}

fn dtw_cli(a: &Path, b: &Path, extra: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_safecast"))
        .arg("dtw")
        .arg(a)
        .arg(b)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

#[test]
fn dtw_cli_on_rollouts_and_csv() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(
        &dir.path().join("a.mcap"),
        40,
        [1.0, 0.0, 0.0],
        RecordOptions::default(),
    );
    let b = write(
        &dir.path().join("b.mcap"),
        30,
        [0.0, 1.0, 0.5],
        RecordOptions::default(),
    );
    let (code, out) = dtw_cli(&a, &b, &["--json"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let ta = relative_trajectory(
        &read_rollout(&a)
            .unwrap()
            .steps
            .iter()
            .map(|s| s.ee_pos_m)
            .collect::<Vec<_>>(),
    );
    let tb = relative_trajectory(
        &read_rollout(&b)
            .unwrap()
            .steps
            .iter()
            .map(|s| s.ee_pos_m)
            .collect::<Vec<_>>(),
    );
    let r = fastdtw(&ta, &tb, 1).unwrap();
    assert!(r.distance > 0.0);
    assert_eq!(j["distance"].as_f64().unwrap(), r.distance);
    assert_eq!(j["path_length"].as_u64().unwrap(), r.path_length as u64);
    assert!((j["normalized"].as_f64().unwrap() - r.normalized()).abs() < 1e-15);
    // The same rollout against itself: 0.
    let (_, out) = dtw_cli(&a, &a, &["--json"]);
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(j["distance"], 0.0);

    // CSV hand case: 0 1 2 vs 0 2 along x: distance 1 over 3 cells.
    let ca = dir.path().join("a.csv");
    let cb = dir.path().join("b.csv");
    std::fs::write(&ca, "0,0,0\n1,0,0\n2,0,0\n").unwrap();
    std::fs::write(&cb, "0,0,0\n2,0,0\n").unwrap();
    let (code, out) = dtw_cli(&ca, &cb, &[]);
    assert_eq!(code, 0);
    assert!(out.contains("distance 1\n"), "{out}");
    assert!(out.contains("path_length 3\n"), "{out}");
    // Bad input is an error (exit 2), and so is a `.partial` rollout.
    std::fs::write(&cb, "0,0\n").unwrap();
    assert_eq!(dtw_cli(&ca, &cb, &[]).0, 2);
    let partial = dir.path().join("c.mcap.partial");
    std::fs::copy(&a, &partial).unwrap();
    assert_eq!(dtw_cli(&partial, &a, &[]).0, 2);
}
