//! `safecast monitor --detector DIR --upstream ws://HOST:PORT [--port P] [--log alarms.jsonl]`:
//! an openpi websocket proxy that scores the live policy's hidden states (`docs/monitor.md`).

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;

use crate::cli::Outcome;
use crate::monitor::Watch;
use crate::monitor::alarm_log::AlarmLog;
use crate::monitor::proxy::{MonitorProxy, ProxyConfig};
use crate::policy::{PolicyAddress, PolicyConfig};

/// Arguments of `safecast monitor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Saved detector (`safecast detector fit --out DIR`, or a campaign's `detector/`).
    #[arg(long)]
    pub detector: PathBuf,
    /// Policy server: `ws://HOST:PORT[/path]` or `wss://…`.
    #[arg(long)]
    pub upstream: String,
    /// Port to listen on; 0 picks a free one (the address is printed on stdout).
    #[arg(long, default_value_t = 8001)]
    pub port: u16,
    /// Interface to bind.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Append one JSON line per alarm to this file.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Drop the hidden state from replies before they reach the client.
    #[arg(long)]
    pub strip_hidden: bool,
    /// The `--policy-config` file: upstream settings: timeouts, API key, `tls_ca_file`, `max_frame_bytes`, `hidden_key`.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// Reply key of the hidden state (overrides the config).
    #[arg(long)]
    pub hidden_key: Option<String>,
    /// Seconds the upstream may take per inference before the client gets an error
    /// (overrides the config's `read_timeout_secs`).
    #[arg(long, value_parser = super::value::secs)]
    pub timeout_secs: Option<f64>,
    /// Client connections served at once, unfinished handshakes included; when all are taken
    /// the oldest unfinished handshake gives way, and with none left new ones get HTTP 503.
    #[arg(long, default_value_t = crate::policy::server::admission::DEFAULT_MAX_CONNECTIONS, value_parser = super::value::connections)]
    pub max_connections: usize,
}

/// Runs `safecast monitor`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    // A client waits on each connection: two quick attempts, not five.
    let mut policy = args.policy_config.load_or(PolicyConfig {
        connect_attempts: 2,
        ..PolicyConfig::default()
    })?;
    if let Some(k) = args.hidden_key {
        anyhow::ensure!(!k.is_empty(), "--hidden-key must not be empty");
        policy.hidden_key = k;
    }
    if let Some(t) = args.timeout_secs {
        policy.read_timeout_secs = t;
    }
    anyhow::ensure!(
        matches!(
            PolicyAddress::parse(&args.upstream)?,
            PolicyAddress::WebSocket { .. }
        ),
        "--upstream must be a ws:// or wss:// address, not {}",
        args.upstream
    );
    let watch = Arc::new(Watch::load(&args.detector)?);
    let log = args
        .log
        .as_deref()
        .map(AlarmLog::open)
        .transpose()
        .context("--log")?;
    let bind = format!("{}:{}", args.host, args.port);
    let cfg = ProxyConfig {
        upstream: args.upstream.clone(),
        policy,
        strip_hidden: args.strip_hidden,
        max_connections: args.max_connections,
    };
    let proxy = MonitorProxy::bind(&bind, Arc::clone(&watch), cfg, log)
        .with_context(|| format!("cannot bind {bind}"))?;
    let addr = proxy.local_addr()?;
    let i = watch.info();
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "monitoring on ws://{addr} -> upstream {} with detector {} ({}, α = {}, seed {}); GET /healthz for liveness",
        args.upstream,
        watch.source(),
        i.config,
        i.alpha,
        i.seed
    )?;
    out.flush()?;
    drop(out);
    proxy.serve();
    Ok(Outcome::Ok)
}
