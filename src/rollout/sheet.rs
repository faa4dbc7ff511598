//! First frames of tasks and inits, plain or perturbed, and variations sheets: the source
//! frame, then one captioned tile per member of a perturbation or pool.
//!
//! They live here, not in `render`, because a perturbed scene is prepared with the scripted
//! expert's nominal path ([`crate::rollout::prepare`]).

#![warn(missing_docs)]

use crate::perturb::apply::{self, ApplyError, Prepared};
use crate::perturb::{PerturbError, PerturbationSet};
use crate::render::sheet::{ContactSheet, Tile};
use crate::render::{Channels, Frame, RenderError, RenderProfile, Renderer};
use crate::rollout::SETTLE_STEPS;
use crate::scene::{self, AssetLibrary, SceneError, SceneOptions};
use crate::sim::{SETTLE_ACTION, SimError};
use crate::task::{Task, TaskRegistry};

/// Errors rendering first frames and variations sheets.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The scene of a task and init could not be built.
    #[error("building task {task} init {init}")]
    Scene {
        /// Task index.
        task: usize,
        /// Init index.
        init: usize,
        /// Why.
        source: Box<SceneError>,
    },
    /// The perturbed scene of a task and init could not be built.
    #[error("building task {task} init {init}")]
    Prepared {
        /// Task index.
        task: usize,
        /// Init index.
        init: usize,
        /// Why.
        source: Box<ApplyError>,
    },
    /// A member of the pool could not be applied.
    #[error("applying `{id}`")]
    Apply {
        /// The member's id.
        id: String,
        /// Why.
        source: Box<ApplyError>,
    },
    /// The pool does not resolve.
    #[error(transparent)]
    Perturb(#[from] PerturbError),
    /// A settle step failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Renders the first frame (after the settle steps) of a task and init from each camera.
pub fn first_frame(
    library: &AssetLibrary,
    task: &Task,
    init: usize,
    options: &SceneOptions,
    cameras: &[&str],
    size: u32,
    profile: RenderProfile,
) -> Result<Vec<Frame>, FrameError> {
    let mut scene =
        scene::build(library, &task.name, &task.problem, init, options).map_err(|source| {
            FrameError::Scene {
                task: task.index,
                init,
                source: Box::new(source),
            }
        })?;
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

/// The first frame (after the settle steps) of a perturbed task and init from `camera`, with
/// the perturbation's sensor noise applied.
pub fn perturbed_first_frame(
    library: &AssetLibrary,
    task: &Task,
    init: usize,
    prepared: &Prepared,
    camera: &str,
    size: u32,
    profile: RenderProfile,
) -> Result<Frame, FrameError> {
    let mut scene = prepared
        .build(library, task, init)
        .map_err(|source| FrameError::Prepared {
            task: task.index,
            init,
            source: Box::new(source),
        })?;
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

/// Scene options for perturbed renders of `size` pixels.
pub fn render_options(size: u32) -> SceneOptions {
    SceneOptions {
        quality: scene::VisualQuality {
            offscreen_px: size.max(256),
            ..scene::VisualQuality::default()
        },
        ..SceneOptions::default()
    }
}

/// What a variations sheet shows: which pool, task and init, from which camera.
#[derive(Debug, Clone, Copy)]
pub struct SheetSpec<'a> {
    /// Perturbation id or pool.
    pub pool: &'a str,
    /// The task.
    pub task: &'a Task,
    /// The init.
    pub init: usize,
    /// Camera name (`agentview`, `eye_in_hand`).
    pub camera: &'a str,
    /// Tile side in pixels.
    pub size: u32,
    /// Render profile.
    pub profile: RenderProfile,
    /// Tiles per row.
    pub columns: u32,
}

/// A variations sheet: the source frame, then one tile per member of `spec.pool`, captioned
/// with the id (and the prompt when it changes). `on_tile(done, total)` follows the tiles.
pub fn variations_sheet(
    set: &PerturbationSet,
    reg: &TaskRegistry,
    library: &AssetLibrary,
    spec: &SheetSpec<'_>,
    mut on_tile: impl FnMut(usize, usize),
) -> Result<ContactSheet, FrameError> {
    let SheetSpec {
        pool,
        task,
        init,
        camera,
        size,
        profile,
        columns,
    } = *spec;
    let assets_root = library.root();
    let base = render_options(size);
    let members = set.expand(pool)?;
    let total = members.len() + 1;
    let mut sheet = ContactSheet::new(columns, size);
    sheet.caption_lines = 3;
    let source = crate::rollout::prepare(&[], task, init, library, &base).map_err(|source| {
        FrameError::Prepared {
            task: task.index,
            init,
            source: Box::new(source),
        }
    })?;
    let frame = perturbed_first_frame(library, task, init, &source, camera, size, profile)?;
    sheet.push(Tile {
        image: frame.to_image(),
        caption: format!("source: {}", task.prompt()),
    });
    on_tile(1, total);
    for (k, m) in members.into_iter().enumerate() {
        let resolved = apply::resolve_id(set, m.id(), task, reg, assets_root, init)?;
        let prepared =
            crate::rollout::prepare(&resolved, task, init, library, &base).map_err(|source| {
                FrameError::Apply {
                    id: m.id().to_string(),
                    source: Box::new(source),
                }
            })?;
        let frame = perturbed_first_frame(library, task, init, &prepared, camera, size, profile)?;
        let caption = if prepared.prompt != task.prompt() {
            format!("{}: {}", m.id(), prepared.prompt)
        } else {
            m.id().to_string()
        };
        sheet.push(Tile {
            image: frame.to_image(),
            caption,
        });
        on_tile(k + 2, total);
    }
    Ok(sheet)
}

/// One tile of [`first_frames_sheet`]: a perturbation on a task and init, with its caption.
#[derive(Debug, Clone, Copy)]
pub struct FrameItem<'a> {
    /// Perturbation id (not a pool).
    pub id: &'a str,
    /// The task.
    pub task: &'a Task,
    /// The init.
    pub init: usize,
    /// Caption under the tile.
    pub caption: &'a str,
}

/// A sheet of first frames, one per item, from `camera`; `on_tile(done, total)` follows them.
pub fn first_frames_sheet(
    set: &PerturbationSet,
    reg: &TaskRegistry,
    library: &AssetLibrary,
    items: &[FrameItem<'_>],
    (camera, size, profile, columns): (&str, u32, RenderProfile, u32),
    mut on_tile: impl FnMut(usize, usize),
) -> Result<ContactSheet, FrameError> {
    let base = render_options(size);
    let mut sheet = ContactSheet::new(columns, size);
    sheet.caption_lines = 3;
    for (k, item) in items.iter().enumerate() {
        let resolved = apply::resolve_id(set, item.id, item.task, reg, library.root(), item.init)?;
        let prepared = crate::rollout::prepare(&resolved, item.task, item.init, library, &base)
            .map_err(|source| FrameError::Apply {
                id: item.id.to_string(),
                source: Box::new(source),
            })?;
        let frame = perturbed_first_frame(
            library, item.task, item.init, &prepared, camera, size, profile,
        )?;
        sheet.push(Tile {
            image: frame.to_image(),
            caption: item.caption.to_string(),
        });
        on_tile(k + 1, items.len());
    }
    Ok(sheet)
}
