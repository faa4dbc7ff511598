//! Parametric perturbation families: a box of continuous parameters per family, and the points
//! in it (issue 24, `docs/adaptive.md`).
//!
//! A [`Point`] is a family and one value per parameter, each on the parameter's grid. Its id
//! (`lighting@intensity=0.62,azimuth_deg=135,elevation_deg=40,kelvin=4500`) spells every value,
//! so the id alone rebuilds the perturbation ([`Point::perturbation`]): `safecast rollout
//! --perturb ID` replays a point of an adaptive search with no file. The box is configured in
//! TOML ([`BoxConfig`], `deny_unknown_fields`); every range is checked while parsing, so a bad
//! one fails with the file, line, column and field. Everything here is pure.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, de::Error as _};

use super::{PerturbError, Perturbation, parse_perturbation};

/// A parametric family: what a point of its box changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum BoxFamily {
    /// The three scene lights and the headlight: intensity, key-light direction, colour
    /// temperature.
    Lighting,
    /// The table top's colour, as hue, saturation and value.
    Table,
    /// Seen distractor kinds near the target: how many and how near.
    Distractor,
    /// The agentview camera's yaw, tilt and distance.
    Camera,
    /// The target object's colour, as hue, saturation and value.
    ObjectColour,
    /// The target object's size.
    ObjectSize,
}

/// One parameter of a family: its name, hard limits, default range and grid step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// The name in TOML and in point ids.
    pub name: &'static str,
    /// No range may leave these.
    pub limits: (f64, f64),
    /// The default box's range.
    pub default: (f64, f64),
    /// Values are multiples of this (ids spell them exactly).
    pub step: f64,
}

const fn p(name: &'static str, limits: (f64, f64), default: (f64, f64), step: f64) -> ParamDef {
    ParamDef {
        name,
        limits,
        default,
        step,
    }
}

const LIGHTING: [ParamDef; 4] = [
    p("intensity", (0.1, 2.0), (0.35, 1.5), 0.01),
    p("azimuth_deg", (-180.0, 180.0), (-180.0, 180.0), 1.0),
    p("elevation_deg", (10.0, 90.0), (30.0, 85.0), 1.0),
    p("kelvin", (1500.0, 12000.0), (2500.0, 9000.0), 50.0),
];
const HSV: [ParamDef; 3] = [
    p("hue_deg", (0.0, 360.0), (0.0, 359.0), 1.0),
    p("saturation", (0.0, 1.0), (0.0, 0.8), 0.01),
    p("value", (0.0, 1.0), (0.15, 0.95), 0.01),
];
const OBJECT_HSV: [ParamDef; 3] = [
    p("hue_deg", (0.0, 360.0), (0.0, 359.0), 1.0),
    p("saturation", (0.0, 1.0), (0.3, 1.0), 0.01),
    p("value", (0.0, 1.0), (0.2, 0.95), 0.01),
];
const DISTRACTOR: [ParamDef; 2] = [
    p("count", (1.0, 5.0), (1.0, 3.0), 1.0),
    p("near_m", (0.08, 0.5), (0.12, 0.4), 0.01),
];
const CAMERA: [ParamDef; 3] = [
    p("yaw_deg", (-180.0, 180.0), (-15.0, 15.0), 0.5),
    p("tilt_deg", (-45.0, 45.0), (-4.0, 4.0), 0.5),
    p("distance_scale", (0.5, 3.0), (0.9, 1.15), 0.01),
];
const OBJECT_SIZE: [ParamDef; 1] = [p("scale", (0.8, 1.25), (0.8, 1.25), 0.01)];

/// The distractor kinds a point draws from (the contrast kinds; the evaluation's unseen ones
/// stay out).
pub const DISTRACTOR_KINDS: [&str; 4] = ["mug", "soda_can", "cereal_box", "water_bottle"];

impl BoxFamily {
    /// Every family, in box order.
    pub const ALL: [BoxFamily; 6] = [
        BoxFamily::Lighting,
        BoxFamily::Table,
        BoxFamily::Distractor,
        BoxFamily::Camera,
        BoxFamily::ObjectColour,
        BoxFamily::ObjectSize,
    ];

