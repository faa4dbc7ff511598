//! Arms from URDF (issue 27), end to end through the binary: the Panda and a UR5 from the
//! example-robot-data package that `.ci/setup` unpacks under `target/robot-data`, and bad
//! URDFs written here.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_ok, peer_missing, safecast};
use serde_json::Value;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The shipped robot file, or `None` after [`peer_missing`] when the package is not there.
fn robot_file(name: &str) -> Option<PathBuf> {
    let data = repo().join("target/robot-data/example-robot-data/robots");
    if !data.is_dir() {
        peer_missing(&format!("example-robot-data ({})", data.display()));
        return None;
    }
    Some(repo().join("examples/robots").join(format!("{name}.toml")))
}

fn episodes(stdout: &str) -> Vec<Value> {
    stdout
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("summary").is_none())
        .collect()
}

fn rollout(robot: &Path, policy: &str, extra: &[&str]) -> Vec<Value> {
    let out = safecast()
        .args(["rollout", "--task", "0", "--init", "0", "--json", "-q"])
        .args(["--policy", policy, "--image-size", "128", "--jobs", "1"])
        .arg("--robot")
        .arg(robot)
        .args(extra)
        .output()
        .unwrap();
    episodes(&assert_ok(&out))
}

#[test]
fn the_urdf_panda_and_a_ur5_run_the_expert_and_the_learned_policy() {
    let (Some(panda), Some(ur5)) = (robot_file("panda"), robot_file("ur5")) else {
        return;
    };
    for robot in [&panda, &ur5] {
        let eps = rollout(robot, "scripted", &["--no-images"]);
        assert_eq!(eps.len(), 1);
        assert_eq!(
            eps[0]["label"],
            "success",
            "{}: {}",
            robot.display(),
            eps[0]
        );
    }
    // The learned policy was trained on the MJCF Panda: whatever it scores, the episode
    // runs to a label of its own, and the record names the robot.
    let tmp = tempfile_dir("learned-ur5");
    let dir = tmp.path().to_path_buf();
    let eps = rollout(&ur5, "learned", &["--out", dir.to_str().unwrap()]);
    let label = eps[0]["label"].as_str().unwrap().to_string();
    assert!(label == "success" || label == "failure", "{}", eps[0]);
    let file = common::files_with_ext(&dir, "mcap")
        .pop()
        .expect("a record");
    let rec = safecast::record::read_rollout(&file).unwrap();
    let robot = rec.meta.robot.expect("the record names its robot");
    assert!(robot.starts_with("ur5 ("), "{robot}");
}

#[test]
fn demos_with_a_ur5_write_a_lerobot_dataset_with_its_robot_type() {
    let Some(ur5) = robot_file("ur5") else {
        return;
    };
    let tmp = tempfile_dir("demos-ur5");
    let dir = tmp.path().to_path_buf();
    let out = safecast()
        .args([
            "demos",
            "--task",
            "0",
            "--inits",
            "0..1",
            "--image-size",
            "64",
            "-q",
        ])
        .arg("--robot")
        .arg(&ur5)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert_ok(&out);
    let info: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["robot_type"], "ur5");
    assert!(info["total_episodes"].as_u64().unwrap() >= 1, "{info}");
    assert!(info["total_frames"].as_u64().unwrap() > 20, "{info}");
    assert!(!common::files_with_ext(&dir, "parquet").is_empty());
}

/// A fresh directory named after `name`, removed when the guard drops.
fn tempfile_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("safecast-robot-{name}-"))
        .tempdir()
        .unwrap()
}

/// A three-joint toy arm with box links, and a robot TOML naming it.
fn toy(dir: &Path, extra_urdf: &str, toml_extra: &str) -> PathBuf {
    let mut links = String::new();
    let mut joints = String::new();
    for i in 0..4 {
        links.push_str(&format!(
            "<link name=\"l{i}\"><inertial><mass value=\"1\"/><origin xyz=\"0 0 0.05\" rpy=\"0 0 0\"/>\
             <inertia ixx=\"0.01\" ixy=\"0\" ixz=\"0\" iyy=\"0.01\" iyz=\"0\" izz=\"0.01\"/></inertial>\
             <collision><geometry><box size=\"0.05 0.05 0.1\"/></geometry></collision></link>"
        ));
    }
    for i in 1..4 {
        joints.push_str(&format!(
            "<joint name=\"j{i}\" type=\"revolute\"><origin xyz=\"0 0 0.1\" rpy=\"0 0 0\"/>\
             <parent link=\"l{}\"/><child link=\"l{i}\"/><axis xyz=\"0 1 0\"/>\
             <limit lower=\"-2\" upper=\"2\" effort=\"80\" velocity=\"1\"/></joint>",
            i - 1
        ));
    }
    std::fs::write(
        dir.join("toy.urdf"),
        format!("<robot name=\"toy\">{links}{joints}{extra_urdf}</robot>"),
    )
    .unwrap();
    let toml = dir.join("toy.toml");
    std::fs::write(&toml, format!("[robot]\nurdf = \"toy.urdf\"\n{toml_extra}")).unwrap();
    toml
}

