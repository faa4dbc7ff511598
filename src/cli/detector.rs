//! `safecast detector fit | score`: save one trained, calibrated failure detector and run it on
//! recorded rollouts.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde_json::json;

use crate::cli::Outcome;
use crate::dataset::from_record::{Skipped, labelled_rows};
use crate::dataset::{Dataset, RolloutData, Split};
use crate::detector::{AlarmCounts, Detector, fit};
use crate::eval::experiment::ExperimentConfig;
use crate::report::plots::{LinePlot, Series, write_line_plot};
use crate::report::{Band, pct};

/// Arguments of `safecast detector`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub action: Action,
}

/// The subcommands of `safecast detector`.
#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Train and calibrate the detector of one configuration and seed on a dataset, and save it.
    Fit {
        /// Dataset directory (`safecast import`, or a campaign's `dataset/`).
        #[arg(long)]
        data: PathBuf,
        /// Experiment TOML whose `[probe]`, `[calibration]` and `[[configs]]` apply.
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// Configuration (`C1`…`C4`, or an ablation of the experiment file).
        #[arg(long, default_value = "C4")]
        config: String,
        /// Miscoverage α of the band (a successful rollout alarms with probability ≤ α).
        #[arg(long, default_value_t = 0.2)]
        alpha: f64,
        /// Seed of the probe training (initialisation and batch order).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Directory to write (`probe.safetensors`, `detector.json`).
        #[arg(long)]
        out: PathBuf,
        /// `matched` (default) or `episode`; overrides the experiment file's `[eval] horizon`.
        #[arg(long, value_parser = ["matched", "episode"])]
        horizon: Option<String>,
        /// Replace a detector already in --out (refused without it).
        #[arg(long)]
        force: bool,
    },
    /// Score rollouts: a directory of `.mcap` records or a dataset directory.
    Score {
        /// Saved detector.
        #[arg(long)]
        detector: PathBuf,
        /// `.mcap` directory, or a dataset directory (has `manifest.json`).
        input: PathBuf,
        /// Only this split of a dataset (e.g. `eval`).
        #[arg(long)]
        split: Option<String>,
        /// One JSON object per rollout, then a summary.
        #[arg(long)]
        json: bool,
        /// Also write score curves with the band as `<BASE>.png` and `<BASE>.svg`.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
}

/// Runs `safecast detector`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.action {
        Action::Fit {
            data,
            experiment,
            config,
            alpha,
            seed,
            out,
            horizon,
            force,
        } => {
            crate::detector::check_out(&out, force)?;
            let exp: ExperimentConfig = super::load_toml(experiment.as_ref())?;
            let exp = super::experiment::with_horizon(exp, horizon.as_deref());
            let plan = exp.plan(Some(1))?;
            let ds = Dataset::read(&data)
                .with_context(|| format!("reading dataset {}", data.display()))?;
            let det = fit(&ds, &plan, &config, seed, alpha, |_| {})?;
            det.save(&out)?;
            let i = det.info();
            println!(
                "detector {} (seed {}, α = {}) trained on {} rollouts, calibrated on {} successes; saved to {}\nhorizon: {}",
                i.config,
                i.seed,
                i.alpha,
                i.train_rollouts,
                i.calibration_successes,
                out.display(),
                i.horizon.describe()
            );
        }
        Action::Score {
            detector,
            input,
            split,
            json,
            plot,
        } => {
            let det = Detector::load(&detector)?;
            let split = split
                .map(|s| {
                    Split::parse(&s).ok_or_else(|| anyhow::anyhow!("--split `{s}`: unknown split"))
                })
                .transpose()?;
            let (rollouts, skipped) = labelled_rows(&input, split)?;
            score(&det, &rollouts, skipped, json, plot.as_deref())?;
        }
    }
    Ok(Outcome::Ok)
}

