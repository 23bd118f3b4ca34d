//! PNG frames for quick looks and animations. The top image row is the
//! top of the domain, and small grids are enlarged so cells stay visible
//! (at least [`MIN_FRAME_SIDE`] px on the long side); grids longer than
//! [`MAX_FRAME_SIDE`] cells are shrunk by an integer factor (each pixel the
//! mean colour of its k × k cells) unless the full size is asked for. A frame
//! with a [`FrameLegend`] carries, below the field, a panel with the step
//! stamp and the colour bar (or the yield map's swatches).

use std::path::Path;

use image::{ExtendedColorType, ImageEncoder};

use super::atomic::write_atomic;
use super::frame_text::{format_value, text_width, Canvas};
use super::OutputError;

/// Solid (rock, wall) cells.
const SOLID: [u8; 3] = [128, 128, 128];
/// NaN values: loud, and not in the viridis range.
const NAN: [u8; 3] = [255, 0, 255];
/// Yielded (flowing) material.
const YIELDED: [u8; 3] = [255, 255, 255];
/// Unyielded (plug) material.
const UNYIELDED: [u8; 3] = [40, 90, 200];
/// Disc outlines.
const OUTLINE: [u8; 3] = [0, 0, 0];

/// Legend panel background and text.
const PANEL: [u8; 3] = [245, 245, 245];
const INK: [u8; 3] = [0, 0, 0];
/// The line between the field and the panel.
const SEPARATOR: [u8; 3] = [150, 150, 150];

/// Small grids are enlarged (nearest neighbour, integer factor) to at least this many pixels
/// on their long side, so the colour bar and the stamp beside them stay readable.
pub const MIN_FRAME_SIDE: usize = 480;

/// Height of the legend panel under the field (pixels).
pub const LEGEND_HEIGHT: usize = 62;
/// A frame with a legend is at least this wide, so the labels fit under a narrow field.
pub const MIN_LEGEND_WIDTH: usize = 360;
/// The colour bar: rows [BAR_TOP, BAR_TOP + BAR_HEIGHT) of the panel, columns
/// [BAR_MARGIN, width − BAR_MARGIN); its first column is the range's low end, its last the
/// high end.
pub const BAR_TOP: usize = 24;
pub const BAR_HEIGHT: usize = 14;
pub const BAR_MARGIN: usize = 8;
/// The step stamp: rows [0, STAMP_HEIGHT) of the panel.
pub const STAMP_HEIGHT: usize = 22;
/// Text size of the panel (pixels).
const TEXT_SIZE: f32 = 14.0;

/// Longest side of a shrunk frame (pixels): a 1600 × 1280 grid gives 1600 × 1280, a
/// 4000 × 2000 grid 1334 × 667.
pub const MAX_FRAME_SIDE: usize = 1600;

/// A disc to outline: centre x, y and radius, in cells.
pub type Disc = [f64; 3];

/// What a frame draws on top of the cells, and at which size.
#[derive(Clone, Copy, Debug, Default)]
pub struct FrameStyle<'a> {
    /// Discs outlined.
    pub discs: &'a [Disc],
    /// One pixel per cell or more, however large the grid.
    pub full_size: bool,
    /// The panel under the field; none: the field alone.
    pub legend: Option<FrameLegend<'a>>,
}

/// The words of a frame's legend panel (a yield map's key names its own swatches).
#[derive(Clone, Copy, Debug, Default)]
pub struct FrameLegend<'a> {
    /// The quantity and its unit under the colour bar, e.g. "|u| (m/s)".
    pub quantity: &'a str,
    /// The step and the physical time, e.g. "step 1200   t = 0.6 s".
    pub stamp: &'a str,
}

/// Writes `values` (cell index x + nx*y, y = 0 at the bottom) mapped
/// linearly over `range` with viridis, clamped. A reversed range reverses
/// the map; a degenerate one draws every value at mid-scale.
pub fn write_scalar_png(
    path: &Path,
    nx: usize,
    ny: usize,
    values: &[f64],
    solid: Option<&[bool]>,
    range: (f64, f64),
) -> Result<(), OutputError> {
    write_scalar_png_with_discs(path, nx, ny, values, solid, range, FrameStyle::default())
}

