//! The detector of each search round: its dataset (the source plus the contrast rollouts
//! accepted so far, each record converted once), its fit (in a thread beside the round's
//! rollouts), and the error of each new rollout under it.

use std::time::Instant;

use super::{Score, ScoreFile};
use crate::campaign::output::DETECTOR_ALPHA;
use crate::campaign::run::{RunContext, RunPlan, read_records, relative_path, run_rollouts};
use crate::campaign::{CampaignError, Candidate, Job, Reporter, Stage, reject};
use crate::dataset::from_record::{Conversion, convert};
use crate::dataset::{Dataset, RolloutData, Split};
use crate::eval::experiment::ExperimentPlan;
use crate::perturb::PerturbationSet;
use crate::record::{Label, RolloutRecord};

/// The error of a detector on one rollout: 1 for a false alarm on a success or a miss on a
/// failure; otherwise `0.5·exp(−|margin|/scale)`, higher the nearer the score came to the band
/// (`margin` = max over the horizon of score − band; `scale` = the band's mean spread).
pub fn error_score(failure: bool, margin: f64, scale: f64) -> f64 {
    let alarm = margin >= 0.0;
    if alarm != failure {
        1.0
    } else {
        0.5 * (-(margin.abs()) / scale.max(1e-9)).exp()
    }
}

/// The search so far, each record converted once: the contrast jobs with their rejection
/// candidates and dataset rows, and the source rows.
#[derive(Debug, Default)]
pub(super) struct Fitted {
    pub(super) jobs: Vec<Job>,
    candidates: Vec<Option<Candidate>>,
    rows: Vec<Option<RolloutData>>,
    source: Option<Vec<RolloutData>>,
}

/// A record's dataset row under `split` (`None`: aborted, stopped or without hidden states).
fn row_of(
    job: &Job,
    rec: &RolloutRecord,
    split: Split,
) -> Result<Option<RolloutData>, CampaignError> {
    let converted = convert(rec, Some(split), None).map_err(|source| CampaignError::Convert {
        stem: job.stem(),
        source: Box::new(source),
    })?;
    Ok(match converted {
        Conversion::Row(row) => Some(*row),
        _ => None,
    })
}

impl Fitted {
    /// Adds a round's jobs and records.
    pub(super) fn add(
        &mut self,
        jobs: Vec<Job>,
        records: &[RolloutRecord],
    ) -> Result<(), CampaignError> {
        for (job, rec) in jobs.iter().zip(records) {
            let labelled = matches!(rec.meta.label, Label::Success | Label::Failure);
            self.candidates.push(labelled.then(|| Candidate {
                job: job.clone(),
                success: rec.meta.label == Label::Success,
                trajectory: relative_path(rec),
            }));
            self.rows.push(row_of(job, rec, Split::CsTrain)?);
        }
        self.jobs.extend(jobs);
        Ok(())
    }

    /// The source rows, read on first use.
    fn source_rows(
        &mut self,
        plan: &RunPlan,
        ctx: &RunContext<'_>,
    ) -> Result<&[RolloutData], CampaignError> {
        if self.source.is_none() {
            let jobs: Vec<Job> = plan
                .campaign
                .jobs
                .iter()
                .filter(|j| matches!(j.stage, Stage::SrcTrain | Stage::SrcCal))
                .cloned()
                .collect();
            let records = read_records(&jobs, &crate::campaign::run::rollouts_dir(ctx.out))?;
            let mut rows = Vec::with_capacity(jobs.len());
            for (job, rec) in jobs.iter().zip(&records) {
                let split = if job.stage == Stage::SrcTrain {
                    Split::SrcTrain
                } else {
                    Split::SrcCal
                };
                rows.extend(row_of(job, rec, split)?);
            }
            self.source = Some(rows);
        }
        Ok(self.source.as_deref().unwrap_or_default())
    }

