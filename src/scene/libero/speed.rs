//! Speed of the LIBERO world, for `safecast bench world`: control steps/s with and without
//! both cameras, beside the raw MuJoCo step and render cost of the same model.

use std::time::Instant;

use super::replay::{CAMERAS, client_frame, renderer};
use crate::render::{RenderError, RenderProfile, Renderer};
use crate::sim::{SETTLE_ACTION, SUBSTEPS, Sim, SimError};

/// Errors of a speed run.
#[derive(Debug, thiserror::Error)]
pub enum SpeedError {
    /// The simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
}

/// Raw physics: `mj_step` only, controls held, as control steps (25 substeps) per second.
pub fn raw_control_steps_per_sec(sim: &Sim, steps: usize) -> f64 {
    let mut copy = sim.clone_state();
    let t = Instant::now();
    copy.raw_steps(steps * SUBSTEPS);
    steps as f64 / t.elapsed().as_secs_f64()
}

/// Raw physics and raw rendering (`mjv_updateScene` + `mjr_render` + read-pixels) of both
/// cameras per control step, control steps per second.
pub fn raw_with_cameras_per_sec(
    sim: &Sim,
    steps: usize,
    size_px: u32,
    profile: RenderProfile,
) -> Result<f64, SpeedError> {
    let mut copy = sim.clone_state();
    let mut r = renderer(&copy, size_px, profile)?;
    let ids: Vec<usize> = CAMERAS
        .iter()
        .map(|(_, name)| Renderer::camera_id(copy.model(), name))
        .collect::<Result<_, _>>()?;
    let t = Instant::now();
    for _ in 0..steps {
        copy.raw_steps(SUBSTEPS);
        for &id in &ids {
            r.render_raw(copy.data_mut(), id, false)?;
        }
    }
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

/// Control steps/s under OSC_POSE (the settle action), with both cameras rendered and
/// turned to the client's orientation each step when `cameras` is given.
pub fn control_steps_per_sec(
    sim: &Sim,
    steps: usize,
    cameras: Option<(u32, RenderProfile)>,
) -> Result<f64, SpeedError> {
    let mut copy = sim.clone_state();
    let mut r = match cameras {
        Some((px, profile)) => Some(renderer(&copy, px, profile)?),
        None => None,
    };
    let t = Instant::now();
    for _ in 0..steps {
        copy.step_action(&SETTLE_ACTION)?;
        if let Some(r) = r.as_mut() {
            for (cam, _) in CAMERAS {
                client_frame(r, &mut copy, cam)?;
            }
        }
    }
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}
