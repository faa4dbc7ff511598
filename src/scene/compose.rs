//! MJCF composition: the world template plus one fragment per placed thing.
//!
//! Fragment files follow the contract in `assets/README.md`: a `<mujoco>` document whose
//! `<asset>`, `<worldbody>`, `<actuator>` and `<contact>` inner texts are spliced into the
//! template, with `{name}`, `{pos}` and `{quat}` substituted.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{UnitQuaternion, Vector3};

use super::SceneError;
use crate::mjcf::section;
use crate::robot::{ArmSpec, Robot};

/// Offscreen rendering quality baked into the compiled model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VisualQuality {
    /// Largest offscreen image side, in pixels.
    pub offscreen_px: u32,
    /// Shadow map size (0 disables shadow mapping cost at the model level).
    pub shadow_size: u32,
    /// Multisampling of the offscreen buffer.
    pub offsamples: u32,
}

impl Default for VisualQuality {
    fn default() -> Self {
        Self {
            offscreen_px: 512,
            shadow_size: 1024,
            offsamples: 0,
        }
    }
}

/// One placed instance of a fragment.
#[derive(Debug, Clone, PartialEq)]
pub struct Placed {
    /// Instance name, e.g. `akita_black_bowl_1`.
    pub name: String,
    /// Fragment path relative to the assets root, e.g. `objects/akita_black_bowl.xml`.
    pub fragment: String,
    /// Body origin (the object's bottom centre) in the world frame.
    pub pos_m: Vector3<f64>,
    /// Body orientation in the world frame.
    pub quat: UnitQuaternion<f64>,
}

/// Extra asset text (e.g. a generated texture) spliced into `<asset>`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ExtraAssets(pub String);

/// The library of MJCF files under `assets/`, and the robot scenes are composed with (the
/// bundled Panda unless [`AssetLibrary::with_robot`] gave another).
#[derive(Debug, Clone)]
pub struct AssetLibrary {
    root: PathBuf,
    robot: Option<std::sync::Arc<Robot>>,
}

/// Sections of one fragment file.
#[derive(Debug, Clone, Default)]
struct Fragment {
    asset: String,
    worldbody: String,
    actuator: String,
    contact: String,
    tendon: String,
    equality: String,
}

impl Fragment {
    fn parse(text: &str, path: &Path) -> Result<Self, SceneError> {
        let worldbody = section(text, "worldbody").ok_or_else(|| SceneError::Fragment {
            path: path.to_path_buf(),
            what: "no <worldbody> section".to_string(),
        })?;
        Ok(Fragment {
            asset: section(text, "asset").unwrap_or_default(),
            worldbody,
            actuator: section(text, "actuator").unwrap_or_default(),
            contact: section(text, "contact").unwrap_or_default(),
            tendon: section(text, "tendon").unwrap_or_default(),
            equality: section(text, "equality").unwrap_or_default(),
        })
    }
}

