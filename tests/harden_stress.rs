//! The crash at exit (issue 14): consecutive `safecast rollout` runs under glibc's heap
//! checking (`MALLOC_CHECK_=3`) must all exit 0. `cargo test --release` runs 50; the
//! 500-run measurement is in `docs/hardening.md`.

mod common;

/// Runs `safecast rollout` `runs` times (2 workers, 4 episodes with rendering and records) and
/// returns the exit codes that were not 0, with the run's stderr.
fn stress(runs: usize) -> Vec<(usize, Option<i32>, String)> {
    let tmp = tempfile::tempdir().unwrap();
    let mut bad = Vec::new();
    for k in 0..runs {
        let out = tmp.path().join(format!("r{k}"));
        let o = common::safecast()
            .env("MALLOC_CHECK_", "3")
            .args([
                "rollout",
                "--policy",
                "reference",
                "--task",
                "0..1",
                "--init",
                "0..1",
            ])
            .args([
                "--jobs",
                "2",
                "--image-size",
                "64",
                "--max-steps",
                "10",
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        if !o.status.success() {
            bad.push((
                k,
                o.status.code(),
                String::from_utf8_lossy(&o.stderr).into_owned(),
            ));
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    bad
}

#[test]
fn fifty_rollout_runs_exit_cleanly_under_malloc_check() {
    let bad = stress(50);
    assert!(bad.is_empty(), "{} of 50 runs failed: {bad:?}", bad.len());
}

#[test]
#[ignore = "long run (about 15 minutes): cargo test --release --test harden_stress -- --ignored"]
fn five_hundred_rollout_runs_exit_cleanly_under_malloc_check() {
    let t = std::time::Instant::now();
    let bad = stress(500);
    eprintln!(
        "500 runs in {:.0} s, {} failed",
        t.elapsed().as_secs_f64(),
        bad.len()
    );
    assert!(bad.is_empty(), "{} of 500 runs failed: {bad:?}", bad.len());
}
