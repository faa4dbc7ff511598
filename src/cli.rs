//! Command-line interface: one file per subcommand under `cli/`.
//!
//! Exit codes (see README): 0 success, 1 a check found problems (e.g. `bddl check`),
//! 2 an error (bad input, I/O, policy failure) or a usage error.

#![warn(missing_docs)]

pub mod bddl;
pub mod bench;
pub mod campaign;
pub mod demos;
pub mod detector;
pub mod dtw;
pub mod experiment;
pub mod flags;
pub mod import;
pub mod log;
pub mod monitor;
pub mod perturb;
pub mod ping;
pub mod policy;
pub mod render;
pub mod report;
pub mod rollout;
pub mod serve;
pub mod tasks;
pub mod value;
pub mod video;

use clap::{Parser, Subcommand};

/// What a subcommand reports back to `main`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Everything ran and every check passed.
    Ok,
    /// The command ran, but some input failed its check.
    ChecksFailed,
}

impl Outcome {
    /// Process exit code for this outcome.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Ok => 0,
            Outcome::ChecksFailed => 1,
        }
    }
}

/// Exit code for an error.
pub const EXIT_ERROR: u8 = 2;

/// `err` and its causes joined by `: `, as `{:#}` prints them, but with a cause left out when
/// the message before it already ends with it: library errors such as `DatasetError::Io` say
/// their source in their own text and also return it as their `source()`.
pub fn error_chain(err: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Reads and parses a TOML config file, or gives the defaults when there is none.
pub fn load_toml<T: serde::de::DeserializeOwned + Default>(
    path: Option<&std::path::PathBuf>,
) -> anyhow::Result<T> {
    let Some(p) = path else {
        return Ok(T::default());
    };
    let text = crate::files::read_to_string_capped(p, crate::files::MAX_META_BYTES)?;
    Ok(crate::files::parse_toml(&text, p)?)
}

/// The command line: the global `-v`/`-q` and one subcommand.
#[derive(Debug, Parser)]
#[command(
    name = "safecast",
    version,
    about = "Contrast sets for VLA failure detectors"
)]
pub struct Cli {
    /// `-v` / `-q`, on every verb.
    #[command(flatten)]
    pub verbosity: log::Verbosity,
    /// The verb.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Parse and check BDDL files.
    Bddl(bddl::Args),
    /// List and check perturbation files; write anti-goal companions.
    Perturb(perturb::Args),
    /// List the tasks of the suite.
    Tasks(tasks::Args),
    /// Run episodes of a policy and label them.
    Rollout(rollout::Args),
    /// Render camera frames and contact sheets.
    Render(render::Args),
    /// Serve an in-process policy over the openpi websocket protocol.
    Serve(serve::Args),
    /// FastDTW distance of two trajectories (CSV x,y,z or rollout .mcap).
    Dtw(dtw::Args),
    /// Check a policy server: metadata, a few inferences, shapes and timings.
    Ping(ping::Args),
    /// Import rollouts into a dataset directory (`npz`, `mcap`, `synthetic`).
    Import(import::Args),
    /// Run a whole campaign: source, contrast and evaluation rollouts, DTW rejection, the
    /// dataset and the C1–C4 experiment (resumable, shardable).
    Campaign(campaign::Args),
    /// The scripted expert's demonstrations as a LeRobot v2.1 dataset (openpi's LIBERO schema).
    Demos(demos::Args),
    /// Fit and save one failure detector (probe + FCP band); score recorded rollouts with it.
    Detector(detector::Args),
    /// Train probes, calibrate functional CP and evaluate C1–C4 over seeds and the α grid.
    Experiment(experiment::Args),
    /// Benchmarks (`trainer`).
    Bench(bench::Args),
    /// Train the embedded learned policy on demonstrations; show a model's card.
    Policy(policy::Args),
    /// Watch a live policy: an openpi websocket proxy that scores hidden states with a saved
    /// detector and adds `safecast/score`, `safecast/alarm`, … to every reply.
    Monitor(monitor::Args),
    /// A campaign's web page: tables, plots and a gallery of replayed episodes.
    Report(report::Args),
    /// One episode as an animated PNG, from recorded frames or by replay.
    Video(video::Args),
}

impl Cli {
    /// Installs the log subscriber (`-v`/`-q`, `RUST_LOG`) and runs the verb.
    pub fn run(self) -> anyhow::Result<Outcome> {
        log::init(self.verbosity);
        match self.command {
            Command::Bddl(args) => bddl::run(args),
            Command::Perturb(args) => perturb::run(args),
            Command::Tasks(args) => tasks::run(args),
            Command::Rollout(args) => rollout::run(args),
            Command::Render(args) => render::run(args),
            Command::Serve(args) => serve::run(args),
            Command::Dtw(args) => dtw::run(args),
            Command::Ping(args) => ping::run(args),
            Command::Import(a) => import::run(a),
            Command::Campaign(a) => campaign::run(a),
            Command::Demos(a) => demos::run(a),
            Command::Detector(a) => detector::run(a),
            Command::Experiment(a) => experiment::run(a),
            Command::Bench(a) => bench::run(a),
            Command::Policy(a) => policy::run(a),
            Command::Monitor(a) => monitor::run(a),
            Command::Report(a) => report::run(a),
            Command::Video(a) => video::run(a),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_the_message_already_ends_with_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let lib = crate::dataset::DatasetError::Io {
            path: "x/index.jsonl".into(),
            source: io,
        };
        let err = anyhow::Error::new(lib).context("importing x");
        assert_eq!(
            format!("{err:#}"),
            "importing x: x/index.jsonl: no such file: no such file"
        );
        assert_eq!(
            error_chain(&err),
            "importing x: x/index.jsonl: no such file"
        );
        // Causes that add something are all kept.
        let err = anyhow::anyhow!("inner").context("middle").context("outer");
        assert_eq!(error_chain(&err), "outer: middle: inner");
    }
}
