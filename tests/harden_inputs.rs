//! Hostile files and arguments (issue 14) through the real binary: BDDL depth, numbers and
//! meaning; perturbation numbers and a texture that is not an image; sizes checked before
//! allocation; a full disk. Each must end with exit 1 (a check failed) or 2 (an error) and a
//! message naming the file or field, never 134 (abort) or 101 (panic), within seconds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod common;

const TASK: &str = include_str!(
    "../bddl/libero_spatial/pick_up_the_black_bowl_in_the_top_drawer_of_the_wooden_cabinet_and_place_it_on_the_plate.bddl"
);

/// Runs `cmd`; asserts the exit code, that no panic or abort happened, that it took under
/// 20 s, and that the output names every string of `wants`. Returns the output text.
fn refused(mut cmd: Command, code: i32, wants: &[&str]) -> String {
    let started = Instant::now();
    let o: Output = cmd.output().unwrap();
    let wall = started.elapsed();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(o.status.code(), Some(code), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    for w in wants {
        assert!(text.contains(w), "`{w}` not in:\n{text}");
    }
    assert!(wall < Duration::from_secs(20), "took {wall:?}:\n{text}");
    text
}

fn bddl_check(dir: &Path, name: &str, src: &str) -> Command {
    let path = dir.join(name);
    std::fs::write(&path, src).unwrap();
    let mut cmd = common::safecast();
    cmd.args(["bddl", "check"]).arg(path);
    cmd
}

#[test]
fn deep_bddl_is_an_error_in_check_and_in_rollout() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let parens = format!("{}{}", "(".repeat(1_000_000), ")".repeat(1_000_000));
    refused(
        bddl_check(d, "parens.bddl", &parens),
        1,
        &["parens.bddl:1:65:", "nest deeper than 64 levels"],
    );
    let n = 200_000;
    let goal = format!(
        "{}(On akita_black_bowl_1 plate_1){}",
        "(Not ".repeat(n),
        ")".repeat(n)
    );
    let deep = TASK.replace("(And (On akita_black_bowl_1 plate_1))", &goal);
    refused(
        bddl_check(d, "goal.bddl", &deep),
        1,
        &["goal.bddl:", "nest deeper than 64 levels"],
    );
    // The same file as a suite's task: `rollout` refuses it before any episode.
    let suite = d.join("suite");
    std::fs::create_dir(&suite).unwrap();
    std::fs::write(suite.join("deep.bddl"), &deep).unwrap();
    std::fs::write(suite.join("order.txt"), "deep.bddl\n").unwrap();
    let mut cmd = common::safecast();
    cmd.args(["rollout", "--task", "0", "--init", "0", "--suite"])
        .arg(&suite);
    refused(cmd, 2, &["deep.bddl:", "nest deeper than 64 levels"]);
}

#[test]
fn bddl_numbers_are_finite_and_within_their_documented_ranges() {
    let tmp = tempfile::tempdir().unwrap();
    let cases = [
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.19 0.07 1e308)",
            "`:ranges` value 1e308 is outside [-10, 10] m",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 0.19 NaN 0.21)",
            "`NaN` is not a number",
        ),
        (
            "(0.05 0.19 0.07 0.21)",
            "(0.05 -inf 0.07 0.21)",
            "`-inf` is not a number",
        ),
        (
            "(2.661 2.724)",
            "(2.661 1e300)",
            "`:yaw_rotation` value 1e300 is outside",
        ),
    ];
    for (k, (from, to, want)) in cases.iter().enumerate() {
        let name = format!("n{k}.bddl");
        refused(
            bddl_check(tmp.path(), &name, &TASK.replacen(from, to, 1)),
            1,
            &[&format!("{name}:"), want],
        );
    }
}