/// `write_scalar_png` with disc outlines drawn on top.
pub fn write_scalar_png_with_discs(
    path: &Path,
    nx: usize,
    ny: usize,
    values: &[f64],
    solid: Option<&[bool]>,
    range: (f64, f64),
    style: FrameStyle,
) -> Result<(), OutputError> {
    check_len(path, "values", values.len(), nx, ny)?;
    let (lo, hi) = range;
    let canvas = draw_cells(path, nx, ny, solid, style, |i| {
        let v = values[i];
        if v.is_nan() {
            return NAN;
        }
        let span = hi - lo;
        let t = if span != 0.0 && span.is_finite() {
            (v - lo) / span
        } else {
            0.5
        };
        viridis(if t.is_nan() { 0.5 } else { t })
    })?;
    let canvas = match style.legend {
        Some(legend) => with_panel(canvas, legend, |c, top| colour_bar(c, top, range, legend)),
        None => canvas,
    };
    encode(path, &canvas)
}

/// Viridis at t, clamped to [0, 1].
fn viridis(t: f64) -> [u8; 3] {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r, c.g, c.b]
}

/// Writes a yield map: yielded cells white, unyielded blue, solids grey.
pub fn write_yielded_png(
    path: &Path,
    nx: usize,
    ny: usize,
    yielded: &[bool],
    solid: Option<&[bool]>,
) -> Result<(), OutputError> {
    write_yielded_png_with_discs(path, nx, ny, yielded, solid, FrameStyle::default())
}

/// `write_yielded_png` with disc outlines drawn on top.
pub fn write_yielded_png_with_discs(
    path: &Path,
    nx: usize,
    ny: usize,
    yielded: &[bool],
    solid: Option<&[bool]>,
    style: FrameStyle,
) -> Result<(), OutputError> {
    check_len(path, "yielded", yielded.len(), nx, ny)?;
    let canvas = draw_cells(path, nx, ny, solid, style, |i| {
        if yielded[i] {
            YIELDED
        } else {
            UNYIELDED
        }
    })?;
    let canvas = match style.legend {
        Some(legend) => with_panel(canvas, legend, yield_swatches),
        None => canvas,
    };
    encode(path, &canvas)
}

/// The field with the legend panel below: the stamp on the first row, then what `draw_key`
/// puts at the panel's top row (the colour bar or the swatches).
fn with_panel(
    field: Canvas,
    legend: FrameLegend,
    draw_key: impl FnOnce(&mut Canvas, usize),
) -> Canvas {
    let width = field.width.max(MIN_LEGEND_WIDTH);
    let mut c = Canvas::filled(width, field.height + LEGEND_HEIGHT, PANEL);
    for y in 0..field.height {
        let row = &field.pixels[y * field.width * 3..(y + 1) * field.width * 3];
        c.pixels[y * width * 3..(y * width + field.width) * 3].copy_from_slice(row);
    }
    let top = field.height;
    c.fill_rect(0, top, width, top + 1, SEPARATOR);
    c.text(
        BAR_MARGIN as f32,
        (top + 3) as f32,
        TEXT_SIZE,
        legend.stamp,
        INK,
    );
    draw_key(&mut c, top);
    c
}

/// The viridis bar from `range.0` (first column) to `range.1` (last column), with both
/// values under its ends and the quantity under its middle.
fn colour_bar(c: &mut Canvas, top: usize, range: (f64, f64), legend: FrameLegend) {
    let (x0, x1) = (BAR_MARGIN, c.width - BAR_MARGIN);
    let y0 = top + BAR_TOP;
    for x in x0..x1 {
        let t = (x - x0) as f64 / (x1 - 1 - x0) as f64;
        c.fill_rect(x, y0, x + 1, y0 + BAR_HEIGHT, viridis(t));
    }
    let label_top = (y0 + BAR_HEIGHT + 3) as f32;
    let (lo, hi) = (format_value(range.0), format_value(range.1));
    c.text(x0 as f32, label_top, TEXT_SIZE, &lo, INK);
    let hi_left = x1 as f32 - text_width(TEXT_SIZE, &hi);
    c.text(hi_left, label_top, TEXT_SIZE, &hi, INK);
    let mid = (x0 + x1) as f32 / 2.0 - text_width(TEXT_SIZE, legend.quantity) / 2.0;
    c.text(mid, label_top, TEXT_SIZE, legend.quantity, INK);
}

