//! `policy::preprocess` against openpi-client's own LIBERO transform
//! (`img[::-1, ::-1]`, then `image_tools.resize_with_pad(…, 224, 224)`, PIL bilinear).

use std::process::Command;

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safecast::policy::{Image, PreprocessConfig, preprocess};

const SCRIPT: &str = r#"
import sys, numpy as np
from openpi_client import image_tools
h, w = int(sys.argv[2]), int(sys.argv[3])
img = np.fromfile(sys.argv[1], dtype=np.uint8).reshape(h, w, 3)
img = np.ascontiguousarray(img[::-1, ::-1])
out = image_tools.convert_to_uint8(image_tools.resize_with_pad(img, 224, 224))
sys.stdout.buffer.write(np.ascontiguousarray(out, dtype=np.uint8).tobytes())
"#;

#[test]
fn matches_openpi_client_resize_with_pad() {
    // `common::python()` fails the test under CI=true and prints a SKIP line locally.
    let Some(py) = common::python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (w, h) in [
        (256u32, 256u32),
        (128, 128),
        (256, 128),
        (100, 180),
        (224, 224),
    ] {
        // A smooth image with noise, like a render.
        let rgb: Vec<u8> = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .flat_map(|(x, y)| {
                [
                    (x * 255 / w) as u8,
                    (y * 255 / h) as u8,
                    ((x + y) % 256) as u8,
                ]
            })
            .map(|v| v.saturating_add(rng.gen_range(0..20)))
            .collect();
        let img = Image {
            width: w,
            height: h,
            rgb,
        };
        let path = dir.path().join("img.raw");
        std::fs::write(&path, &img.rgb).unwrap();
        let out = Command::new(&py)
            .args(["-c", SCRIPT])
            .arg(&path)
            .arg(h.to_string())
            .arg(w.to_string())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ours = preprocess(&img, &PreprocessConfig::default());
        assert_eq!((ours.width, ours.height), (224, 224));
        assert_eq!(out.stdout.len(), ours.rgb.len(), "{w}x{h}");
        let max_diff = ours
            .rgb
            .iter()
            .zip(&out.stdout)
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(max_diff <= 1, "{w}x{h}: max difference {max_diff} from PIL");
    }
}
