//! Noble–Torczynski immersed moving boundary (partially saturated cells), paper Eq 7.
//!
//! Each cell a disc covers carries up to two (particle, ε) slots: contacts and narrow gaps put
//! two discs in one cell, and a third is counted, not silently written over the others. The
//! collision of a covered cell is
//!   f ← f + (1 − ΣB_k)·Ω_fluid + Σ B_k Ω^s_k,
//!   Ω^s_{k,i} = f_{−i} − f_i + f^eq_i(ρ, u_s,k) − f^eq_{−i}(ρ, u),
//!   B_k = ε_k (τ − ½) / ((1 − ε_k) + (τ − ½)),
//! with the cell's own τ (Bingham viscosity varies per cell) and u_s the disc's surface velocity
//! at the cell centre (rotation included); the arithmetic is `cell::collide_partially_saturated`. The force on disc k is
//! Σ_cells B_k (ρ a − Σ_i Ω^s_{k,i} c_i), a the fluid's body acceleration (the collision forces
//! the cell with weight 1 − ΣB only, so the disc takes the shielded share), and its torque the
//! sum of (x − X_k) × that cell force.

use super::cell::{collide_partially_saturated, CoveredInputs, SLOTS};
use super::collision::CollisionParams;
use super::geometry::Geometry;
use super::BoundaryKind;
use crate::case::SolidFractionMethod;
use crate::lattice::{D, Q};
use crate::real::Real;
use rayon::prelude::*;

/// Marks an empty slot.
pub const NO_PARTICLE: u32 = u32::MAX;

/// What the fluid needs of a disc (lattice units).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DiscState {
    pub pos: [f64; D],
    pub vel: [f64; D],
    pub omega: f64,
    pub radius: f64,
}

/// A cell covered by one or two discs, and the force each slot's disc received there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CoveredCell {
    pub x: u32,
    pub ids: [u32; SLOTS],
    pub eps: [f32; SLOTS],
    /// (fx, fy, torque) on each slot's disc from this cell in the last step.
    pub force: [[f64; 3]; SLOTS],
}

/// The covered cells of every row.
#[derive(Clone, Debug, Default)]
pub struct Coverage {
    pub rows: Vec<Vec<CoveredCell>>,
    /// Cells that three or more discs overlapped (the smallest fractions were dropped).
    pub overfull_cells: usize,
}

/// Slack of the sampled method's all-or-none shortcuts, in cells: far above the round-off of a
/// sample's squared distance (about 1e-15 cells²), far below the 0.18 cell by which the
/// original cut-offs R ± 1/√2 sat inside the band where the count is all or none.
const SHORTCUT_SLACK: f64 = 1e-6;

/// Solid fraction of the cell centred at offset (dx, dy) from a disc's centre.
#[inline(always)]
pub fn solid_fraction(
    dx: f64,
    dy: f64,
    radius: f64,
    method: SolidFractionMethod,
    samples: usize,
) -> f32 {
    match method {
        SolidFractionMethod::Linear => {
            (radius - (dx * dx + dy * dy).sqrt() + 0.5).clamp(0.0, 1.0) as f32
        }
        SolidFractionMethod::Sampled => {
            // All or none: a cell whose farthest sub-cell point, (½ − ½/N)·√2 from its centre,
            // lies inside the disc counts every point, and one whose nearest point lies outside
            // counts none, so these tests return exactly what the count would (squared: no
            // sqrt). They are tighter than the 1/√2 of the cell's corners used before, which
            // left about a quarter more cells to the count (same results, bit for bit:
            // `tests::shortcuts_equal_the_count`).
            let d2 = dx * dx + dy * dy;
            let spread = (0.5 - 0.5 / samples as f64) * std::f64::consts::SQRT_2 + SHORTCUT_SLACK;
            let inner = radius - spread;
            if inner > 0.0 && d2 < inner * inner {
                return 1.0;
            }
            let outer = radius + spread;
            if d2 > outer * outer {
                return 0.0;
            }
            let r2 = radius * radius;
            match samples {
                // The default and the common choices, unrolled (the same arithmetic).
                4 => sampled_fraction::<4>(dx, dy, r2),
                8 => sampled_fraction::<8>(dx, dy, r2),
                _ => sampled_fraction_general(dx, dy, r2, samples),
            }
        }
    }
}

