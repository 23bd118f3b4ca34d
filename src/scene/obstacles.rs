//! Rasterises fixed obstacles into the per-cell solid fraction: a cell is solid (ε = 1) when its
//! centre lies inside a shape. (Partial fractions arrive with the immersed boundary.)

use crate::case::Obstacle;
use crate::units::Units;

/// Solid fraction per cell (x + nx·y), or an empty vector when there are no obstacles.
pub fn rasterize(obstacles: &[Obstacle], nx: usize, ny: usize, units: &Units) -> Vec<f32> {
    if obstacles.is_empty() {
        return Vec::new();
    }
    let mut eps = vec![0.0f32; nx * ny];
    for ob in obstacles {
        for y in 0..ny {
            for x in 0..nx {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let inside = match *ob {
                    Obstacle::Circle {
                        x: ox,
                        y: oy,
                        radius,
                    } => {
                        let (dx, dy) = (cx - units.length(ox), cy - units.length(oy));
                        dx * dx + dy * dy <= units.length(radius).powi(2)
                    }
                    Obstacle::Rectangle { x0, y0, x1, y1 } => {
                        cx >= units.length(x0)
                            && cx <= units.length(x1)
                            && cy >= units.length(y0)
                            && cy <= units.length(y1)
                    }
                };
                if inside {
                    eps[x + nx * y] = 1.0;
                }
            }
        }
    }
    eps
}
