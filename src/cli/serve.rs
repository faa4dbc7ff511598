//! `safecast serve --policy NAME [--port P] [--host H]`: serves an in-process policy over the
//! openpi websocket protocol (for tests and for trying the pipeline without a GPU).

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;

use crate::cli::Outcome;
use crate::policy::server::{PolicyFactory, PolicyServer, ServerConfig};
use crate::policy::{self, PolicyAddress};

/// Arguments of `safecast serve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The in-process policy to serve: `learned` (the shipped weights), `learned:DIR` or
    /// `scripted-noise` (the default).
    #[command(flatten)]
    pub policy: super::flags::PolicyAddr,
    /// Port; 0 picks a free one (the address is printed on stdout).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Interface to bind.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// The `--policy-config` file; its seed, hidden_dim, horizon and hidden_key are used.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// The former name of `--policy-config`.
    #[arg(long, hide = true, conflicts_with = "policy_config")]
    pub config: Option<PathBuf>,
    /// Seed of the in-process policy (overrides the config file).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Reply key of the hidden state (overrides the config file).
    #[arg(long)]
    pub hidden_key: Option<String>,
    /// Connections served at once, unfinished handshakes included; when all are taken the
    /// oldest unfinished handshake gives way, and with none left new ones get HTTP 503.
    #[arg(long, default_value_t = crate::policy::server::admission::DEFAULT_MAX_CONNECTIONS, value_parser = super::value::connections)]
    pub max_connections: usize,
}

/// Runs `safecast serve`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let mut cfg = super::flags::PolicyConfigArg {
        policy_config: args
            .policy_config
            .policy_config
            .clone()
            .or(args.config.clone()),
    }
    .load()?;
    let policy = args.policy.or("scripted-noise");
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(k) = args.hidden_key {
        cfg.hidden_key = k;
    }
    let name = match PolicyAddress::parse(&policy)? {
        PolicyAddress::InProcess { name } => name,
        _ => anyhow::bail!("`safecast serve` serves in-process policies only, not {policy}"),
    };
    // Fail early on an unknown name.
    policy::connect(&name, &cfg)?;
    let factory_cfg = cfg.clone();
    let factory: PolicyFactory = Arc::new(move || policy::connect(&name, &factory_cfg));
    let server_cfg = ServerConfig {
        hidden_key: cfg.hidden_key.clone(),
        max_frame_bytes: cfg.max_frame_bytes,
        max_connections: args.max_connections,
    };
    let bind = format!("{}:{}", args.host, args.port);
    let server = PolicyServer::bind(&bind, factory, server_cfg)
        .with_context(|| format!("cannot bind {bind}"))?;
    let addr = server.local_addr()?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "serving {policy} on ws://{addr} (GET /healthz for liveness)"
    )?;
    out.flush()?;
    drop(out);
    server.serve();
    Ok(Outcome::Ok)
}
