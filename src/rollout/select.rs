//! Task and init selections from the command line: `all`, `3`, `0..9` (inclusive), `1,4,7`.

/// Selects tasks by index list, name or `all`.
pub fn select_tasks<'a>(
    reg: &'a crate::task::TaskRegistry,
    text: &str,
) -> Result<Vec<&'a crate::task::Task>, crate::task::TaskError> {
    if let Ok(idx) = parse_indices(text, reg.len()) {
        return Ok(idx.into_iter().map(|i| &reg.tasks[i]).collect());
    }
    Ok(vec![reg.find(text)?])
}

/// Parses a selection of indices below `count`.
pub fn parse_indices(text: &str, count: usize) -> Result<Vec<usize>, String> {
    let text = text.trim();
    if text.eq_ignore_ascii_case("all") {
        return Ok((0..count).collect());
    }
    let mut out = Vec::new();
    for part in text.split(',') {
        let part = part.trim();
        if let Some((a, b)) = part.split_once("..") {
            let b = b.strip_prefix('=').unwrap_or(b);
            let lo: usize = a
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad range start"))?;
            let hi: usize = b
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad range end"))?;
            if hi < lo {
                return Err(format!("`{part}`: range end is below its start"));
            }
            // Checked before the range is expanded, so `0..18446744073709551615` allocates
            // nothing.
            if hi >= count {
                return Err(out_of_range(hi, count));
            }
            out.extend(lo..=hi);
        } else {
            out.push(
                part.parse()
                    .map_err(|_| format!("`{part}` is not an index, range or `all`"))?,
            );
        }
    }
    if let Some(bad) = out.iter().find(|&&i| i >= count) {
        return Err(out_of_range(*bad, count));
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = out.iter().find(|&&i| !seen.insert(i)) {
        return Err(format!("index {dup} is selected twice"));
    }
    Ok(out)
}

fn out_of_range(index: usize, count: usize) -> String {
    format!(
        "index {index} is out of range (0..{})",
        count.saturating_sub(1)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selections() {
        assert_eq!(parse_indices("all", 3).unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_indices("0..2", 50).unwrap(), vec![0, 1, 2]);
        assert_eq!(parse_indices("1,4..=5", 50).unwrap(), vec![1, 4, 5]);
        assert!(parse_indices("50", 50).is_err());
        assert!(parse_indices("3..1", 50).is_err());
        assert!(parse_indices("x", 50).is_err());
        assert!(parse_indices("1,1", 50).unwrap_err().contains("twice"));
        assert!(parse_indices("0..3,2", 50).unwrap_err().contains("twice"));
        let huge = parse_indices("0..18446744073709551615", 50).unwrap_err();
        assert!(huge.contains("out of range"), "{huge}");
    }
}
