//! `safecast bddl check FILE...`: parse and validate BDDL files, one line per file.

use std::path::PathBuf;

use crate::bddl;
use crate::cli::Outcome;

/// Arguments of `safecast bddl`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: BddlCommand,
}

/// The subcommands of `safecast bddl`.
#[derive(Debug, clap::Subcommand)]
pub enum BddlCommand {
    /// Parse and validate BDDL files; prints `FILE: ok` or the error, exits 1 if any fails.
    Check {
        /// Files to check.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

/// Runs `safecast bddl`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        BddlCommand::Check { files } => check(&files),
    }
}

fn check(files: &[PathBuf]) -> anyhow::Result<Outcome> {
    let mut failed = 0usize;
    for file in files {
        let src = match crate::task::read_bddl(file) {
            Ok(src) => src,
            Err(e) => {
                println!("{e}");
                failed += 1;
                continue;
            }
        };
        match bddl::parse(&src, file) {
            Ok(_) => println!("{}: ok", file.display()),
            Err(e) => {
                println!("{e}");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        tracing::info!("{failed} of {} file(s) failed", files.len());
        Ok(Outcome::ChecksFailed)
    } else {
        Ok(Outcome::Ok)
    }
}
