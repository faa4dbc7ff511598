//! Episode videos: the camera frames side by side, the detector's score strip under them, as
//! an animated PNG (APNG).
//!
//! APNG, not GIF, MP4 or WebM: Chromium, Firefox and Safari play it in a plain `<img>` (no
//! codec, no `<video>` element, no script), its encoder is the `png` crate the `image` crate
//! already uses (pure Rust, maintained by image-rs; no new dependency), and deflate on one
//! 256-colour palette per clip with only the changed rectangle of each frame stored keeps a
//! 128 px, 44-frame clip of both cameras at a few hundred kB. A printed page shows its first
//! frame, which already holds the whole score curve, the band and the alarm.
//!
//! Everything here is pure: images in, bytes out.

use crate::types::Image;

/// Video errors.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// There is no frame to encode.
    #[error("no frames to encode")]
    NoFrames,
    /// The frames differ in size.
    #[error("frame {index} is {got_w}x{got_h}, the first is {want_w}x{want_h}")]
    Size {
        /// The frame's index.
        index: usize,
        /// Its width.
        got_w: u32,
        /// Its height.
        got_h: u32,
        /// The first frame's width.
        want_w: u32,
        /// The first frame's height.
        want_h: u32,
    },
    /// The PNG encoder failed.
    #[error("APNG encoder: {0}")]
    Encode(String),
}

/// A detector's account of one episode: its score per inference, its band and its alarm.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreTrack {
    /// Score s_t per inference.
    pub scores: Vec<f32>,
    /// Band δ_t per inference (as many as `scores`; infinite where it never alarms).
    pub band: Vec<f64>,
    /// First inference whose score reached the band (within the horizon).
    pub alarm: Option<usize>,
    /// Inferences the detector reads (its horizon), when fewer than the episode's; the strip
    /// greys what lies past it.
    pub horizon: Option<usize>,
}

/// One moment of an episode: the cameras' images at an inference.
#[derive(Debug, Clone, PartialEq)]
pub struct Moment {
    /// Inference index (the score strip's cursor).
    pub inference: usize,
    /// One image per camera, left to right.
    pub cameras: Vec<Image>,
}

/// How a clip is laid out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// Side of each camera tile, pixels.
    pub tile_px: u32,
    /// Height of the score strip, pixels (0: none).
    pub strip_px: u32,
    /// Display time of one frame, ms.
    pub frame_ms: u32,
    /// At most this many frames (every k-th moment is kept).
    pub max_frames: usize,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            tile_px: 128,
            strip_px: 56,
            frame_ms: 150,
            max_frames: 48,
        }
    }
}

const WHITE: [u8; 3] = [255, 255, 255];
const GRID: [u8; 3] = [225, 225, 225];
const AXIS: [u8; 3] = [150, 150, 150];
const SCORE_FAINT: [u8; 3] = [140, 178, 222];
const SCORE: [u8; 3] = [31, 90, 180];
const BAND: [u8; 3] = [235, 120, 20];
const ALARM: [u8; 3] = [210, 30, 30];
const AFTER_ALARM: [u8; 3] = [252, 226, 226];
const CURSOR: [u8; 3] = [60, 60, 60];
const MISSING: [u8; 3] = [70, 70, 70];
const PAST_HORIZON: [u8; 3] = [236, 236, 236];
/// The colours the strip is drawn with; they keep their own palette entries.
const STRIP_COLOURS: [[u8; 3]; 11] = [
    WHITE,
    GRID,
    AXIS,
    SCORE_FAINT,
    SCORE,
    BAND,
    ALARM,
    AFTER_ALARM,
    CURSOR,
    MISSING,
    PAST_HORIZON,
];

/// Every `k`-th of `n` items so that at most `max` remain (the last one always kept).
pub fn thin(n: usize, max: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let k = n.div_ceil(max.max(1));
    let mut keep: Vec<usize> = (0..n).step_by(k.max(1)).collect();
    if keep.last() != Some(&(n - 1)) {
        keep.push(n - 1);
    }
    keep
}

