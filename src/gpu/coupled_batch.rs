//! Design and host-side layout of the batched coupled kernels (issue 9, item 3): the K cases
//! of a coupled ensemble (`super::coupled_ensemble`) in one set of buffers with a per-case
//! parameter table, so one dispatch per kernel per step serves all K. This module holds the
//! layout the batched
//! kernels index ([`BatchLayout`], checked against the single runs' `super::imb::regions` by
//! tests/gpu_ensemble.rs) and the batched rasteriser ([`BatchCover`]);
//! `super::coupled_batch_step` the batched step over them.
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
//! 2. Batched rasteriser (done: [`BatchCover`], cover.wgsl rewritten through the table by
//!    `shadergen::batch_cover_source`; `batched_rasteriser_equals_single_runs` checks each
//!    case's coverage against its own solver's, bitwise, also after one case moves alone).
//! 3. Batched covered-cell collision and force reduction (done: `covered_main` of
//!    collide_stream.wgsl entered per case, workgroup z = case, through
//!    `shadergen::COVERED_BATCH_REWRITES`; reduce_forces.wgsl over the global discs with the
//!    moving-list reset per stepping case, `batch_reduce_source`).
//! 4. Batched collide–stream with discs (done: `main` of collide_stream.wgsl entered per case,
//!    `is_covered` through `solid_base`). Steps 3–4 run as `super::coupled_batch_step::
//!    BatchStep`; `batched_coupled_step_equals_single_runs` checks each case's populations and
//!    forces against its own solver's over four steps, bitwise, one case sitting one out.
//! 5. The coupled ensemble switched to them (done: `super::coupled_ensemble` holds one
//!    `BatchStep`; its tests in tests/gpu_ensemble.rs — batched equals single runs bitwise,
//!    an unstable case stops alone, the sweep with `--batch 3` writes the `--batch 1` files
//!    byte for byte, the transfer counters and 5 dispatches per batch step for K = 1 and 3).
//!
//! The batched rasteriser binds 14 storage buffers and a uniform, and so does the batched
//! `covered_main` (populations 3, solid, parameters, control; the coupling's 7 and the case
//! table): the context asks for the adapter's limits (lavapipe and Vulkan GPUs allow far more;
//! WebGPU's default is 8).

use super::context::GpuContext;
use super::imb::{
    changed_records, disc_record, dispatch_size, group, moving_runs, numbered, regions_of, storage,
    EntryLayout, DISC_STATE_BYTES, ENTRY_BYTES,
};
use super::shadergen::{self, CoverVariant, MAX_SLOTS};
use super::GpuError;
use crate::coupling::{Changed, ParticleSystem};
use crate::fluid::imb::{Coverage, DiscState};
use crate::scene::Scene;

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

/// Bindings of the batched rasteriser: cover.wgsl's 0–11, then the case table, the discs'
/// cases and the control rows (read-only storage).
fn batch_cover_layout(dev: &wgpu::Device) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = (0..15)
        .map(|binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: if binding == 10 {
                    wgpu::BufferBindingType::Uniform
                } else {
                    wgpu::BufferBindingType::Storage {
                        read_only: (7..10).contains(&binding) || binding >= 12,
                    }
                },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("batch cover"),
        entries: &entries,
    })
}

/// The batched rasteriser's pipelines: init, clear, cover, args, static.
fn batch_cover_pipelines(
    dev: &wgpu::Device,
    v: &CoverVariant,
    layout: &wgpu::BindGroupLayout,
) -> [wgpu::ComputePipeline; 5] {
    crate::gpu::imb::rasteriser_pipelines(
        dev,
        "batch cover",
        &shadergen::batch_cover_source(v),
        layout,
    )
}

/// The batched rasteriser on a device (step 2; the coupled ensemble's): every case's
/// discs of `scenes` in one set of buffers, each pass one dispatch for all K.
pub struct BatchCover {
    layout: BatchLayout,
    nx: usize,
    cells: u64,
    pipes: [wgpu::ComputePipeline; 5],
    /// Bound for the rocks' pass, the obstacles' pass and the moving discs' pass.
    groups: [wgpu::BindGroup; 3],
    /// The shared buffers, indexed by [`buf`]: the batched step binds them too.
    bufs: [wgpu::Buffer; 14],
    max_dim: u32,
    /// Each case's runs of moving discs (`imb::moving_runs`).
    moving: Vec<Vec<(usize, usize)>>,
    /// Bytes written at set-up.
    setup_bytes: u64,
}

