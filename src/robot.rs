//! Robots from URDF: a robot description parsed with `urdf-rs` and written as the MJCF
//! fragment our scenes compose, with the [`ArmSpec`] the simulation drives it by.
//!
//! A robot comes from a TOML file (`examples/robots/*.toml`, or a campaign's `[robot]`
//! table; [`config`]) or from a bare `.urdf` (our Panda hand at its last link, the home pose
//! searched). [`load`] parses, checks and converts it ([`urdf`], [`fragment`]); the scene layer
//! puts the result into its asset library and, when asked, searches the home pose.
//!
//! What is kept of the URDF: links, joints (revolute, continuous, prismatic, fixed), joint
//! limits, inertials and geometry (box, cylinder, capsule, sphere, STL and OBJ meshes). A
//! visual mesh in another format (a COLLADA `.dae`) falls back to the link's collision
//! geometry, with a warning naming it; a collision mesh in another format is an error.
//! Element names get the prefix `robot/`, so no URDF name clashes with the scene's.

#![warn(missing_docs)]

pub mod config;
pub mod fragment;
pub mod urdf;

use std::path::{Path, PathBuf};

pub use crate::sim::ArmSpec;
pub use config::{GripperConfig, RobotConfig, RobotFile};

/// Default robot base position: where LIBERO mounts the Panda, in the world (table) frame.
pub const ROBOT_BASE_M: [f64; 3] = [-0.66, 0.0, 0.912];

/// Errors of loading a robot. Each names the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The robot TOML or the URDF cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A field of the robot TOML is malformed.
    #[error("{}:{line}:{col}: {field}: {message}", file.display())]
    Field {
        /// The TOML file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        col: usize,
        /// The field's path, e.g. `robot.home_qpos`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The URDF does not parse.
    #[error("{}: not a readable URDF: {message}", file.display())]
    Parse {
        /// The URDF.
        file: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The URDF's structure, or the robot config checked against it, is wrong.
    #[error("{}: {element}: {message}", file.display())]
    Element {
        /// The URDF (or the robot TOML, for a config field checked against the URDF).
        file: PathBuf,
        /// The element, e.g. `joint \`panda_joint3\`` or `robot.ee_link`.
        element: String,
        /// What is wrong.
        message: String,
    },
}

/// A robot ready to compose: its MJCF fragment and how to drive it.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// The URDF's robot name.
    pub name: String,
    /// The URDF it was made from.
    pub urdf: PathBuf,
    /// The MJCF fragment (`<mujoco>` with `<asset>`, `<worldbody>`, `<tendon>`,
    /// `<equality>` and `<actuator>` sections; `{pos}` is the base position).
    pub fragment: String,
    /// The arm's names and home pose (the search seed when `home_search` is set).
    pub arm: ArmSpec,
    /// Search a home pose that puts the tool where the Panda's home puts it.
    pub home_search: bool,
    /// Files the fragment reads (meshes), for hashing and for error messages.
    pub meshes: Vec<PathBuf>,
    /// Warnings raised while converting (visual meshes replaced by collision geometry).
    pub warnings: Vec<String>,
}

impl Robot {
    /// A stable content hash of what was composed (fragment text and arm spec), recorded
    /// with each rollout so a resume never mixes robots.
    pub fn content_hash(&self) -> u64 {
        crate::hash::fnv1a64_str(&format!("{}\n{:?}", self.fragment, self.arm))
    }

    /// A short label: the robot's name and its hash.
    pub fn label(&self) -> String {
        format!("{} ({:016x})", self.name, self.content_hash())
    }
}

/// Loads a robot from a TOML file (with a `[robot]` table) or a bare `.urdf`.
/// `package_path` resolves `package://` mesh paths and overrides the file's own.
pub fn load(path: &Path, package_path: Option<&Path>) -> Result<Robot, RobotError> {
    let is_urdf = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("urdf"));
    let (mut cfg, origin) = if is_urdf {
        (RobotConfig::for_urdf(path), path.to_path_buf())
    } else {
        let file = RobotFile::read(path)?;
        (file.robot.relative_to(path), path.to_path_buf())
    };
    if let Some(p) = package_path {
        cfg.package_path = Some(p.to_path_buf());
    }
    from_config(&cfg, &origin)
}

/// Converts a parsed robot config (paths already absolute or relative to the working
/// directory). `origin` is the file the config came from, for error messages.
pub fn from_config(cfg: &RobotConfig, origin: &Path) -> Result<Robot, RobotError> {
    let text = std::fs::read_to_string(&cfg.urdf).map_err(|source| RobotError::Io {
        path: cfg.urdf.clone(),
        source,
    })?;
    let parsed = urdf_rs::read_from_string(&text).map_err(|e| RobotError::Parse {
        file: cfg.urdf.clone(),
        message: e.to_string(),
    })?;
    let tree = urdf::Tree::new(&parsed, &cfg.urdf)?;
    let chain = tree.arm_chain(cfg, origin)?;
    fragment::write(&tree, &chain, cfg)
}