/// The count of `solid_fraction` for any N: N × N sub-cell points within r².
fn sampled_fraction_general(dx: f64, dy: f64, r2: f64, samples: usize) -> f32 {
    let n = samples as f64;
    let mut inside = 0usize;
    for a in 0..samples {
        let sx = dx - 0.5 + (a as f64 + 0.5) / n;
        for b in 0..samples {
            let sy = dy - 0.5 + (b as f64 + 0.5) / n;
            inside += usize::from(sx * sx + sy * sy <= r2);
        }
    }
    inside as f32 / (samples * samples) as f32
}

/// The squared offsets from the disc centre of the N sub-cell sample points along x and along
/// y, for a cell centred at (dx, dy) from it (`solid_fraction`'s general loop's offsets).
#[inline(always)]
fn sample_squares<const N: usize>(dx: f64, dy: f64) -> ([f64; N], [f64; N]) {
    let n = N as f64;
    let sx2: [f64; N] = std::array::from_fn(|a| {
        let sx = dx - 0.5 + (a as f64 + 0.5) / n;
        sx * sx
    });
    let sy2: [f64; N] = std::array::from_fn(|b| {
        let sy = dy - 0.5 + (b as f64 + 0.5) / n;
        sy * sy
    });
    (sx2, sy2)
}

/// The fraction of N × N sub-cell points within r² of the disc centre, for a cell centred at
/// (dx, dy) from it: the sample offsets of `solid_fraction`'s general loop, computed once per
/// axis, so each count is bitwise the same.
#[inline(always)]
fn sampled_fraction<const N: usize>(dx: f64, dy: f64, r2: f64) -> f32 {
    let (sx2, sy2) = sample_squares::<N>(dx, dy);
    let mut inside = 0usize;
    for x2 in sx2 {
        for y2 in sy2 {
            inside += usize::from(x2 + y2 <= r2);
        }
    }
    inside as f32 / (N * N) as f32
}

/// A lower bound of the distance a disc may move with the ε of the cells seen so far
/// unchanged: [`MarginBound::cell`] gives a cell's `solid_fraction` and takes in its share,
/// [`MarginBound::margin`] the bound. Sampled: ε counts the sub-cell points within R of the
/// centre, so it stays while no point crosses the rim; the bound is the nearest point's
/// distance to the rim, | |s − X| − R |, bounded from below per kind of cell (all inside, all
/// outside, counted) and with one square root per disc, not per cell (a root per cell made
/// the single channel's rebuild 40 % slower than before the margins). A move shorter than
/// the margin less a slack far above the round-off of the squared distances
/// (`coverage::MOVE_SLACK`) keeps every point's side in floating point too, so ε stays
/// bitwise. Linear: 0 (ε changes with any move of a cut cell).
#[derive(Clone, Copy, Debug)]
pub(crate) struct MarginBound {
    /// The largest squared centre distance of a cell with every point inside (−1: none).
    inside_d2: f64,
    /// The smallest squared centre distance of a cell with every point outside.
    outside_d2: f64,
    /// The smallest | |s|² − R² | over the points of the counted cells.
    closest: f64,
    /// A cell whose ε changes with any move was seen.
    any_move: bool,
}

impl MarginBound {
    pub(crate) fn new() -> Self {
        Self {
            inside_d2: -1.0,
            outside_d2: f64::INFINITY,
            closest: f64::INFINITY,
            any_move: false,
        }
    }

