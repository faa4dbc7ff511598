//! The URDF's kinematic tree, checked: every joint's links declared, one root, no link with
//! two parents, no cycle; then the arm chain from the root to the flange and the gripper's
//! joints, checked against the robot config.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use urdf_rs::JointType;

use super::{GripperConfig, RobotConfig, RobotError};
use crate::sim::controller::MAX_ARM_DOF;

/// The link tree of a parsed URDF (indices into its `links` and `joints`).
#[derive(Debug, Clone)]
pub struct Tree<'u> {
    robot: &'u urdf_rs::Robot,
    file: PathBuf,
    by_name: BTreeMap<&'u str, usize>,
    /// The joint whose child each link is.
    pub parent_joint: Vec<Option<usize>>,
    /// The joints whose parent each link is.
    pub child_joints: Vec<Vec<usize>>,
    /// The root link.
    pub root: usize,
}

/// The arm chain and the gripper's parts, as indices.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmChain {
    /// The flange link.
    pub ee_link: usize,
    /// Movable joints from the root to the flange.
    pub arm_joints: Vec<usize>,
    /// For the URDF's own hand: its finger joints, tool link and camera link.
    pub hand: Option<UrdfHand>,
    /// The start pose (or the search seed), one value per arm joint.
    pub home_qpos: Vec<f64>,
}

/// The URDF's own two-finger hand.
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfHand {
    /// The two finger joints.
    pub fingers: [usize; 2],
    /// The tool centre link.
    pub tcp_link: usize,
    /// The wrist camera's link.
    pub camera_link: usize,
}

/// Whether a joint type moves and is one safecast drives.
pub fn is_movable(t: &JointType) -> bool {
    matches!(
        t,
        JointType::Revolute | JointType::Continuous | JointType::Prismatic
    )
}

