//! Where K cases' discs, covered-cell entries, disc records and lists lie in the shared
//! device buffers (the rasteriser's, shaders/cover.wgsl, and the covered cells', shaders/
//! immersed.wgsl). A single run is K = 1.
//!
//! Disc k of a case owns a fixed region of `side_k²` entries (its bounding box, side from its
//! radius), the rocks' regions first; so the regions never move and every kernel indexes them
//! directly. Each cell lists up to `MAX_SLOTS` entries (`cell_count`, `cell_slots`), and the
//! covered cells are listed for `covered_main`. The rocks are rasterised once.
//!
//! # Buffers (one of each for all K cases)
//! * Entries (`entries`, `entry_disc`, `entry_force`): ordered by pass, then by case — all
//!   cases' rock regions, then all cases' obstacle entries, then all cases' moving regions —
//!   so each rasterisation pass (rocks once, obstacles once, moving discs every step) is one
//!   contiguous range over all K and one dispatch. Within a case, its regions keep its own
//!   order and sizes (`regions`), only shifted ([`CaseCover::global_entry`]).
//! * Disc table (`disc_static`): the cases' tables concatenated, global disc g =
//!   `disc_base_c` plus the local k, each `offset` the global entry of the region.
//!   `entry_disc` holds g (for an obstacle entry, which has no region, `disc_base_c`), but
//!   `Entry.disc` keeps the local k (the pseudo disc `n_c` for obstacle entries) and
//!   `Entry.cell` the case's own cell index, so the slot order (`before_by_disc`) and the
//!   covered collision's arithmetic do not depend on the case's batch-mates.
//! * Disc states (`disc_state`): per case `n_c` records plus the obstacles' pseudo disc when
//!   the case has obstacles, at `record_base_c`. Forces (`disc_force`): by global disc, so the
//!   K cases' forces are one contiguous copy.
//! * Per-cell lists (`cell_count` 2 per cell, `cell_slots` MAX_SLOTS per cell): case c at
//!   `c · cells` (= `solid_base`). Covered-cell lists (`covered_cells`): case c's block at
//!   `list_base_c`, its moving list at `list_base_c + moving_list_c`. List lengths
//!   (`list_count`): 4 per case (rocks, moving, moving-list offset, 0).

use super::shadergen::{DISC_STATE, MAX_SLOTS};
use crate::coupling::Changed;
use crate::fluid::imb::{Coverage, CoveredCell, DiscState, NO_PARTICLE};

/// A disc's static record as the shaders read it.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct DiscStatic {
    r_hi: f32,
    r_lo: f32,
    offset: u32,
    side: u32,
}

/// Bytes per entry (cell, disc, ε, rx, ry).
pub(crate) const ENTRY_BYTES: u64 = 20;
/// Bytes per disc of its state (x_hi, x_lo, y_hi, y_lo, vx, vy, ω).
pub const DISC_STATE_BYTES: u64 = 4 * DISC_STATE as u64;
/// Bytes per disc of the force read-back (fx, fy, torque).
pub const FORCE_BYTES: u64 = 12;

/// Side of a disc's region, from the CPU's first cell x0 = ⌊x − R − 1⌋. A cell has ε > 0 only
/// when its centre is within R + 1/√2 of the disc's along each axis, i.e. xi in
/// (x − R − 1.21, x + R + 0.21): at most ⌈2R + 2.21⌉ cells from x0. One more absorbs an f32
/// rounding of x0.
pub fn region_side(radius: f64) -> u32 {
    (2.0 * radius + 1.5 + std::f64::consts::FRAC_1_SQRT_2).ceil() as u32 + 1
}

/// f32 hi + lo parts of a value (hi + lo carries about 48 bits).
fn split(v: f64) -> [f32; 2] {
    let hi = v as f32;
    [hi, (v - hi as f64) as f32]
}