#[test]
fn bddl_check_refuses_files_that_parse_but_mean_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let no_ranges = TASK.replacen(
        "(:ranges (\n          (0.05 0.19 0.07 0.21)\n        )\n      )",
        "",
        1,
    );
    let cases = [
        (
            TASK.replace("(And (On akita_black_bowl_1 plate_1))", ""),
            "`:goal` holds no predicate",
        ),
        (
            TASK.replace("(And (On akita_black_bowl_1 plate_1))", "(And)"),
            "`(And)` has no operands",
        ),
        (
            TASK.replacen("(0.05 0.19 0.07 0.21)", "(0.07 0.19 0.05 0.21)", 1),
            "`:ranges` is inverted: x_min 0.07 > x_max 0.05",
        ),
        (
            TASK.replacen("(:target main_table)", "(:target main_tabel)", 1),
            "region `plate_region` targets `main_tabel`, which is not a declared fixture",
        ),
        (
            no_ranges,
            "region `plate_region` is on the table `main_table` but has no `:ranges`",
        ),
    ];
    for (k, (src, want)) in cases.iter().enumerate() {
        let name = format!("m{k}.bddl");
        refused(
            bddl_check(tmp.path(), &name, src),
            1,
            &[&format!("{name}:"), want],
        );
    }
}

fn perturb_check(dir: &Path, name: &str, body: &str, assets: Option<&Path>) -> Command {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, body).unwrap();
    let mut cmd = common::safecast();
    cmd.args(["perturb", "check"]).arg(path);
    if let Some(a) = assets {
        cmd.arg("--assets").arg(a);
    }
    cmd
}

#[test]
fn perturbation_numbers_and_textures_are_checked() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let light = |field: &str| {
        format!(
            "id = \"l\"\nfamily = \"lighting\"\n[lighting]\n[[lighting.lights]]\nname = \"light_key\"\n{field}\n"
        )
    };
    refused(
        perturb_check(d, "l", &light("pos_m = [0.0, 1e308, 1.0]"), None),
        1,
        &["l.toml", "lighting.lights[0].pos_m", "coordinate 1e308"],
    );
    refused(
        perturb_check(d, "l", &light("dir = [0.0, nan, -1.0]"), None),
        1,
        &[
            "l.toml",
            "lighting.lights[0].dir",
            "direction component NaN",
        ],
    );
    let texture = |field: &str| {
        format!("id = \"t\"\nfamily = \"texture\"\n[texture]\nrgb = [0.5, 0.5, 0.5]\n{field}\n")
    };
    refused(
        perturb_check(d, "t", &texture("texrepeat = [inf, 1.0]"), None),
        1,
        &["t.toml", "texture.texrepeat", "texrepeat inf"],
    );
    let distractor = "id = \"x\"\nfamily = \"distractor\"\n[distractor]\nobjects = [\"mug\"]\n\
                      placement = \"region\"\nregion = [0.3, 0.0, 0.1, 0.2]\n";
    refused(
        perturb_check(d, "x", distractor, None),
        1,
        &["x.toml", "distractor.region", "inverted"],
    );

    // A texture image that is not an image, under a private assets root.
    let assets = d.join("assets");
    std::fs::create_dir_all(assets.join("textures")).unwrap();
    std::fs::write(assets.join("textures/fake.png"), "this is not a PNG\n").unwrap();
    let image = "id = \"i\"\nfamily = \"texture\"\n[texture]\nimage = \"textures/fake.png\"\n";
    refused(
        perturb_check(d, "i", image, Some(&assets)),
        1,
        &[
            "i.toml",
            "texture.image",
            "fake.png",
            "is not a readable PNG",
        ],
    );
}

fn csv_of(dir: &Path, name: &str, points: usize) -> PathBuf {
    let path = dir.join(name);
    let text: String = (0..points)
        .map(|i| format!("{},0,{}\n", i as f64 * 1e-3, (i % 7) as f64 * 1e-3))
        .collect();
    std::fs::write(&path, text).unwrap();
    path
}

/// A `.npz` whose `hidden` header claims a shape of 2^40 × 4096 over 8 bytes of data.
fn npz_claiming_a_huge_shape(path: &Path) {
    let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (1099511627776, 4096), }";
    let mut header = format!("{dict}{}", " ".repeat(117 - dict.len()));
    header.push('\n');
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    npy.extend_from_slice(&(header.len() as u16).to_le_bytes());
    npy.extend_from_slice(header.as_bytes());
    npy.extend_from_slice(&[0u8; 8]);
    let mut z = safecast::dataset::npz::zip::StoredWriter::new(Vec::new());
    z.add("hidden.npy", &npy).unwrap();
    std::fs::write(path, z.finish().unwrap()).unwrap();
}

