//! Antialiased resize with black padding (openpi `image_tools.resize_with_pad`), in f32 with
//! precomputed per-axis sample indices and weights, bit-exact to the f64 reference.
//!
//! The weights of an axis depend only on its input and output lengths, so a [`ResizePlan`]
//! (both axes, the padding and an error bound) is made once per (source size, target size)
//! and kept in a small per-thread cache. The resize itself runs a vertical pass (contiguous
//! rows, u8 → f32 multiply-adds the compiler vectorises) and then a horizontal pass, in f32.
//!
//! **Bit-exactness.** The f64 reference (`resize_with_pad` before f32: a horizontal pass into
//! f64 rows, then a vertical pass, then `round`) and the f32 passes differ by far less than
//! half a grey level: with `n` taps per axis, the f32 sum is within `(nx + ny + 2)·2⁻²⁴·255` of
//! the exact value of the f64 sum (recursive-summation bound, weights summing to 1), about
//! 3·10⁻⁴ at 256 → 64. Rounding can only differ when the value lies that close to a half
//! grey level, so every output value whose f32 sum falls within twice that bound of `k + ½` is
//! recomputed with the reference's own f64 arithmetic, in its order. The output is therefore
//! the reference's, byte for byte (the tests compare both on many sizes); the recomputed
//! values are a small fraction (exact ties such as the mean of 100 and 101 under a 2× shrink,
//! and about one value in a thousand otherwise).

use std::cell::RefCell;
use std::rc::Rc;

use crate::types::Image;

/// Bilinear (triangle-filter, antialiased when shrinking, as PIL does) resampling along one
/// axis: returns, per output index, the first input index and normalised weights. These f64
/// weights are the reference's; the f32 weights are rounded from them.
fn resample_weights(in_len: usize, out_len: usize) -> Vec<(usize, Vec<f64>)> {
    let scale = in_len as f64 / out_len as f64;
    let filter_scale = scale.max(1.0);
    let support = filter_scale;
    (0..out_len)
        .map(|x| {
            let center = (x as f64 + 0.5) * scale;
            let xmin = ((center - support + 0.5).floor().max(0.0)) as usize;
            let xmax = ((center + support + 0.5).floor() as usize).min(in_len);
            let mut w: Vec<f64> = (xmin..xmax)
                .map(|i| {
                    let t = ((i as f64 - center + 0.5) / filter_scale).abs();
                    (1.0 - t).max(0.0)
                })
                .collect();
            let total: f64 = w.iter().sum();
            if total > 0.0 {
                for v in &mut w {
                    *v /= total;
                }
            }
            (xmin, w)
        })
        .collect()
}

/// The sample indices and weights of one axis, flat: output `o` reads inputs
/// `start[o]..start[o] + len(o)` with weights `w[off[o]..off[o + 1]]`.
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    start: Vec<usize>,
    off: Vec<usize>,
    w64: Vec<f64>,
    w32: Vec<f32>,
    /// The largest number of taps of any output.
    taps: usize,
}

impl Axis {
    fn new(in_len: usize, out_len: usize) -> Self {
        let per = resample_weights(in_len, out_len);
        let mut start = Vec::with_capacity(out_len);
        let mut off = Vec::with_capacity(out_len + 1);
        let mut w64 = Vec::new();
        off.push(0);
        let mut taps = 0;
        for (s, w) in per {
            start.push(s);
            taps = taps.max(w.len());
            w64.extend_from_slice(&w);
            off.push(w64.len());
        }
        let w32 = w64.iter().map(|&w| w as f32).collect();
        Self {
            start,
            off,
            w64,
            w32,
            taps,
        }
    }

    fn len(&self) -> usize {
        self.start.len()
    }

    fn w32(&self, o: usize) -> &[f32] {
        &self.w32[self.off[o]..self.off[o + 1]]
    }

    fn w64(&self, o: usize) -> &[f64] {
        &self.w64[self.off[o]..self.off[o + 1]]
    }
}

/// Everything about resizing one source size to one target size that does not depend on the
/// pixels: the fitted size, the padding, both axes' weights and the f32 error bound.
#[derive(Debug, Clone, PartialEq)]
pub struct ResizePlan {
    src: (usize, usize),
    dst: (usize, usize),
    pad: (usize, usize),
    x: Axis,
    y: Axis,
    /// Distance to a half grey level under which a value is recomputed in f64.
    guard: f32,
}

