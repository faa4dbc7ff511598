//! Campaign hardening (issue 14) through the real binary: config errors at plan time, before
//! any rollout; one run per directory (a lock with stale-PID detection); a corrected config
//! finishes a directory; and `kill -9` at seeded random moments, then resume, gives the
//! results of an uninterrupted run.

use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use safecast::record::{RolloutRecord, RolloutTimings, list_rollouts, read_rollout};

mod common;

/// 2 + 2 source, 2 contrast, 1 evaluation rollouts of task 0 with the embedded policy.
const TINY: &str = r#"
policy = "reference"
tasks = "0"
seeds = 1
image_size = 64

[source]
train_inits = "0..1"
cal_inits = "2..3"

[contrast]
perturbations = ["passive"]
inits = "6..7"
budget_success = 2
budget_failure = 2
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source"]
inits = "40"
"#;

fn campaign(cfg: &Path, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = common::safecast();
    cmd.arg("campaign")
        .arg(cfg)
        .arg("--out")
        .arg(out)
        // No `--quiet`: it would hide the INFO status lines checked below (such as "took over
        // the stale lock"); no bar is drawn anyway, stderr is not a terminal.
        .args(["--jobs", "2"])
        .args(extra);
    cmd
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn write_config(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

#[test]
fn config_errors_are_reported_at_plan_time_before_any_rollout() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &str); 10] = [
        ("seeds = 1", "seeds = 0", "seeds"),
        (
            "perturbations = [\"source\"]",
            "perturbations = []",
            "eval.perturbations",
        ),
        (
            "perturbations = [\"passive\"]",
            "perturbations = []",
            "contrast.perturbations",
        ),
        (
            "perturbations = [\"passive\"]",
            "perturbations = [\"passive\", \"passive\"]",
            "listed twice",
        ),
        ("inits = \"6..7\"", "inits = \"6,7,6\"", "selected twice"),
        ("budget_success = 2", "budget_success = 0", "budget_success"),
        ("budget_failure = 2", "budget_failure = 0", "budget_failure"),
        ("inits = \"40\"", "inits = \"1\"", "eval.inits"),
        ("inits = \"6..7\"", "inits = \"3..4\"", "contrast.inits"),
        ("radius = 1", "radius = 100000", "contrast.radius"),
    ];
    for (k, (from, to, want)) in cases.iter().enumerate() {
        assert!(TINY.contains(from), "{from}");
        let cfg = write_config(
            tmp.path(),
            &format!("bad{k}.toml"),
            &TINY.replacen(from, to, 1),
        );
        let out = tmp.path().join(format!("out{k}"));
        let started = Instant::now();
        let o = campaign(&cfg, &out, &[]).output().unwrap();
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "{to}: {t}");
        assert!(t.contains(want), "{to}: `{want}` not in {t}");
        assert!(!t.contains("panicked"), "{t}");
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "{to}: took {:?}",
            started.elapsed()
        );
        assert!(
            !out.exists(),
            "{to}: a refused config created {}",
            out.display()
        );
    }
}

/// Runs a campaign in the background until its lock file names it; returns the child.
fn start_and_wait_for_lock(cfg: &Path, out: &Path) -> std::process::Child {
    let mut child = campaign(cfg, out, &["--no-experiment"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lock = out.join(".lock");
    let want = format!("pid={} ", child.id());
    let started = Instant::now();
    while !std::fs::read_to_string(&lock).is_ok_and(|t| t.starts_with(&want)) {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the campaign ended early"
        );
        assert!(started.elapsed() < Duration::from_secs(30), "no lock taken");
        std::thread::sleep(Duration::from_millis(50));
    }
    child
}

#[test]
fn one_campaign_per_directory_and_a_dead_holder_is_detected_by_its_pid() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write_config(tmp.path(), "tiny.toml", TINY);
    let out = tmp.path().join("run");
    let mut first = start_and_wait_for_lock(&cfg, &out);
    let pid = first.id();

    // A second campaign on the same directory, whole or one shard, is refused.
    for extra in [&[][..], &["--shard", "0/2"][..]] {
        let started = Instant::now();
        let o = campaign(&cfg, &out, extra).output().unwrap();
        let t = text(&o);
        assert_eq!(o.status.code(), Some(2), "{t}");
        assert!(t.contains(".lock is held by PID"), "{t}");
        assert!(t.contains(&format!("PID {pid} on")), "{t}");
        assert!(started.elapsed() < Duration::from_secs(20));
    }

    // kill -9 leaves the lock file naming a process that is gone: the next run takes over.
    first.kill().unwrap();
    let status = first.wait().unwrap();
    assert_eq!(status.signal(), Some(9));
    let o = campaign(&cfg, &out, &["--no-experiment"]).output().unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains(&format!("took over the stale lock of PID {pid} on")),
        "{t}"
    );

    // A corrected config finishes the directory: settings of rejection and training may
    // change; the rollouts may not.
    let changed = write_config(
        tmp.path(),
        "changed.toml",
        &TINY
            .replace("seeds = 1", "seeds = 2")
            .replace("budget_success = 2", "budget_success = 1"),
    );
    let o = campaign(&changed, &out, &["--no-experiment"])
        .output()
        .unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("campaign.toml updated") && t.contains("(0 to run now"),
        "{t}"
    );
    let other = write_config(
        tmp.path(),
        "other.toml",
        &TINY.replace("inits = \"40\"", "inits = \"41\""),
    );
    let o = campaign(&other, &out, &["--no-experiment"])
        .output()
        .unwrap();
    let t = text(&o);
    assert_eq!(o.status.code(), Some(2), "{t}");
    assert!(t.contains("differs in eval"), "{t}");
}

