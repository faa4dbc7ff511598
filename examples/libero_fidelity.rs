//! Fidelity and speed of the render profiles on LIBERO's world, against the real LIBERO's
//! frames.
//!
//! For each peer state (`libero_spatial_<task>_<init>.state.json` in the peer directory), it
//! renders `agentview` and `robot0_eye_in_hand` at each size in each profile, compares with
//! the peer's PNG (`libero_spatial_<task>_<init>_<agentview|eye_in_hand>_<size>.png`, turned
//! by 180° as openpi's client sends them) and prints PSNR, SSIM and the render time per
//! frame. Then it runs control steps with both cameras rendered every step and prints the
//! steps per second of each profile.
//!
//! ```text
//! cargo run --release --example libero_fidelity -- [--peer /work/peer/out] [--save DIR]
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use safecast::render::fidelity::{mirror_columns, psnr, ssim};
use safecast::render::simplify::Lightening;
use safecast::render::{Channels, RenderProfile, Renderer};
use safecast::scene::libero::{LiberoRoot, LiberoTask, StateFile};
use safecast::sim::SETTLE_ACTION;

#[derive(Parser, Debug)]
struct Args {
    /// The peer's output directory.
    #[arg(long, default_value = "/work/peer/out")]
    peer: PathBuf,
    /// Peer states as `task_init`.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0_0,0_10,3_0,3_10,7_0,7_10"
    )]
    states: Vec<String>,
    /// Frame sizes, pixels.
    #[arg(long, value_delimiter = ',', default_value = "128,256")]
    sizes: Vec<u32>,
    /// Profiles.
    #[arg(long, value_delimiter = ',', default_value = "exact,fast")]
    profiles: Vec<RenderProfile>,
    /// Timed renders per frame (after one warm-up render).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Control steps of the speed run (0: skip it).
    #[arg(long, default_value_t = 40)]
    steps: usize,
    /// Where to write our frames (turned as the peer's), if anywhere.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Override the fast profile's kept fraction of faces.
    #[arg(long)]
    keep_fraction: Option<f32>,
    /// Override the fast profile's largest simplification error (fraction of mesh extent).
    #[arg(long)]
    max_error: Option<f32>,
    /// Override the fast profile's face floor of a simplified mesh.
    #[arg(long)]
    floor_faces: Option<usize>,
    /// Override the fast profile's smallest mesh simplified, in faces.
    #[arg(long)]
    min_faces: Option<usize>,
    /// Override the fast profile's supersampling grid side.
    #[arg(long)]
    supersample: Option<u32>,
    /// Override whether the fast profile keeps reflections.
    #[arg(long)]
    reflection: Option<bool>,
    /// Override the fast profile's texels per frame pixel (0: textures as they are).
    #[arg(long)]
    texels_per_px: Option<usize>,
}

impl Args {
    fn lightening(&self) -> Lightening {
        let mut l = Lightening::default();
        let b = &mut l.budget;
        b.keep_fraction = self.keep_fraction.unwrap_or(b.keep_fraction);
        b.max_error = self.max_error.unwrap_or(b.max_error);
        b.floor_faces = self.floor_faces.unwrap_or(b.floor_faces);
        b.min_faces = self.min_faces.unwrap_or(b.min_faces);
        l.supersample = self.supersample.unwrap_or(l.supersample);
        l.reflection = self.reflection.unwrap_or(l.reflection);
        l.texels_per_px = self.texels_per_px.unwrap_or(l.texels_per_px);
        l
    }
}

const CAMERAS: [(&str, &str); 2] = [
    ("agentview", "agentview"),
    ("robot0_eye_in_hand", "eye_in_hand"),
];

struct Row {
    state: String,
    profile: RenderProfile,
    size: u32,
    camera: &'static str,
    psnr: f64,
    ssim: f64,
    ms: f64,
    /// CPU ms per frame, all threads.
    cpu_ms: f64,
    /// CPU ms per frame, the rendering thread alone.
    main_ms: f64,
}

/// CPU seconds of this process (all threads) and of the calling thread.
fn cpu_s() -> (f64, f64) {
    let read = |clock| {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec for the call.
        unsafe { libc::clock_gettime(clock, &mut ts) };
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    };
    (
        read(libc::CLOCK_PROCESS_CPUTIME_ID),
        read(libc::CLOCK_THREAD_CPUTIME_ID),
    )
}

