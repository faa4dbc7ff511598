//! Property tests of every reader of user input (issue 14): the BDDL parser, perturbation,
//! campaign and policy TOML, the msgpack-numpy decoder, the MCAP reader, NPZ import, the
//! parquet reader and the DTW CSV reader; and (issue 28, [`claims`]) the readers of files that
//! claim sizes: the dataset manifest, LeRobot's `meta/` and `detector.json`. Inputs are
//! arbitrary bytes and structured mutations of the shipped files;
//! the property is that each returns a `Result`, never panics, and allocates at most
//! [`MEMORY_BOUND`] plus a small multiple of the input on the way.
//!
//! `cargo test --release` runs [`CASES`] cases per target (seconds each);
//! `cargo test --release -- --ignored` runs [`LONG_CASES`] (see `docs/hardening.md` for the
//! times measured). The generator is seeded, so runs are reproducible.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;

mod claims;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// Cases per target in normal runs.
pub const CASES: u32 = 10_000;
/// Cases per target under `--ignored`.
pub const LONG_CASES: u32 = 1_000_000;
/// Peak extra memory one call may allocate, besides 64 bytes per input byte.
pub const MEMORY_BOUND: usize = 64 << 20;
/// The MCAP reader's allowance on top: mcap 0.26 parses records with binrw, which reserves a
/// string field's claimed u32 length before reading it. The reservation is address space that
/// is never touched (the read stops at the end of the record, at most [`MAX_CHUNK_BYTES`]
/// inside a chunk), so it is bounded by `u32::MAX` and costs no memory.
///
/// [`MAX_CHUNK_BYTES`]: crate::record::MAX_CHUNK_BYTES
pub const MCAP_STRING_RESERVE: usize = u32::MAX as usize;

/// The system allocator, counting the live and peak bytes allocated by each thread.
struct Counting;

thread_local! {
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
}

