//! End-to-end: `safecast rollout` through the real binary.

mod common;

use common::safecast;

#[test]
fn rollout_json_reports_each_episode_and_a_summary() {
    let out = safecast()
        .args([
            "rollout", "--task", "0", "--init", "0..1", "--policy", "scripted", "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for (i, ep) in lines[..2].iter().enumerate() {
        assert_eq!(
            ep["task"],
            "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate"
        );
        assert_eq!(ep["init"], i);
        assert_eq!(ep["label"], "success");
        assert_eq!(ep["reason"], "goal_reached");
        assert!(ep["steps"].as_u64().unwrap() < 220);
    }
    assert_eq!(lines[2]["summary"], true);
    assert_eq!(lines[2]["episodes"], 2);
    assert_eq!(lines[2]["success_rate"], 1.0);
}

#[test]
fn tasks_are_named_by_index_or_name() {
    let by_name = safecast()
        .args([
            "rollout",
            "--task",
            "pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate",
            "--init",
            "4",
            "--json",
            "--max-steps",
            "3",
        ])
        .output()
        .unwrap();
    let by_index = safecast()
        .args([
            "rollout",
            "--task",
            "7",
            "--init",
            "4",
            "--json",
            "--max-steps",
            "3",
        ])
        .output()
        .unwrap();
    assert!(by_name.status.success());
    let first = |o: &std::process::Output| -> serde_json::Value {
        serde_json::from_str(String::from_utf8_lossy(&o.stdout).lines().next().unwrap()).unwrap()
    };
    let (a, b) = (first(&by_name), first(&by_index));
    assert_eq!(a["task_index"], 7);
    assert_eq!(a["seed"], b["seed"]);
    assert_eq!(a["label"], "failure");
}

#[test]
fn bad_selections_fail_with_exit_code_2() {
    for args in [
        ["rollout", "--task", "no_such_task", "--init", "0"],
        ["rollout", "--task", "0", "--init", "50"],
        ["rollout", "--task", "0", "--init", "3..1"],
    ] {
        let out = safecast().args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("error:"));
    }
}

#[test]
fn perturbed_rollouts_record_their_ids_and_prompts() {
    let dir = tempfile::tempdir().unwrap();
    let out = safecast()
        .args([
            "rollout",
            "--task",
            "0",
            "--init",
            "0",
            "--perturb",
            "combined_language",
            "--json",
        ])
        .args(["--max-steps", "3", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // One episode per pool member, then the summary.
    assert_eq!(lines.len(), 3);
    let mut seen = Vec::new();
    for ep in &lines[..2] {
        let file = ep["file"].as_str().unwrap();
        let rec = safecast::record::read_rollout(std::path::Path::new(file)).unwrap();
        assert_eq!(rec.meta.perturbation_ids.len(), 1);
        assert_ne!(
            rec.meta.prompt,
            "pick up the black bowl between the plate and the ramekin and place it on the plate"
        );
        let id = rec.meta.perturbation_ids[0].clone();
        assert_eq!(rec.meta.condition, format!("language/{id}"));
        seen.push(id);
    }
    seen.sort();
    assert_eq!(seen, vec!["neg_except".to_string(), "passive".to_string()]);
}
