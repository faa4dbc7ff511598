//! `safecast bench learned`: training samples/s and inference latency of the learned policy.

use std::path::PathBuf;

use crate::cli::Outcome;
use crate::policy::learned::bench::{inference_ms, training_samples_per_sec};
use crate::policy::learned::model::NetShape;
use crate::policy::learned::{Model, shipped_dir};

/// Arguments of `safecast bench learned`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model directory for the inference figure (default: the shipped weights).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Batch size of the training figure.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// Optimiser steps timed.
    #[arg(long, default_value_t = 10)]
    pub steps: usize,
    /// Inferences timed.
    #[arg(long, default_value_t = 200)]
    pub inferences: usize,
}

/// Runs `safecast bench learned`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let dir = args.model.unwrap_or_else(shipped_dir);
    let shape = match Model::load(&dir) {
        Ok(m) => {
            for px in [128u32, 224, 256] {
                let t = inference_ms(&m, px, args.inferences)?;
                let pct = |q: f64| t[((t.len() - 1) as f64 * q) as usize];
                println!(
                    "inference, {px} px observations: median {:.2} ms, p90 {:.2} ms ({} calls)",
                    pct(0.5),
                    pct(0.9),
                    t.len()
                );
            }
            m.card.net
        }
        Err(e) => {
            println!("inference: skipped ({e})");
            NetShape::default()
        }
    };
    let sps = training_samples_per_sec(shape, args.batch, args.steps)?;
    println!(
        "training, batch {}: {sps:.0} samples/s (median of {} steps; {} px inputs)",
        args.batch, args.steps, shape.image_px
    );
    Ok(Outcome::Ok)
}
