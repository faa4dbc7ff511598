//! World benchmark: control steps/s of full episodes against the raw `mj_step` rate of the
//! same model, and camera rendering against the raw `mjr_render` + read-pixels rate.
//!
//! `cargo bench --bench world` prints the figures and their ratios.

use std::time::Instant;

use safecast::render::{Channels, RenderProfile, Renderer};
use safecast::rollout::{EpisodeConfig, expert, run_episode};
use safecast::scene::{AssetLibrary, Scene, SceneOptions, build};
use safecast::sim::{SETTLE_ACTION, SUBSTEPS};
use safecast::task::TaskRegistry;

fn scene(task: usize, init: usize) -> Scene {
    let reg = TaskRegistry::load_default().expect("tasks");
    let t = &reg.tasks[task];
    build(
        &AssetLibrary::bundled(),
        &t.name,
        &t.problem,
        init,
        &SceneOptions::default(),
    )
    .expect("scene")
}

fn main() {
    // Raw physics: the same compiled model, mj_step only, controls held.
    let mut raw = scene(0, 0);
    let n = 20_000;
    let t = Instant::now();
    raw.sim.raw_steps(n);
    let raw_steps_per_s = n as f64 / t.elapsed().as_secs_f64();
    let raw_control_per_s = raw_steps_per_s / SUBSTEPS as f64;

    // Full episodes: controller, expert and goal check every step.
    let (mut steps, mut secs, mut mj_secs) = (0usize, 0.0f64, 0.0f64);
    for init in 0..4 {
        let mut s = scene(0, init);
        let before = s.sim.mj_step_secs();
        let mut ex = expert::for_scene(&s).expect("expert");
        let t = Instant::now();
        let ep = run_episode(&mut s, &mut ex, &EpisodeConfig::default());
        secs += t.elapsed().as_secs_f64();
        mj_secs += s.sim.mj_step_secs() - before;
        steps += ep.steps + EpisodeConfig::default().settle_steps;
    }
    let episode_per_s = steps as f64 / secs;
    let in_episode_raw_per_s = steps as f64 / mj_secs;
    println!(
        "sim: raw mj_step            {raw_steps_per_s:>10.0} steps/s  (= {raw_control_per_s:.0} control steps/s at 25 substeps)"
    );
    println!(
        "sim: full episodes          {episode_per_s:>10.1} control steps/s  (controller + expert + goal check)"
    );
    println!(
        "sim: ratio to the idle raw rate {:>7.3}  (target >= 0.85)",
        episode_per_s / raw_control_per_s
    );
    println!(
        "sim: mj_step inside those episodes {in_episode_raw_per_s:.1} control steps/s; ratio {:.3} (harness share {:.3})",
        mj_secs / secs,
        1.0 - mj_secs / secs
    );

    // Rendering.
    let mut s = scene(0, 0);
    let model = s.sim.model_arc();
    let cams = [
        Renderer::camera_id(&model, "agentview").expect("agentview"),
        Renderer::camera_id(&model, "eye_in_hand").expect("eye_in_hand"),
    ];
    for profile in [RenderProfile::Fast, RenderProfile::Exact] {
        for size in [128u32, 256] {
            bench_cameras(&mut s, &cams, profile, size);
        }
    }
}

/// Median of `rounds` timings of `work`, in runs per second.
fn rate(rounds: usize, runs: usize, mut work: impl FnMut()) -> f64 {
    let mut rates: Vec<f64> = (0..rounds)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..runs {
                work();
            }
            runs as f64 / t.elapsed().as_secs_f64()
        })
        .collect();
    rates.sort_by(f64::total_cmp);
    rates[rates.len() / 2]
}

/// Both cameras at one size and profile: the harness against the raw MuJoCo cost, each the
/// median of interleaved rounds so that a noisy neighbour hits both alike.
fn bench_cameras(s: &mut Scene, cams: &[usize; 2], profile: RenderProfile, size: u32) {
    let model = s.sim.model_arc();
    let mut r = Renderer::new(&model, size, profile).expect("renderer");
    let name = format!("{size:>3}px {profile:?}").to_lowercase();
    let (rounds, frames, steps) = match profile {
        RenderProfile::Fast => (7, 40, 20),
        RenderProfile::Exact => (3, 10, 5),
    };
    for i in 0..10 {
        r.render_raw(s.sim.data_mut(), cams[i % 2], false)
            .expect("warm-up");
    }
    let (mut raw_fps, mut fps, mut raw_sps, mut sps) = (vec![], vec![], vec![], vec![]);
    for _ in 0..rounds {
        let mut i = 0;
        raw_fps.push(rate(1, frames, || {
            i += 1;
            r.render_raw(s.sim.data_mut(), cams[i % 2], false)
                .expect("raw");
        }));
        fps.push(rate(1, frames, || {
            i += 1;
            r.render(s.sim.data_mut(), cams[i % 2], Channels::default())
                .expect("render");
        }));
        // Raw cost of a control step with both cameras: SUBSTEPS mj_steps + two raw renders.
        raw_sps.push(rate(1, steps, || {
            s.sim.raw_steps(SUBSTEPS);
            for &c in cams {
                r.render_raw(s.sim.data_mut(), c, false).expect("raw");
            }
        }));
        sps.push(rate(1, steps, || {
            s.sim.step_action(&SETTLE_ACTION).expect("step");
            for &c in cams {
                r.render(s.sim.data_mut(), c, Channels::default())
                    .expect("render");
            }
        }));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (raw_fps, fps, raw_sps, sps) = (median(raw_fps), median(fps), median(raw_sps), median(sps));
    println!(
        "render {name}: {fps:>7.1} frames/s, raw mjr_render+readPixels {raw_fps:>7.1} frames/s, ratio {:.3} (target >= 0.85)",
        fps / raw_fps
    );
    let target = if profile == RenderProfile::Fast && size == 128 {
        ", target >= 15x"
    } else {
        ""
    };
    println!(
        "render {name}: {sps:>7.1} control steps/s with both cameras every step ({:.1}x robosuite's 6 steps/s{target}); raw mj_step+render {raw_sps:.1}/s, ratio {:.3}",
        sps / 6.0,
        sps / raw_sps
    );
}
