//! The covered cells kept up to date incrementally (issue 10 item 2).
//!
//! A full rebuild (`imb::rasterize`) evaluates every disc's solid fractions each step. Fixed
//! rocks never move, and in a rockfill they are most of the covered cells (the shipped single
//! channel: two rocks, about half of its 8 000 cells). So the fixed discs' cells are rasterised
//! once and cached per row, already ordered by (x, disc). A moving disc is rasterised again
//! only when it has moved from where it was last rasterised by its margin or more: the
//! distance within which no sub-cell point of the sampled ε crosses its rim
//! (`imb::MarginBound`), so every ε it gives stays bitwise the same. Only the rows
//! such a disc covered before or covers now are rebuilt, by dropping its old entries, adding
//! its new ones and merging the row's moving entries with the cached rocks'. A step in which no
//! disc moved by its margin leaves the covered cells as they are (their per-step forces are
//! overwritten by the next collision). With the linear ε any move changes the cut cells, so
//! every disc that moved is rasterised again.
//!
//! The result is exactly the full rebuild's: the same cells, the same slot order (ascending
//! disc index, then the two largest ε when three overlap), bitwise the same ε (the same
//! sub-cell counts per disc and cell). `tests::incremental_equals_full_rebuild` checks it
//! every step of 1 000 steps of packings moving fast and slowly.

use super::geometry::Geometry;
use super::imb::{
    bucket_discs, disc_cells_placed, merge_row_into, reach_span, sort_by_cell, wrap_index,
    CellEntry, Coverage, CoveredCell, DiscState, DISCS_PER_TASK, PARALLEL_DISCS,
};
use crate::case::SolidFractionMethod;
use rayon::prelude::*;

/// Slack of the margin test, in cells: far above the round-off of a sub-cell point's distance
/// to a disc centre (about 1e-12 cells on grids of 10⁴ cells), far below the margins that let
/// a disc be skipped (the nearest point of a disc of R = 2 lies typically 2.5e-3 cells from its
/// rim).
pub(crate) const MOVE_SLACK: f64 = 1e-6;

/// Where a moving disc was last rasterised, and how far it may move from there with every
/// cell's ε unchanged.
#[derive(Clone, Copy, Debug)]
struct Placement {
    pos: [f64; 2],
    radius: f64,
    /// 0 when the disc was rasterised without its margin.
    margin: f64,
    /// The margin last computed for this disc (0 before any).
    last_margin: f64,
    /// Updates this placement has held.
    held: u32,
    /// Rasterisations in a row without the margin.
    without: u32,
}

/// A disc rasterised this many times in a row without its margin gets it again (its last
/// margin may have been an unlucky small one).
const RETRY_MARGIN_AFTER: u32 = 8;

impl Placement {
    /// Whether the margin is worth computing when the disc at `d` is rasterised again: its
    /// move per update since this placement is below half the margin last computed for it.
    /// A faster disc would seldom stay within its next margin (margins of discs of R = 2–4
    /// are typically 1e-3 to 3e-3 cell; the shipped single channel's discs move 3.6e-3 cell
    /// per step on average, the coupled bench's 5e-5). Measured on the single channel's disc
    /// states of 1 500 steps replayed in one process, against the previous incremental
    /// coverage (every moving disc rasterised each step): computing every margin cost 1.15×
    /// its time, computing them only below half the last 1.10×, as computing none did (the
    /// rest is the dropping of old entries and the dirty rows).
    fn margin_worth_computing(&self, d: &DiscState) -> bool {
        let (ex, ey) = (d.pos[0] - self.pos[0], d.pos[1] - self.pos[1]);
        let per_update = (ex * ex + ey * ey).sqrt() / (self.held + 1) as f64;
        per_update < 0.5 * self.last_margin || self.without >= RETRY_MARGIN_AFTER
    }

    /// Whether disc state `d` gives every cell the ε it gave at this placement.
    fn still_holds(&self, d: &DiscState) -> bool {
        if d.radius.to_bits() != self.radius.to_bits() {
            return false;
        }
        if d.pos[0].to_bits() == self.pos[0].to_bits()
            && d.pos[1].to_bits() == self.pos[1].to_bits()
        {
            return true;
        }
        let allowed = self.margin - MOVE_SLACK;
        let (ex, ey) = (d.pos[0] - self.pos[0], d.pos[1] - self.pos[1]);
        // NaN fails: rasterised again. A wrap across a periodic seam is a long move.
        allowed > 0.0 && ex * ex + ey * ey < allowed * allowed
    }
}

