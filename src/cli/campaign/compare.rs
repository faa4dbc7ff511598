//! `safecast campaign compare DIR…`: contrast strategies of finished campaigns against each
//! other and C1, paired by search seed ([`crate::campaign::compare`]).

use std::path::PathBuf;

use anyhow::Context;

use crate::campaign::compare::{compare, markdown, read_dir, rounds_by_strategy, rounds_markdown};
use crate::cli::Outcome;

/// Arguments of `safecast campaign compare`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Finished campaign directories (each with `campaign.toml` and `report/`).
    #[arg(required = true, num_args = 1..)]
    pub dirs: Vec<PathBuf>,
    /// The configuration compared across strategies.
    #[arg(long, default_value = "C4")]
    pub config: String,
    /// Also write the Markdown to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `safecast campaign compare`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let mut figures = Vec::with_capacity(args.dirs.len());
    for d in &args.dirs {
        figures
            .push(read_dir(d, &args.config).with_context(|| format!("campaign {}", d.display()))?);
    }
    let (rows, tests) = compare(&figures, &args.config);
    let mut text = markdown(&rows, &tests);
    let by = rounds_by_strategy(&figures);
    if !by.is_empty() {
        text.push('\n');
        text.push_str(&rounds_markdown(&by));
    }
    print!("{text}");
    if let Some(out) = &args.out {
        std::fs::write(out, &text).with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(Outcome::Ok)
}
