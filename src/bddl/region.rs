//! The numeric properties of a region: `:ranges`, `:yaw_rotation` and `:rgba`.

use super::*;

/// `(:ranges ((x_min y_min x_max y_max) ...))`.
pub(super) fn ranges(prop: &Sexpr, rest: &[Sexpr]) -> Res<Vec<[f64; 4]>> {
    let [list] = rest else {
        return Err(expected(
            prop,
            "`(:ranges ((x_min y_min x_max y_max) ...))`",
        ));
    };
    let mut ranges = Vec::new();
    for range in expect_list(list, "a list of ranges")? {
        let v = numbers(range)?;
        let arr: [f64; 4] = v
            .as_slice()
            .try_into()
            .map_err(|_| (range.pos(), ErrorKind::RangeArity(v.len())))?;
        check_range(range.pos(), &arr)?;
        ranges.push(arr);
    }
    Ok(ranges)
}

/// `(:yaw_rotation ((lo hi)))`, in radians.
pub(super) fn yaw_rotation(prop: &Sexpr, rest: &[Sexpr]) -> Res<(f64, f64)> {
    let [list] = rest else {
        return Err(expected(prop, "`(:yaw_rotation ((lo hi)))`"));
    };
    let pairs = expect_list(list, "a list of `(lo hi)` pairs")?;
    let [pair] = pairs else {
        return Err(expected(list, "exactly one `(lo hi)` pair"));
    };
    let v = numbers(pair)?;
    let [lo, hi] = v.as_slice() else {
        return Err((
            pair.pos(),
            ErrorKind::Arity {
                field: ":yaw_rotation".into(),
                expected: 2,
                found: v.len(),
            },
        ));
    };
    for v in [*lo, *hi] {
        within(pair.pos(), ":yaw_rotation", v, MAX_YAW_RAD, " rad")?;
    }
    if lo > hi {
        return Err((
            pair.pos(),
            ErrorKind::Inverted {
                field: ":yaw_rotation".into(),
                lo_name: "lo",
                lo: *lo,
                hi_name: "hi",
                hi: *hi,
            },
        ));
    }
    Ok((*lo, *hi))
}

/// `(:rgba (r g b a))`, each in [0, 1].
pub(super) fn rgba(prop: &Sexpr, rest: &[Sexpr]) -> Res<[f64; 4]> {
    let [list] = rest else {
        return Err(expected(prop, "`(:rgba (r g b a))`"));
    };
    let v = numbers(list)?;
    let arr: [f64; 4] = v.as_slice().try_into().map_err(|_| {
        (
            list.pos(),
            ErrorKind::Arity {
                field: ":rgba".into(),
                expected: 4,
                found: v.len(),
            },
        )
    })?;
    for v in arr {
        if !(0.0..=1.0).contains(&v) {
            return Err((
                list.pos(),
                ErrorKind::OutOfRange {
                    field: ":rgba".into(),
                    value: v,
                    lo: 0.0,
                    hi: 1.0,
                    unit: "",
                },
            ));
        }
    }
    Ok(arr)
}