/// Box-filter resize of `img` to `side`×`side`.
fn fit_tile(img: &Image, side: u32) -> Image {
    if img.width == side && img.height == side {
        return img.clone();
    }
    let mut out = Image::black(side, side);
    if img.width == 0 || img.height == 0 || !img.is_consistent() {
        fill(&mut out, 0, 0, side, side, MISSING);
        return out;
    }
    for y in 0..side {
        let y0 = (y as u64 * img.height as u64 / side as u64) as u32;
        let y1 = (((y + 1) as u64 * img.height as u64).div_ceil(side as u64) as u32).max(y0 + 1);
        for x in 0..side {
            let x0 = (x as u64 * img.width as u64 / side as u64) as u32;
            let x1 = (((x + 1) as u64 * img.width as u64).div_ceil(side as u64) as u32).max(x0 + 1);
            let mut acc = [0u32; 3];
            let mut n = 0u32;
            for yy in y0..y1.min(img.height) {
                for xx in x0..x1.min(img.width) {
                    let i = (yy as usize * img.width as usize + xx as usize) * 3;
                    for (a, &v) in acc.iter_mut().zip(&img.rgb[i..i + 3]) {
                        *a += v as u32;
                    }
                    n += 1;
                }
            }
            let o = (y as usize * side as usize + x as usize) * 3;
            for (d, a) in out.rgb[o..o + 3].iter_mut().zip(acc) {
                *d = (a / n.max(1)) as u8;
            }
        }
    }
    out
}

fn put(img: &mut Image, x: i64, y: i64, c: [u8; 3]) {
    if x < 0 || y < 0 || x >= img.width as i64 || y >= img.height as i64 {
        return;
    }
    let i = (y as usize * img.width as usize + x as usize) * 3;
    img.rgb[i..i + 3].copy_from_slice(&c);
}

fn fill(img: &mut Image, x: u32, y: u32, w: u32, h: u32, c: [u8; 3]) {
    for yy in y..(y + h).min(img.height) {
        for xx in x..(x + w).min(img.width) {
            put(img, xx as i64, yy as i64, c);
        }
    }
}