impl AssetLibrary {
    /// A library rooted at `root` (normally the repository's `assets/`).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self {
            root: root.into(),
            robot: None,
        }
    }

    /// This library with `robot` in place of the bundled Panda. A robot asking for a home
    /// search gets its home pose here ([`super::arm::search_home`]).
    pub fn with_robot(&self, robot: Robot) -> Result<Self, SceneError> {
        let robot = if robot.home_search {
            super::arm::search_home(self, robot)?
        } else {
            robot
        };
        Ok(Self {
            root: self.root.clone(),
            robot: Some(std::sync::Arc::new(robot)),
        })
    }

    /// The robot from a URDF this library composes, if any (`None`: the bundled Panda).
    pub fn robot(&self) -> Option<&Robot> {
        self.robot.as_deref()
    }

    /// How the simulation finds the arm of this library's robot.
    pub fn arm(&self) -> ArmSpec {
        self.robot
            .as_ref()
            .map_or_else(ArmSpec::panda, |r| r.arm.clone())
    }

    /// The library shipped with this checkout.
    pub fn bundled() -> Self {
        Self::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets"))
    }

    /// Root folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Whether a fragment exists.
    pub fn has(&self, fragment: &str) -> bool {
        self.root.join(fragment).is_file()
    }

    fn read(&self, rel: &str) -> Result<String, SceneError> {
        let path = self.root.join(rel);
        std::fs::read_to_string(&path).map_err(|source| SceneError::Io { path, source })
    }

    fn fragment(&self, rel: &str) -> Result<Fragment, SceneError> {
        let text = self.read(rel)?;
        Fragment::parse(&text, &self.root.join(rel))
    }

    /// A document holding one fragment alone (body renamed `probe`, at the origin), with the
    /// template's compiler settings and default classes, for measuring it.
    pub fn compose_single(&self, fragment: &str) -> Result<String, SceneError> {
        let template = self.read("scene_base.xml")?;
        let defaults = section(&template, "default").unwrap_or_default();
        let frag = self.fragment(fragment)?;
        let item = Placed {
            name: "probe".to_string(),
            fragment: fragment.to_string(),
            pos_m: Vector3::zeros(),
            quat: UnitQuaternion::identity(),
        };
        Ok(format!(
            "<mujoco><compiler angle=\"radian\" autolimits=\"true\"/><default>{defaults}</default>\
             <asset>{}</asset><worldbody>{}</worldbody></mujoco>",
            frag.asset,
            substitute(&frag.worldbody, &item)
        ))
    }

    /// Composes the full MJCF of a scene.
    pub fn compose(
        &self,
        robot_base_m: &Vector3<f64>,
        placed: &[Placed],
        quality: &VisualQuality,
        extra: &ExtraAssets,
    ) -> Result<String, SceneError> {
        self.compose_scaled(robot_base_m, placed, quality, extra, &BTreeMap::new())
    }

    /// [`AssetLibrary::compose`], with the instances named in `scales` scaled uniformly
    /// ([`scale_body_text`]).
    pub fn compose_scaled(
        &self,
        robot_base_m: &Vector3<f64>,
        placed: &[Placed],
        quality: &VisualQuality,
        extra: &ExtraAssets,
        scales: &BTreeMap<String, f64>,
    ) -> Result<String, SceneError> {
        let mut template = self.read("scene_base.xml")?;
        let mut assets = String::new();
        let mut bodies = String::new();
        let mut actuators = String::new();
        let mut contacts = String::new();
        let mut tendons = String::new();
        let mut equalities = String::new();
        // Asset sections are shared by kind: include each fragment's assets once.
        let mut seen: BTreeMap<&str, ()> = BTreeMap::new();
        let robot = Placed {
            name: "panda".to_string(),
            fragment: "robot/panda.xml".to_string(),
            pos_m: *robot_base_m,
            quat: UnitQuaternion::identity(),
        };
        for item in std::iter::once(&robot).chain(placed.iter()) {
            let frag = match (&self.robot, std::ptr::eq(item, &robot)) {
                (Some(r), true) => Fragment::parse(&r.fragment, &r.urdf)?,
                _ => self.fragment(&item.fragment)?,
            };
            if seen.insert(item.fragment.as_str(), ()).is_none() {
                assets.push_str(&frag.asset);
            }
            let subst = |s: &str| substitute(s, item);
            match scales.get(&item.name) {
                Some(&k) => {
                    let scaled = scale_body_text(&frag.worldbody, k).map_err(|what| {
                        SceneError::Fragment {
                            path: self.root.join(&item.fragment),
                            what,
                        }
                    })?;
                    bodies.push_str(&subst(&scaled));
                }
                None => bodies.push_str(&subst(&frag.worldbody)),
            }
            actuators.push_str(&subst(&frag.actuator));
            contacts.push_str(&subst(&frag.contact));
            tendons.push_str(&frag.tendon);
            equalities.push_str(&frag.equality);
        }
        assets.push_str(&extra.0);
        for (key, value) in [
            ("{offwidth}", quality.offscreen_px),
            ("{offheight}", quality.offscreen_px),
            ("{shadowsize}", quality.shadow_size),
            ("{offsamples}", quality.offsamples),
        ] {
            template = template.replace(key, &value.to_string());
        }
        for (marker, text) in [
            ("<!-- SAFECAST:ASSETS -->", &assets),
            ("<!-- SAFECAST:WORLDBODY -->", &bodies),
            ("<!-- SAFECAST:ACTUATORS -->", &actuators),
            ("<!-- SAFECAST:CONTACTS -->", &contacts),
            ("<!-- SAFECAST:TENDONS -->", &tendons),
            ("<!-- SAFECAST:EQUALITIES -->", &equalities),
        ] {
            if !template.contains(marker) {
                return Err(SceneError::Fragment {
                    path: self.root.join("scene_base.xml"),
                    what: format!("missing marker {marker}"),
                });
            }
            template = template.replace(marker, text);
        }
        Ok(template)
    }
}

