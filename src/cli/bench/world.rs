//! `safecast bench world --world libero`: control steps/s of LIBERO's world with no camera
//! and with both cameras at 128 px in each profile, beside the raw `mj_step` (+ render) rate
//! of the same model and, with `--peer`, robosuite-LIBERO timed in the same run. Logic:
//! `crate::scene::libero::speed`.

use std::path::PathBuf;

use anyhow::Context;

use crate::cli::Outcome;
use crate::render::RenderProfile;
use crate::scene::libero::{self, speed};

/// Arguments of `safecast bench world`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The world (only `libero` here; `cargo bench --bench world` covers the own world).
    #[arg(long, value_enum, default_value_t = crate::scene::WorldKind::Libero)]
    pub world: crate::scene::WorldKind,
    /// Task index of libero_spatial.
    #[arg(long, default_value_t = 0)]
    pub task: usize,
    /// Control steps timed per configuration.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Camera side, pixels.
    #[arg(long, default_value_t = 128)]
    pub size: u32,
    /// Profiles to time with cameras.
    #[arg(long, value_enum, value_delimiter = ',', default_values_t = [RenderProfile::Exact, RenderProfile::Fast])]
    pub profile: Vec<RenderProfile>,
    /// Also time robosuite-LIBERO (target/libero-venv) on the same task.
    #[arg(long)]
    pub peer: bool,
}

/// Runs `safecast bench world`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    anyhow::ensure!(
        args.world == crate::scene::WorldKind::Libero,
        "bench world times the LIBERO world; the own world's figures come from `cargo bench --bench world`"
    );
    let lib = libero::LiberoRoot::locate()?;
    let (_, sim) = libero::start(&lib, "libero_spatial", args.task, 0, None, 7)?;
    let n = args.steps.max(1);
    let raw = speed::raw_control_steps_per_sec(&sim, n * 4);
    let ours = speed::control_steps_per_sec(&sim, n, None)?;
    println!(
        "libero_spatial task {} (LIBERO world), {} control steps of 25 substeps each",
        args.task, n
    );
    println!("{:<44} {:>10} {:>8}", "configuration", "steps/s", "of raw");
    println!(
        "{:<44} {:>10.1} {:>8}",
        "raw mj_step, no camera", raw, "1.00"
    );
    println!(
        "{:<44} {:>10.1} {:>8.2}",
        "safecast (OSC_POSE), no camera",
        ours,
        ours / raw
    );
    let mut rows = Vec::new();
    for &profile in &args.profile {
        let raw_cam = speed::raw_with_cameras_per_sec(&sim, (n / 4).max(5), args.size, profile)?;
        let cam = speed::control_steps_per_sec(&sim, (n / 4).max(5), Some((args.size, profile)))?;
        let p = profile_name(profile);
        println!(
            "{:<44} {:>10.1} {:>8}",
            format!("raw mj_step + render, 2 cameras {} px, {p}", args.size),
            raw_cam,
            "1.00"
        );
        println!(
            "{:<44} {:>10.1} {:>8.2}",
            format!("safecast, 2 cameras {} px, {p}", args.size),
            cam,
            cam / raw_cam
        );
        rows.push((p, cam));
    }
    if args.peer {
        let (none, cams) = peer_rates(args.task, n, args.size)?;
        println!("{:<44} {:>10.1}", "robosuite-LIBERO, no camera", none);
        println!(
            "{:<44} {:>10.1}",
            format!("robosuite-LIBERO, 2 cameras {} px", args.size),
            cams
        );
        println!("ratios to robosuite-LIBERO: no camera {:.1}x", ours / none);
        for (p, cam) in rows {
            println!("  2 cameras, {p}: {:.1}x", cam / cams);
        }
    }
    Ok(Outcome::Ok)
}

fn profile_name(p: RenderProfile) -> &'static str {
    match p {
        RenderProfile::Exact => "exact",
        RenderProfile::Fast => "fast",
    }
}

/// robosuite-LIBERO's control steps/s without and with both cameras.
fn peer_rates(task: usize, steps: usize, size: u32) -> anyhow::Result<(f64, f64)> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let py = root.join("target/libero-venv/bin/python");
    anyhow::ensure!(py.exists(), "{} is missing; run .ci/setup", py.display());
    let out = std::process::Command::new(&py)
        .arg(root.join("benches/libero_peer.py"))
        .args([task.to_string(), steps.to_string(), size.to_string()])
        .env("MUJOCO_GL", "egl")
        .output()
        .context("running benches/libero_peer.py")?;
    anyhow::ensure!(
        out.status.success(),
        "benches/libero_peer.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or_default();
    let v: serde_json::Value =
        serde_json::from_str(last).with_context(|| format!("peer output `{last}`"))?;
    Ok((
        v["no_camera"].as_f64().unwrap_or(f64::NAN),
        v["cameras"].as_f64().unwrap_or(f64::NAN),
    ))
}
