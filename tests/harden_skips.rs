//! Silent skips (issue 14): a test whose peer is missing fails under `CI=true` and prints a
//! clear SKIP line locally. Runs this very test binary with the venv pointed at nothing.

use std::process::{Command, Output};

mod common;

/// The probe the test below runs in a child process; a no-op unless `SAFECAST_PROBE` is set.
#[test]
fn venv_probe() {
    if std::env::var_os("SAFECAST_PROBE").is_none() {
        return;
    }
    if common::python().is_none() {
        return;
    }
    panic!("the probe found a venv at a path that does not exist");
}

fn probe(ci: Option<&str>) -> Output {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "venv_probe", "--nocapture", "--test-threads=1"])
        .env("SAFECAST_PROBE", "1")
        .env(
            "SAFECAST_TEST_PYENV",
            "/nonexistent/safecast-pyenv/bin/python",
        );
    match ci {
        Some(v) => cmd.env("CI", v),
        None => cmd.env_remove("CI"),
    };
    cmd.output().unwrap()
}

#[test]
fn a_missing_peer_fails_under_ci_and_is_a_loud_skip_locally() {
    let out = probe(Some("true"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success(), "CI=true must fail:\n{text}");
    assert!(text.contains("is missing under CI=true"), "{text}");
    assert!(
        text.contains("/nonexistent/safecast-pyenv/bin/python"),
        "{text}"
    );

    let out = probe(None);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "locally a missing peer skips:\n{text}"
    );
    assert!(text.contains("SKIP: the Python venv"), "{text}");
}