/// A disc's device state (x_hi, x_lo, y_hi, y_lo, vx, vy, ω).
pub(crate) fn disc_record(d: &DiscState) -> [f32; DISC_STATE as usize] {
    let [xh, xl] = split(d.pos[0]);
    let [yh, yl] = split(d.pos[1]);
    let v = [d.vel[0] as f32, d.vel[1] as f32, d.omega as f32];
    [xh, xl, yh, yl, v[0], v[1], v[2]]
}

/// Where the entries lie: the rocks' regions [0, rocks), the immersed obstacles' static
/// entries [rocks, statics), the moving discs' regions [statics, total).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EntryLayout {
    pub rocks: u64,
    pub statics: u64,
    pub total: u64,
}

/// The static disc table: each disc's region, the rocks' first, then `n_static` entries of
/// the immersed obstacles, then the moving discs'.
fn regions(radii: &[f64], fixed: &[bool], n_static: u64) -> (Vec<DiscStatic>, EntryLayout) {
    let mut table: Vec<DiscStatic> = radii
        .iter()
        .map(|&r| {
            let [r_hi, r_lo] = split(r);
            DiscStatic {
                r_hi,
                r_lo,
                offset: 0,
                side: region_side(r),
            }
        })
        .collect();
    let mut offset = 0u64;
    let mut rocks = 0;
    let mut statics = 0;
    for pass_fixed in [true, false] {
        for (d, _) in table
            .iter_mut()
            .zip(fixed)
            .filter(|(_, &f)| f == pass_fixed)
        {
            d.offset = offset as u32;
            offset += d.side as u64 * d.side as u64;
        }
        if pass_fixed {
            rocks = offset;
            offset += n_static;
            statics = offset;
        }
    }
    let layout = EntryLayout {
        rocks,
        statics,
        total: offset,
    };
    (table, layout)
}

/// [`regions`] as the raw rows of `disc_static` (radius hi and lo as f32 bits, offset, side),
/// for the batched layout ([`BatchLayout`]) and its checks.
pub fn regions_of(radii: &[f64], fixed: &[bool], n_static: u64) -> (Vec<[u32; 4]>, EntryLayout) {
    let (table, at) = regions(radii, fixed, n_static);
    let rows = table
        .iter()
        .map(|d| [d.r_hi.to_bits(), d.r_lo.to_bits(), d.offset, d.side])
        .collect();
    (rows, at)
}

/// Bytes of one case's immersed-boundary buffers for discs of `radii` and `n_static` obstacle
/// cells on `cells` cells (a batch of one): the sizes `super::cover` and `super::step`
/// allocate (each at least 16 B) — entries, their discs and forces, the per-cell counts and
/// slots, the covered-cell list, its lengths, the dispatch arguments, the disc records, the
/// disc table, the case table, the discs' cases, the per-disc forces, their read-back and the
/// disc-state upload (every disc counted as moving) — for `rockflow check`'s estimate.
pub fn device_bytes(radii: &[f64], n_static: u64, cells: u64) -> u64 {
    let n_discs = radii.len() as u64;
    let records = n_discs + u64::from(n_static > 0);
    let n_entries = n_static
        + radii
            .iter()
            .map(|&r| (region_side(r) as u64).pow(2))
            .sum::<u64>();
    [
        n_entries * ENTRY_BYTES,
        n_entries * 4,
        n_entries * 12,
        cells * 8,
        cells * 4 * MAX_SLOTS as u64,
        n_entries * 4,
        16,
        16,
        records * DISC_STATE_BYTES,
        n_discs * 16,
        32,
        n_discs * 4,
        n_discs * FORCE_BYTES,
        n_discs * FORCE_BYTES,
        n_discs * DISC_STATE_BYTES,
    ]
    .iter()
    .map(|&b| b.max(16))
    .sum::<u64>()
}

