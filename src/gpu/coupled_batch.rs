//! Design and host-side layout of the batched coupled kernels (issue 9, item 3): the K cases
//! of a coupled ensemble (`super::coupled_ensemble`) in one set of buffers with a per-case
//! parameter table, so one dispatch per kernel per step serves all K. Not wired yet: the
//! ensemble still runs each case's own `GpuSolver`; this module holds the layout the batched
//! kernels will index ([`BatchLayout`]) and is checked against the single runs' layout
//! (`super::imb::regions`) by tests/gpu_ensemble.rs.
//!
//! # Buffers (one of each for all K cases)
//! * Populations, solid fractions, per-case `Params`: as the fluid-only ensemble
//!   (`super::ensemble`, shaders/collide_stream_batch.wgsl): `[half][case][i % 3][y][x]`, and
//!   case c's cells at `c · cells ..` of every per-cell array (`solid_base` of the batch kernel).
//! * Entries (`entries`, `entry_disc`, `entry_force`): ordered by pass, then by case — all
//!   cases' rock regions, then all cases' obstacle entries, then all cases' moving regions —
//!   so each rasterisation pass of `cover.wgsl` (rocks once, obstacles once, moving discs every
//!   step) is one contiguous range over all K and stays one dispatch with `[first, first +
//!   count)` as today. Within a case, its regions keep the single run's order and sizes
//!   (`regions`), only shifted ([`CaseCover::global_entry`]).
//! * Disc table (`disc_static`): the cases' tables concatenated, global disc g =
//!   `disc_base_c` plus the local k, each `offset` the global entry of the region.
//!   `entry_disc` holds g (for an obstacle entry, which has no region, the host writes
//!   `disc_base_c`: only its case is looked up), but `Entry.disc` keeps the local k (the
//!   pseudo disc `n_c` for obstacle entries) and `Entry.cell` the case's own cell index, so
//!   the slot order (`before_by_disc`) and the covered collision's arithmetic are the single
//!   run's, and each case's coverage reads back as its single run's.
//! * Disc states (`disc_state`): per case `n_c` records plus the obstacles' pseudo disc when
//!   the case has obstacles, at `record_base_c`; local disc k at `record_base_c + k` (the
//!   generated `disc_coord`/`offset_from` index through it). Forces (`disc_force`): by global
//!   disc, so the K cases' forces are one contiguous copy to the staging buffer (`force_at`
//!   of the ensemble becomes `12 · disc_base_c`).
//! * Per-cell lists (`cell_count` 2 per cell, `cell_slots` MAX_SLOTS per cell): case c at
//!   `c · cells` (= `solid_base`). Covered-cell lists (`covered_cells`): case c's block at
//!   `list_base_c`, its single-run length (its entry count), the moving list at
//!   `list_base_c + moving_list_c` (the single run's F). List lengths (`list_count`): 4 per
//!   case (rocks, moving, F, 0).
//!
//! # Case index in the kernels
//! The static per-case table ([`CaseCover`], a storage array written once) and a per-disc
//! case index (`disc_case`): the rasteriser's threads run over a flat entry range and find
//! their case through `disc_case[entry_disc[e]]`; the covered-cell collision runs with
//! workgroup z = case (its indirect arguments from one `args_main` thread: the largest case's
//! list, z = K); the force reduction is one thread per global disc (thread c < K empties case
//! c's moving list). Per submission, the collide–stream batch's `control` rows (step, phase)
//! say which cases step: a case that does not is left untouched by every batched kernel
//! (its counts would double if rasterised twice), and a spare word of its row carries the
//! single run's `live` flag (rasterised but unused: `clear_main` first). Each batch step is
//! one submission when discs move, so the rows are written once per submission. The WGSL is
//! the single-run source of `shadergen.rs` with index rewrites (as `BATCH_REWRITES` and
//! `solid[` → `solid[solid_base + ` do for `batch_collide_source`), never copied arithmetic,
//! so each case's numbers stay bitwise the single run's.
//!
//! # Steps
//! 1. This layout (done, tests/gpu_ensemble.rs `coupled_batch_layout`).
//! 2. Batched rasteriser (cover.wgsl rewritten through the table; check: each case's
//!    `download_coverage` equals its single run's, bitwise).
//! 3. Batched covered-cell collision and force reduction.
//! 4. Batched collide–stream with discs (`is_covered` through `solid_base`).
//! 5. The coupled ensemble switched to them (tests (a)–(d) and the transfer counters).

