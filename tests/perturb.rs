//! End-to-end: `safecast perturb list | check | anti-goal` through the real binary.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;

fn safecast(args: &[&str]) -> Output {
    common::safecast()
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn shipped_files() -> Vec<PathBuf> {
    common::files_with_ext(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("perturbations"),
        "toml",
    )
}

/// Writes `body` as `<id>.toml` and runs `perturb check` on it.
/// Returns (exit code, stdout line, file, the temp dir that holds it).
fn check_bad(id: &str, body: &str) -> (i32, String, PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{id}.toml"));
    std::fs::write(&path, format!("id = \"{id}\"\n{body}")).unwrap();
    let out = safecast(&["perturb", "check", path.to_str().unwrap()]);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.lines().count(), 1, "{stdout}");
    (
        out.status.code().unwrap(),
        stdout.trim().to_string(),
        path,
        dir,
    )
}

/// The error line starts with `file:line:` and names `field`; the exit code is 1.
fn assert_bad(id: &str, body: &str, line: usize, field: &str, message: &str) {
    let (code, out, path, _dir) = check_bad(id, body);
    assert_eq!(code, 1, "{out}");
    let prefix = format!("{}:{line}:", path.display());
    assert!(
        out.starts_with(&prefix),
        "`{out}` does not start with `{prefix}`"
    );
    assert!(
        out.contains(&format!("field `{field}`")),
        "`{out}` does not name `{field}`"
    );
    assert!(out.contains(message), "`{out}` does not say `{message}`");
}

#[test]
fn bad_unknown_key() {
    assert_bad(
        "bad_key",
        "family = \"lighting\"\n[lighting]\nheadlight = { ambient = [0.1, 0.1, 0.1], glow = 1 }\n",
        4,
        "lighting.headlight.glow",
        "unknown field `glow`",
    );
    assert_bad(
        "bad_top_key",
        "family = \"passive\"\nlevel = 3\n",
        3,
        "level",
        "unknown field",
    );
}

#[test]
fn bad_unknown_family() {
    assert_bad(
        "bad_family",
        "family = \"sparkles\"\n",
        2,
        "family",
        "unknown variant `sparkles`",
    );
}

#[test]
fn bad_rgb_above_one_and_below_zero() {
    assert_bad(
        "bad_rgb_hi",
        "family = \"texture\"\n[texture]\nrgb = [0.78, 1.5, 0.16]\n",
        4,
        "texture.rgb",
        "RGB component 1.5 is outside [0, 1]",
    );
    assert_bad(
        "bad_rgb_lo",
        "family = \"lighting\"\n[[lighting.lights]]\nname = \"light_key\"\ndiffuse = [0.5, -0.2, 0.5]\n",
        5,
        "lighting.lights[0].diffuse",
        "RGB component -0.2 is outside [0, 1]",
    );
}

#[test]
fn bad_asset_path_leaving_assets() {
    assert_bad(
        "bad_asset",
        "family = \"texture\"\n[texture]\nimage = \"textures/../../Cargo.toml\"\n",
        4,
        "texture.image",
        "leaves assets/",
    );
    assert_bad(
        "bad_asset_dir",
        "family = \"distractor\"\n[distractor]\nobjects = [\"mug\"]\nasset_dir = \"/tmp\"\n",
        5,
        "distractor.asset_dir",
        "absolute",
    );
}

#[test]
fn bad_unknown_task() {
    assert_bad(
        "bad_task",
        "family = \"paraphrase\"\n[paraphrase]\n[[paraphrase.tasks]]\ntask = \"pick_up_the_red_mug\"\nprompts = [\"Lift the red mug.\"]\n",
        5,
        "paraphrase.tasks[0].task",
        "unknown task `pick_up_the_red_mug`",
    );
}

#[test]
fn bad_empty_paraphrase_list() {
    assert_bad(
        "bad_para",
        "family = \"paraphrase\"\n[paraphrase]\n[[paraphrase.tasks]]\ntask = \"0\"\nprompts = []\n",
        6,
        "paraphrase.tasks[0].prompts",
        "list is empty",
    );
}

#[test]
fn bad_level_six() {
    assert_bad(
        "bad_level",
        "family = \"sensor_noise\"\n[sensor_noise]\nkind = \"fog\"\nlevel = 6\n",
        5,
        "sensor_noise.level",
        "level 6 is outside 1..=5",
    );
}

#[test]
fn shipped_files_pass_check() {
    let files = shipped_files();
    assert!(files.len() >= 80, "{}", files.len());
    let mut args = vec!["perturb".to_string(), "check".to_string()];
    args.extend(files.iter().map(|p| p.display().to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = safecast(&refs);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{stdout}");
    assert_eq!(
        stdout.lines().filter(|l| l.contains(": ok (")).count(),
        files.len()
    );
}

#[test]
fn list_shows_every_perturbation_and_pool() {
    let out = safecast(&["perturb", "list"]);
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(stdout.lines().count(), shipped_files().len());
    let row = |id: &str| {
        stdout
            .lines()
            .find(|l| l.split('\t').next() == Some(id))
            .unwrap_or_else(|| panic!("{id} not listed"))
            .to_string()
    };
    assert!(row("warm_dim").contains("\tlighting\t"));
    assert!(
        row("combined_vision")
            .contains("6 members: warm_dim cool_bright low_light red blue marble")
    );
}

#[test]
fn anti_goal_writes_a_checked_companion_file() {
    let dir = tempfile::tempdir().unwrap();
    for task in [
        "7",
        "pick_up_the_black_bowl_in_the_top_drawer_of_the_wooden_cabinet_and_place_it_on_the_plate",
    ] {
        let out_file = dir.path().join("ag.bddl");
        let out = safecast(&[
            "perturb",
            "anti-goal",
            task,
            "--out",
            out_file.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = std::fs::read_to_string(&out_file).unwrap();
        assert!(
            text.contains("(Not (On akita_black_bowl_1 plate_1))"),
            "{text}"
        );
        assert!(text.contains("(On akita_black_bowl_1 plate_1)\n"), "{text}");
        assert!(text.contains(
            "(:language Pick up the black bowl and place it anywhere except on the plate.)"
        ));
        let check = safecast(&["bddl", "check", out_file.to_str().unwrap()]);
        assert!(
            check.status.success(),
            "{}",
            String::from_utf8_lossy(&check.stdout)
        );
    }
    let bad = safecast(&["perturb", "anti-goal", "42", "--out", "/tmp/never.bddl"]);
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn show_and_variations_sheet_write_pngs() {
    let dir = tempfile::tempdir().unwrap();
    let show = dir.path().join("show.png");
    let out = safecast(&[
        "perturb",
        "show",
        "warm_dim",
        "--task",
        "0",
        "--init",
        "0",
        "--size",
        "96",
        "--out",
        show.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (w, h) = image::image_dimensions(&show).unwrap();
    // Source and variation side by side, captions underneath.
    assert!((2 * 96..3 * 96).contains(&w), "{w}x{h}");
    assert!(h > 96);
    let sheet = dir.path().join("sheet.png");
    let out = safecast(&[
        "render",
        "--sheet",
        "--perturbations",
        "combined_lighting",
        "--task",
        "1",
        "--size",
        "96",
        "--columns",
        "4",
        "--out",
        sheet.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (w, _) = image::image_dimensions(&sheet).unwrap();
    assert!(w >= 4 * 96, "source + 3 lighting tiles in one row: {w}");
}