    /// `solid_fraction` of the cell centred at (dx, dy) from the disc's centre, bit for bit
    /// (the same shortcuts and count); the cell's share goes into the bound.
    #[inline(always)]
    pub(crate) fn cell(
        &mut self,
        dx: f64,
        dy: f64,
        radius: f64,
        method: SolidFractionMethod,
        samples: usize,
    ) -> f32 {
        if method == SolidFractionMethod::Linear {
            self.any_move = true;
            return solid_fraction(dx, dy, radius, method, samples);
        }
        let d2 = dx * dx + dy * dy;
        let spread = (0.5 - 0.5 / samples as f64) * std::f64::consts::SQRT_2 + SHORTCUT_SLACK;
        let inner = radius - spread;
        if inner > 0.0 && d2 < inner * inner {
            self.inside_d2 = self.inside_d2.max(d2);
            return 1.0;
        }
        let outer = radius + spread;
        if d2 > outer * outer {
            self.outside_d2 = self.outside_d2.min(d2);
            return 0.0;
        }
        let r2 = radius * radius;
        let (eps, closest) = match samples {
            4 => sampled_fraction_closest::<4>(dx, dy, r2),
            8 => sampled_fraction_closest::<8>(dx, dy, r2),
            // Other counts: no margin (the disc is rasterised again whenever it moves).
            _ => (sampled_fraction_general(dx, dy, r2, samples), 0.0),
        };
        self.closest = self.closest.min(closest);
        eps
    }

    /// The bound for a disc of `radius` sampled with `samples` per axis, over the cells seen
    /// (0 when it is none; infinite when no cell was seen).
    pub(crate) fn margin(&self, radius: f64, samples: usize) -> f64 {
        if self.any_move {
            return 0.0;
        }
        // Every point of a cell lies within `reach` of its centre.
        let reach = (0.5 - 0.5 / samples as f64) * std::f64::consts::SQRT_2;
        let spread = reach + SHORTCUT_SLACK;
        let inside = if self.inside_d2 >= 0.0 {
            radius - reach - self.inside_d2.sqrt()
        } else {
            f64::INFINITY
        };
        let outside = self.outside_d2.sqrt() - reach - radius;
        // | |s|² − R² | = | |s| − R | (|s| + R), and |s| ≤ |d| + reach ≤ R + 2·spread for a
        // counted cell.
        let counted = self.closest / (2.0 * (radius + spread));
        inside.min(outside).min(counted)
    }
}

/// `sampled_fraction` and the smallest | |s|² − R² | over its points s.
#[inline(always)]
fn sampled_fraction_closest<const N: usize>(dx: f64, dy: f64, r2: f64) -> (f32, f64) {
    let (sx2, sy2) = sample_squares::<N>(dx, dy);
    let mut inside = 0usize;
    let mut closest = f64::INFINITY;
    for x2 in sx2 {
        for y2 in sy2 {
            let s2 = x2 + y2;
            inside += usize::from(s2 <= r2);
            // A plain select (no NaN rule of f64::min): the distances are finite.
            let gap = (s2 - r2).abs();
            closest = if gap < closest { gap } else { closest };
        }
    }
    (inside as f32 / (N * N) as f32, closest)
}

/// Rasterises discs into covered cells (cells of fixed solids excluded): the full rebuild,
/// and the reference `super::coverage::IncrementalCoverage` must equal exactly.
pub fn rasterize(
    discs: &[DiscState],
    geo: &Geometry,
    method: SolidFractionMethod,
    samples: usize,
) -> Coverage {
    // Discs in index order, so each bucket lists a cell's discs in ascending index.
    let mut buckets: Vec<Vec<CellEntry>> = vec![Vec::new(); geo.ny];
    let all: Vec<usize> = (0..discs.len()).collect();
    bucket_discs(&all, discs, geo, method, samples, &mut buckets);
    let merged: Vec<(Vec<CoveredCell>, usize)> = if discs.len() >= PARALLEL_DISCS {
        buckets
            .par_iter_mut()
            .map(|b| {
                sort_by_cell(b);
                merge_row(b)
            })
            .collect()
    } else {
        buckets
            .iter_mut()
            .map(|b| {
                sort_by_cell(b);
                merge_row(b)
            })
            .collect()
    };
    let mut cov = Coverage {
        rows: Vec::with_capacity(geo.ny),
        overfull_cells: 0,
    };
    for (row, overfull) in merged {
        cov.rows.push(row);
        cov.overfull_cells += overfull;
    }
    cov
}

