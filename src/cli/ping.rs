//! `safecast ping --policy ADDR [--config F] [--n N] [--json]`: connects to a policy, prints its
//! metadata, sends N synthetic LIBERO observations, and reports chunk and hidden shapes and
//! timings. A quick check that a GPU server speaks the protocol before a campaign.

use std::path::PathBuf;

use anyhow::Context as _;

use crate::cli::Outcome;
use crate::policy::{self, Image, Observation, libero_state, preprocess};

/// Arguments of `safecast ping`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The `--policy` address: the policy (default: the settings file's `address`).
    #[command(flatten)]
    pub policy: super::flags::PolicyAddr,
    /// The `--policy-config` file.
    #[command(flatten)]
    pub policy_config: super::flags::PolicyConfigArg,
    /// The former name of `--policy-config`.
    #[arg(long, hide = true, conflicts_with = "policy_config")]
    pub config: Option<PathBuf>,
    /// Number of inferences.
    #[arg(long, default_value_t = 3)]
    pub n: usize,
    /// Side of the synthetic renders before preprocessing.
    #[arg(long, default_value_t = 256, value_parser = super::value::px)]
    pub render_px: u32,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `safecast ping`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let cfg = super::flags::PolicyConfigArg {
        policy_config: args
            .policy_config
            .policy_config
            .clone()
            .or(args.config.clone()),
    }
    .load()?;
    let address = args
        .policy
        .policy
        .clone()
        .or_else(|| cfg.address.clone())
        .context("no policy address: pass --policy or set `address` in the config file")?;
    let mut p = policy::connect(&address, &cfg)?;
    p.reset("ping", "pick up the black bowl and place it on the plate")?;
    // A gripper-down pose above the table and a mid-grey scene.
    let state = libero_state([-0.2, 0.0, 1.17], [1.0, 0.0, 0.0, 0.0], [0.04, -0.04]);
    let render = Image {
        width: args.render_px,
        height: args.render_px,
        rgb: vec![128; args.render_px as usize * args.render_px as usize * 3],
    };
    let img = preprocess(&render, &cfg.preprocess);
    let obs = Observation {
        agentview: Some(img.clone()),
        wrist: Some(img),
        state,
        prompt: "pick up the black bowl and place it on the plate".into(),
    };
    let mut times = Vec::with_capacity(args.n);
    let mut server = Vec::new();
    let mut last = None;
    for _ in 0..args.n.max(1) {
        let inf = p.infer(&obs)?;
        times.push(inf.timing.infer_ms);
        server.extend(inf.timing.server_ms);
        last = Some(inf);
    }
    let inf = last.context("no inference made")?;
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    let max = times.iter().copied().fold(0.0, f64::max);
    let hidden_shape = inf.hidden.as_ref().map(|h| h.shape.clone());
    if args.json {
        let j = serde_json::json!({
            "address": address,
            "metadata": p.metadata(),
            "inferences": times.len(),
            "chunk": [inf.actions.len(), 7],
            "hidden_shape": hidden_shape,
            "infer_ms_mean": mean,
            "infer_ms_max": max,
            "server_ms_mean": if server.is_empty() { None } else { Some(server.iter().sum::<f64>() / server.len() as f64) },
            "first_action": inf.actions[0],
        });
        println!("{j}");
    } else {
        println!("policy {address}");
        println!("metadata {}", p.metadata());
        println!(
            "chunk [{}, 7], first action {:?}",
            inf.actions.len(),
            inf.actions[0]
        );
        match hidden_shape {
            Some(s) => println!("hidden {s:?} (key `{}`)", cfg.hidden_key),
            None => println!("hidden none (no `{}` key in the reply)", cfg.hidden_key),
        }
        println!("infer_ms mean {mean:.2} max {max:.2} over {}", times.len());
    }
    Ok(Outcome::Ok)
}
