//! `safecast experiment [CONFIG.toml] --data DATASET --out DIR [--seeds N]`: train, calibrate, evaluate
//! and report.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::ProgressStyle;

use crate::cli::Outcome;
use crate::dataset::Dataset;
use crate::eval::experiment::{ExperimentConfig, Progress, run as run_experiment};

/// Arguments of `safecast experiment`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment TOML (defaults: SAFE-MLP, C1–C4, 30 seeds, the paper's α grid).
    pub config: Option<PathBuf>,
    /// Dataset directory (from `safecast import`).
    #[arg(long)]
    pub data: PathBuf,
    /// Report directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Number of seeds (overrides the config).
    #[arg(long, value_parser = super::value::seeds)]
    pub seeds: Option<usize>,
    /// Also write `summary.tex`.
    #[arg(long)]
    pub latex: bool,
    /// `matched` (SAFE's matched horizon, the default) or `episode` (whole episodes; reads
    /// their length); overrides the config's `[eval] horizon`.
    #[arg(long, value_parser = ["matched", "episode"])]
    pub horizon: Option<String>,
}

/// Applies a `--horizon` flag to an experiment config.
pub fn with_horizon(mut cfg: ExperimentConfig, horizon: Option<&str>) -> ExperimentConfig {
    match horizon {
        Some("episode") => cfg.eval.horizon = crate::eval::horizon::HorizonMode::Episode,
        Some("matched") => cfg.eval.horizon = crate::eval::horizon::HorizonMode::Matched,
        _ => {}
    }
    cfg
}

/// A progress bar over probes, showing the current epoch (hidden under `-q`).
pub fn progress_bar() -> impl FnMut(Progress) {
    let bar = super::log::bar(0);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} probes {pos}/{len} {bar:30} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    move |p| match p {
        Progress::Start { probes } => bar.set_length(probes as u64),
        Progress::Epoch { probe, epoch } => bar.set_message(format!("probe {probe} epoch {epoch}")),
        Progress::ProbeDone { .. } => {
            bar.inc(1);
            if bar.position() == bar.length().unwrap_or(0) {
                bar.finish_and_clear();
            }
        }
    }
}

/// Runs `safecast experiment`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let cfg: ExperimentConfig = super::load_toml(args.config.as_ref())?;
    let cfg = with_horizon(cfg, args.horizon.as_deref());
    let plan = cfg.plan(args.seeds)?;
    let ds = Dataset::read(&args.data)
        .with_context(|| format!("reading dataset {}", args.data.display()))?;
    let res = run_experiment(&ds, &plan, progress_bar())?;
    crate::report::write_report(&res, &args.out, args.latex)
        .with_context(|| format!("writing report to {}", args.out.display()))?;
    let used = toml::to_string(&ExperimentConfig {
        seeds: plan.seeds.len(),
        ..cfg
    })?;
    std::fs::write(args.out.join("config.toml"), used)?;
    let summary = std::fs::read_to_string(args.out.join("summary.md"))?;
    println!("{summary}");
    println!(
        "report in {} (train {:.1} s, scoring {:.1} s, FCP+metrics {:.1} s)",
        args.out.display(),
        res.timings.train_secs,
        res.timings.score_secs,
        res.timings.fcp_eval_secs
    );
    Ok(Outcome::Ok)
}
