//! `safecast campaign compare DIR…`: contrast strategies against each other at an equal
//! budget, over the search seeds (issue 24, `docs/adaptive.md`).
//!
//! Each directory is one finished campaign; its `campaign.toml` names the strategy and the
//! search seed. Per directory this reads the matched-horizon figures of `report/` (F1 and
//! α-sweep ROC-AUC from `summary.csv`, averaged over the trainer's seeds; the false-alarm rate
//! at α = 0.2 from `metrics.csv`) for the compared configuration (C4) under the directory's
//! strategy, and C1 and the clock once per seed. Arms are paired by search seed; every pair
//! of probe arms (the clock is shown, not tested) is t-tested on each metric,
//! Bonferroni-corrected over all those tests.
//! [`compare`] is pure; [`read_dir`] reads one directory.

use std::collections::BTreeMap;
use std::path::Path;

use crate::eval::stats::{PairedTest, bonferroni_significant, mean, paired_t_test, std_dev};

use super::{CampaignConfig, CampaignError};

/// The metrics compared, in table order.
pub const METRICS: [&str; 4] = ["f1", "roc_auc", "threshold_auc", "far_at_0.2"];

/// One arm's figures for one seed: metric name → value.
pub type Figures = BTreeMap<&'static str, f64>;

/// What one campaign directory contributes: its strategy and seed, the compared
/// configuration's figures, and the baselines' (C1, Clock).
#[derive(Debug, Clone, PartialEq)]
pub struct DirFigures {
    /// `adaptive`, `random`, or `fixed:<perturbations>`.
    pub strategy: String,
    /// The search seed (0 for a fixed set).
    pub seed: u64,
    /// The compared configuration's figures.
    pub config: Figures,
    /// Baseline name → figures (`C1`, `Clock`).
    pub baselines: BTreeMap<String, Figures>,
    /// A search's per-round (mean detector error, share of rollouts the detector got wrong)
    /// from `adaptive.jsonl`; empty for a fixed set.
    pub rounds: Vec<(f64, f64)>,
}

/// Per strategy, per round: the mean over seeds of the mean error and the wrong share.
pub fn rounds_by_strategy(dirs: &[DirFigures]) -> BTreeMap<String, Vec<(f64, f64)>> {
    let mut by: BTreeMap<String, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for d in dirs.iter().filter(|d| !d.rounds.is_empty()) {
        by.entry(d.strategy.clone())
            .or_default()
            .push(d.rounds.clone());
    }
    by.into_iter()
        .map(|(k, runs)| {
            let n = runs.iter().map(Vec::len).min().unwrap_or(0);
            let avg = (0..n)
                .map(|r| {
                    let e: Vec<f64> = runs.iter().map(|x| x[r].0).collect();
                    let w: Vec<f64> = runs.iter().map(|x| x[r].1).collect();
                    (mean(&e), mean(&w))
                })
                .collect();
            (k, avg)
        })
        .collect()
}

/// The per-round table of [`rounds_by_strategy`] as Markdown.
pub fn rounds_markdown(by: &BTreeMap<String, Vec<(f64, f64)>>) -> String {
    let mut s = String::from(
        "Detector error on each round's new rollouts (under that round's C4 detector), mean over seeds: mean error / share wrong (false alarm or miss).\n\n| strategy |",
    );
    let n = by.values().map(Vec::len).max().unwrap_or(0);
    for r in 0..n {
        s.push_str(&format!(" round {r} |"));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(n));
    s.push('\n');
    for (k, v) in by {
        s.push_str(&format!("| {k} |"));
        for (e, w) in v {
            s.push_str(&format!(" {e:.3} / {w:.3} |"));
        }
        s.push('\n');
    }
    s
}

/// Reads a search's per-round figures from `dir/adaptive.jsonl` (none when absent).
fn read_rounds(dir: &Path) -> Result<Vec<(f64, f64)>, CampaignError> {
    let path = dir.join("adaptive.jsonl");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|source| CampaignError::io("reading", &path, source))?;
    let mut by: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line)?;
        if let (Some(r), Some(e)) = (v["round"].as_u64(), v["error"].as_f64()) {
            by.entry(r).or_default().push(e);
        }
    }
    Ok(by
        .values()
        .map(|e| {
            let wrong = e.iter().filter(|&&x| x >= 1.0).count();
            (mean(e), wrong as f64 / e.len().max(1) as f64)
        })
        .collect())
}

/// One row of the comparison: an arm, its seeds and the mean ± sd of each metric.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmRow {
    /// `C4-adaptive`, `C4-random`, `C1`, `Clock`.
    pub arm: String,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Per metric, (mean, sd).
    pub stats: Vec<(f64, f64)>,
}