/// A line two pixels thick from `(x0, y0)` to `(x1, y1)`.
fn line(img: &mut Image, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        put(img, x, y, c);
        put(img, x, y + 1, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// The score strip: the band (orange), the score curve (blue; faint past the cursor), the
/// alarm (red line, shaded after), what lies past the horizon (grey), the cursor (dotted), on
/// `width`×`height` pixels.
pub fn score_strip(track: &ScoreTrack, width: u32, height: u32, cursor: Option<usize>) -> Image {
    let mut img = Image::black(width, height);
    fill(&mut img, 0, 0, width, height, WHITE);
    let n = track.scores.len();
    if n == 0 || width < 4 || height < 4 {
        return img;
    }
    let finite_band = track.band.iter().copied().filter(|b| b.is_finite());
    let values = track.scores.iter().map(|&s| s as f64).chain(finite_band);
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    let (lo, hi) = if lo.is_finite() && hi > lo {
        let pad = 0.08 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let (left, right, top, bottom) = (2i64, width as i64 - 3, 2i64, height as i64 - 3);
    let xs = |t: usize| left + ((right - left) as f64 * t as f64 / (n - 1).max(1) as f64) as i64;
    let ys = |v: f64| {
        let f = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
        bottom - ((bottom - top) as f64 * f).round() as i64
    };
    if let Some(a) = track.alarm.filter(|&a| a < n) {
        let x = xs(a).max(0) as u32;
        fill(&mut img, x, 0, width - x, height, AFTER_ALARM);
    }
    if let Some(h) = track.horizon.filter(|&h| h > 0 && h < n) {
        let x = xs(h - 1).max(0) as u32 + 1;
        fill(
            &mut img,
            x,
            0,
            width.saturating_sub(x),
            height,
            PAST_HORIZON,
        );
    }
    for k in 1..4 {
        let y = top + (bottom - top) * k / 4;
        for x in left..=right {
            put(&mut img, x, y, GRID);
        }
    }
    for x in left..=right {
        put(&mut img, x, bottom + 1, AXIS);
    }
    let band: Vec<Option<i64>> = (0..n)
        .map(|t| track.band.get(t).filter(|b| b.is_finite()).map(|&b| ys(b)))
        .collect();
    for t in 1..n {
        if let (Some(a), Some(b)) = (band[t - 1], band[t]) {
            line(&mut img, (xs(t - 1), a), (xs(t), b), BAND);
        }
    }
    let seen = cursor.map_or(n, |c| c.min(n - 1));
    for t in 1..n {
        let colour = if t <= seen { SCORE } else { SCORE_FAINT };
        let (a, b) = (track.scores[t - 1] as f64, track.scores[t] as f64);
        line(&mut img, (xs(t - 1), ys(a)), (xs(t), ys(b)), colour);
    }
    if n == 1 {
        line(
            &mut img,
            (xs(0), ys(track.scores[0] as f64)),
            (right, ys(track.scores[0] as f64)),
            SCORE,
        );
    }
    if let Some(a) = track.alarm.filter(|&a| a < n) {
        for y in 0..height as i64 {
            put(&mut img, xs(a), y, ALARM);
            put(&mut img, xs(a) + 1, y, ALARM);
        }
    }
    if let Some(c) = cursor {
        let x = xs(c.min(n - 1));
        for y in (0..height as i64).step_by(2) {
            put(&mut img, x, y, CURSOR);
        }
    }
    img
}

/// The frames of a clip: every moment's cameras side by side (tiles of `layout.tile_px`) and,
/// with a track, the score strip under them with its cursor at the moment's inference.
pub fn compose(moments: &[Moment], track: Option<&ScoreTrack>, layout: &Layout) -> Vec<Image> {
    let cams = moments
        .iter()
        .map(|m| m.cameras.len())
        .max()
        .unwrap_or(1)
        .max(1) as u32;
    let width = cams * layout.tile_px;
    let strip = if track.is_some() { layout.strip_px } else { 0 };
    let height = layout.tile_px + strip;
    thin(moments.len(), layout.max_frames)
        .into_iter()
        .map(|k| {
            let m = &moments[k];
            let mut out = Image::black(width, height);
            for c in 0..cams {
                let tile = match m.cameras.get(c as usize) {
                    Some(img) => fit_tile(img, layout.tile_px),
                    None => {
                        let mut t = Image::black(layout.tile_px, layout.tile_px);
                        fill(&mut t, 0, 0, layout.tile_px, layout.tile_px, MISSING);
                        t
                    }
                };
                blit(&mut out, &tile, c * layout.tile_px, 0);
            }
            if let Some(t) = track {
                let s = score_strip(t, width, strip, Some(m.inference));
                blit(&mut out, &s, 0, layout.tile_px);
            }
            out
        })
        .collect()
}

fn blit(dst: &mut Image, src: &Image, x0: u32, y0: u32) {
    for y in 0..src.height.min(dst.height.saturating_sub(y0)) {
        let w = src.width.min(dst.width.saturating_sub(x0)) as usize;
        let s = y as usize * src.width as usize * 3;
        let d = ((y + y0) as usize * dst.width as usize + x0 as usize) * 3;
        dst.rgb[d..d + w * 3].copy_from_slice(&src.rgb[s..s + w * 3]);
    }
}

/// One palette for a whole clip: the strip's colours first, then NeuQuant's colours for the
/// rest, learnt on a sample of the frames; a 15-bit lookup table maps pixels to entries.
struct Palette {
    rgb: Vec<u8>,
    lut: Vec<u8>,
}

impl Palette {
    fn learn(frames: &[Image]) -> Palette {
        let fixed = STRIP_COLOURS.len();
        let mut sample = Vec::new();
        for k in thin(frames.len(), 8) {
            for px in frames[k].rgb.chunks_exact(3) {
                sample.extend_from_slice(&[px[0], px[1], px[2], 255]);
            }
        }
        let nq = color_quant::NeuQuant::new(10, 256 - fixed, &sample);
        let mut rgb: Vec<u8> = STRIP_COLOURS.iter().flatten().copied().collect();
        rgb.extend(nq.color_map_rgb());
        let mut lut = vec![0u8; 1 << 15];
        for (key, slot) in lut.iter_mut().enumerate() {
            let c = |shift: usize| (((key >> shift) & 31) << 3 | 4) as u8;
            let px = [c(10), c(5), c(0), 255];
            *slot = (fixed + nq.index_of(&px)).min(255) as u8;
        }
        for (i, c) in STRIP_COLOURS.iter().enumerate() {
            // Exact strip colours map to their own entries, whatever NeuQuant learnt.
            lut[Self::key(c)] = i as u8;
        }
        Palette { rgb, lut }
    }

    fn key(px: &[u8]) -> usize {
        ((px[0] as usize >> 3) << 10) | ((px[1] as usize >> 3) << 5) | (px[2] as usize >> 3)
    }

    fn index(&self, img: &Image) -> Vec<u8> {
        img.rgb
            .chunks_exact(3)
            .map(|px| self.lut[Self::key(px)])
            .collect()
    }
}

/// The smallest rectangle `(x, y, w, h)` where `a` and `b` (indexed, `width` wide) differ.
fn changed(a: &[u8], b: &[u8], width: usize) -> Option<(u32, u32, u32, u32)> {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (i, (p, q)) in a.iter().zip(b).enumerate() {
        if p != q {
            let (x, y) = (i % width, i / width);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    (x0 != usize::MAX).then(|| {
        (
            x0 as u32,
            y0 as u32,
            (x1 - x0 + 1) as u32,
            (y1 - y0 + 1) as u32,
        )
    })
}

/// Encodes `frames` as a looping APNG, each shown `frame_ms`.
pub fn encode_apng(frames: &[Image], frame_ms: u32) -> Result<Vec<u8>, VideoError> {
    let first = frames.first().ok_or(VideoError::NoFrames)?;
    let (w, h) = (first.width, first.height);
    for (index, f) in frames.iter().enumerate() {
        if f.width != w || f.height != h || !f.is_consistent() {
            return Err(VideoError::Size {
                index,
                got_w: f.width,
                got_h: f.height,
                want_w: w,
                want_h: h,
            });
        }
    }
    let palette = Palette::learn(frames);
    let indexed: Vec<Vec<u8>> = frames.iter().map(|f| palette.index(f)).collect();
    let e = |e: png::EncodingError| VideoError::Encode(e.to_string());
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Indexed);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_palette(palette.rgb.clone());
        enc.set_compression(png::Compression::Balanced);
        enc.set_animated(frames.len() as u32, 0).map_err(e)?;
        let delay = frame_ms.clamp(10, 60_000) as u16;
        enc.set_frame_delay(delay, 1000).map_err(e)?;
        enc.set_dispose_op(png::DisposeOp::None).map_err(e)?;
        enc.set_blend_op(png::BlendOp::Source).map_err(e)?;
        let mut writer = enc.write_header().map_err(e)?;
        writer.write_image_data(&indexed[0]).map_err(e)?;
        for k in 1..indexed.len() {
            let (x, y, cw, ch) =
                changed(&indexed[k - 1], &indexed[k], w as usize).unwrap_or((0, 0, 1, 1));
            let mut region = Vec::with_capacity((cw * ch) as usize);
            for row in y..y + ch {
                let s = (row * w + x) as usize;
                region.extend_from_slice(&indexed[k][s..s + cw as usize]);
            }
            writer.reset_frame_position().map_err(e)?;
            writer.set_frame_dimension(cw, ch).map_err(e)?;
            writer.set_frame_position(x, y).map_err(e)?;
            writer.write_image_data(&region).map_err(e)?;
        }
        writer.finish().map_err(e)?;
    }
    Ok(out)
}

/// A still PNG of one image.
pub fn encode_png(img: &Image) -> Result<Vec<u8>, VideoError> {
    let e = |e: png::EncodingError| VideoError::Encode(e.to_string());
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, img.width, img.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(e)?;
        writer.write_image_data(&img.rgb).map_err(e)?;
        writer.finish().map_err(e)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32, shift: u8) -> Image {
        let mut img = Image::black(w, h);
        for y in 0..h {
            for x in 0..w {
                let i = ((y * w + x) * 3) as usize;
                img.rgb[i] = (x as u8).wrapping_mul(2).wrapping_add(shift);
                img.rgb[i + 1] = (y as u8).wrapping_mul(2);
                img.rgb[i + 2] = 128;
            }
        }
        img
    }

    fn track() -> ScoreTrack {
        ScoreTrack {
            scores: (0..20).map(|t| t as f32 * 0.05).collect(),
            band: vec![0.6; 20],
            alarm: Some(12),
            horizon: None,
        }
    }

    #[test]
    fn thinning_keeps_at_most_max_and_the_last() {
        assert_eq!(thin(0, 5), Vec::<usize>::new());
        assert_eq!(thin(3, 5), vec![0, 1, 2]);
        let k = thin(100, 48);
        assert!(
            k.len() <= 49 && k[0] == 0 && *k.last().unwrap() == 99,
            "{k:?}"
        );
    }

    /// The strip shows the alarm in red at the alarm's column, the band in orange, and the
    /// score in full blue up to the cursor only.
    #[test]
    fn the_strip_marks_band_alarm_and_cursor() {
        let t = track();
        let s = score_strip(&t, 200, 50, Some(5));
        let px = |x: u32, y: u32| {
            let i = ((y * 200 + x) * 3) as usize;
            [s.rgb[i], s.rgb[i + 1], s.rgb[i + 2]]
        };
        let alarm_x = 2 + (195.0 * 12.0 / 19.0) as u32;
        assert_eq!(px(alarm_x, 1), ALARM);
        assert_eq!(px(alarm_x + 5, 1), AFTER_ALARM, "shaded after the alarm");
        assert_eq!(px(10, 1), WHITE, "not before it");
        let count = |c: [u8; 3]| s.rgb.chunks_exact(3).filter(|p| **p == c).count();
        assert!(count(BAND) > 100, "the band is drawn");
        assert!(count(SCORE) > 20 && count(SCORE_FAINT) > 40);
        let none = ScoreTrack {
            alarm: None,
            horizon: Some(15),
            ..t
        };
        let none = score_strip(&none, 200, 50, None);
        assert_eq!(none.rgb.chunks_exact(3).filter(|p| **p == ALARM).count(), 0);
        let i = |x: u32| ((x + 200) * 3) as usize;
        assert_eq!(
            &none.rgb[i(195)..i(195) + 3],
            &PAST_HORIZON,
            "greyed past the horizon"
        );
        assert_eq!(&none.rgb[i(10)..i(10) + 3], &WHITE);
    }

    /// The APNG decodes to as many frames as were given, at the clip's size, and its frames
    /// look like the input (palette error small); strip colours survive exactly.
    #[test]
    fn apng_round_trips() {
        let moments: Vec<Moment> = (0..10)
            .map(|k| Moment {
                inference: k * 2,
                cameras: vec![gradient(64, 64, k as u8 * 3), gradient(64, 64, 0)],
            })
            .collect();
        let layout = Layout {
            tile_px: 32,
            strip_px: 20,
            ..Layout::default()
        };
        let frames = compose(&moments, Some(&track()), &layout);
        assert_eq!(frames.len(), 10);
        assert_eq!((frames[0].width, frames[0].height), (64, 52));
        let bytes = encode_apng(&frames, 120).unwrap();
        let mut dec = png::Decoder::new(std::io::Cursor::new(&bytes));
        dec.set_transformations(png::Transformations::EXPAND);
        let mut reader = dec.read_info().unwrap();
        let info = reader.info();
        assert_eq!((info.width, info.height), (64, 52));
        assert_eq!(info.animation_control.unwrap().num_frames, 10);
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let first = reader.next_frame(&mut buf).unwrap();
        assert_eq!((first.width, first.height), (64, 52));
        let err: f64 = buf[..first.buffer_size()]
            .iter()
            .zip(&frames[0].rgb)
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .sum::<f64>()
            / frames[0].rgb.len() as f64;
        assert!(err < 8.0, "mean abs error {err}");
        let strip_start = (32 * 64 * 3) as usize;
        assert_eq!(
            &buf[strip_start..first.buffer_size()],
            &frames[0].rgb[strip_start..],
            "strip pixels exact"
        );
        assert!(matches!(encode_apng(&[], 100), Err(VideoError::NoFrames)));
        let bad = vec![Image::black(4, 4), Image::black(5, 4)];
        assert!(matches!(
            encode_apng(&bad, 100),
            Err(VideoError::Size { index: 1, .. })
        ));
    }

    #[test]
    fn tiles_are_resized_by_box_averaging() {
        let mut img = Image::black(4, 4);
        img.rgb.iter_mut().step_by(3).for_each(|r| *r = 200);
        let t = fit_tile(&img, 2);
        assert_eq!((t.width, t.height), (2, 2));
        assert!(t.rgb.chunks_exact(3).all(|p| p == [200, 0, 0]));
    }
}
