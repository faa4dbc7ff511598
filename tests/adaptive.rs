//! End-to-end: adaptive contrast search (`[contrast] strategy = "adaptive"`) through the real
//! binary on the embedded learned policy: replay bit for bit, resume after kill -9 mid-round,
//! point ids that `rollout --perturb` replays, and bad configs refused with file:line:col.

use std::path::Path;
use std::time::{Duration, Instant};

mod common;

use common::assert_ok;

const CONFIG: &str = r#"
policy = "learned"
tasks = "0..1"
seeds = 1

[source]
train_inits = "0..5"
cal_inits = "6..9"

[contrast]
strategy = "adaptive"
rounds = 2
per_round = 4
seed = 3
inits = "15..17"
budget_success = 6
budget_failure = 6
tau = 0.02
radius = 1
cal_every = 3

[contrast.box.lighting]
intensity = [0.3, 1.2]

[contrast.box.table]

[contrast.box.distractor]
count = [1.0, 2.0]

[eval]
perturbations = ["source"]
inits = "40"
"#;

fn write_config(dir: &Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("campaign.toml.in");
    std::fs::write(&path, text).unwrap();
    path
}

fn campaign(config: &Path, out: &Path) -> std::process::Command {
    let mut c = common::safecast();
    c.arg("campaign")
        .arg(config)
        .arg("--out")
        .arg(out)
        .args(["--jobs", "2", "--no-experiment"]);
    c
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn the_same_seed_replays_the_search_and_kill_9_or_shards_give_the_same_result() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write_config(tmp.path(), CONFIG);
    let (a, b, killed) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("k"),
    );
    assert_ok(&campaign(&cfg, &a).output().unwrap());
    assert_ok(&campaign(&cfg, &b).output().unwrap());
    let jsonl = read(&a.join("adaptive.jsonl"));
    assert_eq!(jsonl.lines().count(), 8, "{jsonl}");
    assert_eq!(
        jsonl,
        read(&b.join("adaptive.jsonl")),
        "same config and seed, other proposals"
    );
    assert_eq!(
        read(&a.join("rejection.jsonl")),
        read(&b.join("rejection.jsonl"))
    );
    for f in [
        "adaptive_error.png",
        "adaptive_error.svg",
        "adaptive_accepted.png",
    ] {
        assert!(a.join(f).metadata().unwrap().len() > 1000, "{f}");
    }
    // Every proposal names a box family given, within its range.
    for line in jsonl.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let id = v["id"].as_str().unwrap();
        assert!(
            ["lighting@", "table@", "distractor@"]
                .iter()
                .any(|f| id.starts_with(f)),
            "{id}"
        );
        let point = safecast::perturb::space::Point::parse_id(id).unwrap();
        if id.starts_with("lighting@") {
            assert!((0.3..=1.2).contains(&point.values[0]), "{id}");
        }
    }

    // Kill -9 once the second round's proposals exist and a rollout of it has started.
    let mut child = campaign(&cfg, &killed)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let round1 = killed.join("adaptive/round_001.json");
    let started = Instant::now();
    while !round1.exists() && started.elapsed() < Duration::from_secs(300) {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: plain libc kill(2) of our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run finished before the kill");
    assert!(round1.exists(), "the run never reached round 1");
    assert!(
        !killed.join("adaptive.jsonl").exists(),
        "killed after the end"
    );
    assert_ok(&campaign(&cfg, &killed).output().unwrap());
    assert_eq!(
        jsonl,
        read(&killed.join("adaptive.jsonl")),
        "the resume proposed otherwise"
    );
    assert_eq!(
        read(&a.join("rejection.jsonl")),
        read(&killed.join("rejection.jsonl"))
    );

    // Two shards taking turns (each does its share of every round it can reach), then a
    // final run, give the same search.
    let sharded = tmp.path().join("s");
    for shard in ["0/2", "1/2", "0/2", "1/2"] {
        let out = campaign(&cfg, &sharded)
            .args(["--shard", shard])
            .output()
            .unwrap();
        assert_ok(&out);
    }
    assert!(
        sharded.join("adaptive/scores_001.json").exists(),
        "the shards did not finish the rounds"
    );
    assert_ok(&campaign(&cfg, &sharded).output().unwrap());
    assert_eq!(
        jsonl,
        read(&sharded.join("adaptive.jsonl")),
        "the shards proposed otherwise"
    );

    // A point replays by its id alone.
    let first: serde_json::Value = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
    let id = first["id"].as_str().unwrap();
    let out = tmp.path().join("replay");
    let replay = common::safecast()
        .args([
            "rollout",
            "--policy",
            "learned",
            "--image-size",
            "128",
            "--perturb",
            id,
        ])
        .args([
            "--task",
            &first["task"].to_string(),
            "--init",
            &first["init"].to_string(),
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_ok(&replay);
    let recs = safecast::record::list_rollouts(&out).unwrap();
    assert_eq!(recs.len(), 1);
    let rec = safecast::record::read_rollout(&recs[0]).unwrap();
    let orig = safecast::record::read_rollout(
        &a.join("rollouts")
            .join(format!("{}.mcap", first["stem"].as_str().unwrap())),
    )
    .unwrap();
    assert_eq!(rec.meta.label, orig.meta.label);
    assert_eq!(rec.steps.len(), orig.steps.len());
    let path = |r: &safecast::record::RolloutRecord| -> Vec<[f64; 3]> {
        r.steps.iter().map(|s| s.ee_pos_m).collect()
    };
    assert_eq!(
        path(&rec),
        path(&orig),
        "the replay's end-effector path differs"
    );
}

#[test]
fn bad_search_configs_fail_at_plan_time_with_file_line_column_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (
            "rounds = 2",
            "rounds = 0",
            "field `contrast.rounds`",
            "must be at least 1",
        ),
        (
            "per_round = 4",
            "per_round = 0",
            "field `contrast.per_round`",
            "must be at least 1",
        ),
        (
            "intensity = [0.3, 1.2]",
            "intensity = [1.2, 0.3]",
            "field `contrast.box",
            "the min is above the max",
        ),
        (
            "[contrast.box.table]",
            "[contrast.box.fog]",
            "field `contrast.box",
            "unknown field `fog`",
        ),
        (
            "[contrast.box.lighting]\nintensity = [0.3, 1.2]\n\n[contrast.box.table]\n\n[contrast.box.distractor]\ncount = [1.0, 2.0]\n",
            "[contrast.box]\n",
            "field `contrast.box`",
            "the box is empty",
        ),
    ];
    for (k, (from, to, field, message)) in cases.into_iter().enumerate() {
        assert!(CONFIG.contains(from), "{from}");
        let text = CONFIG.replacen(from, to, 1);
        let path = tmp.path().join(format!("bad{k}.toml"));
        std::fs::write(&path, &text).unwrap();
        let out_dir = tmp.path().join(format!("out{k}"));
        let out = campaign(&path, &out_dir).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{to}: {stderr}");
        let line = text
            .lines()
            .position(|l| l.contains(to.lines().next().unwrap()))
            .unwrap()
            + 1;
        let at = format!("{}:{line}:", path.display());
        assert!(stderr.contains(&at), "{to}: wants {at} in {stderr}");
        assert!(
            stderr.contains(field) && stderr.contains(message),
            "{to}: {stderr}"
        );
        assert!(!out_dir.join("rollouts").exists(), "{to}: the run started");
    }
}

#[test]
fn a_search_on_slurm_is_one_array_per_round_then_finalize() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write_config(tmp.path(), CONFIG);
    let exp = tmp.path().join("exp.toml");
    std::fs::write(&exp, "seeds = 1\n").unwrap();
    let dir = tmp.path().join("run");
    let out = common::safecast()
        .arg("campaign")
        .arg(&cfg)
        .arg("--out")
        .arg(&dir)
        .args(["--slurm", "--shards", "2", "--dry-run", "--experiment"])
        .arg(&exp)
        .output()
        .unwrap();
    let text = assert_ok(&out);
    // Round 0 goes with the first array; rounds = 2 adds one more, then finalize after it.
    assert_eq!(text.matches("(search round ").count(), 1, "{text}");
    assert!(text.contains("(search round 1)"), "{text}");
    assert!(
        text.contains("--dependency=afterok:<last round's array id>"),
        "{text}"
    );
    let array = read(&dir.join("slurm/array.sbatch"));
    assert!(
        array.contains("--experiment"),
        "shards fit the rounds' detectors: {array}"
    );
}
