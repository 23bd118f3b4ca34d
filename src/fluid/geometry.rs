//! Domain geometry: size, walls and the per-cell solid fraction.
//!
//! The obstacle field is a solid fraction ε ∈ [0, 1] per cell so that partially saturated cells
//! (the immersed moving boundary of the particles issue) slot in beside it. Today a cell with
//! ε = 1 is a bounce-back solid and ε < 1 is fluid. The bounce-back links next to solids are
//! listed once here, so the streaming step of a scene without obstacles does no solid work.

use super::BoundaryKind;
use crate::lattice::{C, Q};

#[derive(Clone, Debug)]
pub struct Geometry {
    pub nx: usize,
    pub ny: usize,
    pub boundary_x: BoundaryKind,
    pub boundary_y: BoundaryKind,
    /// Solid fraction per cell (index x + nx·y); empty when the scene has no obstacles.
    pub solid_fraction: Vec<f32>,
    /// Per row: (x, i) of fluid cells whose population i arrives from a solid cell.
    pub(crate) solid_links: Vec<Vec<(u32, u8)>>,
    /// Per row: x of the solid cells (skipped by collision, kept at zero).
    pub(crate) solid_cells: Vec<Vec<u32>>,
    /// Per row: x of the fluid cells with at least one solid link (each once).
    pub(crate) link_cells: Vec<Vec<u32>>,
}

impl Geometry {
    pub fn new(
        nx: usize,
        ny: usize,
        boundary_x: BoundaryKind,
        boundary_y: BoundaryKind,
        solid_fraction: Vec<f32>,
    ) -> Self {
        assert!(solid_fraction.is_empty() || solid_fraction.len() == nx * ny);
        let mut g = Self {
            nx,
            ny,
            boundary_x,
            boundary_y,
            solid_fraction,
            solid_links: vec![Vec::new(); ny],
            solid_cells: vec![Vec::new(); ny],
            link_cells: vec![Vec::new(); ny],
        };
        g.build_links();
        g
    }

    /// The box [0, nx) × [0, ny) with this geometry's periodic axes.
    pub fn periodicity(&self) -> crate::domain::Periodicity {
        use crate::domain::{Axis, Periodicity};
        Periodicity::new(
            Axis::new(self.nx as f64, self.boundary_x),
            Axis::new(self.ny as f64, self.boundary_y),
        )
    }

    pub fn cells(&self) -> usize {
        self.nx * self.ny
    }

    pub fn has_solids(&self) -> bool {
        self.solid_cells.iter().any(|r| !r.is_empty())
    }

    /// Whether cell (x, y) is a full solid.
    #[inline]
    pub fn is_solid(&self, x: usize, y: usize) -> bool {
        !self.solid_fraction.is_empty() && self.solid_fraction[x + self.nx * y] >= 1.0
    }

    /// Source cell of population i arriving at (x, y), or None when it comes through a wall.
    #[inline]
    pub fn upstream(&self, x: usize, y: usize, i: usize) -> Option<(usize, usize)> {
        let xs = wrap(x as i64 - C[i][0] as i64, self.nx, self.boundary_x)?;
        let ys = wrap(y as i64 - C[i][1] as i64, self.ny, self.boundary_y)?;
        Some((xs, ys))
    }

    fn build_links(&mut self) {
        if self.solid_fraction.is_empty() {
            return;
        }
        for y in 0..self.ny {
            for x in 0..self.nx {
                if self.is_solid(x, y) {
                    self.solid_cells[y].push(x as u32);
                    continue;
                }
                for i in 1..Q {
                    if let Some((xs, ys)) = self.upstream(x, y, i) {
                        if self.is_solid(xs, ys) {
                            self.solid_links[y].push((x as u32, i as u8));
                            if self.link_cells[y].last() != Some(&(x as u32)) {
                                self.link_cells[y].push(x as u32);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Number of fluid (non-solid) cells.
    pub fn fluid_cells(&self) -> usize {
        self.cells() - self.solid_cells.iter().map(Vec::len).sum::<usize>()
    }
}

fn wrap(v: i64, n: usize, kind: BoundaryKind) -> Option<usize> {
    if v >= 0 && (v as usize) < n {
        Some(v as usize)
    } else if kind == BoundaryKind::Periodic {
        Some(v.rem_euclid(n as i64) as usize)
    } else {
        None
    }
}
