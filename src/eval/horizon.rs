//! SAFE's matched horizon (SPEC §5) and the clock baseline. Pure functions over data.
//!
//! In LIBERO, and in our scenes, a successful episode stops at its goal while a failed one runs
//! to the step cap. A cumulative score's maximum over the whole episode then grows with the
//! episode's length, and a detector that only reads the clock looks perfect. SAFE scores each
//! rollout by max over t < task_min_step of s_t instead, where task_min_step is the length (in
//! inferences) of the shortest rollout of that task.
//!
//! Here the cut-offs are frozen from the **source training rollouts only** ([`Horizon::freeze`])
//! and applied as min(cut-off, T) to every calibration and evaluation rollout, so evaluation
//! labels never set the horizon and every configuration (C1–C4) is scored over the same steps.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Which part of each rollout the detection figures read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HorizonMode {
    /// The first min(cut-off, T) inferences; cut-offs per task frozen from the training split.
    #[default]
    Matched,
    /// The whole episode (reads the episode's length when failures run to the step cap).
    Episode,
}

impl HorizonMode {
    /// `matched` or `episode`.
    pub fn name(self) -> &'static str {
        match self {
            HorizonMode::Matched => "matched",
            HorizonMode::Episode => "episode",
        }
    }
}

/// What the matched horizon does with a task that has no training rollouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnseenTask {
    /// Refuse: an error names the task and the tasks that have a cut-off.
    #[default]
    Error,
    /// Use the smallest cut-off of all training tasks (the most conservative horizon).
    Shortest,
}

/// Errors of the matched horizon.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HorizonError {
    /// No training rollouts to freeze the cut-offs from.
    #[error(
        "the matched horizon needs training rollouts to freeze its cut-offs from; there are none"
    )]
    NoTraining,
    /// A training rollout has no inferences.
    #[error("training rollout of task `{task}` has no inferences; its cut-off would be 0")]
    EmptyTraining {
        /// The task.
        task: String,
    },
    /// A task to be scored has no training rollouts and the rule is `error`.
    #[error(
        "task `{task}` has no training rollouts, so it has no matched-horizon cut-off (tasks with \
         one: {known}); add training rollouts of it, set `[eval] unseen_task = \"shortest\"`, or \
         use `horizon = \"episode\"`"
    )]
    UnseenTask {
        /// The task.
        task: String,
        /// The tasks with a cut-off, comma-separated.
        known: String,
    },
}

/// The horizon every detection figure is computed over: the mode and, when matched, the frozen
/// cut-off (in inferences) of every training task.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Horizon {
    /// Matched or whole-episode.
    pub mode: HorizonMode,
    /// The rule for tasks without training rollouts.
    #[serde(default)]
    pub unseen_task: UnseenTask,
    /// Task name → cut-off in inferences (the shortest training rollout of the task). Empty for
    /// the whole-episode mode.
    #[serde(default)]
    pub cutoffs: BTreeMap<String, usize>,
}

impl Horizon {
    /// The whole-episode horizon (no cut-offs).
    pub fn episode() -> Horizon {
        Horizon {
            mode: HorizonMode::Episode,
            unseen_task: UnseenTask::Error,
            cutoffs: BTreeMap::new(),
        }
    }

    /// Freezes the cut-offs from `(task, inferences)` of the training rollouts: per task, the
    /// length of its shortest rollout. In the whole-episode mode the training set is ignored.
    pub fn freeze<'a>(
        mode: HorizonMode,
        unseen_task: UnseenTask,
        training: impl IntoIterator<Item = (&'a str, usize)>,
    ) -> Result<Horizon, HorizonError> {
        let mut h = Horizon {
            mode,
            unseen_task,
            cutoffs: BTreeMap::new(),
        };
        if mode == HorizonMode::Episode {
            return Ok(h);
        }
        for (task, steps) in training {
            if steps == 0 {
                return Err(HorizonError::EmptyTraining {
                    task: task.to_string(),
                });
            }
            h.cutoffs
                .entry(task.to_string())
                .and_modify(|c| *c = (*c).min(steps))
                .or_insert(steps);
        }
        if h.cutoffs.is_empty() {
            return Err(HorizonError::NoTraining);
        }
        Ok(h)
    }

