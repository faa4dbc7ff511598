//! `safecast bench learned`: training samples/s and inference latency of the learned policy,
//! and with `--peer torch` the same network in PyTorch timed alongside (`benches/torch_peer.py`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};

use crate::cli::Outcome;
use crate::policy::learned::bench::{check_actions, inference_ms, training_samples_per_sec};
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
    /// Observation sides (px) of the inference figures.
    #[arg(long, value_delimiter = ',', default_values_t = [128u32, 224, 256])]
    pub sizes: Vec<u32>,
    /// One JSON object on stdout instead of the lines (sorted latencies, samples/s, and the
    /// actions of the check observation the peer bench compares).
    #[arg(long)]
    pub json: bool,
    /// Time a peer implementation interleaved with this one: `torch` runs
    /// `benches/torch_peer.py` from the venv `target/torch-venv` (made with pip if missing:
    /// about 3.1 GB of wheels).
    #[arg(long, value_parser = ["torch"])]
    pub peer: Option<String>,
    /// With `--peer`: the tiny version (one round, 2 steps, 5 inferences).
    #[arg(long)]
    pub quick: bool,
}

/// Runs `safecast bench learned`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let dir = args.model.clone().unwrap_or_else(shipped_dir);
    if args.peer.is_some() {
        return run_torch_peer(&args, &dir);
    }
    let mut json = serde_json::Map::new();
    json.insert(
        "threads".into(),
        candle_core::utils::get_num_threads().into(),
    );
    let shape = match Model::load(&dir) {
        Ok(m) => {
            let mut inference = serde_json::Map::new();
            for &px in &args.sizes {
                let t = inference_ms(&m, px, args.inferences)?;
                let pct = |q: f64| t[((t.len() - 1) as f64 * q) as usize];
                if !args.json {
                    println!(
                        "inference, {px} px observations: median {:.2} ms, p90 {:.2} ms ({} calls)",
                        pct(0.5),
                        pct(0.9),
                        t.len()
                    );
                }
                inference.insert(px.to_string(), t.into());
            }
            json.insert("inference_ms".into(), inference.into());
            json.insert("check_actions".into(), check_actions(&m)?.into());
            m.card.net
        }
        Err(e) => {
            if !args.json {
                println!("inference: skipped ({e})");
            }
            NetShape::default()
        }
    };
    let sps = training_samples_per_sec(shape, args.batch, args.steps)?;
    if args.json {
        json.insert("train_samples_per_sec".into(), sps.into());
        println!("{}", serde_json::Value::Object(json));
    } else {
        println!(
            "training, batch {}: {sps:.0} samples/s (median of {} steps; {} px inputs)",
            args.batch, args.steps, shape.image_px
        );
    }
    Ok(Outcome::Ok)
}

/// The venv of the PyTorch peer, made if missing.
fn torch_venv(root: &Path) -> anyhow::Result<PathBuf> {
    let venv = root.join("target/torch-venv");
    let python = venv.join("bin/python");
    let ok = venv.join(".ok");
    if ok.is_file() && python.is_file() {
        return Ok(python);
    }
    eprintln!(
        "bench: making {} with pip (torch from PyPI: about 3.1 GB of wheels)",
        venv.display()
    );
    if !python.is_file() {
        let st = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .status()
            .context("running python3 -m venv")?;
        if !st.success() {
            bail!("python3 -m venv {} failed ({st})", venv.display());
        }
    }
    let st = Command::new(&python)
        .args(["-m", "pip", "install", "--quiet", "torch"])
        .status()
        .context("running pip install torch")?;
    if !st.success() {
        bail!("pip install torch into {} failed ({st})", venv.display());
    }
    std::fs::write(&ok, b"torch\n").with_context(|| format!("writing {}", ok.display()))?;
    Ok(python)
}

/// `--peer torch`: the script times both, interleaved, and prints the table.
fn run_torch_peer(args: &Args, model: &Path) -> anyhow::Result<Outcome> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = torch_venv(root)?;
    let exe = std::env::current_exe().context("finding the safecast binary")?;
    let mut cmd = Command::new(python);
    cmd.arg(root.join("benches/torch_peer.py"))
        .arg("--safecast")
        .arg(exe)
        .arg("--model")
        .arg(model)
        .args(["--batch", &args.batch.to_string()])
        .args(["--steps", &args.steps.to_string()])
        .args(["--inferences", &args.inferences.min(100).to_string()]);
    if args.quick {
        cmd.arg("--quick");
    }
    let st = cmd.status().context("running benches/torch_peer.py")?;
    if !st.success() {
        bail!("benches/torch_peer.py failed ({st})");
    }
    Ok(Outcome::Ok)
}
