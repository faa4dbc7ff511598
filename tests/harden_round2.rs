//! Hardening, round 2 (issue 28): one test per class through the real binary, asserting the
//! exit code and that the message names the file and the field (`docs/hardening.md`).

mod common;

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{Server, assert_ok, safecast, start};
use serde_json::{Value, json};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2 (an error, not a signal or a panic) with every one of `want` in the message.
fn assert_error(o: &Output, want: &[&str]) -> String {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "status {:?}: {e}", o.status);
    for w in want {
        assert!(e.contains(w), "no `{w}` in: {e}");
    }
    e
}

/// A 64-d synthetic dataset (the width `scripted-noise` serves) and a detector fitted on it.
fn dataset_and_detector(dir: &Path) -> (PathBuf, PathBuf) {
    let mut spec = safecast::dataset::synth::SynthSpec::demo(5);
    spec.dim = 64;
    let ds = spec.generate().unwrap();
    let data = dir.join("data");
    ds.write(&data).unwrap();
    let mut cfg = safecast::eval::experiment::ExperimentConfig {
        seeds: 1,
        ..Default::default()
    };
    cfg.probe.hidden_units = 16;
    cfg.probe.max_epochs = 20;
    let plan = cfg.plan(None).unwrap();
    let det = safecast::detector::fit(&ds, &plan, "C4", 0, 0.2, |_| {}).unwrap();
    let out = dir.join("detector");
    det.save(&out).unwrap();
    (data, out)
}

fn edit_json(path: &Path, edit: impl FnOnce(&mut Value)) {
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn score(det: &Path, input: &Path) -> Output {
    safecast()
        .args(["detector", "score", "--detector"])
        .arg(det)
        .arg(input)
        .output()
        .unwrap()
}

/// A LeRobot dataset of one real episode of `frames` frames whose `meta/episodes.jsonl`
/// claims `length`.
fn lerobot_dir(dir: &Path, frames: usize, length: u64) -> PathBuf {
    use safecast::demos::parquet::{EncodedRow, EpisodePlace, encode_png, write_episode};
    let out = dir.join("demos");
    let png = encode_png(&safecast::policy::Image::black(32, 32)).unwrap();
    let rows: Vec<EncodedRow> = (0..frames)
        .map(|t| EncodedRow {
            png: [png.clone(), png.clone()],
            vectors: vec![vec![t as f32 * 0.01; 8], vec![0.1; 7], vec![0.0; 6]],
        })
        .collect();
    let place = EpisodePlace {
        episode_index: 0,
        first_index: 0,
        task_index: 0,
    };
    let episode = out.join(safecast::demos::lerobot::episode_path(0));
    write_episode(&episode, &rows, place).unwrap();
    let totals = safecast::demos::lerobot::Totals {
        episodes: 1,
        frames,
        tasks: 1,
    };
    std::fs::create_dir_all(out.join("meta")).unwrap();
    let info = safecast::demos::lerobot::info(32, true, totals);
    std::fs::write(out.join("meta/info.json"), info.to_string()).unwrap();
    let line = json!({"episode_index": 0, "tasks": ["pick"], "length": length});
    std::fs::write(out.join("meta/episodes.jsonl"), format!("{line}\n")).unwrap();
    std::fs::write(
        out.join("meta/tasks.jsonl"),
        "{\"task_index\": 0, \"task\": \"pick\"}\n",
    )
    .unwrap();
    out
}

const TINY_TRAIN: &str = "[train]\nepochs = 1\nbatch_size = 8\nval_every = 0\n\n\
     [net]\nimage_px = 32\ntoken_dim = 16\ntoken_mlp_dim = 16\nkeypoints = 4\n\
     prompt_buckets = 32\nhidden_dim = 32\n";

/// Class 1: sizes a file claims are checked, with checked arithmetic, against the bytes
/// present before anything is allocated or indexed.
#[test]
fn claimed_sizes_are_checked_against_the_bytes_present() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, det) = dataset_and_detector(tmp.path());
    assert_ok(&score(&det, &data));
    let cases: [(&str, Value, &str); 4] = [
        // steps × hidden_dim × 4 wraps around u64 (the SIGSEGV of the issue).
        ("steps", json!(1u64 << 62), "`steps`"),
        ("steps", json!(1_000_000_000u64), "`steps`"),
        ("tokens", json!(u64::MAX), "`steps`"),
        ("hidden_dim", json!(1u64 << 61), "`steps`"),
    ];
    for (field, value, named) in cases {
        let bad = tmp.path().join(format!("bad-{field}-{value}"));
        common::copy_tree(&data, &bad);
        edit_json(&bad.join("manifest.json"), |m| {
            if field == "hidden_dim" {
                m["hidden_dim"] = value.clone();
            } else {
                m["rollouts"][0][field] = value.clone();
            }
        });
        let e = assert_error(&score(&det, &bad), &["manifest.json", named]);
        assert!(
            e.contains("overflows") || e.contains("bytes are left"),
            "{field}: {e}"
        );
    }
    // A demonstration's `length` of 1e12: checked against the parquet file's rows.
    let demos = lerobot_dir(tmp.path(), 4, 1_000_000_000_000);
    let cfg = tmp.path().join("tiny.toml");
    std::fs::write(&cfg, TINY_TRAIN).unwrap();
    let o = safecast()
        .args(["policy", "train"])
        .arg(&cfg)
        .arg("--demos")
        .arg(&demos)
        .arg("--out")
        .arg(tmp.path().join("model"))
        .output()
        .unwrap();
    assert_error(
        &o,
        &[
            "episodes.jsonl",
            "line 1",
            "`length` = 1000000000000",
            "4 rows",
        ],
    );
}

