//! `safecast bench workers`: campaign rollouts on 1 and 2 worker threads (`--jobs`), without
//! cameras (the scripted expert) and with them (the reference policy, which renders both
//! cameras at every inference, as campaigns do), next to the raw MuJoCo step and render rates
//! of the same scene measured in the same run. Logic: `crate::campaign::scaling`.

use anyhow::Context;

use crate::campaign::scaling::{
    ScalingRun, load_average, measure, raw_camera_pairs_per_sec, raw_control_steps_per_sec,
    render_device,
};
use crate::cli::Outcome;
use crate::policy::PolicyConfig;
use crate::record::RecordOptions;
use crate::render::RenderProfile;
use crate::rollout::EpisodeConfig;
use crate::rollout::batch::{BatchJob, BatchPlan, Driver};
use crate::rollout::cameras::CameraConfig;
use crate::rollout::select::parse_indices;
use crate::scene::{AssetLibrary, INITS_PER_TASK, SceneOptions};
use crate::task::TaskRegistry;

/// Arguments of `safecast bench workers`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Tasks of the episodes (indices or ranges, as in campaigns).
    #[arg(long, default_value = "0..3")]
    pub tasks: String,
    /// Inits per task.
    #[arg(long, default_value = "0..3")]
    pub inits: String,
    /// Worker counts to compare.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub workers: Vec<usize>,
    /// Rounds; each round runs every worker count once (interleaved), the median is reported.
    #[arg(long, default_value_t = 2)]
    pub rounds: usize,
    /// Camera side of the runs with cameras.
    #[arg(long, default_value_t = 128)]
    pub image_size: u32,
}

fn plan(cameras: Option<CameraConfig>) -> anyhow::Result<BatchPlan> {
    let driver = if cameras.is_some() {
        "reference"
    } else {
        "scripted"
    };
    let policy_cfg = PolicyConfig::default();
    Ok(BatchPlan {
        monitor: None,
        driver: Driver::parse(driver, &policy_cfg)?,
        address: driver.to_string(),
        policy_cfg,
        cameras,
        record_images: false,
        prompt: None,
        out: None,
        record_opts: RecordOptions::default(),
        episode: EpisodeConfig::default(),
        perturb: None,
    })
}

fn median_by(runs: &[ScalingRun], key: impl Fn(&ScalingRun) -> f64) -> ScalingRun {
    let mut v = runs.to_vec();
    v.sort_by(|a, b| key(a).total_cmp(&key(b)));
    v[v.len() / 2]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One line per worker count: the median run by episodes/s, its speed-up over the first.
fn print_runs(workers: &[usize], runs: &[Vec<ScalingRun>], raw_steps: f64, raw_pairs: Option<f64>) {
    let raw = if raw_pairs.is_some() {
        "raw mj_step + render"
    } else {
        "raw mj_step"
    };
    let mut base: Option<f64> = None;
    for (k, &w) in workers.iter().enumerate() {
        let r = median_by(&runs[k], ScalingRun::episodes_per_sec);
        let eps = r.episodes_per_sec();
        let speedup = base.map_or(1.0, |b| eps / b);
        base.get_or_insert(eps);
        println!(
            "  {w} worker(s): {eps:>6.2} episodes/s, {:>6.0} control steps/s, ratio {:.3} to {w} x {raw}, {:.2} cores busy (other processes {:.2}), speed-up {speedup:.2}x{}",
            r.control_steps_per_sec(),
            r.raw_ratio(raw_steps, raw_pairs),
            r.cores_busy(),
            r.other_cores_busy(),
            if r.aborted > 0 {
                format!(", {} aborted", r.aborted)
            } else {
                String::new()
            }
        );
    }
}

/// Runs `safecast bench workers`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let reg = TaskRegistry::load_default()?;
    let tasks =
        parse_indices(&args.tasks, reg.len()).map_err(|e| anyhow::anyhow!("--tasks: {e}"))?;
    let inits =
        parse_indices(&args.inits, INITS_PER_TASK).map_err(|e| anyhow::anyhow!("--inits: {e}"))?;
    anyhow::ensure!(args.rounds >= 1, "--rounds must be at least 1");
    let library = AssetLibrary::bundled();
    let jobs: Vec<BatchJob> = tasks
        .iter()
        .flat_map(|&t| inits.iter().map(move |&i| (t, i)))
        .map(|(t, init)| BatchJob {
            task: &reg.tasks[t],
            init,
            perturbation: None,
            split: "bench".to_string(),
            file_stem: None,
        })
        .collect();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let load = |l: Option<[f64; 3]>| {
        l.map_or("unknown".to_string(), |l| {
            format!("{:.2} {:.2} {:.2}", l[0], l[1], l[2])
        })
    };
    println!(
        "workers bench: {} episodes per run ({} tasks x {} inits), {cores} cores, LP_NUM_THREADS={}, load average {}",
        jobs.len(),
        tasks.len(),
        inits.len(),
        std::env::var("LP_NUM_THREADS").unwrap_or_else(|_| "unset".into()),
        load(load_average())
    );

    // Raw MuJoCo on one thread, same scene (first task and init), measured in every round
    // next to the runs, so that a noisy neighbour hits both alike.
    let first = &reg.tasks[tasks[0]];
    let mut scene = crate::scene::build(
        &library,
        &first.name,
        &first.problem,
        inits[0],
        &SceneOptions::default(),
    )
    .context("building the raw-rate scene")?;
    println!("renderer: {}", render_device(&scene)?);
    for (name, cameras) in [
        ("no cameras (scripted expert)", None),
        (
            "cameras (reference policy, both cameras every inference)",
            Some(CameraConfig {
                size_px: args.image_size,
                profile: RenderProfile::Fast,
            }),
        ),
    ] {
        let plan = plan(cameras)?;
        let mut runs: Vec<Vec<ScalingRun>> = vec![Vec::new(); args.workers.len()];
        let (mut raw_steps, mut raw_pairs) = (Vec::new(), Vec::new());
        for _ in 0..args.rounds {
            raw_steps.push(raw_control_steps_per_sec(&mut scene, 1000));
            raw_pairs.push(raw_camera_pairs_per_sec(
                &mut scene,
                args.image_size,
                RenderProfile::Fast,
                100,
            )?);
            for (k, &w) in args.workers.iter().enumerate() {
                runs[k].push(measure(&library, &jobs, &plan, w));
            }
        }
        let (raw_steps, raw_pairs) = (median(raw_steps), median(raw_pairs));
        println!(
            "{name}; raw on 1 thread: {raw_steps:.0} control steps/s (mj_step x {}), {raw_pairs:.1} camera pairs/s ({} px fast, mjr_render + read pixels)",
            crate::sim::SUBSTEPS,
            args.image_size
        );
        print_runs(&args.workers, &runs, raw_steps, cameras.map(|_| raw_pairs));
    }
    println!("load average at the end {}", load(load_average()));
    Ok(Outcome::Ok)
}
