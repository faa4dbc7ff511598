//! `safecast policy train --demos DIR --out DIR [CONFIG.toml]`: trains the embedded learned
//! policy on a LeRobot demonstration dataset (`safecast demos`).

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::Outcome;
use crate::policy::learned::train::{TrainFile, TrainProgress, train};
use crate::policy::learned::{Card, lerobot};

/// Arguments of `safecast policy`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands of `safecast policy`.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Train the learned policy (resumes from a checkpoint in --out).
    Train(TrainArgs),
    /// Print a model directory's card.
    Show {
        /// Model directory (`models/learned` for the shipped weights).
        dir: PathBuf,
    },
}

/// Arguments of `safecast policy train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Optional TOML with `[train]` and `[net]` tables (defaults: `docs/learned.md`).
    pub config: Option<PathBuf>,
    /// LeRobot v2.1 dataset written by `safecast demos` (repeat to train on several, in order).
    #[arg(long, required = true)]
    pub demos: Vec<PathBuf>,
    /// Output directory: weights, card, checkpoint, loss curve.
    #[arg(long)]
    pub out: PathBuf,
    /// Threads decoding the dataset's PNG frames.
    #[arg(long, default_value_t = 2, value_parser = super::value::jobs)]
    pub jobs: usize,
    /// Override `[train] epochs`.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override `[train] seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Replace what --out holds (finished weights, another config's run) and start over.
    /// Without it such a directory is refused; a checkpoint of the same config is resumed.
    #[arg(long)]
    pub force: bool,
}

/// A progress bar per epoch (the library logs each finished epoch).
struct Bar {
    bar: Option<ProgressBar>,
}

impl TrainProgress for Bar {
    fn epoch(&mut self, epoch: usize, epochs: usize, steps: usize) {
        let bar = super::log::bar(steps as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "epoch {prefix} [{bar:30}] {pos}/{len} steps, {msg}, ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar.set_prefix(format!("{}/{epochs}", epoch + 1));
        self.bar = Some(bar);
    }
    fn step(&mut self, loss: f64, samples_per_sec: f64) {
        if let Some(b) = &self.bar {
            b.set_message(format!("loss {loss:.4}, {samples_per_sec:.0} samples/s"));
            b.inc(1);
        }
    }
    fn epoch_done(&mut self, _epoch: usize, _train_loss: f64, _val_loss: Option<f64>) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}

fn train_cmd(args: TrainArgs) -> anyhow::Result<Outcome> {
    let mut file: TrainFile = match &args.config {
        Some(p) => {
            let text = crate::files::read_to_string_capped(p, crate::files::MAX_META_BYTES)?;
            toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?
        }
        None => TrainFile::default(),
    };
    if let Some(e) = args.epochs {
        file.train.epochs = e;
    }
    if let Some(s) = args.seed {
        file.train.seed = s;
    }
    let name = args
        .config
        .as_ref()
        .map_or("defaults".to_string(), |p| p.display().to_string());
    file.check(&name)?;
    crate::policy::learned::train::check_out(&args.out, &file, args.force)?;
    let bar = super::log::bar(0);
    bar.set_style(
        ProgressStyle::with_template("loading demos [{bar:30}] {pos}/{len} episodes, ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let mut episodes = Vec::new();
    for dir in &args.demos {
        episodes.extend(lerobot::load(
            dir,
            file.net.image_px,
            args.jobs,
            &|d, t| {
                bar.set_length(t as u64);
                bar.set_position(d as u64);
            },
        )?);
    }
    bar.finish_and_clear();
    let demos: Vec<String> = args.demos.iter().map(|d| d.display().to_string()).collect();
    let frames: usize = episodes.iter().map(|e| e.frames.len()).sum();
    tracing::info!(
        "loaded {} episodes, {frames} frames from {} in {:.1} s",
        episodes.len(),
        demos.join(", "),
        started.elapsed().as_secs_f64()
    );
    let command: Vec<String> = std::env::args().collect();
    let provenance = serde_json::json!({
        "command": command.join(" "),
        "demos": demos.join(" "),
        "episodes": episodes.len(),
        "frames": frames,
    });
    let mut progress = Bar { bar: None };
    let report = train(&episodes, &file, &args.out, provenance, &mut progress)?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "trained {} epochs ({} resumed) on {} frames ({} held out) in {:.0} s total; weights in {}",
        report.state.epochs_done,
        report.resumed_from_epoch,
        report.train_samples,
        report.val_samples,
        report.state.wall_secs,
        report.out.display()
    )?;
    Ok(Outcome::Ok)
}

/// Runs `safecast policy`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        Command::Train(a) => train_cmd(a),
        Command::Show { dir } => {
            let card = Card::load(&dir.join(crate::policy::learned::CARD_FILE))?;
            println!("{}", serde_json::to_string_pretty(&card)?);
            Ok(Outcome::Ok)
        }
    }
}
