//! `safecast bench monitor`: the monitor proxy's latency over a direct connection to the same
//! upstream, and a load run of concurrent clients whose every reply is checked.
//!
//! Everything runs in this process: an upstream `scripted-noise` policy server, the monitor in
//! front of it, and the clients (`crate::monitor::bench`).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;

use crate::cli::Outcome;
use crate::dataset::synth::SynthSpec;
use crate::dataset::{Dataset, Split};
use crate::eval::experiment::ExperimentConfig;
use crate::monitor::Watch;
use crate::monitor::bench::{Traffic, latency, load, median, quantile};
use crate::monitor::proxy::{MonitorProxy, ProxyConfig};
use crate::policy::server::{PolicyFactory, PolicyServer, ServerConfig};
use crate::policy::{Policy, PolicyConfig};

/// Arguments of `safecast bench monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Width D of the upstream's hidden state (pi0's PaliGemma: 2,048; OpenVLA: 4,096).
    #[arg(long, default_value_t = 2048)]
    pub hidden_dim: usize,
    /// Side of both camera images sent (openpi's LIBERO client: 224).
    #[arg(long, default_value_t = 224)]
    pub image_size: u32,
    /// Measured inferences per connection in the latency run.
    #[arg(long, default_value_t = 2000)]
    pub inferences: usize,
    /// Concurrent clients in the load run (0 skips it).
    #[arg(long, default_value_t = 8)]
    pub clients: usize,
    /// Inferences per client in the load run.
    #[arg(long, default_value_t = 1000)]
    pub load_inferences: usize,
    /// A saved detector to use (its D sets the hidden width); default: one fitted here on
    /// synthetic data of width `--hidden-dim` (its weights do not change the timing).
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Probe of the detector fitted here (H = 256 either way).
    #[arg(long, value_enum, default_value_t = super::trainer::Kind::Mlp)]
    pub probe: super::trainer::Kind,
}

/// A SAFE-MLP or SAFE-LSTM detector (H = 256) fitted in a few epochs on synthetic `dim`-wide
/// rollouts.
fn synthetic_watch(dim: usize, kind: crate::probe::ProbeKind) -> anyhow::Result<Watch> {
    let mut spec = SynthSpec::demo(0);
    spec.dim = dim;
    spec.steps = 44;
    spec.min_steps = 40;
    spec.groups
        .retain(|g| matches!(g.split, Split::SrcTrain | Split::SrcCal));
    let ds: Dataset = spec.generate()?;
    let mut cfg = ExperimentConfig {
        seeds: 1,
        ..ExperimentConfig::default()
    };
    cfg.probe.max_epochs = 3;
    cfg.probe.kind = kind;
    cfg.probe.min_epochs = 1;
    let plan = cfg.plan(None)?;
    let det = crate::detector::fit(&ds, &plan, "C1", 0, 0.2, |_| {})?;
    Ok(Watch::new(det, format!("synthetic (D = {dim})"))?)
}