/// The yield map's key: a framed swatch and its name for yielded, unyielded and solid.
fn yield_swatches(c: &mut Canvas, top: usize) {
    let y0 = top + BAR_TOP;
    let mut x = BAR_MARGIN;
    for (rgb, name) in [
        (YIELDED, "yielded"),
        (UNYIELDED, "unyielded (plug)"),
        (SOLID, "solid"),
    ] {
        c.fill_rect(x, y0, x + BAR_HEIGHT, y0 + BAR_HEIGHT, INK);
        c.fill_rect(x + 1, y0 + 1, x + BAR_HEIGHT - 1, y0 + BAR_HEIGHT - 1, rgb);
        let text_left = (x + BAR_HEIGHT + 4) as f32;
        c.text(text_left, (y0 - 1) as f32, TEXT_SIZE, name, INK);
        x += BAR_HEIGHT + 4 + text_width(TEXT_SIZE, name).ceil() as usize + 14;
    }
}

/// Nearest-neighbour enlargement: at least [`MIN_FRAME_SIDE`] px on the longer side for
/// small grids, none for grids that are already large.
pub fn scale_factor(nx: usize, ny: usize) -> usize {
    let long = nx.max(ny).max(1);
    let factor = MIN_FRAME_SIDE.div_ceil(long).max(1);
    if long * factor > 4096 {
        1
    } else {
        factor
    }
}

/// Shrink factor k: the smallest integer bringing the longer side to at most
/// [`MAX_FRAME_SIDE`] pixels (1 for grids already that small).
fn shrink_factor(nx: usize, ny: usize) -> usize {
    nx.max(ny).div_ceil(MAX_FRAME_SIDE).max(1)
}

fn check_len(path: &Path, what: &str, len: usize, nx: usize, ny: usize) -> Result<(), OutputError> {
    if nx == 0 || ny == 0 {
        return Err(OutputError::format(path, format!("empty grid {nx}x{ny}")));
    }
    if Some(len) != nx.checked_mul(ny) {
        let msg = format!("{what} has {len} cells, expected {nx}x{ny}");
        return Err(OutputError::format(path, msg));
    }
    Ok(())
}

/// Colours each cell (solids grey, others by `colour`), flips so y = ny-1
/// is the top row, and enlarges or shrinks.
fn draw_cells(
    path: &Path,
    nx: usize,
    ny: usize,
    solid: Option<&[bool]>,
    style: FrameStyle,
    colour: impl Fn(usize) -> [u8; 3],
) -> Result<Canvas, OutputError> {
    if let Some(s) = solid {
        check_len(path, "solid", s.len(), nx, ny)?;
    }
    let discs = style.discs;
    let k = if style.full_size {
        1
    } else {
        shrink_factor(nx, ny)
    };
    if k > 1 {
        return Ok(draw_shrunk(nx, ny, k, solid, discs, colour));
    }
    let f = scale_factor(nx, ny);
    let (w, h) = (nx * f, ny * f);
    if u32::try_from(w.max(h) + LEGEND_HEIGHT).is_err() {
        return Err(OutputError::format(
            path,
            format!("image {w}x{h} is too large"),
        ));
    }
    let mut pixels = Vec::with_capacity(w * h * 3);
    let mut row = Vec::with_capacity(w * 3);
    for y in (0..ny).rev() {
        row.clear();
        for x in 0..nx {
            let i = x + nx * y;
            let rgb = match solid {
                Some(s) if s[i] => SOLID,
                _ => colour(i),
            };
            for _ in 0..f {
                row.extend_from_slice(&rgb);
            }
        }
        for _ in 0..f {
            pixels.extend_from_slice(&row);
        }
    }
    draw_outlines(&mut pixels, w, h, ny, f as f64, discs);
    Ok(Canvas {
        pixels,
        width: w,
        height: h,
    })
}

