//! End-to-end: `safecast demos` through the real binary, read back by Python's `datasets` and
//! `pyarrow`, replayed over the real websocket protocol, resumed after a kill.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{assert_ok, files_with_ext, python_with, safecast, start};

fn demos(args: &[&str], out: &Path) -> std::process::Output {
    safecast()
        .arg("demos")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn jsonl(path: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn script(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join(name)
}

/// Runs tests/demos_reader_check.py on a dataset; returns its JSON summary.
fn read_with_python(py: &Path, dataset: &Path) -> serde_json::Value {
    let cache = tempfile::tempdir().unwrap();
    let out = Command::new(py)
        .arg(script("demos_reader_check.py"))
        .arg(dataset)
        .env("HF_DATASETS_CACHE", cache.path())
        .env("HF_HOME", cache.path())
        .env("HF_DATASETS_OFFLINE", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "reader check failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

#[test]
fn python_datasets_reads_the_dataset_and_its_stats_match() {
    let Some(py) = python_with(&["datasets", "pyarrow", "PIL"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let plain = dir.path().join("plain");
    let text = assert_ok(&demos(
        &["--task", "0..1", "--inits", "0..1", "--image-size", "64"],
        &plain,
    ));
    let episodes = jsonl(&plain.join("meta/episodes.jsonl"));
    // The expert may fail a scene; failures are listed and not written.
    let not_kept = text.matches("not kept: ").count();
    assert_eq!(episodes.len() + not_kept, 4, "{text}");
    assert!(episodes.len() >= 3, "{text}");
    let summary = read_with_python(&py, &plain);
    assert_eq!(summary["episodes"].as_u64(), Some(episodes.len() as u64));
    assert_eq!(summary["tasks"], 2);
    assert_eq!(summary["image_shape"], serde_json::json!([64, 64, 3]));
    for e in &episodes {
        assert_eq!(e["seed_space"], "demo");
        assert!(e["seed"].as_u64().is_some());
    }
    // A perturbed prompt is the task text, and the perturbation is recorded.
    let passive = dir.path().join("passive");
    assert_ok(&demos(
        &[
            "--task",
            "0",
            "--inits",
            "0",
            "--image-size",
            "64",
            "--perturb",
            "passive",
            "--skip-noops",
        ],
        &passive,
    ));
    read_with_python(&py, &passive);
    let tasks = jsonl(&passive.join("meta/tasks.jsonl"));
    assert_eq!(
        tasks[0]["task"],
        "The black bowl between the plate and the ramekin is picked up and placed on the plate."
    );
    let e = &jsonl(&passive.join("meta/episodes.jsonl"))[0];
    assert_eq!(e["perturbation"], "passive");
    assert_eq!(e["tasks"][0], tasks[0]["task"]);
}

#[test]
fn frames_and_state_equal_what_the_websocket_client_sends() {
    let Some(py) = python_with(&["pyarrow", "PIL", "openpi_client", "websockets"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("d");
    // The same scene as `rollout --init 0` (evaluation seed space) so that both runs start
    // from one state.
    assert_ok(&demos(
        &[
            "--task",
            "0",
            "--inits",
            "0",
            "--seed-space",
            "eval",
            "--image-size",
            "64",
        ],
        &data,
    ));
    let rows = jsonl(&data.join("meta/episodes.jsonl"))[0]["length"]
        .as_u64()
        .unwrap();
    let report = dir.path().join("report.json");
    let mut cmd = Command::new(&py);
    cmd.arg(script("demos_replay_server.py"))
        .arg("--parquet")
        .arg(data.join("data/chunk-000/episode_000000.parquet"))
        .arg("--report")
        .arg(&report);
    let server = start(cmd);
    // Frames at the rendered size (no resize), one inference per step.
    let cfg = dir.path().join("policy.toml");
    std::fs::write(&cfg, "[policy]\nimage_size = 0\nreplan_every = 1\n").unwrap();
    let out = safecast()
        .args(["rollout", "--task", "0", "--init", "0", "--json"])
        .args(["--image-size", "64", "--policy", &server.url])
        .arg("--policy-config")
        .arg(&cfg)
        .output()
        .unwrap();
    let text = assert_ok(&out);
    let ep: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(ep["label"], "success", "{text}");
    assert_eq!(ep["steps"].as_u64(), Some(rows));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["requests"].as_u64(), Some(rows), "{r}");
    for k in ["image_equal", "wrist_equal", "state_equal"] {
        assert_eq!(r[k].as_u64(), Some(rows), "{k}: {r}");
    }
}

/// Every parquet and LeRobot meta file of a dataset, and the ledger without its wall times.
fn read_all(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<(PathBuf, Vec<u8>)> = files_with_ext(dir, "parquet")
        .into_iter()
        .chain(files_with_ext(dir, "jsonl"))
        .chain(files_with_ext(dir, "json"))
        .map(|p| {
            let mut bytes = std::fs::read(&p).unwrap();
            if p.ends_with("meta/safecast_jobs.jsonl") {
                let lines: Vec<String> = jsonl(&p)
                    .into_iter()
                    .map(|mut v| {
                        v["wall_secs"] = serde_json::Value::Null;
                        v.to_string()
                    })
                    .collect();
                bytes = lines.join("\n").into_bytes();
            }
            (p.strip_prefix(dir).unwrap().to_path_buf(), bytes)
        })
        .collect();
    out.sort();
    out
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let args = ["--task", "0", "--inits", "0..3", "--image-size", "32"];
    let fresh = dir.path().join("fresh");
    assert_ok(&demos(&[&args[..], &["--jobs", "2"]].concat(), &fresh));
    let resumed = dir.path().join("resumed");
    let mut child = safecast()
        .arg("demos")
        .args(args)
        .args(["--jobs", "1", "--out"])
        .arg(&resumed)
        .spawn()
        .unwrap();
    let ledger = resumed.join("meta/safecast_jobs.jsonl");
    let t0 = Instant::now();
    while std::fs::read_to_string(&ledger).map_or(0, |t| t.lines().count()) < 1 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no job finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // Whatever the kill interrupted, no episode file is half-written under its final name.
    for p in files_with_ext(&resumed, "parquet") {
        let b = std::fs::read(&p).unwrap();
        assert!(
            b.ends_with(b"PAR1") && b.starts_with(b"PAR1"),
            "{}",
            p.display()
        );
    }
    let first = resumed.join("data/chunk-000/episode_000000.parquet");
    let mtime = std::fs::metadata(&first).unwrap().modified().unwrap();
    let text = assert_ok(&demos(&args, &resumed));
    let n: usize = text
        .split(" jobs resumed")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(n >= 1, "{text}");
    assert_eq!(
        std::fs::metadata(&first).unwrap().modified().unwrap(),
        mtime,
        "a finished episode was rewritten"
    );
    let (a, b) = (read_all(&fresh), read_all(&resumed));
    assert_eq!(a.len(), b.len());
    for ((pa, ba), (pb, bb)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(ba == bb, "{} differs after the resume", pa.display());
    }
    assert!(files_with_ext(&resumed, "partial").is_empty());
}

#[test]
fn bad_input_is_refused_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = demos(&["--task", "no_such_task"], &dir.path().join("x"));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown task `no_such_task`"), "{err}");
    // A directory that holds something else is not written into.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let out = demos(
        &["--task", "0", "--inits", "0", "--image-size", "32"],
        &other,
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not empty"));
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 1);
    // A dataset made with other settings is refused, naming the setting.
    let d = dir.path().join("d");
    assert_ok(&demos(
        &["--task", "0", "--inits", "0", "--image-size", "32"],
        &d,
    ));
    let out = demos(&["--task", "0", "--inits", "0", "--image-size", "48"], &d);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("different dataset") && err.contains("image_size_px"),
        "{err}"
    );
    // The same settings again are a no-op resume.
    let text = assert_ok(&demos(
        &["--task", "0", "--inits", "0", "--image-size", "32"],
        &d,
    ));
    assert!(text.contains("1 jobs resumed"), "{text}");
}

#[test]
fn successful_rollouts_with_frames_at_every_step_convert() {
    let dir = tempfile::tempdir().unwrap();
    let rollouts = dir.path().join("r");
    let rollout = |init: &str, replan: &str| {
        let out = safecast()
            .args([
                "rollout",
                "--task",
                "0",
                "--init",
                init,
                "--policy",
                "reference",
            ])
            .args(["--replan", replan, "--record-images", "--image-size", "32"])
            .arg("--json")
            .arg("--out")
            .arg(&rollouts)
            .output()
            .unwrap();
        let text = assert_ok(&out);
        text.lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v.get("label").is_some())
            .collect::<Vec<_>>()
    };
    let every_step = rollout("0..1", "1");
    let sparse = rollout("2", "5");
    let data = dir.path().join("d");
    let args = ["--from-rollouts", rollouts.to_str().unwrap()];
    let text = assert_ok(&demos(&args, &data));
    let successes: Vec<&serde_json::Value> = every_step
        .iter()
        .filter(|e| e["label"] == "success")
        .collect();
    assert!(!successes.is_empty(), "{every_step:?}");
    let episodes = jsonl(&data.join("meta/episodes.jsonl"));
    assert_eq!(episodes.len(), successes.len(), "{text}");
    for (e, r) in episodes.iter().zip(&successes) {
        assert_eq!(e["length"], r["steps"]);
        assert_eq!(e["init"], r["init"]);
    }
    if sparse[0]["label"] == "success" {
        assert!(text.contains("frames of both cameras at"), "{text}");
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("meta/info.json")).unwrap())
            .unwrap();
    assert!(info["features"].get("privileged_objects").is_none());
    if let Some(py) = python_with(&["datasets", "pyarrow", "PIL"]) {
        read_with_python(&py, &data);
    }
}

/// DAgger: with the expert playing every chunk (β = 1) the episode is the (recovering) expert's
/// own: it succeeds and starts as the plain expert's; with the learner playing every chunk
/// (β = 0) a failed episode is kept, with the expert's labels, and the ledger says how it ended.
#[test]
fn dagger_keeps_the_learners_episodes_with_the_experts_labels() {
    let dir = tempfile::tempdir().unwrap();
    let base = ["--task", "0", "--inits", "3", "--image-size", "32"];
    let episode =
        |d: &Path| std::fs::read(d.join("data/chunk-000/episode_000000.parquet")).unwrap();
    let plain = dir.path().join("plain");
    assert_ok(&demos(&base, &plain));
    let expert_only = dir.path().join("beta1");
    let args: Vec<&str> = base
        .iter()
        .copied()
        .chain(["--dagger", "learned", "--dagger-beta", "1"])
        .collect();
    assert_ok(&demos(&args, &expert_only));
    let actions = |d: &Path| -> Vec<[f32; 7]> {
        let eps = safecast::policy::learned::lerobot::load(d, 16, 1, &|_, _| {}).unwrap();
        eps[0].frames.iter().map(|f| f.action).collect()
    };
    let (a, b) = (actions(&plain), actions(&expert_only));
    // Identical up to the move over the bowl, where the recovering expert starts its descent
    // as soon as the hand is on the descent's path (step 17 of this init).
    assert_eq!(
        a[..16],
        b[..16],
        "β = 1 does not start as the expert's episode"
    );
    assert_ne!(a, b, "the recovering expert never skipped ahead here");
    let ledger = jsonl(&expert_only.join("meta/safecast_jobs.jsonl"));
    assert_eq!(ledger[0]["label"], "success");
    let spec: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(expert_only.join("meta/safecast.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(spec["dagger"]["policy"], "learned");

    let learner = dir.path().join("beta0");
    let args: Vec<&str> = base
        .iter()
        .copied()
        .chain([
            "--dagger",
            "learned",
            "--dagger-beta",
            "0",
            "--max-steps",
            "30",
        ])
        .collect();
    assert_ok(&demos(&args, &learner));
    let jobs = jsonl(&learner.join("meta/safecast_jobs.jsonl"));
    assert_eq!(jobs.len(), 1);
    assert_eq!(jobs[0]["label"], "failure", "{:?}", jobs[0]);
    assert_eq!(jobs[0]["reason"], "step_limit");
    assert_eq!(jobs[0]["kept"]["length"], 30, "{:?}", jobs[0]);
    // The learner moved the robot, so the frames differ from the expert's own episode.
    assert!(episode(&learner) != episode(&plain));
    // By default the learner drives as deployed, with its chunks ensembled (its metadata's
    // `temporal_ensemble`); `--ensemble off` plays each chunk's first actions instead, and
    // from the second chunk on the two move the robot differently.
    let off = dir.path().join("beta0_off");
    let args_off: Vec<&str> = args.iter().copied().chain(["--ensemble", "off"]).collect();
    assert_ok(&demos(&args_off, &off));
    assert!(episode(&off) != episode(&learner));
    let spec_of = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("meta/safecast.json")).unwrap())
            .unwrap()
    };
    assert_eq!(spec_of(&off)["dagger"]["ensemble"], "off");
    assert!(spec_of(&learner)["dagger"].get("ensemble").is_none());

    // DART and DAgger exclude each other; β outside [0, 1] is refused.
    let out = demos(
        &[&base[..], &["--dagger", "learned", "--dart-noise", "0.1"]].concat(),
        &dir.path().join("both"),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("exclusive"));
    let out = demos(
        &[&base[..], &["--dagger", "learned", "--dagger-beta", "1.5"]].concat(),
        &dir.path().join("beta"),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--dagger-beta"));
}
