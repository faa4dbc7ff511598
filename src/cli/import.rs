//! `safecast import`: build a dataset directory from `.npz` rollouts or from the synthetic generator.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::Outcome;
use crate::dataset::synth::SynthSpec;
use crate::dataset::{Dataset, Split};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub source: Source,
}

#[derive(Debug, clap::Subcommand)]
pub enum Source {
    /// Import DIR (one `.npz` per rollout plus `index.jsonl`) into the dataset directory OUT.
    Npz {
        /// Directory with `index.jsonl` and the `.npz` files it names.
        dir: PathBuf,
        /// Dataset directory to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Generate synthetic labelled rollouts (see `dataset::synth`).
    Synthetic {
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// `demo` (32-d, small) or `paper` (1,024-d × 44 steps, paper-sized splits).
        #[arg(long, value_enum, default_value_t = Preset::Demo)]
        preset: Preset,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write an `import npz` directory (`.npz` + `index.jsonl`) instead of a dataset.
        #[arg(long)]
        npz: bool,
    },
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Preset {
    Demo,
    Paper,
}

fn describe(ds: &Dataset) -> String {
    let mut parts = Vec::new();
    for split in Split::ALL {
        let idx = ds.indices(split);
        if idx.is_empty() {
            continue;
        }
        let fail = idx
            .iter()
            .filter(|&&i| ds.rollouts()[i].label.is_failure())
            .count();
        parts.push(format!("{split} {}/{fail}", idx.len() - fail));
    }
    format!(
        "{} rollouts, D = {} (successes/failures: {})",
        ds.len(),
        ds.hidden_dim().unwrap_or(0),
        parts.join(", ")
    )
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.source {
        Source::Npz { dir, out } => {
            let ds = crate::dataset::npz::import_dir(&dir)
                .with_context(|| format!("importing {}", dir.display()))?;
            ds.write(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("imported {} into {}", describe(&ds), out.display());
        }
        Source::Synthetic {
            out,
            preset,
            seed,
            npz,
        } => {
            let spec = match preset {
                Preset::Demo => SynthSpec::demo(seed),
                Preset::Paper => SynthSpec::paper(seed),
            };
            let ds = spec.generate()?;
            if npz {
                crate::dataset::npz::export_dir(&ds, &out)?;
            } else {
                ds.write(&out)?;
            }
            println!("generated {} into {}", describe(&ds), out.display());
        }
    }
    Ok(Outcome::Ok)
}
