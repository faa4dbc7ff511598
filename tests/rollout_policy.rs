//! `safecast rollout` with real policies, through the binary: a websocket policy served by
//! `safecast serve` and by `examples/policy_server.py`, the fault cases, the embedded reference
//! policy, and `safecast import mcap`.

use std::path::Path;
use std::process::Output;

use safecast::record::{Label, RolloutRecord, list_rollouts, read_rollout};

mod common;

use common::{python, python_server, safecast};

fn rust_server() -> common::Server {
    common::rust_server(&[])
}

/// Runs `safecast rollout ... --json --out DIR` and returns the per-episode JSON lines and the
/// summary line.
fn rollout(
    policy: &str,
    out: &Path,
    extra: &[&str],
) -> (Output, Vec<serde_json::Value>, serde_json::Value) {
    let o = safecast()
        .args(["rollout", "--policy", policy, "--json", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let mut lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(
        o.status.success(),
        "rollout failed: {}\n{text}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary = lines.pop().expect("summary line");
    assert_eq!(summary["summary"], true);
    (o, lines, summary)
}

fn records(dir: &Path) -> Vec<RolloutRecord> {
    list_rollouts(dir)
        .unwrap()
        .iter()
        .map(|p| read_rollout(p).unwrap())
        .collect()
}

fn no_partial_files(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.ends_with(".partial"), "left behind: {name}");
    }
}

const SHORT: &[&str] = &[
    "--task",
    "0",
    "--init",
    "0..1",
    "--max-steps",
    "16",
    "--image-size",
    "128",
    "--jobs",
    "1",
];

/// ee trajectories equal bit for bit, hidden states equal within `tol`.
fn assert_same_rollouts(a: &[RolloutRecord], b: &[RolloutRecord], tol: f32) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!(x.meta.id, y.meta.id);
        assert_eq!(x.steps.len(), y.steps.len());
        for (s, t) in x.steps.iter().zip(&y.steps) {
            for k in 0..3 {
                assert_eq!(s.ee_pos_m[k].to_bits(), t.ee_pos_m[k].to_bits());
            }
            assert_eq!(s.action, t.action);
        }
        assert_eq!(x.hidden.len(), y.hidden.len());
        for (h, g) in x.hidden.iter().zip(&y.hidden) {
            assert_eq!((h.step, h.inference), (g.step, g.inference));
            assert_eq!(h.hidden.shape, g.hidden.shape);
            for (u, v) in h.hidden.data.iter().zip(&g.hidden.data) {
                assert!((u - v).abs() <= tol, "{u} vs {v}");
            }
        }
    }
}

fn check_short_records(recs: &[RolloutRecord], policy: &str) {
    assert_eq!(recs.len(), 2);
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(r.meta.init, i as u32);
        assert_eq!(r.meta.label, Label::Failure, "{}", r.meta.termination);
        assert_eq!(r.meta.steps, 16);
        assert_eq!(r.meta.policy_address, policy);
        assert_eq!(r.meta.policy_metadata["policy"], "scripted-noise");
        assert!(r.meta.perturbation_ids.is_empty());
        assert_eq!(r.meta.split, "src_train");
        assert_eq!(r.meta.timings.inferences, 4);
        assert_eq!(r.steps.len(), 16);
        // The actions arrived: not the dummy action, and they moved the hand.
        assert!(r.steps.iter().all(|s| s.action[..3] != [0.0, 0.0, 0.0]));
        let (p0, p1) = (r.steps[0].ee_pos_m, r.steps[15].ee_pos_m);
        assert!((p0[0] - p1[0]).abs() + (p0[2] - p1[2]).abs() > 0.02);
        // Hidden states at the inference steps 0, 5, 10, 15, D = 64.
        let stamps: Vec<(u32, u32)> = r.hidden.iter().map(|h| (h.step, h.inference)).collect();
        assert_eq!(stamps, vec![(0, 0), (5, 1), (10, 2), (15, 3)]);
        assert!(r.hidden.iter().all(|h| h.hidden.shape == vec![64]));
        // Images reached the policy: its hidden state sees their mean colour.
        assert_ne!(r.hidden[0].hidden.data, r.hidden[1].hidden.data);
    }
}