/// Class 8: `detector.json` is validated on load by every verb that loads one.
#[test]
fn a_nonsensical_detector_is_refused_by_every_verb_that_loads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, det) = dataset_and_detector(tmp.path());
    let cases: [(&str, Value); 6] = [
        ("band_sigma", json!([-1.0])),
        ("band_mu", json!([])),
        ("alpha", json!(1.5)),
        ("alpha", json!(0.0)),
        ("hidden_dim", json!(0)),
        ("calibration_successes", json!(0)),
    ];
    for (i, (field, value)) in cases.into_iter().enumerate() {
        let bad = tmp.path().join(format!("det{i}"));
        common::copy_tree(&det, &bad);
        edit_json(&bad.join("detector.json"), |d| {
            d[field] = value.clone();
            if field == "band_sigma" {
                d["band_mu"] = json!([0.0]);
            }
        });
        let named: Vec<String> = vec!["detector.json".into(), format!("`{field}`")];
        let want: Vec<&str> = named.iter().map(String::as_str).collect();
        let want = &want[..];
        assert_error(&score(&bad, &data), want);
        let o = safecast()
            .args(["monitor", "--port", "0", "--upstream", "ws://127.0.0.1:9"])
            .arg("--detector")
            .arg(&bad)
            .output()
            .unwrap();
        assert_error(&o, want);
        if i == 0 {
            let o = safecast()
                .args([
                    "rollout",
                    "--policy",
                    "reference",
                    "--task",
                    "0",
                    "--init",
                    "0",
                ])
                .arg("--monitor")
                .arg(&bad)
                .output()
                .unwrap();
            assert_error(&o, want);
            let o = safecast()
                .args(["campaign", "--policy", "reference", "--out"])
                .arg(tmp.path().join("campaign"))
                .arg("--monitor")
                .arg(&bad)
                .output()
                .unwrap();
            assert_error(&o, want);
        }
    }
}

