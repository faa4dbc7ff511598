//! The experiment file: serde structs that only parse, and [`ExperimentConfig::plan`], which
//! resolves names, filters and ranges into an [`ExperimentPlan`].

use serde::{Deserialize, Serialize};

use super::ExperimentError;
use crate::conformal::QuantileRule;
use crate::eval::ALPHA_GRID;
use crate::eval::horizon::{HorizonMode, UnseenTask};
use crate::probe::ProbeConfig;

/// Parsed experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentConfig {
    /// Number of seeds.
    pub seeds: usize,
    /// The first seed; seeds are `seed_base`, `seed_base + 1`, ….
    pub seed_base: u64,
    /// α values to calibrate and evaluate at.
    pub alphas: Vec<f64>,
    /// Probe hyperparameters.
    pub probe: ProbeConfig,
    /// Calibration settings.
    pub calibration: CalibrationConfig,
    /// The configurations to compare (default C1–C4).
    pub configs: Vec<ConfigSpec>,
    /// How rollouts are scored: the matched horizon (default) or the whole episode.
    pub eval: EvalConfig,
}

/// `[eval]`: which part of each rollout the detection figures read (`crate::eval::horizon`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// `matched` (SAFE's: the first min(cut-off, T) inferences, cut-offs frozen from the
    /// source training rollouts) or `episode` (the whole episode; reads its length).
    pub horizon: HorizonMode,
    /// A task with no training rollouts: `error`, or `shortest` (the smallest cut-off).
    pub unseen_task: UnseenTask,
}

/// `[calibration]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// Conformal quantile rule.
    pub rule: QuantileRule,
    /// Share of calibration successes that build the band (split A), in (0, 1).
    pub a_fraction: f64,
    /// Source-calibration successes sampled per seed (0 = all). FCP uses successes only.
    pub source_successes: usize,
    /// Contrast-calibration successes sampled per seed (0 = all).
    pub contrast_successes: usize,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            rule: QuantileRule::Safe,
            a_fraction: 0.3,
            source_successes: 0,
            contrast_successes: 0,
        }
    }
}

/// One `[[configs]]` entry as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigSpec {
    /// Configuration name, e.g. `C4`.
    pub name: String,
    /// Contrast rollouts added to probe training: `none`, `all`, `vision`, `language`, `joint` or `family:<name>`.
    #[serde(default = "none_str")]
    pub train_contrast: String,
    /// Contrast rollouts added to calibration, same values as `train_contrast`.
    #[serde(default = "none_str")]
    pub cal_contrast: String,
}

fn none_str() -> String {
    "none".into()
}

fn spec(name: &str, train: &str, cal: &str) -> ConfigSpec {
    ConfigSpec {
        name: name.into(),
        train_contrast: train.into(),
        cal_contrast: cal.into(),
    }
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            seeds: 30,
            seed_base: 0,
            alphas: ALPHA_GRID.to_vec(),
            probe: ProbeConfig::default(),
            calibration: CalibrationConfig::default(),
            configs: vec![
                spec("C1", "none", "none"),
                spec("C2", "all", "none"),
                spec("C3", "none", "all"),
                spec("C4", "all", "all"),
            ],
            eval: EvalConfig::default(),
        }
    }
}

/// Which contrast-set rollouts a configuration adds.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ContrastFilter {
    /// Every contrast condition.
    All,
    /// Conditions whose every part is a vision family.
    Vision,
    /// Conditions whose every part is `language/…`.
    Language,
    /// Conditions mixing vision and language parts.
    Joint,
    /// Conditions with a part of this family (`lighting`, `language`, …).
    Family(String),
}

impl ContrastFilter {
    /// Parses `none` (→ `None`), `all`, `vision`, `language`, `joint` or `family:<name>`.
    pub fn parse(s: &str) -> Result<Option<ContrastFilter>, String> {
        Ok(Some(match s {
            "none" => return Ok(None),
            "all" => ContrastFilter::All,
            "vision" => ContrastFilter::Vision,
            "language" => ContrastFilter::Language,
            "joint" => ContrastFilter::Joint,
            _ => match s.strip_prefix("family:") {
                Some(f) if !f.is_empty() => ContrastFilter::Family(f.to_string()),
                _ => {
                    return Err(format!(
                        "{s:?} is not none, all, vision, language, joint or family:<name>"
                    ));
                }
            },
        }))
    }

    /// Whether a contrast-set condition passes.
    pub fn matches(&self, condition: &str) -> bool {
        let families: Vec<&str> = condition
            .split('+')
            .map(|p| p.split('/').next().unwrap_or(p))
            .collect();
        let is_lang = |f: &&str| *f == "language";
        match self {
            ContrastFilter::All => true,
            ContrastFilter::Vision => !families.iter().any(is_lang),
            ContrastFilter::Language => families.iter().all(is_lang),
            ContrastFilter::Joint => families.iter().any(is_lang) && !families.iter().all(is_lang),
            ContrastFilter::Family(name) => families.iter().any(|f| f == name),
        }
    }

    pub(crate) fn label(f: &Option<ContrastFilter>) -> String {
        match f {
            None => "source".into(),
            Some(ContrastFilter::All) => "source+contrast".into(),
            Some(ContrastFilter::Vision) => "source+vision".into(),
            Some(ContrastFilter::Language) => "source+language".into(),
            Some(ContrastFilter::Joint) => "source+joint".into(),
            Some(ContrastFilter::Family(n)) => format!("source+family:{n}"),
        }
    }
}

