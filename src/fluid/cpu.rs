//! The CPU solver: pull-streaming then collision, row by row in parallel with rayon.
//!
//! State layout is row-blocked structure-of-arrays: `f[(y·Q + i)·nx + x]`, so each rayon task
//! owns one contiguous output row holding all nine populations. Interior cells of a row read
//! their upstream populations straight from nine shifted source slices and collide in a
//! branch-free loop over x that the compiler vectorises; the edge cells and the cells beside
//! solids take a general per-cell path. The stored state is post-collision, exactly as on the
//! GPU, so the two can be compared directly.

use super::collision::{
    cell_rate, collide_with_rate, shear_inputs, CollisionKind, CollisionParams,
};
use super::geometry::Geometry;
use super::imb::{collide_covered, Coverage, CoveredCell, DiscState};
use super::rheology::{RheologyKernel, ShearLaw};
use super::stream_store::copy_streaming;
use super::{BoundaryKind, FluidModel, InitialFlow};
use crate::lattice::{C, D, OPPOSITE, Q};
use crate::real::Real;
use rayon::prelude::*;

/// Grids smaller than this are stepped on one thread.
const SERIAL_BELOW_CELLS: usize = 16384;
/// The same for grids whose cells cost several times a Newtonian cell (a shear-dependent law,
/// or cells under discs): the shipped 80 × 100 single channel (Bingham, half its cells covered)
/// then takes two threads.
const SERIAL_BELOW_HEAVY_CELLS: usize = 4096;
/// Cells per rayon task at least.
const PARALLEL_GRAIN_CELLS: usize = 4096;
/// Distribution state (both copies) above which rows are written with streaming stores.
/// Measured on this project's 2-core Xeon, MRT f32 at 2048²: 169 MLUPS with, 157 without.
const STREAMING_ABOVE_BYTES: usize = 256 << 20;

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

