//! Recorded rollouts (MCAP) to trainer rollouts ([`crate::dataset::RolloutData`]).
//!
//! One dataset row per policy inference: the hidden state, plus the end-effector position and
//! the action of the step of that inference. Aborted rollouts are never labelled: the caller
//! skips them ([`Conversion::Aborted`]).

use std::path::{Path, PathBuf};

use crate::dataset::{self, Dataset, DatasetError, Hidden, RolloutData, Split};
use crate::record::{Label, RecordError, RolloutRecord};

/// Why a rollout cannot become a dataset row.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// Hidden states of one rollout differ in shape.
    #[error("rollout {id}: hidden state {index} has shape {shape:?}, the first has {first:?}")]
    MixedShapes {
        /// The rollout's id.
        id: String,
        /// Index of the first state that differs.
        index: usize,
        /// Its shape.
        shape: Vec<usize>,
        /// The shape of the first state.
        first: Vec<usize>,
    },
    /// The record's split is not a dataset split.
    #[error(
        "rollout {id}: split `{split}` is not one of src_train, src_cal, cs_train, cs_cal, eval"
    )]
    BadSplit {
        /// The rollout's id.
        id: String,
        /// The split as recorded.
        split: String,
    },
}

/// Why labelled rows could not be read ([`labelled_rows`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadRowsError {
    /// The dataset directory does not read.
    #[error("reading dataset {}", dir.display())]
    Dataset {
        /// The dataset directory.
        dir: PathBuf,
        /// Why.
        source: Box<DatasetError>,
    },
    /// A record (or the directory of records) does not read.
    #[error(transparent)]
    Record(Box<RecordError>),
    /// A record does not convert.
    #[error("converting {}", path.display())]
    Convert {
        /// The record file.
        path: PathBuf,
        /// Why.
        source: ConvertError,
    },
    /// A labelled record without hidden states: nothing to score.
    #[error("{}: the rollout has no hidden states", path.display())]
    NoHidden {
        /// The record file.
        path: PathBuf,
    },
}

/// Records left out by [`labelled_rows`]: neither is a success or a failure.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Skipped {
    /// Aborted rollouts.
    pub aborted: usize,
    /// Rollouts stopped by the runtime monitor.
    pub stopped: usize,
}

/// The labelled rollouts of `input`: a dataset directory (its rows of `split`, or all), or a
/// directory of `.mcap` records (every success and failure; aborted and stopped ones are
/// counted in [`Skipped`], and a labelled record without hidden states is an error).
pub fn labelled_rows(
    input: &Path,
    split: Option<Split>,
) -> Result<(Vec<RolloutData>, Skipped), ReadRowsError> {
    if input.join("manifest.json").exists() {
        let ds = Dataset::read(input).map_err(|source| ReadRowsError::Dataset {
            dir: input.to_path_buf(),
            source: Box::new(source),
        })?;
        let rows = ds
            .rollouts()
            .iter()
            .filter(|r| split.is_none_or(|s| r.split == s))
            .cloned()
            .collect();
        return Ok((rows, Skipped::default()));
    }
    let record = |e| ReadRowsError::Record(Box::new(e));
    let mut rows = Vec::new();
    let mut skipped = Skipped::default();
    for f in crate::record::list_rollouts(input).map_err(record)? {
        let rec = crate::record::read_rollout(&f).map_err(record)?;
        // The split is irrelevant here; a placeholder keeps campaign candidates readable.
        let converted =
            convert(&rec, Some(Split::Eval), None).map_err(|source| ReadRowsError::Convert {
                path: f.clone(),
                source,
            })?;
        match converted {
            Conversion::Row(r) => rows.push(*r),
            Conversion::Aborted => skipped.aborted += 1,
            Conversion::Stopped => skipped.stopped += 1,
            Conversion::NoHidden => return Err(ReadRowsError::NoHidden { path: f }),
        }
    }
    Ok((rows, skipped))
}

/// The result of converting one rollout.
#[derive(Debug, Clone, PartialEq)]
pub enum Conversion {
    /// A labelled (success or failure) row.
    Row(Box<RolloutData>),
    /// Aborted: says nothing about the policy; skipped.
    Aborted,
    /// Stopped by the runtime monitor: neither success nor failure; skipped.
    Stopped,
    /// The policy recorded no hidden state (e.g. the scripted expert); skipped.
    NoHidden,
}

