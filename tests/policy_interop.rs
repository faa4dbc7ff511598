//! The policy hook end to end, without the simulator: the Rust client against `safecast serve`
//! (the real binary) and against `examples/policy_server.py` (openpi-client + websockets), and
//! every fault case mapped to its `PolicyError` variant.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use safecast::policy::{
    ChunkedPolicy, Hidden, Image, Observation, Policy, PolicyConfig, PolicyError, connect,
};

mod common;

use common::{Server, python, python_server, rust_server};

fn image(step: usize, seed: u8) -> Image {
    let (w, h) = (32u32, 24u32);
    let rgb = (0..(w * h * 3) as usize)
        .map(|i| ((i * 7 + step * 13) as u8).wrapping_add(seed))
        .collect();
    Image {
        width: w,
        height: h,
        rgb,
    }
}

/// A toy episode: the state integrates the actions; images change per step.
/// Returns the actions applied and the (step, hidden) of each inference.
fn episode(
    address: &str,
    cfg: &PolicyConfig,
    steps: usize,
) -> (Vec<[f32; 7]>, Vec<(usize, Hidden)>) {
    let policy = connect(address, cfg).unwrap();
    let replan_every = cfg.replan_for(&policy.metadata());
    let mut policy = ChunkedPolicy::new(policy, replan_every);
    policy.reset("task0", "pick up the black bowl").unwrap();
    let mut state = [-0.25f32, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04];
    let mut actions = Vec::new();
    let mut hidden = Vec::new();
    for step in 0..steps {
        let obs = Observation {
            agentview: Some(image(step, 0)),
            wrist: Some(image(step, 100)),
            state,
            prompt: "pick up the black bowl".into(),
        };
        let s = policy.step(&obs).unwrap();
        if let Some(info) = s.inference {
            hidden.push((step, info.hidden.expect("hidden state")));
        }
        for (x, a) in state.iter_mut().zip(&s.action).take(3) {
            *x += 0.05 * a;
        }
        actions.push(s.action);
    }
    (actions, hidden)
}

fn cfg(seed: u64) -> PolicyConfig {
    PolicyConfig {
        seed,
        connect_attempts: 20,
        retry_backoff_secs: 0.05,
        ..PolicyConfig::default()
    }
}

#[test]
fn rust_server_matches_in_process() {
    let server = rust_server(&["--seed", "3"]);
    let c = cfg(3);
    let (remote_a, remote_h) = episode(&server.url, &c, 23);
    let (local_a, local_h) = episode("scripted-noise", &c, 23);
    assert_eq!(remote_a.len(), 23);
    assert_eq!(remote_a, local_a);
    assert_eq!(remote_h, local_h);
    // Replanning every 5 steps: inferences at 0, 5, 10, 15, 20 with [64] hidden states.
    let steps: Vec<usize> = remote_h.iter().map(|(s, _)| *s).collect();
    assert_eq!(steps, vec![0, 5, 10, 15, 20]);
    assert!(remote_h.iter().all(|(_, h)| h.shape == vec![64]));
    // A different seed gives different actions.
    let (other, _) = episode("scripted-noise", &cfg(4), 23);
    assert_ne!(other, local_a);
}

#[test]
fn rust_server_healthz_and_custom_hidden_key() {
    let server = rust_server(&["--hidden-key", "feat"]);
    let addr = server.url.trim_start_matches("ws://").to_string();
    let mut s = TcpStream::connect(&addr).unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    assert!(out.starts_with("HTTP/1.1 200"), "{out}");
    // The client looks under its own key: the default finds nothing, `feat` finds it.
    let mut p = connect(&server.url, &cfg(0)).unwrap();
    let obs = Observation {
        agentview: None,
        wrist: None,
        state: [0.0; 8],
        prompt: "x".into(),
    };
    assert!(p.infer(&obs).unwrap().hidden.is_none());
    let mut p = connect(
        &server.url,
        &PolicyConfig {
            hidden_key: "feat".into(),
            ..cfg(0)
        },
    )
    .unwrap();
    assert_eq!(p.infer(&obs).unwrap().hidden.unwrap().shape, vec![64]);
}