/// Steps a row with AVX2 + FMA code when the processor has them (detected at start-up), so one
/// portable binary still runs the bulk loop 8 floats wide. Measured on this project's 2-core
/// Xeon, 512² MRT f32: 130 MLUPS with the SSE2 baseline, 201 with AVX2. The whole row is
/// compiled so, its covered cells too (their f64 nearest-image `round` was a libm call in the
/// baseline build: 2.4 % of the shipped single channel's run time, measured with perf).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn stream_collide_row<T: Real, R: ShearLaw<T>>(
    src: &[T],
    out: &mut [T],
    rates: &mut [T],
    y: usize,
    geo: &Geometry,
    p: &CollisionParams<T>,
    law: &R,
    wide: bool,
    covered: &mut [CoveredCell],
    discs: &[DiscState],
) {
    #[cfg(target_arch = "x86_64")]
    if wide {
        // SAFETY: `wide` is true only when avx2 and fma were detected on this processor.
        unsafe { stream_collide_row_avx2(src, out, rates, y, geo, p, law, covered, discs) };
        return;
    }
    let _ = wide;
    stream_collide_row_with(src, out, rates, y, geo, p, law, false, covered, discs);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn stream_collide_row_avx2<T: Real, R: ShearLaw<T>>(
    src: &[T],
    out: &mut [T],
    rates: &mut [T],
    y: usize,
    geo: &Geometry,
    p: &CollisionParams<T>,
    law: &R,
    covered: &mut [CoveredCell],
    discs: &[DiscState],
) {
    stream_collide_row_with(src, out, rates, y, geo, p, law, true, covered, discs);
}

/// Whether the wide (AVX2 + FMA) kernel can run here.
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

/// Cells per block of the shear-dependent passes (stack buffers).
const BLOCK: usize = 256;

/// Collides a span of cells whose streamed populations are `input[i][k]` into `out[i][k]`
/// (all slices of one length), each cell's s_ν into `rates[k]` (the covered cells reuse both;
/// a Newtonian span leaves `rates` alone: its rate is p.s_nu). `wide`: inside the AVX2 + FMA
/// row, where an f32 Bingham MRT span of 8 cells or more takes the fused 8-wide kernel
/// (`avx2`, bitwise the generic passes), its last vector overlapping the one before.
#[inline(always)]
fn collide_span<T: Real, R: ShearLaw<T>>(
    input: &[&[T]; Q],
    out: &mut [&mut [T]; Q],
    rates: &mut [T],
    p: &CollisionParams<T>,
    law: &R,
    wide: bool,
) {
    let done = if wide {
        fused_span(input, out, rates, p, law)
    } else {
        0
    };
    let len = input[0].len();
    if done < len {
        let input: [&[T]; Q] = std::array::from_fn(|i| &input[i][done..]);
        let mut out: [&mut [T]; Q] = out.each_mut().map(|o| &mut o[done..]);
        collide_span_generic(&input, &mut out, &mut rates[done..], p, law);
    }
}

/// The fused kernel on an f32 Bingham MRT span; returns how many leading cells it collided
/// (0: not this law, precision or operator, or not x86-64). Only called inside the AVX2 + FMA
/// row. Measured in docs/performance.md ("Rheology cost").
#[inline(always)]
fn fused_span<T: Real, R: ShearLaw<T>>(
    input: &[&[T]; Q],
    out: &mut [&mut [T]; Q],
    rates: &mut [T],
    p: &CollisionParams<T>,
    law: &R,
) -> usize {
    #[cfg(target_arch = "x86_64")]
    if let (CollisionKind::Mrt, Some(k)) = (p.kind, law.fused_bingham_f32()) {
        // fused_bingham_f32 is Some only for T = f32, so these casts keep every bit.
        let input: [&[f32]; Q] = input.map(|s| bytemuck::cast_slice::<T, f32>(s));
        let mut out: [&mut [f32]; Q] = out.each_mut().map(|o| bytemuck::cast_slice_mut(o));
        let rates: &mut [f32] = bytemuck::cast_slice_mut(&mut rates[..input[0].len()]);
        let p32 = params_f32(p);
        // SAFETY: `wide` rows run only where avx2 and fma were detected (`wide_simd_available`).
        return unsafe { super::avx2::bingham_mrt_span(&input, &mut out, rates, &p32, &k) };
    }
    let _ = (input, out, rates, p, law);
    0
}

/// [`collide_span`] in generic code. A shear-dependent span runs in three passes per block,
/// so the two heavy ones stay vectorisable: gather the yield inputs as columns, solve the
/// block's s_ν (Bingham: in SIMD lanes, `rheology::lanes`) into `rates`, collide with those
/// rates.
#[inline(always)]
fn collide_span_generic<T: Real, R: ShearLaw<T>>(
    input: &[&[T]; Q],
    out: &mut [&mut [T]; Q],
    rates: &mut [T],
    p: &CollisionParams<T>,
    law: &R,
) {
    let len = input[0].len();
    // Re-slice everything to exactly `len`, so the compiler drops the bounds checks and
    // vectorises the loops over k.
    let input: [&[T]; Q] = std::array::from_fn(|i| &input[i][..len]);
    let load = |k: usize| {
        let mut f = [T::zero(); Q];
        for i in 0..Q {
            f[i] = input[i][k];
        }
        f
    };
    let out: [&mut [T]; Q] = out.each_mut().map(|o| &mut o[..len]);
    if R::SHEAR_DEPENDENT {
        let mut rho = [T::zero(); BLOCK];
        let mut pxx = [T::zero(); BLOCK];
        let mut pxy = [T::zero(); BLOCK];
        let rates = &mut rates[..len];
        for start in (0..len).step_by(BLOCK) {
            let n = BLOCK.min(len - start);
            for b in 0..n {
                (rho[b], pxx[b], pxy[b]) = shear_inputs(&load(start + b), p);
            }
            let block_rates = &mut rates[start..start + n];
            law.relaxation_rates(&rho[..n], &pxx[..n], &pxy[..n], block_rates);
            for b in 0..n {
                let mut f = load(start + b);
                collide_with_rate(&mut f, p, block_rates[b]);
                for i in 0..Q {
                    out[i][start + b] = f[i];
                }
            }
        }
    } else {
        for x in 0..len {
            let mut f = load(x);
            collide_with_rate(&mut f, p, p.s_nu);
            for i in 0..Q {
                out[i][x] = f[i];
            }
        }
    }
}

/// The streamed populations of one cell, through walls, periodic sides and solid cells.
#[inline]
pub fn gather_cell<T: Real>(src: &[T], geo: &Geometry, x: usize, y: usize) -> [T; Q] {
    let nx = geo.nx;
    let mut f = [T::zero(); Q];
    for i in 0..Q {
        f[i] = match geo.upstream(x, y, i) {
            Some((xs, ys)) if !geo.is_solid(xs, ys) => src[(ys * Q + i) * nx + xs],
            _ => src[(y * Q + OPPOSITE[i]) * nx + x],
        };
    }
    f
}

/// One row of the fused step: pull-stream and collide row y of `src` into `out` (Q·nx).
/// Interior cells read their upstream values straight from shifted source slices (no gather
/// copy); the two edge cells and the cells next to solids take the general path. Cells under
/// discs then take the partially saturated collision, reusing the plain collision and the
/// shear rate the row computed for them (`rates`, length nx, scratch).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn stream_collide_row_with<T: Real, R: ShearLaw<T>>(
    src: &[T],
    out: &mut [T],
    rates: &mut [T],
    y: usize,
    geo: &Geometry,
    p: &CollisionParams<T>,
    law: &R,
    wide: bool,
    covered: &mut [CoveredCell],
    discs: &[DiscState],
) {
    let (nx, ny) = (geo.nx, geo.ny);
    let row = |yy: usize, i: usize| &src[(yy * Q + i) * nx..(yy * Q + i + 1) * nx];
    // The streamed populations of interior cells x = 1..nx−1 (at index x − 1).
    let input: Option<[&[T]; Q]> = (nx > 2).then(|| {
        std::array::from_fn(|i| {
            let ys = y as i64 - C[i][1] as i64;
            if (ys < 0 || ys >= ny as i64) && geo.boundary_y == BoundaryKind::Wall {
                // Through a wall: bounce back the opposite population of the cell itself.
                return &row(y, OPPOSITE[i])[1..nx - 1];
            }
            let ys = ys.rem_euclid(ny as i64) as usize;
            let start = (1 - C[i][0]) as usize;
            &row(ys, i)[start..start + nx - 2]
        })
    });
    if let Some(input) = &input {
        let mut it = out.chunks_exact_mut(nx);
        let mut bulk: [&mut [T]; Q] =
            std::array::from_fn(|_| &mut it.next().expect("Q rows")[1..nx - 1]);
        collide_span(input, &mut bulk, &mut rates[1..nx - 1], p, law, wide);
    }
    let edges = [0, nx - 1];
    let edge_cells = if nx > 1 { &edges[..] } else { &edges[..1] };
    let special = edge_cells
        .iter()
        .copied()
        .chain(geo.link_cells[y].iter().map(|&x| x as usize));
    for x in special {
        let mut f = gather_cell(src, geo, x, y);
        rates[x] = cell_rate(&f, p, law);
        collide_with_rate(&mut f, p, rates[x]);
        for i in 0..Q {
            out[i * nx + x] = f[i];
        }
    }
    // Cells under discs: the partially saturated collision overwrites the plain one, which
    // every fluid cell of the row now holds, with its rate in `rates`.
    let streamed = CoveredInput {
        input: input.as_ref(),
        src,
        geo,
        y,
    };
    if !(wide && covered_cells_lanes::<T, R>(&streamed, out, rates, p, covered, discs)) {
        covered_cells::<T, R>(&streamed, out, rates, p, covered, discs);
    }
    for &x in &geo.solid_cells[y] {
        for i in 0..Q {
            out[i * nx + x as usize] = T::zero();
        }
    }
}

