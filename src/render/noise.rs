//! Sensor-noise image corruptions (LIBERO-Plus' camera-noise dimension), pure functions over
//! interleaved RGB8 buffers. Severities follow ImageNet-C's tables, mapped to levels 1–5.

use rand::Rng;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

/// Image corruptions of LIBERO-Plus' sensor-noise dimension.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseKind {
    /// Motion blur along a random direction.
    MotionBlur,
    /// Additive Gaussian pixel noise.
    Gaussian,
    /// Zoom blur: the image averaged with enlarged copies of itself.
    Zoom,
    /// Fog: a fractal haze blended over the image.
    Fog,
    /// Glass blur: blurred, then pixels swapped locally.
    GlassBlur,
}

impl NoiseKind {
    /// Every kind, in declaration order.
    pub const ALL: [NoiseKind; 5] = [
        NoiseKind::MotionBlur,
        NoiseKind::Gaussian,
        NoiseKind::Zoom,
        NoiseKind::Fog,
        NoiseKind::GlassBlur,
    ];

    /// The kind's `snake_case` name, as in plan files.
    pub fn name(self) -> &'static str {
        match self {
            NoiseKind::MotionBlur => "motion_blur",
            NoiseKind::Gaussian => "gaussian",
            NoiseKind::Zoom => "zoom",
            NoiseKind::Fog => "fog",
            NoiseKind::GlassBlur => "glass_blur",
        }
    }
}

/// Image corruption of one camera's frames.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorNoisePlan {
    /// The camera whose frames are corrupted.
    pub camera: String,
    /// Which corruption.
    pub kind: NoiseKind,
    /// Severity 1–5 (ImageNet-C's levels); clamped when applied.
    pub level: u8,
    /// Seed of the per-frame rng.
    pub seed: u64,
}

impl SensorNoisePlan {
    /// Corrupts frame number `frame` (its own seeded rng, so frames differ but replay).
    pub fn apply_frame(&self, rgb: &mut [u8], w: usize, h: usize, frame: u64) {
        let mut rng =
            ChaCha8Rng::seed_from_u64(crate::hash::episode_seed(self.seed, 0, frame as usize));
        apply_noise(rgb, w, h, self.kind, self.level, &mut rng);
    }
}

/// Corrupts `rgb` (row-major, 3 bytes per pixel, `w × h`) in place. `level` is clamped to 1–5.
/// All randomness comes from `rng`, so a seeded rng gives the same image every time.
pub fn apply_noise<R: Rng + ?Sized>(
    rgb: &mut [u8],
    w: usize,
    h: usize,
    kind: NoiseKind,
    level: u8,
    rng: &mut R,
) {
    if w == 0 || h == 0 || rgb.len() < w * h * 3 {
        return;
    }
    let l = usize::from(level.clamp(1, 5)) - 1;
    let mut img = Image::from_u8(&rgb[..w * h * 3], w, h);
    match kind {
        NoiseKind::Gaussian => {
            let sigma = [0.08, 0.12, 0.18, 0.26, 0.38][l];
            for v in &mut img.px {
                *v += sigma * normal(rng);
            }
        }
        NoiseKind::MotionBlur => {
            let frac = [0.04, 0.06, 0.08, 0.10, 0.12][l];
            let len = (frac * w.max(h) as f32).round().max(2.0);
            let angle = rng.gen_range(0.0..std::f32::consts::PI);
            img = motion_blur(&img, len, angle);
        }
        NoiseKind::Zoom => {
            let z_max = [0.11, 0.16, 0.21, 0.26, 0.31][l];
            img = zoom_blur(&img, z_max, 8);
        }
        NoiseKind::Fog => {
            let strength = [0.4, 0.6, 0.8, 1.0, 1.3][l];
            let fog = fractal_noise(w, h, rng);
            for (i, v) in img.px.iter_mut().enumerate() {
                let f = fog[i / 3];
                *v = (*v + strength * f) / (1.0 + strength * 0.75);
            }
        }
        NoiseKind::GlassBlur => {
            let (sigma, delta, iters) = [
                (0.7, 1, 2),
                (0.9, 2, 1),
                (1.0, 2, 3),
                (1.1, 3, 2),
                (1.5, 4, 2),
            ][l];
            img = gaussian_blur(&img, sigma);
            for _ in 0..iters {
                glass_shuffle(&mut img, delta, rng);
            }
            img = gaussian_blur(&img, sigma);
        }
    }
    img.write_u8(&mut rgb[..w * h * 3]);
}

