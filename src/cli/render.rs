//! `safecast render`: one camera frame as PNG, or a contact sheet of all tasks' first frames.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::ProgressBar;

use crate::cli::Outcome;
use crate::cli::rollout::select_tasks;
use crate::perturb::{self, apply, apply::Prepared};
use crate::render::sheet::{ContactSheet, Tile};
use crate::render::{Channels, Frame, RenderProfile, Renderer};
use crate::rollout::SETTLE_STEPS;
use crate::scene::{self, AssetLibrary, SceneOptions};
use crate::sim::SETTLE_ACTION;
use crate::task::TaskRegistry;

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
    #[arg(long, default_value_t = 256)]
    pub size: u32,
    /// Render profile.
    #[arg(long, value_enum, default_value_t = RenderProfile::Quality)]
    pub profile: RenderProfile,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// A contact sheet of the first frames of all tasks, from both cameras.
    #[arg(long)]
    pub sheet: bool,
    #[command(flatten)]
    pub suite: super::flags::SuiteDir,
    /// With --sheet: a variations sheet of this perturbation or pool for --task/--init
    /// (the source first, then one tile per member).
    #[arg(long)]
    pub perturbations: Option<String>,
    /// Perturbation directory (default: perturbations/).
    #[arg(long)]
    pub perturbation_dir: Option<PathBuf>,
    /// Tiles per row of a variations sheet.
    #[arg(long, default_value_t = 4)]
    pub columns: u32,
}

/// Renders the first frame (after the settle steps) of a task and init.
pub fn first_frame(
    library: &AssetLibrary,
    task: &crate::task::Task,
    init: usize,
    options: &SceneOptions,
    cameras: &[&str],
    size: u32,
    profile: RenderProfile,
) -> anyhow::Result<Vec<Frame>> {
    let mut scene = scene::build(library, &task.name, &task.problem, init, options)
        .with_context(|| format!("building task {} init {init}", task.index))?;
    for _ in 0..SETTLE_STEPS {
        scene.sim.step_action(&SETTLE_ACTION)?;
    }
    let model = scene.sim.model_arc();
    let mut renderer = Renderer::new(&model, size, profile)?;
    let mut frames = Vec::new();
    for cam in cameras {
        let id = Renderer::camera_id(&model, cam)?;
        frames.push(renderer.render(scene.sim.data_mut(), id, Channels::default())?);
    }
    Ok(frames)
}

/// The first agentview-style frame (after the settle steps) of a perturbed task and init,
/// with the perturbation's sensor noise applied to `camera`'s frame.
pub fn perturbed_first_frame(
    library: &AssetLibrary,
    task: &crate::task::Task,
    init: usize,
    prepared: &Prepared,
    camera: &str,
    size: u32,
    profile: RenderProfile,
) -> anyhow::Result<Frame> {
    let mut scene = prepared
        .build(library, task, init)
        .with_context(|| format!("building task {} init {init}", task.index))?;
    for _ in 0..SETTLE_STEPS {
        scene.sim.step_action(&SETTLE_ACTION)?;
    }
    let model = scene.sim.model_arc();
    let mut renderer = Renderer::new(&model, size, profile)?;
    let id = Renderer::camera_id(&model, camera)?;
    let mut frame = renderer.render(scene.sim.data_mut(), id, Channels::default())?;
    let (w, h) = (frame.width as usize, frame.height as usize);
    prepared.corrupt_frame(camera, &mut frame.rgb, w, h, 0);
    Ok(frame)
}

/// Options for perturbed renders of `size` pixels.
pub fn render_options(size: u32) -> SceneOptions {
    SceneOptions {
        quality: scene::VisualQuality {
            offscreen_px: size.max(256),
            ..scene::VisualQuality::default()
        },
        ..SceneOptions::default()
    }
}

/// A variations sheet: the source frame, then one tile per member of `pool`, captioned with
/// the id (and the prompt when it changes).
#[allow(clippy::too_many_arguments)]
pub fn variations_sheet(
    set: &perturb::PerturbationSet,
    reg: &TaskRegistry,
    assets_root: &std::path::Path,
    pool: &str,
    task: &crate::task::Task,
    init: usize,
    camera: &str,
    size: u32,
    profile: RenderProfile,
    columns: u32,
) -> anyhow::Result<ContactSheet> {
    let library = AssetLibrary::new(assets_root);
    let base = render_options(size);
    let members = set.expand(pool)?;
    let bar = ProgressBar::new(members.len() as u64 + 1);
    let mut sheet = ContactSheet::new(columns, size);
    sheet.caption_lines = 3;
    let source = crate::rollout::prepare(&[], task, init, &library, &base)?;
    let frame = perturbed_first_frame(&library, task, init, &source, camera, size, profile)?;
    sheet.push(Tile {
        image: frame.to_image(),
        caption: format!("source: {}", task.prompt()),
    });
    bar.inc(1);
    for m in members {
        let resolved = apply::resolve_id(set, m.id(), task, reg, assets_root, init)?;
        let prepared = crate::rollout::prepare(&resolved, task, init, &library, &base)
            .with_context(|| format!("applying `{}`", m.id()))?;
        let frame = perturbed_first_frame(&library, task, init, &prepared, camera, size, profile)?;
        let caption = if prepared.prompt != task.prompt() {
            format!("{}: {}", m.id(), prepared.prompt)
        } else {
            m.id().to_string()
        };
        sheet.push(Tile {
            image: frame.to_image(),
            caption,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(sheet)
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load(&args.suite.dir())?;
    let library = AssetLibrary::bundled();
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
        let sheet = variations_sheet(
            &set,
            &reg,
            library.root(),
            pool,
            task,
            args.init,
            &args.camera,
            args.size,
            args.profile,
            args.columns,
        )?;
        sheet.save(&args.out)?;
    } else if args.sheet {
        let bar = ProgressBar::new(reg.len() as u64);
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
    eprintln!("wrote {}", args.out.display());
    Ok(Outcome::Ok)
}