fn grew(n: usize) {
    let _ = LIVE.try_with(|live| {
        let v = live.get().saturating_add(n);
        live.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

fn shrank(n: usize) {
    let _ = LIVE.try_with(|live| live.set(live.get().saturating_sub(n)));
}

// SAFETY: every call is forwarded to `System` with the caller's arguments; the counters are
// const-initialised thread locals, so counting allocates nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: the caller's layout, forwarded.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        grew(layout.size());
        // SAFETY: the caller's layout, forwarded.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        shrank(layout.size());
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        grew(new_size);
        shrank(layout.size());
        // SAFETY: `ptr` was allocated by `System` with `layout`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Runs `f` and returns its result with the peak bytes it had allocated at once.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let start = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(start));
    let out = f();
    let peak = PEAK.with(Cell::get).saturating_sub(start);
    (out, peak)
}

/// Tokens spliced in by mutations: syntax, hostile numbers, keywords of the formats.
const TOKENS: &[&str] = &[
    "(",
    ")",
    "((((((((",
    ")))",
    " ",
    "\n",
    ";",
    "#",
    ",",
    "-",
    "=",
    "[",
    "]",
    "{",
    "}",
    "\"",
    "1e308",
    "-1e308",
    "NaN",
    "nan",
    "inf",
    "-inf",
    "0",
    "-1",
    "18446744073709551615",
    "4294967295",
    "0.5",
    "1e-320",
    ":goal",
    ":ranges",
    "(Not ",
    "(And ",
    "(Or)",
    ":target",
    "seeds",
    "level",
    "[[",
    "\u{0}",
    "\u{feff}",
    "é",
    "\\",
    "'''",
    "true",
];

/// A list of edits applied to a base input: delete, insert a token, replace with a token,
/// duplicate a slice, or flip a byte; positions are taken modulo the length.
fn mutations(base: &'static [u8]) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec((any::<usize>(), 0u8..5, 0..TOKENS.len(), 0usize..64), 1..8).prop_map(
        move |edits| {
            let mut v = base.to_vec();
            for (at, op, token, len) in edits {
                let n = v.len();
                let at = if n == 0 { 0 } else { at % n };
                let end = (at + len).min(n);
                match op {
                    0 => {
                        v.drain(at..end);
                    }
                    1 => {
                        v.splice(at..at, TOKENS[token].bytes());
                    }
                    2 => {
                        v.splice(at..end, TOKENS[token].bytes());
                    }
                    3 => {
                        let slice = v[at..end].to_vec();
                        v.splice(at..at, slice.into_iter().cycle().take(len * 8));
                    }
                    _ => {
                        if let Some(b) = v.get_mut(at) {
                            *b ^= 1 << (len % 8);
                        }
                    }
                }
            }
            v
        },
    )
}

/// Arbitrary bytes (a quarter of the cases) or mutations of one of `bases`.
fn inputs(bases: Vec<&'static [u8]>) -> BoxedStrategy<Vec<u8>> {
    let mutated = prop::sample::select(bases).prop_flat_map(mutations);
    prop_oneof![
        1 => prop::collection::vec(any::<u8>(), 0..512),
        3 => mutated,
    ]
    .boxed()
}

/// Runs `check` on `cases` inputs from a seeded generator; the property holds when `check`
/// returns without panicking and the call stays within the memory bound.
fn run(cases: u32, bases: Vec<&'static [u8]>, check: impl Fn(&[u8]), extra_bound: usize) {
    run_with(cases, inputs(bases), check, extra_bound);
}

/// [`run`] over any strategy of byte inputs.
fn run_with(
    cases: u32,
    strategy: impl Strategy<Value = Vec<u8>>,
    check: impl Fn(&[u8]),
    extra_bound: usize,
) {
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2_000,
        ..Config::default()
    };
    let mut runner =
        TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha));
    let outcome = runner.run(&strategy, |bytes| {
        let ((), peak) = peak_during(|| check(&bytes));
        let bound = MEMORY_BOUND + 64 * bytes.len() + extra_bound;
        if peak > bound {
            return Err(TestCaseError::fail(format!(
                "allocated {peak} bytes at once for {} input bytes (bound {bound})",
                bytes.len()
            )));
        }
        Ok(())
    });
    if let Err(e) = outcome {
        panic!("{e}");
    }
}

fn leak(v: Vec<u8>) -> &'static [u8] {
    Box::leak(v.into_boxed_slice())
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

// --- the targets ------------------------------------------------------------------------------

fn bddl_bases() -> Vec<&'static [u8]> {
    crate::task::TaskRegistry::load_default()
        .unwrap()
        .tasks
        .iter()
        .map(|t| leak(std::fs::read(&t.path).unwrap()))
        .collect()
}

fn bddl(bytes: &[u8]) {
    if let Err(e) = crate::bddl::parse(&text(bytes), Path::new("t.bddl")) {
        assert_eq!(e.to_string().lines().count(), 1, "{e}");
    }
}

fn perturbation_bases() -> Vec<&'static [u8]> {
    let mut files = Vec::new();
    let mut stack = vec![crate::perturb::default_dir()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "toml") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
        .iter()
        .map(|p| leak(std::fs::read(p).unwrap()))
        .collect()
}

fn perturbation(bytes: &[u8]) {
    let _ = crate::perturb::parse_perturbation(&text(bytes), Path::new("x.toml"));
}

fn campaign_bases() -> Vec<&'static [u8]> {
    let default = toml::to_string(&crate::campaign::CampaignConfig::default()).unwrap();
    vec![leak(default.into_bytes())]
}

fn campaign(bytes: &[u8]) {
    let Ok(cfg) = toml::from_str::<crate::campaign::CampaignConfig>(&text(bytes)) else {
        return;
    };
    let expand = |id: &str| Ok(vec![id.to_string()]);
    let _ = cfg.plan(10, &expand);
}

