//! `safecast bench trainer`: C1–C4 × seeds × the α grid on paper-sized synthetic data
//! (≈1,000 training and calibration rollouts and 2,400 evaluation rollouts of 44 × 1,024-d).
//! Prints wall time, peak memory, time per epoch and training GFLOP/s next to candle's matmul peak.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use candle_core::{Device, Tensor};

use crate::cli::Outcome;
use crate::dataset::synth::SynthSpec;
use crate::eval::experiment::{ExperimentConfig, run as run_experiment};
use crate::probe::ProbeKind;

/// Arguments of `safecast bench trainer`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seeds.
    #[arg(long, default_value_t = 30)]
    pub seeds: usize,
    /// Probe architecture.
    #[arg(long, value_enum, default_value_t = Kind::Mlp)]
    pub kind: Kind,
    /// Report directory (default: a fresh directory under the system temp dir).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Factor on the SPEC §5 training and calibration counts (679 rollouts); 1.5 gives about 1,000.
    #[arg(long, default_value_t = 1.5)]
    pub train_scale: f64,
    /// Data seed.
    #[arg(long, default_value_t = 0)]
    pub data_seed: u64,
}

/// Which probe to time.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Kind {
    /// SAFE-MLP.
    Mlp,
    /// SAFE-LSTM.
    Lstm,
}

/// GFLOP/s of candle's f32 CPU matmul for [m, k]·[k, n] (`transposed`: the left operand is a
/// transposed [k, m] view, as in the weight gradient).
fn matmul_gflops(m: usize, k: usize, n: usize, transposed: bool) -> anyhow::Result<f64> {
    let dev = Device::Cpu;
    let a = if transposed {
        Tensor::ones((k, m), candle_core::DType::F32, &dev)?.t()?
    } else {
        Tensor::ones((m, k), candle_core::DType::F32, &dev)?
    };
    let b = (Tensor::ones((k, n), candle_core::DType::F32, &dev)? * 0.5)?;
    let _ = a.matmul(&b)?;
    let t0 = Instant::now();
    let mut iters = 0u32;
    while t0.elapsed().as_secs_f64() < 1.5 {
        let _ = a.matmul(&b)?;
        iters += 1;
    }
    Ok(2.0 * (m * k * n) as f64 * iters as f64 / t0.elapsed().as_secs_f64() / 1e9)
}

/// Peak resident set size (VmHWM) in MiB, from /proc.
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Runs `safecast bench trainer`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let t_all = Instant::now();
    let threads = candle_core::utils::get_num_threads();
    let mut cfg = ExperimentConfig {
        seeds: args.seeds,
        ..ExperimentConfig::default()
    };
    cfg.probe.kind = match args.kind {
        Kind::Mlp => ProbeKind::Mlp,
        Kind::Lstm => ProbeKind::Lstm,
    };
    let plan = cfg.plan(None)?;
    let rows = cfg.probe.batch_rollouts * 44;
    let h = cfg.probe.hidden_units;
    let peaks = [
        ("X·W1 (fwd)", matmul_gflops(rows, 1024, h, false)?),
        ("Xᵀ·dZ (grad)", matmul_gflops(1024, rows, h, true)?),
        ("1024³", matmul_gflops(1024, 1024, 1024, false)?),
    ];
    let peak = peaks.iter().map(|p| p.1).fold(0.0, f64::max);

    let t_gen = Instant::now();
    let ds = SynthSpec::paper(args.data_seed)
        .scale_train_cal(args.train_scale)
        .generate()?;
    let gen_secs = t_gen.elapsed().as_secs_f64();

    let t_run = Instant::now();
    let res = run_experiment(&ds, &plan, super::super::experiment::progress_bar())?;
    let run_secs = t_run.elapsed().as_secs_f64();
    let out = args.out.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("safecast-bench-trainer-{}", std::process::id()))
    });
    let t_rep = Instant::now();
    crate::report::write_report(&res, &out, false)
        .with_context(|| format!("writing {}", out.display()))?;
    let report_secs = t_rep.elapsed().as_secs_f64();

    let tm = res.timings;
    let epochs: usize = res.probes.iter().map(|p| p.report.epochs).sum();
    let step_secs: f64 = res.probes.iter().map(|p| p.report.step_secs).sum();
    let step_flops: f64 = res.probes.iter().map(|p| p.report.step_flops).sum();
    let gflops = step_flops / step_secs.max(1e-12) / 1e9;
    let non_train = tm.setup_secs + tm.score_secs + tm.fcp_eval_secs + report_secs;
    let pipeline = tm.train_secs + non_train;
    let c = |name: &str| -> f64 {
        let v: Vec<f64> = res
            .summaries
            .iter()
            .filter(|s| s.config == name)
            .map(|s| s.full_auc)
            .collect();
        crate::eval::stats::mean(&v)
    };
    println!(
        "safecast bench trainer ({:?}, {} seeds, {} configs, {} α, {threads} threads)",
        args.kind,
        args.seeds,
        res.configs.len(),
        res.alphas.len()
    );
    println!(
        "data: {} rollouts ({} eval), generated in {gen_secs:.1} s",
        ds.len(),
        res.eval_rollouts
    );
    for (name, g) in peaks {
        println!("matmul peak {name:<14} {g:8.1} GFLOP/s");
    }
    println!("probes trained            {:>8}", res.probes.len());
    println!(
        "epochs (total / per probe) {epochs:>7} / {:.1}",
        epochs as f64 / res.probes.len().max(1) as f64
    );
    println!(
        "time per epoch            {:8.3} s (steps only {:.3} s)",
        tm.train_secs / epochs.max(1) as f64,
        step_secs / epochs.max(1) as f64
    );
    println!(
        "training GFLOP/s          {gflops:8.1}  = {:.0}% of peak {peak:.1}",
        100.0 * gflops / peak.max(1e-12)
    );
    println!("train                     {:8.1} s", tm.train_secs);
    println!("setup (padding)           {:8.1} s", tm.setup_secs);
    println!("scoring                   {:8.1} s", tm.score_secs);
    println!("FCP + metrics             {:8.1} s", tm.fcp_eval_secs);
    println!("report                    {report_secs:8.1} s");
    println!(
        "non-training share        {:8.1} %",
        100.0 * non_train / pipeline.max(1e-12)
    );
    println!(
        "experiment wall time      {run_secs:8.1} s (whole command {:.1} s)",
        t_all.elapsed().as_secs_f64()
    );
    match peak_rss_mib() {
        Some(m) => println!("peak memory (VmHWM)       {m:8.0} MiB"),
        None => println!("peak memory               unavailable"),
    }
    println!(
        "mean full-curve ROC-AUC   C1 {:.3}  C2 {:.3}  C3 {:.3}  C4 {:.3}",
        c("C1"),
        c("C2"),
        c("C3"),
        c("C4")
    );
    println!("report in {}", out.display());
    Ok(Outcome::Ok)
}