fn score(
    det: &Detector,
    rollouts: &[RolloutData],
    skipped: Skipped,
    json: bool,
    plot: Option<&Path>,
) -> anyhow::Result<()> {
    anyhow::ensure!(!rollouts.is_empty(), "no labelled rollouts to score");
    let mut out = std::io::stdout().lock();
    let mut counts = AlarmCounts::default();
    let mut curves = Vec::with_capacity(rollouts.len());
    for r in rollouts {
        let mut s = det.scores(r)?;
        // The first alarm over the whole record is what a live monitor raised; the counts
        // read only the matched horizon.
        let online = det.alarm(&s);
        let (alarm, scored) = det.alarm_within_horizon(&r.task, &s)?;
        let failure = r.label.is_failure();
        counts.add(failure, alarm, scored);
        let inferences = s.len();
        s.truncate(scored);
        let line = if json {
            json!({"id": r.id, "task": r.task, "condition": r.condition,
                   "label": if failure { "failure" } else { "success" },
                   "alarm_step": online, "horizon_alarm_step": alarm,
                   "inferences": inferences, "scored_inferences": scored,
                   "max_score": s.iter().copied().fold(f32::NEG_INFINITY, f32::max)})
            .to_string()
        } else {
            format!(
                "{:<60} {:<8} {}",
                r.id,
                if failure { "failure" } else { "success" },
                alarm.map_or(
                    format!("no alarm in {scored} of {inferences} inferences"),
                    |t| {
                        format!("alarm at inference {t} of {scored} scored ({inferences} in all)")
                    }
                )
            )
        };
        writeln!(out, "{line}")?;
        curves.push((failure, s));
    }
    let i = det.info();
    let c = &counts;
    if json {
        writeln!(
            out,
            "{}",
            json!({"summary": true, "config": i.config, "alpha": i.alpha, "rollouts": rollouts.len(),
                   "horizon": i.horizon,
                   "failures": c.failures, "successes": c.successes, "aborted_skipped": skipped.aborted,
                   "stopped_skipped": skipped.stopped,
                   "true_positive_rate": c.true_positive_rate(),
                   "false_positive_rate": c.false_positive_rate(),
                   "mean_detection_fraction": c.mean_detection_fraction()})
        )?;
    } else {
        writeln!(
            out,
            "{} at α = {}: {}/{} failures alarmed ({}), {}/{} successes alarmed ({}); \
             mean detection at {} of the scored inferences; {} aborted and {} stopped rollouts \
             skipped\nhorizon: {}",
            i.config,
            i.alpha,
            c.failures_alarmed,
            c.failures,
            pct(c.true_positive_rate()),
            c.successes_alarmed,
            c.successes,
            pct(c.false_positive_rate()),
            pct(c.mean_detection_fraction()),
            skipped.aborted,
            skipped.stopped,
            i.horizon.describe()
        )?;
    }
    if let Some(base) = plot {
        write_curves(det, &curves, base)?;
    }
    Ok(())
}

/// Mean and p10–p90 of the success and failure curves per inference, and the band.
fn write_curves(det: &Detector, curves: &[(bool, Vec<f32>)], base: &Path) -> anyhow::Result<()> {
    let len = curves.iter().map(|(_, c)| c.len()).max().unwrap_or(0);
    let x: Vec<f64> = (0..len).map(|t| t as f64).collect();
    let band_of = |failure: bool| -> Vec<Band> {
        (0..len)
            .map(|t| {
                // Curves that ended are held at their last value, as FCP pads them.
                let v: Vec<f64> = curves
                    .iter()
                    .filter(|(f, c)| *f == failure && !c.is_empty())
                    .map(|(_, c)| c[t.min(c.len() - 1)] as f64)
                    .collect();
                Band::of(&v)
            })
            .collect()
    };
    let threshold: Vec<Band> = (0..len)
        .map(|t| {
            let d = det.threshold_at(t);
            Band {
                mean: d,
                p10: d,
                p90: d,
            }
        })
        .collect();
    let mut series = Vec::new();
    for (failure, name) in [(false, "successes"), (true, "failures")] {
        if curves.iter().any(|(f, _)| *f == failure) {
            series.push(Series {
                name: name.to_string(),
                x: x.clone(),
                band: band_of(failure),
            });
        }
    }
    if threshold.iter().all(|b| b.mean.is_finite()) {
        series.push(Series {
            name: format!("threshold δ_t (α = {})", det.info().alpha),
            x: x.clone(),
            band: threshold,
        });
    }
    let y_max = series
        .iter()
        .flat_map(|s| s.band.iter().map(|b| b.p90.max(b.mean)))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let plot = LinePlot {
        title: format!(
            "{} scores over the {} horizon: mean and p10–p90",
            det.info().config,
            det.horizon().mode.name()
        ),
        x_label: "inference step".to_string(),
        y_label: "failure score s_t".to_string(),
        x_range: (0.0, (len.max(2) - 1) as f64),
        y_range: (0.0, (y_max * 1.05).max(1e-3)),
        series,
    };
    let files = write_line_plot(&plot, base)?;
    for f in files {
        tracing::info!("wrote {}", f.display());
    }
    Ok(())
}