    /// The dataset a round's detector is fitted on: the source rows and the contrast rows
    /// accepted so far, split as the final rejection splits them; and how many were accepted.
    pub(super) fn dataset(
        &mut self,
        plan: &RunPlan,
        ctx: &RunContext<'_>,
    ) -> Result<(Dataset, usize), CampaignError> {
        let cfg = &plan.campaign.cfg;
        let candidates: Vec<Candidate> = self.candidates.iter().flatten().cloned().collect();
        let verdicts = reject(&candidates, cfg.rejection(), cfg.contrast.cal_every)?;
        let split_of: std::collections::BTreeMap<&Job, &str> = verdicts
            .iter()
            .filter_map(|v| v.split.map(|s| (&v.job, s)))
            .collect();
        let mut ds = Dataset::new();
        let add = |ds: &mut Dataset, row: RolloutData| {
            let id = row.id.clone();
            ds.push(row).map_err(|source| CampaignError::AddRow {
                stem: id,
                source: Box::new(source),
            })
        };
        for row in self.source_rows(plan, ctx)?.to_vec() {
            add(&mut ds, row)?;
        }
        for (job, row) in self.jobs.iter().zip(&self.rows) {
            if let (Some(split), Some(row)) = (split_of.get(job), row) {
                let mut row = row.clone();
                row.split = if *split == "cs_cal" {
                    Split::CsCal
                } else {
                    Split::CsTrain
                };
                add(&mut ds, row)?;
            }
        }
        Ok((ds, split_of.len()))
    }
}

/// The source jobs of a campaign.
pub(super) fn source_jobs(plan: &RunPlan) -> impl Iterator<Item = Job> + '_ {
    plan.campaign
        .jobs
        .iter()
        .filter(|j| matches!(j.stage, Stage::SrcTrain | Stage::SrcCal))
        .cloned()
}

/// A round's fitted detector (`None`: one class or too little data) and its configuration.
pub(super) struct Fit {
    det: Option<crate::detector::Detector>,
    config: String,
    secs: f64,
}

/// Fits the C4 detector (or the plan's last configuration) at α = 0.2 on `ds`.
pub(super) fn fit_detector(
    ds: &Dataset,
    exp_plan: &ExperimentPlan,
    seed: u64,
) -> Result<Fit, CampaignError> {
    let names: Vec<&str> = exp_plan.configs.iter().map(|c| c.name.as_str()).collect();
    let config = names
        .iter()
        .find(|&&n| n == "C4")
        .or(names.last())
        .copied()
        .unwrap_or("C4")
        .to_string();
    let started = Instant::now();
    let det = match crate::detector::fit(ds, exp_plan, &config, seed, DETECTOR_ALPHA, |_| {}) {
        Ok(d) => Some(d),
        Err(
            e @ (crate::detector::DetectorError::OneClass { .. }
            | crate::detector::DetectorError::NoData { .. }),
        ) => {
            tracing::warn!("search: no detector: {e}");
            None
        }
        Err(e) => return Err(e.into()),
    };
    Ok(Fit {
        det,
        config,
        secs: started.elapsed().as_secs_f64(),
    })
}

/// Scores a round's records under its fitted detector.
pub(super) fn score_round(
    fit: &Fit,
    accepted: usize,
    round: usize,
    round_records: &[RolloutRecord],
) -> Result<ScoreFile, CampaignError> {
    let mut scores = Vec::with_capacity(round_records.len());
    for (index, rec) in round_records.iter().enumerate() {
        scores.push(score_one(fit.det.as_ref(), index, rec)?);
    }
    Ok(ScoreFile {
        round,
        detector: match &fit.det {
            Some(_) => fit.config.clone(),
            None => "none (one class or no data)".to_string(),
        },
        train_rollouts: fit.det.as_ref().map_or(0, |d| d.info().train_rollouts),
        contrast_accepted: accepted,
        scores,
        rollout_secs: None,
        fit_secs: fit.secs,
        score_secs: 0.0,
    })
}