/// One seed-paired test.
#[derive(Debug, Clone, PartialEq)]
pub struct Test {
    /// `a − b`.
    pub a: String,
    /// The other arm.
    pub b: String,
    /// The metric.
    pub metric: &'static str,
    /// The test.
    pub test: PairedTest,
    /// Bonferroni-significant at 0.05 over all tests.
    pub significant: bool,
}

/// The arms' rows and every pairwise test.
pub fn compare(dirs: &[DirFigures], config: &str) -> (Vec<ArmRow>, Vec<Test>) {
    let mut arms: BTreeMap<String, BTreeMap<u64, Figures>> = BTreeMap::new();
    for d in dirs {
        arms.entry(format!("{config}-{}", d.strategy))
            .or_default()
            .insert(d.seed, d.config.clone());
        for (name, f) in &d.baselines {
            arms.entry(name.clone())
                .or_default()
                .entry(d.seed)
                .or_insert_with(|| f.clone());
        }
    }
    // The compared configuration's arms first, then C1, then the clock.
    let rank = |name: &str| match name {
        crate::eval::experiment::CLOCK => 2,
        "C1" => 1,
        _ => 0,
    };
    let mut names: Vec<&String> = arms.keys().collect();
    names.sort_by_key(|n| (rank(n), (*n).clone()));
    let rows: Vec<ArmRow> = names
        .iter()
        .map(|&arm| (arm, &arms[arm]))
        .map(|(arm, by_seed)| ArmRow {
            arm: arm.clone(),
            seeds: by_seed.keys().copied().collect(),
            stats: METRICS
                .iter()
                .map(|m| {
                    let v: Vec<f64> = by_seed.values().filter_map(|f| f.get(m).copied()).collect();
                    (mean(&v), std_dev(&v))
                })
                .collect(),
        })
        .collect();
    // The clock is shown beside the arms, not tested: every probe is compared with the others.
    let tested: Vec<&String> = names.iter().copied().filter(|n| rank(n) < 2).collect();
    let mut tests = Vec::new();
    for (i, a) in tested.iter().enumerate() {
        for b in &tested[i + 1..] {
            let seeds: Vec<u64> = arms[*a]
                .keys()
                .filter(|s| arms[*b].contains_key(s))
                .copied()
                .collect();
            for m in METRICS {
                let pick = |arm: &String| -> Vec<f64> {
                    seeds
                        .iter()
                        .filter_map(|s| arms[arm][s].get(m).copied())
                        .collect()
                };
                let (x, y) = (pick(a), pick(b));
                if x.len() != seeds.len() || y.len() != seeds.len() {
                    continue;
                }
                if let Some(test) = paired_t_test(&x, &y) {
                    tests.push(Test {
                        a: (*a).clone(),
                        b: (*b).clone(),
                        metric: m,
                        test,
                        significant: false,
                    });
                }
            }
        }
    }
    let n = tests.len();
    for t in &mut tests {
        t.significant = bonferroni_significant(t.test.p, n, 0.05);
    }
    (rows, tests)
}

/// The comparison as Markdown: the arms' table, then the tests.
pub fn markdown(rows: &[ArmRow], tests: &[Test]) -> String {
    let mut s = String::from(
        "Matched horizon; mean ± sd over the search seeds. FAR: false-alarm rate on the evaluation successes at α = 0.2.\n\n| arm | seeds | F1 | ROC-AUC (α sweep) | ROC-AUC (threshold sweep) | FAR at α = 0.2 |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!("| {} | {} |", r.arm, r.seeds.len()));
        for (m, sd) in &r.stats {
            s.push_str(&format!(" {m:.3} ± {sd:.3} |"));
        }
        s.push('\n');
    }
    s.push_str(&format!(
        "\nSeed-paired t-tests, Bonferroni over {} tests at 0.05:\n\n| a − b | metric | n | mean diff | t | p | significant |\n|---|---|---|---|---|---|---|\n",
        tests.len()
    ));
    for t in tests {
        s.push_str(&format!(
            "| {} − {} | {} | {} | {:+.4} | {:.2} | {:.2e} | {} |\n",
            t.a,
            t.b,
            t.metric,
            t.test.n,
            t.test.mean_diff,
            t.test.t,
            t.test.p,
            if t.significant { "yes" } else { "no" }
        ));
    }
    s
}

fn csv_rows(path: &Path) -> Result<Vec<BTreeMap<String, String>>, CampaignError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| CampaignError::io("reading", path, source))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    Ok(lines
        .map(|l| {
            header
                .iter()
                .map(|h| h.to_string())
                .zip(l.split(',').map(str::to_string))
                .collect()
        })
        .collect())
}

fn bad(path: &Path, what: String) -> CampaignError {
    CampaignError::io("reading", path, std::io::Error::other(what))
}

