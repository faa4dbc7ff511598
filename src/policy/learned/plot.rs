//! The loss curve of a training run as PNG: the logged step losses and the per-epoch
//! validation loss.

use std::path::Path;

use plotters::prelude::*;

use super::LearnedError;
use super::train::TrainState;

fn plot_err(path: &Path, e: impl std::fmt::Display) -> LearnedError {
    LearnedError::Io {
        path: path.display().to_string(),
        detail: format!("drawing the loss curve: {e}"),
    }
}

/// Draws the loss curve of `state` to `path` (PNG, 800×480).
pub fn loss_curve(state: &TrainState, path: &Path) -> Result<(), LearnedError> {
    let (width, height) = (800u32, 480u32);
    let mut rgb = vec![0u8; (width * height * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area(),
        state,
        path,
    )?;
    crate::files::write_rgb_png(path, width, height, &rgb).map_err(|e| plot_err(path, e))
}

fn draw(
    root: DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    state: &TrainState,
    path: &Path,
) -> Result<(), LearnedError> {
    let text = crate::font::font_available();
    let steps = &state.step_loss;
    let per_epoch = if state.epochs_done > 0 {
        state.optimiser_steps as f64 / state.epochs_done as f64
    } else {
        1.0
    };
    let val: Vec<(f64, f64)> = state
        .epoch_val_loss
        .iter()
        .enumerate()
        .filter_map(|(e, v)| v.map(|v| ((e + 1) as f64 * per_epoch, v)))
        .collect();
    let x_max = (state.optimiser_steps as f64).max(1.0);
    let y_max = steps
        .iter()
        .map(|s| s.1)
        .chain(val.iter().map(|v| v.1))
        .fold(0.0f64, f64::max)
        .max(1e-6)
        * 1.05;
    root.fill(&WHITE).map_err(|e| plot_err(path, e))?;
    let mut b = ChartBuilder::on(&root);
    b.margin(12);
    if text {
        b.caption("learned policy: L1 loss", ("sans-serif", 20))
            .x_label_area_size(36)
            .y_label_area_size(56);
    }
    let mut chart = b
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| plot_err(path, e))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("optimiser step")
            .y_desc("loss")
            .draw()
            .map_err(|e| plot_err(path, e))?;
    }
    let train_line = chart
        .draw_series(LineSeries::new(
            steps.iter().map(|&(s, l)| (s as f64, l)),
            RGBColor(31, 119, 180).stroke_width(2),
        ))
        .map_err(|e| plot_err(path, e))?;
    if text {
        train_line
            .label("train (mean of 25 steps)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(31, 119, 180)));
    }
    let val_line = chart
        .draw_series(LineSeries::new(
            val.iter().copied(),
            RGBColor(214, 39, 40).stroke_width(2),
        ))
        .map_err(|e| plot_err(path, e))?;
    if text {
        val_line
            .label("held-out episodes (per epoch)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], RGBColor(214, 39, 40)));
    }
    chart
        .draw_series(
            val.iter()
                .map(|&p| Circle::new(p, 4, RGBColor(214, 39, 40).filled())),
        )
        .map_err(|e| plot_err(path, e))?;
    if text {
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| plot_err(path, e))?;
    }
    root.present().map_err(|e| plot_err(path, e))
}