#[test]
fn ws_policy_drives_rollouts_and_matches_in_process() {
    let server = rust_server();
    let dir = tempfile::tempdir().unwrap();
    let (remote, local) = (dir.path().join("ws"), dir.path().join("local"));
    let (_, lines, summary) = rollout(&server.url, &remote, SHORT);
    assert_eq!(summary["failure"], 2);
    assert_eq!(summary["aborted"], 0);
    assert_eq!(lines[0]["inferences"], 4);
    let ws = records(&remote);
    check_short_records(&ws, &server.url);
    rollout("scripted-noise", &local, SHORT);
    let inproc = records(&local);
    assert_same_rollouts(&ws, &inproc, 0.0);
    no_partial_files(&remote);

    // The recorded rollouts feed the trainer.
    let ds_dir = dir.path().join("ds");
    let o = safecast()
        .args(["import", "mcap"])
        .arg(&remote)
        .arg("--out")
        .arg(&ds_dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let ds = safecast::dataset::Dataset::read(&ds_dir).unwrap();
    assert_eq!(ds.len(), 2);
    assert_eq!(ds.hidden_dim(), Some(64));
    let r = &ds.rollouts()[0];
    assert_eq!(r.steps(), 4);
    assert_eq!(r.condition, "source");
    assert!(r.label.is_failure());
}

#[test]
fn python_server_drives_rollouts() {
    let Some(py) = python() else { return };
    let server = python_server(&py, &[]);
    let dir = tempfile::tempdir().unwrap();
    let (remote, local) = (dir.path().join("py"), dir.path().join("local"));
    rollout(&server.url, &remote, SHORT);
    let recs = records(&remote);
    check_short_records(&recs, &server.url);
    rollout("scripted-noise", &local, SHORT);
    // Same actions bit for bit, so the same trajectories; hidden states to rounding.
    assert_same_rollouts(&recs, &records(&local), 1e-5);
}

/// `wss://` and `https://` servers with a certificate of a private CA: trusted through
/// `tls_ca_file`, the episodes run as over plain sockets; without it they abort with the
/// certificate error, never a failure.
#[test]
fn tls_servers_drive_rollouts_when_their_certificate_is_trusted() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let Some((cert, key)) = common::private_ca(dir.path()) else {
        return;
    };
    let cfg = dir.path().join("tls.toml");
    std::fs::write(&cfg, "[policy]\ntls_ca_file = \"ca.pem\"\n").unwrap();
    let tls = [
        "--tls-cert",
        cert.to_str().unwrap(),
        "--tls-key",
        key.to_str().unwrap(),
    ];
    for rest in [false, true] {
        let mut args = tls.to_vec();
        if rest {
            args.push("--rest");
        }
        let server = python_server(&py, &args);
        let scheme = if rest { "https://" } else { "wss://" };
        assert!(server.url.starts_with(scheme), "{}", server.url);
        let out = dir.path().join(if rest { "https" } else { "wss" });
        let mut extra = vec!["--policy-config", cfg.to_str().unwrap()];
        extra.extend_from_slice(SHORT);
        let (_, lines, summary) = rollout(&server.url, &out, &extra);
        assert_eq!(summary["aborted"], 0, "{lines:?}");
        assert_eq!(summary["failure"], 2, "{lines:?}");
        if !rest {
            check_short_records(&records(&out), &server.url);
        }
        // Not trusted: aborted with the reason.
        let untrusted = dir.path().join(if rest { "https-x" } else { "wss-x" });
        let (_, lines, summary) = rollout(&server.url, &untrusted, SHORT);
        assert_eq!(summary["aborted"], 2, "{lines:?}");
        assert_eq!(summary["failure"], 0);
        let reason = lines[0]["reason"].as_str().unwrap().to_lowercase();
        assert!(
            reason.contains("certificate") || reason.contains("issuer"),
            "{reason}"
        );
    }
}