/// A configuration after resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedConfig {
    /// Configuration name.
    pub name: String,
    /// Contrast rollouts added to training; `None` for source only.
    pub train: Option<ContrastFilter>,
    /// Contrast rollouts added to calibration; `None` for source only.
    pub cal: Option<ContrastFilter>,
}

/// Everything needed to run.
#[derive(Debug, Clone, PartialEq)]
pub struct ExperimentPlan {
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// α values, sorted and deduplicated.
    pub alphas: Vec<f64>,
    /// Probe hyperparameters.
    pub probe: ProbeConfig,
    /// Calibration settings.
    pub calibration: CalibrationConfig,
    /// The configurations.
    pub configs: Vec<ResolvedConfig>,
    /// The horizon settings.
    pub eval: EvalConfig,
}

/// The clock baseline's name in every table: score s_t = elapsed inferences.
pub const CLOCK: &str = "Clock";

impl ExperimentConfig {
    /// Resolves names, filters and ranges; `seeds` overrides the file's seed count.
    pub fn plan(&self, seeds: Option<usize>) -> Result<ExperimentPlan, ExperimentError> {
        let bad = |field: &'static str, message: String| ExperimentError::Config { field, message };
        let n = seeds.unwrap_or(self.seeds);
        if n == 0 {
            return Err(bad("seeds", "must be > 0".into()));
        }
        if self.alphas.is_empty() {
            return Err(bad("alphas", "is empty".into()));
        }
        if let Some(a) = self.alphas.iter().find(|a| !(**a > 0.0 && **a < 1.0)) {
            return Err(bad("alphas", format!("{a} is outside (0, 1)")));
        }
        let mut alphas = self.alphas.clone();
        alphas.sort_by(f64::total_cmp);
        alphas.dedup_by(|a, b| crate::eval::same_alpha(*a, *b));
        if !(self.calibration.a_fraction > 0.0 && self.calibration.a_fraction < 1.0) {
            return Err(bad("calibration.a_fraction", "must be in (0, 1)".into()));
        }
        self.probe.validate()?;
        if self.configs.is_empty() {
            return Err(bad("configs", "is empty".into()));
        }
        let mut names = std::collections::BTreeSet::new();
        let mut configs = Vec::new();
        for c in &self.configs {
            if c.name == CLOCK {
                return Err(bad(
                    "configs.name",
                    format!("{CLOCK:?} is reserved for the clock baseline"),
                ));
            }
            if !names.insert(c.name.clone()) {
                return Err(bad("configs.name", format!("{:?} appears twice", c.name)));
            }
            let f = |s: &str, field| {
                ContrastFilter::parse(s).map_err(|m| bad(field, format!("{}: {m}", c.name)))
            };
            configs.push(ResolvedConfig {
                name: c.name.clone(),
                train: f(&c.train_contrast, "configs.train_contrast")?,
                cal: f(&c.cal_contrast, "configs.cal_contrast")?,
            });
        }
        Ok(ExperimentPlan {
            seeds: (0..n as u64).map(|s| self.seed_base + s).collect(),
            alphas,
            probe: self.probe.clone(),
            calibration: self.calibration.clone(),
            configs,
            eval: self.eval,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_by_modality() {
        let v = ContrastFilter::parse("vision").unwrap().unwrap();
        let l = ContrastFilter::parse("language").unwrap().unwrap();
        let j = ContrastFilter::parse("joint").unwrap().unwrap();
        let f = ContrastFilter::parse("family:lighting").unwrap().unwrap();
        let (vis, lang, both) = (
            "lighting/warm_dim",
            "language/passive",
            "lighting/warm_dim+language/passive",
        );
        assert!(v.matches(vis) && !v.matches(lang) && !v.matches(both));
        assert!(!l.matches(vis) && l.matches(lang) && !l.matches(both));
        assert!(!j.matches(vis) && !j.matches(lang) && j.matches(both));
        assert!(f.matches(vis) && !f.matches(lang) && f.matches(both));
        assert_eq!(ContrastFilter::parse("none").unwrap(), None);
        assert!(ContrastFilter::parse("visual").is_err());
    }

    #[test]
    fn config_parses_and_rejects_unknown_fields() {
        let cfg: ExperimentConfig = toml::from_str(
            "seeds = 3\n[probe]\nhidden_units = 8\n[[configs]]\nname = \"C4v\"\ntrain_contrast = \"vision\"\ncal_contrast = \"vision\"\n",
        )
        .unwrap();
        let plan = cfg.plan(None).unwrap();
        assert_eq!(plan.seeds, vec![0, 1, 2]);
        assert_eq!(plan.configs[0].train, Some(ContrastFilter::Vision));
        assert_eq!(plan.alphas.len(), ALPHA_GRID.len());
        assert!(toml::from_str::<ExperimentConfig>("seed = 3\n").is_err());
        // The config a run writes back parses to the same value.
        let written = toml::to_string(&ExperimentConfig::default()).unwrap();
        assert_eq!(
            toml::from_str::<ExperimentConfig>(&written).unwrap(),
            ExperimentConfig::default()
        );
        let bad: ExperimentConfig =
            toml::from_str("[[configs]]\nname = \"x\"\ntrain_contrast = \"visual\"\n").unwrap();
        let e = bad.plan(None).unwrap_err().to_string();
        assert!(e.contains("train_contrast") && e.contains("visual"), "{e}");
    }
}