/// What [`rollouts_with_fit`] did.
pub(super) struct Ran {
    pub(super) rollout_secs: f64,
    pub(super) fit: Option<Result<Fit, CampaignError>>,
    pub(super) fit_wait_secs: f64,
}

/// Runs `todo`'s rollouts while, when `fit_on` is given, the round's detector trains on it in
/// another thread; the fit is joined after the rollouts (its extra wait is timed).
#[allow(clippy::too_many_arguments)]
pub(super) fn rollouts_with_fit(
    plan: &RunPlan,
    ctx: &RunContext<'_>,
    todo: &[&Job],
    set: &PerturbationSet,
    fit_on: Option<&Dataset>,
    exp_plan: &ExperimentPlan,
    seed: u64,
    reporter: &mut dyn Reporter,
) -> Result<Ran, CampaignError> {
    std::thread::scope(|s| {
        let fit = fit_on.map(|ds| s.spawn(move || fit_detector(ds, exp_plan, seed)));
        let started = Instant::now();
        let ran = if todo.is_empty() {
            Ok(Default::default())
        } else {
            run_rollouts(plan, ctx, todo, set, reporter)
        };
        let rollout_secs = started.elapsed().as_secs_f64();
        let waited = Instant::now();
        let fit = fit.map(|h| {
            h.join().unwrap_or_else(|_| {
                Err(CampaignError::Field {
                    field: "contrast",
                    message: "the round's detector fit panicked".into(),
                })
            })
        });
        ran?;
        Ok(Ran {
            rollout_secs,
            fit,
            fit_wait_secs: waited.elapsed().as_secs_f64(),
        })
    })
}

/// Scores one rollout under `det` (`None`: unscored, error 0.5 for a labelled rollout).
fn score_one(
    det: Option<&crate::detector::Detector>,
    index: usize,
    rec: &RolloutRecord,
) -> Result<Score, CampaignError> {
    let label = rec.meta.label;
    let unscored = |error| Score {
        index,
        label: label.as_str().to_string(),
        alarm: None,
        margin: None,
        error,
    };
    let (Some(det), Label::Success | Label::Failure) = (det, label) else {
        let labelled = matches!(label, Label::Success | Label::Failure);
        return Ok(unscored(labelled.then_some(0.5)));
    };
    let row =
        match convert(rec, Some(Split::CsTrain), None).map_err(|source| CampaignError::Convert {
            stem: rec.meta.id.clone(),
            source: Box::new(source),
        })? {
            Conversion::Row(row) => row,
            _ => return Ok(unscored(None)),
        };
    let curve = det.scores(&row)?;
    let cut = det
        .horizon()
        .truncate(&row.task, &curve)
        .map_err(crate::detector::DetectorError::from)?;
    let margin = cut
        .iter()
        .enumerate()
        .map(|(t, &s)| f64::from(s) - det.threshold_at(t))
        .fold(f64::NEG_INFINITY, f64::max);
    let sigma = &det.info().band_sigma;
    let scale = if sigma.is_empty() {
        1.0
    } else {
        sigma.iter().sum::<f64>() / sigma.len() as f64
    };
    let failure = label == Label::Failure;
    Ok(Score {
        index,
        label: label.as_str().to_string(),
        alarm: Some(margin >= 0.0),
        margin: margin.is_finite().then_some(margin),
        error: Some(if margin.is_finite() {
            error_score(failure, margin, scale)
        } else {
            0.5
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_one_when_wrong_and_grow_toward_the_band_when_right() {
        assert_eq!(error_score(false, 0.1, 1.0), 1.0);
        assert_eq!(error_score(true, -0.1, 1.0), 1.0);
        let near = error_score(false, -0.01, 1.0);
        let far = error_score(false, -2.0, 1.0);
        assert!(near > far && near < 0.5 && far > 0.0, "{near} {far}");
        assert!(error_score(true, 0.01, 1.0) > error_score(true, 1.0, 1.0));
    }
}
