//! End-to-end: a tiny campaign's web page (`safecast report`, also written by `safecast
//! campaign`) opened in headless Chromium, its replays checked against the records, `safecast
//! video`, and the pages of bad input.
//!
//! The browser test needs Debian's `chromium` (installed by `.ci/setup`); without it the test
//! fails under `CI=true` and is skipped (with a message) otherwise.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

mod common;

use common::{assert_ok, assert_ok_log};

const CONFIG: &str = r#"
policy = "reference"
tasks = "0"
seeds = 1
image_size = 128

[source]
train_inits = "0..3"
cal_inits = "4..5"

[contrast]
perturbations = ["combined_lighting", "passive"]
inits = "6..7"
budget_success = 2
budget_failure = 2
tau = 0.02
radius = 1
cal_every = 2

[eval]
perturbations = ["source", "camera_l2", "camera_l5"]
inits = "40..41"
"#;

const SECTIONS: [&str; 6] = [
    "run",
    "success",
    "contrast",
    "experiment",
    "alarms",
    "gallery",
];

/// The tiny campaign, run once for every test of this file.
fn campaign() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap().keep();
        let cfg = tmp.join("c.toml");
        std::fs::write(&cfg, CONFIG).unwrap();
        let dir = tmp.join("run");
        let log = assert_ok_log(
            &common::safecast()
                .arg("campaign")
                .arg(&cfg)
                .arg("--out")
                .arg(&dir)
                .args(["--jobs", "2"])
                .output()
                .unwrap(),
        );
        assert!(log.contains("report page: "), "{log}");
        dir
    })
}

fn report(dir: &Path) -> Output {
    common::safecast()
        .arg("report")
        .arg(dir)
        .args(["--jobs", "2"])
        .output()
        .unwrap()
}

fn text(out: &Output) -> String {
    format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Copies a campaign directory's config, records and results (not its page).
fn copy_campaign(from: &Path, to: &Path, keep: impl Fn(&str) -> bool) {
    std::fs::create_dir_all(to.join("rollouts")).unwrap();
    for name in [
        "campaign.toml",
        "summary.json",
        "rejection.jsonl",
        "detector_eval.md",
    ] {
        std::fs::copy(from.join(name), to.join(name)).unwrap();
    }
    for sub in ["detector", "report"] {
        std::fs::create_dir_all(to.join(sub)).unwrap();
        for e in std::fs::read_dir(from.join(sub)).unwrap() {
            let p = e.unwrap().path();
            if p.is_file() && p.file_name().unwrap() != "index.html" {
                std::fs::copy(&p, to.join(sub).join(p.file_name().unwrap())).unwrap();
            }
        }
    }
    for p in safecast::record::list_rollouts(&from.join("rollouts")).unwrap() {
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        if keep(&name) {
            std::fs::copy(&p, to.join("rollouts").join(&name)).unwrap();
        }
    }
}

/// Debian's Chromium, or `None` (a failure under `CI=true`).
fn chromium() -> Option<PathBuf> {
    let found = ["chromium", "chromium-browser"].iter().find_map(|name| {
        std::env::var_os("PATH").and_then(|paths| {
            std::env::split_paths(&paths)
                .map(|d| d.join(name))
                .find(|p| p.is_file())
        })
    });
    if found.is_none() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "chromium is missing (`.ci/setup` installs Debian's package)"
        );
        eprintln!("SKIP: chromium is not installed; the browser test did not run");
    }
    found
}

