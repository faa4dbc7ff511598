//! How campaign rollouts scale with worker threads (`safecast bench workers`).
//!
//! [`measure`] runs one batch of episodes on `workers` threads and reports wall time, the
//! process's CPU time (all threads, including the GL driver's: llvmpipe rasterises on threads
//! of its own) and control steps, so that `cpu / wall` says how many cores were busy. The raw
//! MuJoCo costs of the same scene ([`raw_control_steps_per_sec`], [`raw_camera_pairs_per_sec`])
//! put the figures next to what the physics and the renderer alone can do on one thread.

use std::time::Instant;

use crate::render::{RenderError, RenderProfile, Renderer};
use crate::rollout::Label;
use crate::rollout::batch::{BatchJob, BatchPlan, run_batch};
use crate::rollout::cameras::{AGENTVIEW, EYE_IN_HAND};
use crate::scene::{AssetLibrary, Scene};

/// One measured batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalingRun {
    /// Worker threads.
    pub workers: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Episodes that ended `aborted`.
    pub aborted: usize,
    /// Control steps of all episodes (settle steps included).
    pub control_steps: usize,
    /// Policy inferences of all episodes (a camera pair is rendered for each one, when the
    /// policy looks).
    pub inferences: usize,
    /// Wall time of the batch, seconds.
    pub wall_secs: f64,
    /// User + system CPU time of the whole process during the batch.
    pub cpu_secs: f64,
    /// Busy CPU time of the whole machine during the batch (`/proc/stat`; 0 when unknown).
    pub machine_cpu_secs: f64,
}

impl ScalingRun {
    /// Episodes per wall-clock second.
    pub fn episodes_per_sec(&self) -> f64 {
        self.episodes as f64 / self.wall_secs
    }

    /// Control steps per wall-clock second.
    pub fn control_steps_per_sec(&self) -> f64 {
        self.control_steps as f64 / self.wall_secs
    }

    /// Average number of busy cores (CPU time over wall time).
    pub fn cores_busy(&self) -> f64 {
        self.cpu_secs / self.wall_secs
    }

    /// Average number of cores other processes kept busy meanwhile.
    pub fn other_cores_busy(&self) -> f64 {
        ((self.machine_cpu_secs - self.cpu_secs) / self.wall_secs).max(0.0)
    }

    /// What the raw MuJoCo work of the batch takes on one thread, over the batch's
    /// wall time × workers: 1.0 means every worker ran at the raw one-thread rate.
    /// `camera_pairs_per_sec`: `Some` when a camera pair was rendered per inference.
    pub fn raw_ratio(&self, raw_steps_per_sec: f64, camera_pairs_per_sec: Option<f64>) -> f64 {
        let raw_secs = self.control_steps as f64 / raw_steps_per_sec
            + camera_pairs_per_sec.map_or(0.0, |r| self.inferences as f64 / r);
        raw_secs / (self.wall_secs * self.workers as f64)
    }
}

/// User + system CPU seconds of this process so far (every thread).
pub fn process_cpu_secs() -> f64 {
    // SAFETY: `rusage` is plain old data, so all-zero is a valid value, and getrusage only
    // writes into the struct we pass.
    let usage = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        if libc::getrusage(libc::RUSAGE_SELF, &mut u) != 0 {
            return 0.0;
        }
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    secs(usage.ru_utime) + secs(usage.ru_stime)
}

/// Busy (non-idle, non-iowait) CPU seconds of the whole machine since boot, from the first
/// line of `/proc/stat`; `None` where there is none.
pub fn machine_cpu_secs() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let fields: Vec<f64> = text
        .lines()
        .next()?
        .split_whitespace()
        .skip(1)
        .filter_map(|w| w.parse().ok())
        .collect();
    // user nice system idle iowait irq softirq steal (guest time is inside user).
    let busy: f64 = fields
        .iter()
        .take(8)
        .enumerate()
        .filter(|(i, _)| *i != 3 && *i != 4)
        .map(|(_, v)| v)
        .sum();
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (ticks > 0).then(|| busy / ticks as f64)
}

