//! `safecast bench <target>`: speed figures printed to stdout (never asserted in tests).

pub mod campaign;
pub mod demos;
pub mod learned;
pub mod monitor;
pub mod report;
pub mod robots;
pub mod trainer;
pub mod workers;
pub mod world;

use crate::cli::Outcome;

/// Arguments of `safecast bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The subcommand.
    #[command(subcommand)]
    pub target: Target,
}

/// What to benchmark.
#[derive(Debug, clap::Subcommand)]
pub enum Target {
    /// Probe training, FCP and evaluation on paper-sized synthetic data.
    Trainer(trainer::Args),
    /// Training samples/s and inference latency of the learned policy.
    Learned(learned::Args),
    /// `safecast demos` throughput against bare rollouts of the same episodes.
    Demos(demos::Args),
    /// The runtime monitor: latency over a direct connection, and a checked load run.
    Monitor(monitor::Args),
    /// Campaign rollouts on 1 vs 2 worker threads, with and without cameras.
    Workers(workers::Args),
    /// One campaign per policy, back to back: wall times and their ratio.
    Campaign(campaign::Args),
    /// `safecast report` on a finished campaign (into a mirror): time, clips and bytes.
    Report(report::Args),
    /// Control steps/s of URDF arms against the MJCF Panda, beside raw `mj_step`.
    Robots(robots::Args),
    /// LIBERO's world: steps/s with no camera and with both cameras in each profile, beside
    /// raw `mj_step` (+ render) and, with `--peer`, robosuite-LIBERO.
    World(world::Args),
}

/// Runs `safecast bench`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    match args.target {
        Target::Trainer(a) => trainer::run(a),
        Target::Learned(a) => learned::run(a),
        Target::Demos(a) => demos::run(a),
        Target::Monitor(a) => monitor::run(a),
        Target::Workers(a) => workers::run(a),
        Target::Campaign(a) => campaign::run(a),
        Target::Report(a) => report::run(a),
        Target::Robots(a) => robots::run(a),
        Target::World(a) => world::run(a),
    }
}
