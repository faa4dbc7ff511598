//! What a finished search leaves: `adaptive.jsonl` (every proposal, its score and its
//! verdict), `adaptive_error.png`/`.svg` (the detector's error per round) and
//! `adaptive_accepted.png` (the accepted perturbations' first frames).

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::json;

use super::{SearchDone, Stage};
use crate::campaign::run::{RunContext, RunPlan};
use crate::campaign::{CampaignError, Job, Reporter, Verdict};
use crate::render::RenderProfile;
use crate::rollout::sheet::{FrameItem, first_frames_sheet};

/// Most tiles of the accepted sheet.
pub const MAX_SHEET_TILES: usize = 60;

/// One round's figures.
#[derive(Debug, Clone, PartialEq)]
struct RoundStats {
    points: usize,
    mean_error: f64,
    false_alarm_rate: f64,
    miss_rate: f64,
    accepted: usize,
    rollout_secs: Option<f64>,
    overhead_secs: f64,
}

fn stats(done: &SearchDone, verdicts: &[Verdict]) -> Vec<RoundStats> {
    let accepted: BTreeMap<&Job, bool> = verdicts
        .iter()
        .map(|v| (&v.job, v.split.is_some()))
        .collect();
    let mut k = 0;
    done.rounds
        .iter()
        .map(|(round, scores)| {
            let errors: Vec<f64> = scores.scores.iter().filter_map(|s| s.error).collect();
            let rate = |label: &str, alarm: bool| {
                let of: Vec<&super::Score> = scores
                    .scores
                    .iter()
                    .filter(|s| s.label == label && s.alarm.is_some())
                    .collect();
                if of.is_empty() {
                    f64::NAN
                } else {
                    of.iter().filter(|s| s.alarm == Some(alarm)).count() as f64 / of.len() as f64
                }
            };
            let n = round.proposals.len();
            let acc = done.jobs[k..k + n]
                .iter()
                .filter(|j| accepted.get(j).copied().unwrap_or(false))
                .count();
            k += n;
            RoundStats {
                points: n,
                mean_error: if errors.is_empty() {
                    f64::NAN
                } else {
                    errors.iter().sum::<f64>() / errors.len() as f64
                },
                false_alarm_rate: rate("success", true),
                miss_rate: rate("failure", false),
                accepted: acc,
                rollout_secs: scores.rollout_secs,
                overhead_secs: round.propose_secs + scores.score_secs,
            }
        })
        .collect()
}

