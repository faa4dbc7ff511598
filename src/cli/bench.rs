//! `safecast bench <target>`: speed figures printed to stdout (never asserted in tests).

pub mod trainer;
pub mod workers;

use crate::cli::Outcome;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub target: Target,
}

/// What to benchmark.
#[derive(Debug, clap::Subcommand)]
pub enum Target {
    /// Probe training, FCP and evaluation on paper-sized synthetic data.
    Trainer(trainer::Args),
    /// Campaign rollouts on 1 vs 2 worker threads, with and without cameras.
    Workers(workers::Args),
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.target {
        Target::Trainer(a) => trainer::run(a),
        Target::Workers(a) => workers::run(a),
    }
}