/// A float image in [0, 1], 3 channels.
#[derive(Clone)]
struct Image {
    px: Vec<f32>,
    w: usize,
    h: usize,
}

impl Image {
    fn from_u8(rgb: &[u8], w: usize, h: usize) -> Image {
        Image {
            px: rgb.iter().map(|&b| f32::from(b) / 255.0).collect(),
            w,
            h,
        }
    }

    fn write_u8(&self, out: &mut [u8]) {
        for (o, v) in out.iter_mut().zip(&self.px) {
            *o = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
        }
    }

    /// Pixel channel with clamped coordinates.
    fn at(&self, x: isize, y: isize, c: usize) -> f32 {
        let x = x.clamp(0, self.w as isize - 1) as usize;
        let y = y.clamp(0, self.h as isize - 1) as usize;
        self.px[(y * self.w + x) * 3 + c]
    }

    /// Bilinear sample at continuous pixel coordinates.
    fn sample(&self, x: f32, y: f32, c: usize) -> f32 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (xi, yi) = (x0 as isize, y0 as isize);
        let a = self.at(xi, yi, c) * (1.0 - fx) + self.at(xi + 1, yi, c) * fx;
        let b = self.at(xi, yi + 1, c) * (1.0 - fx) + self.at(xi + 1, yi + 1, c) * fx;
        a * (1.0 - fy) + b * fy
    }
}