/// Class 3: durations, sizes and counts are checked where they are parsed, by one parser per
/// kind shared by every verb.
#[test]
fn out_of_range_numbers_are_usage_errors_in_every_verb() {
    let cases: [(&[&str], &str); 8] = [
        (
            &[
                "monitor",
                "--detector",
                "x",
                "--upstream",
                "ws://h:1",
                "--timeout-secs",
                "1e20",
            ],
            "--timeout-secs",
        ),
        (
            &[
                "monitor",
                "--detector",
                "x",
                "--upstream",
                "ws://h:1",
                "--max-connections",
                "0",
            ],
            "--max-connections",
        ),
        (&["serve", "--max-connections", "1e9"], "--max-connections"),
        (
            &["campaign", "--out", "x", "--policy-server-timeout", "inf"],
            "--policy-server-timeout",
        ),
        (&["rollout", "--jobs", "0"], "--jobs"),
        (
            &["rollout", "--max-steps", "18446744073709551615"],
            "--max-steps",
        ),
        (&["render", "--task", "0", "--size", "100000"], "--size"),
        (
            &["demos", "--out", "x", "--dart-noise", "NaN"],
            "--dart-noise",
        ),
    ];
    for (args, flag) in cases {
        let o = safecast().args(args).output().unwrap();
        assert_error(&o, &[flag]);
    }
}

/// Class 5: an output that is there is refused, naming it, and left byte-identical;
/// `--force` replaces it.
#[test]
fn existing_outputs_are_refused_unless_forced() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, det) = dataset_and_detector(tmp.path());
    let read_all = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        v.sort();
        v
    };
    // detector fit --out
    let before = read_all(&det);
    let exp = tmp.path().join("small.toml");
    std::fs::write(&exp, "[probe]\nhidden_units = 16\nmax_epochs = 20\n").unwrap();
    let fit = |force: bool| {
        let mut c = safecast();
        c.args(["detector", "fit", "--seed", "3", "--experiment"])
            .arg(&exp)
            .arg("--data")
            .arg(&data)
            .arg("--out")
            .arg(&det);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    assert_error(
        &fit(false),
        &["detector.json", "--force", det.to_str().unwrap()],
    );
    assert_eq!(
        read_all(&det),
        before,
        "a refusal leaves the detector as it was"
    );
    assert_ok(&fit(true));
    assert_ne!(read_all(&det), before, "--force replaces it (seed 3)");
    // import … --out
    let before = read_all(&data);
    let import = |force: bool| {
        let mut c = safecast();
        c.args(["import", "synthetic", "--seed", "9", "--out"])
            .arg(&data);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    assert_error(&import(false), &["manifest.json", "--force"]);
    assert_eq!(read_all(&data), before);
    assert_ok(&import(true));
    assert_ne!(read_all(&data), before);
    let npz = tmp.path().join("npz");
    assert_ok(
        &safecast()
            .args(["import", "synthetic", "--npz", "--out"])
            .arg(&npz)
            .output()
            .unwrap(),
    );
    let o = safecast()
        .args(["import", "npz"])
        .arg(&npz)
        .arg("--out")
        .arg(&data)
        .output()
        .unwrap();
    assert_error(&o, &["manifest.json", "--force"]);
    assert_eq!(read_all(&data).len(), 4);
    // policy train --out a directory of finished weights (like models/learned).
    let demos = lerobot_dir(tmp.path(), 8, 8);
    let cfg = tmp.path().join("tiny.toml");
    std::fs::write(&cfg, TINY_TRAIN).unwrap();
    let model = tmp.path().join("weights");
    std::fs::create_dir_all(&model).unwrap();
    std::fs::write(model.join("model.safetensors"), b"shipped weights").unwrap();
    std::fs::write(model.join("card.json"), b"{\"shipped\": true}").unwrap();
    let before = read_all(&model);
    let train = |force: bool| {
        let mut c = safecast();
        c.args(["policy", "train", "--quiet"])
            .arg(&cfg)
            .arg("--demos")
            .arg(&demos)
            .arg("--out")
            .arg(&model);
        if force {
            c.arg("--force");
        }
        c.output().unwrap()
    };
    assert_error(
        &train(false),
        &["model.safetensors", "card.json", "--force"],
    );
    assert_eq!(read_all(&model), before, "the weights are untouched");
    assert_ok(&train(true));
    assert_ne!(
        std::fs::read(model.join("model.safetensors")).unwrap(),
        b"shipped weights"
    );
    // The same config again resumes (nothing left to train) rather than being refused.
    let text = assert_ok(&train(false));
    assert!(text.contains("(1 resumed)"), "{text}");
}

/// Class 11: a FIFO (or any special file) where a regular file belongs is refused at once,
/// not read until a writer comes.
#[test]
fn special_files_are_refused_without_hanging() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("npz");
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("index.jsonl");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let t0 = Instant::now();
    let mut child = safecast()
        .args(["import", "npz"])
        .arg(&dir)
        .arg("--out")
        .arg(tmp.path().join("out"))
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("import hangs on a FIFO index.jsonl");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let o = child.wait_with_output().unwrap();
    assert_eq!(status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("index.jsonl") && e.contains("a FIFO"), "{e}");
    // The BDDL reader and the dataset reader go through the same opener.
    let o = safecast()
        .args(["bddl", "check"])
        .arg(&fifo)
        .output()
        .unwrap();
    assert!(
        stderr(&o).contains("not a regular file")
            || String::from_utf8_lossy(&o.stdout).contains("not a regular file"),
        "{}",
        stderr(&o)
    );
}