/// One disc's share of one cell: (x, disc index, ε), bucketed by row.
pub(crate) type CellEntry = (u32, u32, f32);

/// From this many discs the rasterisation runs on the thread pool.
pub(crate) const PARALLEL_DISCS: usize = 256;

/// Discs per task of the parallel rasterisation.
pub(crate) const DISCS_PER_TASK: usize = 32;

/// Appends the cells of discs `which` (ascending indices) to the row buckets, each bucket in
/// the order of `which`.
pub(crate) fn bucket_discs(
    which: &[usize],
    discs: &[DiscState],
    geo: &Geometry,
    method: SolidFractionMethod,
    samples: usize,
    buckets: &mut [Vec<CellEntry>],
) {
    if which.len() >= PARALLEL_DISCS {
        // One list per chunk of discs, not per disc (allocations), concatenated in order.
        let entries: Vec<Vec<(usize, CellEntry)>> = which
            .par_chunks(DISCS_PER_TASK)
            .map(|chunk| {
                let mut out = Vec::new();
                for &k in chunk {
                    disc_cells(k, &discs[k], geo, method, samples, |y, e| out.push((y, e)));
                }
                out
            })
            .collect();
        for list in &entries {
            for &(y, e) in list {
                buckets[y].push(e);
            }
        }
    } else {
        // Few discs: threads would cost more than they save; no per-disc lists either.
        for &k in which {
            disc_cells(k, &discs[k], geo, method, samples, |y, e| {
                buckets[y].push(e)
            });
        }
    }
}

/// The cells disc k covers (ε > 0, solid cells excluded), row by row.
fn disc_cells(
    k: usize,
    d: &DiscState,
    geo: &Geometry,
    method: SolidFractionMethod,
    samples: usize,
    mut sink: impl FnMut(usize, CellEntry),
) {
    for_each_reach_cell(d, geo, |y, x, dx, dy| {
        let eps = solid_fraction(dx, dy, d.radius, method, samples);
        if eps > 0.0 {
            sink(y, (x, k as u32, eps));
        }
    });
}

/// The most a disc's margin is taken as, for N × N samples: a cell outside the disc's span
/// (`reach_span`) has its centre at least R + ½ from the disc's centre along one axis, so its
/// nearest sub-cell point lies at least ½/N beyond the rim; half of that keeps every such
/// cell empty over a move within the margin.
pub(crate) fn max_margin(samples: usize) -> f64 {
    0.25 / samples as f64
}

/// `disc_cells`, also returning the disc's margin when `with_margin`: a distance it may move
/// from `d.pos` with every cell's ε unchanged bit for bit (0 when any ε changes with any
/// move, as with `Linear`, or without `with_margin`; at most [`max_margin`]). The same ε as
/// `disc_cells`, bit for bit.
pub(crate) fn disc_cells_placed(
    k: usize,
    d: &DiscState,
    geo: &Geometry,
    method: SolidFractionMethod,
    samples: usize,
    with_margin: bool,
    mut sink: impl FnMut(usize, CellEntry),
) -> f64 {
    if !with_margin {
        disc_cells(k, d, geo, method, samples, sink);
        return 0.0;
    }
    let mut bound = MarginBound::new();
    for_each_reach_cell(d, geo, |y, x, dx, dy| {
        let eps = bound.cell(dx, dy, d.radius, method, samples);
        if eps > 0.0 {
            sink(y, (x, k as u32, eps));
        }
    });
    bound.margin(d.radius, samples).min(max_margin(samples))
}

