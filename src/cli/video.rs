//! `safecast video ROLLOUT.mcap --out F.png [--camera agentview|eye_in_hand|both]
//! [--score DETECTOR]`: one episode as an animated PNG, from its recorded frames or, for a
//! campaign record of an in-process policy, by replaying it (`docs/report.md`).

use std::path::PathBuf;

use crate::campaign::gallery::{CameraChoice, VideoRequest, episode_video};
use crate::cli::Outcome;
use crate::report::video::Layout;
use crate::scene::AssetLibrary;

/// Arguments of `safecast video`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rollout record.
    pub rollout: PathBuf,
    /// The animated PNG to write (`.png` or `.apng`).
    #[arg(long)]
    pub out: PathBuf,
    /// Cameras, side by side.
    #[arg(long, value_enum, default_value_t = CameraChoice::Both)]
    pub camera: CameraChoice,
    /// A saved detector (`DIR/detector`): its score, band and alarm go under the frames.
    #[arg(long, value_name = "DETECTOR")]
    pub score: Option<PathBuf>,
    /// Side of each camera tile, pixels.
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Display time of one frame, ms.
    #[arg(long, default_value_t = 150)]
    pub frame_ms: u32,
    /// The `--policy-config` of the campaign (a replay uses the same settings).
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// The `--perturbations` directory.
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
}

/// Runs `safecast video`: exit 1 when a replay differs from its record.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    if !(16..=1024).contains(&args.size) {
        anyhow::bail!("--size {}: must be in 16..=1024", args.size);
    }
    let library = AssetLibrary::bundled();
    let req = VideoRequest {
        rollout: &args.rollout,
        out: &args.out,
        cameras: args.camera,
        detector: args.score.as_deref(),
        layout: Layout {
            tile_px: args.size,
            frame_ms: args.frame_ms,
            ..Layout::default()
        },
        library: &library,
        suite_dir: args.suite.dir(),
        perturbations_dir: args.perturbations.dir(),
        policy_cfg: args.policy_config.load()?,
    };
    let r = episode_video(&req)?;
    println!(
        "{}: {} frames from {}, {:.0} kB",
        args.out.display(),
        r.frames,
        r.source,
        r.bytes as f64 / 1e3
    );
    if let Some((i, step)) = r.alarm {
        let at = step.map_or(String::new(), |s| format!(" (control step {s})"));
        println!("alarm at inference {i}{at}");
    } else if args.score.is_some() {
        println!("no alarm");
    }
    match &r.check {
        Some(c) => {
            println!("{}", c.text());
            Ok(if c.matches() {
                Outcome::Ok
            } else {
                Outcome::ChecksFailed
            })
        }
        None => Ok(Outcome::Ok),
    }
}