#[test]
fn killed_rust_server_is_a_closed_error() {
    let mut server = rust_server(&[]);
    let mut p = connect(&server.url, &cfg(0)).unwrap();
    let obs = Observation {
        agentview: None,
        wrist: None,
        state: [0.0; 8],
        prompt: "x".into(),
    };
    p.infer(&obs).unwrap();
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    match p.infer(&obs) {
        Err(PolicyError::Closed { .. }) => {}
        other => panic!("expected Closed, got {other:?}"),
    }
}

#[test]
fn frame_limit_is_enforced() {
    let server = rust_server(&[]);
    match connect(
        &server.url,
        &PolicyConfig {
            max_frame_bytes: 16,
            ..cfg(0)
        },
    ) {
        Err(PolicyError::FrameTooLarge { limit: 16, .. }) => {}
        Err(e) => panic!("expected FrameTooLarge, got {e}"),
        Ok(_) => panic!("expected FrameTooLarge"),
    }
}

#[test]
fn python_server_matches_in_process() {
    let Some(py) = python() else { return };
    let server = python_server(&py, &["--seed", "3"]);
    let c = cfg(3);
    let p = connect(&server.url, &c).unwrap();
    assert_eq!(p.metadata()["policy"], "scripted-noise");
    drop(p);
    let (remote_a, remote_h) = episode(&server.url, &c, 23);
    let (local_a, local_h) = episode("scripted-noise", &c, 23);
    assert_eq!(remote_a, local_a, "same math, same f32 actions");
    assert_eq!(remote_h.len(), local_h.len());
    for ((rs, rh), (ls, lh)) in remote_h.iter().zip(&local_h) {
        assert_eq!(rs, ls);
        assert_eq!(rh.shape, lh.shape);
        for (a, b) in rh.data.iter().zip(&lh.data) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }
}

#[test]
fn python_server_healthz() {
    let Some(py) = python() else { return };
    let server = python_server(&py, &[]);
    let addr = server.url.trim_start_matches("ws://").to_string();
    let mut s = TcpStream::connect(&addr).unwrap();
    s.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    assert!(out.starts_with("HTTP/1.1 200"), "{out}");
}

/// Runs requests against a Python server with `--fault kind --after 2` and returns the error
/// of the third request (the first two must succeed).
fn python_fault(kind: &str, cfg: &PolicyConfig) -> Option<PolicyError> {
    let py = python()?;
    let server = python_server(&py, &["--fault", kind, "--after", "2"]);
    let mut p = connect(&server.url, cfg).unwrap();
    let obs = Observation {
        agentview: Some(image(0, 0)),
        wrist: None,
        state: [-0.2, 0.0, 1.1, 3.1, 0.0, 0.0, 0.04, -0.04],
        prompt: "x".into(),
    };
    p.infer(&obs).unwrap();
    p.infer(&obs).unwrap();
    Some(p.infer(&obs).expect_err("the third request must fail"))
}

#[test]
fn fault_server_dies_mid_episode() {
    if let Some(e) = python_fault("die-mid-episode", &cfg(0)) {
        assert!(matches!(e, PolicyError::Closed { .. }), "{e:?}");
    }
}

#[test]
fn fault_never_answers_times_out() {
    let c = PolicyConfig {
        read_timeout_secs: 1.0,
        ..cfg(0)
    };
    if let Some(e) = python_fault("never-answer", &c) {
        assert!(
            matches!(
                e,
                PolicyError::Timeout {
                    phase: "waiting for actions",
                    ..
                }
            ),
            "{e:?}"
        );
    }
}

#[test]
fn fault_garbage_is_malformed() {
    if let Some(e) = python_fault("garbage", &cfg(0)) {
        assert!(matches!(e, PolicyError::Malformed { .. }), "{e:?}");
    }
}

#[test]
fn fault_wrong_action_shape() {
    if let Some(e) = python_fault("wrong-shape", &cfg(0)) {
        assert_eq!(e, PolicyError::ActionShape { shape: vec![10, 6] });
    }
}

