//! Campaigns on Slurm: one job-array task per shard, then a finalize job.
//!
//! `safecast campaign … --slurm --shards N` writes two batch scripts into `DIR/slurm/`:
//! `array.sbatch` (array `0-(N-1)`, each task runs `safecast campaign … --shard
//! $SLURM_ARRAY_TASK_ID/N`) and `finalize.sbatch` (the same campaign without `--shard`: whatever
//! is missing, then rejection, the dataset, the experiment and the detector). It submits the
//! array with `sbatch --parsable`, then finalize with `--dependency=afterok:<array>` and
//! `--kill-on-invalid-dep=yes`, so a failed shard cancels finalize instead of leaving it
//! pending forever. Every submission is appended to `DIR/slurm/submissions.jsonl`, which
//! `safecast campaign status` reads to ask `squeue` about the jobs.
//!
//! Rendering the scripts ([`SlurmSetup::array_script`], [`SlurmSetup::finalize_script`]) is
//! pure; [`submit`] and [`query_states`] run the Slurm clients.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

/// Errors of writing and submitting the batch scripts.
#[derive(Debug, thiserror::Error)]
pub enum SlurmError {
    /// `--shards` is 0.
    #[error("--shards must be at least 1")]
    NoShards,
    /// More shards than jobs: every shard past the job count would run nothing.
    #[error(
        "--shards {shards}: the campaign has only {jobs} rollout jobs; use at most {jobs} shards"
    )]
    TooManyShards {
        /// The shards asked for.
        shards: usize,
        /// The campaign's rollout jobs.
        jobs: usize,
    },
    /// An `--sbatch-arg` does not start with `-` or spans lines; holds it.
    #[error("--sbatch-arg `{0}`: an sbatch option starts with `-` and is one line")]
    BadSbatchArg(String),
    /// Writing a script or the submissions log failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `sbatch` could not be run.
    #[error("running `{command}`: {source} (is Slurm's sbatch on PATH?)")]
    Spawn {
        /// The command line.
        command: String,
        /// The spawn error.
        source: std::io::Error,
    },
    /// `sbatch` exited with an error.
    #[error("`{command}` failed ({status}): {stderr}")]
    Sbatch {
        /// The command line.
        command: String,
        /// Its exit status.
        status: String,
        /// Its standard error.
        stderr: String,
    },
    /// `sbatch` printed no job id.
    #[error("`{command}` printed `{stdout}`, not a job id")]
    NoJobId {
        /// The command line.
        command: String,
        /// What it printed.
        stdout: String,
    },
    /// The array job was submitted but the finalize job was not.
    #[error(
        "the array job {array_job} was submitted, but the finalize job was not: {source}; submit \
         it with `sbatch --dependency=afterok:{array_job} {script}`"
    )]
    FinalizeNotSubmitted {
        /// The array job's id.
        array_job: String,
        /// The finalize script, to submit by hand.
        script: String,
        /// Why its submission failed.
        source: Box<SlurmError>,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SlurmError + '_ {
    move |source| SlurmError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Campaign options the batch jobs pass on to `safecast campaign`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Forwarded {
    /// `--policy-config` (absolute).
    pub policy_config: Option<PathBuf>,
    /// `--perturbations` (absolute).
    pub perturbations: PathBuf,
    /// `--suite` (absolute).
    pub suite: PathBuf,
    /// `--jobs`; default: the CPUs Slurm gave the job (`SLURM_CPUS_PER_TASK`, else 1).
    pub jobs: Option<usize>,
    /// `--experiment` (absolute), every job (a search's shards fit per-round detectors).
    pub experiment: Option<PathBuf>,
    /// `--seeds`, finalize only.
    pub seeds: Option<usize>,
    /// `--no-experiment`, finalize only.
    pub no_experiment: bool,
    /// `--policy-server-cmd`.
    pub policy_server_cmd: Option<String>,
    /// `--policy-server-timeout`.
    pub policy_server_timeout_secs: Option<f64>,
}

/// Everything the two batch scripts are made of.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmSetup {
    /// The `safecast` binary the jobs run (absolute; on the shared filesystem).
    pub binary: PathBuf,
    /// The campaign directory (absolute; on the shared filesystem).
    pub dir: PathBuf,
    /// Number of array tasks (shards).
    pub shards: usize,
    /// Extra `#SBATCH` options for both scripts (`--partition=gpu`, `--gres=gpu:1`, …).
    pub sbatch_args: Vec<String>,
    /// Campaign options forwarded to every job.
    pub forwarded: Forwarded,
    /// Arrays after the first for an adaptive or random contrast search: one per round past
    /// round 0, each depending on the one before (`rounds − 1`; 0 for a fixed contrast set).
    pub search_rounds: usize,
}