/// Median µs of one [`crate::monitor::EpisodeWatch::observe`] on this traffic's hidden states.
fn scoring_cost_us(watch: &Watch, t: &Traffic) -> f64 {
    let policy = t.policy();
    let hidden: Vec<_> = (0..44)
        .map(|i| policy.hidden(&crate::monitor::bench::observation(t, 0, i)))
        .collect();
    let mut times = Vec::with_capacity(440);
    for _ in 0..10 {
        let mut ep = watch.episode();
        for h in &hidden {
            let t0 = Instant::now();
            let _ = ep.observe(watch, h);
            times.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    median(&times)
}

/// Runs `safecast bench monitor`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    anyhow::ensure!(args.inferences >= 10, "--inferences must be at least 10");
    let t0 = Instant::now();
    let watch = Arc::new(match &args.detector {
        Some(d) => Watch::load(d)?,
        None => {
            let kind = match args.probe {
                super::trainer::Kind::Mlp => crate::probe::ProbeKind::Mlp,
                super::trainer::Kind::Lstm => crate::probe::ProbeKind::Lstm,
            };
            synthetic_watch(args.hidden_dim, kind).context("fitting the bench detector")?
        }
    });
    let traffic = Traffic {
        image_px: args.image_size,
        seed: 0,
        hidden_dim: watch.info().hidden_dim,
        horizon: 10,
    };
    println!(
        "detector: {} ({:?}, D = {}), ready in {:.1} s; images 2 × {}², {} threads on {} cores",
        watch.source(),
        watch.info().kind,
        traffic.hidden_dim,
        t0.elapsed().as_secs_f64(),
        traffic.image_px,
        1 + args.clients,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
    let scoring_us = scoring_cost_us(&watch, &traffic);
    println!(
        "scoring alone (pool + probe step + band, one hidden state): {scoring_us:.1} µs median"
    );
    let t = traffic;
    let factory: PolicyFactory = Arc::new(move || Ok(Box::new(t.policy()) as Box<dyn Policy>));
    let upstream = PolicyServer::bind("127.0.0.1:0", factory, ServerConfig::default())?.spawn()?;
    let policy = PolicyConfig::default();
    let proxy_cfg = ProxyConfig {
        upstream: upstream.url(),
        policy: policy.clone(),
        strip_hidden: false,
        max_connections: 64,
    };
    let monitor =
        MonitorProxy::bind("127.0.0.1:0", Arc::clone(&watch), proxy_cfg, None)?.spawn()?;

    let lat = latency(
        &upstream.url(),
        &monitor.url(),
        &policy,
        &traffic,
        args.inferences,
        50,
    )?;
    let (d, m) = (median(&lat.direct_ms), median(&lat.monitored_ms));
    let paired: Vec<f64> = lat
        .monitored_ms
        .iter()
        .zip(&lat.direct_ms)
        .map(|(m, d)| m - d)
        .collect();
    let up = median(&lat.upstream_infer_ms);
    println!(
        "latency over {} paired inferences: direct median {d:.3} ms (p90 {:.3}), through the \
         monitor {m:.3} ms (p90 {:.3})",
        args.inferences,
        quantile(&lat.direct_ms, 0.9),
        quantile(&lat.monitored_ms, 0.9)
    );
    println!(
        "monitor overhead: {:.3} ms median of medians, {:.3} ms median of paired differences \
         (target <= 1 ms); upstream's own inference {up:.3} ms median: overhead / upstream \
         inference = {:.2}",
        m - d,
        median(&paired),
        (m - d) / up
    );
    if args.clients > 0 {
        let t1 = Instant::now();
        let reports = load(
            &monitor.url(),
            &policy,
            &watch,
            &traffic,
            args.clients,
            args.load_inferences,
        );
        let secs = t1.elapsed().as_secs_f64();
        let mut all = Vec::new();
        let (mut replies, mut bad, mut alarms) = (0, 0, 0);
        for r in reports {
            let r = r?;
            replies += r.replies;
            bad += r.mismatches;
            alarms += r.alarms;
            if let Some(p) = r.problems.first() {
                tracing::warn!("client {}: {p}", r.client);
            }
            all.extend(r.latencies_ms);
        }
        println!(
            "load: {} clients × {} inferences: {replies} replies in {secs:.2} s ({:.0}/s), \
             {bad} wrong or crossed, {alarms} episodes alarmed; latency median {:.3} ms, p99 {:.3} ms",
            args.clients,
            args.load_inferences,
            replies as f64 / secs,
            median(&all),
            quantile(&all, 0.99)
        );
        anyhow::ensure!(
            bad == 0 && replies == args.clients * args.load_inferences,
            "the load run saw {bad} wrong replies"
        );
    }
    monitor.stop();
    upstream.stop();
    Ok(Outcome::Ok)
}
