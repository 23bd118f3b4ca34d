//! The covered cells kept up to date incrementally (issue 10 item 2).
//!
//! A full rebuild (`imb::rasterize`) evaluates every disc's solid fractions each step. Fixed
//! rocks never move, and in a rockfill they are most of the covered cells (the shipped single
//! channel: two rocks, about half of its 8 000 cells). So the fixed discs' cells are rasterised
//! once and cached per row, already ordered by (x, disc); each step only the moving discs are
//! rasterised, and only the rows a moving disc covers now or covered at the last update are
//! rebuilt, by merging the two ordered lists. A row no moving disc touches keeps its cells
//! (their per-step forces are overwritten by the next collision).
//!
//! The result is exactly the full rebuild's: the same cells, the same slot order (ascending
//! disc index, then the two largest ε when three overlap), bitwise the same ε (the same
//! `solid_fraction` call per disc and cell). `tests::incremental_equals_full_rebuild` checks it
//! every step of 1 000 steps of a moving packing.

use super::geometry::Geometry;
use super::imb::{
    bucket_discs, merge_row_into, sort_by_cell, CellEntry, Coverage, CoveredCell, DiscState,
    PARALLEL_DISCS,
};
use crate::case::SolidFractionMethod;
use rayon::prelude::*;

/// Covered cells with the fixed discs' share cached.
#[derive(Clone, Debug)]
pub struct IncrementalCoverage {
    method: SolidFractionMethod,
    samples: usize,
    /// Indices of the moving discs, ascending.
    moving: Vec<usize>,
    /// Indices of the fixed discs, ascending.
    fixed: Vec<usize>,
    /// The fixed discs' entries of each row, ordered by (x, disc), the static cells' last.
    fixed_rows: Vec<Vec<CellEntry>>,
    /// Static covered cells of each row (the immersed obstacles), named by the pseudo-disc
    /// index `fixed.len()`, after every disc.
    static_rows: Vec<Vec<CellEntry>>,
    /// The moving discs' entries of each row at the last update (scratch, reused).
    moving_rows: Vec<Vec<CellEntry>>,
    /// Rows a moving disc covered at the last update.
    touched: Vec<bool>,
    /// Cells of each row overlapped by three or more discs.
    row_overfull: Vec<usize>,
    /// Merge scratch.
    merged: Vec<Vec<CellEntry>>,
}

impl IncrementalCoverage {
    /// `fixed[k]`: disc k is a fixed rock whose cells never change.
    pub fn new(fixed: &[bool], method: SolidFractionMethod, samples: usize) -> Self {
        let (fixed_ids, moving) = (0..fixed.len()).partition(|&k| fixed[k]);
        Self {
            method,
            samples,
            moving,
            fixed: fixed_ids,
            fixed_rows: Vec::new(),
            static_rows: Vec::new(),
            moving_rows: Vec::new(),
            touched: Vec::new(),
            row_overfull: Vec::new(),
            merged: Vec::new(),
        }
    }

    /// Adds static covered cells (x + nx·y, ε) on a grid of rows of `nx` cells: the immersed
    /// obstacles (`Scene::obstacle_cells`), slots of the pseudo disc `fixed.len()` whose state
    /// (solid velocity 0) the backend appends to the discs.
    pub fn with_static(mut self, cells: &[(u32, f32)], nx: usize, ny: usize) -> Self {
        let id = (self.fixed.len() + self.moving.len()) as u32;
        self.static_rows = vec![Vec::new(); ny];
        for &(k, eps) in cells {
            let k = k as usize;
            self.static_rows[k / nx].push(((k % nx) as u32, id, eps));
        }
        self
    }

    /// Rasterises every disc (at the start, after a restore): caches the fixed discs' cells
    /// and rebuilds all rows.
    pub fn rebuild(&mut self, discs: &[DiscState], geo: &Geometry, cov: &mut Coverage) {
        let ny = geo.ny;
        self.fixed_rows = vec![Vec::new(); ny];
        bucket_discs(
            &self.fixed,
            discs,
            geo,
            self.method,
            self.samples,
            &mut self.fixed_rows,
        );
        for (y, row) in self.fixed_rows.iter_mut().enumerate() {
            if let Some(cells) = self.static_rows.get(y) {
                // The largest index last: the order stays (x, disc) after the stable sort.
                row.extend_from_slice(cells);
            }
            sort_by_cell(row);
        }
        self.moving_rows = vec![Vec::new(); ny];
        self.touched = vec![true; ny];
        self.row_overfull = vec![0; ny];
        self.merged = vec![Vec::new(); ny];
        cov.rows.resize_with(ny, Vec::new);
        self.update(discs, geo, cov);
    }