/// Single-quotes `s` for `sh` when it has anything but safe characters.
pub fn shell_quote(s: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c);
    if !s.is_empty() && s.chars().all(safe) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

fn path_arg(p: &Path) -> String {
    shell_quote(&p.display().to_string())
}

/// Checks `--shards` against the campaign's `jobs` rollout jobs (issue 28): a shard that
/// owns no job would be an array task that runs nothing.
pub fn check_shards(shards: usize, jobs: usize) -> Result<(), SlurmError> {
    if shards > jobs.max(1) {
        return Err(SlurmError::TooManyShards { shards, jobs });
    }
    Ok(())
}

impl SlurmSetup {
    /// Checks the shard count and the sbatch options.
    pub fn validate(&self) -> Result<(), SlurmError> {
        if self.shards == 0 {
            return Err(SlurmError::NoShards);
        }
        if let Some(bad) = self
            .sbatch_args
            .iter()
            .find(|a| !a.starts_with('-') || a.contains('\n') || a.contains('\r'))
        {
            return Err(SlurmError::BadSbatchArg(bad.clone()));
        }
        Ok(())
    }

    /// `DIR/slurm`.
    pub fn slurm_dir(&self) -> PathBuf {
        self.dir.join("slurm")
    }

    /// `DIR/slurm/array.sbatch`.
    pub fn array_path(&self) -> PathBuf {
        self.slurm_dir().join("array.sbatch")
    }

    /// `DIR/slurm/finalize.sbatch`.
    pub fn finalize_path(&self) -> PathBuf {
        self.slurm_dir().join("finalize.sbatch")
    }

    fn job_name(&self) -> String {
        let name = self
            .dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let name: String = name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        format!("safecast-{name}")
    }

    /// `safecast campaign DIR/campaign.toml --out DIR …`, one option per line.
    fn command(&self, finalize: bool) -> String {
        let f = &self.forwarded;
        let jobs = f.jobs.map_or_else(
            || "\"${SLURM_CPUS_PER_TASK:-1}\"".to_string(),
            |j| j.to_string(),
        );
        let mut lines = vec![
            format!(
                "{} campaign {}",
                path_arg(&self.binary),
                path_arg(&self.dir.join("campaign.toml"))
            ),
            format!("--out {}", path_arg(&self.dir)),
            format!("--suite {}", path_arg(&f.suite)),
            format!("--perturbations {}", path_arg(&f.perturbations)),
            format!("--jobs {jobs}"),
        ];
        if let Some(p) = &f.policy_config {
            lines.push(format!("--policy-config {}", path_arg(p)));
        }
        if let Some(cmd) = &f.policy_server_cmd {
            lines.push(format!("--policy-server-cmd {}", shell_quote(cmd)));
        }
        if let Some(t) = f.policy_server_timeout_secs {
            lines.push(format!("--policy-server-timeout {t}"));
        }
        // Shards of a search fit the per-round detector with the experiment's probe settings.
        if let Some(p) = &f.experiment {
            lines.push(format!("--experiment {}", path_arg(p)));
        }
        if finalize {
            if let Some(s) = f.seeds {
                lines.push(format!("--seeds {s}"));
            }
            if f.no_experiment {
                lines.push("--no-experiment".to_string());
            }
        } else {
            lines.push(format!(
                "--shard \"${{SLURM_ARRAY_TASK_ID}}/{}\"",
                self.shards
            ));
        }
        lines.join(" \\\n  ")
    }

    fn header(&self, what: &str, directives: &[String]) -> String {
        let mut s = format!(
            "#!/bin/bash\n# safecast campaign {}: {what}\n# Written by `safecast campaign --slurm`; \
             `safecast campaign status {}` shows progress.\n",
            self.dir.display(),
            self.dir.display()
        );
        for d in directives.iter().chain(&self.sbatch_args) {
            s.push_str(&format!("#SBATCH {d}\n"));
        }
        s.push_str("set -euo pipefail\n");
        s
    }

