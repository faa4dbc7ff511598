//! Reading only a rollout's metadata (label, split, condition, …), for tools that look at many
//! records at once, such as `safecast campaign status`.

use std::path::Path;

use super::{METADATA_NAME, PARTIAL_SUFFIX, RecordError, RolloutMeta, read_rollout};

/// The metadata of a finished rollout, from the MCAP summary alone (no message is decoded);
/// falls back to [`read_rollout`] for files without a summary.
pub fn read_meta(path: &Path) -> Result<RolloutMeta, RecordError> {
    if path.as_os_str().to_string_lossy().ends_with(PARTIAL_SUFFIX) {
        return Err(RecordError::Partial {
            path: path.to_path_buf(),
        });
    }
    let buf = std::fs::read(path).map_err(|e| RecordError::Io {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    let mcap_err = |e: mcap::McapError| RecordError::Mcap {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    if let Some(summary) = mcap::read::Summary::read(&buf).map_err(mcap_err)? {
        for idx in summary
            .metadata_indexes
            .iter()
            .filter(|i| i.name == METADATA_NAME)
        {
            let m = mcap::read::metadata(&buf, idx).map_err(mcap_err)?;
            if let Some(j) = m.metadata.get("json") {
                return serde_json::from_str(j).map_err(|e| RecordError::BadMessage {
                    path: path.to_path_buf(),
                    topic: "metadata".to_string(),
                    index: 0,
                    detail: e.to_string(),
                });
            }
        }
    }
    read_rollout(path).map(|r| r.meta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{Label, RecordOptions, RolloutWriter, StepRecord, partial_path};

    #[test]
    fn metadata_alone_matches_the_full_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut w = RolloutWriter::create(&path, RecordOptions::default()).unwrap();
        w.write_step(&StepRecord {
            step: 0,
            ee_pos_m: [0.0; 3],
            proprio: [0.0; 8],
            action: [0.0; 7],
        })
        .unwrap();
        let meta = RolloutMeta {
            id: "x".into(),
            task: "t".into(),
            init: 1,
            seed: 2,
            prompt: "p".into(),
            perturbation_ids: vec![],
            perturbation_hash: None,
            robot: None,
            condition: "source".into(),
            split: "eval".into(),
            policy_address: "reference".into(),
            policy_metadata: serde_json::Value::Null,
            label: Label::Aborted,
            termination: "policy error".into(),
            steps: 1,
            timings: Default::default(),
            monitor: None,
        };
        w.finish(&meta).unwrap();
        assert_eq!(read_meta(&path).unwrap(), meta);
        assert_eq!(read_meta(&path).unwrap(), read_rollout(&path).unwrap().meta);
        assert!(matches!(
            read_meta(&partial_path(&path)),
            Err(RecordError::Partial { .. })
        ));
        assert!(matches!(
            read_meta(&dir.path().join("none.mcap")),
            Err(RecordError::Io { .. })
        ));
    }
}