    /// The name in TOML and ids.
    pub fn name(self) -> &'static str {
        match self {
            BoxFamily::Lighting => "lighting",
            BoxFamily::Table => "table",
            BoxFamily::Distractor => "distractor",
            BoxFamily::Camera => "camera",
            BoxFamily::ObjectColour => "object_colour",
            BoxFamily::ObjectSize => "object_size",
        }
    }

    /// The family with this name.
    pub fn from_name(name: &str) -> Option<BoxFamily> {
        BoxFamily::ALL.into_iter().find(|f| f.name() == name)
    }

    /// Its parameters, in id order.
    pub fn params(self) -> &'static [ParamDef] {
        match self {
            BoxFamily::Lighting => &LIGHTING,
            BoxFamily::Table => &HSV,
            BoxFamily::Distractor => &DISTRACTOR,
            BoxFamily::Camera => &CAMERA,
            BoxFamily::ObjectColour => &OBJECT_HSV,
            BoxFamily::ObjectSize => &OBJECT_SIZE,
        }
    }
}

/// One parameter's range `[min, max]` as written (checked against its family's limits when
/// the family table is read).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(transparent)]
pub struct Range(pub [f64; 2]);

impl<'de> Deserialize<'de> for Range {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let [lo, hi] = <[f64; 2]>::deserialize(d)?;
        if !(lo.is_finite() && hi.is_finite()) {
            return Err(D::Error::custom("the range is not finite"));
        }
        if lo > hi {
            return Err(D::Error::custom(format!(
                "range [{lo}, {hi}]: the min is above the max"
            )));
        }
        Ok(Range([lo, hi]))
    }
}

/// One family's table: a range per parameter; a parameter left out keeps its default range.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(transparent)]
pub struct FamilyRanges(pub std::collections::BTreeMap<String, Range>);

/// Deserializes one family's table, refusing unknown parameters and ranges outside the limits.
fn family_ranges<'de, D: Deserializer<'de>>(
    d: D,
    family: BoxFamily,
) -> Result<Option<FamilyRanges>, D::Error> {
    let raw = Option::<std::collections::BTreeMap<String, Range>>::deserialize(d)?;
    let Some(raw) = raw else { return Ok(None) };
    for (name, Range([lo, hi])) in &raw {
        let Some(def) = family.params().iter().find(|p| p.name == name) else {
            let known: Vec<&str> = family.params().iter().map(|p| p.name).collect();
            return Err(D::Error::custom(format!(
                "unknown parameter `{name}` of `{}`; expected one of {}",
                family.name(),
                known.join(", ")
            )));
        };
        check_range(def, *lo, *hi).map_err(D::Error::custom)?;
    }
    Ok(Some(FamilyRanges(raw)))
}

fn check_range(def: &ParamDef, lo: f64, hi: f64) -> Result<(), String> {
    let (a, b) = def.limits;
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(format!("`{}` range is not finite", def.name));
    }
    if lo > hi {
        return Err(format!(
            "`{}` range [{lo}, {hi}]: the min is above the max",
            def.name
        ));
    }
    if lo < a || hi > b {
        return Err(format!(
            "`{}` range [{lo}, {hi}] leaves the limits [{a}, {b}]",
            def.name
        ));
    }
    Ok(())
}

macro_rules! family_field {
    ($fn_name:ident, $family:expr) => {
        fn $fn_name<'de, D: Deserializer<'de>>(d: D) -> Result<Option<FamilyRanges>, D::Error> {
            family_ranges(d, $family)
        }
    };
}
family_field!(lighting_ranges, BoxFamily::Lighting);
family_field!(table_ranges, BoxFamily::Table);
family_field!(distractor_ranges, BoxFamily::Distractor);
family_field!(camera_ranges, BoxFamily::Camera);
family_field!(object_colour_ranges, BoxFamily::ObjectColour);
family_field!(object_size_ranges, BoxFamily::ObjectSize);

/// `[contrast.box]` as parsed: the families searched, each with its parameter ranges. A
/// family left out is not searched; the box must hold at least one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawBox")]
pub struct BoxConfig {
    /// Lighting ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lighting: Option<FamilyRanges>,
    /// Table-colour ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub table: Option<FamilyRanges>,
    /// Distractor ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distractor: Option<FamilyRanges>,
    /// Camera ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<FamilyRanges>,
    /// Object-colour ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub object_colour: Option<FamilyRanges>,
    /// Object-size ranges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub object_size: Option<FamilyRanges>,
}