/// Visits every cell of disc d's span (`reach_span`; solid cells excluded) as
/// (row, x, dx, dy), (dx, dy) the cell centre's offset from the disc's centre.
#[inline(always)]
fn for_each_reach_cell(d: &DiscState, geo: &Geometry, mut visit: impl FnMut(usize, u32, f64, f64)) {
    let (nx, ny) = (geo.nx as i64, geo.ny as i64);
    let [(x0, x1), (y0, y1)] = reach_span(d);
    for yi in y0..=y1 {
        let Some(y) = wrap_index(yi, ny, geo.boundary_y) else {
            continue;
        };
        // The unwrapped index gives the nearest image directly (a periodic side is
        // longer than 4 R).
        let dy = yi as f64 + 0.5 - d.pos[1];
        for xi in x0..=x1 {
            let Some(x) = wrap_index(xi, nx, geo.boundary_x) else {
                continue;
            };
            if geo.is_solid(x, y) {
                continue;
            }
            let dx = xi as f64 + 0.5 - d.pos[0];
            visit(y, x as u32, dx, dy);
        }
    }
}

/// The unwrapped cell index spans [(x0, x1), (y0, y1)] holding every cell a disc can give
/// ε > 0: such a cell's centre lies within R + ½ of the disc's centre along each axis (a
/// sub-cell point within R, or the linear ε's d < R + ½), so its index i satisfies
/// c − R − 1 < i < c + R along an axis with centre c; 1e-9 cell of slack covers round-off.
/// The span it replaced, ⌊c − R − 1⌋ to ⌈c + R + 1⌉, visited two or three more empty rows and
/// columns per disc (44 % of the cells visited for R = 2, 30 % for R = 4: the same cells out).
pub(crate) fn reach_span(d: &DiscState) -> [(i64, i64); 2] {
    let r = d.radius;
    let span = |c: f64| {
        (
            // Saturating: a disc flung to 1e296 (particle_guard) must give an empty span.
            ((c - r - 1.0 - 1e-9).floor() as i64).saturating_add(1),
            (c + r + 1e-9).ceil() as i64,
        )
    };
    [span(d.pos[0]), span(d.pos[1])]
}

/// Orders a row bucket by (x, disc). A disc covers a cell at most once, so the key is unique
/// and the unstable sort (in place, no allocation) gives the order the stable sort by x gave
/// on buckets filled in disc order; for static cells too, whose pseudo disc has the largest
/// index.
pub(crate) fn sort_by_cell(bucket: &mut [CellEntry]) {
    bucket.sort_unstable_by_key(|e| (e.0, e.1));
}

/// The covered cells of one row from its entries ordered by (x, disc), and how many cells
/// three or more discs overlapped.
pub(crate) fn merge_row(entries: &mut [CellEntry]) -> (Vec<CoveredCell>, usize) {
    let mut row = Vec::with_capacity(entries.len());
    let overfull = merge_row_into(entries, &mut row);
    (row, overfull)
}

/// `merge_row` into a reused row.
pub(crate) fn merge_row_into(entries: &mut [CellEntry], row: &mut Vec<CoveredCell>) -> usize {
    row.clear();
    let mut overfull = 0;
    let mut i = 0;
    while i < entries.len() {
        let x = entries[i].0;
        let mut j = i;
        while j < entries.len() && entries[j].0 == x {
            j += 1;
        }
        let group = &mut entries[i..j];
        if group.len() > 2 {
            // Keep the two discs covering most; the rest is counted, not hidden.
            overfull += 1;
            group.sort_by(|a, b| b.2.total_cmp(&a.2));
        }
        let mut c = CoveredCell {
            x,
            ids: [NO_PARTICLE; SLOTS],
            eps: [0.0; SLOTS],
            force: [[0.0; 3]; SLOTS],
        };
        for (s, e) in group.iter().take(2).enumerate() {
            c.ids[s] = e.1;
            c.eps[s] = e.2;
        }
        row.push(c);
        i = j;
    }
    overfull
}

