//! `safecast bench report DIR`: the cost of `safecast report` on a finished campaign: wall
//! time, CPU time, clips and bytes, against the targets of issue 26 (≤ 60 s on 2 cores, ≥ 30
//! clips, ≤ 50 MB). The page is written into a mirror of DIR (symbolic links to its records and
//! results), so DIR itself is never written.

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::campaign::page::{PageInputs, PageOptions, write_page};
use crate::campaign::scaling::{load_average, machine_cpu_secs, process_cpu_secs};
use crate::cli::Outcome;
use crate::scene::AssetLibrary;

/// Arguments of `safecast bench report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A finished campaign directory (read only).
    pub dir: PathBuf,
    /// Where the mirror and its page go (default: a fresh directory under the system's
    /// temporary directory, removed afterwards).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Episodes per kind and family in the gallery.
    #[arg(long, default_value_t = 2)]
    pub per_kind: usize,
    /// Most clips in the gallery, one of every family and kind first (0: no limit).
    #[arg(long, default_value_t = crate::campaign::page::DEFAULT_MAX_CLIPS)]
    pub max_clips: usize,
    /// The `--jobs` worker count.
    #[command(flatten)]
    pub jobs: super::super::flags::Jobs,
    /// The `--policy-config` the campaign ran with.
    #[command(flatten)]
    pub policy_config: super::super::flags::PolicyConfigArg,
}

/// Links everything of `dir` a page reads into `to`; `to/report/` is a real directory of links
/// to `dir/report/*` (not its page or clips).
fn mirror(dir: &Path, to: &Path) -> anyhow::Result<()> {
    let dir = dir
        .canonicalize()
        .with_context(|| dir.display().to_string())?;
    std::fs::create_dir_all(to.join("report")).with_context(|| to.display().to_string())?;
    let link = |from: &Path, name: &Path| -> anyhow::Result<()> {
        if from.exists() {
            std::os::unix::fs::symlink(from, name)
                .with_context(|| format!("linking {}", name.display()))?;
        }
        Ok(())
    };
    for name in [
        "campaign.toml",
        "summary.json",
        "rejection.jsonl",
        "detector_eval.md",
        "conditions.md",
        "rollouts",
        "detector",
    ] {
        link(&dir.join(name), &to.join(name))?;
    }
    if let Ok(rd) = std::fs::read_dir(dir.join("report")) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_file() && p.file_name().is_some_and(|n| n != "index.html") {
                link(&p, &to.join("report").join(e.file_name()))?;
            }
        }
    }
    Ok(())
}

/// Runs `safecast bench report`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let tmp = std::env::temp_dir().join(format!("safecast-bench-report-{}", std::process::id()));
    let out = args.out.clone().unwrap_or_else(|| tmp.clone());
    if out.exists() {
        anyhow::bail!("{}: exists; give a fresh --out", out.display());
    }
    mirror(&args.dir, &out)?;
    let library = AssetLibrary::bundled();
    let inputs = PageInputs {
        dir: &out,
        library: &library,
        suite_dir: crate::task::default_suite_dir(),
        perturbations_dir: crate::perturb::default_dir(),
        policy_cfg: args.policy_config.load()?,
        campaign: None,
    };
    let opts = PageOptions {
        per_kind: args.per_kind,
        max_clips: args.max_clips,
        workers: args.jobs.workers(),
        ..PageOptions::default()
    };
    let load_before = load_average();
    let machine0 = machine_cpu_secs();
    let cpu0 = process_cpu_secs();
    let r = write_page(&inputs, &opts)?;
    let cpu = process_cpu_secs() - cpu0;
    let machine = machine0.zip(machine_cpu_secs()).map(|(a, b)| b - a);
    println!("{}", r.text());
    let mb = r.bytes as f64 / 1e6;
    println!(
        "safecast report {}: {:.1} s wall, {cpu:.1} s CPU of this process ({} workers), {} clips, {mb:.1} MB",
        args.dir.display(),
        r.secs,
        opts.workers,
        r.clips
    );
    if let Some(m) = machine {
        println!(
            "machine: {m:.1} busy CPU seconds meanwhile (all processes); load average before {:?}, after {:?}",
            load_before.unwrap_or_default(),
            load_average().unwrap_or_default()
        );
    }
    let yes = |b: bool| if b { "yes" } else { "NO" };
    println!(
        "targets: <= 60 s {}, >= 30 clips {}, <= 50 MB {}",
        yes(r.secs <= 60.0),
        yes(r.clips >= 30),
        yes(mb <= 50.0)
    );
    if args.out.is_none() {
        let _ = std::fs::remove_dir_all(&tmp);
    } else {
        println!("page: {}", r.index.display());
    }
    Ok(Outcome::Ok)
}