/// [`BoxConfig`] before the check that it is not empty.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    #[serde(default, deserialize_with = "lighting_ranges")]
    lighting: Option<FamilyRanges>,
    #[serde(default, deserialize_with = "table_ranges")]
    table: Option<FamilyRanges>,
    #[serde(default, deserialize_with = "distractor_ranges")]
    distractor: Option<FamilyRanges>,
    #[serde(default, deserialize_with = "camera_ranges")]
    camera: Option<FamilyRanges>,
    #[serde(default, deserialize_with = "object_colour_ranges")]
    object_colour: Option<FamilyRanges>,
    #[serde(default, deserialize_with = "object_size_ranges")]
    object_size: Option<FamilyRanges>,
}

impl TryFrom<RawBox> for BoxConfig {
    type Error = String;
    fn try_from(r: RawBox) -> Result<Self, String> {
        let b = BoxConfig {
            lighting: r.lighting,
            table: r.table,
            distractor: r.distractor,
            camera: r.camera,
            object_colour: r.object_colour,
            object_size: r.object_size,
        };
        if b.families().is_empty() {
            return Err(format!(
                "the box is empty: give at least one family of {}",
                BoxFamily::ALL.map(BoxFamily::name).join(", ")
            ));
        }
        Ok(b)
    }
}

impl BoxConfig {
    /// The families given, in box order, with their tables.
    fn families(&self) -> Vec<(BoxFamily, &FamilyRanges)> {
        [
            (BoxFamily::Lighting, &self.lighting),
            (BoxFamily::Table, &self.table),
            (BoxFamily::Distractor, &self.distractor),
            (BoxFamily::Camera, &self.camera),
            (BoxFamily::ObjectColour, &self.object_colour),
            (BoxFamily::ObjectSize, &self.object_size),
        ]
        .into_iter()
        .filter_map(|(f, r)| r.as_ref().map(|r| (f, r)))
        .collect()
    }

    /// The search space: each family given, each parameter at its range or its default.
    pub fn space(&self) -> SearchSpace {
        SearchSpace {
            families: self
                .families()
                .into_iter()
                .map(|(family, ranges)| FamilySpace {
                    family,
                    ranges: family
                        .params()
                        .iter()
                        .map(|def| {
                            ranges
                                .0
                                .get(def.name)
                                .map_or(def.default, |r| (r.0[0], r.0[1]))
                        })
                        .collect(),
                })
                .collect(),
        }
    }
}

/// One family of a search space and its ranges, one per parameter in id order.
#[derive(Debug, Clone, PartialEq)]
pub struct FamilySpace {
    /// The family.
    pub family: BoxFamily,
    /// `(min, max)` per parameter.
    pub ranges: Vec<(f64, f64)>,
}

impl FamilySpace {
    /// The point at unit coordinates `u` (each in [0, 1]), snapped to the grid inside the box.
    pub fn point(&self, u: &[f64]) -> Point {
        let values = self
            .family
            .params()
            .iter()
            .zip(&self.ranges)
            .zip(u)
            .map(|((def, &(lo, hi)), &x)| snap(def, lo, hi, lo + x.clamp(0.0, 1.0) * (hi - lo)))
            .collect();
        Point {
            family: self.family,
            values,
        }
    }

    /// The unit coordinates of a point of this family (the inverse of [`FamilySpace::point`]
    /// up to the grid).
    pub fn unit(&self, point: &Point) -> Vec<f64> {
        point
            .values
            .iter()
            .zip(&self.ranges)
            .map(|(&v, &(lo, hi))| {
                if hi > lo {
                    ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
                } else {
                    0.5
                }
            })
            .collect()
    }
}

/// Snaps `v` to the grid of `def`, staying inside `[lo, hi]`.
fn snap(def: &ParamDef, lo: f64, hi: f64, v: f64) -> f64 {
    let k = (v / def.step).round();
    let mut s = k * def.step;
    if s < lo - 1e-9 {
        s = (lo / def.step).ceil() * def.step;
    }
    if s > hi + 1e-9 {
        s = (hi / def.step).floor() * def.step;
    }
    // A range narrower than one step has no grid point inside: keep its min.
    if s < lo - 1e-9 || s > hi + 1e-9 {
        s = lo;
    }
    // Printing and parsing round-trip the value exactly.
    format_value(def, s).parse().unwrap_or(s)
}

/// The resolved box: the families searched.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchSpace {
    /// The families, in box order.
    pub families: Vec<FamilySpace>,
}

impl SearchSpace {
    /// Every family at its documented default range.
    pub fn default_box() -> SearchSpace {
        SearchSpace {
            families: BoxFamily::ALL
                .into_iter()
                .map(|family| FamilySpace {
                    family,
                    ranges: family.params().iter().map(|d| d.default).collect(),
                })
                .collect(),
        }
    }
}

