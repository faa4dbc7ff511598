//! The crash at exit (issue 14): consecutive `safecast rollout` runs under glibc's heap
//! checking (`MALLOC_CHECK_=3`) must all exit 0. `cargo test --release` runs 50; the
//! 500-run measurement is in `docs/hardening.md`. The cause (a render worker still running
//! libglvnd's per-thread destructor while `exit` freed the same state) is also held open on
//! every run by an `LD_PRELOAD` shim (`tests/exit_race_shim.c`).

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

/// Builds `tests/exit_race_shim.c` with the system C compiler (the one cargo links with), or
/// `None` after [`common::peer_missing`].
fn exit_race_shim(dir: &std::path::Path) -> Option<std::path::PathBuf> {
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/exit_race_shim.c");
    let so = dir.join("exit_race_shim.so");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".to_string());
    let built = std::process::Command::new(&cc)
        .args(["-shared", "-fPIC", "-O1", "-o"])
        .arg(&so)
        .arg(&src)
        .arg("-ldl")
        .status();
    if built.is_ok_and(|s| s.success()) {
        Some(so)
    } else {
        common::peer_missing(&format!(
            "a C compiler (`{cc}`) to build the exit-race shim"
        ));
        None
    }
}

/// With the race held open (a worker's libglvnd thread destructor waits until `exit` frees
/// the thread's EGL state), a rollout whose workers were joined still exits 0: each worker's
/// destructor ran before `main` returned, so `exit` found nothing of theirs to free. Before
/// the fix this run died with `double free or corruption (fasttop)` every time.
#[test]
fn a_render_workers_thread_state_is_gone_before_exit() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(shim) = exit_race_shim(tmp.path()) else {
        return;
    };
    let out = tmp.path().join("r");
    let o = common::safecast()
        .env("LD_PRELOAD", &shim)
        .env("MALLOC_CHECK_", "3")
        .args([
            "rollout",
            "--policy",
            "reference",
            "--task",
            "0",
            "--init",
            "0",
        ])
        .args([
            "--jobs",
            "2",
            "--image-size",
            "32",
            "--max-steps",
            "5",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "exit {:?}: {stderr}", o.status);
    // The shim engaged: the worker's libEGL thread destructor was deferred, and it ran
    // before exit freed anything of the worker's.
    assert!(
        stderr.contains("exit-race: thread key destructor"),
        "the shim did not wrap libglvnd's thread destructors: {stderr}"
    );
    assert!(
        stderr.contains("runs, freed_at_exit=0") && !stderr.contains("freed_at_exit=1"),
        "a worker's thread state was freed at exit: {stderr}"
    );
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