/// The device records of `discs` that `changed` names (every disc, or the `moving` runs), as
/// (byte offset from the first disc's record, bytes): one run each.
pub(crate) fn changed_records(
    discs: &[DiscState],
    moving: &[(usize, usize)],
    changed: Changed,
) -> Vec<(u64, Vec<u8>)> {
    let all = [(0, discs.len())];
    let runs: &[(usize, usize)] = match changed {
        Changed::All => &all,
        Changed::Moving => moving,
    };
    runs.iter()
        .map(|&(a, b)| {
            let data: Vec<[f32; DISC_STATE as usize]> =
                discs[a..b].iter().map(disc_record).collect();
            let raw: &[u8] = bytemuck::cast_slice(&data);
            (a as u64 * DISC_STATE_BYTES, raw.to_vec())
        })
        .collect()
}

/// [start, end) runs of the discs that are not fixed.
pub(crate) fn moving_runs(fixed: &[bool]) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (k, _) in fixed.iter().enumerate().filter(|(_, &f)| !f) {
        match runs.last_mut() {
            Some(run) if run.1 == k => run.1 = k + 1,
            _ => runs.push((k, k + 1)),
        }
    }
    runs
}

/// The covered cells from the raw buffers (`entries`, `cell_count`, `cell_slots` as
/// bytes), in the CPU's form: per row, each covered cell's two slots chosen by the CPU's
/// rule (by disc index; with three or more discs the two largest ε).
pub fn coverage_from(entries: &[u8], counts: &[u8], slots: &[u8], nx: usize) -> Coverage {
    let entries: Vec<[u32; 5]> = bytemuck::pod_collect_to_vec(entries);
    let counts: Vec<u32> = bytemuck::pod_collect_to_vec(counts);
    let slots: Vec<u32> = bytemuck::pod_collect_to_vec(slots);
    let ny = counts.len() / 2 / nx;
    let mut cov = Coverage {
        rows: vec![Vec::new(); ny],
        overfull_cells: 0,
    };
    let m = MAX_SLOTS as usize;
    for cell in 0..nx * ny {
        let n = ((counts[2 * cell] + counts[2 * cell + 1]) as usize).min(m);
        if n == 0 {
            continue;
        }
        let mut listed: Vec<(u32, f32)> = slots[cell * m..cell * m + n]
            .iter()
            .map(|&e| {
                let en = entries[e as usize];
                (en[1], f32::from_bits(en[2]))
            })
            .collect();
        listed.sort_by_key(|l| l.0);
        if n > 2 {
            cov.overfull_cells += 1;
            listed.sort_by(|a, b| b.1.total_cmp(&a.1));
        }
        let mut c = CoveredCell {
            x: (cell % nx) as u32,
            ids: [NO_PARTICLE; 2],
            eps: [0.0; 2],
            force: [[0.0; 3]; 2],
        };
        for (s, l) in listed.iter().take(2).enumerate() {
            c.ids[s] = l.0;
            c.eps[s] = l.1;
        }
        cov.rows[cell / nx].push(c);
    }
    cov
}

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