/// Runs `jobs` on `workers` threads and times them.
pub fn measure(
    library: &AssetLibrary,
    jobs: &[BatchJob<'_>],
    plan: &BatchPlan,
    workers: usize,
) -> ScalingRun {
    let machine0 = machine_cpu_secs();
    let cpu0 = process_cpu_secs();
    let t0 = Instant::now();
    let results = run_batch(library, jobs, plan, workers, |_, _| {});
    let wall_secs = t0.elapsed().as_secs_f64();
    let cpu_secs = process_cpu_secs() - cpu0;
    let machine_cpu_secs = match (machine0, machine_cpu_secs()) {
        (Some(a), Some(b)) => b - a,
        _ => 0.0,
    };
    let settle = plan.episode.settle_steps;
    ScalingRun {
        workers,
        episodes: results.len(),
        aborted: results.iter().filter(|r| r.label == Label::Aborted).count(),
        control_steps: results.iter().map(|r| r.steps + settle).sum(),
        inferences: results.iter().map(|r| r.inferences).sum(),
        wall_secs,
        cpu_secs,
        machine_cpu_secs,
    }
}

/// Raw physics of `scene` on this thread: `mj_step` only, controls held, in control steps/s.
pub fn raw_control_steps_per_sec(scene: &mut Scene, control_steps: usize) -> f64 {
    let n = control_steps * crate::sim::SUBSTEPS;
    let t0 = Instant::now();
    scene.sim.raw_steps(n);
    control_steps as f64 / t0.elapsed().as_secs_f64()
}

/// Controlled stepping of `scene` on this thread, in control steps per second: the scripted
/// expert's episode (its DLS controller updating the arm's targets every substep, as in every
/// rollout), on fresh scenes from `build` until `control_steps` have run (building is not
/// timed). `None` when a scene has no expert.
pub fn expert_control_steps_per_sec(
    mut build: impl FnMut() -> Option<Scene>,
    control_steps: usize,
) -> Option<f64> {
    let mut done = 0usize;
    let mut secs = 0.0;
    while done < control_steps {
        let mut s = build()?;
        let mut actor = crate::rollout::expert::for_scene(&s)?;
        let t0 = Instant::now();
        let ep = crate::rollout::run_episode(
            &mut s,
            &mut actor,
            &crate::rollout::EpisodeConfig::default(),
        );
        secs += t0.elapsed().as_secs_f64();
        done += ep.trace.len().max(1);
    }
    Some(done as f64 / secs)
}

/// Raw rendering of `scene` on this thread: `mjr_render` + read-pixels of both cameras, in
/// camera pairs per second.
pub fn raw_camera_pairs_per_sec(
    scene: &mut Scene,
    size_px: u32,
    profile: RenderProfile,
    pairs: usize,
) -> Result<f64, RenderError> {
    let model = scene.sim.model_arc();
    let mut r = Renderer::new(&model, size_px, profile)?;
    let cams = [
        Renderer::camera_id(&model, AGENTVIEW)?,
        Renderer::camera_id(&model, EYE_IN_HAND)?,
    ];
    for &c in &cams {
        r.render_raw(scene.sim.data_mut(), c, false)?;
    }
    let t0 = Instant::now();
    for _ in 0..pairs {
        for &c in &cams {
            r.render_raw(scene.sim.data_mut(), c, false)?;
        }
    }
    Ok(pairs as f64 / t0.elapsed().as_secs_f64())
}

/// The GL device the renderer runs on (e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`).
pub fn render_device(scene: &Scene) -> Result<String, RenderError> {
    let model = scene.sim.model_arc();
    Ok(Renderer::new(&model, 16, RenderProfile::Fast)?
        .device()
        .to_string())
}

/// The 1-, 5- and 15-minute load averages (`/proc/loadavg`), to say how quiet the machine was.
pub fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|w| w.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// The simulated work of a finished campaign: episodes, control steps and policy inferences,
/// read back from its records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Workload {
    /// Planned rollouts read back.
    pub episodes: usize,
    /// Of them, episodes labelled `success`.
    pub successes: usize,
    /// Control steps, over all episodes.
    pub control_steps: usize,
    /// Policy inferences, over all episodes.
    pub inferences: usize,
}

/// Reads every planned rollout of a campaign in `out` back and totals its work (an inference
/// is counted by its recorded hidden state).
pub fn campaign_workload(
    jobs: &[crate::campaign::Job],
    out: &std::path::Path,
) -> Result<Workload, crate::record::RecordError> {
    let dir = crate::campaign::run::rollouts_dir(out);
    let mut w = Workload::default();
    for job in jobs {
        let rec = crate::record::read_rollout(&crate::campaign::run::record_path(&dir, job))?;
        w.episodes += 1;
        w.successes += usize::from(rec.meta.label == Label::Success);
        w.control_steps += rec.meta.steps as usize;
        w.inferences += rec.hidden.len();
    }
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_time_grows_with_work_and_rates_divide_by_wall_time() {
        let before = process_cpu_secs();
        let mut x = 0u64;
        let t0 = Instant::now();
        while t0.elapsed().as_millis() < 50 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        assert!(x != 1);
        assert!(process_cpu_secs() > before);
        let run = ScalingRun {
            workers: 2,
            episodes: 10,
            aborted: 0,
            control_steps: 1000,
            inferences: 200,
            wall_secs: 4.0,
            cpu_secs: 7.0,
            machine_cpu_secs: 7.4,
        };
        assert_eq!(run.episodes_per_sec(), 2.5);
        assert_eq!(run.control_steps_per_sec(), 250.0);
        assert_eq!(run.cores_busy(), 1.75);
        assert!((run.other_cores_busy() - 0.1).abs() < 1e-9);
        assert!(machine_cpu_secs().is_some_and(|s| s > 0.0));
        // 1000 steps at 500/s + 200 pairs at 100/s = 4 s of one thread's raw work, over 8.
        assert_eq!(run.raw_ratio(500.0, Some(100.0)), 0.5);
        assert_eq!(run.raw_ratio(500.0, None), 0.25);
        assert!(load_average().is_some());
    }
}