impl ResizePlan {
    /// The plan for a `src_w × src_h` image into `width × height` (aspect kept, black
    /// padding, centred). Sizes must be non-zero.
    pub fn new(src_w: u32, src_h: u32, width: u32, height: u32) -> Self {
        let ratio = (src_w as f64 / width as f64).max(src_h as f64 / height as f64);
        let rw = ((src_w as f64 / ratio) as u32).clamp(1, width);
        let rh = ((src_h as f64 / ratio) as u32).clamp(1, height);
        let x = Axis::new(src_w as usize, rw as usize);
        let y = Axis::new(src_h as usize, rh as usize);
        // Twice the bound of the module documentation, on 256 to be safe.
        let guard = (x.taps + y.taps + 4) as f32 * f32::EPSILON * 256.0;
        Self {
            src: (src_w as usize, src_h as usize),
            dst: (width as usize, height as usize),
            pad: (((width - rw) / 2) as usize, ((height - rh) / 2) as usize),
            x,
            y,
            guard,
        }
    }

    fn matches(&self, src_w: u32, src_h: u32, width: u32, height: u32) -> bool {
        self.src == (src_w as usize, src_h as usize)
            && self.dst == (width as usize, height as usize)
    }

    /// Resizes `img` (which must be `src_w × src_h` and consistent) with `scratch` as the
    /// intermediate buffer.
    fn run(&self, img: &Image, scratch: &mut Vec<f32>) -> Image {
        let (iw, _) = self.src;
        let (width, height) = self.dst;
        let (rw, rh) = (self.x.len(), self.y.len());
        let row_len = iw * 3;
        // Vertical pass: rh rows of iw·3 f32.
        scratch.clear();
        scratch.resize(rh * row_len, 0.0);
        for (oy, dst) in scratch.chunks_exact_mut(row_len).enumerate() {
            let s = self.y.start[oy];
            for (k, &w) in self.y.w32(oy).iter().enumerate() {
                let src = &img.rgb[(s + k) * row_len..][..row_len];
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d += w * f32::from(v);
                }
            }
        }
        // Horizontal pass into one f32 row, then that row rounded into the padded output.
        let mut out = Image::black(width as u32, height as u32);
        let (pad_x, pad_y) = self.pad;
        let mut vals = vec![0f32; rw * 3];
        for (oy, row) in scratch.chunks_exact(row_len).enumerate() {
            for (ox, acc) in vals.chunks_exact_mut(3).enumerate() {
                let ws = self.x.w32(ox);
                let taps = &row[self.x.start[ox] * 3..][..ws.len() * 3];
                let (mut r, mut g, mut b) = (0f32, 0f32, 0f32);
                for (&w, p) in ws.iter().zip(taps.chunks_exact(3)) {
                    r += w * p[0];
                    g += w * p[1];
                    b += w * p[2];
                }
                acc.copy_from_slice(&[r, g, b]);
            }
            let out_row = &mut out.rgb[((oy + pad_y) * width + pad_x) * 3..][..rw * 3];
            // Branch-free (vectorised): `a` is in [0, 256), so truncation is the floor and the
            // difference is exact (no libm `floorf`/`roundf` call on baseline x86-64).
            let mut near = false;
            for (dst, &a) in out_row.iter_mut().zip(&vals) {
                let whole = a as i32;
                let frac = a - whole as f32;
                near |= (frac - 0.5).abs() <= self.guard;
                *dst = (whole + i32::from(frac > 0.5)).min(255) as u8;
            }
            if near {
                for (i, (dst, &a)) in out_row.iter_mut().zip(&vals).enumerate() {
                    if (a - (a as i32) as f32 - 0.5).abs() <= self.guard {
                        *dst = self.exact(img, i / 3, oy, i % 3);
                    }
                }
            }
        }
        out
    }

    /// One output value the reference's way: f64, horizontal sums first, in its order.
    fn exact(&self, img: &Image, ox: usize, oy: usize, c: usize) -> u8 {
        let iw = self.src.0;
        let (sx, sy) = (self.x.start[ox], self.y.start[oy]);
        let mut acc = 0.0;
        for (j, wy) in self.y.w64(oy).iter().enumerate() {
            let mut h = 0.0;
            for (k, wx) in self.x.w64(ox).iter().enumerate() {
                h += wx * f64::from(img.rgb[((sy + j) * iw + sx + k) * 3 + c]);
            }
            acc += wy * h;
        }
        acc.round().clamp(0.0, 255.0) as u8
    }
}

/// Plans kept per thread (a rollout uses one or two sizes; the oldest goes past this).
const CACHED_PLANS: usize = 8;

