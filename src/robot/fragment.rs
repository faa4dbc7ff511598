//! Writes a checked URDF tree as the MJCF fragment scenes compose (`assets/README.md`), and
//! the [`ArmSpec`] that drives it.
//!
//! Each link becomes a body (`gravcomp="1"`) at its joint's origin; a revolute or continuous
//! joint becomes a hinge, a prismatic one a slide, a fixed one nothing (the child is welded).
//! Arm joints get the Panda fragment's armature (0.1) and damping (1), and a position
//! actuator: kp 4500 and kv 100 where the URDF's effort limit is at least 50 N·m, kp 2000
//! and kv 40 below, the force limited to the effort limit. Collision geometry is in class
//! `robot_col` (class `pad` on finger links) and group 3, so it is not drawn; visual
//! geometry in class `visual`. A pedestal cylinder under the base reaches the floor.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::UnitQuaternion;
use urdf_rs::{Geometry, JointType, Pose};

use super::urdf::{ArmChain, Tree, is_movable};
use super::{ArmSpec, GripperConfig, Robot, RobotConfig, RobotError};
use crate::mjcf;

/// Prefix of every element name the fragment declares.
pub const PREFIX: &str = "robot/";
/// Mesh formats MuJoCo reads.
const MESH_FORMATS: [&str; 2] = ["stl", "obj"];
/// Colour of visual geometry whose URDF gives none (the Panda fragment's white).
const DEFAULT_RGBA: [f64; 4] = [0.92, 0.92, 0.92, 1.0];
/// The wrist camera's pose in its link frame (the Panda fragment's, on `panda_hand`).
const CAMERA_POSE: &str = "pos=\"0.055 0 0.04\" quat=\"0 1 0 0\" fovy=\"75\"";

/// The bundled Panda fragment, whose hand is attached to arms without one.
fn panda_fragment_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robot/panda.xml")
}

fn fmt3(v: &[f64; 3]) -> String {
    format!("{} {} {}", v[0], v[1], v[2])
}

fn pose_attrs(pose: &Pose) -> String {
    let [r, p, y] = pose.rpy.0;
    let q = UnitQuaternion::from_euler_angles(r, p, y);
    let q = q.quaternion();
    format!(
        "pos=\"{}\" quat=\"{} {} {} {}\"",
        fmt3(&pose.xyz.0),
        q.w,
        q.i,
        q.j,
        q.k
    )
}

/// The MJCF being written.
struct Writer<'a, 'u> {
    tree: &'a Tree<'u>,
    chain: &'a ArmChain,
    cfg: &'a RobotConfig,
    urdf_dir: PathBuf,
    meshes: BTreeMap<(PathBuf, String), String>,
    warnings: Vec<String>,
    body: String,
    pad_named: bool,
}

impl Writer<'_, '_> {
    fn err(&self, element: String, message: String) -> RobotError {
        RobotError::Element {
            file: self.cfg.urdf.clone(),
            element,
            message,
        }
    }

    /// The file a URDF mesh path names: `package://NAME/rest` under the package root,
    /// `file://` absolute, anything else relative to the URDF.
    fn resolve(&self, link: &str, filename: &str) -> Result<PathBuf, RobotError> {
        let element = format!("link `{link}`");
        let path = if let Some(rest) = filename.strip_prefix("package://") {
            let root = self.cfg.package_path.as_ref().ok_or_else(|| {
                self.err(
                    element.clone(),
                    format!(
                        "mesh `{filename}` needs a package root (--robot-path or package_path)"
                    ),
                )
            })?;
            root.join(rest)
        } else if let Some(abs) = filename.strip_prefix("file://") {
            PathBuf::from(abs)
        } else {
            self.urdf_dir.join(filename)
        };
        if !path.is_file() {
            return Err(self.err(
                element,
                format!("mesh `{filename}` not found (looked at {})", path.display()),
            ));
        }
        Ok(path)
    }