use super::imb::{regions_of, EntryLayout};

/// One case's row of the per-case table, as the batched kernels will read it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct CaseCover {
    /// First global disc of the case (`disc_static`, `disc_force`).
    pub disc_base: u32,
    /// First record of the case in `disc_state`.
    pub record_base: u32,
    /// First cell of the case in the per-cell arrays (case · cells).
    pub cell_base: u32,
    /// First element of the case's covered-cell block.
    pub list_base: u32,
    /// Offset of the moving list in that block (the single run's F).
    pub moving_list: u32,
    /// Global first entry of the case's rock regions, obstacle entries and moving regions.
    pub rocks_at: u32,
    pub statics_at: u32,
    pub moving_at: u32,
}

/// One case's discs as the layout needs them.
pub struct CaseDiscs<'a> {
    pub radii: &'a [f64],
    pub fixed: &'a [bool],
    /// Obstacle (static) entries.
    pub n_static: u64,
}

/// Where the K cases' entries, discs, records and lists lie in the shared buffers.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BatchLayout {
    pub cases: Vec<CaseCover>,
    /// Per global disc: radius hi, lo, global region offset, side (the `DiscStatic` rows).
    pub discs: Vec<[u32; 4]>,
    /// Per global disc: its case.
    pub disc_case: Vec<u32>,
    /// Global entry ranges of the three passes: rocks [0, rocks), obstacles [rocks, statics),
    /// moving discs [statics, total).
    pub rocks: u64,
    pub statics: u64,
    pub total: u64,
    /// `disc_state` records and covered-cell list elements of all cases.
    pub records: u64,
    pub list_len: u64,
}

impl BatchLayout {
    /// The layout of `cases`, each on `cells` cells.
    pub fn new(cases: &[CaseDiscs], cells: u64) -> Self {
        let singles: Vec<_> = cases
            .iter()
            .map(|c| regions_of(c.radii, c.fixed, c.n_static))
            .collect();
        let at: Vec<EntryLayout> = singles.iter().map(|s| s.1).collect();
        let rocks: u64 = at.iter().map(|a| a.rocks).sum();
        let statics = rocks + at.iter().map(|a| a.statics - a.rocks).sum::<u64>();
        let mut out = Self {
            cases: Vec::with_capacity(cases.len()),
            discs: Vec::new(),
            disc_case: Vec::new(),
            rocks,
            statics,
            total: statics + at.iter().map(|a| a.total - a.statics).sum::<u64>(),
            records: 0,
            list_len: 0,
        };
        let (mut r, mut s, mut m) = (0u64, rocks, statics);
        for (c, ((table, a), case)) in singles.iter().zip(cases).enumerate() {
            let row = CaseCover {
                disc_base: out.discs.len() as u32,
                record_base: out.records as u32,
                cell_base: (c as u64 * cells) as u32,
                list_base: out.list_len as u32,
                moving_list: a.statics as u32,
                rocks_at: r as u32,
                statics_at: s as u32,
                moving_at: m as u32,
            };
            for d in table {
                out.discs
                    .push([d[0], d[1], row.global_entry(*a, d[2]), d[3]]);
                out.disc_case.push(c as u32);
            }
            out.records += case.radii.len() as u64 + u64::from(case.n_static > 0);
            out.list_len += a.total;
            r += a.rocks;
            s += a.statics - a.rocks;
            m += a.total - a.statics;
            out.cases.push(row);
        }
        out
    }
}

impl CaseCover {
    /// The global entry of a case's local entry `e` (single-run layout `a`).
    pub fn global_entry(&self, a: EntryLayout, e: u32) -> u32 {
        let e = e as u64;
        let g = if e < a.rocks {
            self.rocks_at as u64 + e
        } else if e < a.statics {
            self.statics_at as u64 + e - a.rocks
        } else {
            self.moving_at as u64 + e - a.statics
        };
        g as u32
    }
}