fn policy_bases() -> Vec<&'static [u8]> {
    let doc: String = include_str!("policy/config.rs")
        .lines()
        .filter_map(|l| l.strip_prefix("//! "))
        .skip_while(|l| !l.starts_with("[policy]"))
        .take_while(|l| !l.starts_with("```"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(doc.contains("read_timeout_secs"), "{doc}");
    vec![leak(doc.into_bytes())]
}

fn policy(bytes: &[u8]) {
    if let Ok(f) = crate::policy::PolicyConfigFile::parse(&text(bytes), "p.toml") {
        let _ = f.resolve("/nonexistent/p.toml", |_| None);
    }
}

fn msgpack_bases() -> Vec<&'static [u8]> {
    use crate::policy::{Hidden, Image, Inference, Observation, Timing, msgpack_numpy, openpi};
    let reply = Inference {
        actions: vec![[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, -1.0]; 3],
        hidden: Some(Hidden {
            shape: vec![2, 4],
            data: (0..8).map(|i| i as f32).collect(),
        }),
        timing: Timing::default(),
    };
    let obs = Observation {
        agentview: Some(Image::black(4, 4)),
        wrist: None,
        state: [0.0; 8],
        prompt: "pick".into(),
    };
    vec![
        leak(msgpack_numpy::pack(&openpi::inference_to_value(
            &reply,
            "hidden_state",
            1.0,
        ))),
        leak(msgpack_numpy::pack(&openpi::obs_to_value(&obs))),
    ]
}

fn msgpack(bytes: &[u8]) {
    use crate::policy::{msgpack_numpy, openpi};
    if let Ok(v) = msgpack_numpy::unpack(bytes) {
        let _ = msgpack_numpy::decode_array(&v);
        let _ = openpi::value_to_reply(&v, "hidden_state");
        let _ = openpi::value_to_obs(&v);
        let _ = openpi::value_to_json(&v);
    }
}

fn mcap_bases() -> Vec<&'static [u8]> {
    use crate::policy::{Hidden, Image};
    use crate::record::{
        Compression, ImageMode, Label, RecordOptions, RolloutMeta, RolloutWriter, StepRecord,
    };
    let dir = tempfile::tempdir().unwrap();
    let mut out = Vec::new();
    for compression in [Compression::Zstd, Compression::None] {
        let path = dir.path().join("r.mcap");
        let opts = RecordOptions {
            images: ImageMode::Png,
            compression,
            ..RecordOptions::default()
        };
        let mut w = RolloutWriter::create(&path, opts).unwrap();
        for s in 0..6u32 {
            w.write_step(&StepRecord {
                step: s,
                ee_pos_m: [f64::from(s) * 0.01, 0.0, 1.0],
                proprio: [0.5; 8],
                action: [0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
            })
            .unwrap();
            if s % 3 == 0 {
                let h = Hidden {
                    shape: vec![4],
                    data: vec![s as f32, 0.5, -0.25, 1.0],
                };
                w.write_hidden(s, s / 3, &h).unwrap();
                w.write_image("agentview", s, &Image::black(2, 2)).unwrap();
            }
        }
        let meta: RolloutMeta = serde_json::from_value(serde_json::json!({
            "id": "r", "task": "t", "init": 0, "seed": 0, "prompt": "p", "split": "eval",
            "policy_address": "reference", "label": Label::Success, "termination": "goal",
            "steps": 6,
        }))
        .unwrap();
        w.finish(&meta).unwrap();
        out.push(leak(std::fs::read(&path).unwrap()));
    }
    out
}

fn mcap(bytes: &[u8]) {
    let _ = crate::record::read_rollout_bytes(bytes, Path::new("r.mcap"));
}

fn npz_bases() -> Vec<&'static [u8]> {
    use crate::dataset::{Hidden, Label, RolloutData, Split};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.npz");
    let r = RolloutData {
        id: "r".into(),
        task: "t".into(),
        label: Label::Success,
        split: Split::Eval,
        condition: "source".into(),
        hidden: Hidden::Steps {
            steps: 3,
            dim: 2,
            data: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
        },
        ee_pos_m: Some(vec![0.0; 9]),
        actions: Some(vec![0.0; 21]),
    };
    crate::dataset::npz::write_rollout_npz(&path, &r).unwrap();
    vec![leak(std::fs::read(&path).unwrap())]
}

