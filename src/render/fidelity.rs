//! Image fidelity: PSNR and SSIM between two RGB frames of the same size.
//!
//! Pure functions over row-major `H×W×3` byte buffers, no I/O. SSIM follows Wang et al.
//! (2004): an 11×11 Gaussian window with σ = 1.5, K1 = 0.01, K2 = 0.03, dynamic range 255,
//! computed per channel over the window positions that fit inside the image ("valid"), and
//! averaged over the three channels.

/// Errors of the fidelity metrics.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FidelityError {
    /// The two images differ in size, or a buffer does not hold `width × height × 3` bytes.
    #[error("images do not match: {width}×{height} RGB needs {expected} bytes, got {a} and {b}")]
    SizeMismatch {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// `width × height × 3`.
        expected: usize,
        /// Length of the first buffer.
        a: usize,
        /// Length of the second buffer.
        b: usize,
    },
    /// The image is smaller than the SSIM window.
    #[error("SSIM needs at least {WINDOW}×{WINDOW} pixels, got {width}×{height}")]
    TooSmall {
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
    },
}

/// Side of the SSIM window, pixels.
pub const WINDOW: usize = 11;
/// Standard deviation of the SSIM window's Gaussian, pixels.
pub const SIGMA: f64 = 1.5;
const K1: f64 = 0.01;
const K2: f64 = 0.03;
const RANGE: f64 = 255.0;

fn check(a: &[u8], b: &[u8], width: usize, height: usize) -> Result<(), FidelityError> {
    let expected = width * height * 3;
    if a.len() != expected || b.len() != expected {
        return Err(FidelityError::SizeMismatch {
            width,
            height,
            expected,
            a: a.len(),
            b: b.len(),
        });
    }
    Ok(())
}

/// Peak signal-to-noise ratio over all RGB samples, dB: `10·log10(255² / MSE)`.
/// Identical images give `f64::INFINITY`.
pub fn psnr(a: &[u8], b: &[u8], width: usize, height: usize) -> Result<f64, FidelityError> {
    check(a, b, width, height)?;
    let sq: u64 = a
        .iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = x as i64 - y as i64;
            (d * d) as u64
        })
        .sum();
    if sq == 0 {
        return Ok(f64::INFINITY);
    }
    let mse = sq as f64 / a.len() as f64;
    Ok(10.0 * (RANGE * RANGE / mse).log10())
}

/// The normalised 1-D Gaussian of the SSIM window.
fn gaussian() -> [f64; WINDOW] {
    let half = (WINDOW / 2) as f64;
    let mut w: [f64; WINDOW] =
        std::array::from_fn(|i| (-((i as f64 - half).powi(2)) / (2.0 * SIGMA * SIGMA)).exp());
    let sum: f64 = w.iter().sum();
    for v in &mut w {
        *v /= sum;
    }
    w
}

/// Separable "valid" filtering of a `width × height` plane with `kernel`: the output is
/// `(width − 10) × (height − 10)`.
fn filter_valid(plane: &[f64], width: usize, height: usize, kernel: &[f64; WINDOW]) -> Vec<f64> {
    let ow = width + 1 - WINDOW;
    let oh = height + 1 - WINDOW;
    let mut rows = vec![0.0; ow * height];
    for y in 0..height {
        let src = &plane[y * width..(y + 1) * width];
        for x in 0..ow {
            rows[y * ow + x] = kernel
                .iter()
                .zip(&src[x..x + WINDOW])
                .map(|(k, v)| k * v)
                .sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = kernel
                .iter()
                .enumerate()
                .map(|(i, k)| k * rows[(y + i) * ow + x])
                .sum();
        }
    }
    out
}

