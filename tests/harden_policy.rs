//! Hostile policy replies (issue 14): a NaN or resized hidden state, an oversized chunk, a
//! server that only pings or trickles its reply a byte at a time. Each ends the episode
//! `aborted` with its reason, within `read_timeout_secs`, never `failure`.

use std::path::Path;
use std::time::{Duration, Instant};

use safecast::record::{Label, list_rollouts, read_rollout};

mod common;

use common::{python, python_server, safecast};

/// The read timeout the tests give the client.
const READ_TIMEOUT_SECS: f64 = 2.0;

/// One 40-step episode against `examples/policy_server.py --fault KIND --after 1`. Returns the
/// record's termination text and the wall time of the whole `safecast rollout` run.
fn faulty_episode(kind: &str) -> Option<(String, Duration)> {
    let py = python()?;
    let server = python_server(&py, &["--fault", kind, "--after", "1"]);
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("policy.toml");
    std::fs::write(
        &cfg,
        format!(
            "[policy]\nread_timeout_secs = {READ_TIMEOUT_SECS}\nconnect_timeout_secs = 2.0\n\
             connect_attempts = 1\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("runs");
    let started = Instant::now();
    let o = safecast()
        .args(["rollout", "--policy", &server.url, "--json", "--out"])
        .arg(&out)
        .args(["--task", "0", "--init", "0", "--image-size", "64"])
        .args(["--max-steps", "40", "--policy-config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let wall = started.elapsed();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{kind}: {stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    assert_eq!(summary["aborted"], 1, "{kind}: {stdout}");
    assert_eq!(summary["failure"], 0, "{kind}: {stdout}");
    let files = list_rollouts(&out).unwrap();
    assert_eq!(files.len(), 1);
    let rec = read_rollout(&files[0]).unwrap();
    assert_eq!(rec.meta.label, Label::Aborted, "{}", rec.meta.termination);
    // The first chunk was played; nothing of the bad reply was recorded.
    assert_eq!(rec.meta.steps, 5, "{}", rec.meta.termination);
    assert_eq!(rec.hidden.len(), 1);
    no_partial(&out);
    Some((rec.meta.termination.clone(), wall))
}

fn no_partial(dir: &Path) {
    for e in std::fs::read_dir(dir).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.ends_with(".partial"), "left behind: {name}");
    }
}

/// Scene build, settling and 5 steps take a few seconds here; a hang would take minutes.
fn assert_bounded(kind: &str, wall: Duration) {
    assert!(
        wall < Duration::from_secs(30),
        "{kind}: the run took {wall:?}, far over read_timeout_secs = {READ_TIMEOUT_SECS}"
    );
}

#[test]
fn a_nan_hidden_state_aborts_the_episode() {
    if let Some((t, wall)) = faulty_episode("nan-hidden") {
        assert!(t.starts_with("policy_error"), "{t}");
        assert!(t.contains("hidden state") && t.contains("NaN"), "{t}");
        assert_bounded("nan-hidden", wall);
    }
}

#[test]
fn a_hidden_size_change_mid_episode_aborts_the_episode() {
    if let Some((t, wall)) = faulty_episode("hidden-dim-change") {
        assert!(t.contains("shape [65]") && t.contains("[64]"), "{t}");
        assert!(t.contains("must not change within an episode"), "{t}");
        assert_bounded("hidden-dim-change", wall);
    }
}

#[test]
fn a_million_row_chunk_aborts_the_episode() {
    if let Some((t, wall)) = faulty_episode("huge-chunk") {
        assert!(
            t.contains("chunk of 1000000 rows; the limit is 1024"),
            "{t}"
        );
        assert_bounded("huge-chunk", wall);
    }
}

#[test]
fn a_server_that_only_pings_is_timed_out() {
    if let Some((t, wall)) = faulty_episode("pings") {
        assert!(t.contains("did not answer within 2 s"), "{t}");
        assert_bounded("pings", wall);
    }
}

#[test]
fn a_trickled_reply_is_timed_out() {
    if let Some((t, wall)) = faulty_episode("trickle") {
        assert!(t.contains("did not answer within 2 s"), "{t}");
        assert_bounded("trickle", wall);
    }
}
