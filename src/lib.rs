//! safecast: contrast sets for VLA failure detectors.
//!
//! The modules are layered along the pipeline ([`LAYERS`], leaves first): shared types and the
//! stable hash, then the building blocks (`parquet`, `mjcf`, `bddl`, `sim`, `render`, `dtw`,
//! `conformal`), then the stages that compose them (`task` → `robot` → `scene` → `perturb` →
//! `policy` → `record` → `rollout` → `dataset` → `probe` → `eval` → `detector` → `report` →
//! `campaign`), then `monitor`, `demos` and the CLI. A module uses only modules before it;
//! `tests/layers.rs` checks that on the sources.
//!
//! The pure core (`bddl`, `dtw`, `conformal`, `eval`, …) does no I/O; MuJoCo, sockets and
//! files stay at the edges.

// The habits, made mechanical: no unwrap/expect in library code (tests may), a
// `// SAFETY:` comment on every unsafe block, and a doc comment on every public item.
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
#![deny(clippy::undocumented_unsafe_blocks)]
#![warn(missing_docs)]

pub mod bddl;
pub mod campaign;
pub mod cli;
pub mod conformal;
pub mod dataset;
pub mod demos;
pub mod detector;
pub mod dtw;
pub mod eval;
pub mod files;
pub mod font;
pub mod hash;
pub mod mjcf;
pub mod monitor;
pub mod parquet;
pub mod perturb;
pub mod policy;
pub mod probe;
pub mod record;
pub mod render;
pub mod report;
pub mod robot;
pub mod rollout;
pub mod scene;
pub mod sim;
pub mod task;
pub mod types;

/// The layer order of the top-level modules, leaves first: a module's non-test code may name
/// (`crate::X`) only modules listed before it, so the module graph has no cycle.
pub const LAYERS: &[&str] = &[
    "types",
    "hash",
    "font",
    "files",
    "parquet",
    "mjcf",
    "bddl",
    "sim",
    "render",
    "dtw",
    "conformal",
    "task",
    "robot",
    "scene",
    "perturb",
    "policy",
    "record",
    "rollout",
    "dataset",
    "probe",
    "eval",
    "detector",
    "report",
    "campaign",
    "monitor",
    "demos",
    "cli",
];

#[cfg(test)]
mod properties;
