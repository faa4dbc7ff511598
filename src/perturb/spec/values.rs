//! The checked values of perturbation files: each type's deserializer refuses what is out of
//! range, so a parsed spec holds only valid numbers, paths and texts.

use std::path::{Component, Path};

use serde::{Deserialize, Deserializer, de::Error as _};

/// A colour with components in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rgb(pub [f64; 3]);

impl<'de> Deserialize<'de> for Rgb {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        if let Some(bad) = v.iter().find(|x| !(0.0..=1.0).contains(*x)) {
            return Err(D::Error::custom(format!(
                "RGB component {bad} is outside [0, 1]"
            )));
        }
        Ok(Rgb(v))
    }
}

/// A shift level, 1 to 5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Level(pub u8);

impl Level {
    /// Level as a fraction of the top level: 0.2 at 1, 1.0 at 5.
    pub fn fraction(self) -> f64 {
        f64::from(self.0) / 5.0
    }
}

impl<'de> Deserialize<'de> for Level {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if !(1..=5).contains(&v) {
            return Err(D::Error::custom(format!("level {v} is outside 1..=5")));
        }
        Ok(Level(v as u8))
    }
}

/// A path relative to the assets root that cannot leave it (no absolute paths, no `..`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssetPath(pub String);

impl AssetPath {
    /// Checks the rule; the error text names the offending path.
    pub fn check(s: &str) -> Result<(), String> {
        if s.is_empty() {
            return Err("asset path is empty".into());
        }
        let p = Path::new(s);
        for c in p.components() {
            match c {
                Component::Normal(_) | Component::CurDir => {}
                Component::ParentDir => {
                    return Err(format!("asset path `{s}` leaves assets/ (`..`)"));
                }
                Component::RootDir | Component::Prefix(_) => {
                    return Err(format!(
                        "asset path `{s}` is absolute; paths are relative to assets/"
                    ));
                }
            }
        }
        Ok(())
    }
}

impl<'de> Deserialize<'de> for AssetPath {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        AssetPath::check(&s).map_err(D::Error::custom)?;
        Ok(AssetPath(s))
    }
}

/// A list with at least one element.
#[derive(Debug, Clone, PartialEq)]
pub struct NonEmpty<T>(pub Vec<T>);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for NonEmpty<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Vec::<T>::deserialize(d)?;
        if v.is_empty() {
            return Err(D::Error::custom("list is empty; give at least one entry"));
        }
        Ok(NonEmpty(v))
    }
}

/// A non-empty text without parentheses (so it can go into a BDDL `:language`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sentence(pub String);

impl<'de> Deserialize<'de> for Sentence {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        if s.trim().is_empty() {
            return Err(D::Error::custom("text is empty"));
        }
        if s.contains('(') || s.contains(')') {
            return Err(D::Error::custom("text must not contain parentheses"));
        }
        Ok(Sentence(s.trim().to_string()))
    }
}

/// A template over the source description: placeholders `{object}` and `{prompt}`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Template(pub String);

impl Template {
    /// Checks that every `{...}` is a known placeholder.
    pub fn check(s: &str) -> Result<(), String> {
        let mut rest = s;
        while let Some(start) = rest.find('{') {
            let after = &rest[start + 1..];
            let end = after
                .find('}')
                .ok_or_else(|| format!("template `{s}` has an unclosed `{{`"))?;
            let name = &after[..end];
            if name != "object" && name != "prompt" {
                return Err(format!(
                    "template `{s}` has unknown placeholder `{{{name}}}` (known: {{object}}, {{prompt}})"
                ));
            }
            rest = &after[end + 1..];
        }
        if s.contains('(') || s.contains(')') {
            return Err("template must not contain parentheses".into());
        }
        Ok(())
    }
}

impl<'de> Deserialize<'de> for Template {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Template::check(&s).map_err(D::Error::custom)?;
        Ok(Template(s))
    }
}

