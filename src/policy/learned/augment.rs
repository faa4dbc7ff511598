//! openpi's training-time image augmentation (SPEC §11), per sample and seeded: for every
//! camera but the wrist a random crop to 95% of each side, resized back, and a rotation by a
//! uniform angle in (−5°, 5°); then for every camera ColorJitter with brightness 0.3, contrast
//! 0.4 and saturation 0.5, on images in [0, 1].
//!
//! It is generic image jitter, drawn the same way for every sample: it reads no perturbation,
//! no evaluation shift and no scene. Pure functions over data.
//!
//! Two choices where openpi's libraries leave room, both documented in docs/learned.md:
//! - the crop, the resize back and the rotation are one bilinear resample of the composed
//!   map (not three), and pixels the rotation brings in from outside the image are black;
//! - the colour factors apply in a fixed order (brightness, contrast, saturation), each
//!   clamped to [0, 1] as torchvision's `adjust_*` functions do.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::features::SmallImage;

/// `[train.augment]`: which transforms run, and how strongly. Every field's default is the
/// identity, so a config without the table trains exactly as before it existed;
/// [`AugmentConfig::openpi`] is the recipe the shipped `train.toml` sets.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Non-wrist cameras: side of the random crop as a fraction of the image side, resized
    /// back to the full side (openpi: 0.95; 1: no crop).
    pub crop_scale: f64,
    /// Non-wrist cameras: the rotation is drawn uniformly in (−r, r) degrees (openpi: 5).
    pub rotate_deg: f64,
    /// Every camera: brightness factor drawn in [1 − b, 1 + b] (openpi: 0.3).
    pub brightness: f64,
    /// Every camera: contrast factor drawn in [1 − c, 1 + c] (openpi: 0.4).
    pub contrast: f64,
    /// Every camera: saturation factor drawn in [1 − s, 1 + s] (openpi: 0.5).
    pub saturation: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            crop_scale: 1.0,
            rotate_deg: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
        }
    }
}

impl AugmentConfig {
    /// openpi's recipe (SPEC §11).
    pub fn openpi() -> Self {
        Self {
            crop_scale: 0.95,
            rotate_deg: 5.0,
            brightness: 0.3,
            contrast: 0.4,
            saturation: 0.5,
        }
    }

    /// True when no transform changes an image.
    pub fn is_identity(&self) -> bool {
        *self == Self::default()
    }

    /// Checks the ranges: the failing field (`train.augment.*`) and why.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let finite_in = |field: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err((field, format!("{v} is not a finite number in [{lo}, {hi}]")))
            }
        };
        finite_in("train.augment.crop_scale", self.crop_scale, 0.5, 1.0)?;
        finite_in("train.augment.rotate_deg", self.rotate_deg, 0.0, 45.0)?;
        finite_in("train.augment.brightness", self.brightness, 0.0, 1.0)?;
        finite_in("train.augment.contrast", self.contrast, 0.0, 1.0)?;
        finite_in("train.augment.saturation", self.saturation, 0.0, 1.0)
    }

    /// The evaluation view of a non-wrist camera: the centre crop of the training crop's size,
    /// resized back, with no rotation and no colour change. It is the mean of what training
    /// showed, as Diffusion Policy and robomimic pair a random training crop with a centre
    /// crop at test time: every training image is a 95% crop, so the full frame would be a
    /// 5% zoom the network never saw. Deterministic; the identity when `crop_scale` is 1.
    pub fn eval_view(&self, side_px: usize) -> CameraDraw {
        let crop = ((side_px as f64 * self.crop_scale).floor() as usize).clamp(1, side_px);
        let offset = (side_px - crop) as f64 / 2.0;
        CameraDraw {
            crop_px: crop,
            crop_x: offset,
            crop_y: offset,
            ..CameraDraw::identity(side_px)
        }
    }

    /// True when the evaluation view changes the image (a crop below the full side).
    pub fn has_eval_view(&self, side_px: usize) -> bool {
        ((side_px as f64 * self.crop_scale).floor() as usize) < side_px
    }

    /// Draws one camera's transform for an image of `side_px`; `geometric` is false for the
    /// wrist camera, which gets the colour jitter only.
    pub fn draw(&self, side_px: usize, geometric: bool, rng: &mut ChaCha8Rng) -> CameraDraw {
        let mut d = CameraDraw::identity(side_px);
        if geometric {
            // openpi crops to int(0.95 · side) pixels.
            let crop = ((side_px as f64 * self.crop_scale).floor() as usize).clamp(1, side_px);
            d.crop_px = crop;
            if crop < side_px {
                d.crop_x = rng.gen_range(0..=side_px - crop) as f64;
                d.crop_y = rng.gen_range(0..=side_px - crop) as f64;
            }
            if self.rotate_deg > 0.0 {
                d.angle_rad = rng
                    .gen_range(-self.rotate_deg..self.rotate_deg)
                    .to_radians();
            }
        }
        let mut factor = |spread: f64| {
            if spread > 0.0 {
                rng.gen_range((1.0 - spread).max(0.0)..=1.0 + spread)
            } else {
                1.0
            }
        };
        d.brightness = factor(self.brightness);
        d.contrast = factor(self.contrast);
        d.saturation = factor(self.saturation);
        d
    }
}

