//! The CPU solver: pull-streaming then collision, row by row in parallel with rayon.
//!
//! State layout is row-blocked structure-of-arrays: `f[(y·Q + i)·nx + x]`, so each rayon task
//! owns one contiguous output row holding all nine populations. A row is first gathered
//! (streaming, walls and solid bounce-back are slice copies plus a short list of fix-ups), then
//! collided in place with a branch-free loop over x that the compiler vectorises. The stored
//! state is post-collision, exactly as on the GPU, so the two can be compared directly.

use super::bingham::relaxation_rate;
use super::collision::{collide_with_rate, shear_inputs, CollisionParams};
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

/// Collides a row with AVX2 + FMA code when the processor has them (detected at start-up),
/// so one portable binary still runs the vectorised loop 8 floats wide. Measured on this
/// project's 2-core Xeon, 512² MRT f32: 130 MLUPS with the SSE2 baseline, 201 with AVX2.
#[inline(always)]
fn collide_row_dispatch<T: Real, const BINGHAM: bool>(
    row: &mut [T],
    nx: usize,
    solid_cells: &[u32],
    p: &CollisionParams<T>,
    wide: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` is true only when avx2 and fma were detected on this processor.
        unsafe { collide_row_avx2::<T, BINGHAM>(row, nx, solid_cells, p) };
        return;
    }
    let _ = wide;
    collide_row::<T, BINGHAM>(row, nx, solid_cells, p);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn collide_row_avx2<T: Real, const BINGHAM: bool>(
    row: &mut [T],
    nx: usize,
    solid_cells: &[u32],
    p: &CollisionParams<T>,
) {
    collide_row::<T, BINGHAM>(row, nx, solid_cells, p);
}

/// Whether the wide (AVX2 + FMA) row kernel can run here.
fn wide_simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Cells per block of the Bingham row passes (stack buffers).
const BLOCK: usize = 256;

/// Collides every cell of a gathered row in place, then zeroes the solid cells. A Bingham row
/// runs in three passes per block, so the two heavy ones stay vectorisable: gather the yield
/// inputs, solve each cell's s_ν (scalar: a Newton loop with exp), collide with those rates.
#[inline(always)]
fn collide_row<T: Real, const BINGHAM: bool>(
    row: &mut [T],
    nx: usize,
    solid_cells: &[u32],
    p: &CollisionParams<T>,
) {
    let mut it = row.chunks_exact_mut(nx);
    // Each slice exactly nx long, so the compiler drops the bounds checks and vectorises the
    // loop over x.
    let mut pops: [&mut [T]; Q] = std::array::from_fn(|_| &mut it.next().expect("Q rows")[..nx]);
    let load = |pops: &[&mut [T]; Q], x: usize| {
        let mut f = [T::zero(); Q];
        for i in 0..Q {
            f[i] = pops[i][x];
        }
        f
    };
    match (&p.bingham, BINGHAM) {
        (Some(k), true) => {
            let mut inputs = [(T::zero(), T::zero(), T::zero()); BLOCK];
            let mut rates = [T::zero(); BLOCK];
            for start in (0..nx).step_by(BLOCK) {
                let len = BLOCK.min(nx - start);
                for b in 0..len {
                    inputs[b] = shear_inputs(&load(&pops, start + b), p);
                }
                for b in 0..len {
                    let (rho, pxx, pxy) = inputs[b];
                    rates[b] = relaxation_rate(rho, pxx, pxy, k).0;
                }
                for b in 0..len {
                    let x = start + b;
                    let mut f = load(&pops, x);
                    collide_with_rate(&mut f, p, rates[b]);
                    for i in 0..Q {
                        pops[i][x] = f[i];
                    }
                }
            }
        }
        _ => {
            for x in 0..nx {
                let mut f = load(&pops, x);
                collide_with_rate(&mut f, p, p.s_nu);
                for i in 0..Q {
                    pops[i][x] = f[i];
                }
            }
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
    wide_simd: bool,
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
            wide_simd: wide_simd_available(),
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
        let wide = self.wide_simd;
        let update = |(y, row): (usize, &mut [T])| {
            gather_row(src, row, y, geo);
            if bingham {
                collide_row_dispatch::<T, true>(row, nx, &geo.solid_cells[y], p, wide);
            } else {
                collide_row_dispatch::<T, false>(row, nx, &geo.solid_cells[y], p, wide);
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