/// One episode against a Python server with `--fault kind --after 1`: aborted, not a failure,
/// one finished file labelled aborted, no `.partial`. Returns the termination text.
fn fault(kind: &str) -> Option<String> {
    let py = python()?;
    let server = python_server(&py, &["--fault", kind, "--after", "1"]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("policy.toml");
    std::fs::write(
        &cfg,
        "[policy]\nread_timeout_secs = 2.0\nconnect_timeout_secs = 2.0\nconnect_attempts = 2\nretry_backoff_secs = 0.1\n",
    )
    .unwrap();
    let out = dir.path().join("runs");
    let started = std::time::Instant::now();
    let (_, lines, summary) = rollout(
        &server.url,
        &out,
        &[
            "--task",
            "0",
            "--init",
            "0",
            "--image-size",
            "64",
            "--max-steps",
            "40",
            "--policy-config",
            cfg.to_str().unwrap(),
        ],
    );
    assert!(
        started.elapsed().as_secs() < 60,
        "a dead server hung the run"
    );
    assert_eq!(summary["aborted"], 1, "{kind}: {lines:?}");
    assert_eq!(summary["failure"], 0);
    assert_eq!(summary["success"], 0);
    assert_eq!(lines[0]["label"], "aborted");
    let recs = records(&out);
    assert_eq!(recs.len(), 1);
    let r = &recs[0];
    assert_eq!(r.meta.label, Label::Aborted);
    // The first chunk (5 steps) was played before the fault.
    assert_eq!(r.meta.steps, 5, "{}", r.meta.termination);
    assert_eq!(r.steps.len(), 5);
    assert_eq!(r.hidden.len(), 1);
    no_partial_files(&out);
    // Aborted rollouts never reach the trainer as failures.
    let o = safecast()
        .args(["import", "mcap"])
        .arg(&out)
        .arg("--out")
        .arg(dir.path().join("ds"))
        .output()
        .unwrap();
    assert!(!o.status.success(), "nothing importable");
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 aborted"));
    Some(r.meta.termination.clone())
}

#[test]
fn fault_server_killed_mid_episode() {
    if let Some(t) = fault("die-mid-episode") {
        assert!(t.starts_with("policy_error"), "{t}");
        assert!(t.contains("closed") || t.contains("I/O"), "{t}");
    }
}

#[test]
fn fault_server_never_answers() {
    if let Some(t) = fault("never-answer") {
        assert!(t.contains("did not answer within 2 s"), "{t}");
    }
}

#[test]
fn fault_garbage_reply() {
    if let Some(t) = fault("garbage") {
        assert!(t.contains("malformed reply"), "{t}");
    }
}

#[test]
fn fault_wrong_action_shape() {
    if let Some(t) = fault("wrong-shape") {
        assert!(t.contains("actions of shape"), "{t}");
    }
}

#[test]
fn fault_nan_actions() {
    if let Some(t) = fault("nan") {
        assert!(t.contains("non-finite action"), "{t}");
    }
}

#[test]
fn fault_traceback_text_frame() {
    if let Some(t) = fault("traceback") {
        assert!(t.contains("reported an error"), "{t}");
        assert!(t.contains("injected fault"), "{t}");
    }
}

#[test]
fn unreachable_server_aborts_quickly() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("policy.toml");
    std::fs::write(
        &cfg,
        "[policy]\nconnect_timeout_secs = 1.0\nconnect_attempts = 2\nretry_backoff_secs = 0.1\n",
    )
    .unwrap();
    // A port nothing listens on: bind, read the port, close.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let out = dir.path().join("runs");
    let (_, lines, summary) = rollout(
        &format!("ws://127.0.0.1:{port}"),
        &out,
        &[
            "--task",
            "0",
            "--init",
            "0",
            "--policy-config",
            cfg.to_str().unwrap(),
        ],
    );
    assert_eq!(summary["aborted"], 1);
    assert!(
        lines[0]["reason"]
            .as_str()
            .unwrap()
            .contains("cannot connect")
    );
    let recs = records(&out);
    assert_eq!(recs[0].meta.label, Label::Aborted);
    assert_eq!(recs[0].meta.steps, 0);
    no_partial_files(&out);
}

