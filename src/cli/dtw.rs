//! `safecast dtw A B [--radius R] [--json] [--exact]`: the normalised FastDTW distance of two
//! trajectories, each a CSV of `x,y,z` rows (no header) or a rollout `.mcap` file
//! (trajectory = ee_pos minus the first position).

use std::path::Path;
use std::path::PathBuf;

use anyhow::{Context as _, bail};

use crate::cli::Outcome;
use crate::dtw::{Dtw, Point, relative_trajectory};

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

/// Largest CSV file read (a full [`crate::dtw::MAX_CSV_POINTS`] trajectory fits).
const MAX_CSV_BYTES: u64 = 256 << 20;

/// Loads a trajectory from CSV or a rollout MCAP.
pub fn load_trajectory(path: &Path) -> anyhow::Result<Vec<Point>> {
    let name = path.to_string_lossy();
    if name.ends_with(".mcap") || name.ends_with(".mcap.partial") {
        let rec = crate::record::read_rollout(path)?;
        let ee: Vec<Point> = rec.steps.iter().map(|s| s.ee_pos_m).collect();
        return Ok(relative_trajectory(&ee));
    }
    use std::io::Read as _;
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_CSV_BYTES + 1).read_to_string(&mut text))
        .with_context(|| format!("cannot read {} as UTF-8 text", path.display()))?;
    if text.len() as u64 > MAX_CSV_BYTES {
        bail!(
            "{}: larger than {MAX_CSV_BYTES} bytes; a trajectory CSV holds at most {} points",
            path.display(),
            crate::dtw::MAX_CSV_POINTS
        );
    }
    crate::dtw::parse_csv(&text)
        .map_err(|e| anyhow::anyhow!("{}:{}: {}", path.display(), e.line, e.message))
}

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