pub(crate) fn wrap_index(v: i64, n: i64, kind: BoundaryKind) -> Option<usize> {
    if (0..n).contains(&v) {
        Some(v as usize)
    } else if kind == BoundaryKind::Periodic {
        Some(v.rem_euclid(n) as usize)
    } else {
        None
    }
}

/// Partially saturated collision of one covered cell (x, y) with shear rate s_nu
/// (`cell::collide_partially_saturated`), given its streamed populations `f` and their plain
/// collision at rate s_nu (`fluid`; the CPU bulk kernel has computed it for every cell of the
/// row; unused for a cell wholly inside one disc, where B = 1 whatever τ). Writes the slot
/// forces and torques into `cell`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn collide_covered<T: Real>(
    f: &mut [T; Q],
    fluid: &[T; Q],
    p: &CollisionParams<T>,
    s_nu: T,
    cell: &mut CoveredCell,
    y: usize,
    discs: &[DiscState],
    geo: &Geometry,
) {
    let centre = [cell.x as f64 + 0.5, y as f64 + 0.5];
    let mut inputs = CoveredInputs {
        f: *f,
        fluid: *fluid,
        s_nu,
        eps: [T::zero(); SLOTS],
        present: [false; SLOTS],
        full: cell.fully_covered(),
        us: [[T::zero(); D]; SLOTS],
    };
    let mut arms = [[0.0; D]; SLOTS];
    for s in 0..SLOTS {
        if cell.ids[s] != NO_PARTICLE {
            inputs.present[s] = true;
            inputs.eps[s] = T::lit(cell.eps[s] as f64);
            (arms[s], inputs.us[s]) = surface_velocity(&discs[cell.ids[s] as usize], centre, geo);
        }
    }
    let (post, force) = collide_partially_saturated(&inputs, p);
    *f = post;
    for s in 0..SLOTS {
        cell.force[s] = slot_force(inputs.present[s], force[s], arms[s]);
    }
}

/// (fx, fy, torque) on a slot's disc from its f32/f64 force and torque arm: the torque in f64;
/// zero for an empty slot.
#[inline(always)]
pub fn slot_force<T: Real>(present: bool, force: [T; D], arm: [f64; D]) -> [f64; 3] {
    if !present {
        return [0.0; 3];
    }
    let (fx, fy) = (force[0].to_f64_lossless(), force[1].to_f64_lossless());
    [fx, fy, arm[0] * fy - arm[1] * fx]
}

/// The torque arm (rx, ry) from disc d's centre to a cell centre (nearest image) and the
/// disc's surface velocity there, u_s = v + ω × r, in the solver's precision.
#[inline(always)]
pub fn surface_velocity<T: Real>(
    d: &DiscState,
    centre: [f64; D],
    geo: &Geometry,
) -> ([f64; D], [T; D]) {
    let [rx, ry] = geo.periodicity().separation(d.pos, centre);
    let usx = T::lit(d.vel[0] - d.omega * ry);
    let usy = T::lit(d.vel[1] + d.omega * rx);
    ([rx, ry], [usx, usy])
}

impl CoveredCell {
    /// Wholly inside a single disc (B = 1 for any τ).
    pub fn fully_covered(&self) -> bool {
        self.eps[0] >= 1.0 && self.ids[1] == NO_PARTICLE
    }
}