/// One camera's drawn transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraDraw {
    /// Side of the square image, pixels.
    pub side_px: usize,
    /// Side of the crop, pixels (`side_px`: no crop).
    pub crop_px: usize,
    /// Left column of the crop (a whole number when drawn; half-way for the evaluation view).
    pub crop_x: f64,
    /// Top row of the crop.
    pub crop_y: f64,
    /// Rotation of the content, counter-clockwise as displayed (torchvision's sense), radians.
    pub angle_rad: f64,
    /// Brightness factor.
    pub brightness: f64,
    /// Contrast factor.
    pub contrast: f64,
    /// Saturation factor.
    pub saturation: f64,
}

impl CameraDraw {
    /// The transform that changes nothing.
    pub fn identity(side_px: usize) -> Self {
        Self {
            side_px,
            crop_px: side_px,
            crop_x: 0.0,
            crop_y: 0.0,
            angle_rad: 0.0,
            brightness: 1.0,
            contrast: 1.0,
            saturation: 1.0,
        }
    }

    /// Where output pixel `(u, v)` (column, row; pixel centres at integers) samples the
    /// source image: the inverse of crop → resize back → rotate about the centre.
    pub fn source_of(&self, u: f64, v: f64) -> (f64, f64) {
        let c = (self.side_px as f64 - 1.0) / 2.0;
        let (s, co) = self.angle_rad.sin_cos();
        // Content turned counter-clockwise on screen (y down): the output pixel shows the
        // resized image at the point rotated back by the angle.
        let (dx, dy) = (u - c, v - c);
        let qx = c + co * dx - s * dy;
        let qy = c + s * dx + co * dy;
        let k = self.crop_px as f64 / self.side_px as f64;
        (
            self.crop_x + (qx + 0.5) * k - 0.5,
            self.crop_y + (qy + 0.5) * k - 0.5,
        )
    }

    /// True when the geometry is the identity (no crop, no rotation).
    fn geometry_is_identity(&self) -> bool {
        self.crop_px == self.side_px && self.angle_rad == 0.0
    }

    /// The transformed image, H×W×3 values in [0, 1], into `out` (resized to fit).
    pub fn apply(&self, img: &SmallImage, out: &mut Vec<f32>) {
        let side = img.side_px;
        out.clear();
        out.resize(side * side * 3, 0.0);
        if self.geometry_is_identity() {
            for (o, &v) in out.iter_mut().zip(&img.rgb) {
                *o = f32::from(v) / 255.0;
            }
        } else {
            self.resample(img, out);
        }
        self.jitter(out);
    }