    fn supported(path: &Path) -> bool {
        path.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| MESH_FORMATS.iter().any(|f| e.eq_ignore_ascii_case(f)))
    }

    /// The `type`/`size`/`mesh` attributes of a geometry; `None` for a mesh in a format
    /// MuJoCo does not read (the caller decides whether that is an error).
    fn shape(&mut self, link: &str, g: &Geometry) -> Result<Option<String>, RobotError> {
        Ok(Some(match g {
            Geometry::Box { size } => {
                let s = size.0;
                format!(
                    "type=\"box\" size=\"{} {} {}\"",
                    s[0] / 2.0,
                    s[1] / 2.0,
                    s[2] / 2.0
                )
            }
            Geometry::Cylinder { radius, length } => {
                format!("type=\"cylinder\" size=\"{radius} {}\"", length / 2.0)
            }
            Geometry::Capsule { radius, length } => {
                format!("type=\"capsule\" size=\"{radius} {}\"", length / 2.0)
            }
            Geometry::Sphere { radius } => format!("type=\"sphere\" size=\"{radius}\""),
            Geometry::Mesh { filename, scale } => {
                let path = self.resolve(link, filename)?;
                if !Self::supported(&path) {
                    return Ok(None);
                }
                let scale = fmt3(&scale.as_ref().map_or([1.0; 3], |s| s.0));
                let n = self.meshes.len();
                let name = self
                    .meshes
                    .entry((path, scale))
                    .or_insert_with(|| format!("{PREFIX}mesh{n}"))
                    .clone();
                format!("type=\"mesh\" mesh=\"{name}\"")
            }
        }))
    }

    fn link_geoms(&mut self, l: usize) -> Result<(), RobotError> {
        let tree = self.tree;
        let link = &tree.robot().links[l];
        let name = &link.name;
        let finger = self
            .chain
            .hand
            .as_ref()
            .is_some_and(|h| h.fingers.iter().any(|&j| tree.child_of(j) == l));
        let mut collisions = Vec::new();
        for (k, c) in link.collision.iter().enumerate() {
            let shape = self.shape(name, &c.geometry)?.ok_or_else(|| {
                self.err(
                    format!("link `{name}` collision {k}"),
                    "mesh format not supported (MuJoCo reads STL and OBJ)".into(),
                )
            })?;
            collisions.push((shape, pose_attrs(&c.origin)));
        }
        for (k, (shape, pose)) in collisions.iter().enumerate() {
            let (class, gname) = if finger && !self.pad_named {
                self.pad_named = true;
                ("pad", format!("{PREFIX}pad"))
            } else if finger {
                ("pad", format!("{PREFIX}{name}/col{k}"))
            } else {
                ("robot_col", format!("{PREFIX}{name}/col{k}"))
            };
            let _ = write!(
                self.body,
                "<geom name=\"{gname}\" class=\"{class}\" group=\"3\" {shape} {pose}/>"
            );
        }
        let mut fell_back = false;
        for v in &link.visual {
            let rgba = self.rgba(v);
            match self.shape(name, &v.geometry)? {
                Some(shape) => {
                    let _ = write!(
                        self.body,
                        "<geom class=\"visual\" {shape} {} rgba=\"{rgba}\"/>",
                        pose_attrs(&v.origin)
                    );
                }
                None if !fell_back => {
                    fell_back = true;
                    let file = match &v.geometry {
                        Geometry::Mesh { filename, .. } => filename.clone(),
                        _ => String::new(),
                    };
                    let msg = format!(
                        "link `{name}`: visual mesh `{file}` is in a format MuJoCo does not read; \
                         its collision geometry is drawn instead"
                    );
                    self.warnings.push(msg);
                    for (shape, pose) in &collisions {
                        let _ = write!(
                            self.body,
                            "<geom class=\"visual\" {shape} {pose} rgba=\"{rgba}\"/>"
                        );
                    }
                }
                None => {}
            }
        }
        Ok(())
    }

    fn rgba(&self, v: &urdf_rs::Visual) -> String {
        let named = |m: &urdf_rs::Material| {
            m.color.as_ref().map(|c| c.rgba.0).or_else(|| {
                self.tree
                    .robot()
                    .materials
                    .iter()
                    .find(|g| g.name == m.name)
                    .and_then(|g| g.color.as_ref().map(|c| c.rgba.0))
            })
        };
        let c = v.material.as_ref().and_then(named).unwrap_or(DEFAULT_RGBA);
        format!("{} {} {} {}", c[0], c[1], c[2], c[3])
    }

    /// The link's inertial, its tensor turned into the link frame (MJCF takes a full
    /// inertia only without an orientation).
    fn inertial(&mut self, l: usize) {
        let i = &self.tree.robot().links[l].inertial;
        if i.mass.value <= 0.0 {
            return;
        }
        let t = &i.inertia;
        let local = nalgebra::Matrix3::new(
            t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
        );
        let [r, p, y] = i.origin.rpy.0;
        let rot = *UnitQuaternion::from_euler_angles(r, p, y)
            .to_rotation_matrix()
            .matrix();
        let m = rot * local * rot.transpose();
        let _ = write!(
            self.body,
            "<inertial pos=\"{}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
            fmt3(&i.origin.xyz.0),
            i.mass.value,
            m[(0, 0)],
            m[(1, 1)],
            m[(2, 2)],
            m[(0, 1)],
            m[(0, 2)],
            m[(1, 2)]
        );
    }

    fn joint(&mut self, j: usize) {
        let joint = &self.tree.robot().joints[j];
        let kind = match joint.joint_type {
            JointType::Prismatic => "slide",
            _ => "hinge",
        };
        let a = joint.axis.xyz.0;
        let range = limits(joint).map_or(String::new(), |(lo, hi)| format!(" range=\"{lo} {hi}\""));
        let finger = self
            .chain
            .hand
            .as_ref()
            .is_some_and(|h| h.fingers.contains(&j));
        let dynamics = if finger {
            "armature=\"0.002\" damping=\"150\" solreflimit=\"0.002 1\" solimplimit=\"0.95 0.99 0.001\""
        } else {
            "armature=\"0.1\" damping=\"1\""
        };
        let _ = write!(
            self.body,
            "<joint name=\"{PREFIX}{}\" type=\"{kind}\" axis=\"{}\"{range} {dynamics}/>",
            joint.name,
            fmt3(&a)
        );
    }

    /// Writes link `l` and what hangs below it.
    fn link(&mut self, l: usize, parent_joint: Option<usize>) -> Result<(), RobotError> {
        let tree = self.tree;
        let name = tree.link_name(l);
        match parent_joint {
            None => {
                let pos = self
                    .cfg
                    .base_pos_m
                    .map_or("{pos}".to_string(), |p| fmt3(&p));
                let [r, p, y] = self.cfg.base_rpy_rad.unwrap_or([0.0; 3]);
                let q = *UnitQuaternion::from_euler_angles(r, p, y).quaternion();
                let base_z = self.cfg.base_pos_m.map_or(super::ROBOT_BASE_M[2], |p| p[2]);
                let _ = write!(
                    self.body,
                    "<body name=\"{PREFIX}{name}\" pos=\"{pos}\" quat=\"{} {} {} {}\" gravcomp=\"1\">\
                     <geom name=\"{PREFIX}pedestal\" type=\"cylinder\" size=\"0.09 {h}\" pos=\"0 0 -{h}\" \
                     rgba=\"0.25 0.25 0.27 1\" class=\"robot_col\"/>",
                    q.w,
                    q.i,
                    q.j,
                    q.k,
                    h = base_z / 2.0
                );
            }
            Some(j) => {
                let origin = pose_attrs(&tree.robot().joints[j].origin);
                let _ = write!(
                    self.body,
                    "<body name=\"{PREFIX}{name}\" {origin} gravcomp=\"1\">"
                );
                if is_movable(&tree.robot().joints[j].joint_type) {
                    self.joint(j);
                }
            }
        }
        self.inertial(l);
        self.link_geoms(l)?;
        self.sites_and_camera(l);
        let panda_hand = matches!(self.cfg.gripper, GripperConfig::PandaHand { .. });
        if panda_hand && l == self.chain.ee_link {
            self.panda_hand()?;
        } else {
            for &j in &tree.child_joints[l] {
                self.link(tree.child_of(j), Some(j))?;
            }
        }
        self.body.push_str("</body>");
        Ok(())
    }

    fn sites_and_camera(&mut self, l: usize) {
        let Some(hand) = &self.chain.hand else {
            return;
        };
        if l == hand.tcp_link {
            let _ = write!(
                self.body,
                "<site name=\"{PREFIX}grip_site\" pos=\"0 0 0\" size=\"0.004\" rgba=\"1 0 0 0.5\" group=\"3\"/>"
            );
        }
        if l == hand.camera_link {
            let _ = write!(self.body, "<camera name=\"eye_in_hand\" {CAMERA_POSE}/>");
        }
    }

    /// Our Panda hand (with its camera and tool site) at the flange.
    fn panda_hand(&mut self) -> Result<(), RobotError> {
        let GripperConfig::PandaHand {
            mount_pos_m,
            mount_rpy_rad,
        } = &self.cfg.gripper
        else {
            return Ok(());
        };
        let (text, path) = read_panda()?;
        let hand = mjcf::element(&text, "body", "name=\"panda_hand\"", 0)
            .ok_or_else(|| panda_err(&path, "no body `panda_hand`"))?;
        let head_end = hand.find('>').map_or(0, |i| i + 1);
        let [r, p, y] = *mount_rpy_rad;
        let q = *UnitQuaternion::from_euler_angles(r, p, y).quaternion();
        let head = mjcf::set_attr(&hand[..head_end], "pos", &fmt3(mount_pos_m));
        let head = mjcf::set_attr(&head, "quat", &format!("{} {} {} {}", q.w, q.i, q.j, q.k));
        self.body.push_str(&head);
        self.body.push_str(&hand[head_end..]);
        Ok(())
    }
}