/// Starts `args` under `ulimit -n 256` (through `sh`), as `common::start` does.
fn start_limited(args: &[String]) -> Server {
    let mut script = String::from("ulimit -n 256 && exec \"$0\"");
    for i in 0..args.len() {
        script.push_str(&format!(" \"${}\"", i + 1));
    }
    let mut cmd = Command::new("sh");
    cmd.arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_safecast"))
        .args(args);
    start(cmd)
}

/// 300 TCP connections that never send a byte, then `safecast ping`; the elapsed seconds.
fn ping_through_idle_sockets(url: &str) -> f64 {
    let addr = url.trim_start_matches("ws://").to_string();
    let sock: std::net::SocketAddr = addr.parse().unwrap();
    let idle: Vec<TcpStream> = (0..300)
        .filter_map(|_| TcpStream::connect_timeout(&sock, Duration::from_secs(2)).ok())
        .collect();
    assert!(
        idle.len() >= 250,
        "only {} idle connections opened",
        idle.len()
    );
    let t0 = Instant::now();
    let mut child = safecast()
        .args(["ping", "--n", "1", "--render-px", "32", "--policy", url])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // A generous deadline: this checks behaviour (the ping is served), not speed.
    while child.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let o = child.wait_with_output().unwrap();
    let secs = t0.elapsed().as_secs_f64();
    assert_ok(&o);
    drop(idle);
    secs
}

/// Class 4: idle connections count toward `--max-connections` from the moment they are
/// accepted, the oldest unfinished handshake gives way, and handshakes have a deadline; so
/// 300 idle sockets under `ulimit -n 256` starve neither `serve` nor `monitor`.
#[test]
fn idle_sockets_starve_neither_serve_nor_monitor() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, det) = dataset_and_detector(tmp.path());
    let up = start_limited(&[
        "serve".into(),
        "--policy".into(),
        "scripted-noise".into(),
        "--port".into(),
        "0".into(),
    ]);
    let secs = ping_through_idle_sockets(&up.url);
    eprintln!("serve: ping through 300 idle sockets in {secs:.2} s");
    let mon = start_limited(&[
        "monitor".into(),
        "--port".into(),
        "0".into(),
        "--upstream".into(),
        up.url.clone(),
        "--detector".into(),
        det.display().to_string(),
    ]);
    let secs = ping_through_idle_sockets(&mon.url);
    eprintln!("monitor: ping through 300 idle sockets in {secs:.2} s");
}