    /// Bilinear resample of the composed geometric map; outside the image is black.
    fn resample(&self, img: &SmallImage, out: &mut [f32]) {
        let side = img.side_px;
        let last = side as f32 - 1.0;
        // The map is affine: source = origin + u·du + v·dv.
        let (ox, oy) = self.source_of(0.0, 0.0);
        let (ux, uy) = self.source_of(1.0, 0.0);
        let (vx, vy) = self.source_of(0.0, 1.0);
        let (ox, oy) = (ox as f32, oy as f32);
        let (dux, duy) = (ux as f32 - ox, uy as f32 - oy);
        let (dvx, dvy) = (vx as f32 - ox, vy as f32 - oy);
        let rgb = &img.rgb[..side * side * 3];
        for (v, row) in out.chunks_exact_mut(side * 3).enumerate() {
            let (rx, ry) = (ox + v as f32 * dvx, oy + v as f32 * dvy);
            for (u, o) in row.chunks_exact_mut(3).enumerate() {
                let sx = rx + u as f32 * dux;
                let sy = ry + u as f32 * duy;
                // Half a pixel of slack at the border, as a resize samples there.
                if !(-0.5..=last + 0.5).contains(&sx) || !(-0.5..=last + 0.5).contains(&sy) {
                    continue;
                }
                let (sx, sy) = (sx.clamp(0.0, last), sy.clamp(0.0, last));
                let (x0, y0) = (sx as usize, sy as usize);
                let (x1, y1) = ((x0 + 1).min(side - 1), (y0 + 1).min(side - 1));
                let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
                let w = [
                    (1.0 - fx) * (1.0 - fy) / 255.0,
                    fx * (1.0 - fy) / 255.0,
                    (1.0 - fx) * fy / 255.0,
                    fx * fy / 255.0,
                ];
                let at = [
                    (y0 * side + x0) * 3,
                    (y0 * side + x1) * 3,
                    (y1 * side + x0) * 3,
                    (y1 * side + x1) * 3,
                ];
                for (ch, o) in o.iter_mut().enumerate() {
                    *o = w[0] * f32::from(rgb[at[0] + ch])
                        + w[1] * f32::from(rgb[at[1] + ch])
                        + w[2] * f32::from(rgb[at[2] + ch])
                        + w[3] * f32::from(rgb[at[3] + ch]);
                }
            }
        }
    }

    /// Brightness, contrast, saturation, in that order, each clamped to [0, 1].
    fn jitter(&self, rgb: &mut [f32]) {
        let gray = |p: &[f32]| 0.2989 * p[0] + 0.587 * p[1] + 0.114 * p[2];
        let b = self.brightness as f32;
        // Brightness, and the mean grey of its result (what contrast blends towards).
        let mut grey_sum = 0f64;
        for p in rgb.chunks_exact_mut(3) {
            if b != 1.0 {
                for x in p.iter_mut() {
                    *x = (*x * b).clamp(0.0, 1.0);
                }
            }
            grey_sum += f64::from(gray(p));
        }
        let (c, s) = (self.contrast as f32, self.saturation as f32);
        if c == 1.0 && s == 1.0 {
            return;
        }
        let mean = (grey_sum / (rgb.len() / 3).max(1) as f64) as f32;
        for p in rgb.chunks_exact_mut(3) {
            if c != 1.0 {
                for x in p.iter_mut() {
                    *x = (c * *x + (1.0 - c) * mean).clamp(0.0, 1.0);
                }
            }
            if s != 1.0 {
                let g = gray(p);
                for x in p.iter_mut() {
                    *x = (s * *x + (1.0 - s) * g).clamp(0.0, 1.0);
                }
            }
        }
    }
}