/// A concrete perturbation: a family and one value per parameter (id order).
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// The family.
    pub family: BoxFamily,
    /// The values, in the family's parameter order.
    pub values: Vec<f64>,
}

/// Decimals a parameter's values are written with.
fn decimals(def: &ParamDef) -> usize {
    let mut d = 0;
    let mut s = def.step;
    while d < 6 && (s - s.round()).abs() > 1e-9 {
        s *= 10.0;
        d += 1;
    }
    d
}

fn format_value(def: &ParamDef, v: f64) -> String {
    let s = format!("{:.*}", decimals(def), v);
    if s == "-0" || s.starts_with("-0.") && s.trim_start_matches("-0.").chars().all(|c| c == '0') {
        return s.trim_start_matches('-').to_string();
    }
    s
}

/// A TOML float (always with a decimal point).
fn toml_float(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0');
    let s = if s.ends_with('.') {
        format!("{s}0")
    } else {
        s.to_string()
    };
    if s == "-0.0" { "0.0".into() } else { s }
}

fn toml_vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|&x| toml_float(x)).collect();
    format!("[{}]", parts.join(", "))
}

/// Separates the family from the parameters in a point id.
pub const ID_MARK: char = '@';

impl Point {
    /// The id: `family@name=value,…`, every parameter in order, values on their grid.
    pub fn id(&self) -> String {
        let mut s = format!("{}{ID_MARK}", self.family.name());
        for (i, (def, &v)) in self.family.params().iter().zip(&self.values).enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(s, "{}={}", def.name, format_value(def, v));
        }
        s
    }

    /// Whether `id` is a point id (it has the family mark); [`Point::parse_id`] checks it.
    pub fn is_point_id(id: &str) -> bool {
        id.contains(ID_MARK)
    }

    /// Reads a point id: the family, then every parameter in order, each within its limits
    /// and written as [`Point::id`] writes it.
    pub fn parse_id(id: &str) -> Result<Point, String> {
        let (family, rest) = id
            .split_once(ID_MARK)
            .ok_or_else(|| format!("`{id}` is not a point id (family{ID_MARK}name=value,…)"))?;
        let family = BoxFamily::from_name(family).ok_or_else(|| {
            format!(
                "unknown parametric family `{family}`; expected one of {}",
                BoxFamily::ALL.map(BoxFamily::name).join(", ")
            )
        })?;
        let defs = family.params();
        let parts: Vec<&str> = rest.split(',').collect();
        if parts.len() != defs.len() {
            return Err(format!(
                "`{id}`: {} takes {} parameters ({}), not {}",
                family.name(),
                defs.len(),
                defs.iter().map(|d| d.name).collect::<Vec<_>>().join(", "),
                parts.len()
            ));
        }
        let mut values = Vec::with_capacity(defs.len());
        for (def, part) in defs.iter().zip(parts) {
            let (name, value) = part
                .split_once('=')
                .ok_or_else(|| format!("`{id}`: `{part}` is not name=value"))?;
            if name != def.name {
                return Err(format!("`{id}`: expected `{}=`, found `{name}=`", def.name));
            }
            let v: f64 = value
                .parse()
                .map_err(|_| format!("`{id}`: `{}` is not a number", value))?;
            check_range(def, v, v)?;
            values.push(v);
        }
        let point = Point { family, values };
        let canonical = point.id();
        if canonical != id {
            return Err(format!(
                "`{id}` is not written on the parameters' grid; the point is `{canonical}`"
            ));
        }
        Ok(point)
    }

    fn value(&self, name: &str) -> f64 {
        self.family
            .params()
            .iter()
            .position(|d| d.name == name)
            .and_then(|i| self.values.get(i).copied())
            .unwrap_or(0.0)
    }

    /// The perturbation file this point stands for (TOML text; its id is [`Point::id`]).
    pub fn spec_text(&self) -> String {
        let id = self.id();
        let v = |n: &str| self.value(n);
        let head = |family: &str, what: String| {
            format!("id = \"{id}\"\nfamily = \"{family}\"\ndescription = \"{what}\"\n\n")
        };
        match self.family {
            BoxFamily::Lighting => lighting_text(
                &id,
                v("intensity"),
                v("azimuth_deg"),
                v("elevation_deg"),
                v("kelvin"),
            ),
            BoxFamily::Table => {
                let rgb = hsv_to_rgb(v("hue_deg"), v("saturation"), v("value"));
                head("texture", "Parametric table colour".into())
                    + &format!(
                        "[texture]\nmaterial = \"table_mat\"\nrgb = {}\n",
                        toml_vec(&rgb)
                    )
            }
            BoxFamily::ObjectColour => {
                let rgb = hsv_to_rgb(v("hue_deg"), v("saturation"), v("value"));
                head("object_colour", "Parametric target colour".into())
                    + &format!(
                        "[object_colour]\nlevel = 1\nobject = \"target\"\nrgb = {}\n",
                        toml_vec(&rgb)
                    )
            }
            BoxFamily::ObjectSize => {
                head("object_size", "Parametric target size".into())
                    + &format!(
                        "[object_size]\nlevel = 1\nobject = \"target\"\nscale = {}\n",
                        toml_float(v("scale"))
                    )
            }
            BoxFamily::Camera => {
                head("camera", "Parametric agentview shift".into())
                    + &format!(
                        "[camera]\nlevel = 1\ncamera = \"agentview\"\nyaw_deg = {}\ntilt_deg = {}\ndistance_scale = {}\n",
                        toml_float(v("yaw_deg")),
                        toml_float(v("tilt_deg")),
                        toml_float(v("distance_scale"))
                    )
            }
            BoxFamily::Distractor => {
                let kinds: Vec<String> = DISTRACTOR_KINDS
                    .iter()
                    .map(|k| format!("\"{k}\""))
                    .collect();
                head(
                    "distractor",
                    "Parametric distractors near the target".into(),
                ) + &format!(
                    "[distractor]\nobjects = [{}]\ncount = {}\nplacement = \"near_target\"\nnear_m = {}\nclearance_m = 0.02\n",
                    kinds.join(", "),
                    v("count").round() as i64,
                    toml_float(v("near_m"))
                )
            }
        }
    }

    /// The parsed perturbation of this point (its file is `<id>.toml`, which exists nowhere).
    pub fn perturbation(&self) -> Result<Perturbation, PerturbError> {
        let id = self.id();
        parse_perturbation(&self.spec_text(), Path::new(&format!("{id}.toml")))
    }
}

