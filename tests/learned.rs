//! The embedded learned policy through the real binary: the shipped weights drive rollouts
//! in process and over the openpi websocket (`safecast serve --policy learned`) with the same
//! actions, labels and hidden states; and `safecast demos` → `safecast policy train` →
//! `--policy learned:DIR` works end to end.

use std::path::Path;
use std::process::Command;

use safecast::record::{RolloutRecord, list_rollouts, read_rollout};

mod common;

use common::{assert_ok, safecast};

fn records(dir: &Path) -> Vec<RolloutRecord> {
    list_rollouts(dir)
        .unwrap()
        .iter()
        .map(|p| read_rollout(p).unwrap())
        .collect()
}

fn rollout(policy: &str, out: &Path, tasks: &str, inits: &str, max_steps: &str) -> String {
    let o = safecast()
        .args(["rollout", "--policy", policy, "--json", "--out"])
        .arg(out)
        .args(["--task", tasks, "--init", inits, "--max-steps", max_steps])
        .args(["--image-size", "128", "--jobs", "1"])
        .output()
        .unwrap();
    assert_ok(&o)
}

/// Runs the same episodes in process and through `safecast serve --policy learned`, and
/// checks that they are bit-identical: labels, steps, actions, poses and hidden states.
fn same_over_the_websocket(tasks: &str, inits: &str, max_steps: &str) -> Vec<RolloutRecord> {
    let dir = tempfile::tempdir().unwrap();
    let (local, remote) = (dir.path().join("local"), dir.path().join("ws"));
    rollout("learned", &local, tasks, inits, max_steps);
    let mut cmd = safecast();
    cmd.args(["serve", "--policy", "learned", "--port", "0"]);
    let server = common::start(cmd);
    rollout(&server.url, &remote, tasks, inits, max_steps);
    let (a, b) = (records(&local), records(&remote));
    assert!(!a.is_empty());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.meta.label, y.meta.label);
        assert_eq!(x.meta.steps, y.meta.steps);
        assert_eq!(x.meta.policy_metadata["policy"], "learned");
        assert_eq!(y.meta.policy_metadata["policy"], "learned");
        // msgpack carries u8 images and f32 arrays exactly: bit-identical episodes.
        assert_eq!(x.steps.len(), y.steps.len());
        for (s, t) in x.steps.iter().zip(&y.steps) {
            assert_eq!(s.action, t.action);
            assert_eq!(s.ee_pos_m, t.ee_pos_m);
        }
        assert_eq!(x.hidden.len(), y.hidden.len());
        for (h, g) in x.hidden.iter().zip(&y.hidden) {
            assert_eq!(h.hidden.shape, vec![512]);
            assert_eq!(h.hidden.data, g.hidden.data);
        }
    }
    a
}

#[test]
fn shipped_weights_give_the_same_episodes_in_process_and_over_the_websocket() {
    let a = same_over_the_websocket("0,7", "3", "40");
    assert_eq!(a.len(), 2);
    for x in &a {
        // The learned policy asks to replan every 5 steps with temporal ensembling (its
        // metadata's `replan_every` and `temporal_ensemble`); the websocket client honours
        // both from the server's metadata frame, and the episodes above came out the same.
        assert_eq!(x.hidden.len(), 8, "an inference every 5 steps");
        assert_eq!(x.meta.policy_metadata["replan_every"], 5);
        let m = x.meta.policy_metadata["temporal_ensemble"]
            .as_f64()
            .unwrap();
        assert!((m - 0.01).abs() < 1e-6, "temporal_ensemble {m}");
        // The policy acts: the hand moves.
        let (p0, p1) = (x.steps[0].ee_pos_m, x.steps[39].ee_pos_m);
        let moved: f64 = (0..3).map(|k| (p0[k] - p1[k]).abs()).sum();
        assert!(moved > 0.02, "the hand moved {moved} m");
    }
    // Two tasks, two prompts: different hidden states at the same first step.
    assert_ne!(a[0].hidden[1].hidden.data, a[1].hidden[1].hidden.data);
}