/// One task's rasterised discs: their (row, entry) pairs and margins, in disc order.
type TaskCells = (Vec<(usize, CellEntry)>, Vec<f64>);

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
    /// The moving discs' entries of each row, at their placements.
    moving_rows: Vec<Vec<CellEntry>>,
    /// Each moving disc's placement (`moving[m]`'s at m); None before the first rasterisation.
    placed: Vec<Option<Placement>>,
    /// Moving discs (positions m in `moving`, ascending) rasterised again by this update,
    /// and whether with their margins.
    changed: Vec<(usize, bool)>,
    /// By disc index: in `changed` (scratch, all false between updates).
    is_changed: Vec<bool>,
    /// Rows to rebuild (scratch, all false between updates).
    dirty: Vec<bool>,
    /// Cells of each row overlapped by three or more discs.
    row_overfull: Vec<usize>,
    /// Merge scratch.
    merged: Vec<Vec<CellEntry>>,
    /// Per task of the parallel rasterisation: its discs' (row, entry) and margins (reused).
    task_out: Vec<TaskCells>,
    /// Moving discs rasterised so far by `update` and `rebuild`.
    rasterised: u64,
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
            placed: Vec::new(),
            changed: Vec::new(),
            is_changed: vec![false; fixed.len()],
            dirty: Vec::new(),
            row_overfull: Vec::new(),
            merged: Vec::new(),
            task_out: Vec::new(),
            rasterised: 0,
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

    /// Moving discs rasterised so far (a disc whose cells could not change is not).
    pub fn rasterised_discs(&self) -> u64 {
        self.rasterised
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
        self.placed = vec![None; self.moving.len()];
        self.dirty = vec![true; ny];
        self.row_overfull = vec![0; ny];
        self.merged = vec![Vec::new(); ny];
        cov.rows.resize_with(ny, Vec::new);
        self.update(discs, geo, cov);
    }

    /// Brings the moving discs' cells to their new states (after a DEM step); the fixed discs
    /// have not moved.
    pub fn update(&mut self, discs: &[DiscState], geo: &Geometry, cov: &mut Coverage) {
        debug_assert_eq!(self.fixed_rows.len(), geo.ny, "rebuild before update");
        self.find_changed(discs);
        if self.changed.is_empty() && !self.dirty.contains(&true) {
            return; // Every ε as it was.
        }
        self.drop_changed_entries(geo);
        self.rasterise_changed(discs, geo);
        self.merge_dirty_rows(cov);
        for &(m, _) in &self.changed {
            self.is_changed[self.moving[m]] = false;
        }
        self.dirty.fill(false);
    }

    /// Lists the moving discs whose cells may have changed since their placement.
    fn find_changed(&mut self, discs: &[DiscState]) {
        self.changed.clear();
        for (m, (&k, placed)) in self.moving.iter().zip(&mut self.placed).enumerate() {
            let d = &discs[k];
            let with_margin = match placed {
                Some(p) if p.still_holds(d) => {
                    p.held += 1;
                    continue;
                }
                Some(p) => p.margin_worth_computing(d),
                None => true,
            };
            self.changed.push((m, with_margin));
            self.is_changed[k] = true;
        }
    }

    /// Marks the rows the changed discs covered at their placements and drops their entries
    /// there.
    fn drop_changed_entries(&mut self, geo: &Geometry) {
        for &(m, _) in &self.changed {
            let Some(p) = self.placed[m] else { continue };
            let was = DiscState {
                pos: p.pos,
                radius: p.radius,
                ..Default::default()
            };
            let [_, (y0, y1)] = reach_span(&was);
            for yi in y0..=y1 {
                if let Some(y) = wrap_index(yi, geo.ny as i64, geo.boundary_y) {
                    self.dirty[y] = true;
                }
            }
        }
        let is_changed = &self.is_changed;
        for (row, _) in self
            .moving_rows
            .iter_mut()
            .zip(&self.dirty)
            .filter(|(_, &d)| d)
        {
            row.retain(|e| !is_changed[e.1 as usize]);
        }
    }

    /// Rasterises the changed discs at their new states: their entries into the rows (marked
    /// dirty) and their new placements.
    fn rasterise_changed(&mut self, discs: &[DiscState], geo: &Geometry) {
        let (method, samples, moving) = (self.method, self.samples, &self.moving);
        let place = |was: Option<Placement>, k: usize, with_margin: bool, margin: f64| {
            let (last, without) = was.map_or((0.0, 0), |p| (p.last_margin, p.without));
            Some(Placement {
                pos: discs[k].pos,
                radius: discs[k].radius,
                margin,
                last_margin: if with_margin { margin } else { last },
                held: 0,
                without: if with_margin { 0 } else { without + 1 },
            })
        };
        self.rasterised += self.changed.len() as u64;
        if self.changed.len() < PARALLEL_DISCS {
            // Few discs: threads would cost more than they save.
            for &(m, with_margin) in &self.changed {
                let k = moving[m];
                let (rows, dirty) = (&mut self.moving_rows, &mut self.dirty);
                let sink = |y: usize, e| {
                    rows[y].push(e);
                    dirty[y] = true;
                };
                let margin =
                    disc_cells_placed(k, &discs[k], geo, method, samples, with_margin, sink);
                self.placed[m] = place(self.placed[m], k, with_margin, margin);
            }
            return;
        }
        let tasks = self.changed.len().div_ceil(DISCS_PER_TASK);
        self.task_out.resize_with(tasks, Default::default);
        self.changed
            .par_chunks(DISCS_PER_TASK)
            .zip(self.task_out.par_iter_mut())
            .for_each(|(ms, (cells, margins))| {
                cells.clear();
                margins.clear();
                for &(m, with_margin) in ms {
                    let k = moving[m];
                    let sink = |y, e| cells.push((y, e));
                    let d = &discs[k];
                    margins.push(disc_cells_placed(
                        k,
                        d,
                        geo,
                        method,
                        samples,
                        with_margin,
                        sink,
                    ));
                }
            });
        for (ms, (cells, margins)) in self.changed.chunks(DISCS_PER_TASK).zip(&self.task_out) {
            for &(y, e) in cells {
                self.moving_rows[y].push(e);
                self.dirty[y] = true;
            }
            for (&(m, with_margin), &margin) in ms.iter().zip(margins) {
                self.placed[m] = place(self.placed[m], moving[m], with_margin, margin);
            }
        }
    }

    /// Rebuilds the covered cells of the dirty rows from their moving and cached entries.
    fn merge_dirty_rows(&mut self, cov: &mut Coverage) {
        let (fixed_rows, dirty) = (&self.fixed_rows, &self.dirty);
        let rebuild_row = |y: usize,
                           moving: &mut Vec<CellEntry>,
                           merged: &mut Vec<CellEntry>,
                           row: &mut Vec<CoveredCell>,
                           overfull: &mut usize| {
            if !dirty[y] {
                return;
            }
            sort_by_cell(moving);
            merge_ordered(&fixed_rows[y], moving, merged);
            *overfull = merge_row_into(merged, row);
        };
        if self.changed.len() >= PARALLEL_DISCS {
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
    /// rocks, walls and a solid block; and the same packing creeping by up to 1e-4 cell per
    /// step with every fifth disc at rest, so that most discs stay within their margins), in
    /// both ε methods: the incremental coverage equals the full rebuild exactly — cells,
    /// slots, ε bit for bit and the overfull count.
    #[test]
    fn incremental_equals_full_rebuild() {
        for (method, drift) in [
            (SolidFractionMethod::Sampled, 0.2),
            (SolidFractionMethod::Linear, 0.2),
            (SolidFractionMethod::Sampled, 2e-4),
            (SolidFractionMethod::Linear, 2e-4),
        ] {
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
                for (k, (d, &rock)) in discs.iter_mut().zip(&fixed).enumerate() {
                    if rock || (drift < 0.1 && k % 5 == 0) {
                        continue;
                    }
                    d.pos[0] = (d.pos[0] + drift * (lcg(&mut seed) - 0.5)).rem_euclid(nx as f64);
                    d.pos[1] =
                        (d.pos[1] + drift * (lcg(&mut seed) - 0.5)).clamp(1.0, ny as f64 - 1.0);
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
            // The creeping packing skipped discs: the 7 at rest of its 30 (both methods) and
            // those within their margins (sampled).
            let every = 30 * 1001; // the first rebuild, 999 updates and a restore
            let done = inc.rasterised_discs() as usize;
            eprintln!("{method:?} {drift}: {done} of {every} disc steps");
            let bound = match (drift < 0.1, method) {
                (false, _) => every,
                (true, SolidFractionMethod::Linear) => 23 * 1001 + 2 * 7,
                (true, SolidFractionMethod::Sampled) => every / 10,
            };
            assert!(
                done <= bound,
                "{method:?} {drift}: {done} of {every} disc steps"
            );
        }
    }
}
