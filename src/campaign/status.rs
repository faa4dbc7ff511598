//! `safecast campaign status DIR`: how far a campaign is, per stage and per shard.
//!
//! A job is **done** when its record is finished and labelled success or failure, **aborted**
//! when its finished record says `aborted` (a rerun repeats it), and **missing** otherwise (no
//! record, an unreadable one, or only a `.partial` file of a rollout that is running or was
//! interrupted). [`tally`] is pure; [`observe`] reads the records' metadata.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::{Job, Stage};
use crate::record::Label;

/// What is on disk for one job.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordState {
    /// Finished with this label.
    Finished(Label),
    /// Only `<stem>.mcap.partial`: running now, or interrupted.
    Partial,
    /// A file that is not a finished record (the campaign reruns it).
    Unreadable(String),
    /// Nothing.
    Missing,
}

/// Done / aborted / missing counts.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Tally {
    /// Jobs with a finished, non-aborted record.
    pub done: usize,
    /// Jobs whose record is labelled `aborted`.
    pub aborted: usize,
    /// Jobs with no readable finished record.
    pub missing: usize,
    /// Of the missing: those with a `.partial` file.
    pub partial: usize,
}

impl Tally {
    fn add(&mut self, state: &RecordState) {
        match state {
            RecordState::Finished(Label::Aborted) => self.aborted += 1,
            RecordState::Finished(_) => self.done += 1,
            RecordState::Partial => {
                self.missing += 1;
                self.partial += 1;
            }
            RecordState::Unreadable(_) | RecordState::Missing => self.missing += 1,
        }
    }

    /// Jobs that a run still has to do (missing or aborted).
    pub fn to_run(&self) -> usize {
        self.missing + self.aborted
    }
}

/// A job that still has to run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pending {
    /// The job's file stem.
    pub stem: String,
    /// Its stage, e.g. `src_train`.
    pub stage: &'static str,
    /// The shard that runs it.
    pub shard: usize,
    /// What is on disk for it.
    pub state: RecordState,
}

/// The state of a campaign's rollouts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// Planned jobs.
    pub jobs: usize,
    /// Shards the plan is split into.
    pub shards: usize,
    /// Over all stages.
    pub total: Tally,
    /// Per stage (plan order of stages).
    pub by_stage: Vec<(&'static str, Tally)>,
    /// Per shard `0..shards`.
    pub by_shard: Vec<Tally>,
    /// Per (stage, shard), only the non-empty cells.
    pub cells: Vec<(&'static str, usize, Tally)>,
    /// Every job that is missing or aborted, in plan order.
    pub pending: Vec<Pending>,
}

impl Status {
    /// Shards that own at least one job still to run.
    pub fn shards_to_run(&self) -> Vec<usize> {
        (0..self.shards)
            .filter(|&s| self.by_shard[s].to_run() > 0)
            .collect()
    }
}

/// Counts `states` (one per job of `jobs`, in plan order) per stage and per shard of `shards`.
pub fn tally(jobs: &[Job], states: &[RecordState], shards: usize) -> Status {
    let shards = shards.max(1);
    let mut total = Tally::default();
    let mut by_stage = BTreeMap::<Stage, Tally>::new();
    let mut by_shard = vec![Tally::default(); shards];
    let mut cells = BTreeMap::<(Stage, usize), Tally>::new();
    let mut pending = Vec::new();
    for (k, (job, state)) in jobs.iter().zip(states).enumerate() {
        // The shard that owns job k (`Shard::owns`: round robin).
        let shard = k % shards;
        total.add(state);
        by_stage.entry(job.stage).or_default().add(state);
        by_shard[shard].add(state);
        cells.entry((job.stage, shard)).or_default().add(state);
        if !matches!(
            state,
            RecordState::Finished(Label::Success | Label::Failure)
        ) {
            pending.push(Pending {
                stem: job.stem(),
                stage: job.stage.as_str(),
                shard,
                state: state.clone(),
            });
        }
    }
    Status {
        jobs: jobs.len(),
        shards,
        total,
        by_stage: by_stage.into_iter().map(|(s, t)| (s.as_str(), t)).collect(),
        by_shard,
        cells: cells
            .into_iter()
            .map(|((s, k), t)| (s.as_str(), k, t))
            .collect(),
        pending,
    }
}

/// What is on disk for each job, from `rollouts_dir/<stem>.mcap` (metadata only).
pub fn observe(rollouts_dir: &Path, jobs: &[Job]) -> Vec<RecordState> {
    jobs.iter()
        .map(|job| {
            let path = rollouts_dir.join(format!("{}.mcap", job.stem()));
            if path.exists() {
                match crate::record::meta::read_meta(&path) {
                    Ok(meta) => RecordState::Finished(meta.label),
                    Err(e) => RecordState::Unreadable(e.to_string()),
                }
            } else if crate::record::partial_path(&path).exists() {
                RecordState::Partial
            } else {
                RecordState::Missing
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(stage: Stage, init: usize) -> Job {
        Job {
            stage,
            task: 0,
            init,
            perturbation: None,
        }
    }

    #[test]
    fn tallies_per_stage_and_shard_name_what_is_left() {
        let jobs = vec![
            job(Stage::SrcTrain, 0),
            job(Stage::SrcTrain, 1),
            job(Stage::SrcCal, 2),
            job(Stage::Contrast, 3),
            job(Stage::Eval, 4),
        ];
        let states = vec![
            RecordState::Finished(Label::Success),
            RecordState::Finished(Label::Aborted),
            RecordState::Partial,
            RecordState::Finished(Label::Failure),
            RecordState::Missing,
        ];
        let s = tally(&jobs, &states, 2);
        assert_eq!(
            s.total,
            Tally {
                done: 2,
                aborted: 1,
                missing: 2,
                partial: 1
            }
        );
        // Shard 0 owns jobs 0, 2, 4; shard 1 owns 1, 3.
        assert_eq!(s.by_shard[0].done, 1);
        assert_eq!(s.by_shard[0].missing, 2);
        assert_eq!(s.by_shard[1].aborted, 1);
        assert_eq!(s.shards_to_run(), vec![0, 1]);
        let stems: Vec<(&str, usize)> = s
            .pending
            .iter()
            .map(|p| (p.stem.as_str(), p.shard))
            .collect();
        assert_eq!(
            stems,
            vec![
                ("src_train__t00__i01__source", 1),
                ("src_cal__t00__i02__source", 0),
                ("eval__t00__i04__source", 0)
            ]
        );
        assert_eq!(
            s.by_stage[0],
            (
                "src_train",
                Tally {
                    done: 1,
                    aborted: 1,
                    ..Tally::default()
                }
            )
        );
        assert_eq!(s.cells.len(), 5);

        let done = vec![RecordState::Finished(Label::Success); 5];
        let s = tally(&jobs, &done, 3);
        assert!(s.shards_to_run().is_empty() && s.pending.is_empty());
    }
}
