//! `safecast campaign … --slurm --shards N`: writes `DIR/slurm/{array,finalize}.sbatch` and
//! submits them (or, with `--dry-run`, prints them). The logic is `crate::campaign::slurm`.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::campaign::slurm::{Forwarded, SlurmSetup, submit};
use crate::campaign::status::{observe, tally};
use crate::cli::Outcome;

fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("resolving {}", p.display()))
}

pub(crate) fn run(
    args: &super::Args,
    out: &Path,
    loaded: &crate::campaign::Resolved,
) -> anyhow::Result<Outcome> {
    let jobs = &loaded.jobs;
    let abs = |p: &Option<PathBuf>| p.as_deref().map(absolute).transpose();
    let search = crate::campaign::adaptive::SearchPlan::of(&loaded.cfg, loaded.reg.len())?;
    let setup = SlurmSetup {
        search_rounds: search.map_or(0, |s| s.rounds.saturating_sub(1)),
        binary: std::env::current_exe().context("locating the safecast binary")?,
        dir: absolute(out)?,
        shards: args.shards.unwrap_or(1),
        sbatch_args: args.sbatch_args.clone(),
        forwarded: Forwarded {
            policy_config: abs(&args.policy_config.policy_config)?,
            perturbations: absolute(&loaded.perturbations_dir)?,
            suite: absolute(&loaded.suite_dir)?,
            jobs: args.jobs.jobs,
            experiment: abs(&args.experiment)?,
            seeds: args.seeds,
            no_experiment: args.no_experiment,
            policy_server_cmd: args.policy_server_cmd.clone(),
            policy_server_timeout_secs: args
                .policy_server_cmd
                .as_ref()
                .map(|_| args.policy_server_timeout),
        },
    };
    crate::campaign::slurm::check_shards(setup.shards, jobs.len())?;
    setup.write_scripts()?;
    // With --only-missing, the shards that still own a missing or aborted record.
    let only = if args.only_missing {
        let status = tally(jobs, &observe(&out.join("rollouts"), jobs), setup.shards);
        Some(status.shards_to_run())
    } else {
        None
    };
    if args.dry_run {
        for path in [setup.array_path(), setup.finalize_path()] {
            println!("==> {} <==", path.display());
            print!(
                "{}",
                std::fs::read_to_string(&path)
                    .with_context(|| format!("reading {}", path.display()))?
            );
        }
        let array = only.as_deref().map(crate::campaign::slurm::array_spec);
        let [first, second] = setup.sbatch_commands(array.as_deref());
        match array.as_deref() {
            Some("") => println!("dry run: no shard has anything left; would submit"),
            _ => println!("dry run: would submit\n  {}", first.join(" ")),
        }
        for round in 1..=setup.search_rounds {
            println!(
                "  sbatch --parsable --dependency=afterok:<previous array id> --kill-on-invalid-dep=yes {}   (search round {round})",
                setup.array_path().display()
            );
        }
        let second: Vec<String> = second
            .into_iter()
            .map(|a| {
                if setup.search_rounds > 0 {
                    a.replace("<array id>", "<last round's array id>")
                } else {
                    a
                }
            })
            .collect();
        println!("  {}", second.join(" "));
        return Ok(Outcome::Ok);
    }
    let sub = submit(&setup, only.as_deref())?;
    match (&sub.array_job, &sub.array) {
        (Some(id), Some(array)) => println!(
            "submitted array job {id} (shards {array} of {}): {}",
            setup.shards,
            setup.array_path().display()
        ),
        _ => println!("no shard has anything left to run; submitting only finalize"),
    }
    if !sub.round_jobs.is_empty() {
        println!(
            "submitted the search's rounds 1..{} as array jobs {}, each after the one before",
            sub.round_jobs.len(),
            sub.round_jobs.join(", ")
        );
    }
    println!(
        "submitted finalize job {}{}: {}",
        sub.finalize_job,
        sub.array_job.as_ref().map_or(String::new(), |id| format!(
            " (after array job {id} succeeds)"
        )),
        setup.finalize_path().display()
    );
    println!(
        "logs: {}; progress: safecast campaign status {}",
        setup.slurm_dir().join("logs").display(),
        setup.dir.display()
    );
    Ok(Outcome::Ok)
}
