//! PNG and SVG plots with plotters: F1 vs α, cumulative ROC-AUC vs α, PR curves (mean and p10–p90).
//!
//! Text needs a TrueType font. It is loaded at run time (no system font library): `$SAFECAST_FONT`, else
//! DejaVu Sans or Liberation Sans from the usual Debian paths (package `fonts-dejavu-core`). Without a
//! font, plots are drawn without any text.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Band, ReportError, f1_bands, pr_bands, roc_bands};
use crate::eval::experiment::{ExperimentResult, RECALL_GRID_STEPS};

pub use crate::font::font_available;

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One line with its band.
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// x values.
    pub x: Vec<f64>,
    /// The band at each x.
    pub band: Vec<Band>,
}

/// A line plot with bands.
pub struct LinePlot {
    /// Title above the plot.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// y-axis label.
    pub y_label: String,
    /// Shown x range `(min, max)`.
    pub x_range: (f64, f64),
    /// Shown y range `(min, max)`.
    pub y_range: (f64, f64),
    /// The lines.
    pub series: Vec<Series>,
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    plot: &LinePlot,
    text: bool,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    root.fill(&WHITE).map_err(e)?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(12);
    if text {
        builder
            .caption(&plot.title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(55);
    }
    let mut chart = builder
        .build_cartesian_2d(
            plot.x_range.0..plot.x_range.1,
            plot.y_range.0..plot.y_range.1,
        )
        .map_err(e)?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc(plot.x_label.as_str())
            .y_desc(plot.y_label.as_str())
            .label_style(("sans-serif", 14));
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw().map_err(e)?;
    for (i, s) in plot.series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        let mut poly: Vec<(f64, f64)> = s.x.iter().zip(&s.band).map(|(&x, b)| (x, b.p90)).collect();
        poly.extend(s.x.iter().zip(&s.band).rev().map(|(&x, b)| (x, b.p10)));
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly,
                color.mix(0.18).filled(),
            )))
            .map_err(e)?;
        let line = chart
            .draw_series(LineSeries::new(
                s.x.iter().zip(&s.band).map(|(&x, b)| (x, b.mean)),
                color.stroke_width(2),
            ))
            .map_err(e)?;
        if text {
            line.label(s.name.as_str()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)?;
    Ok(())
}

/// Writes `<base>.png` and `<base>.svg`.
pub fn write_line_plot(plot: &LinePlot, base: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let text = font_available();
    let png = base.with_extension("png");
    let svg = base.with_extension("svg");
    let size = (900, 560);
    let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area(),
        plot,
        text,
    )
    .and_then(|()| crate::files::write_rgb_png(&png, size.0, size.1, &rgb))
    .map_err(|message| ReportError::Plot {
        path: png.clone(),
        message,
    })?;
    draw(SVGBackend::new(&svg, size).into_drawing_area(), plot, text).map_err(|message| {
        ReportError::Plot {
            path: svg.clone(),
            message,
        }
    })?;
    Ok(vec![png, svg])
}

/// The standard figures of a report: F1 and cumulative ROC-AUC vs α, PR, early warning.
pub fn write_plots(res: &ExperimentResult, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let seeds = res.seeds.len();
    let alpha_max = res.alphas.last().copied().unwrap_or(1.0);
    let mk = |f: &dyn Fn(&str) -> Vec<Band>, x: &[f64]| -> Vec<Series> {
        res.configs
            .iter()
            .map(|c| Series {
                name: c.clone(),
                x: x.to_vec(),
                band: f(c),
            })
            .collect()
    };
    let mut out = Vec::new();
    let f1 = LinePlot {
        title: format!("F1 vs α (mean, p10–p90 over {seeds} seeds)"),
        x_label: "α".into(),
        y_label: "F1".into(),
        x_range: (0.0, alpha_max),
        y_range: (0.0, 1.0),
        series: mk(&|c| f1_bands(res, c), &res.alphas),
    };
    out.extend(write_line_plot(&f1, &dir.join("f1_vs_alpha"))?);
    let roc = LinePlot {
        title: format!("Cumulative α-sweep ROC-AUC vs α ({seeds} seeds)"),
        x_label: "α".into(),
        y_label: "cumulative ROC-AUC".into(),
        x_range: (0.0, alpha_max),
        y_range: (0.0, 1.0),
        series: mk(&|c| roc_bands(res, c), &res.alphas),
    };
    out.extend(write_line_plot(&roc, &dir.join("roc_vs_alpha"))?);
    let recall: Vec<f64> = (0..=RECALL_GRID_STEPS)
        .map(|k| k as f64 / RECALL_GRID_STEPS as f64)
        .collect();
    // Configurations sharing a probe have the same PR curve: draw it once, named "C1 = C3".
    let mut pr_series: Vec<Series> = Vec::new();
    for s in mk(&|c| pr_bands(res, c), &recall) {
        match pr_series.iter_mut().find(|o| o.band == s.band) {
            Some(o) => o.name = format!("{} = {}", o.name, s.name),
            None => pr_series.push(s),
        }
    }
    let pr = LinePlot {
        title: format!("Precision–recall, threshold sweep of max score ({seeds} seeds)"),
        x_label: "recall".into(),
        y_label: "precision".into(),
        x_range: (0.0, 1.0),
        y_range: (0.0, 1.0),
        series: pr_series,
    };
    out.extend(write_line_plot(&pr, &dir.join("pr"))?);
    out.extend(super::early::write_early_plot(res, dir)?);
    Ok(out)
}