/// Reads one finished campaign directory: `config`'s figures and those of C1 and the clock.
pub fn read_dir(dir: &Path, config: &str) -> Result<DirFigures, CampaignError> {
    let cfg_path = dir.join("campaign.toml");
    let text = std::fs::read_to_string(&cfg_path)
        .map_err(|source| CampaignError::io("reading", &cfg_path, source))?;
    let cfg: CampaignConfig = toml::from_str(&text).map_err(|source| CampaignError::TomlRead {
        path: cfg_path.clone(),
        source,
    })?;
    let strategy = match cfg.contrast.strategy {
        super::adaptive::Strategy::Fixed => {
            format!("fixed:{}", cfg.contrast.perturbations.join("+"))
        }
        s => s.name().to_string(),
    };
    let summary_path = dir.join("report").join("summary.csv");
    let summary = csv_rows(&summary_path)?;
    let metrics_path = dir.join("report").join("metrics.csv");
    let metrics = csv_rows(&metrics_path)?;
    let figures = |name: &str| -> Result<Figures, CampaignError> {
        let row = summary
            .iter()
            .find(|r| r.get("method").map(String::as_str) == Some(name))
            .ok_or_else(|| bad(&summary_path, format!("no `{name}` row")))?;
        let num = |k: &str| -> Result<f64, CampaignError> {
            row.get(k)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| bad(&summary_path, format!("`{name}` has no number `{k}`")))
        };
        let far: Vec<f64> = metrics
            .iter()
            .filter(|r| {
                r.get("config").map(String::as_str) == Some(name)
                    && r.get("alpha")
                        .and_then(|a| a.parse::<f64>().ok())
                        .is_some_and(|a| (a - 0.2).abs() < 1e-9)
            })
            .filter_map(|r| r.get("fpr").and_then(|v| v.parse().ok()))
            .collect();
        let mut f = Figures::new();
        f.insert("f1", num("f1_mean")?);
        f.insert("roc_auc", num("roc_auc_mean")?);
        f.insert("threshold_auc", num("threshold_auc_mean")?);
        if !far.is_empty() {
            f.insert("far_at_0.2", mean(&far));
        }
        Ok(f)
    };
    let mut baselines = BTreeMap::new();
    for b in ["C1", crate::eval::experiment::CLOCK] {
        if b != config {
            baselines.insert(b.to_string(), figures(b)?);
        }
    }
    Ok(DirFigures {
        strategy,
        seed: cfg.contrast.seed.unwrap_or(0),
        config: figures(config)?,
        baselines,
        rounds: read_rounds(dir)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figs(f1: f64) -> Figures {
        METRICS
            .iter()
            .map(|&m| (m, if m == "f1" { f1 } else { 0.5 }))
            .collect()
    }

    #[test]
    fn arms_pair_by_seed_and_every_pair_is_tested_on_every_metric() {
        let dirs: Vec<DirFigures> = (0..5u64)
            .flat_map(|s| {
                let c1: BTreeMap<String, Figures> = [("C1".to_string(), figs(0.5))].into();
                [
                    DirFigures {
                        strategy: "adaptive".into(),
                        seed: s,
                        config: figs(0.7 + s as f64 * 0.01),
                        baselines: c1.clone(),
                        rounds: vec![(0.5, 0.2), (0.7, 0.4)],
                    },
                    DirFigures {
                        strategy: "random".into(),
                        seed: s,
                        config: figs(0.6 + s as f64 * 0.02),
                        baselines: c1,
                        rounds: vec![(0.5, 0.2), (0.4 + s as f64 * 0.01, 0.2)],
                    },
                ]
            })
            .collect();
        let (rows, tests) = compare(&dirs, "C4");
        let arms: Vec<&str> = rows.iter().map(|r| r.arm.as_str()).collect();
        assert_eq!(arms, ["C4-adaptive", "C4-random", "C1"]);
        assert!(rows.iter().all(|r| r.seeds.len() == 5));
        assert_eq!(tests.len(), 3 * METRICS.len());
        let t = tests
            .iter()
            .find(|t| t.a == "C4-adaptive" && t.b == "C4-random" && t.metric == "f1")
            .unwrap();
        assert!((t.test.mean_diff - 0.08).abs() < 1e-9, "{t:?}");
        assert!(t.significant);
        let same = tests.iter().find(|t| t.metric == "roc_auc").unwrap();
        assert_eq!(same.test.p, 1.0);
        assert!(!same.significant);
        assert!(markdown(&rows, &tests).contains("| C4-adaptive − C4-random | f1 | 5 |"));
        let by = rounds_by_strategy(&dirs);
        assert_eq!(by["adaptive"], vec![(0.5, 0.2), (0.7, 0.4)]);
        assert!((by["random"][1].0 - 0.42).abs() < 1e-12);
        assert!(rounds_markdown(&by).contains("| adaptive | 0.500 / 0.200 | 0.700 / 0.400 |"));
    }
}