/// Mean SSIM of one channel.
fn ssim_plane(x: &[f64], y: &[f64], width: usize, height: usize) -> f64 {
    let k = gaussian();
    let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
    let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
    let xy: Vec<f64> = x.iter().zip(y).map(|(a, b)| a * b).collect();
    let mx = filter_valid(x, width, height, &k);
    let my = filter_valid(y, width, height, &k);
    let sxx = filter_valid(&xx, width, height, &k);
    let syy = filter_valid(&yy, width, height, &k);
    let sxy = filter_valid(&xy, width, height, &k);
    let c1 = (K1 * RANGE).powi(2);
    let c2 = (K2 * RANGE).powi(2);
    let n = mx.len();
    let total: f64 = (0..n)
        .map(|i| {
            let (mx, my) = (mx[i], my[i]);
            let vx = sxx[i] - mx * mx;
            let vy = syy[i] - my * my;
            let cov = sxy[i] - mx * my;
            ((2.0 * mx * my + c1) * (2.0 * cov + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
        })
        .sum();
    total / n as f64
}

/// Structural similarity (Wang et al. 2004), per channel then averaged; 1.0 for identical
/// images.
pub fn ssim(a: &[u8], b: &[u8], width: usize, height: usize) -> Result<f64, FidelityError> {
    check(a, b, width, height)?;
    if width < WINDOW || height < WINDOW {
        return Err(FidelityError::TooSmall { width, height });
    }
    let channel =
        |img: &[u8], c: usize| -> Vec<f64> { img.chunks_exact(3).map(|p| p[c] as f64).collect() };
    let sum: f64 = (0..3)
        .map(|c| ssim_plane(&channel(a, c), &channel(b, c), width, height))
        .sum();
    Ok(sum / 3.0)
}

/// The image turned by 180° (rows and columns reversed), as `img[::-1, ::-1]` does.
pub fn rotate_180(rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(rgb.len());
    for px in rgb.chunks_exact(3).rev() {
        out.extend_from_slice(px);
    }
    out
}

/// The image mirrored left to right (columns reversed), as `img[:, ::-1]` does.
pub fn mirror_columns(rgb: &[u8], width: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(rgb.len());
    for row in rgb.chunks_exact(width * 3) {
        for px in row.chunks_exact(3).rev() {
            out.extend_from_slice(px);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn gradient(w: usize, h: usize) -> Vec<u8> {
        (0..w * h * 3)
            .map(|i| {
                let p = i / 3;
                ((p % w) * 7 + (p / w) * 3 + (i % 3) * 40) as u8
            })
            .collect()
    }

    #[test]
    fn identical_images_are_perfect() {
        let img = gradient(32, 24);
        assert_eq!(psnr(&img, &img, 32, 24).unwrap(), f64::INFINITY);
        assert!((ssim(&img, &img, 32, 24).unwrap() - 1.0).abs() < 1e-12);
    }

    /// A constant offset of 10 on every sample: MSE 100, PSNR 10·log10(65025/100).
    #[test]
    fn psnr_of_a_known_offset() {
        let a = vec![100u8; 16 * 16 * 3];
        let b = vec![110u8; 16 * 16 * 3];
        let expected = 10.0 * (65025.0f64 / 100.0).log10();
        assert!((psnr(&a, &b, 16, 16).unwrap() - expected).abs() < 1e-9);
        // Flat images: variance and covariance are 0, so SSIM is the luminance term alone.
        let c1 = (0.01f64 * 255.0).powi(2);
        let lum = (2.0 * 100.0 * 110.0 + c1) / (100.0f64.powi(2) + 110.0f64.powi(2) + c1);
        assert!((ssim(&a, &b, 16, 16).unwrap() - lum).abs() < 1e-9);
    }

    /// Uniform noise of ±20 on mid-grey: PSNR near 10·log10(65025/σ²) with σ² = (41²−1)/12,
    /// SSIM well below 1 and falling with more noise.
    #[test]
    fn noise_lowers_both_metrics() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (w, h) = (64, 64);
        let a = gradient(w, h);
        let noisy = |amp: i32, rng: &mut rand_chacha::ChaCha8Rng| -> Vec<u8> {
            a.iter()
                .map(|&v| (v as i32 + rng.gen_range(-amp..=amp)).clamp(0, 255) as u8)
                .collect()
        };
        let b = noisy(20, &mut rng);
        let c = noisy(40, &mut rng);
        let p = psnr(&a, &b, w, h).unwrap();
        let var = (41.0f64 * 41.0 - 1.0) / 12.0;
        let expected = 10.0 * (65025.0 / var).log10();
        assert!((p - expected).abs() < 0.5, "psnr {p} vs {expected}");
        let (sb, sc) = (ssim(&a, &b, w, h).unwrap(), ssim(&a, &c, w, h).unwrap());
        assert!(sb < 0.9 && sc < sb && sc > 0.0, "ssim {sb} {sc}");
    }

    #[test]
    fn mismatched_or_tiny_images_are_errors() {
        let a = vec![0u8; 12];
        assert!(psnr(&a, &a[..9], 2, 2).is_err());
        assert!(matches!(
            ssim(&a, &a, 2, 2),
            Err(FidelityError::TooSmall { .. })
        ));
    }

    #[test]
    fn rotation_and_mirror() {
        let img = [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4];
        assert_eq!(rotate_180(&img), vec![4, 4, 4, 3, 3, 3, 2, 2, 2, 1, 1, 1]);
        assert_eq!(
            mirror_columns(&img, 2),
            vec![2, 2, 2, 1, 1, 1, 4, 4, 4, 3, 3, 3]
        );
    }
}
