//! One parser per kind of number on the command line (issue 28). Every verb parses its
//! durations, sizes and counts with these (`#[arg(value_parser = value::secs)]`), so a value
//! is checked where it is parsed, against the same limits everywhere: `--timeout-secs 1e20`
//! is a usage error (exit 2) naming the flag, never a thread that panics later.

use crate::policy::config::{MAX_IMAGE_SIZE_PX, MAX_SECS};

/// Seconds: finite, in (0, [`MAX_SECS`]] (the policy config's limit for its timeouts).
pub fn secs(s: &str) -> Result<f64, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if x.is_finite() && x > 0.0 && x <= MAX_SECS {
        Ok(x)
    } else {
        Err(format!("{s} s is outside (0, {MAX_SECS}] seconds"))
    }
}

/// A whole number in `LO..=HI`.
pub fn count<const LO: u64, const HI: u64>(s: &str) -> Result<usize, String> {
    let x: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a whole number in {LO}..={HI}"))?;
    if (LO..=HI).contains(&x) {
        usize::try_from(x).map_err(|_| format!("{x} does not fit this machine's usize"))
    } else {
        Err(format!("{x} is outside {LO}..={HI}"))
    }
}

/// A square image side in pixels, 1 to [`MAX_IMAGE_SIZE_PX`].
pub fn px(s: &str) -> Result<u32, String> {
    let x = count::<1, { MAX_IMAGE_SIZE_PX as u64 }>(s)?;
    u32::try_from(x).map_err(|e| e.to_string())
}

/// A fraction in [0, 1].
pub fn fraction(s: &str) -> Result<f64, String> {
    let x: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number in [0, 1]"))?;
    if (0.0..=1.0).contains(&x) {
        Ok(x)
    } else {
        Err(format!("{s} is outside [0, 1]"))
    }
}

/// Worker threads: 1 to 1024.
pub fn jobs(s: &str) -> Result<usize, String> {
    count::<1, 1024>(s)
}

/// Seeds of an experiment or campaign: 1 to 1000 (the campaign config's limit).
pub fn seeds(s: &str) -> Result<usize, String> {
    count::<1, 1000>(s)
}

/// Control steps of an episode: 1 to 100 000.
pub fn steps(s: &str) -> Result<usize, String> {
    count::<1, 100_000>(s)
}

/// Shards of a Slurm array: 1 to 10 000.
pub fn shards(s: &str) -> Result<usize, String> {
    count::<1, 10_000>(s)
}

/// Connections served at once: 1 to 4096.
pub fn connections(s: &str) -> Result<usize, String> {
    count::<1, 4096>(s)
}

/// Inference steps between replans: 1 to the largest chunk (1024 rows).
pub fn replan(s: &str) -> Result<usize, String> {
    count::<1, { crate::policy::MAX_CHUNK_ROWS as u64 }>(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_is_checked_where_it_is_parsed() {
        assert_eq!(secs("2.5"), Ok(2.5));
        for bad in ["1e20", "0", "-1", "NaN", "inf", "x"] {
            assert!(secs(bad).is_err(), "{bad}");
        }
        assert_eq!(jobs("2"), Ok(2));
        assert!(jobs("0").is_err() && jobs("18446744073709551616").is_err());
        assert!(px("1025").unwrap_err().contains("1..=1024"));
        assert!(fraction("1.5").is_err() && fraction("NaN").is_err());
        assert_eq!(steps("220"), Ok(220));
    }
}