    /// The job-array script: task `i` runs shard `i/N`.
    pub fn array_script(&self) -> String {
        let logs = self.slurm_dir().join("logs");
        let directives = vec![
            format!("--job-name={}", self.job_name()),
            format!("--array=0-{}", self.shards.saturating_sub(1)),
            format!("--output={}", logs.join("shard-%a.%A.out").display()),
        ];
        let mut s = self.header(
            &format!(
                "one array task per shard ({} shards). Rerun shards i,j with `sbatch --array=i,j {}`.",
                self.shards,
                self.array_path().display()
            ),
            &directives,
        );
        s.push_str(&format!("exec {}\n", self.command(false)));
        s
    }

    /// The finalize script: the campaign without `--shard`.
    pub fn finalize_script(&self) -> String {
        let logs = self.slurm_dir().join("logs");
        let directives = vec![
            format!("--job-name={}-finalize", self.job_name()),
            format!("--output={}", logs.join("finalize.%j.out").display()),
        ];
        let mut s = self.header(
            "finalize: reruns whatever is missing, then rejection, dataset, experiment, detector.",
            &directives,
        );
        s.push_str(&format!("exec {}\n", self.command(true)));
        s
    }

    /// Writes both scripts (executable) and creates `DIR/slurm/logs`.
    pub fn write_scripts(&self) -> Result<(), SlurmError> {
        self.validate()?;
        let logs = self.slurm_dir().join("logs");
        std::fs::create_dir_all(&logs).map_err(io_err(&logs))?;
        for (path, text) in [
            (self.array_path(), self.array_script()),
            (self.finalize_path(), self.finalize_script()),
        ] {
            std::fs::write(&path, text).map_err(io_err(&path))?;
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755))
                .map_err(io_err(&path))?;
        }
        Ok(())
    }

    /// The sbatch command lines [`submit`] runs (`<array id>` stands for the array's id).
    pub fn sbatch_commands(&self, array: Option<&str>) -> [Vec<String>; 2] {
        let mut first = vec!["sbatch".to_string(), "--parsable".to_string()];
        if let Some(a) = array {
            first.push(format!("--array={a}"));
        }
        first.push(self.array_path().display().to_string());
        let second = vec![
            "sbatch".to_string(),
            "--parsable".to_string(),
            "--dependency=afterok:<array id>".to_string(),
            "--kill-on-invalid-dep=yes".to_string(),
            self.finalize_path().display().to_string(),
        ];
        [first, second]
    }
}

/// One submission, as logged in `DIR/slurm/submissions.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    /// Number of shards.
    pub shards: usize,
    /// The array job id; `None` when no shard had anything left to run.
    pub array_job: Option<String>,
    /// The array indices submitted (`0-2`, `1`, …).
    pub array: Option<String>,
    /// The array jobs of a search's rounds after round 0, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub round_jobs: Vec<String>,
    /// The finalize job's id.
    pub finalize_job: String,
    /// Submission time, Unix seconds.
    pub submitted_unix_secs: u64,
}