/// Where the covered cells of row y read their streamed populations.
struct CoveredInput<'a, T> {
    /// The bulk kernel's shifted source slices of the interior cells (x at index x − 1).
    input: Option<&'a [&'a [T]; Q]>,
    src: &'a [T],
    geo: &'a Geometry,
    y: usize,
}

impl<T: Real> CoveredInput<'_, T> {
    /// The streamed populations of cell x: the bulk kernel's for interior cells without solid
    /// links, else through walls and solids.
    #[inline(always)]
    fn at(&self, x: usize) -> [T; Q] {
        let nx = self.geo.nx;
        match self.input {
            Some(input)
                if x >= 1
                    && x + 1 < nx
                    && self.geo.link_cells[self.y]
                        .binary_search(&(x as u32))
                        .is_err() =>
            {
                std::array::from_fn(|i| input[i][x - 1])
            }
            _ => gather_cell(self.src, self.geo, x, self.y),
        }
    }
}

/// The partially saturated collision of row y's covered cells, one at a time; `out` holds
/// their plain collision (row layout Q·nx) and `rates` their s_ν.
#[inline(always)]
fn covered_cells<T: Real, R: ShearLaw<T>>(
    streamed: &CoveredInput<T>,
    out: &mut [T],
    rates: &[T],
    p: &CollisionParams<T>,
    covered: &mut [CoveredCell],
    discs: &[DiscState],
) {
    let (nx, y, geo) = (streamed.geo.nx, streamed.y, streamed.geo);
    for cell in covered.iter_mut() {
        let x = cell.x as usize;
        let mut f = streamed.at(x);
        let fluid: [T; Q] = std::array::from_fn(|i| out[i * nx + x]);
        let s_nu = if R::SHEAR_DEPENDENT { rates[x] } else { p.s_nu };
        collide_covered(&mut f, &fluid, p, s_nu, cell, y, discs, geo);
        for i in 0..Q {
            out[i * nx + x] = f[i];
        }
    }
}

