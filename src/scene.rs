//! Scenes: MJCF composed from the asset library, with objects placed from a task and a seed.

pub mod build;
pub mod camera;
pub mod compose;
pub mod edit;
pub mod goal;
pub mod place;

use std::path::PathBuf;

/// World z of the table top.
pub const TABLE_TOP_Z_M: f64 = 0.90;

pub use build::{INITS_PER_TASK, Scene, SceneOptions, SeedSpace, build, demo_seed, init_seed};
pub use compose::{AssetLibrary, ExtraAssets, Placed, VisualQuality};
pub use edit::{LightEdit, ModelEdit};

/// Errors while building a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {what}")]
    Fragment { path: PathBuf, what: String },
    #[error("cannot place `{object}`: {what}")]
    Placement { object: String, what: String },
    #[error("the settled scene violates `{predicate}` (placement seed {seed})")]
    InitViolated { predicate: String, seed: u64 },
    #[error("model edit: {what}")]
    Edit { what: String },
    #[error("simulation: {0}")]
    Sim(String),
}
