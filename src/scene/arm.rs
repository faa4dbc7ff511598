//! A robot from a URDF in the scene: its home-pose search against the bundled Panda's.
//!
//! The search puts the new arm's tool where the Panda's home pose puts it (same position and
//! orientation, in the world frame) by kinematic damped-least-squares steps from the
//! config's seed ([`Sim::ik_step`]), on the robot composed alone in the world template.

use std::sync::Arc;

use mujoco_rs::prelude::MjModel;
use nalgebra::{UnitQuaternion, Vector3};

use super::{AssetLibrary, ExtraAssets, SceneError, VisualQuality};
use crate::robot::{ROBOT_BASE_M, Robot};
use crate::sim::{ArmSpec, Sim};

/// Kinematic steps the search takes at most.
const MAX_STEPS: usize = 3000;
/// Residual position error accepted, metres.
const POS_TOL_M: f64 = 1e-4;
/// Residual orientation error accepted, radians.
const ROT_TOL_RAD: f64 = 1e-3;

/// The robot composed alone (no objects) in `library`'s world template.
fn robot_alone(library: &AssetLibrary, spec: &ArmSpec) -> Result<Sim, SceneError> {
    let base = Vector3::new(ROBOT_BASE_M[0], ROBOT_BASE_M[1], ROBOT_BASE_M[2]);
    let quality = VisualQuality {
        offscreen_px: 64,
        shadow_size: 0,
        offsamples: 0,
    };
    let xml = library.compose(&base, &[], &quality, &ExtraAssets::default())?;
    let model = MjModel::from_xml_string(&xml)
        .map_err(|e| SceneError::Sim(format!("cannot compile the robot: {e}")))?;
    Sim::from_model_with(Arc::new(model), spec).map_err(|e| SceneError::Sim(e.to_string()))
}

/// The bundled Panda's tool pose at its home joints, in the world frame.
pub fn panda_home_tool(
    library: &AssetLibrary,
) -> Result<(Vector3<f64>, UnitQuaternion<f64>), SceneError> {
    let panda = AssetLibrary::new(library.root());
    let sim = robot_alone(&panda, &ArmSpec::panda())?;
    Ok((sim.tool_pos_m(), sim.tool_quat()))
}

/// `robot` with the home pose that puts its tool at the Panda's home tool pose.
pub fn search_home(library: &AssetLibrary, mut robot: Robot) -> Result<Robot, SceneError> {
    let (pos_m, quat) = panda_home_tool(library)?;
    let mut seeded = robot.clone();
    seeded.home_search = false;
    let with = library.with_robot(seeded)?;
    let mut sim = robot_alone(&with, &robot.arm)?;
    let (mut pos_err, mut rot_err) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..MAX_STEPS {
        (pos_err, rot_err) = sim.ik_step(&pos_m, &quat);
        if pos_err < POS_TOL_M && rot_err < ROT_TOL_RAD {
            break;
        }
    }
    if !(pos_err < POS_TOL_M && rot_err < ROT_TOL_RAD) {
        return Err(SceneError::HomeSearch {
            robot: robot.name.clone(),
            pos_err_m: pos_err,
            rot_err_rad: rot_err,
        });
    }
    robot.arm.home_qpos = sim.arm_qpos();
    Ok(robot)
}

/// The start joints of a scene: the arm's home pose plus `offset_rad` on its first joints
/// (the `robot_init` shifts), kept within the joint ranges.
pub fn start_qpos(sim: &Sim, home: &[f64], offset_rad: Option<&[f64; 7]>) -> Vec<f64> {
    let Some(offset) = offset_rad else {
        return home.to_vec();
    };
    let ranges = sim.arm_joint_ranges();
    home.iter()
        .zip(&ranges)
        .enumerate()
        .map(|(i, (&q, range))| {
            let v = q + offset.get(i).copied().unwrap_or(0.0);
            match range {
                Some((lo, hi)) => v.clamp(*lo, *hi),
                None => v,
            }
        })
        .collect()
}
