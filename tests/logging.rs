//! End-to-end: levelled logs through the real binary. `-v`/`-q` on every verb (before or
//! after it), `RUST_LOG` over both, logs on stderr only, and `--json` stdout that is nothing
//! but JSON.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

/// Runs `safecast ARGS` with `RUST_LOG` set to `rust_log` (unset when `None`).
fn run(args: &[&str], rust_log: Option<&str>) -> Output {
    let mut cmd = common::safecast();
    cmd.args(args).current_dir(env!("CARGO_MANIFEST_DIR"));
    match rust_log {
        Some(v) => cmd.env("RUST_LOG", v),
        None => cmd.env_remove("RUST_LOG"),
    };
    cmd.output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// One good BDDL file of the suite and one empty file (which fails its check).
fn good_and_bad(dir: &Path) -> (PathBuf, PathBuf) {
    let good = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bddl/libero_spatial")
        .read_dir()
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "bddl"))
        .unwrap();
    let bad = dir.join("empty.bddl");
    std::fs::write(&bad, "").unwrap();
    (good, bad)
}

const SUMMARY: &str = "1 of 2 file(s) failed";

#[test]
fn quiet_hides_the_info_lines_shown_by_default() {
    let tmp = tempfile::tempdir().unwrap();
    let (good, bad) = good_and_bad(tmp.path());
    let (good, bad) = (good.to_str().unwrap(), bad.to_str().unwrap());

    let default = run(&["bddl", "check", good, bad], None);
    assert_eq!(default.status.code(), Some(1));
    assert!(stderr(&default).contains(SUMMARY), "{}", stderr(&default));
    assert!(stderr(&default).contains("INFO"), "{}", stderr(&default));
    // The summary is a log line: never on stdout, which has one line per file.
    assert!(!stdout(&default).contains(SUMMARY));
    assert_eq!(stdout(&default).lines().count(), 2, "{}", stdout(&default));

    // `-q` before the verb, `--quiet` after it, `-qq`: the INFO line is gone, the results
    // and the exit code are not.
    for args in [
        &["-q", "bddl", "check", good, bad][..],
        &["bddl", "check", "--quiet", good, bad][..],
        &["bddl", "check", good, bad, "-qq"][..],
    ] {
        let quiet = run(args, None);
        assert_eq!(quiet.status.code(), Some(1), "{args:?}");
        assert!(
            !stderr(&quiet).contains(SUMMARY),
            "{args:?}: {}",
            stderr(&quiet)
        );
        assert_eq!(stdout(&quiet), stdout(&default), "{args:?}");
    }
    // The error line of `main` is printed whatever the level.
    let missing = run(
        &["-qq", "tasks", "list", "--suite", "/nonexistent/suite"],
        None,
    );
    assert_eq!(missing.status.code(), Some(2));
    assert!(
        stderr(&missing).starts_with("error: "),
        "{}",
        stderr(&missing)
    );
}

#[test]
fn verbose_and_rust_log_show_the_debug_lines_the_default_hides() {
    const DEBUG_LINE: &str = "task suite loaded";
    let default = run(&["tasks", "list"], None);
    assert!(default.status.success(), "{}", stderr(&default));
    assert!(
        !stderr(&default).contains(DEBUG_LINE),
        "{}",
        stderr(&default)
    );
    let listing = stdout(&default);
    assert!(listing.lines().count() >= 10, "{listing}");

    for (args, rust_log) in [
        (&["-v", "tasks", "list"][..], None),
        (&["tasks", "list", "--verbose"][..], None),
        (&["tasks", "list", "-vv"][..], None),
        (&["tasks", "list"][..], Some("debug")),
        (&["tasks", "list"][..], Some("safecast=debug")),
        // RUST_LOG overrides the flags, whichever way.
        (&["-q", "tasks", "list"][..], Some("debug")),
    ] {
        let o = run(args, rust_log);
        assert!(o.status.success(), "{args:?} {rust_log:?}: {}", stderr(&o));
        let err = stderr(&o);
        assert!(err.contains(DEBUG_LINE), "{args:?} {rust_log:?}: {err}");
        assert!(err.contains("DEBUG"), "{args:?} {rust_log:?}: {err}");
        // Structured fields come along.
        assert!(err.contains("tasks=10"), "{args:?} {rust_log:?}: {err}");
        // Logs never touch the results.
        assert_eq!(stdout(&o), listing, "{args:?} {rust_log:?}");
    }
    let o = run(&["-v", "tasks", "list"], Some("safecast=warn"));
    assert!(!stderr(&o).contains(DEBUG_LINE), "{}", stderr(&o));
}

#[test]
fn rollout_json_stdout_is_only_json_even_when_verbose() {
    let base = [
        "rollout",
        "--task",
        "0",
        "--init",
        "0",
        "--json",
        "--max-steps",
        "5",
    ];
    for extra in [
        &["--policy", "scripted"][..],
        &["--policy", "scripted", "-vv"][..],
        // A policy opened through `policy::connect` (in process: no server needed).
        &["--policy", "scripted-noise", "--no-images", "-v"][..],
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let o = run(&args, None);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        let text = stdout(&o);
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l:?}")))
            .collect();
        assert_eq!(lines.len(), 2, "one episode and the summary: {text}");
        assert_eq!(lines[0]["steps"], 5);
        assert_eq!(lines[1]["summary"], true);
        let err = stderr(&o);
        let verbose = extra.iter().any(|a| a.starts_with("-v"));
        // Each episode is logged at DEBUG, on stderr: hidden by default.
        assert_eq!(err.contains("episode done"), verbose, "{args:?}: {err}");
        if verbose {
            assert!(err.contains("steps=5"), "{err}");
        }
        if extra.contains(&"scripted-noise") {
            assert!(err.contains("policy connection opened"), "{err}");
            assert!(err.contains("address=\"scripted-noise\""), "{err}");
        }
    }
}
