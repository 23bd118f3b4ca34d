//! Rocks from a picture: `[[obstacles]] shape = "image"`, a PNG of a cut section or scan whose
//! dark (or light) pixels are rock. Pixel (i, j) of a W × H image (j = 0 the top row, as PNG
//! stores it) is the square of side `pixel_size` with lower-left corner
//! (x0 + i·pixel_size, y0 + (H − 1 − j)·pixel_size), lattice cells here.

use std::path::{Path, PathBuf};

pub use crate::case::SolidPixels;

/// A binary mask placed in the domain (lattice cells).
#[derive(Clone, Debug, PartialEq)]
pub struct ImageMask {
    pub width: usize,
    pub height: usize,
    /// Solid flag per pixel, row 0 at the bottom (index i + width·row).
    solid: Vec<bool>,
    /// Lower-left corner and pixel side (cells).
    pub origin: [f64; 2],
    pub pixel: f64,
}

/// The image file of an obstacle: `file` relative to the case file's folder.
pub fn resolve(case_file: &Path, file: &str) -> PathBuf {
    let p = Path::new(file);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        case_file.parent().unwrap_or_else(|| Path::new(".")).join(p)
    }
}

impl ImageMask {
    /// Reads a PNG and thresholds its luminance (0 black … 1 white). The error says what
    /// failed (missing, unreadable, not an image, empty).
    pub fn load(
        path: &Path,
        solid: SolidPixels,
        threshold: f64,
        origin: [f64; 2],
        pixel: f64,
    ) -> Result<ImageMask, String> {
        let img = image::ImageReader::open(path)
            .map_err(|e| format!("cannot open {}: {e}", path.display()))?
            .with_guessed_format()
            .map_err(|e| format!("cannot read {}: {e}", path.display()))?
            .decode()
            .map_err(|e| format!("{} is not a readable image: {e}", path.display()))?
            .to_luma8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        if w == 0 || h == 0 {
            return Err(format!("{} has no pixels", path.display()));
        }
        let mut mask = vec![false; w * h];
        for (i, j, px) in img.enumerate_pixels() {
            let v = px.0[0] as f64 / 255.0;
            let row = h - 1 - j as usize;
            mask[i as usize + w * row] = match solid {
                SolidPixels::Dark => v < threshold,
                SolidPixels::Light => v > threshold,
            };
        }
        Ok(ImageMask {
            width: w,
            height: h,
            solid: mask,
            origin,
            pixel,
        })
    }

    /// Whether point p (cells) lies on a solid pixel (outside the image: no).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let u = (p[0] - self.origin[0]) / self.pixel;
        let v = (p[1] - self.origin[1]) / self.pixel;
        if !(u >= 0.0 && v >= 0.0) {
            return false;
        }
        let (i, j) = (u as usize, v as usize);
        i < self.width && j < self.height && self.solid[i + self.width * j]
    }

    /// The image's extent (x0, y0, x1, y1), cells.
    pub fn bbox(&self) -> [f64; 4] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[0] + self.width as f64 * self.pixel,
            self.origin[1] + self.height as f64 * self.pixel,
        ]
    }

    /// Solid area (cells²).
    pub fn solid_area(&self) -> f64 {
        self.solid.iter().filter(|&&s| s).count() as f64 * self.pixel * self.pixel
    }
}