/// A record without its wall-clock figures (the only fields that differ between two runs of
/// the same episode).
fn timeless(mut r: RolloutRecord) -> RolloutRecord {
    r.meta.timings = RolloutTimings::default();
    r
}

/// Everything a campaign produces that must not depend on interruptions: decoded records
/// (without timings), and the bytes of `rejection.jsonl`, the dataset and the metrics.
fn results(dir: &Path) -> (BTreeMap<String, RolloutRecord>, BTreeMap<String, Vec<u8>>) {
    let records = list_rollouts(&dir.join("rollouts"))
        .unwrap()
        .into_iter()
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, timeless(read_rollout(&p).unwrap()))
        })
        .collect();
    let mut files = BTreeMap::new();
    let mut paths = vec![dir.join("rejection.jsonl"), dir.join("report/metrics.csv")];
    paths.extend(common::files_with_ext(&dir.join("dataset"), "f32"));
    paths.extend(common::files_with_ext(&dir.join("dataset"), "json"));
    for p in paths {
        let rel = p.strip_prefix(dir).unwrap().display().to_string();
        files.insert(rel, std::fs::read(&p).unwrap());
    }
    (records, files)
}

#[test]
fn a_campaign_killed_at_seeded_random_moments_resumes_to_the_uninterrupted_results() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write_config(tmp.path(), "tiny.toml", TINY);

    let whole = tmp.path().join("whole");
    let started = Instant::now();
    let o = campaign(&cfg, &whole, &[]).output().unwrap();
    let full_secs = started.elapsed().as_secs_f64();
    assert!(o.status.success(), "{}", text(&o));
    let expected = results(&whole);
    assert_eq!(expected.0.len(), 7);

    let killed = tmp.path().join("killed");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    let mut kills = Vec::new();
    let mut attempts = 0;
    while kills.len() < 5 {
        attempts += 1;
        assert!(attempts <= 20, "could not land 5 kills: {kills:?}");
        let at = rng.gen_range(0.3..full_secs.max(1.0) * 0.8);
        let mut child = campaign(&cfg, &killed, &[])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < at && child.try_wait().unwrap().is_none() {
            std::thread::sleep(Duration::from_millis(10));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap();
            let status = child.wait().unwrap();
            assert_eq!(status.signal(), Some(9));
            kills.push(format!("{at:.2}s"));
        } else {
            let status = child.wait().unwrap();
            assert!(status.success(), "an interrupted-then-resumed run failed");
        }
    }
    eprintln!("killed at {kills:?} (uninterrupted run: {full_secs:.1} s)");
    let o = campaign(&cfg, &killed, &[]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let got = results(&killed);
    assert_eq!(
        got.0.keys().collect::<Vec<_>>(),
        expected.0.keys().collect::<Vec<_>>()
    );
    for (name, rec) in &expected.0 {
        assert!(got.0[name] == *rec, "{name} differs after resuming");
    }
    for (name, bytes) in &expected.1 {
        assert!(
            got.1.get(name) == Some(bytes),
            "{name} differs after resuming"
        );
    }
    assert_eq!(got.1.len(), expected.1.len());
    for e in std::fs::read_dir(killed.join("rollouts")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".partial"), "left behind: {name}");
    }
}
