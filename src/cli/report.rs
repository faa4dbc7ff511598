//! `safecast report DIR`: the campaign's web page, `DIR/report/index.html`, with a gallery of
//! evaluation episodes re-simulated in-process (`docs/report.md`). Also written at the end of
//! every campaign.

use std::path::PathBuf;

use crate::campaign::gallery::CameraChoice;
use crate::campaign::page::{PageInputs, PageOptions, write_page};
use crate::cli::Outcome;
use crate::scene::AssetLibrary;

/// Arguments of `safecast report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Campaign directory.
    pub dir: PathBuf,
    /// Episodes shown per kind (failures caught, failures missed, false alarms) and family.
    #[arg(long, default_value_t = 2)]
    pub per_kind: usize,
    /// Most clips in the gallery, one of every family and kind first (0: no limit).
    #[arg(long, default_value_t = crate::campaign::page::DEFAULT_MAX_CLIPS)]
    pub max_clips: usize,
    /// Cameras in the gallery's clips.
    #[arg(long, value_enum, default_value_t = CameraChoice::Both)]
    pub camera: CameraChoice,
    /// The `--policy-config` the campaign ran with (replays use the same settings).
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// The `--jobs` worker count (replays and encoding).
    #[command(flatten)]
    pub jobs: super::flags::Jobs,
    /// The `--perturbations` directory.
    #[command(flatten)]
    pub perturbations: super::flags::PerturbationsDir,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
}

/// Runs `safecast report`: exit 0 when the page has everything, 1 when it lists something
/// missing or a replay differs from its record, 2 when no page could be written.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    // Replays need the campaign's own arm.
    let library = match std::fs::read_to_string(args.dir.join("campaign.toml")) {
        Ok(text) => toml::from_str::<crate::campaign::CampaignConfig>(&text)
            .map_or_else(|_| Ok(AssetLibrary::bundled()), |c| c.library())?,
        Err(_) => AssetLibrary::bundled(),
    };
    let inputs = PageInputs {
        dir: &args.dir,
        library: &library,
        suite_dir: args.suite.dir(),
        perturbations_dir: args.perturbations.dir(),
        policy_cfg: args.policy_config.load()?,
        campaign: None,
    };
    let opts = PageOptions {
        per_kind: args.per_kind,
        max_clips: args.max_clips,
        cameras: args.camera,
        workers: args.jobs.workers(),
        ..PageOptions::default()
    };
    let r = write_page(&inputs, &opts)?;
    println!("{}", r.text());
    let clean = r.missing.is_empty() && r.checks.iter().all(|c| c.matches());
    Ok(if clean {
        Outcome::Ok
    } else {
        Outcome::ChecksFailed
    })
}
