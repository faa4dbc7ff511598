//! What the learned policy makes of an observation before the network sees it: images resized
//! to the input side and cut into patches, the state with a continuous rotation, and the prompt
//! as hashed word n-grams. Pure functions over data, shared by training and inference so both
//! see exactly the same numbers.

use nalgebra::{Rotation3, Vector3};

use crate::policy::scripted::fnv1a64;
use crate::policy::{Image, resize_with_pad};

/// Length of the state features: position (3), the first two columns of the eef rotation
/// matrix (6), the two finger positions (2).
pub const STATE_FEATURES: usize = 11;

/// An image at the network's input side, row-major H×W×3 u8.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SmallImage {
    /// Side of the square image, pixels.
    pub side_px: usize,
    /// Row-major H×W×3 RGB8.
    pub rgb: Vec<u8>,
}

impl SmallImage {
    /// Resizes any observation image to `side_px` (antialiased, as [`resize_with_pad`]).
    pub fn from_image(img: &Image, side_px: usize) -> Self {
        let side = side_px as u32;
        let small = resize_with_pad(img, side, side);
        Self {
            side_px,
            rgb: small.rgb,
        }
    }

    /// A black image (a camera the client did not send).
    pub fn black(side_px: usize) -> Self {
        Self {
            side_px,
            rgb: vec![0; side_px * side_px * 3],
        }
    }
}

/// `v / 255 − 0.5` for every byte value: the patch values, looked up instead of divided.
const UNIT: [f32; 256] = {
    let mut t = [0f32; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = i as f32 / 255.0 - 0.5;
        i += 1;
    }
    t
};

/// Writes the patches of `img` shifted by `(dx, dy)` pixels (edge pixels repeat) into `out`:
/// `(side/patch)²` rows of `patch·patch·3` values in [-0.5, 0.5], patches row-major, pixels
/// row-major inside a patch.
pub fn write_patches(img: &SmallImage, patch_px: usize, dx: i32, dy: i32, out: &mut Vec<f32>) {
    patches_of(img.side_px, patch_px, dx, dy, out, |i| {
        UNIT[usize::from(img.rgb[i])]
    });
}

/// [`write_patches`] of an image already in [0, 1] (an augmented one, H×W×3 of side
/// `side_px`): the values are `x − 0.5`.
pub fn write_unit_patches(
    rgb: &[f32],
    side_px: usize,
    patch_px: usize,
    dx: i32,
    dy: i32,
    out: &mut Vec<f32>,
) {
    patches_of(side_px, patch_px, dx, dy, out, |i| rgb[i] - 0.5);
}

#[inline(always)]
fn patches_of(
    side: usize,
    patch_px: usize,
    dx: i32,
    dy: i32,
    out: &mut Vec<f32>,
    value: impl Fn(usize) -> f32,
) {
    let per_row = side / patch_px.max(1);
    let clamp = |v: i32| v.clamp(0, side as i32 - 1) as usize;
    out.reserve(per_row * per_row * patch_px * patch_px * 3);
    for py in 0..per_row {
        for px in 0..per_row {
            for y in 0..patch_px {
                let sy = clamp((py * patch_px + y) as i32 + dy);
                for x in 0..patch_px {
                    let sx = clamp((px * patch_px + x) as i32 + dx);
                    let base = (sy * side + sx) * 3;
                    for i in base..base + 3 {
                        out.push(value(i));
                    }
                }
            }
        }
    }
}

/// The state features: eef position, the rotation's first two columns (continuous where the
/// axis-angle flips sign near π), finger positions.
pub fn state_features(state: &[f32; 8]) -> [f32; STATE_FEATURES] {
    let aa = Vector3::new(
        f64::from(state[3]),
        f64::from(state[4]),
        f64::from(state[5]),
    );
    let r = Rotation3::new(aa);
    let m = r.matrix();
    [
        state[0],
        state[1],
        state[2],
        m[(0, 0)] as f32,
        m[(1, 0)] as f32,
        m[(2, 0)] as f32,
        m[(0, 1)] as f32,
        m[(1, 1)] as f32,
        m[(2, 1)] as f32,
        state[6],
        state[7],
    ]
}

/// Lower-cased words of a prompt: letters and digits, everything else separates.
fn words(prompt: &str) -> Vec<String> {
    prompt
        .split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

/// The prompt as a normalised bag of hashed unigrams and bigrams over `buckets` bins. An
/// unknown word lands in some bin like any other: it degrades the embedding, never fails.
pub fn prompt_features(prompt: &str, buckets: usize) -> Vec<f32> {
    let mut v = vec![0f32; buckets.max(1)];
    let w = words(prompt);
    let mut grams: Vec<String> = w.clone();
    grams.extend(w.windows(2).map(|p| format!("{} {}", p[0], p[1])));
    for g in &grams {
        let bin = (fnv1a64(g.as_bytes()) % v.len() as u64) as usize;
        v[bin] += 1.0;
    }
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm > 0.0 {
        for x in &mut v {
            *x /= norm;
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patches_cover_the_image_once() {
        let side = 16;
        let img = SmallImage {
            side_px: side,
            rgb: (0..side * side * 3).map(|i| (i % 251) as u8).collect(),
        };
        let mut out = Vec::new();
        write_patches(&img, 8, 0, 0, &mut out);
        assert_eq!(out.len(), side * side * 3);
        let mut sorted_in: Vec<i32> = img.rgb.iter().map(|&v| i32::from(v)).collect();
        let mut sorted_out: Vec<i32> = out
            .iter()
            .map(|&v| ((v + 0.5) * 255.0).round() as i32)
            .collect();
        sorted_in.sort_unstable();
        sorted_out.sort_unstable();
        assert_eq!(sorted_in, sorted_out);
        // A shift moves content: the first value of the shifted first patch is pixel (1, 0).
        let mut shifted = Vec::new();
        write_patches(&img, 8, 1, 0, &mut shifted);
        assert_eq!(shifted[0], out[3]);
    }

    #[test]
    fn the_lookup_table_is_the_division() {
        for v in 0..=255u8 {
            let direct = f32::from(v) / 255.0 - 0.5;
            assert_eq!(UNIT[usize::from(v)].to_bits(), direct.to_bits(), "{v}");
        }
    }

    #[test]
    fn rotation_features_are_continuous_across_the_axis_angle_flip() {
        let pi = std::f32::consts::PI - 1e-5;
        let a = state_features(&[0.0, 0.0, 0.0, pi, 0.0, 0.0, 0.04, -0.04]);
        let b = state_features(&[0.0, 0.0, 0.0, -pi, 0.0, 0.0, 0.04, -0.04]);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-3, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn prompts_hash_to_unit_vectors_and_unknown_words_do_not_fail() {
        let p = prompt_features("Pick up the black bowl", 256);
        let norm: f32 = p.iter().map(|x| x * x).sum();
        assert!((norm - 1.0).abs() < 1e-5);
        assert_eq!(p, prompt_features("pick up, the black bowl!", 256));
        let q = prompt_features("pick up the zorblax bowl", 256);
        assert_ne!(p, q);
        assert_eq!(prompt_features("", 256), vec![0.0; 256]);
    }
}