impl<'u> Tree<'u> {
    /// Builds and checks the tree of `robot`, read from `file`.
    pub fn new(robot: &'u urdf_rs::Robot, file: &Path) -> Result<Self, RobotError> {
        let err = |element: String, message: String| RobotError::Element {
            file: file.to_path_buf(),
            element,
            message,
        };
        let mut by_name = BTreeMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if by_name.insert(link.name.as_str(), i).is_some() {
                return Err(err(
                    format!("link `{}`", link.name),
                    "declared twice".into(),
                ));
            }
        }
        if robot.links.is_empty() {
            return Err(err("robot".into(), "declares no link".into()));
        }
        let n = robot.links.len();
        let mut parent_joint: Vec<Option<usize>> = vec![None; n];
        let mut child_joints = vec![Vec::new(); n];
        for (j, joint) in robot.joints.iter().enumerate() {
            let element = format!("joint `{}`", joint.name);
            let lookup = |role: &str, name: &str| {
                by_name.get(name).copied().ok_or_else(|| {
                    err(
                        element.clone(),
                        format!("its {role} link `{name}` is not declared"),
                    )
                })
            };
            let parent = lookup("parent", &joint.parent.link)?;
            let child = lookup("child", &joint.child.link)?;
            if let Some(other) = parent_joint[child] {
                return Err(err(
                    format!("link `{}`", joint.child.link),
                    format!(
                        "is the child of both joint `{}` and joint `{}`: the joints do not form a tree",
                        robot.joints[other].name, joint.name
                    ),
                ));
            }
            parent_joint[child] = Some(j);
            child_joints[parent].push(j);
        }
        let roots: Vec<usize> = (0..n).filter(|&i| parent_joint[i].is_none()).collect();
        let root = match roots.as_slice() {
            [r] => *r,
            [] => {
                return Err(err(
                    "robot".into(),
                    "every link is some joint's child: the joints form a cycle".into(),
                ));
            }
            many => {
                let names: Vec<&str> = many.iter().map(|&i| robot.links[i].name.as_str()).collect();
                return Err(err(
                    "robot".into(),
                    format!("more than one root link ({})", names.join(", ")),
                ));
            }
        };
        let tree = Tree {
            robot,
            file: file.to_path_buf(),
            by_name,
            parent_joint,
            child_joints,
            root,
        };
        tree.check_reachable()?;
        Ok(tree)
    }

    /// Every link must hang from the root; the rest form a cycle among themselves.
    fn check_reachable(&self) -> Result<(), RobotError> {
        let mut seen = vec![false; self.robot.links.len()];
        let mut stack = vec![self.root];
        while let Some(l) = stack.pop() {
            seen[l] = true;
            for &j in &self.child_joints[l] {
                stack.push(self.child_of(j));
            }
        }
        match seen.iter().position(|s| !s) {
            None => Ok(()),
            Some(l) => {
                // Walk up the parents of an unreached link until a link repeats.
                let mut path = vec![l];
                let mut at = l;
                while let Some(j) = self.parent_joint[at] {
                    at = self.parent_of(j);
                    if let Some(k) = path.iter().position(|&p| p == at) {
                        path.drain(..k);
                        break;
                    }
                    path.push(at);
                }
                let names: Vec<&str> = path.iter().rev().map(|&i| self.link_name(i)).collect();
                let joint = self.parent_joint[l].map_or("?", |j| self.joint_name(j));
                Err(RobotError::Element {
                    file: self.file.clone(),
                    element: format!("joint `{joint}`"),
                    message: format!(
                        "the joints form a cycle through links {} (not reached from the root `{}`)",
                        names.join(" -> "),
                        self.link_name(self.root)
                    ),
                })
            }
        }
    }

    /// The parsed URDF.
    pub fn robot(&self) -> &'u urdf_rs::Robot {
        self.robot
    }

    /// Index of a link by name.
    pub fn link(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    /// A link's name.
    pub fn link_name(&self, link: usize) -> &'u str {
        &self.robot.links[link].name
    }

    /// A joint's name.
    pub fn joint_name(&self, joint: usize) -> &'u str {
        &self.robot.joints[joint].name
    }

    /// A joint's child link.
    pub fn child_of(&self, joint: usize) -> usize {
        self.by_name[self.robot.joints[joint].child.link.as_str()]
    }

    /// A joint's parent link.
    pub fn parent_of(&self, joint: usize) -> usize {
        self.by_name[self.robot.joints[joint].parent.link.as_str()]
    }

    /// Joints from the root down to `link`, root first.
    pub fn path_to(&self, link: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut at = link;
        while let Some(j) = self.parent_joint[at] {
            out.push(j);
            at = self.parent_of(j);
        }
        out.reverse();
        out
    }

    /// Whether `link` is `ancestor` or below it.
    pub fn is_under(&self, link: usize, ancestor: usize) -> bool {
        link == ancestor
            || self
                .path_to(link)
                .iter()
                .any(|&j| self.parent_of(j) == ancestor)
    }

    /// The default flange: the child of the last rotating joint on the longest chain of
    /// rotating joints from the root.
    fn default_ee(&self) -> Option<usize> {
        (0..self.robot.links.len())
            .filter(|&l| {
                self.parent_joint[l].is_some_and(|j| {
                    matches!(
                        self.robot.joints[j].joint_type,
                        JointType::Revolute | JointType::Continuous
                    )
                })
            })
            .map(|l| {
                let n = self
                    .path_to(l)
                    .iter()
                    .filter(|&&j| is_movable(&self.robot.joints[j].joint_type))
                    .count();
                (n, std::cmp::Reverse(l), l)
            })
            .max()
            .map(|(_, _, l)| l)
    }

    /// The arm chain and gripper parts `cfg` asks for, checked against the tree. Config
    /// errors name `origin` (the robot TOML) and the field.
    pub fn arm_chain(&self, cfg: &RobotConfig, origin: &Path) -> Result<ArmChain, RobotError> {
        let cfg_err = |field: &str, message: String| RobotError::Element {
            file: origin.to_path_buf(),
            element: format!("robot.{field}"),
            message,
        };
        let ee_link = match &cfg.ee_link {
            Some(name) => self.link(name).ok_or_else(|| {
                cfg_err(
                    "ee_link",
                    format!(
                        "no link `{name}` in {} (links: {})",
                        self.file.display(),
                        self.link_names()
                    ),
                )
            })?,
            None => self.default_ee().ok_or_else(|| {
                cfg_err(
                    "ee_link",
                    "the URDF has no rotating joint to end an arm at".into(),
                )
            })?,
        };
        let arm_joints: Vec<usize> = self
            .path_to(ee_link)
            .into_iter()
            .filter(|&j| self.robot.joints[j].joint_type != JointType::Fixed)
            .collect();
        for &j in &arm_joints {
            if !is_movable(&self.robot.joints[j].joint_type) {
                return Err(self.joint_err(
                    j,
                    "has a type safecast cannot drive (floating, planar or spherical)",
                ));
            }
        }
        if arm_joints.is_empty() || arm_joints.len() > MAX_ARM_DOF {
            return Err(cfg_err(
                "ee_link",
                format!(
                    "`{}` is reached through {} movable joints; an arm needs 1 to {MAX_ARM_DOF}",
                    self.link_name(ee_link),
                    arm_joints.len()
                ),
            ));
        }
        let hand = match &cfg.gripper {
            GripperConfig::PandaHand { .. } => None,
            GripperConfig::Urdf {
                fingers,
                tcp_link,
                camera_link,
            } => {
                Some(self.urdf_hand(ee_link, fingers, tcp_link, camera_link.as_deref(), origin)?)
            }
        };
        self.check_other_joints(ee_link, &arm_joints, hand.as_ref())?;
        let home_qpos = match &cfg.home_qpos {
            Some(q) if q.len() != arm_joints.len() => {
                let names: Vec<&str> = arm_joints.iter().map(|&j| self.joint_name(j)).collect();
                return Err(cfg_err(
                    "home_qpos",
                    format!(
                        "has {} values but the arm has {} joints ({})",
                        q.len(),
                        arm_joints.len(),
                        names.join(", ")
                    ),
                ));
            }
            Some(q) => q.clone(),
            None if cfg.home_search => vec![0.0; arm_joints.len()],
            None => {
                return Err(cfg_err(
                    "home_qpos",
                    "is required unless home_search = true".into(),
                ));
            }
        };
        if let Some(i) = home_qpos.iter().position(|v| !v.is_finite()) {
            return Err(cfg_err("home_qpos", format!("value {i} is not finite")));
        }
        Ok(ArmChain {
            ee_link,
            arm_joints,
            hand,
            home_qpos,
        })
    }

    fn urdf_hand(
        &self,
        ee_link: usize,
        fingers: &[String; 2],
        tcp_link: &str,
        camera_link: Option<&str>,
        origin: &Path,
    ) -> Result<UrdfHand, RobotError> {
        let cfg_err = |field: &str, message: String| RobotError::Element {
            file: origin.to_path_buf(),
            element: format!("robot.gripper.{field}"),
            message,
        };
        let below = |field: &str, name: &str| -> Result<usize, RobotError> {
            let l = self
                .link(name)
                .ok_or_else(|| cfg_err(field, format!("no link `{name}` in the URDF")))?;
            if !self.is_under(l, ee_link) {
                return Err(cfg_err(
                    field,
                    format!(
                        "link `{name}` is not below the flange `{}`",
                        self.link_name(ee_link)
                    ),
                ));
            }
            Ok(l)
        };
        let mut idx = [0usize; 2];
        for (slot, name) in idx.iter_mut().zip(fingers) {
            let j = self
                .robot
                .joints
                .iter()
                .position(|j| &j.name == name)
                .ok_or_else(|| cfg_err("fingers", format!("no joint `{name}` in the URDF")))?;
            if self.robot.joints[j].joint_type != JointType::Prismatic {
                return Err(cfg_err(
                    "fingers",
                    format!("joint `{name}` is not prismatic: a finger must slide"),
                ));
            }
            below("fingers", &self.robot.joints[j].child.link)?;
            *slot = j;
        }
        let (a, b) = (
            &self.robot.joints[idx[0]].limit,
            &self.robot.joints[idx[1]].limit,
        );
        if !(a.upper.is_finite() && a.upper > a.lower) || (a.upper - b.upper).abs() > 1e-6 {
            return Err(cfg_err(
                "fingers",
                format!(
                    "the fingers need the same finite opening (upper limits {} and {})",
                    a.upper, b.upper
                ),
            ));
        }
        let camera = match camera_link {
            Some(c) => below("camera_link", c)?,
            None => self.parent_of(idx[0]),
        };
        Ok(UrdfHand {
            fingers: idx,
            tcp_link: below("tcp_link", tcp_link)?,
            camera_link: camera,
        })
    }

    /// Movable joints off the arm chain: below the flange only the URDF hand's fingers may
    /// move (with our Panda hand the links below the flange are dropped); elsewhere none.
    fn check_other_joints(
        &self,
        ee_link: usize,
        arm: &[usize],
        hand: Option<&UrdfHand>,
    ) -> Result<(), RobotError> {
        for (j, joint) in self.robot.joints.iter().enumerate() {
            if joint.joint_type == JointType::Fixed || arm.contains(&j) {
                continue;
            }
            let below = self.is_under(self.child_of(j), ee_link);
            let finger = hand.is_some_and(|h| h.fingers.contains(&j));
            match (below, hand.is_some(), finger) {
                (true, false, _) | (true, true, true) => {}
                (true, true, false) => {
                    return Err(self.joint_err(
                        j,
                        "moves below the flange but is not one of the gripper's two fingers",
                    ));
                }
                (false, _, _) => {
                    return Err(self.joint_err(
                        j,
                        "moves but is not on the chain from the root to the flange",
                    ));
                }
            }
        }
        Ok(())
    }

    fn joint_err(&self, j: usize, message: &str) -> RobotError {
        RobotError::Element {
            file: self.file.clone(),
            element: format!("joint `{}`", self.joint_name(j)),
            message: message.to_string(),
        }
    }

    fn link_names(&self) -> String {
        let names: Vec<&str> = self.robot.links.iter().map(|l| l.name.as_str()).collect();
        names.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-joint arm: base → (j1) → l1 → (j2) → l2, plus whatever `extra` adds.
    fn urdf(extra: &str) -> String {
        format!(
            "<robot name=\"toy\">\
             <link name=\"base\"/><link name=\"l1\"/><link name=\"l2\"/>\
             <joint name=\"j1\" type=\"revolute\"><parent link=\"base\"/><child link=\"l1\"/>\
             <axis xyz=\"0 0 1\"/><limit lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"1\"/></joint>\
             <joint name=\"j2\" type=\"revolute\"><parent link=\"l1\"/><child link=\"l2\"/>\
             <axis xyz=\"0 1 0\"/><limit lower=\"-1\" upper=\"1\" effort=\"10\" velocity=\"1\"/></joint>\
             {extra}</robot>"
        )
    }

    fn tree_err(text: &str) -> String {
        let robot = urdf_rs::read_from_string(text).unwrap();
        Tree::new(&robot, Path::new("toy.urdf"))
            .unwrap_err()
            .to_string()
    }

    fn cfg() -> RobotConfig {
        RobotConfig {
            home_qpos: Some(vec![0.0, 0.0]),
            ..RobotConfig::for_urdf(Path::new("toy.urdf"))
        }
    }

    #[test]
    fn the_arm_chain_runs_from_the_root_to_the_flange() {
        let robot = urdf_rs::read_from_string(&urdf("")).unwrap();
        let tree = Tree::new(&robot, Path::new("toy.urdf")).unwrap();
        assert_eq!(tree.link_name(tree.root), "base");
        let chain = tree.arm_chain(&cfg(), Path::new("toy.toml")).unwrap();
        assert_eq!(tree.link_name(chain.ee_link), "l2");
        let names: Vec<&str> = chain
            .arm_joints
            .iter()
            .map(|&j| tree.joint_name(j))
            .collect();
        assert_eq!(names, ["j1", "j2"]);
    }

    #[test]
    fn a_joint_naming_a_missing_link_is_named() {
        let e = tree_err(&urdf(
            "<joint name=\"j3\" type=\"fixed\"><parent link=\"l2\"/><child link=\"ghost\"/></joint>",
        ));
        assert!(e.starts_with("toy.urdf: joint `j3`"), "{e}");
        assert!(e.contains("child link `ghost` is not declared"), "{e}");
    }

    #[test]
    fn a_joint_cycle_is_named() {
        // l3 ↔ l4 hang from each other and from nothing else.
        let e = tree_err(&urdf(
            "<link name=\"l3\"/><link name=\"l4\"/>\
             <joint name=\"a\" type=\"fixed\"><parent link=\"l3\"/><child link=\"l4\"/></joint>\
             <joint name=\"b\" type=\"fixed\"><parent link=\"l4\"/><child link=\"l3\"/></joint>",
        ));
        assert!(e.contains("cycle"), "{e}");
        assert!(e.contains("l3") && e.contains("l4"), "{e}");
    }

    #[test]
    fn a_link_with_two_parents_is_named() {
        let e = tree_err(&urdf(
            "<joint name=\"j9\" type=\"fixed\"><parent link=\"base\"/><child link=\"l2\"/></joint>",
        ));
        assert!(
            e.contains("link `l2`") && e.contains("j2") && e.contains("j9"),
            "{e}"
        );
    }

    #[test]
    fn config_errors_name_the_field() {
        let robot = urdf_rs::read_from_string(&urdf("")).unwrap();
        let tree = Tree::new(&robot, Path::new("toy.urdf")).unwrap();
        let origin = Path::new("toy.toml");
        let unknown = RobotConfig {
            ee_link: Some("tool9".into()),
            ..cfg()
        };
        let e = tree.arm_chain(&unknown, origin).unwrap_err().to_string();
        assert!(
            e.starts_with("toy.toml: robot.ee_link: no link `tool9`"),
            "{e}"
        );
        let short = RobotConfig {
            home_qpos: Some(vec![0.0; 3]),
            home_search: false,
            ..cfg()
        };
        let e = tree.arm_chain(&short, origin).unwrap_err().to_string();
        assert!(
            e.contains("robot.home_qpos: has 3 values but the arm has 2 joints (j1, j2)"),
            "{e}"
        );
        let fingers = RobotConfig {
            gripper: GripperConfig::Urdf {
                fingers: ["j1".into(), "nope".into()],
                tcp_link: "l2".into(),
                camera_link: None,
            },
            ..cfg()
        };
        let e = tree.arm_chain(&fingers, origin).unwrap_err().to_string();
        assert!(e.contains("robot.gripper.fingers"), "{e}");
    }
}
