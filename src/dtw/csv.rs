//! Trajectory CSV: `x,y,z` rows in metres, no header; blank lines and `#` comments skipped.

use super::{MAX_COORD_M, Point};

/// Most points a CSV trajectory may hold (rollouts have at most 220).
pub const MAX_CSV_POINTS: usize = 1 << 20;

/// A bad row: its 1-based line and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct CsvError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

/// Parses `x,y,z` rows. Each value must be a finite number within ±[`MAX_COORD_M`] m, and
/// there may be at most [`MAX_CSV_POINTS`] rows.
pub fn parse_csv(text: &str) -> Result<Vec<Point>, CsvError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let err = |message: String| CsvError {
            line: i + 1,
            message,
        };
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if out.len() == MAX_CSV_POINTS {
            return Err(err(format!("more than {MAX_CSV_POINTS} points")));
        }
        let mut fields = line.split(',').map(str::trim);
        let mut p = [0.0; 3];
        for (k, slot) in p.iter_mut().enumerate() {
            let f = fields
                .next()
                .ok_or_else(|| err(format!("expected 3 comma-separated values, got {k}")))?;
            let v: f64 = f
                .parse()
                .map_err(|_| err(format!("`{f}` is not a number")))?;
            if !v.is_finite() || v.abs() > MAX_COORD_M {
                return Err(err(format!(
                    "{v} is not a finite coordinate within ±{MAX_COORD_M} m"
                )));
            }
            *slot = v;
        }
        if fields.next().is_some() {
            let n = 4 + fields.count();
            return Err(err(format!("expected 3 comma-separated values, got {n}")));
        }
        out.push(p);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_comments_and_errors() {
        let pts = parse_csv("# x,y,z\n0,0,0\n\n 0.5 , 1,-2\n").unwrap();
        assert_eq!(pts, vec![[0.0, 0.0, 0.0], [0.5, 1.0, -2.0]]);
        let e = parse_csv("0,0,0\n1,2\n").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(e.message.contains("got 2"), "{e}");
        assert!(parse_csv("1,2,3,4").unwrap_err().message.contains("got 4"));
        assert!(parse_csv("1,x,3").unwrap_err().message.contains("`x`"));
        for bad in ["1e308,0,0", "NaN,0,0", "0,inf,0"] {
            let e = parse_csv(bad).unwrap_err();
            assert!(e.message.contains("not a finite coordinate"), "{e}");
        }
    }
}