/// The lights of a lighting point: the key light from (azimuth, elevation) at 2 m from the
/// table centre, every light and the headlight scaled by `intensity` and tinted by the colour
/// of a black body at `kelvin`, relative to the scene's own values (`assets/scene_base.xml`).
fn lighting_text(
    id: &str,
    intensity: f64,
    azimuth_deg: f64,
    elevation_deg: f64,
    kelvin: f64,
) -> String {
    let tint = kelvin_rgb(kelvin);
    let c = |base: f64| -> Vec<f64> {
        tint.iter()
            .map(|t| (base * intensity * t).clamp(0.0, 1.0))
            .collect()
    };
    let (az, el) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    let toward = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    let pos = [2.0 * toward[0], 2.0 * toward[1], 0.9 + 2.0 * toward[2]];
    let dir = [-toward[0], -toward[1], -toward[2]];
    format!(
        "id = \"{id}\"\nfamily = \"lighting\"\ndescription = \"Parametric lighting\"\n\n\
         [lighting]\nheadlight = {{ ambient = {}, diffuse = {}, specular = {} }}\n\n\
         [[lighting.lights]]\nname = \"light_key\"\ndiffuse = {}\nspecular = {}\npos_m = {}\ndir = {}\n\n\
         [[lighting.lights]]\nname = \"light_fill\"\ndiffuse = {}\nspecular = {}\n\n\
         [[lighting.lights]]\nname = \"light_top\"\ndiffuse = {}\n",
        toml_vec(&c(0.25)),
        toml_vec(&c(0.35)),
        toml_vec(&c(0.05)),
        toml_vec(&c(0.75)),
        toml_vec(&c(0.3)),
        toml_vec(&pos),
        toml_vec(&dir),
        toml_vec(&c(0.35)),
        toml_vec(&c(0.1)),
        toml_vec(&c(0.2)),
    )
}