/// Class 2: model and probe sizes are estimated before anything is allocated; a run that
/// cannot fit is refused with the estimate and the limit.
#[test]
fn sizes_that_cannot_fit_are_refused_with_the_estimate_and_the_limit() {
    let tmp = tempfile::tempdir().unwrap();
    for (i, net) in [
        "image_px = 4096\npatch_px = 1\n",
        "image_px = 4096\npatch_px = 4096\ntoken_dim = 4096\ntoken_mlp_dim = 4096\n\
         keypoints = 4096\nprompt_buckets = 4096\nlang_dim = 4096\nstate_dim = 4096\n\
         hidden_dim = 4096\nhorizon = 4096\n",
    ]
    .into_iter()
    .enumerate()
    {
        let cfg = tmp.path().join(format!("net{i}.toml"));
        std::fs::write(&cfg, format!("[net]\n{net}")).unwrap();
        let o = safecast()
            .args(["policy", "train"])
            .arg(&cfg)
            .arg("--demos")
            .arg(tmp.path().join("no-demos-needed"))
            .arg("--out")
            .arg(tmp.path().join("model"))
            .output()
            .unwrap();
        assert_error(
            &o,
            &[
                cfg.to_str().unwrap(),
                "`net`",
                "GiB",
                "the limit is 32.0 GiB",
            ],
        );
    }
    let (data, _) = dataset_and_detector(tmp.path());
    let exp = tmp.path().join("wide.toml");
    std::fs::write(&exp, "seeds = 1\n[probe]\nhidden_units = 100000000\n").unwrap();
    let o = safecast()
        .arg("experiment")
        .arg(&exp)
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(tmp.path().join("report"))
        .output()
        .unwrap();
    assert_error(&o, &["`hidden_units`", "GiB", "the limit is 32 GiB"]);
}

/// Class 9: a goal that already holds in the initial state is reported by `bddl check` and
/// refused by a rollout (aborted, `goal_at_start`), never counted a success.
#[test]
fn a_goal_that_holds_at_the_start_is_reported_and_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let name = "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate";
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bddl/libero_spatial")
        .join(format!("{name}.bddl"));
    let src = std::fs::read_to_string(&shipped).unwrap();
    let trivial = src.replace(
        "(On akita_black_bowl_1 main_table_between_plate_ramekin_region)",
        "(On akita_black_bowl_1 plate_1)",
    );
    assert_ne!(trivial, src);
    let suite = tmp.path().join("suite");
    std::fs::create_dir_all(&suite).unwrap();
    let file = suite.join(format!("{name}.bddl"));
    std::fs::write(&file, &trivial).unwrap();
    std::fs::write(suite.join("order.txt"), format!("{name}.bddl\n")).unwrap();

    let o = safecast()
        .args(["bddl", "check"])
        .arg(&shipped)
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains(&format!("{}: ok", shipped.display())), "{out}");
    assert!(
        out.contains(&format!(
            "{}: `:goal` already holds at init 0",
            file.display()
        )),
        "{out}"
    );
    // Parsing alone (`--inits 0`) does not look at the scene.
    let o = safecast()
        .args(["bddl", "check", "--inits", "0"])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));

    let rollouts = tmp.path().join("rollouts");
    let o = safecast()
        .args(["rollout", "--task", "0", "--init", "0", "--suite"])
        .arg(&suite)
        .arg("--out")
        .arg(&rollouts)
        .output()
        .unwrap();
    assert_ok(&o);
    let files = safecast::record::list_rollouts(&rollouts).unwrap();
    assert_eq!(files.len(), 1);
    let rec = safecast::record::read_rollout(&files[0]).unwrap();
    assert_eq!(rec.meta.label, safecast::record::Label::Aborted);
    assert_eq!(rec.meta.steps, 0);
    assert!(
        rec.meta.termination.starts_with("goal_at_start"),
        "{}",
        rec.meta.termination
    );
}

/// Class 10: a frame larger than the 512 px default buffer, up to `--size`'s 1024 px limit,
/// is rendered at the size asked (the scene's offscreen buffer is sized to it), not refused
/// with MuJoCo's framebuffer error; above the limit it is a usage error naming the flag.
#[test]
fn render_sizes_up_to_the_limit_are_rendered() {
    let tmp = tempfile::tempdir().unwrap();
    for size in [700u32, 1024] {
        let out = tmp.path().join(format!("f{size}.png"));
        let o = safecast()
            .args([
                "render",
                "--task",
                "0",
                "--size",
                &size.to_string(),
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap();
        assert_ok(&o);
        let img = image::open(&out).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (size, size));
        let first = img.get_pixel(0, 0);
        assert!(
            img.pixels().any(|p| p != first),
            "a {size} px frame of one colour"
        );
    }
    let o = safecast()
        .args(["render", "--task", "0", "--size", "1025", "--out"])
        .arg(tmp.path().join("x.png"))
        .output()
        .unwrap();
    assert_error(&o, &["--size"]);
}
