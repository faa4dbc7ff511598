//! Flags several subcommands share, flattened into their `Args` (`#[command(flatten)]`) so
//! that each has one name, one default and one help text.

use std::path::PathBuf;

use clap::Args;

/// `--suite`: the task suite directory.
#[derive(Debug, Clone, Default, Args)]
pub struct SuiteDir {
    /// Suite directory.
    #[arg(long)]
    pub suite: Option<PathBuf>,
}

impl SuiteDir {
    /// The given directory, or the bundled suite.
    pub fn dir(&self) -> PathBuf {
        self.suite
            .clone()
            .unwrap_or_else(crate::task::default_suite_dir)
    }
}

/// `--perturbations`: the perturbation directory.
#[derive(Debug, Clone, Default, Args)]
pub struct PerturbationsDir {
    /// Perturbation directory.
    #[arg(long)]
    pub perturbations: Option<PathBuf>,
}

impl PerturbationsDir {
    /// The given directory, or the bundled perturbations.
    pub fn dir(&self) -> PathBuf {
        self.perturbations
            .clone()
            .unwrap_or_else(crate::perturb::default_dir)
    }
}

/// `--jobs`: the number of worker threads.
#[derive(Debug, Clone, Copy, Default, Args)]
pub struct Jobs {
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

impl Jobs {
    /// The given number, or all cores (at least 1).
    pub fn workers(self) -> usize {
        crate::rollout::batch::worker_count(self.jobs)
    }
}
