//! End-to-end: `safecast campaign` through the real binary, on the embedded reference policy.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

use safecast::dataset::{Dataset, Split};

mod common;

use common::{assert_ok, assert_ok_log};

const CONFIG: &str = r#"
policy = "reference"
tasks = "0"
seeds = 1
image_size = 128

[source]
train_inits = "0..3"
cal_inits = "4..5"

[contrast]
perturbations = ["combined_lighting", "passive"]
inits = "6..7"
budget_success = 2
budget_failure = 2
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source", "camera_l2"]
inits = "40..41"
"#;

/// Jobs in [`CONFIG`]: 4 + 2 source, 4 × 2 contrast, 2 × 2 eval.
const JOBS: usize = 18;

fn safecast(args: &[&str], dir: &Path) -> Output {
    common::safecast()
        .args(args)
        .arg("--out")
        .arg(dir)
        // No `--quiet`: it would hide the INFO status lines checked here (no bar is drawn
        // anyway, stderr is not a terminal).
        .args(["--jobs", "2"])
        .output()
        .unwrap()
}

/// Label of every record, by file name.
fn labels(dir: &Path) -> BTreeMap<String, String> {
    safecast::record::list_rollouts(&dir.join("rollouts"))
        .unwrap()
        .iter()
        .map(|p| {
            let rec = safecast::record::read_rollout(p).unwrap();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                format!("{:?} {}", rec.meta.label, rec.meta.steps),
            )
        })
        .collect()
}

#[test]
fn campaign_runs_end_to_end_resumes_and_shards_alike() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let cfg = cfg.to_str().unwrap();
    let dir = tmp.path().join("run");

    let text = assert_ok_log(&safecast(&["campaign", cfg], &dir));
    assert!(text.contains(&format!("{JOBS} jobs planned ({JOBS} to run now")));
    let rollouts = labels(&dir);
    assert_eq!(rollouts.len(), JOBS, "one record per job");
    assert!(
        std::fs::read_dir(dir.join("rollouts")).unwrap().all(|e| !e
            .unwrap()
            .path()
            .to_string_lossy()
            .ends_with(".partial"))
    );

    // Rejection saw every labelled contrast candidate, in plan order.
    let rejection = std::fs::read_to_string(dir.join("rejection.jsonl")).unwrap();
    let verdicts: Vec<serde_json::Value> = rejection
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let contrast = &summary["stages"]["contrast"];
    let labelled = contrast["success"].as_u64().unwrap() + contrast["failure"].as_u64().unwrap();
    assert_eq!(verdicts.len() as u64, labelled);
    let accepted = verdicts.iter().filter(|v| v["split"].is_string()).count();
    assert!((1..=4).contains(&accepted), "{accepted} accepted");
    assert_eq!(summary["contrast_accepted"], accepted);

    // The dataset holds each split with the trainer's condition labels.
    let ds = Dataset::read(&dir.join("dataset")).unwrap();
    let n = |s: Split| ds.indices(s).len();
    assert_eq!(n(Split::SrcTrain), 4);
    assert_eq!(n(Split::SrcCal), 2);
    assert_eq!(n(Split::CsTrain) + n(Split::CsCal), accepted);
    assert_eq!(n(Split::Eval), 4);
    for r in ds.rollouts() {
        match r.split {
            Split::CsTrain | Split::CsCal => assert!(
                r.condition.starts_with("lighting/") || r.condition == "language/passive",
                "{}",
                r.condition
            ),
            Split::Eval => assert!(
                r.condition == "source" || r.condition == "camera/camera_l2",
                "{}",
                r.condition
            ),
            _ => assert_eq!(r.condition, "source"),
        }
    }
    for id in ["combined_lighting", "passive"] {
        let sheet = image::open(dir.join(format!("contrast_{id}.png"))).unwrap();
        assert!(sheet.width() >= 160 && sheet.height() >= 160);
    }
    let table = std::fs::read_to_string(dir.join("detector_eval.md")).unwrap();
    // This tiny campaign's `src_train` holds successes only, so C1 (trained on it alone) is
    // refused as one-class and left out; C4 (with the contrast set) and the clock are there.
    assert!(
        table.contains("C4 false alarms") && table.contains("Clock false alarms"),
        "{table}"
    );
    assert!(
        table.contains("| camera |") && table.contains("| **all** | "),
        "{table}"
    );
    let report = std::fs::read_to_string(dir.join("report/summary.md")).unwrap();
    assert!(report.contains("| C4 |"), "{report}");

    // The saved detector scores every labelled record; a refit from the dataset is identical.
    let det = dir.join("detector");
    let scored = assert_ok(
        &common::safecast()
            .args(["detector", "score", "--json", "--detector"])
            .arg(&det)
            .arg(dir.join("rollouts"))
            .arg("--plot")
            .arg(tmp.path().join("curves"))
            .output()
            .unwrap(),
    );
    let last: serde_json::Value = serde_json::from_str(scored.lines().last().unwrap()).unwrap();
    let labelled_all: u64 = ["src_train", "src_cal", "contrast", "eval"]
        .iter()
        .map(|s| {
            let c = &summary["stages"][s];
            c["success"].as_u64().unwrap() + c["failure"].as_u64().unwrap()
        })
        .sum();
    assert_eq!(last["rollouts"].as_u64().unwrap(), labelled_all, "{last}");
    assert!(tmp.path().join("curves.png").exists() && tmp.path().join("curves.svg").exists());
    let refit = tmp.path().join("refit");
    assert_ok(
        &common::safecast()
            .args(["detector", "fit", "--config", "C4", "--data"])
            .arg(dir.join("dataset"))
            .arg("--out")
            .arg(&refit)
            .output()
            .unwrap(),
    );
    assert_eq!(
        std::fs::read_to_string(refit.join("detector.json")).unwrap(),
        std::fs::read_to_string(det.join("detector.json")).unwrap(),
        "fitting is deterministic"
    );

    // A rerun finds every record and runs nothing.
    let text = assert_ok_log(&safecast(&["campaign", cfg, "--no-experiment"], &dir));
    assert!(text.contains("(0 to run now"), "{text}");
    assert_eq!(labels(&dir), rollouts);

    // Two shards and a merge give the same episodes as one run.
    let sharded = tmp.path().join("sharded");
    for shard in ["0/2", "1/2"] {
        let text = assert_ok(&safecast(
            &["campaign", cfg, "--shard", shard, "--no-experiment"],
            &sharded,
        ));
        assert!(text.contains(&format!("shard {shard} done")), "{text}");
    }
    let text = assert_ok_log(&safecast(&["campaign", cfg, "--no-experiment"], &sharded));
    assert!(text.contains("(0 to run now"), "{text}");
    assert_eq!(labels(&sharded), rollouts);
    assert_eq!(
        std::fs::read_to_string(sharded.join("rejection.jsonl")).unwrap(),
        rejection,
        "rejection is a function of the records"
    );
}