/// Converts a rollout. `split` and `condition` override the metadata (`condition` defaults to
/// `source` without perturbations, else the perturbation ids joined by `+`).
pub fn convert(
    rec: &RolloutRecord,
    split: Option<Split>,
    condition: Option<&str>,
) -> Result<Conversion, ConvertError> {
    let m = &rec.meta;
    let label = match m.label {
        Label::Aborted => return Ok(Conversion::Aborted),
        Label::Stopped => return Ok(Conversion::Stopped),
        Label::Success => dataset::Label::Success,
        Label::Failure => dataset::Label::Failure,
    };
    let Some(first) = rec.hidden.first() else {
        return Ok(Conversion::NoHidden);
    };
    let shape = first.hidden.shape.clone();
    let mut data = Vec::with_capacity(rec.hidden.len() * first.hidden.data.len());
    let mut ee = Vec::with_capacity(rec.hidden.len() * 3);
    let mut actions = Vec::with_capacity(rec.hidden.len() * 7);
    for (index, h) in rec.hidden.iter().enumerate() {
        if h.hidden.shape != shape {
            return Err(ConvertError::MixedShapes {
                id: m.id.clone(),
                index,
                shape: h.hidden.shape.clone(),
                first: shape,
            });
        }
        data.extend_from_slice(&h.hidden.data);
        // The step of the inference; an inference whose step was never applied (aborted
        // mid-step) cannot occur in a labelled rollout, but fall back to the last step.
        let s = rec
            .steps
            .iter()
            .find(|s| s.step == h.step)
            .or(rec.steps.last());
        let (p, a) = s.map_or(([0.0; 3], [0.0; 7]), |s| (s.ee_pos_m, s.action));
        ee.extend(p.iter().map(|&v| v as f32));
        actions.extend_from_slice(&a);
    }
    let steps = rec.hidden.len();
    let hidden = match shape.as_slice() {
        [k, d] => Hidden::Tokens {
            steps,
            tokens: *k,
            dim: *d,
            data,
        },
        _ => Hidden::Steps {
            steps,
            dim: shape.iter().product(),
            data,
        },
    };
    let split = match split {
        Some(s) => s,
        None => Split::parse(&m.split).ok_or_else(|| ConvertError::BadSplit {
            id: m.id.clone(),
            split: m.split.clone(),
        })?,
    };
    let condition = match condition {
        Some(c) => c.to_string(),
        None if !m.condition.is_empty() => m.condition.clone(),
        None if m.perturbation_ids.is_empty() => "source".to_string(),
        None => m.perturbation_ids.join("+"),
    };
    Ok(Conversion::Row(Box::new(RolloutData {
        id: m.id.clone(),
        task: m.task.clone(),
        label,
        split,
        condition,
        hidden,
        ee_pos_m: Some(ee),
        actions: Some(actions),
    })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Hidden as PolicyHidden;
    use crate::record::{HiddenRecord, RolloutMeta, StepRecord};

    fn rec(label: Label, hidden: usize) -> RolloutRecord {
        RolloutRecord {
            meta: RolloutMeta {
                id: "a".into(),
                task: "t".into(),
                init: 0,
                seed: 1,
                prompt: "p".into(),
                perturbation_ids: vec!["lighting/warm_dim".into()],
                perturbation_hash: None,
                robot: None,
                condition: String::new(),
                split: "src_cal".into(),
                policy_address: "reference".into(),
                policy_metadata: serde_json::Value::Null,
                label,
                termination: "step_limit".into(),
                steps: 10,
                timings: Default::default(),
                monitor: None,
            },
            steps: (0..10)
                .map(|s| StepRecord {
                    step: s,
                    ee_pos_m: [f64::from(s), 0.0, 0.0],
                    proprio: [0.0; 8],
                    action: [s as f32; 7],
                })
                .collect(),
            hidden: (0..hidden as u32)
                .map(|i| HiddenRecord {
                    step: i * 5,
                    inference: i,
                    hidden: PolicyHidden {
                        shape: vec![2],
                        data: vec![i as f32, 1.0],
                    },
                })
                .collect(),
            frames: vec![],
            monitor_scores: vec![],
            message_counts: Default::default(),
        }
    }

    #[test]
    fn rows_per_inference_and_aborted_or_stopped_is_skipped() {
        let Conversion::Row(r) = convert(&rec(Label::Failure, 2), None, None).unwrap() else {
            panic!("expected a row");
        };
        assert_eq!(r.label, dataset::Label::Failure);
        assert_eq!(r.split, Split::SrcCal);
        assert_eq!(r.condition, "lighting/warm_dim");
        assert_eq!(r.hidden.steps(), 2);
        assert_eq!(r.hidden.data(), &[0.0, 1.0, 1.0, 1.0]);
        assert_eq!(
            r.ee_pos_m.as_deref(),
            Some(&[0.0, 0.0, 0.0, 5.0, 0.0, 0.0][..])
        );
        dataset::validate_rollout(&r).unwrap();
        assert_eq!(
            convert(&rec(Label::Aborted, 2), None, None).unwrap(),
            Conversion::Aborted
        );
        assert_eq!(
            convert(&rec(Label::Stopped, 2), None, None).unwrap(),
            Conversion::Stopped,
            "a stopped episode is neither a success nor a failure"
        );
        assert_eq!(
            convert(&rec(Label::Success, 0), None, None).unwrap(),
            Conversion::NoHidden
        );
        let mut bad = rec(Label::Success, 1);
        bad.meta.split = "train".into();
        assert!(matches!(
            convert(&bad, None, None),
            Err(ConvertError::BadSplit { .. })
        ));
        assert!(matches!(
            convert(&bad, Some(Split::Eval), Some("x")),
            Ok(Conversion::Row(_))
        ));
    }
}