/// The seed of one sample's augmentation: a function of the training seed, the epoch and the
/// sample only, so a sample is augmented the same way whatever batch it lands in.
pub fn sample_seed(seed: u64, epoch: usize, episode: usize, frame: usize) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in [seed, epoch as u64, episode as u64, frame as u64] {
        for b in v.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn image(side: usize, f: impl Fn(usize, usize, usize) -> u8) -> SmallImage {
        let mut rgb = Vec::with_capacity(side * side * 3);
        for y in 0..side {
            for x in 0..side {
                for ch in 0..3 {
                    rgb.push(f(x, y, ch));
                }
            }
        }
        SmallImage { side_px: side, rgb }
    }

    fn at(out: &[f32], side: usize, x: usize, y: usize, ch: usize) -> f32 {
        out[(y * side + x) * 3 + ch]
    }

    #[test]
    fn the_crop_box_is_int_095_of_the_side_and_lies_inside_the_image() {
        let cfg = AugmentConfig::openpi();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut min_x, mut max_x) = (usize::MAX, 0);
        for _ in 0..500 {
            let d = cfg.draw(64, true, &mut rng);
            assert_eq!(d.crop_px, 60, "int(0.95 · 64)");
            assert!(d.crop_x <= 4.0 && d.crop_y <= 4.0 && d.crop_x.fract() == 0.0);
            min_x = min_x.min(d.crop_x as usize);
            max_x = max_x.max(d.crop_x as usize);
        }
        assert_eq!((min_x, max_x), (0, 4), "every offset is drawn");
        assert_eq!(cfg.draw(128, true, &mut rng).crop_px, 121);
    }

    #[test]
    fn a_crop_resized_back_samples_the_crop_box_on_a_ramp() {
        // R = 4x: bilinear sampling of a linear ramp is exact, so each output column shows
        // the ramp at the column the crop box maps it to.
        let side = 64;
        let img = image(side, |x, _, ch| if ch == 0 { (x * 4) as u8 } else { 0 });
        let d = CameraDraw {
            crop_px: 60,
            crop_x: 3.0,
            crop_y: 1.0,
            ..CameraDraw::identity(side)
        };
        let mut out = Vec::new();
        d.apply(&img, &mut out);
        for u in [0usize, 10, 31, 63] {
            let src = 3.0 + (u as f64 + 0.5) * 60.0 / 64.0 - 0.5;
            let want = (4.0 * src / 255.0) as f32;
            let got = at(&out, side, u, 20, 0);
            assert!((got - want).abs() < 1e-5, "column {u}: {got} vs {want}");
        }
        // The crop's first source column is 3 − 0.47, its last 3 + 59 + 0.47: inside.
        assert!(at(&out, side, 0, 0, 0) > 0.0);
    }

    #[test]
    fn rotation_turns_the_content_counter_clockwise_by_the_angle() {
        // A quarter turn maps pixel centres onto pixel centres: exact values.
        let side = 16;
        let img = image(side, |x, y, ch| (x * 16 + y + ch) as u8);
        let d = CameraDraw {
            angle_rad: std::f64::consts::FRAC_PI_2,
            ..CameraDraw::identity(side)
        };
        let mut out = Vec::new();
        d.apply(&img, &mut out);
        // Counter-clockwise on screen: the source's top-right corner shows at the top left,
        // and the middle of its right edge at the middle of the top edge.
        let (sx, sy) = d.source_of(0.0, 0.0);
        assert!((sx - 15.0).abs() < 1e-9 && sy.abs() < 1e-9, "({sx}, {sy})");
        assert!((at(&out, side, 0, 0, 0) - f32::from(img.rgb[15 * 3]) / 255.0).abs() < 1e-6);
        // The middle of the right edge, (15, 7.5) in the source, shows at the top.
        let (sx, sy) = d.source_of(7.5, 0.0);
        assert!((sx - 15.0).abs() < 1e-9 && (sy - 7.5).abs() < 1e-9);
        // A small angle moves a pixel at radius r by about r·θ along the circle.
        let small = CameraDraw {
            angle_rad: 5f64.to_radians(),
            ..CameraDraw::identity(64)
        };
        let (sx, sy) = small.source_of(63.5, 31.5);
        let r = 32.0;
        assert!((sx - (31.5 + r * 5f64.to_radians().cos())).abs() < 1e-9);
        assert!((sy - (31.5 + r * 5f64.to_radians().sin())).abs() < 1e-9);
        // Corners turned in from outside the image are black.
        let wide = CameraDraw {
            angle_rad: 45f64.to_radians(),
            ..CameraDraw::identity(side)
        };
        let white = image(side, |_, _, _| 255);
        wide.apply(&white, &mut out);
        assert_eq!(at(&out, side, 0, 0, 0), 0.0);
        assert!((at(&out, side, 8, 8, 0) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn rotation_angles_and_jitter_factors_are_drawn_in_their_ranges() {
        let cfg = AugmentConfig::openpi();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for _ in 0..2000 {
            let d = cfg.draw(64, true, &mut rng);
            assert!(d.angle_rad.abs() < 5f64.to_radians());
            lo = lo.min(d.angle_rad);
            hi = hi.max(d.angle_rad);
            assert!((0.7..=1.3).contains(&d.brightness));
            assert!((0.6..=1.4).contains(&d.contrast));
            assert!((0.5..=1.5).contains(&d.saturation));
        }
        assert!(lo < -4.5f64.to_radians() && hi > 4.5f64.to_radians());
    }

    #[test]
    fn jitter_factors_act_as_torchvision_defines_them() {
        let side = 2;
        // Two grey levels: 0.2 and 0.6 (51 and 153 of 255), so the mean grey is 0.4.
        let img = image(side, |x, _, _| if x == 0 { 51 } else { 153 });
        let mut out = Vec::new();
        let b = CameraDraw {
            brightness: 1.25,
            ..CameraDraw::identity(side)
        };
        b.apply(&img, &mut out);
        assert!((at(&out, side, 0, 0, 0) - 0.25).abs() < 1e-6);
        assert!((at(&out, side, 1, 0, 1) - 0.75).abs() < 1e-6);
        let c = CameraDraw {
            contrast: 0.5,
            ..CameraDraw::identity(side)
        };
        c.apply(&img, &mut out);
        // 0.5 · 0.2 + 0.5 · mean (0.4 · (0.2989 + 0.587 + 0.114) = 0.39996).
        assert!((at(&out, side, 0, 0, 0) - (0.1 + 0.5 * 0.39996)).abs() < 1e-5);
        // Saturation 0 is the grey image: a pure red pixel becomes 0.2989 in every channel.
        let red = image(1, |_, _, ch| if ch == 0 { 255 } else { 0 });
        let s = CameraDraw {
            saturation: 0.0,
            ..CameraDraw::identity(1)
        };
        s.apply(&red, &mut out);
        for v in &out {
            assert!((v - 0.2989).abs() < 1e-6, "{out:?}");
        }
        // Brightness saturates at 1.
        let bright = CameraDraw {
            brightness: 3.0,
            ..CameraDraw::identity(side)
        };
        bright.apply(&img, &mut out);
        assert_eq!(at(&out, side, 1, 1, 2), 1.0);
    }

    #[test]
    fn the_wrist_camera_gets_colour_jitter_only() {
        let cfg = AugmentConfig::openpi();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..100 {
            let d = cfg.draw(64, false, &mut rng);
            assert_eq!(
                (d.crop_px, d.crop_x, d.crop_y, d.angle_rad),
                (64, 0.0, 0.0, 0.0)
            );
            assert!(d.geometry_is_identity());
        }
        let colour_only = AugmentConfig {
            crop_scale: 0.95,
            rotate_deg: 5.0,
            ..AugmentConfig::default()
        };
        let d = colour_only.draw(64, false, &mut rng);
        assert_eq!(d, CameraDraw::identity(64));
    }

    #[test]
    fn the_identity_leaves_the_bytes_as_unit_values() {
        let img = image(8, |x, y, ch| (x * 30 + y * 3 + ch) as u8);
        let mut out = Vec::new();
        let cfg = AugmentConfig::default();
        assert!(cfg.is_identity());
        cfg.draw(8, true, &mut ChaCha8Rng::seed_from_u64(0))
            .apply(&img, &mut out);
        for (o, &v) in out.iter().zip(&img.rgb) {
            assert_eq!(*o, f32::from(v) / 255.0);
        }
    }

    #[test]
    fn the_evaluation_view_is_the_centred_training_crop() {
        let cfg = AugmentConfig::openpi();
        let d = cfg.eval_view(96);
        assert_eq!((d.crop_px, d.crop_x, d.crop_y), (91, 2.5, 2.5));
        assert_eq!(
            (d.angle_rad, d.brightness, d.contrast, d.saturation),
            (0.0, 1.0, 1.0, 1.0)
        );
        // The centre pixel samples the centre.
        let (sx, sy) = d.source_of(47.5, 47.5);
        assert!((sx - 47.5).abs() < 1e-9 && (sy - 47.5).abs() < 1e-9);
        // Its crop box is the mean of the drawn ones.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let n = 4000;
        let mean: f64 = (0..n)
            .map(|_| cfg.draw(96, true, &mut rng).crop_x)
            .sum::<f64>()
            / n as f64;
        assert!((mean - 2.5).abs() < 0.1, "{mean}");
        assert!(cfg.has_eval_view(96));
        assert!(!AugmentConfig::default().has_eval_view(96));
        assert_eq!(
            AugmentConfig::default().eval_view(96),
            CameraDraw::identity(96)
        );
    }

    #[test]
    fn bad_ranges_name_the_field() {
        let bad = AugmentConfig {
            contrast: 1.5,
            ..AugmentConfig::openpi()
        };
        assert_eq!(bad.check().unwrap_err().0, "train.augment.contrast");
        let bad = AugmentConfig {
            crop_scale: f64::NAN,
            ..AugmentConfig::openpi()
        };
        assert_eq!(bad.check().unwrap_err().0, "train.augment.crop_scale");
        assert!(AugmentConfig::openpi().check().is_ok());
    }

    #[test]
    fn sample_seeds_depend_on_every_part() {
        let s = sample_seed(0, 1, 2, 3);
        assert_eq!(s, sample_seed(0, 1, 2, 3));
        for other in [
            sample_seed(1, 1, 2, 3),
            sample_seed(0, 2, 2, 3),
            sample_seed(0, 1, 3, 3),
            sample_seed(0, 1, 2, 4),
        ] {
            assert_ne!(s, other);
        }
    }
}
