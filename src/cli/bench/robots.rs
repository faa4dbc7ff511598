//! `safecast bench robots`: control steps per second of the scripted expert's episodes with
//! the bundled MJCF Panda and with each `--robot` (a URDF arm), on the same task and init,
//! interleaved in rounds, next to the raw `mj_step` rate of each one's scene measured in the
//! same run. Logic: `crate::campaign::scaling`.

use std::path::PathBuf;

use anyhow::Context;

use crate::campaign::scaling::{
    expert_control_steps_per_sec, load_average, raw_control_steps_per_sec,
};
use crate::cli::Outcome;
use crate::scene::{AssetLibrary, SceneOptions};
use crate::task::TaskRegistry;

/// Arguments of `safecast bench robots`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Robot files to compare with the MJCF Panda (TOML or URDF, as `--robot`).
    #[arg(long = "robot", value_name = "FILE", required = true)]
    pub robots: Vec<PathBuf>,
    /// Root of the URDFs' `package://` paths (as `--robot-path`).
    #[arg(long)]
    pub robot_path: Option<PathBuf>,
    /// Task index.
    #[arg(long, default_value_t = 0)]
    pub task: usize,
    /// Init index.
    #[arg(long, default_value_t = 0)]
    pub init: usize,
    /// Control steps timed per robot and round.
    #[arg(long, default_value_t = 400)]
    pub steps: usize,
    /// Rounds (every robot once per round, interleaved); the median is reported.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Runs `safecast bench robots`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load(&crate::task::default_suite_dir())?;
    let task = reg.tasks.get(args.task).context("no such task")?;
    let mut libraries = vec![("MJCF Panda".to_string(), AssetLibrary::bundled())];
    for path in &args.robots {
        let robot = crate::robot::load(path, args.robot_path.as_deref())?;
        let label = format!("{} ({})", robot.name, path.display());
        libraries.push((label, AssetLibrary::bundled().with_robot(robot)?));
    }
    let (mut ctrl, mut raw) = (
        vec![Vec::new(); libraries.len()],
        vec![Vec::new(); libraries.len()],
    );
    for _ in 0..args.rounds.max(1) {
        for (i, (_, library)) in libraries.iter().enumerate() {
            let build = || {
                crate::scene::build(
                    library,
                    &task.name,
                    &task.problem,
                    args.init,
                    &SceneOptions::default(),
                )
                .ok()
            };
            let rate = expert_control_steps_per_sec(build, args.steps)
                .context("the task has no scripted expert, or its scene does not build")?;
            ctrl[i].push(rate);
            let mut scene = build().context("scene")?;
            raw[i].push(raw_control_steps_per_sec(&mut scene, args.steps));
        }
    }
    let load = load_average().map_or("?".into(), |l| {
        format!("{:.2} {:.2} {:.2}", l[0], l[1], l[2])
    });
    println!(
        "task {} init {}: {} control steps x {} rounds per robot (median), load average {load}",
        args.task, args.init, args.steps, args.rounds
    );
    println!(
        "| robot | expert control steps/s | raw mj_step control steps/s | controlled / raw | vs MJCF Panda |"
    );
    println!("|---|---|---|---|---|");
    let base = median(ctrl[0].clone());
    for (i, (label, _)) in libraries.iter().enumerate() {
        let (c, r) = (median(ctrl[i].clone()), median(raw[i].clone()));
        println!(
            "| {label} | {c:.0} | {r:.0} | {:.2} | {:.2}x |",
            c / r,
            c / base
        );
    }
    Ok(Outcome::Ok)
}
