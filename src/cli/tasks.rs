//! `safecast tasks list`: index, name and prompt of every task.

use std::path::PathBuf;

use crate::cli::Outcome;
use crate::task::{TaskRegistry, default_suite_dir};

/// Arguments of `safecast tasks`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub command: TasksCommand,
}

/// The subcommands of `safecast tasks`.
#[derive(Debug, clap::Subcommand)]
pub enum TasksCommand {
    /// Print index, name and prompt of each task, tab-separated.
    List {
        /// Suite directory (default: bddl/libero_spatial).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
}

/// Runs `safecast tasks`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.command {
        TasksCommand::List { dir } => {
            let dir = dir.unwrap_or_else(default_suite_dir);
            let reg = TaskRegistry::load(&dir)?;
            for t in &reg.tasks {
                println!("{}\t{}\t{}", t.index, t.name, t.prompt());
            }
            Ok(Outcome::Ok)
        }
    }
}