/// [`covered_cells`] 8 cells at a time in AVX2 lanes (`avx2`, the same generic operator), for
/// f32 inside the AVX2 + FMA row; false (nothing done) in f64 or off x86-64. Measured in
/// docs/performance.md ("The coupled step").
#[inline(always)]
fn covered_cells_lanes<T: Real, R: ShearLaw<T>>(
    streamed: &CoveredInput<T>,
    out: &mut [T],
    rates: &[T],
    p: &CollisionParams<T>,
    covered: &mut [CoveredCell],
    discs: &[DiscState],
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
        use super::avx2::{collide_covered_lanes, CoveredGroup, WIDTH};
        use super::cell::SLOTS;
        use super::imb::{slot_force, surface_velocity, NO_PARTICLE};
        let (nx, y, geo) = (streamed.geo.nx, streamed.y, streamed.geo);
        // T is f32 here: these conversions keep every bit.
        let narrow = |v: T| v.to_f64_lossless() as f32;
        let p32 = params_f32(p);
        for chunk in covered.chunks_mut(WIDTH) {
            let mut g = CoveredGroup::default();
            let mut arms = [[[0.0f64; D]; SLOTS]; WIDTH];
            for (l, cell) in chunk.iter().enumerate() {
                let x = cell.x as usize;
                let f = streamed.at(x);
                for i in 0..Q {
                    g.f[i][l] = narrow(f[i]);
                    g.fluid[i][l] = narrow(out[i * nx + x]);
                }
                g.s_nu[l] = narrow(if R::SHEAR_DEPENDENT { rates[x] } else { p.s_nu });
                g.full[l] = cell.fully_covered();
                let centre = [cell.x as f64 + 0.5, y as f64 + 0.5];
                for s in 0..SLOTS {
                    g.present[s][l] = cell.ids[s] != NO_PARTICLE;
                    g.eps[s][l] = cell.eps[s];
                    if cell.ids[s] != NO_PARTICLE {
                        let d = &discs[cell.ids[s] as usize];
                        let (arm, us) = surface_velocity::<f32>(d, centre, geo);
                        arms[l][s] = arm;
                        for a in 0..D {
                            g.us[s][a][l] = us[a];
                        }
                    }
                }
            }
            // SAFETY: `wide` rows run only where avx2 and fma were detected.
            let r = unsafe { collide_covered_lanes(&g, &p32) };
            for (l, cell) in chunk.iter_mut().enumerate() {
                let x = cell.x as usize;
                for i in 0..Q {
                    out[i * nx + x] = T::lit(r.f[i][l] as f64);
                }
                for s in 0..SLOTS {
                    let mut force = [0.0f32; D];
                    for a in 0..D {
                        force[a] = r.force[s][a][l];
                    }
                    cell.force[s] = slot_force(g.present[s][l], force, arms[l][s]);
                }
            }
        }
        return true;
    }
    let _ = (streamed, out, rates, p, covered, discs);
    false
}

/// The collision parameters in f32 (exact where T is f32).
fn params_f32<T: Real>(p: &CollisionParams<T>) -> CollisionParams<f32> {
    let lit = |x: T| x.to_f64_lossless() as f32;
    CollisionParams {
        kind: p.kind,
        s_e: lit(p.s_e),
        s_eps: lit(p.s_eps),
        s_q: lit(p.s_q),
        s_nu: lit(p.s_nu),
        accel: p.accel.map(lit),
        rho0: lit(p.rho0),
    }
}

/// CPU lattice Boltzmann solver in precision T.
pub struct CpuSolver<T: Real> {
    pub geometry: Geometry,
    params: CollisionParams<T>,
    law: RheologyKernel<T>,
    f: Vec<T>,
    scratch: Vec<T>,
    /// Per-row shear relaxation rates (serial stepping; rayon tasks keep their own).
    rates: Vec<T>,
    wide_simd: bool,
    streaming_stores: bool,
    /// Cells under discs, per row (all rows empty without particles).
    pub coverage: Coverage,
    /// Disc kinematics the covered cells use.
    pub discs: Vec<DiscState>,
}