/// Scales a fragment's body text uniformly by `k` about the body origin: every numeric `pos`,
/// `size` and `fromto` by `k`, `diaginertia` by `k²` (masses are kept). Placeholders such as
/// `{pos}` are left alone. Mesh geometry cannot be scaled here and is an error.
pub fn scale_body_text(text: &str, k: f64) -> Result<String, String> {
    if text.contains("type=\"mesh\"") || text.contains("mesh=\"") {
        return Err("holds mesh geometry, which cannot be scaled".into());
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    let attrs = [
        (" pos=\"", k),
        (" size=\"", k),
        (" fromto=\"", k),
        (" diaginertia=\"", k * k),
    ];
    loop {
        let next = attrs
            .iter()
            .filter_map(|(a, f)| rest.find(a).map(|i| (i, *a, *f)))
            .min_by_key(|(i, _, _)| *i);
        let Some((i, attr, factor)) = next else {
            out.push_str(rest);
            return Ok(out);
        };
        let start = i + attr.len();
        out.push_str(&rest[..start]);
        let Some(len) = rest[start..].find('"') else {
            out.push_str(&rest[start..]);
            return Ok(out);
        };
        let value = &rest[start..start + len];
        let numbers: Option<Vec<f64>> = value
            .split_whitespace()
            .map(|t| t.parse::<f64>().ok())
            .collect();
        match numbers {
            Some(v) if !v.is_empty() => {
                let scaled: Vec<String> = v.iter().map(|x| format!("{}", x * factor)).collect();
                out.push_str(&scaled.join(" "));
            }
            _ => out.push_str(value),
        }
        rest = &rest[start + len..];
    }
}

fn substitute(text: &str, item: &Placed) -> String {
    let q = item.quat.quaternion();
    let mut pos = String::new();
    let _ = write!(pos, "{} {} {}", item.pos_m.x, item.pos_m.y, item.pos_m.z);
    let mut quat = String::new();
    let _ = write!(quat, "{} {} {} {}", q.w, q.i, q.j, q.k);
    text.replace("{name}", &item.name)
        .replace("{pos}", &pos)
        .replace("{quat}", &quat)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaling_multiplies_numbers_and_keeps_placeholders() {
        let body = "<body name=\"{name}\" pos=\"{pos}\"><geom size=\"0.1 0.02\" \
                    pos=\"0 0 0.5\" mass=\"0.3\"/><site size=\"0.03\" pos=\"0 0 0.006\"/>\
                    <inertial pos=\"0 0 1\" mass=\"1\" diaginertia=\"1 2 3\"/></body>";
        let out = scale_body_text(body, 2.0).expect("scales");
        assert_eq!(
            out,
            "<body name=\"{name}\" pos=\"{pos}\"><geom size=\"0.2 0.04\" \
             pos=\"0 0 1\" mass=\"0.3\"/><site size=\"0.06\" pos=\"0 0 0.012\"/>\
             <inertial pos=\"0 0 2\" mass=\"1\" diaginertia=\"4 8 12\"/></body>"
        );
        assert!(scale_body_text("<geom type=\"mesh\" mesh=\"m\"/>", 1.1).is_err());
    }

    #[test]
    fn substitute_fills_placeholders() {
        let item = Placed {
            name: "bowl_1".into(),
            fragment: "objects/x.xml".into(),
            pos_m: Vector3::new(0.1, -0.2, 0.9),
            quat: UnitQuaternion::identity(),
        };
        let out = substitute(
            "<body name=\"{name}\" pos=\"{pos}\" quat=\"{quat}\">",
            &item,
        );
        assert_eq!(
            out,
            "<body name=\"bowl_1\" pos=\"0.1 -0.2 0.9\" quat=\"1 0 0 0\">"
        );
    }
}