/// `--array` value for shard indices, e.g. `[0, 1, 2, 5]` -> `0-2,5`.
pub fn array_spec(shards: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < shards.len() {
        let start = shards[i];
        let mut end = start;
        while i + 1 < shards.len() && shards[i + 1] == end + 1 {
            i += 1;
            end = shards[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

fn sbatch(args: &[String]) -> Result<String, SlurmError> {
    let command = args.join(" ");
    let out = Command::new(&args[0])
        .args(&args[1..])
        .output()
        .map_err(|source| SlurmError::Spawn {
            command: command.clone(),
            source,
        })?;
    if !out.status.success() {
        return Err(SlurmError::Sbatch {
            command,
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let stdout = String::from_utf8_lossy(&out.stdout).trim().to_string();
    // `--parsable` prints `<id>` or `<id>;<cluster>`.
    let id = stdout
        .split(';')
        .next()
        .unwrap_or_default()
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(SlurmError::NoJobId { command, stdout });
    }
    Ok(id)
}

/// Submits the array (only `shards` when given; none at all when that list is empty) and then
/// finalize, and appends the submission to `DIR/slurm/submissions.jsonl`.
pub fn submit(setup: &SlurmSetup, shards: Option<&[usize]>) -> Result<Submission, SlurmError> {
    let spec = shards.map(array_spec);
    let array_job = match spec.as_deref() {
        Some("") => None,
        spec => {
            let [first, _] = setup.sbatch_commands(spec);
            Some(sbatch(&first)?)
        }
    };
    // A search's later rounds: the whole array again, each after the one before.
    let mut round_jobs = Vec::new();
    let mut last = array_job.clone();
    for _ in 0..setup.search_rounds {
        let mut args = vec!["sbatch".to_string(), "--parsable".to_string()];
        if let Some(a) = &last {
            args.push(format!("--dependency=afterok:{a}"));
            args.push("--kill-on-invalid-dep=yes".to_string());
        }
        args.push(setup.array_path().display().to_string());
        let id = sbatch(&args)?;
        round_jobs.push(id.clone());
        last = Some(id);
    }
    let mut second = vec!["sbatch".to_string(), "--parsable".to_string()];
    if let Some(a) = &last {
        second.push(format!("--dependency=afterok:{a}"));
        second.push("--kill-on-invalid-dep=yes".to_string());
    }
    second.push(setup.finalize_path().display().to_string());
    let finalize_job = sbatch(&second).map_err(|e| match &array_job {
        Some(a) => SlurmError::FinalizeNotSubmitted {
            array_job: a.clone(),
            script: setup.finalize_path().display().to_string(),
            source: Box::new(e),
        },
        None => e,
    })?;
    let submission = Submission {
        shards: setup.shards,
        array: array_job
            .as_ref()
            .map(|_| spec.unwrap_or_else(|| format!("0-{}", setup.shards - 1))),
        array_job,
        round_jobs,
        finalize_job,
        submitted_unix_secs: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    };
    let log = setup.slurm_dir().join("submissions.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .map_err(io_err(&log))?;
    let line = serde_json::to_string(&submission).unwrap_or_default();
    writeln!(f, "{line}").map_err(io_err(&log))?;
    Ok(submission)
}

/// The submissions logged in `DIR/slurm/submissions.jsonl` (none when there is no log;
/// lines that do not parse are skipped).
pub fn submissions(dir: &Path) -> Vec<Submission> {
    std::fs::read_to_string(dir.join("slurm").join("submissions.jsonl"))
        .map(|text| {
            text.lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        })
        .unwrap_or_default()
}

/// A job's state as `squeue` reports it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct JobState {
    /// `12_1`, `12_[0-2]`, `13`.
    pub id: String,
    /// `PENDING`, `RUNNING`, `COMPLETED`, `FAILED`, `CANCELLED`, …
    pub state: String,
    /// Slurm's reason (`None`, `Dependency`, `NonZeroExitCode`, `DependencyNeverSatisfied`, …).
    pub reason: String,
}

/// Parses `squeue -h -o '%i|%T|%r'` lines.
pub fn parse_squeue(text: &str) -> Vec<JobState> {
    let mut out: Vec<JobState> = text
        .lines()
        .filter_map(|l| {
            let mut it = l.trim().splitn(3, '|');
            let id = it.next()?.trim();
            let state = it.next()?.trim();
            let reason = it.next().unwrap_or_default().trim();
            (!id.is_empty()).then(|| JobState {
                id: id.to_string(),
                state: state.to_string(),
                reason: reason.to_string(),
            })
        })
        .collect();
    out.sort_by(|a, b| a.id.cmp(&b.id));
    out
}

/// What `squeue --states=all` still knows about `ids` (finished jobs stay listed for Slurm's
/// `MinJobAge`). `Err` says why it could not be asked.
pub fn query_states(ids: &[String]) -> Result<Vec<JobState>, String> {
    if ids.is_empty() {
        return Ok(Vec::new());
    }
    let out = Command::new("squeue")
        .args(["--states=all", "-h", "-o", "%i|%T|%r", "-j", &ids.join(",")])
        .output()
        .map_err(|e| format!("squeue: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "squeue: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(parse_squeue(&String::from_utf8_lossy(&out.stdout)))
}

/// The state of each array task of `array_job` by shard, from `states`.
pub fn shard_states(array_job: &str, states: &[JobState]) -> BTreeMap<usize, String> {
    let mut out = BTreeMap::new();
    let prefix = format!("{array_job}_");
    for s in states {
        let Some(task) = s.id.strip_prefix(&prefix) else {
            continue;
        };
        let label = if s.reason.is_empty() || s.reason == "None" {
            s.state.clone()
        } else {
            format!("{} ({})", s.state, s.reason)
        };
        if let Ok(i) = task.parse::<usize>() {
            out.insert(i, label);
        } else if let Some(spec) = task.strip_prefix('[').and_then(|t| t.strip_suffix(']')) {
            // Pending tasks: `[0-2]`, `[1,3]`, `[0-9%2]`.
            let spec = spec.split('%').next().unwrap_or_default();
            for part in spec.split(',') {
                let (a, b) = part.split_once('-').unwrap_or((part, part));
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    for i in a..=b {
                        out.insert(i, label.clone());
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> SlurmSetup {
        SlurmSetup {
            search_rounds: 0,
            binary: "/opt/safecast/bin/safecast".into(),
            dir: "/shared/runs/my campaign".into(),
            shards: 3,
            sbatch_args: vec!["--partition=gpu".into(), "--gres=gpu:1".into()],
            forwarded: Forwarded {
                perturbations: "/opt/p".into(),
                suite: "/opt/s".into(),
                policy_server_cmd: Some("serve.py --port {port} --name 'x'".into()),
                seeds: Some(2),
                ..Forwarded::default()
            },
        }
    }

    #[test]
    fn the_array_script_runs_one_shard_per_task() {
        let s = setup().array_script();
        assert!(s.starts_with("#!/bin/bash\n"), "{s}");
        assert!(s.contains("#SBATCH --array=0-2\n"), "{s}");
        assert!(
            s.contains("#SBATCH --partition=gpu\n#SBATCH --gres=gpu:1\n"),
            "{s}"
        );
        assert!(s.contains("--shard \"${SLURM_ARRAY_TASK_ID}/3\""), "{s}");
        assert!(
            s.contains("'/shared/runs/my campaign/campaign.toml'"),
            "{s}"
        );
        assert!(
            s.contains("--policy-server-cmd 'serve.py --port {port} --name '\\''x'\\'''"),
            "{s}"
        );
        assert!(s.contains("--jobs \"${SLURM_CPUS_PER_TASK:-1}\""), "{s}");
        // The experiment's options belong to finalize.
        assert!(!s.contains("--seeds"), "{s}");
        let f = setup().finalize_script();
        assert!(!f.contains("--shard") && !f.contains("--array"), "{f}");
        assert!(f.contains("--seeds 2"), "{f}");
        assert!(f.contains("#SBATCH --gres=gpu:1\n"), "{f}");
    }

    #[test]
    fn bad_setups_are_refused() {
        let mut s = setup();
        s.shards = 0;
        assert!(matches!(s.validate(), Err(SlurmError::NoShards)));
        let mut s = setup();
        s.sbatch_args.push("gres=gpu:1".into());
        assert!(matches!(s.validate(), Err(SlurmError::BadSbatchArg(_))));
        let mut s = setup();
        s.sbatch_args.push("--x\n#SBATCH --y".into());
        assert!(s.validate().is_err());
    }

    #[test]
    fn quoting_and_array_specs() {
        assert_eq!(shell_quote("/a/b-c_d.e"), "/a/b-c_d.e");
        assert_eq!(shell_quote("a b"), "'a b'");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
        assert_eq!(array_spec(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(array_spec(&[1]), "1");
        assert_eq!(array_spec(&[]), "");
    }

    #[test]
    fn squeue_lines_map_to_shards() {
        let states = parse_squeue(
            "13|CANCELLED|DependencyNeverSatisfied\n12_2|COMPLETED|None\n12_1|FAILED|NonZeroExitCode\n12_[3-4,6%2]|PENDING|None\n",
        );
        assert_eq!(states.len(), 4);
        let by_shard = shard_states("12", &states);
        assert_eq!(by_shard[&1], "FAILED (NonZeroExitCode)");
        assert_eq!(by_shard[&2], "COMPLETED");
        assert_eq!(by_shard[&3], "PENDING");
        assert_eq!(by_shard[&6], "PENDING");
        assert!(!by_shard.contains_key(&5) && !by_shard.contains_key(&0));
    }
}
