//! The checks of a loaded `detector.json` (issue 28): a file that parses but means nothing
//! (a negative σ, empty band vectors, α outside (0, 1), a non-finite number, a zero or absurd
//! hidden dimension) is refused on load, naming the file and the field, so `detector score`,
//! `monitor`, `rollout --monitor` and `campaign --monitor` never run a detector that would
//! alarm on everything or on nothing.

use std::path::Path;

use super::{DetectorError, DetectorInfo, FORMAT};

/// The largest hidden dimension a detector may take (the policy config's `hidden_dim` limit).
pub const MAX_HIDDEN_DIM: usize = 1 << 21;
/// The longest band (inference steps) a detector may hold.
pub const MAX_BAND_STEPS: usize = 1 << 20;

fn invalid(path: &Path, field: &'static str, message: impl Into<String>) -> DetectorError {
    DetectorError::Invalid {
        path: path.to_path_buf(),
        field,
        message: message.into(),
    }
}

/// The first value of `v` that is not finite, or `min` or below (`strict`) / under `min`.
fn first_bad(v: &[f64], min: Option<f64>) -> Option<(usize, f64)> {
    v.iter()
        .copied()
        .enumerate()
        .find(|&(_, x)| !x.is_finite() || min.is_some_and(|m| x <= m))
}

impl DetectorInfo {
    /// Checks that every field means something; `path` is the `detector.json` it came from.
    pub fn validate(&self, path: &Path) -> Result<(), DetectorError> {
        if self.format != FORMAT {
            return Err(DetectorError::Format {
                path: path.to_path_buf(),
                got: self.format,
            });
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(invalid(
                path,
                "alpha",
                format!("{} is not in (0, 1)", self.alpha),
            ));
        }
        if self.config.trim().is_empty() {
            return Err(invalid(path, "config", "is empty"));
        }
        if self.hidden_dim == 0 || self.hidden_dim > MAX_HIDDEN_DIM {
            return Err(invalid(
                path,
                "hidden_dim",
                format!("{} is not in 1..={MAX_HIDDEN_DIM}", self.hidden_dim),
            ));
        }
        let steps = self.band_mu.len();
        if steps == 0 {
            return Err(invalid(
                path,
                "band_mu",
                "is empty: a band needs one value per inference step",
            ));
        }
        if steps > MAX_BAND_STEPS {
            return Err(invalid(
                path,
                "band_mu",
                format!("has {steps} steps; the limit is {MAX_BAND_STEPS}"),
            ));
        }
        if self.band_sigma.len() != steps {
            return Err(invalid(
                path,
                "band_sigma",
                format!("has {} values, band_mu has {steps}", self.band_sigma.len()),
            ));
        }
        if let Some((i, x)) = first_bad(&self.band_mu, None) {
            return Err(invalid(
                path,
                "band_mu",
                format!("value {i} is {x}, not finite"),
            ));
        }
        if let Some((i, x)) = first_bad(&self.band_sigma, Some(0.0)) {
            return Err(invalid(
                path,
                "band_sigma",
                format!("value {i} is {x}; σ must be finite and > 0"),
            ));
        }
        if let Some(q) = self.band_q
            && !q.is_finite()
        {
            return Err(invalid(
                path,
                "band_q",
                format!("{q} is not finite (null means the band never alarms)"),
            ));
        }
        if let Some((task, _)) = self.horizon.cutoffs.iter().find(|&(_, &c)| c == 0) {
            return Err(invalid(
                path,
                "horizon.cutoffs",
                format!("task `{task}` has cut-off 0; a cut-off is at least 1 inference"),
            ));
        }
        if self.horizon.mode == crate::eval::horizon::HorizonMode::Matched
            && self.horizon.cutoffs.is_empty()
        {
            return Err(invalid(
                path,
                "horizon.cutoffs",
                "is empty, but the mode is `matched`",
            ));
        }
        if self.train_rollouts == 0 {
            return Err(invalid(path, "train_rollouts", "is 0"));
        }
        if self.calibration_successes < 2 {
            return Err(invalid(
                path,
                "calibration_successes",
                format!(
                    "{} is fewer than the 2 a band needs",
                    self.calibration_successes
                ),
            ));
        }
        Ok(())
    }
}
