//! Property tests of the readers whose files claim sizes (issue 28): a dataset's
//! `manifest.json` (with its `.f32` array files), LeRobot's `meta/info.json` and
//! `meta/episodes.jsonl` (with a real parquet episode) and `detector.json`.
//!
//! Half the cases are built from the format's fields with every claimed size drawn from a
//! hostile distribution up to `u64::MAX` (small values, powers of two whose products wrap
//! around u64, `u64::MAX`, any u64), the others mutate a valid file with the hostile tokens of
//! [`super::TOKENS`]. The property of [`super::run_with`]: a `Result`, never a panic, and at
//! most [`super::MEMORY_BOUND`] allocated at once, whatever the claim.

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use serde_json::{Value, json};

use super::{CASES, LONG_CASES, leak, mutations, run_with};

/// A claimed size: mostly small, often a power of two (products of them wrap around u64),
/// sometimes `u64::MAX` or anything.
fn size() -> BoxedStrategy<u64> {
    prop_oneof![
        4 => 0u64..8,
        2 => (0u32..64).prop_map(|k| 1u64 << k),
        1 => (0u32..64).prop_map(|k| (1u64 << k).wrapping_add(1)),
        1 => Just(u64::MAX),
        1 => Just(u64::MAX / 4 + 1),
        2 => any::<u64>(),
    ]
    .boxed()
}

/// A claimed float: ordinary, on the edges of (0, 1), negative, huge or tiny.
fn float() -> BoxedStrategy<f64> {
    prop_oneof![
        3 => -2.0f64..2.0,
        1 => prop::sample::select(vec![0.0, 1.0, -1.0, 1e308, -1e308, 1e-320, 0.5, 5e-324]),
    ]
    .boxed()
}

fn temp_dir() -> PathBuf {
    thread_local! {
        static DIR: tempfile::TempDir = tempfile::tempdir().unwrap();
    }
    DIR.with(|d| d.path().to_path_buf())
}

/// Splits a case into its parts at NUL bytes (`n` parts; missing ones are empty).
fn parts(bytes: &[u8], n: usize) -> Vec<&[u8]> {
    let mut out: Vec<&[u8]> = bytes.splitn(n, |&b| b == 0).collect();
    out.resize(n, &[]);
    out
}

// --- dataset manifest ---------------------------------------------------------------------

fn manifest_json(hidden_dim: u64, rollouts: &[(u64, Option<u64>, bool, bool)]) -> Value {
    let rs: Vec<Value> = rollouts
        .iter()
        .enumerate()
        .map(|(i, &(steps, tokens, ee, act))| {
            let mut r = json!({
                "id": format!("r{i}"), "task": "t", "label": "failure", "split": "eval",
                "condition": "source", "steps": steps, "has_ee_pos": ee, "has_actions": act,
            });
            if let Some(k) = tokens {
                r["tokens"] = json!(k);
            }
            r
        })
        .collect();
    json!({"format": "safecast-dataset", "version": 1, "hidden_dim": hidden_dim, "rollouts": rs})
}

/// Three bytes (the array files' lengths in f32 values), then the manifest.
fn dataset_cases() -> BoxedStrategy<Vec<u8>> {
    let structured = (
        any::<[u8; 3]>(),
        size(),
        prop::collection::vec(
            (
                size(),
                prop::option::of(size()),
                any::<bool>(),
                any::<bool>(),
            ),
            0..4,
        ),
    )
        .prop_map(|(lens, d, rs)| {
            let mut out = lens.to_vec();
            out.extend(serde_json::to_vec(&manifest_json(d, &rs)).unwrap());
            out
        });
    let base = leak(serde_json::to_vec(&manifest_json(2, &[(3, None, true, true)])).unwrap());
    let mutated = (any::<[u8; 3]>(), mutations(base)).prop_map(|(lens, m)| {
        let mut out = lens.to_vec();
        out.extend(m);
        out
    });
    prop_oneof![1 => structured, 1 => mutated].boxed()
}