fn headless(chromium: &Path, profile: &Path) -> Command {
    let mut c = Command::new(chromium);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--enable-logging=stderr",
        "--v=0",
        "--virtual-time-budget=10000",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

/// Console messages Chromium logged for the page (it logs every level as `INFO:CONSOLE`; the
/// page writes nothing to the console, so any is a failure).
fn console_messages(stderr: &str) -> Vec<String> {
    stderr
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect()
}

/// The page of the campaign opens in headless Chromium: every section is there, every image
/// loads, nothing logs an error, and a screenshot is taken.
#[test]
fn the_page_opens_in_a_real_browser() {
    let dir = campaign();
    let index = dir.join("report/index.html");
    let html = std::fs::read_to_string(&index).unwrap();
    for id in SECTIONS {
        assert!(
            html.contains(&format!("<section id=\"{id}\">")),
            "section {id}"
        );
    }
    assert!(
        html.contains("| C4 |") || html.contains("<td>C4</td>"),
        "Table 1 is on the page"
    );
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "nothing from the network"
    );
    let clips = common::files_with_ext(&dir.join("report/gallery"), "png");
    assert!(!clips.is_empty(), "the gallery has clips");
    let Some(chromium) = chromium() else { return };
    let profile = tempfile::tempdir().unwrap();
    let url = format!(
        "file://{}#selftest",
        index.canonicalize().unwrap().display()
    );
    let out = headless(&chromium, profile.path())
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    let dom = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let start = dom
        .find("SELFTEST ")
        .unwrap_or_else(|| panic!("no self-check result:\n{stderr}"));
    let end = dom[start..].find(" END").unwrap() + start;
    let json = dom[start + 9..end]
        .replace("&quot;", "\"")
        .replace("&amp;", "&");
    let r: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(r["sections"], SECTIONS.len(), "{r}");
    assert_eq!(r["missing_sections"], serde_json::json!([]), "{r}");
    assert_eq!(r["not_loaded"], serde_json::json!([]), "{r}");
    assert_eq!(r["errors"], serde_json::json!([]), "{r}");
    let images = r["images"].as_u64().unwrap() as usize;
    assert!(images >= clips.len() + 3, "clips and plots are images: {r}");
    assert_eq!(console_messages(&stderr), Vec::<String>::new());

    let shot = profile.path().join("page.png");
    let out = headless(&chromium, profile.path())
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1280,2000")
        .arg(format!(
            "file://{}",
            index.canonicalize().unwrap().display()
        ))
        .output()
        .unwrap();
    assert!(shot.exists(), "no screenshot: {}", text(&out));
    let img = image::open(&shot).unwrap();
    assert_eq!((img.width(), img.height()), (1280, 2000));
}

/// Replayed evaluation episodes equal their records: label, steps and the end-effector path
/// bit for bit; and the replays carry both cameras' frames at every inference.
#[test]
fn replays_equal_their_records() {
    use safecast::campaign::{CampaignConfig, Resolved, Stage};
    let dir = campaign();
    let cfg: CampaignConfig =
        toml::from_str(&std::fs::read_to_string(dir.join("campaign.toml")).unwrap()).unwrap();
    let c = Resolved::new(
        cfg,
        safecast::task::default_suite_dir(),
        safecast::perturb::default_dir(),
    )
    .unwrap();
    let jobs: Vec<_> = c.jobs.iter().filter(|j| j.stage == Stage::Eval).collect();
    assert_eq!(jobs.len(), 6);
    let records: Vec<_> = jobs
        .iter()
        .map(|j| {
            safecast::record::read_rollout(&dir.join(format!("rollouts/{}.mcap", j.stem())))
                .unwrap()
        })
        .collect();
    let pairs: Vec<_> = jobs.iter().copied().zip(records.iter()).collect();
    let scratch = tempfile::tempdir().unwrap();
    let library = safecast::scene::AssetLibrary::bundled();
    let out = safecast::campaign::replay::replay(
        &c,
        &safecast::policy::PolicyConfig::default(),
        &library,
        &pairs,
        scratch.path(),
        2,
    );
    for (r, rec) in out.into_iter().zip(&records) {
        let r = r.unwrap();
        assert!(r.check.matches(), "{}", r.check.text());
        assert_eq!(r.record.steps, rec.steps, "every step's record is equal");
        let inferences = rec.hidden.len();
        for cam in ["agentview", "eye_in_hand"] {
            let n = r.record.frames.iter().filter(|f| f.camera == cam).count();
            assert_eq!(n, inferences, "{cam} frames of {}", rec.meta.id);
        }
    }
}

