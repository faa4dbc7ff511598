//! `safecast bench learned`: training samples/s and inference latency of the learned policy,
//! and with `--peer torch` the same network in PyTorch timed alongside (`benches/torch_peer.py`).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};

use crate::cli::Outcome;
use crate::policy::learned::augment::AugmentConfig;
use crate::policy::learned::bench::{
    TrainPath, check_actions, inference_ms, training_samples_per_sec,
};
use crate::policy::learned::model::NetShape;
use crate::policy::learned::{Model, NOAUG_DIR, shipped, shipped_dir};

/// Arguments of `safecast bench learned`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model directory for the inference figure (default: the shipped weights; with `--peer`,
    /// `models/learned-noaug`, whose featurisation the peer mirrors).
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
    /// Time an untrained network of this input side and patch side instead of `--model`'s,
    /// `IMAGE_PX/PATCH_PX` (e.g. `96/8`): how candidate shapes compare in cost.
    #[arg(long, value_parser = parse_shape, conflicts_with = "peer")]
    pub shape: Option<(usize, usize)>,
    /// Time the training step with openpi's image augmentation (`[train.augment]` of the
    /// shipped `train.toml`) as well as without it.
    #[arg(long)]
    pub augment: bool,
    /// Time the training step through candle's autograd and tensor AdamW as well (the path
    /// before the fused one), interleaved with it.
    #[arg(long)]
    pub autograd: bool,
}

fn parse_shape(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once('/')
        .ok_or_else(|| format!("`{s}` is not IMAGE_PX/PATCH_PX"))?;
    let num = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("`{v}`: {e}"));
    let shape = NetShape {
        image_px: num(a)?,
        patch_px: num(b)?,
        ..NetShape::default()
    };
    shape.check()?;
    Ok((shape.image_px, shape.patch_px))
}

/// Runs `safecast bench learned`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    // The PyTorch peer mirrors the featurisation of weights trained without a crop, so its
    // default is `learned-noaug`; the shipped weights see a centred crop it does not make.
    let dir = args.model.clone().unwrap_or_else(|| match args.peer {
        Some(_) => shipped(NOAUG_DIR),
        None => shipped_dir(),
    });
    if args.peer.is_some() {
        return run_torch_peer(&args, &dir);
    }
    let mut json = serde_json::Map::new();
    json.insert(
        "threads".into(),
        candle_core::utils::get_num_threads().into(),
    );
    let loaded = match args.shape {
        Some((image_px, patch_px)) => Ok(Model::untrained(NetShape {
            image_px,
            patch_px,
            ..NetShape::default()
        })?),
        None => Model::load(&dir),
    };
    let shape = match loaded {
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
    let none = AugmentConfig::default();
    let openpi = AugmentConfig::openpi();
    let mut variants = vec![("train_samples_per_sec", "", &none, TrainPath::Fused)];
    if args.augment {
        variants.push((
            "train_samples_per_sec_augmented",
            ", openpi augmentation",
            &openpi,
            TrainPath::Fused,
        ));
    }
    if args.autograd {
        variants.push((
            "train_samples_per_sec_autograd",
            ", candle autograd",
            &none,
            TrainPath::Candle,
        ));
    }
    let mut figures = Vec::new();
    // Interleaved in three rounds, so the machine's drift hits every variant alike.
    for _round in 0..if variants.len() > 1 { 3 } else { 1 } {
        for (i, (_, _, aug, path)) in variants.iter().enumerate() {
            let sps = training_samples_per_sec(shape, args.batch, args.steps, aug, *path)?;
            figures.push((i, sps));
        }
    }
    for (i, (key, what, _, _)) in variants.iter().enumerate() {
        let mut runs: Vec<f64> = figures.iter().filter(|f| f.0 == i).map(|f| f.1).collect();
        runs.sort_by(f64::total_cmp);
        let sps = runs[runs.len() / 2];
        if args.json {
            json.insert((*key).into(), sps.into());
        } else {
            println!(
                "training, batch {}{what}: {sps:.0} samples/s (median of {} steps, {} round(s); \
                 {}/{} px inputs/patches, {} tokens per camera)",
                args.batch,
                args.steps,
                runs.len(),
                shape.image_px,
                shape.patch_px,
                shape.tokens()
            );
        }
    }
    if args.json {
        println!("{}", serde_json::Value::Object(json));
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
    if args.model.is_none() {
        // What `safecast train` trains is the shipped shape: time training there too.
        cmd.arg("--train-model").arg(shipped_dir());
    }
    let st = cmd.status().context("running benches/torch_peer.py")?;
    if !st.success() {
        bail!("benches/torch_peer.py failed ({st})");
    }
    Ok(Outcome::Ok)
}