/// Sums the slot forces of every covered cell into per-disc (fx, fy, torque) of discs
/// 0..n; slots of the pseudo disc n (immersed obstacles) belong to no disc.
pub fn total_forces(cov: &Coverage, n: usize) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0; 3]; n];
    for row in &cov.rows {
        for c in row {
            for s in 0..SLOTS {
                if (c.ids[s] as usize) < n {
                    let o = &mut out[c.ids[s] as usize];
                    for k in 0..3 {
                        o[k] += c.force[s][k];
                    }
                }
            }
        }
    }
    out
}

/// Per-cell total solid fraction of a coverage (capped at 1), for outputs.
pub fn coverage_fraction(cov: &Coverage, nx: usize, ny: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; nx * ny];
    for (y, row) in cov.rows.iter().enumerate() {
        for c in row {
            out[c.x as usize + nx * y] = (c.eps[0] + c.eps[1]).min(1.0);
        }
    }
    out
}

/// The discs' total solid fraction (capped at 1) along row y.
pub fn row_coverage_fraction(cov: &Coverage, y: usize, nx: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; nx];
    for c in &cov.rows[y] {
        out[c.x as usize] = (c.eps[0] + c.eps[1]).min(1.0);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The unrolled 4 × 4 and 8 × 8 counts equal the general loop's bit for bit.
    #[test]
    fn unrolled_sampling_equals_the_general_loop() {
        let general = |dx: f64, dy: f64, r: f64, n: usize| {
            let mut inside = 0usize;
            for a in 0..n {
                let sx = dx - 0.5 + (a as f64 + 0.5) / n as f64;
                for b in 0..n {
                    let sy = dy - 0.5 + (b as f64 + 0.5) / n as f64;
                    inside += usize::from(sx * sx + sy * sy <= r * r);
                }
            }
            inside as f32 / (n * n) as f32
        };
        let mut partial = 0;
        for n in [4, 8] {
            for k in 0..4000 {
                let (dx, dy) = (-4.0 + 0.002 * k as f64, 2.9 - 0.0013 * k as f64);
                let r = 3.0 + 0.37 * (k % 7) as f64;
                let a = solid_fraction(dx, dy, r, SolidFractionMethod::Sampled, n);
                assert_eq!(
                    a.to_bits(),
                    general(dx, dy, r, n).to_bits(),
                    "{dx} {dy} {r} {n}"
                );
                partial += usize::from(a > 0.0 && a < 1.0);
            }
        }
        assert!(partial > 500, "the cut cells were reached: {partial}");
    }

    /// The all-or-none shortcuts return what the count gives: every cell of a sweep of
    /// offsets and radii (cells just inside and outside both cut-offs included), N = 1 to 8.
    #[test]
    fn shortcuts_equal_the_count() {
        for n in 1..=8 {
            let spread = (0.5 - 0.5 / n as f64) * std::f64::consts::SQRT_2;
            for k in 0..20000 {
                let r = 0.3 + 0.00037 * k as f64;
                let t = k as f64 * 0.61803;
                let base = if k % 2 == 0 { r - spread } else { r + spread };
                let d = (base + 1e-4 * ((k % 13) as f64 - 6.0)).max(0.0);
                let (dx, dy) = (d * t.cos(), d * t.sin());
                let count = sampled_fraction_general(dx, dy, r * r, n);
                let fast = solid_fraction(dx, dy, r, SolidFractionMethod::Sampled, n);
                assert_eq!(fast.to_bits(), count.to_bits(), "n {n} r {r} ({dx}, {dy})");
            }
        }
    }

    /// The margin version returns `solid_fraction`'s ε bit for bit, and a disc moved by less
    /// than the margin (less the slack of the incremental coverage) in any direction gives the
    /// cell the same ε: cells of a sweep of offsets and radii, N = 4 and 8, moved by 0.999 of
    /// the allowed distance in 8 directions.
    #[test]
    fn a_move_within_the_margin_keeps_the_sampled_fraction() {
        use crate::fluid::coverage::MOVE_SLACK;
        let mut roomy = 0;
        for n in [4, 8] {
            for k in 0..4000 {
                let (dx, dy) = (-4.5 + 0.00237 * k as f64, 3.1 - 0.00141 * k as f64);
                let r = 2.0 + 0.29 * (k % 9) as f64;
                let method = SolidFractionMethod::Sampled;
                let mut bound = MarginBound::new();
                let eps = bound.cell(dx, dy, r, method, n);
                let margin = bound.margin(r, n);
                assert_eq!(
                    eps.to_bits(),
                    solid_fraction(dx, dy, r, method, n).to_bits()
                );
                let allowed = 0.999 * (margin - MOVE_SLACK);
                if allowed <= 0.0 {
                    continue;
                }
                roomy += usize::from(allowed > 1e-3);
                for a in 0..8 {
                    let t = a as f64 * std::f64::consts::FRAC_PI_4 + 0.1;
                    let (mx, my) = (dx + allowed * t.cos(), dy + allowed * t.sin());
                    let moved = solid_fraction(mx, my, r, method, n);
                    assert_eq!(
                        moved.to_bits(),
                        eps.to_bits(),
                        "n {n} r {r} ({dx}, {dy}) {a}"
                    );
                }
            }
        }
        assert!(roomy > 1000, "margins above 1e-3 cell: {roomy}");
    }

    /// Every cell with ε > 0 lies in the disc's span: both methods, N = 1 to 8, discs of R
    /// 0.3 to 6 at positions on and off the cell grid, cells searched R + 3 around.
    #[test]
    fn the_span_holds_every_covered_cell() {
        let mut seen = 0;
        for k in 0..3000 {
            let r = 0.3 + 0.0019 * k as f64;
            let grid = |v: f64| {
                if k % 4 == 0 {
                    v.round()
                } else if k % 4 == 1 {
                    v.round() + 0.5
                } else {
                    v
                }
            };
            let c = [
                grid(20.0 + 0.37 * (k % 11) as f64),
                grid(20.0 + 0.13 * (k % 17) as f64),
            ];
            let d = DiscState {
                pos: c,
                radius: r,
                ..Default::default()
            };
            let [(x0, x1), (y0, y1)] = reach_span(&d);
            for (method, n) in [
                (SolidFractionMethod::Linear, 4),
                (SolidFractionMethod::Sampled, 1 + k % 8),
            ] {
                let wide = (r + 3.0).ceil() as i64;
                for yi in (c[1] as i64 - wide)..=(c[1] as i64 + wide) {
                    for xi in (c[0] as i64 - wide)..=(c[0] as i64 + wide) {
                        let (dx, dy) = (xi as f64 + 0.5 - c[0], yi as f64 + 0.5 - c[1]);
                        if solid_fraction(dx, dy, r, method, n) > 0.0 {
                            seen += 1;
                            assert!(
                                (x0..=x1).contains(&xi) && (y0..=y1).contains(&yi),
                                "{method:?} {n} r {r} {c:?} cell ({xi}, {yi})"
                            );
                        }
                    }
                }
            }
        }
        assert!(seen > 100_000, "{seen} covered cells");
    }

    /// The sampled fraction integrates to the disc area; the linear one is close to it.
    #[test]
    fn solid_fractions_sum_to_the_disc_area() {
        let (cx, cy, r) = (10.3, 9.8, 4.6);
        for (method, tol) in [
            (SolidFractionMethod::Sampled, 5e-3),
            (SolidFractionMethod::Linear, 3e-2),
        ] {
            let mut area = 0.0;
            for y in 0..20 {
                for x in 0..20 {
                    area += solid_fraction(x as f64 + 0.5 - cx, y as f64 + 0.5 - cy, r, method, 8)
                        as f64;
                }
            }
            let exact = std::f64::consts::PI * r * r;
            assert!(
                (area - exact).abs() / exact < tol,
                "{method:?}: {area} vs {exact}"
            );
        }
    }
}