/// A number within an inclusive range, checked by the field's deserializer.
macro_rules! ranged_f64 {
    ($name:ident, $lo:expr, $hi:expr, $what:expr) => {
        #[doc = concat!("A number in [", stringify!($lo), ", ", stringify!($hi), "].")]
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name(pub f64);
        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let v = f64::deserialize(d)?;
                if !($lo..=$hi).contains(&v) {
                    return Err(D::Error::custom(format!(
                        "{} {v} is outside [{}, {}]",
                        $what, $lo, $hi
                    )));
                }
                Ok($name(v))
            }
        }
    };
}

ranged_f64!(Clearance, 0.0, 0.5, "clearance (m)");
ranged_f64!(YawDeg, -180.0, 180.0, "yaw (deg)");
ranged_f64!(TiltDeg, -45.0, 45.0, "tilt (deg)");
ranged_f64!(DistanceScale, 0.5, 3.0, "distance scale");
ranged_f64!(Magnitude, 0.0, 1.0, "magnitude (rad)");
ranged_f64!(ShiftM, 0.0, 0.2, "shift (m)");
ranged_f64!(Positive, 1e-6, 1e6, "value");

/// A direction vector: finite, each component within ±1000, not zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Direction(pub [f64; 3]);

impl<'de> Deserialize<'de> for Direction {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        if let Some(bad) = v.iter().find(|x| !(-1e3..=1e3).contains(*x)) {
            return Err(D::Error::custom(format!(
                "direction component {} is not a number in [-1000, 1000]",
                crate::bddl::short_number(*bad)
            )));
        }
        if v.iter().map(|x| x * x).sum::<f64>() < 1e-12 {
            return Err(D::Error::custom("direction is the zero vector"));
        }
        Ok(Direction(v))
    }
}

/// Positions and boxes in the world (= table) frame lie within ±this many metres.
pub const MAX_POSITION_M: f64 = 10.0;
/// Largest texture repeat count.
pub const MAX_TEXREPEAT: f64 = 1000.0;

pub(super) fn coordinates_m<E: serde::de::Error>(v: &[f64]) -> Result<(), E> {
    match v
        .iter()
        .find(|x| !(-MAX_POSITION_M..=MAX_POSITION_M).contains(*x))
    {
        Some(bad) => Err(E::custom(format!(
            "coordinate {} is not a number in [-{MAX_POSITION_M}, {MAX_POSITION_M}] m",
            crate::bddl::short_number(*bad)
        ))),
        None => Ok(()),
    }
}

/// An optional position `[x, y, z]` (m): finite, within [`MAX_POSITION_M`].
pub(super) fn position_m<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 3]>, D::Error> {
    let v = Option::<[f64; 3]>::deserialize(d)?;
    if let Some(p) = &v {
        coordinates_m(p)?;
    }
    Ok(v)
}

/// An optional box `[x_min, y_min, x_max, y_max]` (m): finite, within [`MAX_POSITION_M`],
/// minimum not above maximum.
pub(super) fn box_m<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 4]>, D::Error> {
    let v = Option::<[f64; 4]>::deserialize(d)?;
    if let Some(b) = &v {
        coordinates_m(b)?;
        if b[0] > b[2] || b[1] > b[3] {
            return Err(D::Error::custom(format!(
                "box {b:?} is inverted (x_min > x_max or y_min > y_max)"
            )));
        }
    }
    Ok(v)
}

/// Optional texture repeats `[u, v]`, each in (0, [`MAX_TEXREPEAT`]].
pub(super) fn texrepeat<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    let v = Option::<[f64; 2]>::deserialize(d)?;
    if let Some(bad) = v
        .iter()
        .flatten()
        .find(|x| !(**x > 0.0 && **x <= MAX_TEXREPEAT))
    {
        return Err(D::Error::custom(format!(
            "texrepeat {} is not a number in (0, {MAX_TEXREPEAT}]",
            crate::bddl::short_number(*bad)
        )));
    }
    Ok(v)
}

// ---------------------------------------------------------------------------------------------
// Family parameters.