#[test]
fn fault_nan_actions() {
    if let Some(e) = python_fault("nan", &cfg(0)) {
        assert_eq!(e, PolicyError::NonFiniteAction { row: 0, dim: 2 });
    }
}

#[test]
fn fault_traceback_text_frame() {
    if let Some(e) = python_fault("traceback", &cfg(0)) {
        match e {
            PolicyError::ServerError {
                message,
                close_code,
                ..
            } => {
                assert!(message.contains("Traceback"), "{message}");
                assert!(message.contains("injected fault"), "{message}");
                assert_eq!(close_code, Some(1011));
            }
            other => panic!("expected ServerError, got {other:?}"),
        }
    }
}

fn ping(address: &str, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safecast"))
        .args(["ping", "--policy", address, "--json"])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn ping_cli_reports_shapes_and_errors() {
    let server = rust_server(&[]);
    let out = ping(&server.url, &["--n", "2"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["chunk"], serde_json::json!([10, 7]));
    assert_eq!(j["hidden_shape"], serde_json::json!([64]));
    assert_eq!(j["inferences"], 2);
    assert_eq!(j["metadata"]["policy"], "scripted-noise");
    // An error from the server reaches the user with its traceback; exit code 2.
    let Some(py) = python() else { return };
    let bad = python_server(&py, &["--fault", "traceback"]);
    let out = ping(&bad.url, &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("Traceback") && err.contains("injected fault"),
        "{err}"
    );
}

#[test]
fn rest_client_against_python_rest_server() {
    let Some(py) = python() else { return };
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/policy_server.py");
    let mut cmd = Command::new(&py);
    cmd.arg(script)
        .args(["--port", "0", "--rest", "--seed", "5"]);
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no address in banner {line:?}"))
        .to_string();
    let _guard = Server {
        child,
        url: url.clone(),
    };
    let c = cfg(5);
    let obs = Observation {
        agentview: Some(image(3, 0)),
        wrist: None,
        state: [0.0; 8],
        prompt: "pick up the black bowl".into(),
    };
    let remote = connect(&url, &c).unwrap().infer(&obs).unwrap();
    let local = connect("scripted-noise", &c).unwrap().infer(&obs).unwrap();
    assert_eq!(remote.actions, vec![local.actions[0]]);
    let (rh, lh) = (remote.hidden.unwrap(), local.hidden.unwrap());
    assert_eq!(rh.shape, lh.shape);
    for (a, b) in rh.data.iter().zip(&lh.data) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
}

#[test]
fn openpi_client_drives_rust_server() {
    let Some(py) = python() else { return };
    let server = rust_server(&["--seed", "9"]);
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/openpi_client_check.py");
    let out = Command::new(&py)
        .arg(script)
        .arg(&server.url)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["metadata"]["policy"], "scripted-noise");
    assert_eq!(j["actions_dtype"], "float32");
    assert!(j["policy_timing"]["infer_ms"].as_f64().is_some());
    // The same observation in-process.
    let img = |seed: usize| Image {
        width: 224,
        height: 224,
        rgb: (0..224 * 224 * 3)
            .map(|i| ((i * 7 + seed) % 256) as u8)
            .collect(),
    };
    let obs = Observation {
        agentview: Some(img(0)),
        wrist: Some(img(100)),
        state: [-0.25, 0.05, 1.15, 3.1, 0.0, 0.0, 0.04, -0.04],
        prompt: "pick up the black bowl".into(),
    };
    let local = connect("scripted-noise", &cfg(9))
        .unwrap()
        .infer(&obs)
        .unwrap();
    let remote: Vec<Vec<f32>> = serde_json::from_value(j["actions"].clone()).unwrap();
    let local_rows: Vec<Vec<f32>> = local.actions.iter().map(|a| a.to_vec()).collect();
    assert_eq!(remote, local_rows);
    let hidden: Vec<f32> = serde_json::from_value(j["hidden"].clone()).unwrap();
    assert_eq!(hidden, local.hidden.unwrap().data);
    let err = j["error"]
        .as_str()
        .expect("a server error for the bad request");
    assert!(err.contains("observation/state"), "{err}");
}