/// Indices of the batched rasteriser's buffers ([`batch_buffers`], binding order less the
/// per-pass uniform).
pub(super) mod buf {
    pub const ENTRIES: usize = 0;
    pub const ENTRY_FORCE: usize = 2;
    pub const CELL_COUNT: usize = 3;
    pub const CELL_SLOTS: usize = 4;
    pub const COVERED_CELLS: usize = 5;
    pub const LIST_COUNT: usize = 6;
    pub const DISC_STATE: usize = 7;
    pub const DISC_STATIC: usize = 8;
    pub const SOLID: usize = 9;
    pub const COVERED_ARGS: usize = 10;
    pub const CASE_COVER: usize = 11;
    pub const DISC_CASE: usize = 12;
    pub const CONTROL: usize = 13;
}

/// The batched rasteriser's device buffers, in binding order 0–9, 11–14 (10 is per pass).
fn batch_buffers(
    ctx: &GpuContext,
    l: &BatchLayout,
    cells: u64,
    solids: bool,
) -> [wgpu::Buffer; 14] {
    let dev = &ctx.device;
    let k = l.cases.len() as u64;
    let (none, read) = (wgpu::BufferUsages::empty(), wgpu::BufferUsages::COPY_SRC);
    let slots = MAX_SLOTS as u64;
    let n_discs = l.discs.len() as u64;
    [
        storage(dev, "batch entries", l.total * ENTRY_BYTES, read),
        storage(dev, "batch entry disc", l.total * 4, none),
        storage(dev, "batch entry force", l.total * 12, none),
        storage(dev, "batch cell count", k * cells * 8, read),
        storage(dev, "batch cell slots", k * cells * 4 * slots, read),
        storage(dev, "batch covered cells", l.list_len * 4, none),
        storage(dev, "batch covered lists", k * 16, read),
        storage(dev, "batch disc state", l.records * DISC_STATE_BYTES, none),
        storage(dev, "batch disc static", n_discs * 16, none),
        storage(
            dev,
            "batch solid",
            if solids { k * cells * 4 } else { 0 },
            none,
        ),
        storage(
            dev,
            "batch covered dispatch",
            16,
            wgpu::BufferUsages::INDIRECT,
        ),
        storage(dev, "batch case table", k * 32, none),
        storage(dev, "batch disc case", n_discs * 4, none),
        storage(dev, "batch control", k * 16, none),
    ]
}

/// Each scene's rasteriser radii and fixed flags (as `super::solver` gives its coupling).
fn case_discs(scenes: &[&Scene]) -> Vec<(Vec<f64>, Vec<bool>)> {
    scenes
        .iter()
        .map(|s| {
            let p = &s.particles;
            let radii = p
                .iter()
                .map(|p| s.coupling.coverage_radius(p.radius, p.fixed))
                .collect();
            (radii, p.iter().map(|p| p.fixed).collect())
        })
        .collect()
}

/// Writes the static tables, the obstacles' entries, the list starts, the control rows (every
/// case steps) and every case's initial disc states; returns the bytes written.
fn upload(ctx: &GpuContext, l: &BatchLayout, scenes: &[&Scene], b: &[wgpu::Buffer; 14]) -> u64 {
    let q = &ctx.queue;
    let mut bytes = Vec::new();
    let mut write = |buf: &wgpu::Buffer, at: u64, raw: &[u8]| {
        q.write_buffer(buf, at, raw);
        bytes.push(raw.len() as u64);
    };
    write(&b[8], 0, bytemuck::cast_slice(&l.discs));
    write(&b[11], 0, bytemuck::cast_slice(&l.cases));
    write(&b[12], 0, bytemuck::cast_slice(&l.disc_case));
    let control: Vec<[u32; 4]> = l.cases.iter().map(|_| [1, 0, 0, 0]).collect();
    write(&b[13], 0, bytemuck::cast_slice(&control));
    let lists: Vec<[u32; 4]> = l.cases.iter().map(|c| [0, 0, c.moving_list, 0]).collect();
    write(&b[6], 0, bytemuck::cast_slice(&lists));
    let mut solid = Vec::new();
    for (s, row) in scenes.iter().zip(&l.cases) {
        let pseudo = s.particles.len() as u32;
        let raw: Vec<[u32; 5]> = s
            .obstacle_cells
            .iter()
            .map(|&(cell, eps)| [cell, pseudo, eps.to_bits(), 0, 0])
            .collect();
        let at = row.statics_at as u64;
        write(&b[0], at * ENTRY_BYTES, bytemuck::cast_slice(&raw));
        write(
            &b[1],
            at * 4,
            bytemuck::cast_slice(&vec![row.disc_base; raw.len()]),
        );
        let discs = ParticleSystem::from_scene(s).expect("discs").discs();
        let records: Vec<_> = discs.iter().map(disc_record).collect();
        let at = row.record_base as u64 * DISC_STATE_BYTES;
        write(&b[7], at, bytemuck::cast_slice(&records));
        solid.extend_from_slice(&s.geometry.solid_fraction);
    }
    if !solid.is_empty() {
        write(&b[9], 0, bytemuck::cast_slice(&solid));
    }
    bytes.iter().sum()
}