fn render_error(toml: &Path) -> String {
    let out = safecast()
        .args(["render", "--task", "0", "--size", "64", "--out"])
        .arg(toml.with_extension("png"))
        .arg("--robot")
        .arg(toml)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_urdfs_and_robot_files_fail_naming_the_file_and_the_element() {
    let tmp = tempfile_dir("bad");
    let dir = tmp.path().to_path_buf();
    let home = "ee_link = \"l3\"\nhome_qpos = [0.0, 0.5, 0.5]\n";
    let cases: [(&str, &str, &str, &[&str]); 6] = [
        (
            "missing link",
            "<joint name=\"j9\" type=\"fixed\"><parent link=\"l3\"/><child link=\"ghost\"/></joint>",
            home,
            &[
                "toy.urdf",
                "joint `j9`",
                "child link `ghost` is not declared",
            ],
        ),
        (
            "joint cycle",
            "<link name=\"a\"/><link name=\"b\"/>\
             <joint name=\"ab\" type=\"fixed\"><parent link=\"a\"/><child link=\"b\"/></joint>\
             <joint name=\"ba\" type=\"fixed\"><parent link=\"b\"/><child link=\"a\"/></joint>",
            home,
            &["toy.urdf", "cycle through links"],
        ),
        (
            "missing mesh",
            "<link name=\"m\"><collision><geometry><mesh filename=\"meshes/gone.stl\"/></geometry></collision></link>\
             <joint name=\"jm\" type=\"fixed\"><parent link=\"l1\"/><child link=\"m\"/></joint>",
            home,
            &["toy.urdf", "link `m`", "meshes/gone.stl", "not found"],
        ),
        (
            "unsupported mesh",
            "<link name=\"m\"><collision><geometry><mesh filename=\"toy.urdf.dae\"/></geometry></collision></link>\
             <joint name=\"jm\" type=\"fixed\"><parent link=\"l1\"/><child link=\"m\"/></joint>",
            home,
            &[
                "toy.urdf",
                "link `m` collision 0",
                "mesh format not supported",
            ],
        ),
        (
            "unknown ee_link",
            "",
            "ee_link = \"flange\"\nhome_qpos = [0.0, 0.5, 0.5]\n",
            &["toy.toml", "robot.ee_link", "no link `flange`"],
        ),
        (
            "home of the wrong length",
            "",
            "ee_link = \"l3\"\nhome_qpos = [0.0, 0.5]\n",
            &[
                "toy.toml",
                "robot.home_qpos",
                "2 values but the arm has 3 joints",
            ],
        ),
    ];
    std::fs::write(dir.join("toy.urdf.dae"), "<COLLADA/>").unwrap();
    for (what, urdf, toml_extra, needles) in cases {
        let toml = toy(&dir, urdf, toml_extra);
        let err = render_error(&toml);
        for n in needles {
            assert!(err.contains(n), "{what}: `{n}` not in: {err}");
        }
        assert!(!err.contains("panicked"), "{what}: {err}");
    }
}

#[test]
fn the_urdf_panda_starts_with_the_tool_where_the_mjcf_panda_does() {
    let Some(panda) = robot_file("panda") else {
        return;
    };
    // Same home joints: same first proprio state (tool pose and fingers), within 1 mm.
    let state = |robot: Option<&Path>| -> Vec<f64> {
        let mut cmd = safecast();
        cmd.args([
            "rollout", "--task", "0", "--init", "0", "--policy", "scripted",
        ])
        .args(["--no-images", "--max-steps", "1", "--json", "-q", "--out"]);
        let tmp = tempfile_dir(if robot.is_some() {
            "state-urdf"
        } else {
            "state-mjcf"
        });
        let dir = tmp.path().to_path_buf();
        cmd.arg(&dir);
        if let Some(r) = robot {
            cmd.arg("--robot").arg(r);
        }
        assert_ok(&cmd.output().unwrap());
        let file = common::files_with_ext(&dir, "mcap").pop().unwrap();
        let rec = safecast::record::read_rollout(&file).unwrap();
        rec.steps[0].proprio.iter().map(|&v| f64::from(v)).collect()
    };
    let (mjcf, urdf) = (state(None), state(Some(&panda)));
    assert_eq!(mjcf.len(), urdf.len());
    for (i, (a, b)) in mjcf.iter().zip(&urdf).enumerate() {
        assert!((a - b).abs() < 1e-3, "state[{i}]: MJCF {a} vs URDF {b}");
    }
}

#[test]
fn an_expert_waypoint_out_of_the_arms_reach_ends_the_episode_as_out_of_reach() {
    // The toy arm is 0.3 m of three pitch joints on the table edge: it can bring the hand
    // neither to the bowl nor pointing down, so the expert's first plan is refused.
    let tmp = tempfile_dir("reach");
    let dir = tmp.path().to_path_buf();
    let toml = toy(&dir, "", "ee_link = \"l3\"\nhome_qpos = [0.0, 0.5, 0.5]\n");
    let out = safecast()
        .args([
            "rollout", "--task", "0", "--init", "0", "--policy", "scripted",
        ])
        .args(["--no-images", "--json", "-q", "--robot"])
        .arg(&toml)
        .output()
        .unwrap();
    let eps = episodes(&assert_ok(&out));
    assert_eq!(eps[0]["label"], "aborted", "{}", eps[0]);
    let reason = eps[0]["reason"].as_str().unwrap();
    assert!(
        reason.starts_with("out_of_reach: the grasp point"),
        "{reason}"
    );
}

#[test]
fn a_campaign_runs_with_a_robot_table_and_its_resume_refuses_another_robot() {
    let Some(_) = robot_file("ur5") else {
        return;
    };
    let tmp = tempfile_dir("campaign");
    let dir = tmp.path().to_path_buf();
    let data = repo().join("target/robot-data");
    let base = "policy = \"learned\"\ntasks = \"0\"\nseeds = 1\nimage_size = 64\n\
                [source]\ntrain_inits = \"0\"\ncal_inits = \"10\"\n\
                [contrast]\nperturbations = [\"warm_dim\"]\ninits = \"15\"\n\
                budget_success = 2\nbudget_failure = 2\ntau = 0.02\nradius = 1\ncal_every = 3\n\
                [eval]\nperturbations = [\"source\", \"robot_init_l3\"]\ninits = \"40\"\n";
    let robot = format!(
        "[robot]\nurdf = \"{}\"\npackage_path = \"{}\"\nee_link = \"tool0\"\n\
         home_qpos = [0.0, -1.2, 1.6, -1.9, -1.5708, 0.0]\nhome_search = true\n\
         [robot.gripper]\nkind = \"panda_hand\"\n",
        data.join("example-robot-data/robots/ur_description/urdf/ur5_robot.urdf")
            .display(),
        data.display()
    );
    std::fs::write(dir.join("ur5.toml"), format!("{base}{robot}")).unwrap();
    std::fs::write(dir.join("panda.toml"), base).unwrap();
    let out_dir = dir.join("out");
    let run = |config: &str| {
        safecast()
            .arg("campaign")
            .arg(dir.join(config))
            .arg("--out")
            .arg(&out_dir)
            .args(["--no-experiment", "-q", "--jobs", "2"])
            .output()
            .unwrap()
    };
    assert_ok(&run("ur5.toml"));
    let records = common::files_with_ext(&out_dir.join("rollouts"), "mcap");
    assert!(records.len() >= 4, "{records:?}");
    for r in &records {
        let rec = safecast::record::read_rollout(r).unwrap();
        assert!(
            rec.meta
                .robot
                .as_deref()
                .is_some_and(|l| l.starts_with("ur5 (")),
            "{}: {:?}",
            r.display(),
            rec.meta.robot
        );
        assert_ne!(rec.meta.label.as_str(), "aborted", "{}", r.display());
    }
    // The same directory with the bundled Panda: every record is another robot's.
    let out = run("panda.toml");
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("its `robot` is `ur5 ("), "{err}");
}
