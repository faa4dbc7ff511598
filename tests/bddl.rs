//! End-to-end: `safecast bddl check` and `safecast tasks list` through the real binary.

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

fn suite_files() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("bddl/libero_spatial");
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bddl"))
        .collect();
    files.sort();
    files
}

fn source() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(
        "bddl/libero_spatial/pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate.bddl",
    ))
    .unwrap()
}

/// Writes `text` to a temp file, checks it, and returns (exit code, stdout line, file path).
fn check_text(text: &str) -> (i32, String, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.bddl");
    std::fs::write(&path, text).unwrap();
    let out = safecast(&["bddl", "check", path.to_str().unwrap()]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(!stderr.contains("panicked"), "{stderr}");
    (out.status.code().unwrap(), stdout, path)
}

/// Asserts one line `file:line:col: message` containing `want`, at `line:col`, exit 1.
fn assert_one_line_error(text: &str, line: usize, col: usize, want: &str) {
    let (code, stdout, path) = check_text(text);
    assert_eq!(code, 1, "{stdout}");
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "{stdout}");
    let prefix = format!("{}:{line}:{col}: ", path.display());
    assert!(
        lines[0].starts_with(&prefix),
        "{} does not start with {prefix}",
        lines[0]
    );
    assert!(
        lines[0].contains(want),
        "{} does not contain {want}",
        lines[0]
    );
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).unwrap() + 1
}

#[test]
fn shipped_tasks_pass_check() {
    let files = suite_files();
    assert_eq!(files.len(), 10);
    let args: Vec<&str> = ["bddl", "check"]
        .into_iter()
        .chain(files.iter().map(|p| p.to_str().unwrap()))
        .collect();
    let out = safecast(&args);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{stdout}");
    assert_eq!(stdout.lines().filter(|l| l.ends_with(": ok")).count(), 10);
}

#[test]
fn unbalanced_parentheses() {
    let src = source();
    // Drop the `)` closing `(:init`: the error points at `(:init` (col 3).
    let mut lines: Vec<&str> = src.lines().collect();
    let init = line_of(&src, "(:init");
    let close = init + lines[init..].iter().position(|l| *l == "  )").unwrap();
    lines.remove(close);
    assert_one_line_error(&lines.join("\n"), init, 3, "unbalanced parentheses");
    // A stray `)` at the end of the file.
    let extra = format!("{src}  )\n");
    assert_one_line_error(&extra, src.lines().count() + 1, 3, "unbalanced parentheses");
}

#[test]
fn unknown_section() {
    let src = source().replace("(:obj_of_interest", "(:goals_of_interest");
    assert_one_line_error(
        &src,
        line_of(&src, ":goals_of_interest"),
        4,
        "unknown section `:goals_of_interest`",
    );
}

#[test]
fn undeclared_object_in_init() {
    let src = source().replace(
        "(On cookies_1 main_table_box_region)",
        "(On biscuits_1 main_table_box_region)",
    );
    assert_one_line_error(
        &src,
        line_of(&src, "biscuits_1"),
        9,
        "`biscuits_1` in :init is not declared",
    );
}

#[test]
fn range_with_three_numbers() {
    let src = source().replace("(0.12 -0.08 0.14 -0.06)", "(0.12 -0.08 0.14)");
    assert_one_line_error(
        &src,
        line_of(&src, "(0.12 -0.08 0.14)"),
        11,
        "a range has 3 numbers",
    );
}

#[test]
fn empty_file() {
    assert_one_line_error("", 1, 1, "empty file");
    assert_one_line_error("\n  ; nothing here\n", 1, 1, "empty file");
}

#[test]
fn mixed_files_report_each_and_fail() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("empty.bddl");
    std::fs::write(&bad, "").unwrap();
    let good = suite_files()[0].clone();
    let missing = dir.path().join("missing.bddl");
    let out = safecast(&[
        "bddl",
        "check",
        good.to_str().unwrap(),
        bad.to_str().unwrap(),
        missing.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(out.status.code(), Some(1));
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{stdout}");
    assert!(lines[0].ends_with(": ok"));
    assert!(lines[1].contains("empty file"));
    assert!(lines[2].contains("missing.bddl"));
}

#[test]
fn tasks_list_prints_index_name_prompt() {
    let out = safecast(&["tasks", "list"]);
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<Vec<&str>> = stdout.lines().map(|l| l.split('\t').collect()).collect();
    assert_eq!(rows.len(), 10);
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), 3);
        assert_eq!(row[0], i.to_string());
        assert_eq!(row[2], row[1].replace('_', " "));
    }
    assert_eq!(
        rows[3][2],
        "pick up the black bowl on the cookie box and place it on the plate"
    );
}

/// Runs over LIBERO's own BDDL files when `SAFECAST_LIBERO_BDDL` points to their directory
/// (e.g. `libero/libero/bddl_files` of a LIBERO checkout). Skipped otherwise.
#[test]
fn libero_files_when_available() {
    let Ok(root) = std::env::var("SAFECAST_LIBERO_BDDL") else {
        eprintln!(
            "SKIP: SAFECAST_LIBERO_BDDL is not set (an optional LIBERO checkout, not a CI peer)"
        );
        return;
    };
    let files = common::files_with_ext(Path::new(&root), "bddl");
    assert!(!files.is_empty());
    let mut args: Vec<String> = vec!["bddl".into(), "check".into()];
    args.extend(files.iter().map(|p| p.display().to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = safecast(&refs);
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(out.status.success(), "{stdout}");
    assert_eq!(stdout.lines().count(), files.len());
}