impl BatchLayout {
    /// The global discs of case `c`.
    pub fn disc_range(&self, c: usize) -> std::ops::Range<usize> {
        let end = self
            .cases
            .get(c + 1)
            .map_or(self.discs.len(), |n| n.disc_base as usize);
        self.cases[c].disc_base as usize..end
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

/// How many of `radii` (cells) the device's buffers can hold on a grid of `cells`: the
/// entries of every disc's region (side² each) must fit one storage binding, and so must the
/// per-cell lists. Returns the count that fits and the first limit hit, if any.
pub fn particle_capacity(
    radii: &[f64],
    static_entries: usize,
    cells: usize,
    limits: &wgpu::Limits,
) -> (usize, Option<String>) {
    let binding = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    if cells as u64 * 4 * MAX_SLOTS as u64 > binding {
        return (
            0,
            Some(format!(
                "covered-cell lists of {cells} cells exceed the {binding}-byte binding limit"
            )),
        );
    }
    // The immersed obstacles' static entries share the entry buffer.
    let mut entries = static_entries as u64;
    if entries * ENTRY_BYTES > binding {
        return (
            0,
            Some(format!(
                "{entries} immersed obstacle cells exceed the {binding}-byte entry limit"
            )),
        );
    }
    for (k, &r) in radii.iter().enumerate() {
        if (k as u64 + 1) * DISC_STATE_BYTES > binding {
            return (k, Some(format!("disc buffer limit {binding} bytes")));
        }
        let side = region_side(r) as u64;
        entries += side * side;
        if entries * ENTRY_BYTES > binding {
            return (k, Some(format!("covered-cell entry limit {binding} bytes")));
        }
    }
    (radii.len(), None)
}

#[cfg(test)]
mod capacity_tests {
    use super::*;

    #[test]
    fn region_holds_every_cell_with_solid_fraction() {
        // Every cell the CPU gives ε > 0 lies in the region from x0 = ⌊x − R − 1⌋, with a
        // cell to spare (the f32 rounding of x0): checked cell by cell with the CPU's ε.
        use crate::case::SolidFractionMethod;
        use crate::fluid::imb::solid_fraction;
        for r in [0.5, 2.0, 2.5, 4.3, 6.0, 20.0] {
            let side = region_side(r) as i64;
            for k in 0..300 {
                let x = 10.0 + k as f64 * 0.01371;
                let x0 = (x - r - 1.0).floor() as i64;
                for xi in x0 - 3..x0 + side + 3 {
                    let dx = xi as f64 + 0.5 - x;
                    for m in [SolidFractionMethod::Sampled, SolidFractionMethod::Linear] {
                        if solid_fraction(dx, 0.0, r, m, 8) > 0.0 {
                            assert!(
                                (x0..x0 + side - 1).contains(&xi),
                                "R = {r}, x = {x}: cell {xi} outside {x0} + {side}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn rocks_regions_come_first() {
        let (table, at) = regions(&[2.0, 10.0, 2.0], &[false, true, false], 0);
        // Sides 8, 24, 8: the rock's 576 entries first, then the moving discs' 64 each.
        assert_eq!((at.rocks, at.statics, at.total), (576, 576, 576 + 2 * 64));
        assert_eq!(
            table.iter().map(|d| d.offset).collect::<Vec<_>>(),
            [576, 0, 640]
        );
        // 100 obstacle entries go between the rocks' regions and the moving discs'.
        let (table, at) = regions(&[2.0, 10.0, 2.0], &[false, true, false], 100);
        assert_eq!((at.rocks, at.statics, at.total), (576, 676, 676 + 2 * 64));
        assert_eq!(
            table.iter().map(|d| d.offset).collect::<Vec<_>>(),
            [676, 0, 740]
        );
    }

    #[test]
    fn capacity_names_the_first_disc_that_does_not_fit() {
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: 1 << 16,
            max_buffer_size: 1 << 20,
            ..wgpu::Limits::default()
        };
        // A disc of R = 2 owns a region of side ⌈6.21⌉ + 1 = 8: 64 entries of 20 bytes;
        // 65 536 bytes hold 51 such regions (3 264 entries), not 52.
        let radii = vec![2.0; 100];
        let (fits, why) = particle_capacity(&radii, 0, 1000, &limits);
        assert_eq!(fits, 51);
        assert!(why.unwrap().contains("entry limit"));
        let (fits, why) = particle_capacity(&radii[..30], 0, 1000, &limits);
        assert_eq!((fits, why), (30, None));
        // The cell slots (16 bytes a cell) of an 8 192-cell grid exceed 65 536 bytes.
        let (fits, why) = particle_capacity(&radii[..1], 0, 8192, &limits);
        assert_eq!(fits, 0);
        assert!(why.unwrap().contains("covered-cell lists"));
    }
}
