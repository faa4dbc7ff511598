//! The runtime monitor in simulation: `safecast rollout|campaign --monitor DIR
//! [--stop-on-alarm]` through the real binary, on MuJoCo scenes with `scripted-noise`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use safecast::dataset::{Dataset, Hidden, Label, RolloutData, Split};
use safecast::eval::experiment::ExperimentConfig;
use safecast::record::{self, RolloutRecord};

mod common;

use common::{assert_ok, safecast};

/// Steps per episode, as in LIBERO (the fixture's band covers every inference).
const STEPS: &str = "220";
/// Inits of the monitored rollouts: two the fixture calls successes, two failures.
const INITS: &str = "1..4";

fn policy_config(dir: &Path) -> PathBuf {
    let p = dir.join("p32.toml");
    std::fs::write(&p, "[policy]\nhidden_dim = 32\n").unwrap();
    p
}

/// `safecast rollout` of scripted-noise (D = 32, 32-px cameras) on task 0 for `steps` steps.
fn rollout(dir: &Path, inits: &str, steps: &str, out: &Path, extra: &[&str]) -> String {
    let o = safecast()
        .args(["rollout", "--policy", "scripted-noise", "--policy-config"])
        .arg(policy_config(dir))
        .args(["--task", "0", "--init", inits, "--max-steps", steps])
        .args(["--image-size", "32", "--jobs", "2", "--json", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert_ok(&o)
}

fn records(dir: &Path) -> BTreeMap<u32, RolloutRecord> {
    record::list_rollouts(dir)
        .unwrap()
        .iter()
        .map(|p| {
            let r = record::read_rollout(p).unwrap();
            (r.meta.init, r)
        })
        .collect()
}

/// A detector fitted on six recorded episodes, inits 3–5 labelled failures (the labels are a
/// fixture's: all that matters is that some episodes alarm and some do not).
fn fixture(dir: &Path) -> PathBuf {
    let fix = dir.join("fixture");
    rollout(dir, "0..5", STEPS, &fix, &[]);
    let mut ds = Dataset::new();
    for (init, rec) in records(&fix) {
        let data: Vec<f32> = rec
            .hidden
            .iter()
            .flat_map(|h| h.hidden.data.clone())
            .collect();
        let failure = init >= 3;
        let row = |split, id: String| RolloutData {
            id,
            // The record's own task, so the detector's matched horizon has its cut-off.
            task: rec.meta.task.clone(),
            label: if failure {
                Label::Failure
            } else {
                Label::Success
            },
            split,
            condition: "source".into(),
            hidden: Hidden::Steps {
                steps: rec.hidden.len(),
                dim: 32,
                data: data.clone(),
            },
            ee_pos_m: None,
            actions: None,
        };
        ds.push(row(Split::SrcTrain, format!("train{init}")))
            .unwrap();
        if !failure {
            ds.push(row(Split::SrcCal, format!("cal{init}"))).unwrap();
        }
    }
    let mut cfg = ExperimentConfig {
        seeds: 1,
        ..ExperimentConfig::default()
    };
    cfg.probe.hidden_units = 16;
    let plan = cfg.plan(None).unwrap();
    let det = safecast::detector::fit(&ds, &plan, "C1", 0, 0.1, |_| {}).unwrap();
    let out = dir.join("detector");
    det.save(&out).unwrap();
    out
}

fn summary(stdout: &str) -> serde_json::Value {
    let last = stdout.lines().last().unwrap();
    let j: serde_json::Value = serde_json::from_str(last).unwrap();
    assert_eq!(j["summary"], true);
    j
}

/// One fixture (a few seconds of simulation), then `rollout` and `campaign` under it.
#[test]
fn monitor_in_simulation() {
    let tmp = tempfile::tempdir().unwrap();
    let det = fixture(tmp.path());
    rollout_monitor_observes_and_stops(tmp.path(), &det);
    campaign_monitor_summary(tmp.path(), &det);
}

/// Observing: each record holds the monitor's scores and alarm, equal to `detector score` on
/// the same records. Stopping: the alarmed episodes end `stopped` at the alarm, as the first
/// steps of the observed ones, and count as neither success nor failure anywhere.
fn rollout_monitor_observes_and_stops(tmp: &Path, det: &Path) {
    let det_arg = det.to_str().unwrap();
    let seen_dir = tmp.join("observed");
    let seen_out = rollout(tmp, INITS, STEPS, &seen_dir, &["--monitor", det_arg]);
    let seen = records(&seen_dir);
    assert_eq!(seen.len(), 4);
    let scored = assert_ok(
        &safecast()
            .args(["detector", "score", "--json", "--detector", det_arg])
            .arg(&seen_dir)
            .output()
            .unwrap(),
    );
    let mut batch_alarm = BTreeMap::new();
    for line in scored.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        if let Some(id) = v["id"].as_str() {
            batch_alarm.insert(id.to_string(), v["alarm_step"].as_u64());
        }
    }
    let mut alarmed = 0;
    for r in seen.values() {
        let m = r.meta.monitor.as_ref().expect("monitor metadata");
        assert_eq!(m.detector, det_arg);
        assert!(!m.stop_on_alarm);
        assert_eq!(
            r.monitor_scores.len(),
            r.hidden.len(),
            "one score per inference"
        );
        for (s, h) in r.monitor_scores.iter().zip(&r.hidden) {
            assert_eq!((s.step, s.inference), (h.step, h.inference));
        }
        let first = r.monitor_scores.iter().position(|s| s.alarm);
        assert_eq!(m.alarm_inference.map(|i| i as usize), first);
        assert_eq!(
            batch_alarm[&r.meta.id],
            m.alarm_inference.map(u64::from),
            "{}: online alarm vs detector score",
            r.meta.id
        );
        if let Some(i) = m.alarm_inference {
            alarmed += 1;
            assert_eq!(m.alarm_control_step, Some(r.hidden[i as usize].step));
            assert_eq!(m.goal_at_alarm, Some(false));
        }
    }
    assert!(alarmed > 0 && alarmed < 4, "{alarmed} of 4 alarmed");
    let s = summary(&seen_out);
    assert_eq!(
        s["monitor"]["successes_interrupted"].as_u64().unwrap()
            + s["monitor"]["failures_caught"].as_u64().unwrap(),
        alarmed
    );

    let stop_dir = tmp.join("stopped");
    let stop_out = rollout(
        tmp,
        INITS,
        STEPS,
        &stop_dir,
        &["--monitor", det_arg, "--stop-on-alarm"],
    );
    let stopped = records(&stop_dir);
    for (init, r) in &stopped {
        let full = &seen[init];
        let m = r.meta.monitor.as_ref().unwrap();
        let fm = full.meta.monitor.as_ref().unwrap();
        assert_eq!(m.alarm_inference, fm.alarm_inference, "init {init}");
        match fm.alarm_control_step {
            None => {
                assert_eq!(r.meta.label, full.meta.label);
                assert_eq!(r.steps, full.steps);
            }
            Some(t) => {
                assert_eq!(r.meta.label, record::Label::Stopped, "init {init}");
                assert_eq!(r.meta.steps, t);
                assert_eq!(
                    r.steps[..],
                    full.steps[..t as usize],
                    "a prefix of the full episode"
                );
                assert!(r.hidden.iter().all(|h| h.step <= t));
                assert_eq!(
                    r.hidden.last().unwrap().step,
                    t,
                    "the alarming inference is kept"
                );
                assert_eq!(
                    r.monitor_scores.len(),
                    fm.alarm_inference.unwrap() as usize + 1
                );
                assert_eq!(m.unstopped_label, Some(full.meta.label));
                assert_eq!(m.unstopped_steps, Some(full.meta.steps));
                assert_eq!(m.goal_at_alarm, Some(false));
                assert!(r.meta.termination.starts_with("stopped"));
            }
        }
    }
    let s = summary(&stop_out);
    assert_eq!(s["stopped"], alarmed);
    let judged = s["success"].as_u64().unwrap() + s["failure"].as_u64().unwrap();
    assert_eq!(judged + alarmed, 4, "stopped counts as neither: {s}");
    assert_eq!(s["monitor"]["stopped"], alarmed);

    // Nothing downstream counts a stopped episode.
    let scored = assert_ok(
        &safecast()
            .args(["detector", "score", "--json", "--detector", det_arg])
            .arg(&stop_dir)
            .output()
            .unwrap(),
    );
    let last = summary(&scored);
    assert_eq!(last["stopped_skipped"], alarmed);
    assert_eq!(last["rollouts"].as_u64().unwrap() + alarmed, 4);
    let ds_dir = tmp.join("ds");
    let text = assert_ok(
        &safecast()
            .args(["import", "mcap"])
            .arg(&stop_dir)
            .arg("--out")
            .arg(&ds_dir)
            .output()
            .unwrap(),
    );
    assert!(text.contains(&format!("{alarmed} stopped")), "{text}");
    assert_eq!(Dataset::read(&ds_dir).unwrap().len() as u64 + alarmed, 4);

    // A monitor needs hidden states; --stop-on-alarm needs a monitor.
    let o = safecast()
        .args([
            "rollout",
            "--policy",
            "scripted",
            "--task",
            "0",
            "--monitor",
            det_arg,
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no hidden states"));
    let o = safecast()
        .args(["rollout", "--task", "0", "--stop-on-alarm"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

const CAMPAIGN: &str = r#"
policy = "scripted-noise"
tasks = "0"
seeds = 1
image_size = 32

[source]
train_inits = "4..5"
cal_inits = "0..1"

[contrast]
perturbations = ["passive"]
inits = "2"
budget_success = 2
budget_failure = 2
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source"]
inits = "2..3"
"#;

/// A campaign under `--monitor --stop-on-alarm`: stopped rollouts are counted apart, kept out
/// of the rejection and the dataset, and the summary's monitor counts match the records.
fn campaign_monitor_summary(tmp: &Path, det: &Path) {
    let cfg = tmp.join("c.toml");
    std::fs::write(&cfg, CAMPAIGN).unwrap();
    let out = tmp.join("run");
    let run = |extra: &[&str]| {
        safecast()
            .arg("campaign")
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .arg("--policy-config")
            .arg(policy_config(tmp))
            .args(["--jobs", "2", "--no-experiment", "--monitor"])
            .arg(det)
            .args(extra)
            .output()
            .unwrap()
    };
    let text = assert_ok(&run(&["--stop-on-alarm"]));
    assert!(text.contains("failures caught before they ended"), "{text}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let recs: Vec<RolloutRecord> = record::list_rollouts(&out.join("rollouts"))
        .unwrap()
        .iter()
        .map(|p| record::read_rollout(p).unwrap())
        .collect();
    assert_eq!(recs.len(), 7);
    let stopped: Vec<&RolloutRecord> = recs
        .iter()
        .filter(|r| r.meta.label == record::Label::Stopped)
        .collect();
    assert!(
        !stopped.is_empty(),
        "the fixture detector alarms on inits 3-5"
    );
    let m = &summary["monitor"];
    assert_eq!(m["stopped"], stopped.len());
    assert_eq!(m["stop_on_alarm"], true);
    // scripted-noise never reaches the goal: every stopped episode would have failed.
    let caught = stopped
        .iter()
        .filter(|r| {
            r.meta.monitor.as_ref().unwrap().unstopped_label == Some(record::Label::Failure)
        })
        .count();
    assert_eq!(m["failures_caught"], caught);
    assert_eq!(m["failures"], recs.len());
    assert_eq!(m["successes_interrupted"], 0);
    let mut leads: Vec<f64> = stopped
        .iter()
        .map(|r| {
            let mm = r.meta.monitor.as_ref().unwrap();
            f64::from(mm.unstopped_steps.unwrap() - mm.alarm_control_step.unwrap())
        })
        .collect();
    leads.sort_by(f64::total_cmp);
    let n = leads.len();
    let median = if n % 2 == 1 {
        leads[n / 2]
    } else {
        (leads[n / 2 - 1] + leads[n / 2]) / 2.0
    };
    assert_eq!(m["median_lead_steps"].as_f64(), Some(median));
    let mut total_stopped = 0;
    for (_, c) in summary["stages"].as_object().unwrap() {
        total_stopped += c["stopped"].as_u64().unwrap();
        let judged = c["success"].as_u64().unwrap() + c["failure"].as_u64().unwrap();
        if judged == 0 {
            assert!(c["success_rate"].is_null(), "{c}");
        }
    }
    assert_eq!(total_stopped as usize, stopped.len());
    // Stopped contrast candidates are never offered to rejection; stopped rows never reach
    // the dataset.
    let rejection = std::fs::read_to_string(out.join("rejection.jsonl")).unwrap();
    for r in &stopped {
        assert!(!rejection.contains(&r.meta.id), "{}", r.meta.id);
    }
    let ds = Dataset::read(&out.join("dataset")).unwrap();
    assert!(
        ds.rollouts()
            .iter()
            .all(|row| !stopped.iter().any(|s| s.meta.id == row.id))
    );
    // Resuming under another monitor setting is refused; under the same one, nothing reruns.
    let o = run(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("stop_on_alarm true"));
    let o = run(&["--stop-on-alarm"]);
    assert_ok(&o);
    let text = String::from_utf8_lossy(&o.stderr);
    assert!(text.contains("(0 to run now"), "{text}");
}