/// Outlines: points along each circle, dense enough to leave no gaps at `scale` pixels per
/// cell.
fn draw_outlines(pixels: &mut [u8], w: usize, h: usize, ny: usize, scale: f64, discs: &[Disc]) {
    for &[cx, cy, r] in discs {
        let (px, py, pr) = (cx * scale, (ny as f64 - cy) * scale, r * scale);
        let n = ((2.0 * std::f64::consts::PI * pr * 2.0).ceil() as usize).max(16);
        for k in 0..n {
            let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
            let (x, y) = ((px + pr * a.cos()).floor(), (py - pr * a.sin()).floor());
            if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                let o = (y as usize * w + x as usize) * 3;
                pixels[o..o + 3].copy_from_slice(&OUTLINE);
            }
        }
    }
}

/// Encodes to PNG in memory and writes atomically.
fn encode(path: &Path, c: &Canvas) -> Result<(), OutputError> {
    let too_big =
        || OutputError::format(path, format!("image {}x{} is too large", c.width, c.height));
    let w = u32::try_from(c.width).map_err(|_| too_big())?;
    let h = u32::try_from(c.height).map_err(|_| too_big())?;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&c.pixels, w, h, ExtendedColorType::Rgb8)
        .map_err(|e| OutputError::format(path, format!("PNG encoding failed: {e}")))?;
    write_atomic(path, &png)
}

/// A large grid at 1/k: each pixel the mean colour of its k × k cells (partial blocks at
/// the top and right edges average what they hold).
fn draw_shrunk(
    nx: usize,
    ny: usize,
    k: usize,
    solid: Option<&[bool]>,
    discs: &[Disc],
    colour: impl Fn(usize) -> [u8; 3],
) -> Canvas {
    let (w, h) = (nx.div_ceil(k), ny.div_ceil(k));
    let mut pixels = vec![0u8; w * h * 3];
    for py in 0..h {
        // Pixel row py counts from the top; its cells from y = ny − 1 − py·k downwards.
        let y_hi = ny - py * k;
        let y_lo = y_hi.saturating_sub(k);
        for px in 0..w {
            let (x_lo, x_hi) = (px * k, ((px + 1) * k).min(nx));
            let mut sum = [0u32; 3];
            for y in y_lo..y_hi {
                for x in x_lo..x_hi {
                    let i = x + nx * y;
                    let rgb = match solid {
                        Some(s) if s[i] => SOLID,
                        _ => colour(i),
                    };
                    for c in 0..3 {
                        sum[c] += rgb[c] as u32;
                    }
                }
            }
            let n = ((y_hi - y_lo) * (x_hi - x_lo)) as u32;
            let o = (py * w + px) * 3;
            for c in 0..3 {
                pixels[o + c] = (sum[c] / n) as u8;
            }
        }
    }
    draw_outlines(&mut pixels, w, h, ny, 1.0 / k as f64, discs);
    Canvas {
        pixels,
        width: w,
        height: h,
    }
}

#[cfg(test)]
mod tests {
    use super::{scale_factor, shrink_factor};

    #[test]
    fn large_grids_shrink_to_the_frame_side() {
        assert_eq!(shrink_factor(1600, 1280), 1);
        assert_eq!(shrink_factor(1601, 10), 2);
        assert_eq!(shrink_factor(4000, 2000), 3);
    }

    #[test]
    fn small_grids_reach_480_px_and_large_ones_are_not_scaled() {
        assert_eq!(scale_factor(7, 5), 69);
        assert_eq!(scale_factor(80, 100), 5);
        assert_eq!(scale_factor(480, 10), 1);
        assert_eq!(scale_factor(150, 300), 2);
        assert_eq!(scale_factor(5000, 3000), 1);
    }
}