/// `safecast video` replays a record into an APNG with the score strip, and refuses other
/// formats.
#[test]
fn video_writes_an_animated_png() {
    let dir = campaign();
    let rec = safecast::record::list_rollouts(&dir.join("rollouts"))
        .unwrap()
        .into_iter()
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("eval__")
        })
        .unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let out_path = tmp.path().join("clip.png");
    let out = assert_ok(
        &common::safecast()
            .arg("video")
            .arg(&rec)
            .arg("--out")
            .arg(&out_path)
            .arg("--score")
            .arg(dir.join("detector"))
            .output()
            .unwrap(),
    );
    assert!(
        out.contains("from replay") && out.contains("replay matches"),
        "{out}"
    );
    let inferences = safecast::record::read_rollout(&rec).unwrap().hidden.len();
    let dec = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&out_path).unwrap(),
    ));
    let reader = dec.read_info().unwrap();
    let info = reader.info();
    assert_eq!((info.width, info.height), (256, 128 + 56));
    let frames = info.animation_control.unwrap().num_frames as usize;
    assert!(
        frames > 1 && frames <= inferences,
        "{frames} frames, {inferences} inferences"
    );

    // A record with frames (`--record-images`) is not replayed; one camera gives one tile.
    let recorded = tmp.path().join("recorded");
    assert_ok(
        &common::safecast()
            .args([
                "rollout",
                "--policy",
                "reference",
                "--task",
                "0",
                "--init",
                "40",
            ])
            .args(["--record-images", "--out"])
            .arg(&recorded)
            .output()
            .unwrap(),
    );
    let file = common::files_with_ext(&recorded, "mcap").remove(0);
    let one = tmp.path().join("one.apng");
    let out = assert_ok(
        &common::safecast()
            .arg("video")
            .arg(&file)
            .args(["--camera", "eye_in_hand", "--out"])
            .arg(&one)
            .output()
            .unwrap(),
    );
    assert!(out.contains("from recorded frames"), "{out}");
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&one).unwrap()));
    let reader = dec.read_info().unwrap();
    assert_eq!(
        (reader.info().width, reader.info().height),
        (128, 128),
        "no strip without --score"
    );

    let bad = common::safecast()
        .arg("video")
        .arg(&rec)
        .arg("--out")
        .arg(tmp.path().join("clip.mp4"))
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(
        text(&bad).contains("clip.mp4") && text(&bad).contains("animated PNG"),
        "{}",
        text(&bad)
    );
}

/// A directory that is not a campaign, a campaign without its evaluation stage and a
/// campaign whose frames cannot be had each get a page that says what is missing (exit 1);
/// a missing directory and a foreign index.html are errors (exit 2).
#[test]
fn bad_input_gets_a_page_that_says_what_is_missing() {
    let dir = campaign();
    let tmp = tempfile::tempdir().unwrap();

    let plain = tmp.path().join("plain");
    std::fs::create_dir_all(&plain).unwrap();
    std::fs::write(plain.join("notes.txt"), "x").unwrap();
    let out = report(&plain);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(
        text(&out).contains("not a campaign directory"),
        "{}",
        text(&out)
    );
    let page = std::fs::read_to_string(plain.join("report/index.html")).unwrap();
    assert!(page.contains("Missing from this page") && page.contains("campaign.toml is missing"));
    for id in SECTIONS {
        assert!(
            page.contains(&format!("<section id=\"{id}\">")),
            "section {id}"
        );
    }

    let no_eval = tmp.path().join("no_eval");
    copy_campaign(dir, &no_eval, |name| !name.starts_with("eval__"));
    let out = report(&no_eval);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("no evaluation stage"), "{}", text(&out));
    let page = std::fs::read_to_string(no_eval.join("report/index.html")).unwrap();
    assert!(page.contains("no evaluation stage") && page.contains("No evaluation rollouts"));

    let remote = tmp.path().join("remote");
    copy_campaign(dir, &remote, |_| true);
    let toml = std::fs::read_to_string(remote.join("campaign.toml")).unwrap();
    std::fs::write(
        remote.join("campaign.toml"),
        toml.replace("policy = \"reference\"", "policy = \"ws://127.0.0.1:9\""),
    )
    .unwrap();
    let out = report(&remote);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("behind a server"), "{}", text(&out));
    let page = std::fs::read_to_string(remote.join("report/index.html")).unwrap();
    assert!(page.contains("frames missing: "), "the cards say so");
    assert!(!common::files_with_ext(&remote.join("report/gallery"), "png").is_empty());
    let rec = safecast::record::list_rollouts(&remote.join("rollouts"))
        .unwrap()
        .into_iter()
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("eval__")
        })
        .unwrap();
    let out = common::safecast()
        .arg("video")
        .arg(&rec)
        .arg("--out")
        .arg(tmp.path().join("v.png"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).contains("no camera frames"), "{}", text(&out));

    let out = report(&tmp.path().join("absent"));
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).contains("not a directory"), "{}", text(&out));
    let foreign = tmp.path().join("foreign");
    std::fs::create_dir_all(foreign.join("report")).unwrap();
    std::fs::write(foreign.join("report/index.html"), "<html>mine</html>").unwrap();
    let out = report(&foreign);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out).contains("was not written by"), "{}", text(&out));
    assert_eq!(
        std::fs::read_to_string(foreign.join("report/index.html")).unwrap(),
        "<html>mine</html>",
        "left as it was"
    );
}