impl BatchCover {
    /// The rasteriser of `scenes` (coupled, one variant) with their initial disc states.
    pub fn new(ctx: &GpuContext, scenes: &[&Scene]) -> Self {
        let v = super::solver::cover_variant(ctx, scenes[0]);
        let cells = v.nx as u64 * v.ny as u64;
        let discs = case_discs(scenes);
        let cases: Vec<CaseDiscs> = discs
            .iter()
            .zip(scenes)
            .map(|((radii, fixed), s)| CaseDiscs {
                radii,
                fixed,
                n_static: s.obstacle_cells.len() as u64,
            })
            .collect();
        let l = BatchLayout::new(&cases, cells);
        let b = batch_buffers(ctx, &l, cells, v.solids);
        let setup_bytes = upload(ctx, &l, scenes, &b) + 3 * 16;
        let moving = discs.iter().map(|(_, f)| moving_runs(f)).collect();
        let dev = &ctx.device;
        let layout = batch_cover_layout(dev);
        let pipes = batch_cover_pipelines(dev, &v, &layout);
        let n_discs = l.discs.len() as u32;
        let bind = |first: u64, count: u64, fixed: u32| {
            let params = storage(dev, "batch cover params", 16, wgpu::BufferUsages::UNIFORM);
            let p = [first as u32, count as u32, n_discs, fixed];
            ctx.queue.write_buffer(&params, 0, bytemuck::cast_slice(&p));
            let mut bufs: Vec<&wgpu::Buffer> = b[..10].iter().collect();
            bufs.push(&params);
            bufs.extend(b[10..].iter());
            group(dev, "batch cover", &layout, &numbered(&bufs))
        };
        let groups = [
            bind(0, l.rocks, 1),
            bind(l.rocks, l.statics - l.rocks, 1),
            bind(l.statics, l.total - l.statics, 0),
        ];
        Self {
            nx: v.nx as usize,
            cells,
            pipes,
            groups,
            bufs: b,
            max_dim: ctx.limits.max_compute_workgroups_per_dimension,
            layout: l,
            moving,
            setup_bytes,
        }
    }

    /// Records the one-time passes (regions, rocks, obstacles) and the moving discs' pass,
    /// each one dispatch for all cases, as `GpuImb::record_cover` does for one.
    pub fn record_first_cover(&self, pass: &mut wgpu::ComputePass<'_>) {
        let l = &self.layout;
        let [init, _, cover, args, statics] = &self.pipes;
        let groups = |n, one| dispatch_size(n, one, self.max_dim);
        let mut run = |pipe, group: usize, (x, y): (u32, u32)| {
            pass.set_bind_group(0, &self.groups[group], &[]);
            pass.set_pipeline(pipe);
            pass.dispatch_workgroups(x, y, 1);
        };
        run(init, 0, groups(l.discs.len() as u64, true));
        if l.rocks > 0 {
            run(cover, 0, groups(l.rocks, false));
        }
        if l.statics > l.rocks {
            run(statics, 1, groups(l.statics - l.rocks, false));
        }
        run(args, 0, (1, 1));
        if l.total > l.statics {
            run(cover, 2, groups(l.total - l.statics, false));
            run(args, 2, (1, 1));
        }
    }

    /// Bytes written at set-up (tables, obstacle entries, list starts, control rows, initial
    /// disc states, the three passes' parameters).
    pub fn setup_bytes(&self) -> u64 {
        self.setup_bytes
    }

    /// Whether case `case` has moving discs.
    pub fn has_moving(&self, case: usize) -> bool {
        !self.moving[case].is_empty()
    }

