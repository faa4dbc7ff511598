//! Contact sheets: frames in a grid with captions, saved as PNG.

use std::path::{Path, PathBuf};

use ab_glyph::{Font, FontVec, PxScale, ScaleFont};
use image::{Rgb, RgbImage};

/// Fonts tried for captions, in order (Debian's fonts-dejavu-core).
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Errors writing a sheet.
#[derive(Debug, thiserror::Error)]
pub enum SheetError {
    /// No caption font of [`FONT_PATHS`] could be loaded.
    #[error("no caption font found (tried {tried}); install fonts-dejavu-core")]
    NoFont {
        /// The paths tried, comma-separated.
        tried: String,
    },
    /// Writing the PNG failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The output file.
        path: PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
}

/// One captioned image.
#[derive(Debug, Clone)]
pub struct Tile {
    /// The picture.
    pub image: RgbImage,
    /// Its caption, wrapped under it.
    pub caption: String,
}

/// A grid of tiles.
#[derive(Debug, Clone)]
pub struct ContactSheet {
    columns: u32,
    tile_px: u32,
    tiles: Vec<Tile>,
    /// Lines of caption text under each tile.
    pub caption_lines: u32,
}

/// Loads the first available caption font.
pub fn load_font() -> Result<FontVec, SheetError> {
    for path in FONT_PATHS {
        if let Some(font) = std::fs::read(path)
            .ok()
            .and_then(|b| FontVec::try_from_vec(b).ok())
        {
            return Ok(font);
        }
    }
    Err(SheetError::NoFont {
        tried: FONT_PATHS.join(", "),
    })
}

/// How caption text is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TextStyle {
    /// Font size, pixels.
    pub size_px: f32,
    /// Lines wrap at this width.
    pub max_width_px: u32,
    /// Text colour, RGB.
    pub color: [u8; 3],
}

/// Draws `text` with its top-left corner at (x, y); returns the height used.
pub fn draw_text(
    img: &mut RgbImage,
    font: &FontVec,
    text: &str,
    x: u32,
    y: u32,
    style: &TextStyle,
) -> u32 {
    let TextStyle {
        size_px,
        max_width_px,
        color,
    } = *style;
    let scale = PxScale::from(size_px);
    let scaled = font.as_scaled(scale);
    let line_h = (scaled.ascent() - scaled.descent() + scaled.line_gap()).ceil() as u32;
    let mut lines: Vec<String> = Vec::new();
    let mut current = String::new();
    let width_of = |s: &str| -> f32 { s.chars().map(|c| scaled.h_advance(font.glyph_id(c))).sum() };
    for word in text.split_whitespace() {
        let candidate = if current.is_empty() {
            word.to_string()
        } else {
            format!("{current} {word}")
        };
        if width_of(&candidate) > max_width_px as f32 && !current.is_empty() {
            lines.push(std::mem::take(&mut current));
            current = word.to_string();
        } else {
            current = candidate;
        }
    }
    if !current.is_empty() {
        lines.push(current);
    }
    for (li, line) in lines.iter().enumerate() {
        let mut pen_x = x as f32;
        let baseline = y as f32 + li as f32 * line_h as f32 + scaled.ascent();
        for c in line.chars() {
            let id = font.glyph_id(c);
            let glyph = id.with_scale_and_position(scale, ab_glyph::point(pen_x, baseline));
            pen_x += scaled.h_advance(id);
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, cov| {
                    let px = b.min.x as i64 + gx as i64;
                    let py = b.min.y as i64 + gy as i64;
                    if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height()
                    {
                        let p = img.get_pixel_mut(px as u32, py as u32);
                        for (dst, &fg) in p.0.iter_mut().zip(color.iter()) {
                            let bg = *dst as f32;
                            *dst = (bg + (fg as f32 - bg) * cov.clamp(0.0, 1.0)) as u8;
                        }
                    }
                });
            }
        }
    }
    lines.len() as u32 * line_h
}

impl ContactSheet {
    /// An empty sheet with `columns` tiles of `tile_px` per row.
    pub fn new(columns: u32, tile_px: u32) -> Self {
        Self {
            columns: columns.max(1),
            tile_px,
            tiles: Vec::new(),
            caption_lines: 1,
        }
    }

    /// Appends a tile; tiles fill the grid row by row.
    pub fn push(&mut self, tile: Tile) {
        self.tiles.push(tile);
    }

    /// Lays the tiles out and draws the captions.
    pub fn compose(&self) -> Result<RgbImage, SheetError> {
        let font = load_font()?;
        let pad = 6u32;
        let text_px = (self.tile_px as f32 / 16.0).clamp(11.0, 16.0);
        let caption_h = (text_px * 1.3).ceil() as u32 * self.caption_lines + pad;
        let rows = (self.tiles.len() as u32).div_ceil(self.columns);
        let cell_w = self.tile_px + pad;
        let cell_h = self.tile_px + caption_h + pad;
        let mut img = RgbImage::from_pixel(
            cell_w * self.columns + pad,
            cell_h * rows + pad,
            Rgb([255, 255, 255]),
        );
        for (i, tile) in self.tiles.iter().enumerate() {
            let (c, r) = (i as u32 % self.columns, i as u32 / self.columns);
            let (x0, y0) = (pad + c * cell_w, pad + r * cell_h);
            let resized =
                if tile.image.width() == self.tile_px && tile.image.height() == self.tile_px {
                    tile.image.clone()
                } else {
                    image::imageops::resize(
                        &tile.image,
                        self.tile_px,
                        self.tile_px,
                        image::imageops::FilterType::Triangle,
                    )
                };
            image::imageops::replace(&mut img, &resized, x0 as i64, y0 as i64);
            let style = TextStyle {
                size_px: text_px,
                max_width_px: self.tile_px,
                color: [20, 20, 20],
            };
            draw_text(
                &mut img,
                &font,
                &tile.caption,
                x0,
                y0 + self.tile_px + 2,
                &style,
            );
        }
        Ok(img)
    }

    /// Writes the sheet as PNG.
    pub fn save(&self, path: &Path) -> Result<(), SheetError> {
        self.compose()?
            .save(path)
            .map_err(|source| SheetError::Write {
                path: path.to_path_buf(),
                source,
            })
    }
}