impl<T: Real> CpuSolver<T> {
    pub fn new(geometry: Geometry, model: &FluidModel, init: &InitialFlow) -> Self {
        let f = initial_state::<T>(&geometry, model.density, init);
        let scratch = vec![T::zero(); f.len()];
        let f_bytes = std::mem::size_of_val(f.as_slice());
        Self {
            params: model.collision_params(),
            law: yield_solve_choice(model.rheology_kernel()),
            geometry: geometry.clone(),
            f,
            scratch,
            rates: vec![T::zero(); geometry.nx],
            wide_simd: wide_simd_available(),
            streaming_stores: std::env::var_os("ROCKFLOW_NO_STREAMING").is_none()
                && 2 * f_bytes > STREAMING_ABOVE_BYTES,
            coverage: Coverage {
                rows: vec![Vec::new(); geometry.ny],
                overfull_cells: 0,
            },
            discs: Vec::new(),
        }
    }

    /// Advances `steps` time steps.
    pub fn step(&mut self, steps: usize) {
        for _ in 0..steps {
            self.step_once();
        }
    }

    fn step_once(&mut self) {
        match self.law {
            RheologyKernel::Newtonian(law) => self.step_with(&law),
            RheologyKernel::Bingham(law) => self.step_with(&law),
            RheologyKernel::HerschelBulkley(law) => self.step_with(&law),
        }
    }

    /// One step with the rheology as a type, so each law gets its own kernels.
    fn step_with<R: ShearLaw<T>>(&mut self, law: &R) {
        let nx = self.geometry.nx;
        let geo = &self.geometry;
        let p = &self.params;
        let src = &self.f;
        let wide = self.wide_simd;
        let discs = &self.discs;
        let update =
            |rates: &mut Vec<T>,
             (y, (row, covered)): (usize, (&mut [T], &mut Vec<CoveredCell>))| {
                stream_collide_row(src, row, rates, y, geo, p, law, wide, covered, discs);
            };
        let cov = &mut self.coverage.rows;
        // Small grids are dominated by thread hand-off: run them on the calling thread.
        let heavy = R::SHEAR_DEPENDENT || cov.iter().any(|row| !row.is_empty());
        let (serial_below, grain) = if heavy {
            (SERIAL_BELOW_HEAVY_CELLS, PARALLEL_GRAIN_CELLS / 4)
        } else {
            (SERIAL_BELOW_CELLS, PARALLEL_GRAIN_CELLS)
        };
        let rows_per_task = (grain / nx).max(1);
        if geo.cells() < serial_below {
            let rates = &mut self.rates;
            self.scratch
                .chunks_mut(Q * nx)
                .zip(cov.iter_mut())
                .enumerate()
                .for_each(|row| update(rates, row));
        } else if self.streaming_stores {
            // Grids beyond the caches: build each row in a per-thread buffer, then stream it
            // out so the destination is never read first.
            self.scratch
                .par_chunks_mut(Q * nx)
                .zip(cov.par_iter_mut())
                .with_min_len(rows_per_task)
                .enumerate()
                .for_each_init(
                    || (vec![T::zero(); Q * nx], vec![T::zero(); nx]),
                    |(buf, rates), (y, (row, covered))| {
                        update(rates, (y, (buf.as_mut_slice(), covered)));
                        copy_streaming(bytemuck::cast_slice_mut(row), bytemuck::cast_slice(buf));
                    },
                );
        } else {
            self.scratch
                .par_chunks_mut(Q * nx)
                .zip(cov.par_iter_mut())
                .with_min_len(rows_per_task)
                .enumerate()
                .for_each_init(|| vec![T::zero(); nx], update);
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

/// The law with the yield solve the environment asks for (`ROCKFLOW_SCALAR_YIELD`,
/// `ROCKFLOW_YIELD_LANES`), else its default (lanes, in both precisions).
fn yield_solve_choice<T: Real>(law: RheologyKernel<T>) -> RheologyKernel<T> {
    use super::rheology::bingham::{LANES_ENV, SCALAR_ENV};
    if std::env::var_os(SCALAR_ENV).is_some() {
        law.with_lane_solve(false)
    } else if std::env::var_os(LANES_ENV).is_some() {
        law.with_lane_solve(true)
    } else {
        law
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
            let feq = super::cell::equilibrium_shifted(
                T::lit(rho - rho0),
                T::lit(rho),
                [T::lit(ux), T::lit(uy)],
            );
            for i in 0..Q {
                f[(y * Q + i) * nx + x] = feq[i];
            }
        }
    }
    f
}