fn dataset(bytes: &[u8]) {
    if bytes.len() < 3 {
        return;
    }
    let text = String::from_utf8_lossy(&bytes[3..]);
    let names = ["hidden.f32", "ee_pos.f32", "actions.f32"];
    let arrays = std::array::from_fn(|i| {
        let n = usize::from(bytes[i]) * 4;
        let data: Box<dyn std::io::Read> = Box::new(std::io::Cursor::new(vec![0u8; n]));
        crate::dataset::ArrayFile::new(PathBuf::from(names[i]), data, n as u64)
    });
    if let Ok(ds) = crate::dataset::Dataset::decode(&text, Path::new("manifest.json"), arrays) {
        let refs: Vec<_> = ds.rollouts().iter().collect();
        for r in &refs {
            let pooled = r.hidden.pooled(crate::dataset::Pooling::Mean);
            assert_eq!(pooled.len(), r.steps() * r.hidden.dim());
        }
        let _ = crate::probe::PaddedSet::from_rollouts(&refs, crate::dataset::Pooling::Mean);
    }
}

// --- LeRobot meta -------------------------------------------------------------------------

const TEMPLATES: [&str; 4] = [
    crate::demos::lerobot::DATA_PATH,
    "data/{episode_index}.parquet",
    "data/chunk-{episode_chunk:0999999999d}/{episode_index:06d}.parquet",
    "{episode_index:018446744073709551615d}",
];

/// The real episode the cases point at (`data/chunk-000/episode_000000.parquet`, 2 frames).
fn write_episode(dir: &Path) {
    use crate::demos::parquet::{EncodedRow, EpisodePlace, encode_png, write_episode};
    let path = dir.join(crate::demos::lerobot::episode_path(0));
    if path.is_file() {
        return;
    }
    let png = encode_png(&crate::policy::Image::black(8, 8)).unwrap();
    let row = |k: f32| EncodedRow {
        png: [png.clone(), png.clone()],
        vectors: vec![vec![k; 8], vec![k; 7], vec![k; 6]],
    };
    let place = EpisodePlace {
        episode_index: 0,
        first_index: 0,
        task_index: 0,
    };
    write_episode(&path, &[row(0.5), row(1.5)], place).unwrap();
}

fn info_json(chunks_size: u64, template: &str) -> Value {
    let totals = crate::demos::lerobot::Totals {
        episodes: 1,
        frames: 2,
        tasks: 1,
    };
    let mut info = crate::demos::lerobot::info(8, true, totals);
    info["chunks_size"] = json!(chunks_size);
    info["data_path"] = json!(template);
    info
}

