//! safecast's `.npz` reader and writer against numpy: archives `np.savez` and
//! `np.savez_compressed` write (float32 and float64, T×D and T×K×D) read back value for value
//! and import through the binary, and the files safecast writes open in `np.load` as written.

mod common;

use std::path::Path;

use common::{assert_ok, python_with, safecast};
use safecast::dataset::npz::{read_rollout_npz, write_rollout_npz};
use safecast::dataset::{Hidden, Label, RolloutData, Split};
use serde_json::Value;

fn run(py: &Path, args: &[&std::ffi::OsStr]) -> String {
    common::run_py_script(py, "npz_peer.py", args)
}

fn f32s(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

#[test]
fn archives_numpy_writes_read_back_value_for_value() {
    let Some(py) = python_with(&["numpy"]) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("npz");
    let text = run(&py, &["write".as_ref(), dir.as_os_str()]);
    let mut files = 0;
    for line in text.lines() {
        let want: Value = serde_json::from_str(line).unwrap();
        let name = want["file"].as_str().unwrap();
        let shape: Vec<usize> = want["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect();
        let (hidden, ee, actions) =
            read_rollout_npz(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        match (&hidden, shape.as_slice()) {
            (Hidden::Steps { steps, dim, .. }, [t, d]) => assert_eq!((*steps, *dim), (*t, *d)),
            (
                Hidden::Tokens {
                    steps, tokens, dim, ..
                },
                [t, k, d],
            ) => assert_eq!((*steps, *tokens, *dim), (*t, *k, *d)),
            (h, s) => panic!("{name}: read {h:?}, numpy wrote shape {s:?}"),
        }
        assert_eq!(hidden.data(), f32s(&want["hidden"]).as_slice(), "{name}");
        assert_eq!(ee, want.get("ee_pos").map(f32s), "{name} ee_pos");
        assert_eq!(actions, want.get("actions").map(f32s), "{name} actions");
        files += 1;
    }
    assert_eq!(files, 5, "npz_peer.py wrote {files} files");

    // The same directory through the binary.
    let ds = tmp.path().join("ds");
    let out = safecast()
        .args(["import", "npz"])
        .arg(&dir)
        .arg("--out")
        .arg(&ds)
        .output()
        .unwrap();
    let msg = assert_ok(&out);
    // npz_peer.py labels its files success, failure, success, ...: 3 successes, 2 failures.
    assert!(msg.contains("src_train 3/2"), "import npz: {msg}");
}

fn rollout(id: &str, hidden: Hidden, sides: bool) -> RolloutData {
    let t = hidden.steps();
    let wave = |n: usize, k: f32| (0..n).map(|i| (i as f32 * k).sin()).collect::<Vec<_>>();
    RolloutData {
        id: id.into(),
        task: "t".into(),
        label: Label::Failure,
        split: Split::Eval,
        condition: "source".into(),
        hidden,
        ee_pos_m: sides.then(|| wave(3 * t, 0.37)),
        actions: sides.then(|| wave(7 * t, -1.3)),
    }
}

#[test]
fn files_safecast_writes_open_in_np_load() {
    let Some(py) = python_with(&["numpy"]) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let values = |n: usize| (0..n).map(|i| i as f32 / 7.0 - 3.0).collect::<Vec<_>>();
    let rollouts = [
        rollout(
            "steps",
            Hidden::Steps {
                steps: 11,
                dim: 13,
                data: values(11 * 13),
            },
            true,
        ),
        rollout(
            "tokens",
            Hidden::Tokens {
                steps: 4,
                tokens: 3,
                dim: 5,
                data: values(60),
            },
            false,
        ),
    ];
    let mut files = Vec::new();
    for r in &rollouts {
        let f = tmp.path().join(format!("{}.npz", r.id));
        write_rollout_npz(&f, r).unwrap();
        files.push(f);
    }
    let args: Vec<&std::ffi::OsStr> = std::iter::once("read".as_ref())
        .chain(files.iter().map(|f| f.as_os_str()))
        .collect();
    let text = run(&py, &args);
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 2);
    for (r, got) in rollouts.iter().zip(&lines) {
        let h = &got["hidden"];
        assert_eq!(h["dtype"], "float32", "{}", r.id);
        assert_eq!(h["fortran"], false, "{}", r.id);
        let shape: Vec<usize> = match r.hidden.tokens() {
            None => vec![r.hidden.steps(), r.hidden.dim()],
            Some(k) => vec![r.hidden.steps(), k, r.hidden.dim()],
        };
        assert_eq!(h["shape"], serde_json::json!(shape), "{}", r.id);
        assert_eq!(f32s(&h["values"]), r.hidden.data(), "{}", r.id);
        for (field, want, width) in [("ee_pos", &r.ee_pos_m, 3), ("actions", &r.actions, 7)] {
            match want {
                None => assert!(got.get(field).is_none(), "{} has no {field}", r.id),
                Some(w) => {
                    assert_eq!(
                        got[field]["shape"],
                        serde_json::json!([r.hidden.steps(), width])
                    );
                    assert_eq!(&f32s(&got[field]["values"]), w, "{} {field}", r.id);
                }
            }
        }
    }

    // The directory `import synthetic --npz` writes, whole, through np.load.
    let dir = tmp.path().join("synth");
    let out = safecast()
        .args(["import", "synthetic", "--npz", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_ok(&out);
    let npz = common::files_with_ext(&dir, "npz");
    assert!(npz.len() > 10, "synthetic --npz wrote {} files", npz.len());
    let args: Vec<&std::ffi::OsStr> = std::iter::once("read".as_ref())
        .chain(npz.iter().map(|f| f.as_os_str()))
        .collect();
    let text = run(&py, &args);
    assert_eq!(text.lines().count(), npz.len());
    for (f, line) in npz.iter().zip(text.lines()) {
        let got: Value = serde_json::from_str(line).unwrap();
        let (hidden, _, _) = read_rollout_npz(f).unwrap();
        assert_eq!(got["hidden"]["dtype"], "float32");
        assert_eq!(
            f32s(&got["hidden"]["values"]),
            hidden.data(),
            "{}",
            f.display()
        );
    }
}
