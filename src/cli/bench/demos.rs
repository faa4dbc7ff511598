//! `safecast bench demos`: episodes per minute of `safecast demos` at each image size, and the
//! ratio to bare rollouts of the same episodes (both cameras rendered every step, nothing
//! written) on the same workers.

use crate::cli::Outcome;
use crate::demos::DemoRequest;
use crate::render::RenderProfile;
use crate::rollout::batch::worker_count;
use crate::rollout::cameras::CameraConfig;
use crate::rollout::select::parse_indices;
use crate::rollout::select::select_tasks;
use crate::scene::{AssetLibrary, SeedSpace};
use crate::task::TaskRegistry;

/// Arguments of `safecast bench demos`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Image sizes (px), comma-separated.
    #[arg(long, default_value = "128,256", value_delimiter = ',')]
    pub sizes: Vec<u32>,
    /// Tasks of the episodes.
    #[arg(long, default_value = "0..4")]
    pub task: String,
    /// Demo inits of each task.
    #[arg(long, default_value = "0..1")]
    pub inits: String,
    /// Worker threads (default: all cores), the same for both measurements.
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// Runs `safecast bench demos`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load_default()?;
    let tasks: Vec<_> = select_tasks(&reg, &args.task)?
        .into_iter()
        .cloned()
        .collect();
    let inits = parse_indices(&args.inits, 100_000).map_err(|e| anyhow::anyhow!("--inits: {e}"))?;
    let workers = worker_count(args.jobs);
    let library = AssetLibrary::bundled();
    println!(
        "workers {workers}, {} tasks x {} demo inits",
        tasks.len(),
        inits.len()
    );
    println!("size_px  episodes  rollout_ep_per_min  demos_ep_per_min  ratio  MiB_per_episode");
    for size in &args.sizes {
        let tmp = tempfile_dir()?;
        let req = DemoRequest {
            tasks: tasks.clone(),
            inits: inits.clone(),
            perturb: None,
            cameras: CameraConfig {
                size_px: *size,
                profile: RenderProfile::Fast,
            },
            rotate_180: true,
            seed_space: SeedSpace::Demo,
            skip_noops: false,
            dart_noise: 0.0,
            dagger: None,
            max_steps: crate::rollout::MAX_STEPS,
            out: tmp.join("dataset"),
        };
        let f = crate::demos::bench::run(&library, req, workers)?;
        std::fs::remove_dir_all(&tmp).ok();
        println!(
            "{:>7}  {:>8}  {:>18.1}  {:>16.1}  {:>5.2}  {:>15.2}",
            f.size_px,
            f.episodes,
            f.rollout_per_min,
            f.demos_per_min,
            f.ratio(),
            f.bytes_per_episode / (1024.0 * 1024.0)
        );
    }
    Ok(Outcome::Ok)
}

/// A fresh directory under the system temp dir.
fn tempfile_dir() -> anyhow::Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!(
        "safecast-bench-demos-{}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    ));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}
