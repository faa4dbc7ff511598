//! `safecast campaign status DIR`: done, aborted and missing records per stage and shard, and
//! what Slurm says about the submitted jobs. Works while the jobs run and after.

use std::path::PathBuf;

use serde_json::json;

use crate::campaign::slurm::{JobState, query_states, shard_states, submissions};
use crate::campaign::status::{RecordState, Status, Tally, observe, tally};
use crate::cli::Outcome;

/// Arguments of `safecast campaign status`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Campaign directory (holds `campaign.toml`).
    pub dir: PathBuf,
    /// Shards to count by (default: those of the last Slurm submission, else 1).
    #[arg(long, value_parser = crate::cli::value::shards)]
    pub shards: Option<usize>,
    /// Perturbation directory (as given to the campaign).
    #[arg(long)]
    pub perturbations: Option<PathBuf>,
    /// Suite directory (as given to the campaign).
    #[arg(long)]
    pub suite: Option<PathBuf>,
    /// One JSON object instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Missing or aborted jobs listed at most (text output).
    #[arg(long, default_value_t = 40)]
    pub list: usize,
}

/// Names shown for a pending job's state.
fn state_name(s: &RecordState) -> String {
    match s {
        RecordState::Finished(_) => "aborted".to_string(),
        RecordState::Partial => "partial".to_string(),
        RecordState::Missing => "missing".to_string(),
        RecordState::Unreadable(e) => format!("unreadable: {e}"),
    }
}

fn cell(t: &Tally) -> String {
    format!("{}/{}/{}", t.done, t.aborted, t.missing)
}

/// Runs `safecast campaign status`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let config = args.dir.join("campaign.toml");
    anyhow::ensure!(
        config.exists(),
        "{} does not exist: {} is not a campaign directory",
        config.display(),
        args.dir.display()
    );
    let loaded = super::load(
        Some(&config),
        args.suite.as_ref(),
        args.perturbations.as_ref(),
        None,
    )?;
    let subs = submissions(&args.dir);
    let last = subs.last();
    let shards = args.shards.or(last.map(|s| s.shards)).unwrap_or(1);
    let status = tally(
        &loaded.jobs,
        &observe(&args.dir.join("rollouts"), &loaded.jobs),
        shards,
    );
    let finalized = args.dir.join("summary.json").exists();
    // Slurm's view of the last submission (best effort: squeue may be absent or forget).
    let mut ids: Vec<String> = Vec::new();
    if let Some(s) = last {
        ids.extend(s.array_job.iter().cloned());
        ids.push(s.finalize_job.clone());
    }
    let states = query_states(&ids);
    let by_shard = match (last.and_then(|s| s.array_job.as_ref()), &states) {
        (Some(a), Ok(st)) => shard_states(a, st),
        _ => Default::default(),
    };
    let finalize_state: Option<&JobState> = match (last, &states) {
        (Some(s), Ok(st)) => st.iter().find(|j| j.id == s.finalize_job),
        _ => None,
    };
    if args.json {
        let v = json!({
            "dir": args.dir.display().to_string(),
            "status": status,
            "shards_to_run": status.shards_to_run(),
            "finalized": finalized,
            "submission": last,
            "slurm": states.as_ref().ok(),
            "slurm_error": states.as_ref().err(),
            "shard_states": by_shard,
        });
        println!("{v}");
        return Ok(Outcome::Ok);
    }
    print_text(&args, &status, &by_shard);
    if let Some(s) = last {
        let state = match (finalize_state, &states) {
            (Some(j), _) => format!("{} {}", j.state, j.reason),
            (None, Err(e)) => format!("unknown ({e})"),
            (None, Ok(_)) => "no longer known to squeue".to_string(),
        };
        println!("finalize job {}: {}", s.finalize_job, state.trim());
    }
    println!(
        "finalize: {}",
        if finalized {
            "done (summary.json written)"
        } else {
            "not run yet (no summary.json)"
        }
    );
    let rerun = status.shards_to_run();
    if !rerun.is_empty() && last.is_some() {
        let spec = crate::campaign::slurm::array_spec(&rerun);
        let slurm = args.dir.join("slurm");
        println!(
            "to finish: sbatch --parsable --array={spec} {}, then sbatch \
             --dependency=afterok:<that id> {} (or rerun the submitting command with --only-missing)",
            slurm.join("array.sbatch").display(),
            slurm.join("finalize.sbatch").display()
        );
    }
    Ok(Outcome::Ok)
}

fn print_text(args: &Args, status: &Status, slurm: &std::collections::BTreeMap<usize, String>) {
    let t = &status.total;
    println!(
        "campaign {}: {} jobs in {} shard(s): {} done, {} aborted, {} missing{}",
        args.dir.display(),
        status.jobs,
        status.shards,
        t.done,
        t.aborted,
        t.missing,
        if t.partial > 0 {
            format!(
                " ({} with a .partial file: running or interrupted)",
                t.partial
            )
        } else {
            String::new()
        }
    );
    let stages: Vec<&str> = status.by_stage.iter().map(|(s, _)| *s).collect();
    let mut header = format!("{:<6}", "shard");
    for s in &stages {
        header.push_str(&format!(" {s:>10}"));
    }
    header.push_str(&format!(" {:>10}  slurm", "all"));
    println!("{header}   (done/aborted/missing)");
    for (k, total) in status.by_shard.iter().enumerate() {
        let mut row = format!("{k:<6}");
        for s in &stages {
            // A shard that owns no job of a stage shows `-`.
            let c = status
                .cells
                .iter()
                .find(|(st, sh, _)| st == s && *sh == k)
                .map_or_else(|| "-".to_string(), |(_, _, t)| cell(t));
            row.push_str(&format!(" {c:>10}"));
        }
        row.push_str(&format!(
            " {:>10}  {}",
            cell(total),
            slurm.get(&k).map_or("-", String::as_str)
        ));
        println!("{row}");
    }
    let mut row = format!("{:<6}", "all");
    for (_, t) in &status.by_stage {
        row.push_str(&format!(" {:>10}", cell(t)));
    }
    row.push_str(&format!(" {:>10}", cell(t)));
    println!("{row}");
    if !status.pending.is_empty() {
        println!("missing or aborted ({}):", status.pending.len());
        for p in status.pending.iter().take(args.list) {
            println!(
                "  shard {:<3} {} ({})",
                p.shard,
                p.stem,
                state_name(&p.state)
            );
        }
        if status.pending.len() > args.list {
            println!("  … and {} more", status.pending.len() - args.list);
        }
    }
}