/// Writes the search's outputs and returns the summary's `search` value.
pub fn finish(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    done: &SearchDone,
    verdicts: &[Verdict],
    reporter: &mut dyn Reporter,
) -> Result<serde_json::Value, CampaignError> {
    let started = Instant::now();
    write_jsonl(&ctx.out.join("adaptive.jsonl"), done, verdicts)?;
    let st = stats(done, verdicts);
    let mut table = format!(
        "search ({}, seed {}): detector error per round\n\n| round | points | mean error | false alarms on successes | misses of failures | accepted | rollouts s | overhead s | overhead / rollouts |\n|---|---|---|---|---|---|---|---|---|\n",
        done.search.strategy.name(),
        done.search.seed
    );
    for (r, s) in st.iter().enumerate() {
        let ratio = s.rollout_secs.map_or("–".to_string(), |t| {
            format!("{:.1}%", 100.0 * s.overhead_secs / t)
        });
        table.push_str(&format!(
            "| {r} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {:.1} | {ratio} |\n",
            s.points,
            s.mean_error,
            s.false_alarm_rate,
            s.miss_rate,
            s.accepted,
            s.rollout_secs.map_or("–".into(), |t| format!("{t:.1}")),
            s.overhead_secs,
        ));
    }
    reporter.table(&table);
    std::fs::write(ctx.out.join("adaptive.md"), &table)
        .map_err(|source| CampaignError::io("writing", &ctx.out.join("adaptive.md"), source))?;
    for ext in ["png", "svg"] {
        let path = ctx.out.join(format!("adaptive_error.{ext}"));
        error_plot(&path, &st, done.search.strategy.name()).map_err(|e| CampaignError::Io {
            what: "drawing",
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
    }
    let sheet = ctx.out.join("adaptive_accepted.png");
    if !sheet.exists() {
        accepted_sheet(plan, ctx, done, verdicts, &sheet)?;
    }
    reporter.message(&format!(
        "search: {} and adaptive_error.png, adaptive_accepted.png in {}",
        ctx.out.join("adaptive.jsonl").display(),
        ctx.out.display()
    ));
    Ok(json!({
        "strategy": done.search.strategy.name(),
        "seed": done.search.seed,
        "rounds": st.iter().enumerate().map(|(r, s)| json!({
            "round": r, "points": s.points, "mean_error": finite(s.mean_error),
            "false_alarm_rate": finite(s.false_alarm_rate), "miss_rate": finite(s.miss_rate),
            "accepted": s.accepted, "rollout_secs": s.rollout_secs, "overhead_secs": s.overhead_secs,
        })).collect::<Vec<_>>(),
        "outputs_secs": started.elapsed().as_secs_f64(),
    }))
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn write_jsonl(path: &Path, done: &SearchDone, verdicts: &[Verdict]) -> Result<(), CampaignError> {
    let by_job: BTreeMap<&Job, &Verdict> = verdicts.iter().map(|v| (&v.job, v)).collect();
    let mut text = Vec::new();
    let mut k = 0;
    for (round, scores) in &done.rounds {
        for (p, s) in round.proposals.iter().zip(&scores.scores) {
            let job = &done.jobs[k];
            k += 1;
            let verdict = by_job.get(job);
            let line = json!({
                "round": round.round, "index": p.index, "id": p.id, "family": p.family,
                "unit": p.unit, "uniform": p.uniform, "task": p.task, "init": p.init,
                "stem": job.stem(), "label": s.label, "alarm": s.alarm, "margin": s.margin,
                "error": s.error, "detector": scores.detector,
                "decision": verdict.map_or("not a candidate (aborted or stopped)".to_string(), |v| format!("{:?}", v.decision)),
                "split": verdict.and_then(|v| v.split),
            });
            serde_json::to_writer(&mut text, &line)?;
            text.push(b'\n');
        }
    }
    let tmp = path.with_extension("jsonl.tmp");
    std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(&text))
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| CampaignError::io("writing", path, source))
}

fn error_plot(path: &Path, st: &[RoundStats], strategy: &str) -> Result<(), String> {
    let size = (720, 420);
    if path.extension().is_some_and(|e| e == "svg") {
        draw(
            SVGBackend::new(path, size).into_drawing_area(),
            st,
            strategy,
        )
    } else {
        let mut rgb = vec![0u8; (size.0 * size.1 * 3) as usize];
        draw(
            BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area(),
            st,
            strategy,
        )?;
        crate::files::write_rgb_png(path, size.0, size.1, &rgb)
    }
}

/// A plotted line: its label, colour and value per round.
type Series = (&'static str, RGBColor, fn(&RoundStats) -> f64);

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    st: &[RoundStats],
    strategy: &str,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let text = crate::font::font_available();
    root.fill(&WHITE).map_err(e)?;
    let x_max = st.len().saturating_sub(1).max(1) as f64;
    let mut b = ChartBuilder::on(&root);
    b.margin(14);
    if text {
        b.caption(
            format!("detector error per round ({strategy})"),
            ("sans-serif", 20),
        )
        .x_label_area_size(36)
        .y_label_area_size(48);
    }
    let mut chart = b
        .build_cartesian_2d(-0.1..x_max + 0.1, 0.0..1.0)
        .map_err(e)?;
    if text {
        chart
            .configure_mesh()
            .x_desc("round")
            .y_desc("rate / mean error")
            .x_labels(st.len().max(2))
            .x_label_formatter(&|x| format!("{x:.0}"))
            .draw()
            .map_err(e)?;
    }
    let series: [Series; 3] = [
        ("mean error", RGBColor(31, 119, 180), |s| s.mean_error),
        ("false alarms on successes", RGBColor(214, 39, 40), |s| {
            s.false_alarm_rate
        }),
        ("misses of failures", RGBColor(44, 160, 44), |s| s.miss_rate),
    ];
    for (label, colour, f) in series {
        let pts: Vec<(f64, f64)> = st
            .iter()
            .enumerate()
            .filter(|(_, s)| f(s).is_finite())
            .map(|(r, s)| (r as f64, f(s)))
            .collect();
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
            .map_err(e)?;
        let drawn = chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
            .map_err(e)?;
        if text {
            drawn.label(label).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}

/// The accepted contrast rollouts' first agentview frames (the first [`MAX_SHEET_TILES`]).
fn accepted_sheet(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    done: &SearchDone,
    verdicts: &[Verdict],
    path: &Path,
) -> Result<(), CampaignError> {
    let reg = &plan.campaign.reg;
    let accepted: Vec<&Verdict> = verdicts
        .iter()
        .filter(|v| v.split.is_some() && v.job.stage == Stage::Contrast)
        .take(MAX_SHEET_TILES)
        .collect();
    if accepted.is_empty() {
        return Ok(());
    }
    let captions: Vec<String> = accepted
        .iter()
        .map(|v| {
            format!(
                "t{} i{}: {}",
                v.job.task,
                v.job.init,
                // Spaces let the caption wrap between parameters.
                v.job
                    .perturbation
                    .as_deref()
                    .unwrap_or("source")
                    .replace(['@', ','], " ")
            )
        })
        .collect();
    let items: Vec<FrameItem<'_>> = accepted
        .iter()
        .zip(&captions)
        .map(|(v, caption)| FrameItem {
            id: v.job.perturbation.as_deref().unwrap_or(""),
            task: &reg.tasks[v.job.task],
            init: v.job.init,
            caption,
        })
        .collect();
    let sheet = first_frames_sheet(
        &done.set,
        reg,
        ctx.library,
        &items,
        ("agentview", 160, RenderProfile::Fast, 6),
        |_, _| {},
    )
    .map_err(|source| CampaignError::Sheet {
        id: "adaptive accepted".into(),
        source: Box::new(source),
    })?;
    sheet.save(path)?;
    Ok(())
}
