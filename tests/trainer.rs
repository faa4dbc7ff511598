//! End-to-end: synthetic npz → `import npz` → `experiment` → report files.

use std::path::Path;
use std::process::Command;

fn safecast(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_safecast"))
        .args(args)
        .output()
        .expect("run safecast")
}

fn ok(args: &[&str]) -> String {
    let out = safecast(args);
    assert!(
        out.status.success(),
        "safecast {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn npz_import_experiment_report() {
    let tmp = tempfile::tempdir().unwrap();
    let npz = tmp.path().join("npz");
    let ds = tmp.path().join("ds");
    let report = tmp.path().join("report");
    ok(&[
        "import",
        "synthetic",
        "--preset",
        "demo",
        "--seed",
        "5",
        "--npz",
        "--out",
        p(&npz),
    ]);
    assert!(npz.join("index.jsonl").exists());
    let msg = ok(&["import", "npz", p(&npz), "--out", p(&ds)]);
    assert!(msg.contains("imported 755 rollouts"), "{msg}");
    let cfg = tmp.path().join("exp.toml");
    std::fs::write(
        &cfg,
        "seeds = 2\n[probe]\nhidden_units = 16\nmax_epochs = 12\npatience = 4\n",
    )
    .unwrap();
    let stdout = ok(&[
        "experiment",
        p(&cfg),
        "--data",
        p(&ds),
        "--out",
        p(&report),
        "--quiet",
        "--latex",
    ]);
    assert!(stdout.contains("| C4 |"), "{stdout}");

    let metrics = std::fs::read_to_string(report.join("metrics.csv")).unwrap();
    let mut lines = metrics.lines();
    assert_eq!(
        lines.next().unwrap(),
        "config,seed,alpha,tp,fp,tn,fn,tpr,fpr,precision,f1,bal_acc,det_time"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // C1–C4 and the clock baseline, 2 seeds, 15 α.
    assert_eq!(rows.len(), 5 * 2 * 15);
    for r in &rows {
        let (tp, fp, tn, fn_): (usize, usize, usize, usize) = (
            r[3].parse().unwrap(),
            r[4].parse().unwrap(),
            r[5].parse().unwrap(),
            r[6].parse().unwrap(),
        );
        // The demo evaluation set has 360 rollouts, 120 of them failures.
        assert_eq!((tp + fn_, fp + tn), (120, 240));
        let f1: f64 = r[10].parse().unwrap();
        assert!((0.0..=1.0).contains(&f1));
    }
    let summary = std::fs::read_to_string(report.join("summary.md")).unwrap();
    for name in [
        "Always guess failure",
        "| C1 |",
        "| C2 |",
        "| C3 |",
        "| C4 |",
        "| Clock |",
        "Horizon: matched",
        "Progress ρ",
    ] {
        assert!(summary.contains(name), "{summary}");
    }
    // Always guess failure: F1 = 2p/(1+p) with p = 1/3 → 0.5, α-sweep ROC-AUC 0.
    assert!(
        summary.contains("| Always guess failure | 0.5000 ± 0.0000 | 0.0000 ± 0.0000"),
        "{summary}"
    );
    for f in [
        "summary.csv",
        "summary.tex",
        "f1_by_alpha.md",
        "f1_by_alpha.csv",
        "roc_by_alpha.md",
        "roc_by_alpha.csv",
        "stats.md",
        "stats.csv",
        "probes.csv",
        "config.toml",
        "horizon.json",
        "summary_episode.md",
        "early_warning.csv",
    ] {
        assert!(report.join(f).exists(), "missing {f}");
    }
    let stats = std::fs::read_to_string(report.join("stats.csv")).unwrap();
    assert_eq!(stats.lines().count(), 1 + 3 * 2, "{stats}");
    for plot in ["f1_vs_alpha", "roc_vs_alpha", "pr", "early_warning"] {
        let png = std::fs::read(report.join(format!("{plot}.png"))).unwrap();
        assert_eq!(&png[..4], b"\x89PNG");
        let svg = std::fs::read_to_string(report.join(format!("{plot}.svg"))).unwrap();
        assert!(svg.contains("<svg"));
    }
    let probes = std::fs::read_to_string(report.join("probes.csv")).unwrap();
    // Two training sets (source, source+contrast) × 2 seeds.
    assert_eq!(probes.lines().count(), 1 + 4, "{probes}");
}

#[test]
fn bad_inputs_exit_2_with_named_field() {
    let tmp = tempfile::tempdir().unwrap();
    let npz = tmp.path().join("npz");
    ok(&[
        "import",
        "synthetic",
        "--preset",
        "demo",
        "--npz",
        "--out",
        p(&npz),
    ]);
    let index = std::fs::read_to_string(npz.join("index.jsonl")).unwrap();
    let broken = index.replacen("\"split\":\"src_train\"", "\"split\":\"training\"", 1);
    std::fs::write(npz.join("index.jsonl"), broken).unwrap();
    let out = safecast(&["import", "npz", p(&npz), "--out", p(&tmp.path().join("ds"))]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("`split`") && err.contains("training"), "{err}");

    let cfg = tmp.path().join("bad.toml");
    std::fs::write(&cfg, "seeds = 2\n[probe]\nhiden_units = 3\n").unwrap();
    let out = safecast(&[
        "experiment",
        p(&cfg),
        "--data",
        p(&npz),
        "--out",
        p(&tmp.path().join("r")),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("hiden_units"), "{err}");
}

/// The rows of a report's CSV as (first column → the other columns).
fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// Runs `import synthetic --preset P --npz`, `import npz` and `experiment` on it.
fn preset_report(tmp: &Path, preset: &str, seeds: &str) -> std::path::PathBuf {
    let npz = tmp.join(format!("{preset}-npz"));
    let ds = tmp.join(format!("{preset}-ds"));
    let report = tmp.join(format!("{preset}-report"));
    ok(&[
        "import",
        "synthetic",
        "--preset",
        preset,
        "--seed",
        "7",
        "--npz",
        "--out",
        p(&npz),
    ]);
    ok(&["import", "npz", p(&npz), "--out", p(&ds)]);
    let cfg = tmp.join(format!("{preset}.toml"));
    std::fs::write(
        &cfg,
        "[probe]\nhidden_units = 16\nmax_epochs = 30\npatience = 6\n",
    )
    .unwrap();
    ok(&[
        "experiment",
        p(&cfg),
        "--data",
        p(&ds),
        "--out",
        p(&report),
        "--seeds",
        seeds,
        "-q",
    ]);
    report
}

/// Mean over seeds and α of TPR − FPR for `config`, from `metrics.csv`.
fn mean_gap(report: &Path, config: &str) -> f64 {
    let v: Vec<f64> = csv_rows(&report.join("metrics.csv"))
        .iter()
        .filter(|r| r[0] == config)
        .map(|r| r[7].parse::<f64>().unwrap() - r[8].parse::<f64>().unwrap())
        .collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// Hidden states with no information, failures running longer (as to a step cap): through
/// `import npz` and `experiment`, the matched horizon gives C1 nothing to find, and the Clock
/// row shows what whole episodes would have reported.
#[test]
fn no_information_data_detects_nothing_at_the_matched_horizon() {
    let tmp = tempfile::tempdir().unwrap();
    let report = preset_report(tmp.path(), "no-signal", "3");
    let summary = csv_rows(&report.join("summary.csv"));
    let row = |name: &str| {
        summary
            .iter()
            .find(|r| r[0] == name)
            .unwrap_or_else(|| panic!("no {name} row in summary.csv: {summary:?}"))
            .clone()
    };
    let c1_auc: f64 = row("C1")[6].parse().unwrap();
    assert!(c1_auc <= 0.60, "C1 threshold-sweep ROC-AUC {c1_auc}");
    let clock_auc: f64 = row("Clock")[6].parse().unwrap();
    assert!(
        clock_auc <= 0.60,
        "Clock threshold-sweep ROC-AUC {clock_auc}"
    );
    let gap = mean_gap(&report, "C1");
    assert!(gap <= 0.10, "C1 mean TPR − FPR over the α grid {gap}");
    // The whole-episode table, labelled as such, is where the clock is perfect.
    let episode = csv_rows(&report.join("summary_episode.csv"));
    let clock_episode: f64 = episode.iter().find(|r| r[0] == "Clock").unwrap()[6]
        .parse()
        .unwrap();
    assert_eq!(clock_episode, 1.0);
    let md = std::fs::read_to_string(report.join("summary_episode.md")).unwrap();
    assert!(
        md.contains("Whole-episode figures, not the headline"),
        "{md}"
    );
    let horizon = std::fs::read_to_string(report.join("horizon.json")).unwrap();
    assert!(horizon.contains("\"mode\": \"matched\""), "{horizon}");
}

/// A failure direction that grows after an onset: C1 still detects at the matched horizon.
#[test]
fn real_signal_is_still_detected_at_the_matched_horizon() {
    let tmp = tempfile::tempdir().unwrap();
    let report = preset_report(tmp.path(), "onset", "2");
    let tpr: Vec<f64> = csv_rows(&report.join("metrics.csv"))
        .iter()
        .filter(|r| r[0] == "C1" && r[2] == "0.3")
        .map(|r| r[7].parse().unwrap())
        .collect();
    assert_eq!(tpr.len(), 2);
    let mean = tpr.iter().sum::<f64>() / tpr.len() as f64;
    assert!(mean >= 0.7, "C1 TPR at α = 0.3: {tpr:?}");
    let early = csv_rows(&report.join("early_warning.csv"));
    assert!(early.iter().any(|r| r[0] == "Clock"), "{early:?}");
}
