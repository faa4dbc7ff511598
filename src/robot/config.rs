//! The robot config: a `[robot]` table in its own TOML file or in a campaign. Parsing only
//! (`deny_unknown_fields`); the values are checked against the URDF in [`super::urdf`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::RobotError;
use crate::files::LineIndex;

/// A robot TOML file: one `[robot]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotFile {
    /// The robot.
    pub robot: RobotConfig,
}

/// One robot: its URDF and how it is mounted, gripped and started.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    /// The URDF (relative to the file that names it).
    pub urdf: PathBuf,
    /// Root that `package://NAME/...` mesh paths resolve against (`ROOT/NAME/...`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub package_path: Option<PathBuf>,
    /// The flange: the link the arm chain ends at (and our Panda hand is attached to).
    /// Default: the deepest link reached through movable joints.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ee_link: Option<String>,
    /// The gripper. Default: our Panda hand at the flange.
    #[serde(default)]
    pub gripper: GripperConfig,
    /// Arm joints of the start pose, radians, base to flange; the seed of the search when
    /// `home_search` is set (default there: every joint at 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub home_qpos: Option<Vec<f64>>,
    /// Search a start pose that puts the tool where the Panda's home pose puts it.
    #[serde(default)]
    pub home_search: bool,
    /// Base position in the world frame, metres. Default: where LIBERO mounts the Panda.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_pos_m: Option<[f64; 3]>,
    /// Base orientation as URDF roll, pitch, yaw, radians. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_rpy_rad: Option<[f64; 3]>,
}

/// Which gripper the arm carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GripperConfig {
    /// Our Panda hand (`assets/robot/panda.xml`), its fingers, camera and tool site,
    /// attached at the flange. Links below the flange in the URDF are dropped.
    PandaHand {
        /// Hand position in the flange frame, metres.
        #[serde(default)]
        mount_pos_m: [f64; 3],
        /// Hand orientation in the flange frame (roll, pitch, yaw), radians.
        #[serde(default)]
        mount_rpy_rad: [f64; 3],
    },
    /// The URDF's own two-finger hand.
    Urdf {
        /// Its two prismatic finger joints (each one's position is that finger's opening).
        fingers: [String; 2],
        /// The link whose origin is the tool centre point.
        tcp_link: String,
        /// The link the wrist camera is fixed to (default: the fingers' parent link).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        camera_link: Option<String>,
    },
}

impl Default for GripperConfig {
    fn default() -> Self {
        GripperConfig::PandaHand {
            mount_pos_m: [0.0; 3],
            mount_rpy_rad: [0.0; 3],
        }
    }
}

impl RobotConfig {
    /// The defaults for a bare URDF: our Panda hand at the deepest link, home searched.
    pub fn for_urdf(urdf: &Path) -> Self {
        Self {
            urdf: urdf.to_path_buf(),
            package_path: None,
            ee_link: None,
            gripper: GripperConfig::default(),
            home_qpos: None,
            home_search: true,
            base_pos_m: None,
            base_rpy_rad: None,
        }
    }

    /// The config with its paths made relative to the directory of `file` (the file that
    /// named them) instead of the working directory.
    pub fn relative_to(mut self, file: &Path) -> Self {
        let dir = file.parent().unwrap_or(Path::new("."));
        self.urdf = dir.join(&self.urdf);
        self.package_path = self.package_path.map(|p| dir.join(p));
        self
    }
}

impl RobotFile {
    /// Reads and parses a robot TOML; a malformed field is named with its line and column.
    pub fn read(path: &Path) -> Result<Self, RobotError> {
        let src = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&src, path)
    }

    /// Parses robot TOML text (`file` names it in errors).
    pub fn parse(src: &str, file: &Path) -> Result<Self, RobotError> {
        parse_table(src, file)
    }
}

/// Deserialises TOML text, turning an error into [`RobotError::Field`] with line:col.
pub fn parse_table<T: serde::de::DeserializeOwned>(
    src: &str,
    file: &Path,
) -> Result<T, RobotError> {
    let lines = LineIndex::new(src);
    let de = toml::Deserializer::new(src);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        let (line, col) = lines.line_col(inner.span().map_or(0, |s| s.start));
        RobotError::Field {
            file: file.to_path_buf(),
            line,
            col,
            field: if field == "." { "(file)".into() } else { field },
            message: inner.message().trim().to_string(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_file_parses_and_paths_follow_the_file() {
        let src = "[robot]\nurdf = \"arm.urdf\"\npackage_path = \"pkgs\"\nee_link = \"tool0\"\n\
                   home_qpos = [0.0, -1.5, 1.5, -1.5, -1.5, 0.0]\n\
                   [robot.gripper]\nkind = \"panda_hand\"\nmount_rpy_rad = [0.0, 0.0, 0.5]\n";
        let f = RobotFile::parse(src, Path::new("x/ur5.toml")).unwrap();
        let cfg = f.robot.relative_to(Path::new("x/ur5.toml"));
        assert_eq!(cfg.urdf, PathBuf::from("x/arm.urdf"));
        assert_eq!(cfg.package_path, Some(PathBuf::from("x/pkgs")));
        assert_eq!(cfg.home_qpos.as_ref().map(Vec::len), Some(6));
        assert_eq!(
            cfg.gripper,
            GripperConfig::PandaHand {
                mount_pos_m: [0.0; 3],
                mount_rpy_rad: [0.0, 0.0, 0.5]
            }
        );
    }

    #[test]
    fn an_unknown_field_is_named_with_its_line() {
        let src = "[robot]\nurdf = \"a.urdf\"\nee_lnk = \"tool0\"\n";
        let e = RobotFile::parse(src, Path::new("r.toml")).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("r.toml:3:"), "{text}");
        assert!(text.contains("ee_lnk"), "{text}");
    }

    #[test]
    fn a_urdf_gripper_needs_its_fingers() {
        let src =
            "[robot]\nurdf = \"a.urdf\"\n[robot.gripper]\nkind = \"urdf\"\ntcp_link = \"t\"\n";
        let e = RobotFile::parse(src, Path::new("r.toml")).unwrap_err();
        assert!(e.to_string().contains("fingers"), "{e}");
    }
}
