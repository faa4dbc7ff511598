//! `safecast dtw A B [--radius R] [--json] [--exact]`: the normalised FastDTW distance of two
//! trajectories, each a CSV of `x,y,z` rows (no header) or a rollout `.mcap` file
//! (trajectory = ee_pos minus the first position).

use std::path::PathBuf;

use crate::cli::Outcome;
use crate::dtw::Dtw;
use crate::record::trajectory::load_trajectory;

/// Arguments of `safecast dtw`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// First trajectory (CSV x,y,z or rollout .mcap).
    pub a: PathBuf,
    /// Second trajectory.
    pub b: PathBuf,
    /// FastDTW radius.
    #[arg(long, default_value_t = 1)]
    pub radius: usize,
    /// Exact DTW instead of FastDTW.
    #[arg(long)]
    pub exact: bool,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Runs `safecast dtw`.
pub fn run(args: Args) -> anyhow::Result<Outcome> {
    let a = load_trajectory(&args.a)?;
    let b = load_trajectory(&args.b)?;
    let mut dtw = Dtw::new();
    let r = if args.exact {
        dtw.exact(&a, &b)?
    } else {
        dtw.fast(&a, &b, args.radius)?
    };
    if args.json {
        let j = serde_json::json!({
            "distance": r.distance,
            "path_length": r.path_length,
            "normalized": r.normalized(),
            "radius": if args.exact { None } else { Some(args.radius) },
            "len_a": a.len(),
            "len_b": b.len(),
        });
        println!("{j}");
    } else {
        println!("distance {}", r.distance);
        println!("path_length {}", r.path_length);
        println!("normalized {}", r.normalized());
    }
    Ok(Outcome::Ok)
}
