//! `safecast import`: build a dataset directory from `.npz` rollouts, recorded `.mcap` rollouts,
//! or the synthetic generator.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::Outcome;
use crate::dataset::from_record::{Conversion, convert};
use crate::dataset::synth::SynthSpec;
use crate::dataset::{Dataset, Split};

/// Arguments of `safecast import`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Where the rollouts come from.
    #[command(subcommand)]
    pub source: Source,
    /// Replace a dataset already in --out (refused without it).
    #[arg(long, global = true)]
    pub force: bool,
}

/// Where the rollouts come from.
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
    /// Import a directory of recorded rollouts (`safecast rollout --out DIR`, `*.mcap`) into the
    /// dataset directory OUT: one row per policy inference. Aborted rollouts are skipped.
    Mcap {
        /// Directory with the `.mcap` rollouts (`.partial` files are ignored).
        dir: PathBuf,
        /// Dataset directory to write.
        #[arg(long)]
        out: PathBuf,
        /// Split of every rollout (`src_train`, `src_cal`, `cs_train`, `cs_cal`, `eval`);
        /// default: each rollout's own metadata.
        #[arg(long)]
        split: Option<String>,
        /// Condition of every rollout; default `source`, or the perturbation ids joined by `+`.
        #[arg(long)]
        condition: Option<String>,
    },
    /// Generate synthetic labelled rollouts (see `dataset::synth`).
    Synthetic {
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// `demo` (32-d, small), `paper` (1,024-d × 44 steps, paper-sized splits),
        /// `no-signal` (no information, failures longer) or `onset` (failures longer, with a
        /// signal after an onset).
        #[arg(long, value_enum, default_value_t = Preset::Demo)]
        preset: Preset,
        /// Seed of the generator.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Write an `import npz` directory (`.npz` + `index.jsonl`) instead of a dataset.
        #[arg(long)]
        npz: bool,
    },
}

/// Size of the synthetic data.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Preset {
    /// 32-d hidden states, small splits.
    Demo,
    /// 1,024-d × 44 steps, paper-sized splits.
    Paper,
    /// The demo's splits with no information in the hidden states: successes end after
    /// 18–33 inferences, failures run to 44 (only a clock separates them).
    NoSignal,
    /// The no-signal lengths, with a failure direction that grows after inference 4.
    Onset,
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

/// Runs `safecast import`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let out = match &args.source {
        Source::Npz { out, .. } | Source::Mcap { out, .. } | Source::Synthetic { out, .. } => out,
    };
    crate::dataset::check_out(out, args.force)?;
    match args.source {
        Source::Npz { dir, out } => {
            let (ds, stopped) = crate::dataset::npz::import_dir_counted(&dir)
                .with_context(|| format!("importing {}", dir.display()))?;
            ds.write(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("imported {} into {}", describe(&ds), out.display());
            if stopped > 0 {
                println!(
                    "skipped {stopped} rollout(s) labelled `stopped` (neither success nor failure)"
                );
            }
        }
        Source::Mcap {
            dir,
            out,
            split,
            condition,
        } => {
            let split = match split {
                Some(s) => Some(Split::parse(&s).ok_or_else(|| {
                    anyhow::anyhow!(
                        "--split `{s}`: expected src_train, src_cal, cs_train, cs_cal or eval"
                    )
                })?),
                None => None,
            };
            let files = crate::record::list_rollouts(&dir)?;
            let mut ds = Dataset::new();
            let (mut aborted, mut stopped, mut no_hidden) = (0usize, 0usize, 0usize);
            for f in &files {
                let rec = crate::record::read_rollout(f)?;
                match convert(&rec, split, condition.as_deref())
                    .with_context(|| format!("converting {}", f.display()))?
                {
                    Conversion::Row(r) => ds
                        .push(*r)
                        .with_context(|| format!("adding {}", f.display()))?,
                    Conversion::Aborted => aborted += 1,
                    Conversion::Stopped => stopped += 1,
                    Conversion::NoHidden => no_hidden += 1,
                }
            }
            anyhow::ensure!(
                !ds.is_empty(),
                "{}: no importable rollouts ({} files, {aborted} aborted, {stopped} stopped, {no_hidden} without hidden states)",
                dir.display(),
                files.len()
            );
            ds.write(&out)
                .with_context(|| format!("writing {}", out.display()))?;
            println!("imported {} into {}", describe(&ds), out.display());
            println!(
                "skipped {aborted} aborted rollout(s) (never labelled failure), {stopped} stopped by the monitor \
                 (neither success nor failure) and {no_hidden} without hidden states"
            );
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
                Preset::NoSignal => SynthSpec::no_signal(seed),
                Preset::Onset => SynthSpec::onset(seed),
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