#[test]
fn ensembling_changes_the_actions_only_where_chunks_overlap() {
    // Replanning every 5 steps with 10-action chunks, steps 0–4 are covered by one chunk and
    // every later step by two: `--ensemble off` must agree on the first five actions only.
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let o = safecast()
            .args(["rollout", "--policy", "learned", "--json", "--out"])
            .arg(&out)
            .args(["--task", "0", "--init", "40", "--max-steps", "12"])
            .args(["--image-size", "128", "--jobs", "1"])
            .args(extra)
            .output()
            .unwrap();
        assert_ok(&o);
        records(&out).remove(0)
    };
    let ensembled = run("ensembled", &[]);
    let plain = run("plain", &["--ensemble", "off"]);
    let actions = |r: &RolloutRecord| r.steps.iter().map(|s| s.action).collect::<Vec<_>>();
    let (a, b) = (actions(&ensembled), actions(&plain));
    assert_eq!(a.len(), 12);
    assert_eq!(a[..5], b[..5], "one chunk covers steps 0-4");
    assert_ne!(a[5], b[5], "two chunks cover step 5");

    let o = safecast()
        .args(["rollout", "--policy", "learned", "--ensemble", "sometimes"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--ensemble") && err.contains("sometimes"),
        "{err}"
    );
}

/// Whole episodes of every task (`cargo test --release --test learned -- --ignored`; about
/// 2 minutes): the labels and every action agree over RPC, successes and failures alike.
#[test]
#[ignore]
fn whole_episodes_of_every_task_are_the_same_over_the_websocket() {
    let a = same_over_the_websocket("all", "45,46", "220");
    assert_eq!(a.len(), 20);
    let successes = a
        .iter()
        .filter(|r| r.meta.label == safecast::record::Label::Success)
        .count();
    eprintln!(
        "{successes} of {} episodes succeeded, all identical over RPC",
        a.len()
    );
}

#[test]
fn demos_train_and_run_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let demos = dir.path().join("demos");
    let o = safecast()
        .args([
            "demos",
            "--task",
            "0",
            "--inits",
            "0..1",
            "--image-size",
            "64",
            "--jobs",
            "1",
        ])
        .arg("--out")
        .arg(&demos)
        .output()
        .unwrap();
    assert_ok(&o);
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(
        &cfg,
        "[train]\nepochs = 2\nbatch_size = 32\nval_every = 0\n\n\
         [net]\nimage_px = 32\ntoken_dim = 32\ntoken_mlp_dim = 32\nkeypoints = 8\n\
         prompt_buckets = 128\nhidden_dim = 64\n",
    )
    .unwrap();
    let model = dir.path().join("model");
    let train = |extra: &[&str]| -> std::process::Output {
        safecast()
            .args(["policy", "train"])
            .arg(&cfg)
            .arg("--demos")
            .arg(&demos)
            .arg("--out")
            .arg(&model)
            .args(["--quiet"])
            .args(extra)
            .output()
            .unwrap()
    };
    let text = assert_ok(&train(&[]));
    assert!(text.contains("trained 2 epochs"), "{text}");
    for f in [
        "model.safetensors",
        "card.json",
        "loss.png",
        "checkpoint.safetensors",
    ] {
        assert!(model.join(f).is_file(), "{f} missing");
    }
    // A rerun resumes: nothing left to train.
    let text = assert_ok(&train(&[]));
    assert!(text.contains("(2 resumed)"), "{text}");
    // A different config in the same directory is refused with the file named.
    let o = train(&["--seed", "7"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("train_state.json"));
    // The trained weights drive a rollout.
    let policy = format!("learned:{}", model.display());
    let out = dir.path().join("rollouts");
    let o = safecast()
        .args([
            "rollout",
            "--policy",
            &policy,
            "--task",
            "0",
            "--init",
            "0",
            "--max-steps",
            "10",
        ])
        .args(["--image-size", "64", "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_ok(&o);
    let r = records(&out);
    assert_eq!(r.len(), 1);
    assert_eq!(r[0].hidden[0].hidden.shape, vec![64]);
    // Bad model directories and configs are clear errors, not panics.
    let o = safecast()
        .args([
            "rollout",
            "--policy",
            "learned:/nonexistent/model",
            "--task",
            "0",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/model"));
    std::fs::write(&cfg, "[train]\nepochs = 0\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_safecast"))
        .args(["policy", "train"])
        .arg(&cfg)
        .arg("--demos")
        .arg(&demos)
        .arg("--out")
        .arg(dir.path().join("m2"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("train.epochs"));
}
