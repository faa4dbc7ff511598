//! `safecast render`: one camera frame as PNG, or a contact sheet of all tasks' first frames.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::Outcome;
use crate::perturb;
use crate::render::RenderProfile;
use crate::render::sheet::{ContactSheet, Tile};
use crate::rollout::select::select_tasks;
use crate::rollout::sheet::{SheetSpec, first_frame, variations_sheet};
use crate::scene::{self, AssetLibrary, SceneOptions};
use crate::task::TaskRegistry;

/// Arguments of `safecast render`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task index or name (ignored with --sheet, which shows all tasks).
    #[arg(long, default_value = "0")]
    pub task: String,
    /// Init index.
    #[arg(long, default_value_t = 0)]
    pub init: usize,
    /// Camera name: `agentview` or `eye_in_hand`.
    #[arg(long, default_value = "agentview")]
    pub camera: String,
    /// Square frame size in pixels.
    #[arg(long, default_value_t = 256, value_parser = super::value::px)]
    pub size: u32,
    /// Render profile.
    #[arg(long, value_enum, default_value_t = RenderProfile::Exact)]
    pub profile: RenderProfile,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// A contact sheet of the first frames of all tasks, from both cameras.
    #[arg(long)]
    pub sheet: bool,
    /// The `--suite` directory.
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// With --sheet: a variations sheet of this perturbation or pool for --task/--init
    /// (the source first, then one tile per member).
    #[arg(long)]
    pub perturbations: Option<String>,
    /// Perturbation directory (default: perturbations/).
    #[arg(long)]
    pub perturbation_dir: Option<PathBuf>,
    /// The `--robot` arm.
    #[command(flatten)]
    pub robot: super::flags::RobotArg,
    /// Tiles per row of a variations sheet.
    #[arg(long, default_value_t = 4)]
    pub columns: u32,
    /// The world (`--world`, `--libero-suite`, `--state`).
    #[command(flatten)]
    pub world: super::flags::WorldArg,
}

/// `safecast render --world libero`: one frame of LIBERO's world, as openpi's client sends it.
fn run_libero(args: &Args) -> anyhow::Result<Outcome> {
    use crate::scene::libero::{self, replay};
    anyhow::ensure!(
        !args.sheet && args.perturbations.is_none(),
        "--sheet and --perturbations are not available in the LIBERO world yet"
    );
    anyhow::ensure!(
        replay::camera_name(&args.camera).is_some(),
        "--camera must be agentview or eye_in_hand, not `{}`",
        args.camera
    );
    let lib = libero::LiberoRoot::locate()?;
    let task: usize = args
        .task
        .parse()
        .context("--task in the LIBERO world is a task index of --libero-suite")?;
    let (_, mut sim) = libero::start(
        &lib,
        &args.world.libero_suite,
        task,
        args.init,
        args.world.state.as_deref(),
        7,
    )?;
    let mut renderer = replay::renderer(&sim, args.size, args.profile)?;
    let img = replay::client_frame(&mut renderer, &mut sim, &args.camera)?;
    crate::files::write_rgb_png(&args.out, img.width(), img.height(), img.as_raw())
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?;
    Ok(Outcome::Ok)
}

/// [`variations_sheet`] with a progress bar over its tiles.
pub fn sheet_with_bar(
    set: &perturb::PerturbationSet,
    reg: &TaskRegistry,
    library: &AssetLibrary,
    spec: &SheetSpec<'_>,
) -> anyhow::Result<ContactSheet> {
    let bar = super::log::bar(0);
    let sheet = variations_sheet(set, reg, library, spec, |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    Ok(sheet)
}

/// Runs `safecast render`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    if args.world.is_libero()? {
        return run_libero(&args);
    }
    let reg = TaskRegistry::load(&args.suite.dir())?;
    let library = args.robot.library()?;
    let options = SceneOptions {
        quality: scene::VisualQuality {
            offscreen_px: args.size.max(256),
            ..scene::VisualQuality::default()
        },
        ..SceneOptions::default()
    };
    if let Some(pool) = &args.perturbations {
        anyhow::ensure!(args.sheet, "--perturbations needs --sheet");
        let dir = args
            .perturbation_dir
            .clone()
            .unwrap_or_else(perturb::default_dir);
        let set = perturb::PerturbationSet::load_dir(&dir)?;
        let task = select_tasks(&reg, &args.task)?
            .into_iter()
            .next()
            .context("no task selected")?;
        let spec = SheetSpec {
            pool,
            task,
            init: args.init,
            camera: &args.camera,
            size: args.size,
            profile: args.profile,
            columns: args.columns,
        };
        let sheet = sheet_with_bar(&set, &reg, &library, &spec)?;
        sheet.save(&args.out)?;
    } else if args.sheet {
        let bar = super::log::bar(reg.len() as u64);
        let mut sheet = ContactSheet::new(4, args.size);
        for task in &reg.tasks {
            let frames = first_frame(
                &library,
                task,
                args.init,
                &options,
                &["agentview", "eye_in_hand"],
                args.size,
                args.profile,
            )?;
            let labels = [
                format!("{}: agentview", task.index),
                format!("{}: eye_in_hand", task.index),
            ];
            for (frame, label) in frames.iter().zip(labels) {
                sheet.push(Tile {
                    image: frame.to_image(),
                    caption: label,
                });
            }
            bar.inc(1);
        }
        bar.finish_and_clear();
        sheet.save(&args.out)?;
    } else {
        let task = select_tasks(&reg, &args.task)?
            .into_iter()
            .next()
            .context("no task selected")?;
        let frames = first_frame(
            &library,
            task,
            args.init,
            &options,
            &[&args.camera],
            args.size,
            args.profile,
        )?;
        let frame = frames.first().context("no frame")?;
        std::fs::write(&args.out, frame.to_png()?)
            .with_context(|| format!("writing {}", args.out.display()))?;
    }
    tracing::info!("wrote {}", args.out.display());
    Ok(Outcome::Ok)
}