fn peer_frame(path: &Path) -> Result<image::RgbImage> {
    Ok(image::open(path)
        .with_context(|| format!("reading {}", path.display()))?
        .to_rgb8())
}

fn main() -> Result<()> {
    let args = Args::parse();
    let lightening = args.lightening();
    eprintln!("{lightening:?}");
    let lib = LiberoRoot::locate()?;
    let mut tasks: BTreeMap<usize, LiberoTask> = BTreeMap::new();
    let mut rows = Vec::new();
    for state in &args.states {
        let (task, _init) = state
            .split_once('_')
            .with_context(|| format!("state `{state}` is not task_init"))?;
        let task: usize = task.parse()?;
        if let std::collections::btree_map::Entry::Vacant(e) = tasks.entry(task) {
            e.insert(LiberoTask::load(&lib, "libero_spatial", task)?);
        }
        let t = &tasks[&task];
        let path = args.peer.join(format!("libero_spatial_{state}.state.json"));
        let file = StateFile::read(&path)?;
        let mut sim = t.sim_at_state(&file, &path)?;
        let model = sim.model_arc();
        for &profile in &args.profiles {
            for &size in &args.sizes {
                let built = Instant::now();
                let mut r = Renderer::with_lightening(&model, size, profile, &lightening)?;
                r.set_geom_group(0, false);
                let build_ms = built.elapsed().as_secs_f64() * 1e3;
                eprintln!(
                    "{state} {profile:?} {size}: renderer built in {build_ms:.0} ms, {:?}",
                    r.lightening()
                );
                for (cam_name, short) in CAMERAS {
                    let cam = Renderer::camera_id(&model, cam_name)?;
                    let frame = r.render(sim.data_mut(), cam, Channels::default())?;
                    let t0 = Instant::now();
                    let c0 = cpu_s();
                    for _ in 0..args.reps {
                        r.render(sim.data_mut(), cam, Channels::default())?;
                    }
                    let c1 = cpu_s();
                    let per = 1e3 / args.reps.max(1) as f64;
                    let ms = t0.elapsed().as_secs_f64() * per;
                    let (cpu_ms, main_ms) = ((c1.0 - c0.0) * per, (c1.1 - c0.1) * per);
                    // robosuite's frame is MuJoCo's bottom-up buffer and the peer turned it by
                    // 180°: our upright frame mirrored left to right.
                    let ours = mirror_columns(&frame.rgb, size as usize);
                    let peer = peer_frame(
                        &args
                            .peer
                            .join(format!("libero_spatial_{state}_{short}_{size}.png")),
                    )?;
                    let (w, h) = (size as usize, size as usize);
                    let p = psnr(&ours, peer.as_raw(), w, h)?;
                    let s = ssim(&ours, peer.as_raw(), w, h)?;
                    if let Some(dir) = &args.save {
                        std::fs::create_dir_all(dir)?;
                        let name = format!("{state}_{short}_{size}_{profile:?}.png").to_lowercase();
                        image::RgbImage::from_raw(size, size, ours)
                            .context("frame size")?
                            .save(dir.join(name))?;
                    }
                    rows.push(Row {
                        state: state.clone(),
                        profile,
                        size,
                        camera: short,
                        psnr: p,
                        ssim: s,
                        ms,
                        cpu_ms,
                        main_ms,
                    });
                }
            }
        }
    }
    print_rows(&rows);
    print_summary(&rows);
    if args.steps > 0 {
        if let Some(state) = args.states.first() {
            let task: usize = state.split('_').next().unwrap_or("0").parse()?;
            let path = args.peer.join(format!("libero_spatial_{state}.state.json"));
            let file = StateFile::read(&path)?;
            let mut sim = tasks[&task].sim_at_state(&file, &path)?;
            let t0 = Instant::now();
            for _ in 0..args.steps {
                sim.step_action(&SETTLE_ACTION)?;
            }
            let s = t0.elapsed().as_secs_f64();
            println!(
                "control steps/s, physics alone, state {state}: {:.1} ({:.2} ms/step)",
                args.steps as f64 / s,
                s * 1e3 / args.steps as f64
            );
        }
        if let Some(state) = args.states.first() {
            let task: usize = state.split('_').next().unwrap_or("0").parse()?;
            let path = args.peer.join(format!("libero_spatial_{state}.state.json"));
            let file = StateFile::read(&path)?;
            for &profile in &args.profiles {
                let mut sim = tasks[&task].sim_at_state(&file, &path)?;
                let rate = steps_per_second(&mut sim, profile, &lightening, args.steps)?;
                println!(
                    "control steps/s, both cameras at 128 px, {profile:?}, state {state}: {:.1} \
                     ({:.1} ms/step; CPU {:.1} ms/step, {:.1} of it on the stepping thread)",
                    rate.0, rate.1, rate.2, rate.3
                );
            }
        }
    }
    Ok(())
}

