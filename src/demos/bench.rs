//! `safecast bench demos`: demonstrations per minute against the bare rollout of the same
//! episodes (the expert with both cameras rendered every step, nothing converted, encoded or
//! written), on the same number of workers, in the same run.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use crate::rollout::cameras::{CameraConfig, Cameras};
use crate::rollout::{ActError, Actor, Decision, ScriptedExpert, run_episode};
use crate::scene::{AssetLibrary, Scene, SceneOptions};

use super::{DemoError, DemoPlan, DemoRequest};

/// The expert with both cameras rendered every step and the frames dropped.
struct RenderOnly {
    expert: ScriptedExpert,
    cfg: CameraConfig,
    cameras: Option<Cameras>,
}

impl Actor for RenderOnly {
    fn begin(&mut self, scene: &Scene) -> Result<(), ActError> {
        self.cameras = Some(Cameras::new(scene, &self.cfg)?);
        Ok(())
    }
    fn act(&mut self, scene: &mut Scene, _step: usize) -> Result<Decision, ActError> {
        if let Some(c) = self.cameras.as_mut() {
            std::hint::black_box(c.render(scene)?);
        }
        let a = ScriptedExpert::act(&mut self.expert, &scene.sim);
        Ok(Decision::action(a.map(|x| f64::from(x as f32))))
    }
}

/// Figures of one image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchFigures {
    /// Side of both camera images, pixels.
    pub size_px: u32,
    /// Episodes measured.
    pub episodes: usize,
    /// Bare rollouts (render every step, nothing written) per minute.
    pub rollout_per_min: f64,
    /// `safecast demos` episodes per minute (kept or not), dataset written.
    pub demos_per_min: f64,
    /// Parquet bytes written per kept episode.
    pub bytes_per_episode: f64,
}

impl BenchFigures {
    /// demos / bare rollout throughput.
    pub fn ratio(&self) -> f64 {
        self.demos_per_min / self.rollout_per_min.max(f64::MIN_POSITIVE)
    }
}

/// Bare rollouts of the plan's jobs on `workers` threads; returns the wall seconds.
fn bare_rollouts(library: &AssetLibrary, plan: &DemoPlan, workers: usize) -> f64 {
    let t = Instant::now();
    let next = AtomicUsize::new(0);
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers.max(1))
            .map(|_| {
                s.spawn(|| {
                    while let Some(job) = plan.jobs.get(next.fetch_add(1, Ordering::SeqCst)) {
                        let opts = SceneOptions {
                            seed_space: plan.seed_space,
                            ..SceneOptions::default()
                        };
                        let Ok(mut scene) = crate::scene::build(
                            library,
                            &job.task.name,
                            &job.task.problem,
                            job.init,
                            &opts,
                        ) else {
                            continue;
                        };
                        let Some(expert) = crate::rollout::expert::for_scene(&scene) else {
                            continue;
                        };
                        let mut actor = RenderOnly {
                            expert,
                            cfg: plan.cameras,
                            cameras: None,
                        };
                        std::hint::black_box(run_episode(&mut scene, &mut actor, &plan.episode));
                    }
                })
            })
            .collect();
        // The workers rendered: wait for their exit, not just their closures' end.
        crate::render::threads::join_all(handles);
    });
    t.elapsed().as_secs_f64()
}

/// Runs both on `req` (its `out` must be a fresh directory) and returns the figures.
pub fn run(
    library: &AssetLibrary,
    req: DemoRequest,
    workers: usize,
) -> Result<BenchFigures, DemoError> {
    let out = req.out.clone();
    let size_px = req.cameras.size_px;
    let plan = DemoPlan::new(req)?;
    let n = plan.jobs.len();
    // Warm the per-task caches (asset extents) so that neither timing pays for them.
    for job in plan.jobs.iter().take(1) {
        let _ = crate::scene::build(
            library,
            &job.task.name,
            &job.task.problem,
            0,
            &SceneOptions::default(),
        );
    }
    let bare_secs = bare_rollouts(library, &plan, workers);
    let t = Instant::now();
    let summary = super::run(library, &plan, workers, |_| {})?;
    let demos_secs = t.elapsed().as_secs_f64();
    remove_dataset(&out)?;
    Ok(BenchFigures {
        size_px,
        episodes: n,
        rollout_per_min: 60.0 * n as f64 / bare_secs.max(1e-9),
        demos_per_min: 60.0 * n as f64 / demos_secs.max(1e-9),
        bytes_per_episode: summary.bytes as f64 / summary.totals.episodes.max(1) as f64,
    })
}

fn remove_dataset(out: &Path) -> Result<(), DemoError> {
    std::fs::remove_dir_all(out).map_err(|e| DemoError::io(out, e))
}