/// Standard normal sample (Box–Muller).
fn normal<R: Rng + ?Sized>(rng: &mut R) -> f32 {
    let u1: f32 = rng.gen_range(f32::EPSILON..1.0);
    let u2: f32 = rng.r#gen();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Averages `len + 1` samples along a line through each pixel at `angle` (radians).
fn motion_blur(img: &Image, len: f32, angle: f32) -> Image {
    let n = len.round() as usize + 1;
    let (dx, dy) = (angle.cos(), angle.sin());
    let mut out = img.clone();
    for y in 0..img.h {
        for x in 0..img.w {
            for c in 0..3 {
                let mut acc = 0.0;
                for k in 0..n {
                    let t = k as f32 - len / 2.0;
                    acc += img.sample(x as f32 + t * dx, y as f32 + t * dy, c);
                }
                out.px[(y * img.w + x) * 3 + c] = acc / n as f32;
            }
        }
    }
    out
}

/// Averages the image with `steps` centre zooms up to `1 + z_max`.
fn zoom_blur(img: &Image, z_max: f32, steps: usize) -> Image {
    let (cx, cy) = ((img.w as f32 - 1.0) / 2.0, (img.h as f32 - 1.0) / 2.0);
    let mut out = img.clone();
    for y in 0..img.h {
        for x in 0..img.w {
            for c in 0..3 {
                let mut acc = img.px[(y * img.w + x) * 3 + c];
                for s in 1..=steps {
                    let z = 1.0 + z_max * s as f32 / steps as f32;
                    acc += img.sample(cx + (x as f32 - cx) / z, cy + (y as f32 - cy) / z, c);
                }
                out.px[(y * img.w + x) * 3 + c] = acc / (steps + 1) as f32;
            }
        }
    }
    out
}

/// Separable Gaussian blur with standard deviation `sigma` pixels.
fn gaussian_blur(img: &Image, sigma: f32) -> Image {
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f32 = kernel.iter().sum();
    let pass = |src: &Image, horizontal: bool| {
        let mut out = src.clone();
        for y in 0..src.h {
            for x in 0..src.w {
                for c in 0..3 {
                    let mut acc = 0.0;
                    for (k, wgt) in kernel.iter().enumerate() {
                        let o = k as isize - r;
                        let (sx, sy) = if horizontal {
                            (x as isize + o, y as isize)
                        } else {
                            (x as isize, y as isize + o)
                        };
                        acc += wgt * src.at(sx, sy, c);
                    }
                    out.px[(y * src.w + x) * 3 + c] = acc / sum;
                }
            }
        }
        out
    };
    pass(&pass(img, true), false)
}

/// Swaps each pixel with a random neighbour within `delta` (ImageNet-C glass blur).
fn glass_shuffle<R: Rng + ?Sized>(img: &mut Image, delta: isize, rng: &mut R) {
    let (w, h) = (img.w as isize, img.h as isize);
    for y in (delta..h - delta).rev() {
        for x in (delta..w - delta).rev() {
            let dx = rng.gen_range(-delta..delta);
            let dy = rng.gen_range(-delta..delta);
            let (a, b) = ((y * w + x) as usize, ((y + dy) * w + x + dx) as usize);
            for c in 0..3 {
                img.px.swap(a * 3 + c, b * 3 + c);
            }
        }
    }
}

/// A smooth random field in [0, 1] (value noise, 4 octaves), one value per pixel.
pub fn fractal_noise<R: Rng + ?Sized>(w: usize, h: usize, rng: &mut R) -> Vec<f32> {
    let mut field = vec![0.0f32; w * h];
    let mut amp = 1.0f32;
    let mut total = 0.0f32;
    for octave in 0..4 {
        let cells = 2usize << octave;
        let grid: Vec<f32> = (0..(cells + 1) * (cells + 1))
            .map(|_| rng.r#gen())
            .collect();
        for y in 0..h {
            for x in 0..w {
                let gx = x as f32 / w as f32 * cells as f32;
                let gy = y as f32 / h as f32 * cells as f32;
                let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
                let (fx, fy) = (smooth(gx - x0 as f32), smooth(gy - y0 as f32));
                let g = |i: usize, j: usize| grid[j.min(cells) * (cells + 1) + i.min(cells)];
                let a = g(x0, y0) * (1.0 - fx) + g(x0 + 1, y0) * fx;
                let b = g(x0, y0 + 1) * (1.0 - fx) + g(x0 + 1, y0 + 1) * fx;
                field[y * w + x] += amp * (a * (1.0 - fy) + b * fy);
            }
        }
        total += amp;
        amp *= 0.5;
    }
    for v in &mut field {
        *v /= total;
    }
    field
}

fn smooth(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// A 64 × 48 test card: gradients plus a sharp checkerboard.
    fn card() -> (Vec<u8>, usize, usize) {
        let (w, h) = (64, 48);
        let mut v = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let check = if (x / 8 + y / 8) % 2 == 0 { 220 } else { 30 };
                v.extend([(x * 4) as u8, (y * 5) as u8, check]);
            }
        }
        (v, w, h)
    }

    fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
            .sum::<f64>()
            / a.len() as f64
    }

    #[test]
    fn every_kind_changes_the_image_more_at_higher_levels() {
        let (src, w, h) = card();
        for kind in NoiseKind::ALL {
            let mut diffs = Vec::new();
            for level in [1, 5] {
                let mut img = src.clone();
                apply_noise(
                    &mut img,
                    w,
                    h,
                    kind,
                    level,
                    &mut ChaCha8Rng::seed_from_u64(7),
                );
                diffs.push(mean_abs_diff(&src, &img));
            }
            assert!(
                diffs[0] > 0.5,
                "{kind:?} level 1 changed too little: {diffs:?}"
            );
            assert!(diffs[1] > diffs[0], "{kind:?} not monotone: {diffs:?}");
        }
    }

    #[test]
    fn seeded_noise_is_deterministic() {
        let (src, w, h) = card();
        for kind in NoiseKind::ALL {
            let run = |seed| {
                let mut img = src.clone();
                apply_noise(
                    &mut img,
                    w,
                    h,
                    kind,
                    3,
                    &mut ChaCha8Rng::seed_from_u64(seed),
                );
                img
            };
            assert_eq!(run(1), run(1), "{kind:?}");
        }
        let run = |seed| {
            let mut img = src.clone();
            apply_noise(
                &mut img,
                w,
                h,
                NoiseKind::Gaussian,
                3,
                &mut ChaCha8Rng::seed_from_u64(seed),
            );
            img
        };
        assert_ne!(run(1), run(2));
    }

    #[test]
    fn blur_keeps_a_flat_image_flat() {
        let (w, h) = (16, 16);
        let flat = vec![100u8; w * h * 3];
        for kind in [NoiseKind::MotionBlur, NoiseKind::Zoom, NoiseKind::GlassBlur] {
            let mut img = flat.clone();
            apply_noise(&mut img, w, h, kind, 5, &mut ChaCha8Rng::seed_from_u64(0));
            assert_eq!(img, flat, "{kind:?}");
        }
    }

    #[test]
    fn short_buffer_is_left_alone() {
        let mut img = vec![1u8; 5];
        apply_noise(
            &mut img,
            4,
            4,
            NoiseKind::Gaussian,
            3,
            &mut ChaCha8Rng::seed_from_u64(0),
        );
        assert_eq!(img, vec![1u8; 5]);
    }
}