    /// The cut-off of `task` in inferences; `None` in the whole-episode mode.
    pub fn cutoff(&self, task: &str) -> Result<Option<usize>, HorizonError> {
        if self.mode == HorizonMode::Episode {
            return Ok(None);
        }
        if let Some(&c) = self.cutoffs.get(task) {
            return Ok(Some(c));
        }
        match self.unseen_task {
            UnseenTask::Shortest => Ok(self.cutoffs.values().copied().min()),
            UnseenTask::Error => Err(HorizonError::UnseenTask {
                task: task.to_string(),
                known: self
                    .cutoffs
                    .keys()
                    .map(String::as_str)
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// How many of a rollout's `steps` inferences are scored: min(cut-off, T), or T.
    pub fn length(&self, task: &str, steps: usize) -> Result<usize, HorizonError> {
        Ok(self.cutoff(task)?.map_or(steps, |c| c.min(steps)))
    }

    /// The scored part of a rollout's score curve.
    pub fn truncate<'a>(&self, task: &str, curve: &'a [f32]) -> Result<&'a [f32], HorizonError> {
        Ok(&curve[..self.length(task, curve.len())?])
    }

    /// One line for reports: the mode and the cut-offs.
    pub fn describe(&self) -> String {
        match self.mode {
            HorizonMode::Episode => "whole episode (not matched: a cumulative score then reads \
                                     the episode's length)"
                .to_string(),
            HorizonMode::Matched => {
                let c: Vec<String> = self
                    .cutoffs
                    .iter()
                    .map(|(t, c)| format!("{t} {c}"))
                    .collect();
                format!(
                    "matched: each rollout is scored over its first min(cut-off, T) inferences, \
                     cut-offs frozen from the source training rollouts (shortest per task; \
                     unseen tasks: {}): {}",
                    match self.unseen_task {
                        UnseenTask::Error => "error",
                        UnseenTask::Shortest => "shortest cut-off",
                    },
                    c.join(", ")
                )
            }
        }
    }
}

/// The clock baseline's score curve: s_t = elapsed inferences (t + 1).
pub fn clock_curve(steps: usize) -> Vec<f32> {
    (1..=steps).map(|t| t as f32).collect()
}

/// The maximum of a curve, −∞ for an empty one.
pub fn max_score(curve: &[f32]) -> f64 {
    curve.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frozen() -> Horizon {
        Horizon::freeze(
            HorizonMode::Matched,
            UnseenTask::Error,
            [("a", 30), ("b", 12), ("a", 18), ("b", 44), ("a", 25)],
        )
        .unwrap()
    }

    #[test]
    fn cutoff_is_the_shortest_training_rollout_per_task() {
        let h = frozen();
        assert_eq!(
            h.cutoffs,
            BTreeMap::from([("a".into(), 18), ("b".into(), 12)])
        );
        assert_eq!(h.cutoff("a").unwrap(), Some(18));
        assert_eq!(h.cutoff("b").unwrap(), Some(12));
    }

    #[test]
    fn length_is_min_of_cutoff_and_episode() {
        let h = frozen();
        // Longer than the cut-off: truncated; shorter: kept whole.
        assert_eq!(h.length("a", 44).unwrap(), 18);
        assert_eq!(h.length("a", 10).unwrap(), 10);
        assert_eq!(h.length("b", 12).unwrap(), 12);
        let curve: Vec<f32> = (0..40).map(|t| t as f32).collect();
        let cut = h.truncate("a", &curve).unwrap();
        assert_eq!(cut.len(), 18);
        assert_eq!(max_score(cut), 17.0);
        assert_eq!(max_score(&curve), 39.0);
    }

    #[test]
    fn unseen_task_is_an_error_or_the_shortest_cutoff() {
        let h = frozen();
        let e = h.length("c", 44).unwrap_err().to_string();
        assert!(e.contains("`c`") && e.contains("a, b"), "{e}");
        let lenient = Horizon {
            unseen_task: UnseenTask::Shortest,
            ..h
        };
        assert_eq!(lenient.length("c", 44).unwrap(), 12);
        assert_eq!(lenient.length("c", 5).unwrap(), 5);
    }

    #[test]
    fn episode_mode_keeps_every_step_and_needs_no_training() {
        let h = Horizon::freeze(HorizonMode::Episode, UnseenTask::Error, []).unwrap();
        assert_eq!(h, Horizon::episode());
        assert_eq!(h.length("anything", 44).unwrap(), 44);
        assert_eq!(h.cutoff("x").unwrap(), None);
    }

    #[test]
    fn bad_training_sets_are_errors() {
        assert_eq!(
            Horizon::freeze(HorizonMode::Matched, UnseenTask::Error, []),
            Err(HorizonError::NoTraining)
        );
        assert!(matches!(
            Horizon::freeze(HorizonMode::Matched, UnseenTask::Error, [("a", 0)]),
            Err(HorizonError::EmptyTraining { .. })
        ));
    }

    #[test]
    fn clock_counts_elapsed_inferences() {
        assert_eq!(clock_curve(4), vec![1.0, 2.0, 3.0, 4.0]);
        // Under the matched horizon the clock's max is min(cut-off, T): equal for every
        // rollout at least as long as the cut-off, whatever its label.
        let h = frozen();
        let long = clock_curve(44);
        let success = clock_curve(20);
        assert_eq!(
            max_score(h.truncate("a", &long).unwrap()),
            max_score(h.truncate("a", &success).unwrap())
        );
    }

    #[test]
    fn round_trips_through_json() {
        let h = frozen();
        let j = serde_json::to_string(&h).unwrap();
        assert_eq!(serde_json::from_str::<Horizon>(&j).unwrap(), h);
        assert!(serde_json::from_str::<Horizon>(r#"{"mode":"matched","cut":{}}"#).is_err());
    }
}