#[test]
fn reference_policy_is_deterministic_and_records_its_hidden_state() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--task",
        "0",
        "--init",
        "0",
        "--max-steps",
        "12",
        "--image-size",
        "128",
        "--jobs",
        "1",
    ];
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    rollout("reference", &a, &args);
    rollout("reference", &b, &args);
    let (ra, rb) = (records(&a), records(&b));
    assert_same_rollouts(&ra, &rb, 0.0);
    let r = &ra[0];
    assert_eq!(r.meta.policy_metadata["policy"], "reference");
    let stamps: Vec<(u32, u32)> = r.hidden.iter().map(|h| (h.step, h.inference)).collect();
    assert_eq!(stamps, vec![(0, 0), (5, 1), (10, 2)]);
    assert!(r.hidden.iter().all(|h| h.hidden.shape == vec![256]));
    assert!(
        r.hidden
            .iter()
            .all(|h| h.hidden.data.iter().all(|v| v.abs() < 1.0))
    );
    // A different seed draws a different perception error, so a different path.
    let c = dir.path().join("c");
    let mut seeded = args.to_vec();
    seeded.extend(["--seed", "7", "--record-images"]);
    rollout("reference", &c, &seeded);
    let rc = &records(&c)[0];
    assert_ne!(
        rc.steps.last().unwrap().ee_pos_m,
        r.steps.last().unwrap().ee_pos_m
    );
    // --record-images: both cameras at every inference step, as PNG.
    assert_eq!(rc.frames.len(), 6);
    assert!(rc.frames.iter().all(|f| &f.data[1..4] == b"PNG"));
    let cams: Vec<(&str, u32)> = rc
        .frames
        .iter()
        .map(|f| (f.camera.as_str(), f.step))
        .collect();
    assert!(cams.contains(&("agentview", 5)) && cams.contains(&("eye_in_hand", 10)));
}

#[test]
fn reference_policy_succeeds_often_and_fails_sometimes() {
    let dir = tempfile::tempdir().unwrap();
    let (_, lines, summary) = rollout(
        "reference",
        dir.path(),
        // Task 0 tolerates the perception error well, task 9 (the bowl on the cabinet) poorly.
        &["--task", "0,9", "--init", "3..5", "--image-size", "128"],
    );
    let (s, f) = (
        summary["success"].as_u64().unwrap(),
        summary["failure"].as_u64().unwrap(),
    );
    assert!(s >= 1 && f >= 1, "{lines:?}");
    assert_eq!(summary["aborted"], 0);
    // Nominal scenes: no visual shift, the canonical prompt, a 0.7 cm error scale.
    for l in &lines {
        assert_eq!(l["perception"]["visual_shift"], 0.0);
        assert_eq!(l["perception"]["canonical_prompt"], true);
        assert_eq!(l["perception"]["sigma_m"], 0.007);
    }
    // Hidden states every 5 steps to the end of each episode.
    for r in records(dir.path()) {
        let steps: Vec<u32> = r.hidden.iter().map(|h| h.step).collect();
        let expect: Vec<u32> = (0..r.meta.steps).step_by(5).collect();
        assert_eq!(steps, expect);
    }
    // A paraphrased prompt is not canonical: larger σ and a chance of the wrong bowl.
    let para = dir.path().join("para");
    let (_, lines, _) = rollout(
        "reference",
        &para,
        &[
            "--task",
            "6",
            "--init",
            "0",
            "--max-steps",
            "1",
            "--image-size",
            "128",
            "--prompt",
            "put the black bowl beside the cookie box onto the plate",
        ],
    );
    assert_eq!(lines[0]["perception"]["canonical_prompt"], false);
    assert!(lines[0]["perception"]["sigma_m"].as_f64().unwrap() > 0.007);
}

#[test]
fn rest_policy_replans_every_step() {
    let Some(py) = python() else { return };
    let server = python_server(&py, &["--rest"]);
    let dir = tempfile::tempdir().unwrap();
    let (_, _, summary) = rollout(
        &server.url,
        dir.path(),
        &[
            "--task",
            "0",
            "--init",
            "0",
            "--max-steps",
            "6",
            "--image-size",
            "64",
        ],
    );
    assert_eq!(summary["failure"], 1);
    let r = &records(dir.path())[0];
    // OpenVLA returns one action per call: an inference at every step.
    let stamps: Vec<(u32, u32)> = r.hidden.iter().map(|h| (h.step, h.inference)).collect();
    assert_eq!(stamps, (0..6).map(|i| (i, i)).collect::<Vec<_>>());
    assert_eq!(r.meta.timings.inferences, 6);
}