#[test]
fn sizes_are_checked_before_anything_is_allocated() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let mut cmd = common::safecast();
    cmd.args(["rollout", "--task", "0..18446744073709551615"]);
    refused(cmd, 2, &["`0..18446744073709551615`"]);
    let mut cmd = common::safecast();
    cmd.args([
        "rollout",
        "--task",
        "0",
        "--init",
        "0..18446744073709551615",
    ]);
    refused(cmd, 2, &["index 18446744073709551615 is out of range"]);
    let a = csv_of(d, "a.csv", 100_000);
    let b = csv_of(d, "b.csv", 100_000);
    let mut cmd = common::safecast();
    cmd.args(["dtw", "--exact"]).arg(&a).arg(&b);
    refused(
        cmd,
        2,
        &["DTW of 100000 × 100000 points needs 10000000000 cells"],
    );
    let mut cmd = common::safecast();
    cmd.arg("dtw")
        .arg(&a)
        .arg(&b)
        .args(["--radius", "1000000000000"]);
    refused(
        cmd,
        2,
        &["FastDTW radius 1000000000000 is over the limit of 1000"],
    );
    // FastDTW of the same series is linear and runs.
    let o = common::safecast()
        .arg("dtw")
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let ds = d.join("npz");
    std::fs::create_dir(&ds).unwrap();
    npz_claiming_a_huge_shape(&ds.join("r.npz"));
    std::fs::write(
        ds.join("index.jsonl"),
        "{\"file\": \"r.npz\", \"id\": \"r\", \"task\": \"t\", \"label\": \"success\", \"split\": \"eval\", \"condition\": \"source\"}\n",
    )
    .unwrap();
    let mut cmd = common::safecast();
    cmd.args(["import", "npz"])
        .arg(&ds)
        .arg("--out")
        .arg(d.join("ds"));
    refused(
        cmd,
        2,
        &["r.npz", "hidden", "holds more than 134217728 values"],
    );

    let cfg = d.join("p.toml");
    std::fs::write(&cfg, "[policy]\nhidden_dim = 1000000000000\n").unwrap();
    let mut cmd = common::safecast();
    cmd.args([
        "rollout",
        "--policy",
        "scripted-noise",
        "--task",
        "0",
        "--policy-config",
    ])
    .arg(&cfg);
    refused(
        cmd,
        2,
        &[
            "p.toml",
            "hidden_dim is 1000000000000; the limit is 2097152",
        ],
    );
}

/// A filesystem that is full: a 128 KiB tmpfs when this process may mount one, else
/// `/dev/full` behind the record's `.partial` name. Both give the kernel's ENOSPC.
#[test]
fn a_full_disk_is_named_and_leaves_no_partial_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=128k", "tmpfs"])
        .arg(&out)
        .output()
        .is_ok_and(|o| o.status.success());
    let rollout = || {
        let mut cmd = common::safecast();
        cmd.args([
            "rollout",
            "--policy",
            "reference",
            "--task",
            "0",
            "--init",
            "0..1",
        ])
        .args([
            "--image-size",
            "64",
            "--record-images",
            "--max-steps",
            "40",
            "--out",
        ])
        .arg(&out);
        cmd
    };
    if !mounted {
        // Learn the record's name, then make its `.partial` the full device.
        let probe = tmp.path().join("probe");
        let mut cmd = common::safecast();
        cmd.args([
            "rollout",
            "--policy",
            "reference",
            "--task",
            "0",
            "--init",
            "0",
        ])
        .args(["--max-steps", "1", "--image-size", "64", "--out"])
        .arg(&probe);
        assert!(cmd.output().unwrap().status.success());
        let name = common::files_with_ext(&probe, "mcap")[0]
            .file_name()
            .unwrap()
            .to_string_lossy()
            .into_owned();
        std::os::unix::fs::symlink("/dev/full", out.join(format!("{name}.partial"))).unwrap();
    }
    let text = refused(rollout(), 2, &["No space left on device", "ENOSPC"]);
    let left: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    if mounted {
        let _ = Command::new("umount").arg(&out).status();
    }
    assert!(left.is_empty(), "left behind: {left:?}\n{text}");
}
