//! `safecast serve --policy NAME [--port P] [--host H]`: serves an in-process policy over the
//! openpi websocket protocol (for tests and for trying the pipeline without a GPU).

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context as _;

use crate::cli::Outcome;
use crate::policy::server::{PolicyFactory, PolicyServer, ServerConfig};
use crate::policy::{self, PolicyAddress, PolicyConfig, PolicyConfigFile};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// In-process policy to serve: `learned` (the shipped weights), `learned:DIR`, or
    /// `scripted-noise`.
    #[arg(long, default_value = "scripted-noise")]
    pub policy: String,
    /// Port; 0 picks a free one (the address is printed on stdout).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Interface to bind.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Policy settings (TOML with a `[policy]` table): seed, hidden_dim, horizon, hidden_key.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed of the in-process policy (overrides the config file).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Reply key of the hidden state (overrides the config file).
    #[arg(long)]
    pub hidden_key: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let mut cfg = match &args.config {
        Some(p) => PolicyConfigFile::load(p)?
            .resolve(&p.display().to_string(), |k| std::env::var(k).ok())?,
        None => PolicyConfig::default(),
    };
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(k) = args.hidden_key {
        cfg.hidden_key = k;
    }
    let name = match PolicyAddress::parse(&args.policy)? {
        PolicyAddress::InProcess { name } => name,
        _ => anyhow::bail!(
            "`safecast serve` serves in-process policies only, not {}",
            args.policy
        ),
    };
    // Fail early on an unknown name.
    policy::connect(&name, &cfg)?;
    let factory_cfg = cfg.clone();
    let factory: PolicyFactory = Arc::new(move || policy::connect(&name, &factory_cfg));
    let server_cfg = ServerConfig {
        hidden_key: cfg.hidden_key.clone(),
        max_frame_bytes: cfg.max_frame_bytes,
    };
    let bind = format!("{}:{}", args.host, args.port);
    let server = PolicyServer::bind(&bind, factory, server_cfg)
        .with_context(|| format!("cannot bind {bind}"))?;
    let addr = server.local_addr()?;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "serving {} on ws://{addr} (GET /healthz for liveness)",
        args.policy
    )?;
    out.flush()?;
    drop(out);
    server.serve();
    Ok(Outcome::Ok)
}
