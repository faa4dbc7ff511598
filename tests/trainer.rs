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
    assert_eq!(rows.len(), 4 * 2 * 15);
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
    ] {
        assert!(report.join(f).exists(), "missing {f}");
    }
    let stats = std::fs::read_to_string(report.join("stats.csv")).unwrap();
    assert_eq!(stats.lines().count(), 1 + 3 * 2, "{stats}");
    for plot in ["f1_vs_alpha", "roc_vs_alpha", "pr"] {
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
