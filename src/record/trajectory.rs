//! A trajectory for DTW from disk: a CSV of `x,y,z` rows or a recorded rollout (its end-effector
//! path minus the first position, SPEC §4).

use std::io::Read as _;
use std::path::{Path, PathBuf};

use crate::dtw::{MAX_CSV_POINTS, Point, parse_csv, relative_trajectory};

use super::RecordError;

/// Largest CSV file read (a full [`MAX_CSV_POINTS`] trajectory fits).
pub const MAX_CSV_BYTES: u64 = 256 << 20;

/// Why a trajectory file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file could not be opened or is not UTF-8 text.
    #[error("cannot read {} as UTF-8 text", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        #[source]
        source: std::io::Error,
    },
    /// The CSV file is larger than [`MAX_CSV_BYTES`].
    #[error("{}: larger than {MAX_CSV_BYTES} bytes; a trajectory CSV holds at most {MAX_CSV_POINTS} points", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
    },
    /// A CSV row is not three finite numbers.
    #[error("{}:{line}: {message}", path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line of the bad row.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// The rollout record could not be read.
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Loads a trajectory: a rollout `.mcap` (or `.mcap.partial`) gives its end-effector positions
/// relative to the first; any other file is read as CSV.
pub fn load_trajectory(path: &Path) -> Result<Vec<Point>, TrajectoryError> {
    let name = path.to_string_lossy();
    if name.ends_with(".mcap") || name.ends_with(".mcap.partial") {
        let rec = super::read_rollout(path)?;
        let ee: Vec<Point> = rec.steps.iter().map(|s| s.ee_pos_m).collect();
        return Ok(relative_trajectory(&ee));
    }
    let mut text = String::new();
    crate::files::open_regular(path)
        .map_err(|e| std::io::Error::other(e.detail()))
        .and_then(|f| f.take(MAX_CSV_BYTES + 1).read_to_string(&mut text))
        .map_err(|source| TrajectoryError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if text.len() as u64 > MAX_CSV_BYTES {
        return Err(TrajectoryError::TooLarge {
            path: path.to_path_buf(),
        });
    }
    parse_csv(&text).map_err(|e| TrajectoryError::Csv {
        path: path.to_path_buf(),
        line: e.line,
        message: e.message,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_loads_and_a_bad_row_names_its_line() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("a.csv");
        std::fs::write(&good, "0,0,0\n0.1,0,0\n").unwrap();
        assert_eq!(load_trajectory(&good).unwrap().len(), 2);
        let bad = dir.path().join("b.csv");
        std::fs::write(&bad, "0,0,0\n0.1,zz,0\n").unwrap();
        let e = load_trajectory(&bad).unwrap_err();
        assert!(matches!(e, TrajectoryError::Csv { line: 2, .. }), "{e}");
        assert!(e.to_string().starts_with(&format!("{}:2: ", bad.display())));
        let missing = dir.path().join("none.csv");
        assert!(matches!(
            load_trajectory(&missing),
            Err(TrajectoryError::Io { .. })
        ));
    }
}
