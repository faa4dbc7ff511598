//! safecast: contrast sets for VLA failure detectors.
//!
//! The modules follow the pipeline (see README):
//! `bddl` → `scene` → `sim` → `render` → `perturb` → `policy` → `rollout` → `record`
//! → `dtw` → `campaign` → `dataset` → `probe` → `conformal` → `eval` → `report`.
//!
//! The pure core (`bddl`, `dtw`, `conformal`, `eval`, …) does no I/O; MuJoCo, sockets and
//! files stay at the edges.

pub mod bddl;
pub mod campaign;
pub mod cli;
pub mod conformal;
pub mod dataset;
pub mod demos;
pub mod detector;
pub mod dtw;
pub mod eval;
pub mod hash;
pub mod monitor;
pub mod perturb;
pub mod policy;
pub mod probe;
pub mod record;
pub mod render;
pub mod report;
pub mod rollout;
pub mod scene;
pub mod sim;
pub mod task;

#[cfg(test)]
mod properties;