thread_local! {
    static PLANS: RefCell<Vec<Rc<ResizePlan>>> = const { RefCell::new(Vec::new()) };
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// The cached plan for these sizes, made if needed.
fn plan(src_w: u32, src_h: u32, width: u32, height: u32) -> Rc<ResizePlan> {
    let found = PLANS.try_with(|plans| {
        let mut plans = plans.borrow_mut();
        if let Some(i) = plans
            .iter()
            .position(|p| p.matches(src_w, src_h, width, height))
        {
            return Rc::clone(&plans[i]);
        }
        let p = Rc::new(ResizePlan::new(src_w, src_h, width, height));
        if plans.len() >= CACHED_PLANS {
            plans.remove(0);
        }
        plans.push(Rc::clone(&p));
        p
    });
    found.unwrap_or_else(|_| Rc::new(ResizePlan::new(src_w, src_h, width, height)))
}

/// Resizes `img` to fit `width × height` keeping its aspect ratio, then pads with black
/// (openpi `image_tools.resize_with_pad`). An image of the target size is returned as is.
///
/// Computed in f32 with weights cached per size, and bit-exact to the former f64
/// implementation (module documentation: values within the f32 error bound of a half grey
/// level are recomputed in f64).
pub fn resize_with_pad(img: &Image, width: u32, height: u32) -> Image {
    if img.width == width && img.height == height {
        return img.clone();
    }
    if img.width == 0 || img.height == 0 || width == 0 || height == 0 || !img.is_consistent() {
        return Image::black(width, height);
    }
    let plan = plan(img.width, img.height, width, height);
    let run = |scratch: &mut Vec<f32>| plan.run(img, scratch);
    SCRATCH
        .try_with(|s| run(&mut s.borrow_mut()))
        .unwrap_or_else(|_| run(&mut Vec::new()))
}

#[cfg(test)]
/// The f64 implementation this module replaced, kept as the reference of the tests.
pub(crate) fn reference_resize_with_pad(img: &Image, width: u32, height: u32) -> Image {
    if img.width == width && img.height == height {
        return img.clone();
    }
    if img.width == 0 || img.height == 0 || !img.is_consistent() {
        return Image::black(width, height);
    }
    let ratio = (img.width as f64 / width as f64).max(img.height as f64 / height as f64);
    let rw = ((img.width as f64 / ratio) as u32).clamp(1, width);
    let rh = ((img.height as f64 / ratio) as u32).clamp(1, height);
    let (iw, ih) = (img.width as usize, img.height as usize);
    let wx = resample_weights(iw, rw as usize);
    let wy = resample_weights(ih, rh as usize);
    let mut tmp = vec![0f64; ih * rw as usize * 3];
    for y in 0..ih {
        for (x, (start, ws)) in wx.iter().enumerate() {
            for c in 0..3 {
                let mut acc = 0.0;
                for (k, w) in ws.iter().enumerate() {
                    acc += w * f64::from(img.rgb[(y * iw + start + k) * 3 + c]);
                }
                tmp[(y * rw as usize + x) * 3 + c] = acc;
            }
        }
    }
    let mut out = Image::black(width, height);
    let pad_x = ((width - rw) / 2) as usize;
    let pad_y = ((height - rh) / 2) as usize;
    for (y, (start, ws)) in wy.iter().enumerate() {
        for x in 0..rw as usize {
            for c in 0..3 {
                let mut acc = 0.0;
                for (k, w) in ws.iter().enumerate() {
                    acc += w * tmp[((start + k) * rw as usize + x) * 3 + c];
                }
                let dst = ((y + pad_y) * width as usize + x + pad_x) * 3 + c;
                out.rgb[dst] = acc.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic image mixing noise, smooth gradients and flat blocks (flat areas and
    /// small steps make exact half-level ties).
    fn test_image(w: u32, h: u32, seed: u64) -> Image {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                let r = next();
                let block = (x / 16 + y / 16) % 3;
                let px = match block {
                    0 => [
                        (r & 0xff) as u8,
                        (r >> 8 & 0xff) as u8,
                        (r >> 16 & 0xff) as u8,
                    ],
                    1 => [
                        (x * 255 / w) as u8,
                        (y * 255 / h) as u8,
                        100 + (x % 2) as u8,
                    ],
                    _ => [200, 30 + (r & 1) as u8, 7],
                };
                rgb.extend_from_slice(&px);
            }
        }
        Image {
            width: w,
            height: h,
            rgb,
        }
    }

    #[test]
    fn the_f32_resize_is_bit_exact_to_the_f64_reference() {
        let cases = [
            (256, 256, 224, 224),
            (256, 256, 64, 64),
            (128, 128, 64, 64),
            (224, 224, 64, 64),
            (512, 384, 224, 224),
            (384, 512, 224, 224),
            (640, 480, 64, 64),
            (300, 200, 128, 96),
            (128, 128, 224, 224),
            (64, 48, 224, 224),
            (97, 61, 64, 64),
            (256, 128, 224, 224),
            (7, 3, 5, 5),
            (1, 1, 4, 4),
            (256, 256, 1, 1),
        ];
        for (seed, (sw, sh, w, h)) in cases.into_iter().enumerate() {
            let img = test_image(sw, sh, seed as u64);
            let new = resize_with_pad(&img, w, h);
            let old = reference_resize_with_pad(&img, w, h);
            assert_eq!((new.width, new.height), (old.width, old.height));
            let diff = new.rgb.iter().zip(&old.rgb).filter(|(a, b)| a != b).count();
            assert_eq!(diff, 0, "{sw}x{sh} -> {w}x{h}: {diff} values differ");
        }
    }

    /// Without the f64 recomputation the f32 passes would be off by one grey level at some
    /// exact ties (this is what the guard is for), and never by more.
    #[test]
    fn without_the_guard_f32_alone_is_at_most_one_level_off() {
        let mut total = (0usize, 0usize, 0usize);
        for (sw, sh, w, h) in [(256, 256, 64, 64), (128, 128, 64, 64), (512, 384, 224, 224)] {
            let img = test_image(sw, sh, 9);
            let mut plan = ResizePlan::new(sw, sh, w, h);
            let guarded = count_guarded(&plan, &img);
            plan.guard = -1.0;
            let raw = plan.run(&img, &mut Vec::new());
            let old = reference_resize_with_pad(&img, w, h);
            let diffs: Vec<i32> = raw
                .rgb
                .iter()
                .zip(&old.rgb)
                .map(|(&a, &b)| (i32::from(a) - i32::from(b)).abs())
                .collect();
            assert!(diffs.iter().all(|&d| d <= 1));
            total.0 += diffs.iter().filter(|&&d| d > 0).count();
            total.1 += guarded;
            total.2 += old.rgb.len();
        }
        eprintln!(
            "f32 alone: {} of {} values off by one; {} recomputed in f64",
            total.0, total.2, total.1
        );
        assert!(
            total.0 > 0,
            "the test images make no tie: the guard is untested"
        );
    }

    /// How many values of `img` the plan recomputes in f64 (the horizontal pass again, on
    /// the vertical pass it left in the scratch buffer).
    fn count_guarded(plan: &ResizePlan, img: &Image) -> usize {
        let mut scratch = Vec::new();
        let _ = plan.run(img, &mut scratch);
        let mut n = 0;
        for row in scratch.chunks_exact(plan.src.0 * 3) {
            for ox in 0..plan.x.len() {
                let s = plan.x.start[ox];
                for c in 0..3 {
                    let mut a = 0f32;
                    for (k, &w) in plan.x.w32(ox).iter().enumerate() {
                        a += w * row[(s + k) * 3 + c];
                    }
                    if (a - (a as i32) as f32 - 0.5).abs() <= plan.guard {
                        n += 1;
                    }
                }
            }
        }
        n
    }

    #[test]
    fn the_cache_returns_the_same_plan_and_a_full_cache_still_resizes() {
        let a = plan(256, 256, 64, 64);
        let b = plan(256, 256, 64, 64);
        assert!(Rc::ptr_eq(&a, &b));
        for s in 0..(CACHED_PLANS as u32 + 3) {
            let img = test_image(20 + s, 30, u64::from(s));
            assert_eq!(
                resize_with_pad(&img, 16, 16),
                reference_resize_with_pad(&img, 16, 16)
            );
        }
        assert_eq!(*plan(256, 256, 64, 64), ResizePlan::new(256, 256, 64, 64));
    }

    #[test]
    fn degenerate_inputs_are_black_or_identity() {
        let img = test_image(10, 10, 1);
        assert_eq!(resize_with_pad(&img, 10, 10), img);
        let bad = Image {
            width: 10,
            height: 10,
            rgb: vec![1; 5],
        };
        assert_eq!(resize_with_pad(&bad, 4, 4), Image::black(4, 4));
        assert_eq!(resize_with_pad(&img, 0, 4), Image::black(0, 4));
    }
}