fn panda_err(path: &Path, what: &str) -> RobotError {
    RobotError::Element {
        file: path.to_path_buf(),
        element: "panda hand".into(),
        message: what.into(),
    }
}

fn read_panda() -> Result<(String, PathBuf), RobotError> {
    let path = panda_fragment_path();
    let text = std::fs::read_to_string(&path).map_err(|source| RobotError::Io {
        path: path.clone(),
        source,
    })?;
    Ok((text, path))
}

/// The gripper's MJCF sections and the names the arm spec finds it by.
struct GripperParts {
    assets: String,
    tendon: String,
    equality: String,
    actuator: String,
    fingers: [String; 2],
    actuator_name: String,
    tool_site: String,
    open_m: f64,
}

fn gripper_sections(tree: &Tree<'_>, chain: &ArmChain) -> Result<GripperParts, RobotError> {
    match &chain.hand {
        None => {
            let (text, path) = read_panda()?;
            let section = |tag: &str| {
                mjcf::section(&text, tag).ok_or_else(|| panda_err(&path, &format!("no <{tag}>")))
            };
            let actuator = section("actuator")?;
            let general = mjcf::element(&actuator, "general", "name=\"panda_gripper\"", 0)
                .ok_or_else(|| panda_err(&path, "no actuator `panda_gripper`"))?;
            let spec = crate::sim::ArmSpec::panda();
            Ok(GripperParts {
                assets: section("asset")?,
                tendon: section("tendon")?,
                equality: section("equality")?,
                actuator: general.to_string(),
                fingers: spec.fingers,
                actuator_name: spec.gripper_actuator,
                tool_site: spec.tool_site,
                open_m: spec.finger_open_m,
            })
        }
        Some(hand) => {
            let [a, b] = hand
                .fingers
                .map(|j| format!("{PREFIX}{}", tree.joint_name(j)));
            let open_m = tree.robot().joints[hand.fingers[0]].limit.upper;
            let tendon = format!(
                "<fixed name=\"{PREFIX}split\"><joint joint=\"{a}\" coef=\"0.5\"/>\
                 <joint joint=\"{b}\" coef=\"0.5\"/></fixed>"
            );
            let equality = format!(
                "<joint name=\"{PREFIX}finger_couple\" joint1=\"{a}\" joint2=\"{b}\" \
                 solref=\"0.005 1\" solimp=\"0.95 0.99 0.001\"/>"
            );
            // The Panda's gripper law for an opening of `open_m`: the mean opening is driven
            // to 1.25·ctrl − open_m/4 with 6000 N/m, so ctrl 0 squeezes with the full force.
            let actuator = format!(
                "<general name=\"{PREFIX}gripper\" tendon=\"{PREFIX}split\" ctrlrange=\"0 {open_m}\" \
                 forcerange=\"-70 70\" gainprm=\"7500\" biastype=\"affine\" biasprm=\"{} -6000 -100\"/>",
                -1500.0 * open_m
            );
            Ok(GripperParts {
                assets: String::new(),
                tendon,
                equality,
                actuator,
                fingers: [a, b],
                actuator_name: format!("{PREFIX}gripper"),
                tool_site: format!("{PREFIX}grip_site"),
                open_m,
            })
        }
    }
}

