//! Titled panels laid out in a grid (a contact sheet), with an 8×8 bitmap font for titles.
use std::path::Path;

use image::{Rgb, RgbImage};

/// One picture with a title.
pub struct Panel {
    /// Title drawn above the picture.
    pub title: String,
    /// The picture.
    pub image: RgbImage,
}

/// Panels in rows of `columns`.
pub struct Sheet {
    /// Panels, row-major.
    pub panels: Vec<Panel>,
    /// Panels per row.
    pub columns: usize,
}

/// Height of the title strip above each panel, pixels.
const TITLE_H: u32 = 20;

/// Draws `text` with its top-left corner at `(x, y)`, `scale` pixels per font pixel.
pub fn draw_text(img: &mut RgbImage, text: &str, x: u32, y: u32, scale: u32, color: [u8; 3]) {
    let mut cx = x;
    for ch in text.chars() {
        let code = if (ch as u32) < 128 { ch as usize } else { '?' as usize };
        let glyph = font8x8::legacy::BASIC_LEGACY[code];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    for sy in 0..scale {
                        for sx in 0..scale {
                            let (px, py) = (cx + col * scale + sx, y + row as u32 * scale + sy);
                            if px < img.width() && py < img.height() {
                                img.put_pixel(px, py, Rgb(color));
                            }
                        }
                    }
                }
            }
        }
        cx += 8 * scale;
    }
}

impl Sheet {
    /// Composes the sheet into one image.
    pub fn compose(&self) -> RgbImage {
        let cols = self.columns.max(1);
        let rows = self.panels.len().div_ceil(cols).max(1);
        let cw = self.panels.iter().map(|p| p.image.width()).max().unwrap_or(64);
        let ch = self.panels.iter().map(|p| p.image.height()).max().unwrap_or(64) + TITLE_H;
        let mut img = RgbImage::from_pixel(cw * cols as u32, ch * rows as u32, Rgb([255, 255, 255]));
        for (i, p) in self.panels.iter().enumerate() {
            let (x0, y0) = ((i % cols) as u32 * cw, (i / cols) as u32 * ch);
            let max_chars = (cw / 8).max(1) as usize;
            let title: String = p.title.chars().take(max_chars).collect();
            draw_text(&mut img, &title, x0 + 4, y0 + 6, 1, [20, 20, 20]);
            image::imageops::overlay(&mut img, &p.image, x0 as i64, (y0 + TITLE_H) as i64);
            // Thin separator.
            for y in y0..y0 + ch {
                if x0 > 0 {
                    img.put_pixel(x0, y, Rgb([225, 225, 225]));
                }
            }
        }
        img
    }

    /// Composes and writes a PNG atomically.
    ///
    /// # Errors
    /// An unwritable path.
    pub fn save(&self, path: &Path) -> Result<(), tm_geom::IoError> {
        save_png(&self.compose(), path)
    }
}

/// Writes an image as PNG through a temporary file and a rename.
///
/// # Errors
/// An unwritable path.
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), tm_geom::IoError> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| tm_geom::IoError::Io { path: path.to_path_buf(), cause: std::io::Error::other(e) })?;
    tm_geom::io::write_atomic(path, &bytes)
}