fn npz(bytes: &[u8]) {
    let _ = crate::dataset::npz::read_rollout_npz_bytes(bytes, Path::new("r.npz"));
}

fn parquet_bases() -> Vec<&'static [u8]> {
    use crate::demos::parquet::{EncodedRow, EpisodePlace, encode_png, episode_bytes};
    let png = encode_png(&crate::policy::Image::black(2, 2)).unwrap();
    let place = EpisodePlace {
        episode_index: 0,
        first_index: 0,
        task_index: 0,
    };
    [false, true]
        .into_iter()
        .map(|privileged| {
            let widths = crate::demos::lerobot::vector_features(privileged);
            let rows: Vec<EncodedRow> = (0..3)
                .map(|r| EncodedRow {
                    png: [png.clone(), png.clone()],
                    vectors: widths
                        .iter()
                        .map(|&(_, n)| (0..n).map(|k| (r * n + k) as f32).collect())
                        .collect(),
                })
                .collect();
            leak(episode_bytes(&rows, place).unwrap())
        })
        .collect()
}

/// Every column of the file, read into rows as the LeRobot reader reads them.
fn parquet(bytes: &[u8]) {
    let Ok(f) = crate::parquet::read::File::parse(bytes) else {
        return;
    };
    let _ = f.key_value();
    for i in 0..f.leaves().len() {
        if let Ok(c) = f.column(i) {
            let _ = c.scalar_rows();
            let _ = c.list_rows();
            let _ = c.float_lists();
            let _ = c.byte_rows();
            let _ = c.int_rows();
        }
    }
}

fn csv_bases() -> Vec<&'static [u8]> {
    vec![b"# x,y,z\n0,0,0\n0.01,0.02,0.9\n0.02,0.05,0.95\n-0.1,0.2,1.0\n0.3,-0.4,1.1\n"]
}

fn csv(bytes: &[u8]) {
    if let Ok(points) = crate::dtw::parse_csv(&text(bytes))
        && !points.is_empty()
    {
        let reversed: Vec<_> = points.iter().rev().copied().collect();
        let d = crate::dtw::fastdtw(&points, &reversed, 1).unwrap();
        assert!(d.distance.is_finite());
    }
}

macro_rules! targets {
    ($($name:ident, $long:ident, $bases:ident, $check:ident, $extra:expr;)*) => {$(
        #[test]
        fn $name() {
            run(CASES, $bases(), $check, $extra);
        }

        #[test]
        #[ignore = "long run: cargo test --release -- --ignored"]
        fn $long() {
            let t = std::time::Instant::now();
            run(LONG_CASES, $bases(), $check, $extra);
            eprintln!("{}: {LONG_CASES} cases in {:.1} s", stringify!($name), t.elapsed().as_secs_f64());
        }
    )*};
}

targets! {
    bddl_parser_never_panics, bddl_parser_long, bddl_bases, bddl, 0;
    perturbation_toml_never_panics, perturbation_toml_long, perturbation_bases, perturbation, 0;
    campaign_toml_never_panics, campaign_toml_long, campaign_bases, campaign, 0;
    policy_toml_never_panics, policy_toml_long, policy_bases, policy, 0;
    msgpack_numpy_never_panics, msgpack_numpy_long, msgpack_bases, msgpack, 0;
    mcap_reader_never_panics, mcap_reader_long, mcap_bases, mcap, MCAP_STRING_RESERVE;
    npz_import_never_panics, npz_import_long, npz_bases, npz, 0;
    parquet_reader_never_panics, parquet_reader_long, parquet_bases, parquet, 0;
    dtw_csv_never_panics, dtw_csv_long, csv_bases, csv, 0;
}

#[test]
fn the_memory_counter_sees_allocations() {
    let (v, peak) = peak_during(|| vec![0u8; 10 << 20]);
    assert!(peak >= 10 << 20, "{peak}");
    drop(v);
}