/// Steps with both cameras rendered every step: (steps/s, ms/step, CPU ms/step of all
/// threads, CPU ms/step of this thread).
fn steps_per_second(
    sim: &mut safecast::sim::Sim,
    profile: RenderProfile,
    lightening: &Lightening,
    steps: usize,
) -> Result<(f64, f64, f64, f64)> {
    let model = sim.model_arc();
    let mut r = Renderer::with_lightening(&model, 128, profile, lightening)?;
    r.set_geom_group(0, false);
    let cams: Vec<usize> = CAMERAS
        .iter()
        .map(|(c, _)| Renderer::camera_id(&model, c))
        .collect::<Result<_, _>>()?;
    for &c in &cams {
        r.render(sim.data_mut(), c, Channels::default())?;
    }
    let t0 = Instant::now();
    let c0 = cpu_s();
    for _ in 0..steps {
        sim.step_action(&SETTLE_ACTION)?;
        for &c in &cams {
            r.render(sim.data_mut(), c, Channels::default())?;
        }
    }
    let c1 = cpu_s();
    let s = t0.elapsed().as_secs_f64();
    Ok((
        steps as f64 / s,
        s * 1e3 / steps as f64,
        (c1.0 - c0.0) * 1e3 / steps as f64,
        (c1.1 - c0.1) * 1e3 / steps as f64,
    ))
}

fn print_rows(rows: &[Row]) {
    println!(
        "| state | profile | size | camera | PSNR dB | SSIM | ms/frame | CPU ms | main-thread ms |\n\
         |---|---|---|---|---|---|---|---|---|"
    );
    for r in rows {
        println!(
            "| {} | {:?} | {} | {} | {:.2} | {:.4} | {:.1} | {:.1} | {:.1} |",
            r.state, r.profile, r.size, r.camera, r.psnr, r.ssim, r.ms, r.cpu_ms, r.main_ms
        );
    }
}

fn print_summary(rows: &[Row]) {
    let mut keys: Vec<(String, u32, &str)> = rows
        .iter()
        .map(|r| (format!("{:?}", r.profile), r.size, r.camera))
        .collect();
    keys.sort();
    keys.dedup();
    println!(
        "\n| profile | size | camera | PSNR min / mean | SSIM min / mean | ms/frame | CPU ms | main-thread ms |\n\
         |---|---|---|---|---|---|---|---|"
    );
    for (p, size, cam) in keys {
        let sel: Vec<&Row> = rows
            .iter()
            .filter(|r| format!("{:?}", r.profile) == p && r.size == size && r.camera == cam)
            .collect();
        let n = sel.len() as f64;
        let min = |f: fn(&Row) -> f64| sel.iter().map(|r| f(r)).fold(f64::INFINITY, f64::min);
        let mean = |f: fn(&Row) -> f64| sel.iter().map(|r| f(r)).sum::<f64>() / n;
        println!(
            "| {p} | {size} | {cam} | {:.2} / {:.2} | {:.4} / {:.4} | {:.1} | {:.1} | {:.1} |",
            min(|r| r.psnr),
            mean(|r| r.psnr),
            min(|r| r.ssim),
            mean(|r| r.ssim),
            mean(|r| r.ms),
            mean(|r| r.cpu_ms),
            mean(|r| r.main_ms)
        );
    }
}