#[test]
fn bad_campaigns_are_refused_with_the_file_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, CONFIG.replace("seeds = 1", "seeds = 1\nsedes = 2")).unwrap();
    let out = safecast(&["campaign", bad.to_str().unwrap()], &tmp.path().join("a"));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("sedes"), "{err}");

    std::fs::write(
        &bad,
        CONFIG.replace("cal_inits = \"4..5\"", "cal_inits = \"3..5\""),
    )
    .unwrap();
    let out = safecast(&["campaign", bad.to_str().unwrap()], &tmp.path().join("b"));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("source.cal_inits"), "{err}");

    std::fs::write(
        &bad,
        CONFIG.replace("\"passive\"", "\"no_such_perturbation\""),
    )
    .unwrap();
    let out = safecast(&["campaign", bad.to_str().unwrap()], &tmp.path().join("c"));
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no_such_perturbation"), "{err}");

    // A directory made by one campaign is not resumed by another.
    let dir = tmp.path().join("d");
    let good = tmp.path().join("good.toml");
    std::fs::write(
        &good,
        CONFIG.replace("inits = \"40..41\"", "inits = \"40\""),
    )
    .unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("campaign.toml"),
        CONFIG.replace("tasks = \"0\"", "tasks = \"1\""),
    )
    .unwrap();
    let out = safecast(&["campaign", good.to_str().unwrap()], &dir);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("campaign.toml") && err.contains("different campaign"),
        "{err}"
    );
}

/// Hardening class 6: a resume reuses a record only if it is the job's own (id, task, init,
/// split, policy) and was made under the perturbation file as it is now.
#[test]
fn a_resume_refuses_foreign_records_and_edited_perturbations() {
    let tmp = tempfile::tempdir().unwrap();
    let perts = tmp.path().join("perturbations");
    common::copy_tree(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("perturbations"),
        &perts,
    );
    let cfg = tmp.path().join("small.toml");
    let small = CONFIG
        .replace("train_inits = \"0..3\"", "train_inits = \"0..1\"")
        .replace("cal_inits = \"4..5\"", "cal_inits = \"2..3\"")
        .replace("[\"combined_lighting\", \"passive\"]", "[\"passive\"]")
        .replace("inits = \"6..7\"", "inits = \"6\"")
        .replace("[\"source\", \"camera_l2\"]", "[\"camera_l2\"]")
        .replace("inits = \"40..41\"", "inits = \"40\"");
    std::fs::write(&cfg, small).unwrap();
    let dir = tmp.path().join("run");
    let run = || {
        safecast(
            &[
                "campaign",
                cfg.to_str().unwrap(),
                "--no-experiment",
                "--perturbations",
                perts.to_str().unwrap(),
            ],
            &dir,
        )
    };
    assert_ok_log(&run());
    let rollouts = dir.join("rollouts");
    let before = labels(&dir);
    assert_eq!(before.len(), 6, "{before:?}");
    // The same files again: every record is reused.
    let out = run();
    assert_ok_log(&out);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("(0 to run now"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Another job's record under this job's name is refused, naming the file and the field,
    // and left as it was.
    let own = rollouts.join("src_train__t00__i01__source.mcap");
    let saved = std::fs::read(&own).unwrap();
    std::fs::copy(rollouts.join("src_train__t00__i00__source.mcap"), &own).unwrap();
    let copied = std::fs::read(&own).unwrap();
    let out = run();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("src_train__t00__i01__source.mcap")
            && err.contains("`id`")
            && err.contains("not this job's record"),
        "{err}"
    );
    assert_eq!(std::fs::read(&own).unwrap(), copied);
    std::fs::write(&own, saved).unwrap();
    assert_ok_log(&run());

    // Editing a perturbation file under the same id makes its records stale: refused, naming
    // the record and the id; removing them reruns them under the new content.
    let file = perts.join("shifts/camera_l2.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(text.contains("level = 2"), "{text}");
    std::fs::write(&file, text.replace("level = 2", "level = 3")).unwrap();
    let out = run();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    let stale = "eval__t00__i40__camera_l2.mcap";
    assert!(
        err.contains(stale) && err.contains("`camera_l2`") && err.contains("edited"),
        "{err}"
    );
    std::fs::remove_file(rollouts.join(stale)).unwrap();
    let out = run();
    assert_ok_log(&out);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("(1 to run now"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let after = labels(&dir);
    assert_eq!(after.len(), 6);
    // The source and contrast records were reused untouched.
    for (name, label) in &before {
        if !name.contains("camera_l2") {
            assert_eq!(after.get(name), Some(label), "{name}");
        }
    }
}
