//! Command-line interface: one file per subcommand under `cli/`.
//!
//! Exit codes (see README): 0 success, 1 a check found problems (e.g. `bddl check`),
//! 2 an error (bad input, I/O, policy failure) or a usage error.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod experiment;
pub mod import;

/// What a subcommand reports back to `main`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything ran and every check passed.
    Ok,
    /// The command ran, but some input failed its check.
    ChecksFailed,
}

impl Outcome {
    /// Process exit code for this outcome.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Ok => 0,
            Outcome::ChecksFailed => 1,
        }
    }
}

/// Exit code for an error.
pub const EXIT_ERROR: u8 = 2;

#[derive(Debug, Parser)]
#[command(
    name = "safecast",
    version,
    about = "Contrast sets for VLA failure detectors"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Import rollouts into a dataset directory (`npz`, `synthetic`).
    Import(import::Args),
    /// Train probes, calibrate functional CP and evaluate C1–C4 over seeds and the α grid.
    Experiment(experiment::Args),
    /// Benchmarks (`trainer`).
    Bench(bench::Args),
}

impl Cli {
    pub fn run(self) -> anyhow::Result<Outcome> {
        match self.command {
            Command::Import(a) => import::run(a),
            Command::Experiment(a) => experiment::run(a),
            Command::Bench(a) => bench::run(a),
        }
    }
}
