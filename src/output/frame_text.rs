//! Text on the frames (colour-bar labels, the step stamp), rendered with `ab_glyph` from the
//! bundled DejaVuSans, so frames look the same on every machine and need no system font.

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};

/// The bundled font (also the one `rockflow plot` registers with plotters).
pub const FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// The parsed bundled font; `None` only if the compiled-in file is not a font, in which
/// case frames keep their colour bar and lose their text.
fn font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
}

/// An RGB8 image being drawn on, row-major from the top-left.
pub struct Canvas {
    pub pixels: Vec<u8>,
    pub width: usize,
    pub height: usize,
}

impl Canvas {
    /// A canvas filled with `rgb`.
    pub fn filled(width: usize, height: usize, rgb: [u8; 3]) -> Self {
        let mut pixels = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            pixels.extend_from_slice(&rgb);
        }
        Self {
            pixels,
            width,
            height,
        }
    }

    /// Sets one pixel; outside the canvas it is a no-op.
    pub fn put(&mut self, x: usize, y: usize, rgb: [u8; 3]) {
        if x < self.width && y < self.height {
            let o = (y * self.width + x) * 3;
            self.pixels[o..o + 3].copy_from_slice(&rgb);
        }
    }

    /// Fills the rectangle [x0, x1) × [y0, y1), clipped to the canvas.
    pub fn fill_rect(&mut self, x0: usize, y0: usize, x1: usize, y1: usize, rgb: [u8; 3]) {
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                self.put(x, y, rgb);
            }
        }
    }

    /// Blends `rgb` over a pixel with weight `coverage` in [0, 1].
    fn blend(&mut self, x: i64, y: i64, rgb: [u8; 3], coverage: f32) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            return;
        }
        let o = (y as usize * self.width + x as usize) * 3;
        let a = coverage.clamp(0.0, 1.0);
        for c in 0..3 {
            let old = self.pixels[o + c] as f32;
            self.pixels[o + c] = (old + (rgb[c] as f32 - old) * a).round() as u8;
        }
    }

    /// Draws `text` at `size` px with its top at `top` and its left edge at `left`.
    pub fn text(&mut self, left: f32, top: f32, size: f32, text: &str, rgb: [u8; 3]) {
        let Some(font) = font() else { return };
        let scaled = font.as_scaled(PxScale::from(size));
        let baseline = top + scaled.ascent();
        let mut caret = left;
        let mut previous = None;
        for ch in text.chars() {
            let id = scaled.glyph_id(ch);
            if let Some(p) = previous {
                caret += scaled.kern(p, id);
            }
            let glyph = id.with_scale_and_position(size, point(caret, baseline));
            caret += scaled.h_advance(id);
            previous = Some(id);
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, coverage| {
                    let x = b.min.x as i64 + gx as i64;
                    let y = b.min.y as i64 + gy as i64;
                    self.blend(x, y, rgb, coverage);
                });
            }
        }
    }
}

/// Width in pixels of `text` at `size` px.
pub fn text_width(size: f32, text: &str) -> f32 {
    let Some(font) = font() else { return 0.0 };
    let scaled = font.as_scaled(PxScale::from(size));
    let mut width = 0.0;
    let mut previous = None;
    for ch in text.chars() {
        let id = scaled.glyph_id(ch);
        if let Some(p) = previous {
            width += scaled.kern(p, id);
        }
        width += scaled.h_advance(id);
        previous = Some(id);
    }
    width
}

/// A value for a label: at most four significant figures, trailing zeros dropped, in plain
/// notation between 10⁻³ and 10⁴ and in exponent notation outside (0.01235, 12.35, 0.001,
/// 1.234e-5, 2.5e6).
pub fn format_value(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let magnitude = v.abs().log10().floor();
    if (-3.0..4.0).contains(&magnitude) {
        let decimals = (3.0 - magnitude).max(0.0) as usize;
        trim_zeros(&format!("{v:.decimals$}")).to_string()
    } else {
        let s = format!("{v:.3e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        format!("{}e{exponent}", trim_zeros(mantissa))
    }
}

/// "0.001000" → "0.001", "12.50" → "12.5", "1234" unchanged.
fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_keep_four_significant_figures() {
        assert_eq!(format_value(0.0), "0");
        assert_eq!(format_value(0.012345), "0.01235");
        assert_eq!(format_value(12.345), "12.35");
        assert_eq!(format_value(1234.5), "1234");
        assert_eq!(format_value(1.2345e-5), "1.234e-5");
        assert_eq!(format_value(-2.5e6), "-2.5e6");
        assert_eq!(format_value(0.001), "0.001");
        assert_eq!(format_value(20.0), "20");
    }

    #[test]
    fn text_is_drawn_inside_its_width() {
        let mut c = Canvas::filled(80, 20, [255, 255, 255]);
        c.text(2.0, 2.0, 14.0, "t = 1", [0, 0, 0]);
        let w = text_width(14.0, "t = 1");
        assert!(w > 20.0 && w < 60.0, "{w}");
        let dark_columns: Vec<usize> = (0..80)
            .filter(|&x| (0..20).any(|y| c.pixels[(y * 80 + x) * 3] < 128))
            .collect();
        assert!(!dark_columns.is_empty());
        assert!(*dark_columns.last().unwrap() as f32 <= 2.0 + w + 1.0);
    }
}
