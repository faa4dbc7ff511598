//! LIBERO's init states: `init_files/<suite>/<task>.pruned_init.npz`, a zip holding
//! `states.npy`, (50, 1 + nq + nv) float64 rows `[time, qpos, qvel]`.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::LiberoError;

/// Init states per LIBERO task.
pub const INITS: usize = 50;
/// The largest init file accepted, bytes.
const MAX_BYTES: u64 = 64 << 20;

/// A task's init states.
#[derive(Debug, Clone, PartialEq)]
pub struct InitStates {
    /// The file they came from.
    pub path: PathBuf,
    /// One row per init: `[time, qpos (nq), qvel (nv)]`.
    pub rows: Vec<Vec<f64>>,
}

impl InitStates {
    /// The init-state file of a BDDL file: same stem, `.pruned_init.npz`, in `init_files/<suite>`.
    pub fn path_for(init_files: &Path, suite: &str, bddl: &Path) -> PathBuf {
        let stem = bddl
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        init_files
            .join(suite)
            .join(format!("{stem}.pruned_init.npz"))
    }

    /// Reads an init-state file.
    pub fn read(path: &Path) -> Result<Self, LiberoError> {
        let bytes = crate::files::read_capped(path, MAX_BYTES)?;
        let err = |what: String| LiberoError::State {
            path: path.to_path_buf(),
            what,
        };
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
            .map_err(|e| err(format!("not a zip (.npz): {e}")))?;
        let mut entry = zip
            .by_name("states.npy")
            .map_err(|e| err(format!("no states.npy: {e}")))?;
        if entry.size() > MAX_BYTES {
            return Err(err(format!(
                "states.npy is {} bytes, more than the {MAX_BYTES} accepted",
                entry.size()
            )));
        }
        let mut npy = Vec::new();
        entry
            .read_to_end(&mut npy)
            .map_err(|e| err(format!("states.npy: {e}")))?;
        let file = npyz::NpyFile::new(&npy[..]).map_err(|e| err(format!("states.npy: {e}")))?;
        let shape = file.shape().to_vec();
        let [rows, cols] = shape[..] else {
            return Err(err(format!(
                "states.npy has shape {shape:?}, expected (inits, 1 + nq + nv)"
            )));
        };
        if file.order() != npyz::Order::C {
            return Err(err("states.npy is Fortran-ordered".into()));
        }
        let flat: Vec<f64> = file
            .into_vec()
            .map_err(|e| err(format!("states.npy is not float64: {e}")))?;
        let rows = flat
            .chunks(cols as usize)
            .take(rows as usize)
            .map(<[f64]>::to_vec)
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            rows,
        })
    }

    /// Init `i`, checked against the count and the model's state length.
    pub fn row(&self, init: usize, state_len: usize) -> Result<&[f64], LiberoError> {
        let row = self.rows.get(init).ok_or_else(|| LiberoError::State {
            path: self.path.clone(),
            what: format!(
                "init {init} does not exist: the file holds inits 0..{}",
                self.rows.len()
            ),
        })?;
        if row.len() != state_len {
            return Err(LiberoError::State {
                path: self.path.clone(),
                what: format!(
                    "a state has {} values, but the model needs 1 + nq + nv = {state_len}",
                    row.len()
                ),
            });
        }
        Ok(row)
    }
}
