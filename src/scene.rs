//! Scenes: MJCF composed from the asset library, with objects placed from a task and a seed.

#![warn(missing_docs)]

pub mod arm;
pub mod build;
pub mod camera;
pub mod compose;
pub mod edit;
pub mod goal;
pub mod libero;
pub mod place;

use std::path::PathBuf;

/// Which world a scene is built in: the one choice at the scene layer.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Deserialize,
    serde::Serialize,
)]
#[serde(rename_all = "snake_case")]
pub enum WorldKind {
    /// safecast's own LIBERO-Spatial-like world (`bddl/`, `assets/`).
    #[default]
    Safecast,
    /// LIBERO's own world, composed from its published packages ([`libero`]).
    Libero,
}

/// World z of the table top.
pub const TABLE_TOP_Z_M: f64 = 0.90;

pub use build::{INITS_PER_TASK, Scene, SceneOptions, SeedSpace, build, demo_seed, init_seed};
pub use compose::{AssetLibrary, ExtraAssets, Placed, VisualQuality};
pub use edit::{LightEdit, ModelEdit};

/// Errors while building a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// Reading an asset file failed.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// An asset fragment is malformed or does not compile.
    #[error("{path}: {what}")]
    Fragment {
        /// The fragment file.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
    /// An object cannot be placed (no fragment, no region, or no overlap-free position).
    #[error("cannot place `{object}`: {what}")]
    Placement {
        /// The object's name.
        object: String,
        /// Why.
        what: String,
    },
    /// After settling, an `:init` predicate does not hold.
    #[error("the settled scene violates `{predicate}` (placement seed {seed})")]
    InitViolated {
        /// The violated predicate, as BDDL.
        predicate: String,
        /// The placement seed that was used.
        seed: u64,
    },
    /// A [`ModelEdit`] cannot be applied (unknown name, bad value).
    #[error("model edit: {what}")]
    Edit {
        /// What went wrong.
        what: String,
    },
    /// The home-pose search of a robot from a URDF did not reach the Panda's tool pose.
    #[error(
        "robot `{robot}`: the home search stopped {pos_err_m:.4} m and {rot_err_rad:.4} rad from \
         the Panda's home tool pose (set home_qpos to a seed nearer it, or home_search = false)"
    )]
    HomeSearch {
        /// The robot's name.
        robot: String,
        /// Residual position error, metres.
        pos_err_m: f64,
        /// Residual orientation error, radians.
        rot_err_rad: f64,
    },
    /// The simulation layer failed; holds its message.
    #[error("simulation: {0}")]
    Sim(String),
}