/// `meta/info.json`, NUL, `meta/episodes.jsonl`.
fn lerobot_cases() -> BoxedStrategy<Vec<u8>> {
    let index = prop_oneof![3 => Just(0u64), 1 => size()];
    let structured = (
        prop_oneof![3 => Just(1000u64), 1 => size()],
        0..TEMPLATES.len(),
        prop::collection::vec((index, size(), any::<bool>()), 0..3),
    )
        .prop_map(|(chunks, t, eps)| {
            let mut out = serde_json::to_vec(&info_json(chunks, TEMPLATES[t])).unwrap();
            out.push(0);
            for (i, len, task) in eps {
                let tasks: Vec<&str> = if task { vec!["pick"] } else { vec![] };
                let line = json!({"episode_index": i, "tasks": tasks, "length": len});
                out.extend(serde_json::to_vec(&line).unwrap());
                out.push(b'\n');
            }
            out
        });
    let mut base = serde_json::to_vec(&info_json(1000, TEMPLATES[0])).unwrap();
    base.push(0);
    base.extend(br#"{"episode_index": 0, "tasks": ["pick"], "length": 2}"#);
    let mutated = mutations(leak(base));
    prop_oneof![1 => structured, 1 => mutated].boxed()
}

fn lerobot(bytes: &[u8]) {
    let dir = temp_dir().join("lerobot");
    write_episode(&dir);
    let p = parts(bytes, 2);
    let (info, episodes) = (String::from_utf8_lossy(p[0]), String::from_utf8_lossy(p[1]));
    if let Ok(eps) = crate::policy::learned::lerobot::load_meta_texts(&dir, &info, &episodes, 8) {
        assert!(eps.iter().all(|e| e.frames.len() == 2));
    }
}

// --- detector.json ------------------------------------------------------------------------

/// One `detector.json` from its claimed sizes and numbers.
type DetectorFields = (f64, u64, Vec<f64>, Vec<f64>, Option<f64>, u64, u64);

fn detector_json(f: &DetectorFields) -> Value {
    let (alpha, d, mu, sigma, q, train, cal) = f;
    json!({
        "format": 1, "config": "C4", "seed": 0, "alpha": alpha, "kind": "mlp",
        "pooling": "mean", "hidden_dim": d, "band_mu": mu, "band_sigma": sigma, "band_q": q,
        "train_rollouts": train, "calibration_successes": cal,
    })
}

fn detector_cases() -> BoxedStrategy<Vec<u8>> {
    let band = || prop::collection::vec(float(), 0..5);
    let structured = (
        float(),
        size(),
        band(),
        band(),
        prop::option::of(float()),
        size(),
        size(),
    )
        .prop_map(|f| serde_json::to_vec(&detector_json(&f)).unwrap());
    let valid: DetectorFields = (0.2, 16, vec![0.1, 0.2], vec![0.5, 0.5], Some(1.5), 40, 10);
    let mutated = mutations(leak(serde_json::to_vec(&detector_json(&valid)).unwrap()));
    prop_oneof![1 => structured, 1 => mutated].boxed()
}

fn detector(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    if let Ok(info) = crate::detector::DetectorInfo::parse(&text, Path::new("detector.json")) {
        assert!(info.alpha > 0.0 && info.alpha < 1.0);
        assert!(!info.band_mu.is_empty() && info.band_mu.len() == info.band_sigma.len());
        assert!(info.band_sigma.iter().all(|s| s.is_finite() && *s > 0.0));
    }
}

macro_rules! claim_targets {
    ($($name:ident, $long:ident, $cases:ident, $check:ident;)*) => {$(
        #[test]
        fn $name() {
            run_with(CASES, $cases(), $check, 0);
        }

        #[test]
        #[ignore = "long run: cargo test --release -- --ignored"]
        fn $long() {
            let t = std::time::Instant::now();
            run_with(LONG_CASES, $cases(), $check, 0);
            eprintln!("{}: {LONG_CASES} cases in {:.1} s", stringify!($name), t.elapsed().as_secs_f64());
        }
    )*};
}

claim_targets! {
    dataset_manifest_claims_never_panic, dataset_manifest_claims_long, dataset_cases, dataset;
    lerobot_meta_claims_never_panic, lerobot_meta_claims_long, lerobot_cases, lerobot;
    detector_json_claims_never_panic, detector_json_claims_long, detector_cases, detector;
}

/// The case that used to read out of bounds: `steps × hidden_dim × 4` wraps around u64 to
/// the bytes present.
#[test]
fn a_wrapping_claim_is_refused_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let m = manifest_json(1 << 62, &[(4, None, false, false)]);
    std::fs::write(dir.path().join("manifest.json"), m.to_string()).unwrap();
    for name in ["hidden.f32", "ee_pos.f32", "actions.f32"] {
        std::fs::write(dir.path().join(name), b"").unwrap();
    }
    let e = crate::dataset::Dataset::read(dir.path())
        .unwrap_err()
        .to_string();
    assert!(e.contains("manifest.json") && e.contains("`steps`"), "{e}");
    assert!(e.contains("overflows"), "{e}");
}