    /// The device records of case `case`'s discs that `changed` names, as (byte offset in the
    /// shared disc-state buffer, bytes): what its single run's `GpuImb::state_records` gives,
    /// shifted to the case's `record_base`.
    pub fn state_records(
        &self,
        case: usize,
        discs: &[DiscState],
        changed: Changed,
    ) -> Vec<(u64, Vec<u8>)> {
        let base = self.layout.cases[case].record_base as u64 * DISC_STATE_BYTES;
        changed_records(discs, &self.moving[case], changed)
            .into_iter()
            .map(|(at, raw)| (base + at, raw))
            .collect()
    }

    /// The shared disc-state buffer (every case's records).
    pub fn disc_state_buffer(&self) -> &wgpu::Buffer {
        &self.bufs[buf::DISC_STATE]
    }

    /// Writes case `case`'s disc states (all its discs).
    pub fn set_discs(&self, ctx: &GpuContext, case: usize, discs: &[DiscState]) {
        let records: Vec<_> = discs.iter().map(disc_record).collect();
        let at = self.layout.cases[case].record_base as u64 * DISC_STATE_BYTES;
        ctx.queue.write_buffer(
            &self.bufs[buf::DISC_STATE],
            at,
            bytemuck::cast_slice(&records),
        );
    }

    /// Writes the control rows (step, phase, live, 0) of every case.
    pub fn set_control(&self, ctx: &GpuContext, rows: &[[u32; 4]]) {
        assert_eq!(rows.len(), self.layout.cases.len(), "a row per case");
        ctx.queue
            .write_buffer(&self.bufs[buf::CONTROL], 0, bytemuck::cast_slice(rows));
    }

    /// Records the moving discs' pass of the cases that step: first the clearing of those
    /// whose last rasterisation no step used (`live`, when `clear`), as `GpuImb::record_cover`;
    /// returns the dispatches recorded.
    pub fn record_moving_cover(&self, pass: &mut wgpu::ComputePass<'_>, clear: bool) -> u64 {
        let l = &self.layout;
        if l.total == l.statics {
            return 0;
        }
        let [_, clear_pipe, cover, args, _] = &self.pipes;
        let (x, y) = dispatch_size(l.total - l.statics, false, self.max_dim);
        pass.set_bind_group(0, &self.groups[2], &[]);
        if clear {
            pass.set_pipeline(clear_pipe);
            pass.dispatch_workgroups(x, y, 1);
        }
        pass.set_pipeline(cover);
        pass.dispatch_workgroups(x, y, 1);
        pass.set_pipeline(args);
        pass.dispatch_workgroups(1, 1, 1);
        2 + u64::from(clear)
    }

    /// Case `case`'s covered cells, read back in the CPU's form (`GpuImb::coverage_from`).
    pub fn coverage(&self, ctx: &GpuContext, case: usize) -> Result<Coverage, GpuError> {
        let c = case as u64;
        let slots = 4 * MAX_SLOTS as u64 * self.cells;
        let b = &self.bufs;
        let entries = read_range(ctx, &b[buf::ENTRIES], 0, b[buf::ENTRIES].size())?;
        let counts = read_range(ctx, &b[buf::CELL_COUNT], c * 8 * self.cells, 8 * self.cells)?;
        let slots = read_range(ctx, &b[buf::CELL_SLOTS], c * slots, slots)?;
        Ok(super::imb::GpuImb::coverage_from(
            &entries, &counts, &slots, self.nx,
        ))
    }

    /// Every case's covered-cell list lengths (rocks, moving, moving-list offset, 0).
    pub fn list_counts(&self, ctx: &GpuContext) -> Result<Vec<[u32; 4]>, GpuError> {
        let b = &self.bufs[buf::LIST_COUNT];
        Ok(bytemuck::pod_collect_to_vec(&read_range(
            ctx,
            b,
            0,
            b.size(),
        )?))
    }

    /// The layout of the cases' discs, entries and lists.
    pub fn layout(&self) -> &BatchLayout {
        &self.layout
    }

    /// Shared buffer `i` ([`buf`]).
    pub(super) fn buffer(&self, i: usize) -> &wgpu::Buffer {
        &self.bufs[i]
    }
}

/// Bytes `at .. at + len` of `buffer` (COPY_SRC), read back with one submission and one wait
/// (checks and tests, not the step).
pub(super) fn read_range(
    ctx: &GpuContext,
    buffer: &wgpu::Buffer,
    at: u64,
    len: u64,
) -> Result<Vec<u8>, GpuError> {
    let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("batch read"),
        size: len,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(buffer, at, &staging, 0, len);
    ctx.queue.submit([enc.finish()]);
    super::solver::map_read(&ctx.device, &staging)
}