/// A joint's range, when the URDF limits it (a continuous joint, or missing or empty limits,
/// leaves it unlimited).
fn limits(joint: &urdf_rs::Joint) -> Option<(f64, f64)> {
    let l = &joint.limit;
    (joint.joint_type != JointType::Continuous
        && l.lower.is_finite()
        && l.upper.is_finite()
        && l.upper > l.lower)
        .then_some((l.lower, l.upper))
}

fn arm_actuators(tree: &Tree<'_>, chain: &ArmChain) -> (String, Vec<String>) {
    let mut text = String::new();
    let mut names = Vec::new();
    for &j in &chain.arm_joints {
        let joint = &tree.robot().joints[j];
        let name = format!("{PREFIX}{}/act", joint.name);
        let effort = joint.limit.effort;
        let (kp, kv) = if effort >= 50.0 {
            (4500, 100)
        } else {
            (2000, 40)
        };
        let force = if effort.is_finite() && effort > 0.0 {
            format!(" forcerange=\"-{effort} {effort}\"")
        } else {
            String::new()
        };
        let ctrl = limits(joint).map_or(String::new(), |(lo, hi)| {
            format!(" ctrlrange=\"{lo} {hi}\"")
        });
        let _ = write!(
            text,
            "<position name=\"{name}\" joint=\"{PREFIX}{}\" kp=\"{kp}\" kv=\"{kv}\"{force}{ctrl}/>",
            joint.name
        );
        names.push(name);
    }
    (text, names)
}

