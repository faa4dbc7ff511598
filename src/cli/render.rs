//! `safecast render`: one camera frame as PNG, or a contact sheet of all tasks' first frames.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::ProgressBar;

use crate::cli::Outcome;
use crate::cli::rollout::select_tasks;
use crate::render::sheet::{ContactSheet, Tile};
use crate::render::{Channels, Frame, RenderProfile, Renderer};
use crate::rollout::SETTLE_STEPS;
use crate::scene::{self, AssetLibrary, SceneOptions};
use crate::sim::SETTLE_ACTION;
use crate::task::{TaskRegistry, default_suite_dir};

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
    /// Suite directory.
    #[arg(long)]
    pub suite: Option<PathBuf>,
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

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load(&args.suite.clone().unwrap_or_else(default_suite_dir))?;
    let library = AssetLibrary::bundled();
    let options = SceneOptions {
        quality: scene::VisualQuality {
            offscreen_px: args.size.max(256),
            ..scene::VisualQuality::default()
        },
        ..SceneOptions::default()
    };
    if args.sheet {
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