    /// Re-rasterises the moving discs (after a DEM step); the fixed discs have not moved.
    pub fn update(&mut self, discs: &[DiscState], geo: &Geometry, cov: &mut Coverage) {
        debug_assert_eq!(self.fixed_rows.len(), geo.ny, "rebuild before update");
        let was = std::mem::take(&mut self.touched);
        for (row, &t) in self.moving_rows.iter_mut().zip(&was) {
            if t {
                row.clear();
            }
        }
        bucket_discs(
            &self.moving,
            discs,
            geo,
            self.method,
            self.samples,
            &mut self.moving_rows,
        );
        self.touched = self.moving_rows.iter().map(|r| !r.is_empty()).collect();
        let (fixed_rows, was) = (&self.fixed_rows, &was);
        let rebuild_row = |y: usize,
                           moving: &mut Vec<CellEntry>,
                           merged: &mut Vec<CellEntry>,
                           row: &mut Vec<CoveredCell>,
                           overfull: &mut usize| {
            if !was[y] && moving.is_empty() {
                return; // Fixed discs only, before and now: unchanged.
            }
            sort_by_cell(moving);
            merge_ordered(&fixed_rows[y], moving, merged);
            *overfull = merge_row_into(merged, row);
        };
        if self.moving.len() >= PARALLEL_DISCS {
            self.moving_rows
                .par_iter_mut()
                .zip(self.merged.par_iter_mut())
                .zip(cov.rows.par_iter_mut())
                .zip(self.row_overfull.par_iter_mut())
                .enumerate()
                .for_each(|(y, (((m, g), r), o))| rebuild_row(y, m, g, r, o));
        } else {
            self.moving_rows
                .iter_mut()
                .zip(self.merged.iter_mut())
                .zip(cov.rows.iter_mut())
                .zip(self.row_overfull.iter_mut())
                .enumerate()
                .for_each(|(y, (((m, g), r), o))| rebuild_row(y, m, g, r, o));
        }
        cov.overfull_cells = self.row_overfull.iter().sum();
    }
}

/// Merges two lists ordered by (x, disc) into one (a disc covers a cell at most once, so the
/// keys are distinct).
fn merge_ordered(a: &[CellEntry], b: &[CellEntry], out: &mut Vec<CellEntry>) {
    out.clear();
    out.reserve(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if (a[i].0, a[i].1) < (b[j].0, b[j].1) {
            out.push(a[i]);
            i += 1;
        } else {
            out.push(b[j]);
            j += 1;
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::imb::rasterize;
    use crate::fluid::BoundaryKind;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Every step of 1 000 steps of a moving packing (discs drifting up to 0.1 cell per
    /// step, crossing the periodic seam, touching and overlapping in threes, next to fixed
    /// rocks, walls and a solid block), in both ε methods: the incremental coverage equals the
    /// full rebuild exactly — cells, slots, ε bit for bit and the overfull count.
    #[test]
    fn incremental_equals_full_rebuild() {
        for method in [SolidFractionMethod::Sampled, SolidFractionMethod::Linear] {
            let (nx, ny) = (48, 40);
            let mut solid = vec![0.0f32; nx * ny];
            for y in 16..22 {
                for x in 30..36 {
                    solid[x + nx * y] = 1.0;
                }
            }
            let geo = Geometry::new(nx, ny, BoundaryKind::Periodic, BoundaryKind::Wall, solid);
            let mut seed = 7u64;
            let mut discs = Vec::new();
            let mut fixed = Vec::new();
            // Two rocks (one across the seam), then 30 moving discs, interleaved in index so
            // that fixed and moving discs share cells in both orders.
            for k in 0..32 {
                let rock = k == 3 || k == 17;
                let radius = if rock {
                    6.5
                } else {
                    1.5 + 2.0 * lcg(&mut seed)
                };
                let pos = if k == 3 {
                    [1.0, 12.0]
                } else if k == 17 {
                    [20.0, 28.0]
                } else {
                    [
                        nx as f64 * lcg(&mut seed),
                        3.0 + (ny as f64 - 6.0) * lcg(&mut seed),
                    ]
                };
                discs.push(DiscState {
                    pos,
                    radius,
                    ..Default::default()
                });
                fixed.push(rock);
            }
            let mut inc = IncrementalCoverage::new(&fixed, method, 4);
            let mut cov = Coverage::default();
            inc.rebuild(&discs, &geo, &mut cov);
            let mut overfull_seen = 0;
            for step in 0..1000 {
                let full = rasterize(&discs, &geo, method, 4);
                assert_eq!(cov.rows.len(), full.rows.len());
                for (y, (a, b)) in cov.rows.iter().zip(&full.rows).enumerate() {
                    let key = |c: &CoveredCell| (c.x, c.ids, c.eps.map(f32::to_bits));
                    let (ka, kb): (Vec<_>, Vec<_>) =
                        (a.iter().map(key).collect(), b.iter().map(key).collect());
                    assert_eq!(ka, kb, "{method:?} step {step} row {y}");
                }
                assert_eq!(cov.overfull_cells, full.overfull_cells, "step {step}");
                overfull_seen += full.overfull_cells;
                for (d, &rock) in discs.iter_mut().zip(&fixed) {
                    if rock {
                        continue;
                    }
                    d.pos[0] = (d.pos[0] + 0.2 * (lcg(&mut seed) - 0.5)).rem_euclid(nx as f64);
                    d.pos[1] =
                        (d.pos[1] + 0.2 * (lcg(&mut seed) - 0.5)).clamp(1.0, ny as f64 - 1.0);
                }
                if step == 500 {
                    // A restore: every disc may have changed.
                    inc.rebuild(&discs, &geo, &mut cov);
                } else {
                    inc.update(&discs, &geo, &mut cov);
                }
            }
            // The packing did exercise the three-disc rule.
            assert!(overfull_seen > 0, "{method:?}: no cell under three discs");
        }
    }
}