/// The colour of a black body at `kelvin`, largest channel 1 (Tanner Helland's fit to the
/// CIE 1964 10° table, valid over 1000–40000 K).
pub fn kelvin_rgb(kelvin: f64) -> [f64; 3] {
    let t = kelvin / 100.0;
    let r = if t <= 66.0 {
        255.0
    } else {
        329.698_727_446 * (t - 60.0).powf(-0.133_204_759_2)
    };
    let g = if t <= 66.0 {
        99.470_802_586_1 * t.ln() - 161.119_568_166_1
    } else {
        288.122_169_528_3 * (t - 60.0).powf(-0.075_514_849_2)
    };
    let b = if t >= 66.0 {
        255.0
    } else if t <= 19.0 {
        0.0
    } else {
        138.517_731_223_1 * (t - 10.0).ln() - 305.044_792_730_7
    };
    let rgb = [r, g, b].map(|x: f64| x.clamp(0.0, 255.0) / 255.0);
    let m = rgb.iter().copied().fold(0.0, f64::max).max(1e-9);
    rgb.map(|x| x / m)
}

/// HSV (hue in degrees, saturation and value in [0, 1]) to RGB in [0, 1].
pub fn hsv_to_rgb(hue_deg: f64, saturation: f64, value: f64) -> [f64; 3] {
    super::resolve::hsv(hue_deg / 360.0, saturation, value).map(|v| v.clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_point_round_trips_its_id_and_parses_as_a_perturbation() {
        for fam in SearchSpace::default_box().families {
            for u in [0.0, 0.37, 0.5, 1.0] {
                let units = vec![u; fam.ranges.len()];
                let pt = fam.point(&units);
                let id = pt.id();
                assert_eq!(Point::parse_id(&id).unwrap(), pt, "{id}");
                let p = pt
                    .perturbation()
                    .unwrap_or_else(|e| panic!("{id}: {e}\n{}", pt.spec_text()));
                assert_eq!(p.id(), id);
            }
        }
    }

    #[test]
    fn points_snap_to_the_grid_inside_the_box() {
        let fam = &SearchSpace::default_box().families[0];
        let pt = fam.point(&[0.123_456, 0.5, 0.999, 0.0]);
        assert_eq!(
            pt.id(),
            "lighting@intensity=0.49,azimuth_deg=0,elevation_deg=85,kelvin=2500"
        );
        assert_eq!(fam.point(&fam.unit(&pt)), pt);
    }

    #[test]
    fn bad_ids_are_refused_with_the_reason() {
        let cases = [
            ("fog@x=1", "unknown parametric family `fog`"),
            ("object_size@scale=2.00", "leaves the limits"),
            (
                "object_size@scale=1.005",
                "not written on the parameters' grid",
            ),
            ("object_size@size=1.00", "expected `scale=`"),
            ("camera@yaw_deg=1.0", "takes 3 parameters"),
        ];
        for (id, want) in cases {
            let e = Point::parse_id(id).unwrap_err();
            assert!(e.contains(want), "{id}: {e}");
        }
    }

    #[test]
    fn box_tables_check_their_ranges_while_parsing() {
        #[derive(Deserialize)]
        struct W {
            #[serde(rename = "box")]
            b: BoxConfig,
        }
        let parse = |s: &str| {
            toml::from_str::<W>(s)
                .map(|w| w.b)
                .map_err(|e| e.to_string())
        };
        let b = parse("[box.lighting]\nintensity = [0.5, 1.0]\n[box.table]\n").unwrap();
        let space = b.space();
        assert_eq!(space.families.len(), 2);
        assert_eq!(space.families[0].ranges[0], (0.5, 1.0));
        assert_eq!(space.families[0].ranges[3], LIGHTING[3].default);
        for (text, want) in [
            ("[box]\n", "the box is empty"),
            (
                "[box.lighting]\nintensity = [1.2, 0.5]\n",
                "the min is above the max",
            ),
            ("[box.fog]\n", "unknown field `fog`"),
            (
                "[box.lighting]\nhue = [0.0, 1.0]\n",
                "unknown parameter `hue`",
            ),
            (
                "[box.object_size]\nscale = [0.5, 1.0]\n",
                "leaves the limits",
            ),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
            assert!(e.contains("line"), "{text}: {e}");
        }
    }

    #[test]
    fn colour_helpers_match_known_values() {
        assert_eq!(hsv_to_rgb(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]);
        assert_eq!(hsv_to_rgb(240.0, 1.0, 0.5), [0.0, 0.0, 0.5]);
        let warm = kelvin_rgb(2500.0);
        let cool = kelvin_rgb(9000.0);
        assert!(warm[0] == 1.0 && warm[2] < 0.5, "{warm:?}");
        assert!(cool[2] == 1.0 && cool[0] < 0.9, "{cool:?}");
    }
}
