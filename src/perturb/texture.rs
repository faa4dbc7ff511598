//! The generated marble texture: turbulent sine stripes over value noise, drawn with `image`.

use image::{Rgb as Px, RgbImage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Plain marble parameters (the resolved form of `spec::MarbleParams`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marble {
    /// Background colour, RGB 0..1.
    pub base_rgb: [f64; 3],
    /// Vein colour, RGB 0..1.
    pub vein_rgb: [f64; 3],
    /// Vein stripes across the image.
    pub stripes: f64,
    /// Turbulence strength (0 = straight stripes).
    pub turbulence: f64,
    /// Value-noise octaves.
    pub octaves: u32,
    /// Side of the square image, pixels.
    pub size_px: u32,
    /// Seed of the value noise.
    pub seed: u64,
}

/// Renders a square, tileable-looking marble image. Same parameters, same pixels.
pub fn marble(m: &Marble) -> RgbImage {
    let n = m.size_px.max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(m.seed);
    let noise = super::noise::fractal_noise(n as usize, n as usize, &mut rng);
    // Extra octaves beyond the field's 4 come from a second, finer field.
    let fine = if m.octaves > 4 {
        super::noise::fractal_noise(n as usize, n as usize, &mut rng)
    } else {
        vec![0.5; (n * n) as usize]
    };
    let fine_weight = (f64::from(m.octaves.saturating_sub(4)) / 4.0).min(1.0) * 0.3;
    RgbImage::from_fn(n, n, |x, y| {
        let i = (y * n + x) as usize;
        let t = f64::from(noise[i]) * (1.0 - fine_weight) + f64::from(fine[i]) * fine_weight;
        let u = f64::from(x) / f64::from(n) + f64::from(y) / f64::from(n) * 0.35;
        let v = (std::f64::consts::TAU * (u * m.stripes + m.turbulence * t)).sin();
        // Thin dark veins where the stripe crosses zero.
        let vein = (1.0 - v.abs()).powi(6);
        let px = |c: usize| {
            let c = m.base_rgb[c] * (1.0 - vein) + m.vein_rgb[c] * vein;
            (c.clamp(0.0, 1.0) * 255.0).round() as u8
        };
        Px([px(0), px(1), px(2)])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn white_marble(seed: u64) -> Marble {
        Marble {
            base_rgb: [0.93, 0.92, 0.90],
            vein_rgb: [0.55, 0.55, 0.58],
            stripes: 4.0,
            turbulence: 5.0,
            octaves: 5,
            size_px: 64,
            seed,
        }
    }

    #[test]
    fn marble_is_mostly_white_with_veins_and_seeded() {
        let img = marble(&white_marble(1));
        assert_eq!(img.dimensions(), (64, 64));
        let lum: Vec<f64> = img
            .pixels()
            .map(|p| f64::from(p.0[0]) + f64::from(p.0[1]) + f64::from(p.0[2]))
            .collect();
        let mean = lum.iter().sum::<f64>() / lum.len() as f64 / 3.0;
        assert!(mean > 180.0, "mean {mean}");
        let dark = lum.iter().filter(|l| **l / 3.0 < 200.0).count();
        assert!(dark > 40, "only {dark} vein pixels");
        assert_eq!(marble(&white_marble(1)), img);
        assert_ne!(marble(&white_marble(2)), img);
    }
}

/// Which two-colour pattern.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatternKind {
    /// A checkerboard.
    Checker,
    /// Vertical stripes.
    Stripe,
}

/// A generated two-colour pattern (the resolved form of `spec::PatternParams`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pattern {
    /// Checker or stripes.
    pub kind: PatternKind,
    /// First colour, RGB 0..1.
    pub rgb_a: [f64; 3],
    /// Second colour, RGB 0..1.
    pub rgb_b: [f64; 3],
    /// Cells (or stripe pairs) across the image.
    pub cells: u32,
    /// Side of the square image, pixels.
    pub size_px: u32,
}

/// Renders a pattern: cell `(i, j)` has colour a when `i + j` (checker) or `i` (stripe) is even.
pub fn pattern(p: &Pattern) -> RgbImage {
    let n = p.size_px.max(2);
    let cells = p.cells.clamp(1, n);
    let px = |c: [f64; 3]| Px(c.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8));
    let (a, b) = (px(p.rgb_a), px(p.rgb_b));
    RgbImage::from_fn(n, n, |x, y| {
        let i = x * cells / n;
        let j = y * cells / n;
        let even = match p.kind {
            PatternKind::Checker => (i + j).is_multiple_of(2),
            PatternKind::Stripe => i.is_multiple_of(2),
        };
        if even { a } else { b }
    })
}

#[cfg(test)]
mod pattern_tests {
    use super::*;

    #[test]
    fn checker_and_stripe_alternate_their_two_colours() {
        let mut p = Pattern {
            kind: PatternKind::Checker,
            rgb_a: [1.0, 0.0, 0.0],
            rgb_b: [0.0, 0.0, 1.0],
            cells: 4,
            size_px: 64,
        };
        let img = pattern(&p);
        assert_eq!(img.get_pixel(0, 0).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(16, 0).0, [0, 0, 255]);
        assert_eq!(img.get_pixel(16, 16).0, [255, 0, 0]);
        p.kind = PatternKind::Stripe;
        let img = pattern(&p);
        assert_eq!(img.get_pixel(0, 40).0, [255, 0, 0]);
        assert_eq!(img.get_pixel(16, 40).0, [0, 0, 255]);
        assert_eq!(pattern(&p), img, "same parameters, same pixels");
    }
}
