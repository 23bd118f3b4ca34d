//! The CPU solver: pull-streaming then collision, row by row in parallel with rayon.
//!
//! State layout is row-blocked structure-of-arrays: `f[(y·Q + i)·nx + x]`, so each rayon task
//! owns one contiguous output row holding all nine populations. A row is first gathered
//! (streaming, walls and solid bounce-back are slice copies plus a short list of fix-ups), then
//! collided in place with a branch-free loop over x that the compiler vectorises. The stored
//! state is post-collision, exactly as on the GPU, so the two can be compared directly.

use super::collision::{collide, CollisionParams};
use super::geometry::Geometry;
use super::{BoundaryKind, FluidModel, InitialFlow};
use crate::lattice::{C, OPPOSITE, Q};
use crate::real::Real;
use rayon::prelude::*;

/// Grids smaller than this are stepped on one thread.
const SERIAL_BELOW_CELLS: usize = 16384;
/// Cells per rayon task at least.
const PARALLEL_GRAIN_CELLS: usize = 4096;

/// Streams population rows into `row` (length Q·nx) for row y: row[i·nx + x] = f_i(x − c_i).
pub fn gather_row<T: Real>(src: &[T], row: &mut [T], y: usize, geo: &Geometry) {
    let (nx, ny) = (geo.nx, geo.ny);
    let own = |i: usize| (y * Q + i) * nx;
    for i in 0..Q {
        let dst = &mut row[i * nx..(i + 1) * nx];
        let opp = OPPOSITE[i];
        let ys = y as i64 - C[i][1] as i64;
        let ys = if ys < 0 || ys >= ny as i64 {
            if geo.boundary_y == BoundaryKind::Wall {
                dst.copy_from_slice(&src[own(opp)..own(opp) + nx]);
                continue;
            }
            ys.rem_euclid(ny as i64) as usize
        } else {
            ys as usize
        };
        let s = &src[(ys * Q + i) * nx..(ys * Q + i + 1) * nx];
        let wall_x = geo.boundary_x == BoundaryKind::Wall;
        match C[i][0] {
            0 => dst.copy_from_slice(s),
            1 => {
                dst[1..].copy_from_slice(&s[..nx - 1]);
                dst[0] = if wall_x { src[own(opp)] } else { s[nx - 1] };
            }
            _ => {
                dst[..nx - 1].copy_from_slice(&s[1..]);
                dst[nx - 1] = if wall_x { src[own(opp) + nx - 1] } else { s[0] };
            }
        }
    }
    for &(x, i) in &geo.solid_links[y] {
        let (x, i) = (x as usize, i as usize);
        row[i * nx + x] = src[own(OPPOSITE[i]) + x];
    }
}

/// Collides every cell of a gathered row in place, then zeroes the solid cells.
fn collide_row<T: Real, const BINGHAM: bool>(
    row: &mut [T],
    nx: usize,
    solid_cells: &[u32],
    p: &CollisionParams<T>,
) {
    let mut it = row.chunks_exact_mut(nx);
    let mut pops: [&mut [T]; Q] = std::array::from_fn(|_| it.next().expect("Q rows"));
    for x in 0..nx {
        let mut f: [T; Q] = std::array::from_fn(|i| pops[i][x]);
        collide::<T, BINGHAM>(&mut f, p);
        for i in 0..Q {
            pops[i][x] = f[i];
        }
    }
    for &x in solid_cells {
        for pop in pops.iter_mut() {
            pop[x as usize] = T::zero();
        }
    }
}

/// CPU lattice Boltzmann solver in precision T.
pub struct CpuSolver<T: Real> {
    pub geometry: Geometry,
    params: CollisionParams<T>,
    f: Vec<T>,
    scratch: Vec<T>,
}

impl<T: Real> CpuSolver<T> {
    pub fn new(geometry: Geometry, model: &FluidModel, init: &InitialFlow) -> Self {
        let f = initial_state::<T>(&geometry, model.density, init);
        let scratch = vec![T::zero(); f.len()];
        Self {
            params: model.collision_params(),
            geometry,
            f,
            scratch,
        }
    }

    /// Advances `steps` time steps.
    pub fn step(&mut self, steps: usize) {
        for _ in 0..steps {
            self.step_once();
        }
    }

    fn step_once(&mut self) {
        let nx = self.geometry.nx;
        let geo = &self.geometry;
        let p = &self.params;
        let src = &self.f;
        let bingham = p.bingham.is_some();
        let update = |(y, row): (usize, &mut [T])| {
            gather_row(src, row, y, geo);
            if bingham {
                collide_row::<T, true>(row, nx, &geo.solid_cells[y], p);
            } else {
                collide_row::<T, false>(row, nx, &geo.solid_cells[y], p);
            }
        };
        // Small grids are dominated by thread hand-off: run them on the calling thread.
        if geo.cells() < SERIAL_BELOW_CELLS {
            self.scratch.chunks_mut(Q * nx).enumerate().for_each(update);
        } else {
            let rows_per_task = (PARALLEL_GRAIN_CELLS / nx).max(1);
            self.scratch
                .par_chunks_mut(Q * nx)
                .with_min_len(rows_per_task)
                .enumerate()
                .for_each(update);
        }
        std::mem::swap(&mut self.f, &mut self.scratch);
    }

    /// The post-collision distribution state, layout `f[(y·Q + i)·nx + x]`.
    pub fn state(&self) -> &[T] {
        &self.f
    }

    /// Replaces the state (same layout and size).
    pub fn set_state(&mut self, f: &[T]) {
        self.f.copy_from_slice(f);
    }
}

/// Shifted equilibrium state (f − w ρ0) for an initial flow; solid cells hold zeros.
pub fn initial_state<T: Real>(geo: &Geometry, rho0: f64, init: &InitialFlow) -> Vec<T> {
    let (nx, ny) = (geo.nx, geo.ny);
    let mut f = vec![T::zero(); Q * nx * ny];
    for y in 0..ny {
        for x in 0..nx {
            if geo.is_solid(x, y) {
                continue;
            }
            let (rho, ux, uy) = init.at(x, y, nx, ny, rho0);
            let feq = super::collision::equilibrium_shifted(
                T::lit(rho - rho0),
                T::lit(rho),
                T::lit(ux),
                T::lit(uy),
            );
            for i in 0..Q {
                f[(y * Q + i) * nx + x] = feq[i];
            }
        }
    }
    f
}