/// Writes the fragment and the arm spec of a checked tree.
pub fn write(tree: &Tree<'_>, chain: &ArmChain, cfg: &RobotConfig) -> Result<Robot, RobotError> {
    let mut w = Writer {
        tree,
        chain,
        cfg,
        urdf_dir: cfg.urdf.parent().unwrap_or(Path::new(".")).to_path_buf(),
        meshes: BTreeMap::new(),
        warnings: Vec::new(),
        body: String::new(),
        pad_named: false,
    };
    w.link(tree.root, None)?;
    if !w.warnings.is_empty() {
        tracing::warn!(
            "{}: {} visual mesh(es) in a format MuJoCo does not read (e.g. COLLADA .dae); \
             their links draw the collision geometry instead: {}",
            cfg.urdf.display(),
            w.warnings.len(),
            w.warnings
                .iter()
                .filter_map(|m| m.split('`').nth(1))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let GripperParts {
        assets: hand_assets,
        tendon,
        equality,
        actuator: gripper,
        fingers,
        actuator_name: gripper_actuator,
        tool_site,
        open_m,
    } = gripper_sections(tree, chain)?;
    let (arm_act, actuators) = arm_actuators(tree, chain);
    let mut assets = hand_assets;
    let mut meshes: Vec<(String, PathBuf, String)> = w
        .meshes
        .iter()
        .map(|((p, s), n)| (n.clone(), p.clone(), s.clone()))
        .collect();
    meshes.sort_by_key(|(n, _, _)| n[PREFIX.len() + 4..].parse::<usize>().unwrap_or(0));
    for (name, path, scale) in &meshes {
        let _ = write!(
            assets,
            "<mesh name=\"{name}\" file=\"{}\" scale=\"{scale}\"/>",
            path.display()
        );
    }
    let fragment = format!(
        "<mujoco model=\"{}\"><asset>{assets}</asset><worldbody>{}</worldbody>\
         <tendon>{tendon}</tendon><equality>{equality}</equality>\
         <actuator>{arm_act}{gripper}</actuator></mujoco>",
        tree.robot().name,
        w.body
    );
    let arm = ArmSpec {
        joints: chain
            .arm_joints
            .iter()
            .map(|&j| format!("{PREFIX}{}", tree.joint_name(j)))
            .collect(),
        actuators,
        fingers,
        gripper_actuator,
        tool_site,
        finger_open_m: open_m,
        home_qpos: chain.home_qpos.clone(),
        control: crate::sim::ArmControl::JointPosition,
    };
    Ok(Robot {
        name: tree.robot().name.clone(),
        urdf: cfg.urdf.clone(),
        fragment,
        arm,
        home_search: cfg.home_search,
        meshes: meshes.into_iter().map(|(_, p, _)| p).collect(),
        warnings: w.warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes `urdf` (and empty mesh files named in `files`) into a fresh directory, which is
    /// removed when the returned guard drops.
    fn setup(name: &str, urdf: &str, files: &[&str]) -> (tempfile::TempDir, PathBuf) {
        let tmp = tempfile::Builder::new()
            .prefix(&format!("safecast-fragment-{name}-"))
            .tempdir()
            .unwrap();
        let dir = tmp.path();
        std::fs::create_dir_all(dir.join("meshes")).unwrap();
        for f in files {
            std::fs::write(dir.join("meshes").join(f), b"solid x\nendsolid x\n").unwrap();
        }
        let path = dir.join("arm.urdf");
        std::fs::write(&path, urdf).unwrap();
        (tmp, path)
    }

    fn arm(link1: &str) -> String {
        format!(
            "<robot name=\"toy\"><link name=\"base\"><inertial><mass value=\"2\"/>\
             <origin xyz=\"0 0 0.1\" rpy=\"0 0 0\"/>\
             <inertia ixx=\"0.1\" ixy=\"0\" ixz=\"0\" iyy=\"0.1\" iyz=\"0\" izz=\"0.1\"/></inertial></link>\
             <link name=\"l1\">{link1}<inertial><mass value=\"1\"/><origin xyz=\"0 0 0\" rpy=\"0 0 1.5707963267948966\"/>\
             <inertia ixx=\"0.01\" ixy=\"0\" ixz=\"0\" iyy=\"0.02\" iyz=\"0\" izz=\"0.03\"/></inertial></link>\
             <joint name=\"j1\" type=\"revolute\"><origin xyz=\"0 0 0.3\" rpy=\"0 0 0\"/>\
             <parent link=\"base\"/><child link=\"l1\"/><axis xyz=\"0 0 1\"/>\
             <limit lower=\"-2\" upper=\"2\" effort=\"80\" velocity=\"1\"/></joint></robot>"
        )
    }

    fn convert(path: &Path) -> Result<Robot, RobotError> {
        let cfg = RobotConfig {
            home_qpos: Some(vec![0.0]),
            home_search: false,
            ..RobotConfig::for_urdf(path)
        };
        super::super::from_config(&cfg, path)
    }

    #[test]
    fn links_joints_inertials_and_actuators_are_written() {
        let (_tmp, path) = setup(
            "ok",
            &arm(
                "<collision><geometry><box size=\"0.1 0.2 0.3\"/></geometry></collision>\
                  <visual><geometry><mesh filename=\"meshes/l1.stl\" scale=\"2 2 2\"/></geometry></visual>",
            ),
            &["l1.stl"],
        );
        let robot = convert(&path).unwrap();
        let f = &robot.fragment;
        assert!(f.contains("<body name=\"robot/l1\" pos=\"0 0 0.3\""), "{f}");
        assert!(
            f.contains("<joint name=\"robot/j1\" type=\"hinge\" axis=\"0 0 1\" range=\"-2 2\""),
            "{f}"
        );
        // Half sizes of the box; the mesh with its scale.
        assert!(f.contains("type=\"box\" size=\"0.05 0.1 0.15\""), "{f}");
        assert!(f.contains("scale=\"2 2 2\""), "{f}");
        // The inertia turned by 90° about z: ixx and iyy swap.
        assert!(f.contains("mass=\"1\" fullinertia=\"0.02"), "{f}");
        // Effort 80 ≥ 50: the strong gains, the force limited to the effort.
        assert!(
            f.contains("kp=\"4500\" kv=\"100\" forcerange=\"-80 80\" ctrlrange=\"-2 2\""),
            "{f}"
        );
        assert_eq!(robot.arm.joints, ["robot/j1"]);
        assert!(robot.warnings.is_empty());
    }

    #[test]
    fn a_dae_visual_falls_back_to_the_collision_geometry_with_a_warning() {
        let (_tmp, path) = setup(
            "dae",
            &arm(
                "<collision><geometry><mesh filename=\"meshes/l1.stl\"/></geometry></collision>\
                  <visual><geometry><mesh filename=\"meshes/l1.dae\"/></geometry></visual>",
            ),
            &["l1.stl", "l1.dae"],
        );
        let robot = convert(&path).unwrap();
        assert_eq!(robot.warnings.len(), 1);
        assert!(robot.warnings[0].contains("link `l1`") && robot.warnings[0].contains("l1.dae"));
        assert!(
            robot
                .fragment
                .contains("<geom class=\"visual\" type=\"mesh\" mesh=\"robot/mesh0\"")
        );
    }

    #[test]
    fn a_dae_collision_mesh_and_a_missing_mesh_are_errors_naming_the_link() {
        let (_tmp, path) = setup(
            "daecol",
            &arm("<collision><geometry><mesh filename=\"meshes/l1.dae\"/></geometry></collision>"),
            &["l1.dae"],
        );
        let e = convert(&path).unwrap_err().to_string();
        assert!(
            e.contains("arm.urdf: link `l1` collision 0: mesh format not supported"),
            "{e}"
        );
        let (_tmp, path) = setup(
            "missing",
            &arm(
                "<collision><geometry><mesh filename=\"meshes/gone.stl\"/></geometry></collision>",
            ),
            &[],
        );
        let e = convert(&path).unwrap_err().to_string();
        assert!(
            e.contains("arm.urdf: link `l1`: mesh `meshes/gone.stl` not found"),
            "{e}"
        );
        let (_tmp, path) = setup(
            "package",
            &arm(
                "<collision><geometry><mesh filename=\"package://p/m.stl\"/></geometry></collision>",
            ),
            &[],
        );
        let e = convert(&path).unwrap_err().to_string();
        assert!(e.contains("needs a package root"), "{e}");
    }
}
