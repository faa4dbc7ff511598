//! The state file: the simulator's exact state, as `examples/libero_state.py` writes it from a
//! live LIBERO env. Loading one adds no warm-up steps.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::LiberoError;

/// `{"suite", "task", "init", "state", "fixtures", "controller"?}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateFile {
    /// The LIBERO suite, e.g. `libero_spatial`.
    pub suite: String,
    /// The task index in the suite.
    pub task: usize,
    /// The init the state started from.
    pub init: usize,
    /// `[time, qpos (nq), qvel (nv)]`.
    pub state: Vec<f64>,
    /// Fixture root bodies (`<fixture>_main`) and their poses `[x, y, z, qw, qx, qy, qz]`.
    pub fixtures: BTreeMap<String, [f64; 7]>,
    /// The OSC goal and the gripper's integrated command, which robosuite keeps outside
    /// MuJoCo's state. Absent: the controller starts at the state's own pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<ControllerState>,
}

/// robosuite's controller state outside MuJoCo's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerState {
    /// OSC position goal, world frame, metres.
    pub goal_pos: [f64; 3],
    /// OSC orientation goal, a world-frame rotation matrix, row-major.
    pub goal_ori: [f64; 9],
    /// The gripper's integrated command per finger actuator, in [-1, 1]. One value (what
    /// robosuite holds right after a reset) stands for both.
    pub gripper: Vec<f64>,
}

impl ControllerState {
    /// The gripper command of both finger actuators.
    pub fn gripper_pair(&self) -> [f64; 2] {
        match self.gripper[..] {
            [a, b] => [a, b],
            [a] => [a, a],
            _ => [0.0, 0.0],
        }
    }
}

impl StateFile {
    /// Reads and checks a state file.
    pub fn read(path: &Path) -> Result<Self, LiberoError> {
        let text = crate::files::read_to_string_capped(path, crate::files::MAX_META_BYTES)?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let file: StateFile =
            serde_path_to_error::deserialize(de).map_err(|e| LiberoError::State {
                path: path.to_path_buf(),
                what: format!("field `{}`: {}", e.path(), e.inner()),
            })?;
        let bad = file
            .state
            .iter()
            .chain(file.fixtures.values().flatten())
            .find(|v| !v.is_finite());
        if let Some(v) = bad {
            return Err(LiberoError::State {
                path: path.to_path_buf(),
                what: format!("a value is not finite ({v})"),
            });
        }
        Ok(file)
    }
}
