//! The batched lattice step on the device: the populations of K cases of one grid and
//! compiled variant in one set of buffers (`[half][case][i % 3][y][x]`, case c's cells at
//! `c · cells ..` of every per-cell array), and each step one dispatch per kernel for all K
//! (workgroup z = case). A single run is K = 1. With covered cells (discs, immersed
//! obstacles) a step is
//! 1. the moving discs' rasterisation ([`BatchCover`], when they moved or their lists were
//!    used up);
//! 2. the plain collide–stream, covered cells skipped (`main` of shaders/lbm_step.wgsl);
//! 3. the covered cells' partially saturated collision (`covered_main` of
//!    shaders/immersed.wgsl, sized by `args_main` from the largest case's lists);
//! 4. the per-disc force and torque sums (reduce_forces.wgsl over the global discs), which
//!    also empty each stepping case's moving list;
//!
//! without them it is the plain collide–stream alone, and none of the immersed boundary is
//! compiled. A case whose control row does not step is left untouched by all of them. A
//! case's snapshot, restore and upload are block copies of its half; every case's guard is
//! one dispatch (shaders/guard.wgsl) with one read-back of K flags.

use super::context::GpuContext;
use super::cover::{buf, read_range, BatchCover, SharedBuffers};
use super::device::{
    buffer_init, dispatch_size, entry, from_gpu_layout, group, map_read, pipeline_entry, storage,
    to_gpu_layout, BUFFERS,
};
use super::shadergen::{self, ShaderVariant, POPS_PER_BUFFER, WORKGROUP_X};
use super::GpuError;
use crate::fluid::cpu::initial_state;
use crate::real::Real;
use crate::scene::Scene;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};

/// Dispatches of one batched step with moving discs (rasterisation, its dispatch sizing,
/// collide–stream, covered cells, force sums), whatever K.
pub const DISPATCHES_PER_STEP: u64 = 5;

/// The guard kernel's relative margin below the squared Mach limit: far above the f32
/// round-off of |u|² (a few 1e-7) and far below any physical meaning (5e-5 in Mach number).
/// A cell it flags that the host's f64 check passes is not an instability.
const GUARD_MARGIN: f64 = 1e-4;

/// Bytes of one disc's force and torque (3 × f32).
const FORCE_BYTES: u64 = 12;

/// Whether a scene's cells are covered by discs or immersed obstacles (the variants that
/// compile the immersed boundary).
pub fn has_covered_cells(scene: &Scene) -> bool {
    !scene.particles.is_empty() || !scene.obstacle_cells.is_empty()
}

/// The compiled variant of a scene (its grid, operator, law, walls, solids, covered cells) in
/// precision f64 / f32, for K cases; scenes of equal variants step in one batch.
pub fn variant_of(scene: &Scene, f64: bool, cases: u32) -> ShaderVariant {
    let m = &scene.derived.model;
    ShaderVariant {
        discs: has_covered_cells(scene),
        cases,
        ..ShaderVariant::new(&scene.geometry, m.collision, m.rheology.kind(), f64)
    }
}

/// The immersed boundary's part of the step (variants with covered cells).
struct Immersed {
    cover: BatchCover,
    /// Per global disc: fx, fy, torque.
    disc_force: wgpu::Buffer,
    covered_pipe: wgpu::ComputePipeline,
    reduce_pipe: wgpu::ComputePipeline,
    /// Group 1 of the plain step (the cell counts), of the covered cells per flip, and the
    /// force sums' group.
    main_group1: wgpu::BindGroup,
    covered_groups: [wgpu::BindGroup; 2],
    covered_group1: wgpu::BindGroup,
    reduce_group: wgpu::BindGroup,
    reduce_size: (u32, u32),
}

/// The batched step's device objects.
pub struct BatchStep<T: Real> {
    immersed: Option<Immersed>,
    cases: usize,
    /// Bytes of one case block in one population buffer.
    block_bytes: u64,
    workgroups: (u32, u32),
    /// nx, ny of every case.
    grid: (usize, usize),
    /// Per population group: [half][case][i % 3][y][x].
    pub(super) pops: [wgpu::Buffer; BUFFERS],
    /// Per case: its `Params` row.
    pub(super) params: wgpu::Buffer,
    /// The flip uniform (0, 1) of a dispatch's parity.
    pub(super) flips: [wgpu::Buffer; 2],
    /// Every case's solid fractions and the control rows (step, phase, live, 0).
    pub(super) shared: SharedBuffers,
    /// The collide–stream source (its `probe_main` serves the probes).
    pub(super) source: String,
    /// Bytes written at set-up (initial states, parameters, the rasteriser's tables).
    setup_bytes: u64,
    /// Per population group: [case][i % 3][y][x], each case's last snapshot.
    snapshot: [wgpu::Buffer; BUFFERS],
    /// Dispatches recorded by `record_step` so far.
    dispatches: AtomicU64,
    /// The guard: per case (lim2, ρ0, -, -) and its flag.
    guard_pipe: wgpu::ComputePipeline,
    guard_group: wgpu::BindGroup,
    guard_limits: wgpu::Buffer,
    guard_result: wgpu::Buffer,
    main_pipe: wgpu::ComputePipeline,
    /// Group 0 of the plain step per flip (parity of the step in its submission).
    main_groups: [wgpu::BindGroup; 2],
    _real: PhantomData<T>,
}

/// Writes each case's initial state into its block of half 0; returns the bytes.
fn initial_states<T: Real>(
    ctx: &GpuContext,
    scenes: &[&Scene],
    pops: &[wgpu::Buffer; BUFFERS],
    block_bytes: u64,
) -> u64 {
    for (case, s) in scenes.iter().enumerate() {
        let geo = &s.geometry;
        let f = initial_state::<T>(geo, s.derived.model.density, &s.initial);
        let init = to_gpu_layout(&f, geo.nx, geo.ny);
        for b in 0..BUFFERS {
            let at = case as u64 * block_bytes;
            ctx.queue
                .write_buffer(&pops[b], at, bytemuck::cast_slice(&init[b]));
        }
    }
    BUFFERS as u64 * block_bytes * scenes.len() as u64
}

/// The `Params` of every case (lbm_cell.wgsl; [`shadergen::collide_params`]), in order.
fn param_table<T: Real>(scenes: &[&Scene]) -> Vec<T> {
    scenes
        .iter()
        .flat_map(|s| shadergen::collide_params::<T>(&s.derived.model))
        .collect()
}

/// The populations, per-case parameters and flips of `scenes` (initial states in half 0);
/// returns them and the bytes uploaded.
fn lattice_buffers<T: Real>(
    ctx: &GpuContext,
    scenes: &[&Scene],
    block_bytes: u64,
) -> (
    [wgpu::Buffer; BUFFERS],
    wgpu::Buffer,
    [wgpu::Buffer; 2],
    u64,
) {
    let k = scenes.len() as u64;
    let d = &ctx.device;
    let usage =
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    let pops = std::array::from_fn(|b| {
        d.create_buffer(&wgpu::BufferDescriptor {
            label: Some(&format!("batch coupled f {b}")),
            size: 2 * k * block_bytes,
            usage,
            mapped_at_creation: false,
        })
    });
    let mut bytes = initial_states::<T>(ctx, scenes, &pops, block_bytes);
    let params = param_table::<T>(scenes);
    bytes += std::mem::size_of_val(params.as_slice()) as u64;
    let storage = wgpu::BufferUsages::STORAGE;
    let params = buffer_init(
        d,
        "batch coupled params",
        bytemuck::cast_slice(&params),
        storage,
    );
    let flips = [0u32, 1].map(|t| {
        let u = wgpu::BufferUsages::UNIFORM;
        buffer_init(
            d,
            "batch coupled flip",
            bytemuck::cast_slice(&[t, 0, 0, 0]),
            u,
        )
    });
    (pops, params, flips, bytes)
}

/// Every case's solid fractions (one grid after another; a placeholder without solids) and
/// the control rows (every case steps at set-up); returns them and the bytes written.
fn shared_buffers(ctx: &GpuContext, scenes: &[&Scene], solids: bool) -> (SharedBuffers, u64) {
    let k = scenes.len() as u64;
    let none = wgpu::BufferUsages::empty();
    let cells = scenes[0].geometry.cells() as u64;
    let solid = storage(
        &ctx.device,
        "batch solid",
        if solids { k * cells * 4 } else { 0 },
        none,
    );
    let control = storage(&ctx.device, "batch control", k * 16, none);
    let rows: Vec<[u32; 4]> = scenes.iter().map(|_| [1, 0, 0, 0]).collect();
    ctx.queue
        .write_buffer(&control, 0, bytemuck::cast_slice(&rows));
    let mut bytes = 16 * k;
    if solids {
        let table: Vec<f32> = scenes
            .iter()
            .flat_map(|s| s.geometry.solid_fraction.iter().copied())
            .collect();
        ctx.queue
            .write_buffer(&solid, 0, bytemuck::cast_slice(&table));
        bytes += 4 * table.len() as u64;
    }
    (SharedBuffers { solid, control }, bytes)
}

/// Group 0 of the step kernels for flip `t`: populations, solid, parameters, control, flip.
fn state_group(
    dev: &wgpu::Device,
    pipe: &wgpu::ComputePipeline,
    lattice: (&[wgpu::Buffer; BUFFERS], &wgpu::Buffer, &wgpu::Buffer),
    shared: &SharedBuffers,
) -> wgpu::BindGroup {
    let (pops, params, flip) = lattice;
    let mut e: Vec<_> = (0..BUFFERS).map(|i| entry(i as u32, &pops[i])).collect();
    e.extend([entry(6, &shared.solid), entry(7, params)]);
    e.extend([entry(8, &shared.control), entry(9, flip)]);
    dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("batch step state"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &e,
    })
}

impl Immersed {
    /// The rasteriser, the covered cells' and the force sums' pipelines and groups over the
    /// step's buffers.
    fn new(
        ctx: &GpuContext,
        scenes: &[&Scene],
        source: &str,
        main_pipe: &wgpu::ComputePipeline,
        lattice: (&[wgpu::Buffer; BUFFERS], &wgpu::Buffer, &[wgpu::Buffer; 2]),
        shared: &SharedBuffers,
    ) -> Self {
        let dev = &ctx.device;
        let cover = BatchCover::new(ctx, scenes, shared);
        let n_discs = cover.layout().discs.len() as u64;
        let disc_force = storage(
            dev,
            "batch disc force",
            n_discs * FORCE_BYTES,
            wgpu::BufferUsages::COPY_SRC,
        );
        let covered_pipe = pipeline_entry(dev, "batch covered", source, "covered_main");
        let reduce_pipe = pipeline_entry(dev, "batch reduce", &shadergen::reduce_source(), "main");
        let (pops, params, flips) = lattice;
        let covered_groups =
            [0, 1].map(|t| state_group(dev, &covered_pipe, (pops, params, &flips[t]), shared));
        let b = |i| cover.buffer(i);
        let main_group1 = group(
            dev,
            "batch step coverage",
            &main_pipe.get_bind_group_layout(1),
            &[(2, b(buf::CELL_COUNT))],
        );
        let covered: Vec<(u32, &wgpu::Buffer)> = [
            buf::ENTRIES,
            buf::ENTRY_FORCE,
            buf::CELL_COUNT,
            buf::CELL_SLOTS,
            buf::DISC_STATE,
            buf::COVERED_CELLS,
            buf::LIST_COUNT,
            buf::CASE_COVER,
        ]
        .iter()
        .enumerate()
        .map(|(binding, &i)| (binding as u32, b(i)))
        .collect();
        let covered_group1 = group(
            dev,
            "batch covered",
            &covered_pipe.get_bind_group_layout(1),
            &covered,
        );
        let reduce = [
            (0, b(buf::ENTRY_FORCE)),
            (1, b(buf::DISC_STATIC)),
            (2, &disc_force),
            (3, b(buf::LIST_COUNT)),
            (4, b(buf::CONTROL)),
            (5, b(buf::DISC_CASE)),
        ];
        let reduce_group = group(
            dev,
            "batch reduce",
            &reduce_pipe.get_bind_group_layout(0),
            &reduce,
        );
        let max_dim = ctx.limits.max_compute_workgroups_per_dimension;
        // Thread c < K also empties case c's moving list.
        let reduce_size = dispatch_size(n_discs.max(scenes.len() as u64), false, max_dim);
        Self {
            cover,
            disc_force,
            covered_pipe,
            reduce_pipe,
            main_group1,
            covered_groups,
            covered_group1,
            reduce_group,
            reduce_size,
        }
    }

    /// Records the covered cells' collision and the force sums of one step.
    fn record(&self, pass: &mut wgpu::ComputePass<'_>, flip: usize) {
        pass.set_pipeline(&self.covered_pipe);
        pass.set_bind_group(0, &self.covered_groups[flip % 2], &[]);
        pass.set_bind_group(1, &self.covered_group1, &[]);
        pass.dispatch_workgroups_indirect(self.cover.buffer(buf::COVERED_ARGS), 0);
        pass.set_pipeline(&self.reduce_pipe);
        pass.set_bind_group(0, &self.reduce_group, &[]);
        pass.dispatch_workgroups(self.reduce_size.0, self.reduce_size.1, 1);
    }
}

/// The guard's pipeline, group, limits and flags over the step's buffers.
fn guard_objects(
    ctx: &GpuContext,
    v: &ShaderVariant,
    (pops, params): (&[wgpu::Buffer; BUFFERS], &wgpu::Buffer),
    shared: &SharedBuffers,
) -> (
    wgpu::ComputePipeline,
    wgpu::BindGroup,
    wgpu::Buffer,
    wgpu::Buffer,
) {
    let dev = &ctx.device;
    let k = v.cases as u64;
    let pipe = pipeline_entry(dev, "batch guard", &shadergen::guard_source(v), "main");
    let none = wgpu::BufferUsages::empty();
    let limits = storage(dev, "batch guard limits", 16 * k, none);
    let result = storage(
        dev,
        "batch guard result",
        4 * k,
        wgpu::BufferUsages::COPY_SRC,
    );
    let mut e: Vec<_> = (0..BUFFERS).map(|i| entry(i as u32, &pops[i])).collect();
    e.extend([entry(3, &shared.solid), entry(4, &result)]);
    e.extend([entry(5, &limits), entry(6, &shared.control)]);
    e.push(entry(7, params));
    let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("batch guard"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &e,
    });
    (pipe, group, limits, result)
}

impl<T: Real> BatchStep<T> {
    /// The batched step of `scenes` (one [`variant_of`]), their initial states and discs.
    pub fn new(ctx: &GpuContext, scenes: &[&Scene]) -> Result<Self, GpuError> {
        let k = scenes.len();
        let v = variant_of(scenes[0], T::WGSL == "f64", k as u32);
        let cells = v.nx as u64 * v.ny as u64;
        let block_bytes = POPS_PER_BUFFER as u64 * cells * std::mem::size_of::<T>() as u64;
        let limit = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        if 2 * k as u64 * block_bytes > limit {
            return Err(GpuError::GridTooLarge {
                adapter: ctx.describe(),
                needed: 2 * k as u64 * block_bytes,
                limit,
            });
        }
        let (pops, params, flips, lattice_bytes) = lattice_buffers::<T>(ctx, scenes, block_bytes);
        let (shared, shared_bytes) = shared_buffers(ctx, scenes, v.solids);
        let dev = &ctx.device;
        let snapshot = std::array::from_fn(|b| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("batch snapshot {b}")),
                size: k as u64 * block_bytes,
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        let source = shadergen::step_source(&v);
        let main_pipe = pipeline_entry(dev, "batch step", &source, "main");
        let main_groups =
            [0, 1].map(|t| state_group(dev, &main_pipe, (&pops, &params, &flips[t]), &shared));
        let immersed = v.discs.then(|| {
            let lattice = (&pops, &params, &flips);
            Immersed::new(ctx, scenes, &source, &main_pipe, lattice, &shared)
        });
        let (guard_pipe, guard_group, guard_limits, guard_result) =
            guard_objects(ctx, &v, (&pops, &params), &shared);
        let cover_bytes = immersed.as_ref().map_or(0, |i| i.cover.setup_bytes());
        Ok(Self {
            cases: k,
            block_bytes,
            workgroups: (v.nx.div_ceil(WORKGROUP_X), v.ny),
            grid: (v.nx as usize, v.ny as usize),
            pops,
            params,
            flips,
            shared,
            source,
            setup_bytes: lattice_bytes + shared_bytes + cover_bytes,
            snapshot,
            dispatches: AtomicU64::new(0),
            guard_pipe,
            guard_group,
            guard_limits,
            guard_result,
            main_pipe,
            main_groups,
            immersed,
            _real: PhantomData,
        })
    }

    /// Bytes written at set-up.
    pub fn setup_bytes(&self) -> u64 {
        self.setup_bytes
    }

    /// Bytes of one case's state (all its populations).
    pub fn state_bytes(&self) -> u64 {
        BUFFERS as u64 * self.block_bytes
    }

    /// The rasteriser (None without covered cells).
    pub fn cover(&self) -> Option<&BatchCover> {
        self.immersed.as_ref().map(|i| &i.cover)
    }

    /// Group 0 (populations, solid, parameters, control rows, flip `t`) of `pipe` over this
    /// step's buffers (the probes' kernel binds what the step binds).
    pub(super) fn state_group(
        &self,
        dev: &wgpu::Device,
        pipe: &wgpu::ComputePipeline,
        t: usize,
    ) -> wgpu::BindGroup {
        let lattice = (&self.pops, &self.params, &self.flips[t]);
        state_group(dev, pipe, lattice, &self.shared)
    }

    /// Writes the control rows (step, phase, live, 0) of every case.
    pub fn set_control(&self, ctx: &GpuContext, rows: &[[u32; 4]]) {
        assert_eq!(rows.len(), self.cases, "a row per case");
        ctx.queue
            .write_buffer(&self.shared.control, 0, bytemuck::cast_slice(rows));
    }

    /// Records one step of the cases whose control rows step, as the `flip`-th (mod 2) step
    /// of its submission: with covered cells, the moving discs' rasterisation when `moving`
    /// (cleared first when `clear`), then collide–stream, the covered cells and the force sums
    /// ([`DISPATCHES_PER_STEP`] with `moving`, not counting the clearing); without, the
    /// collide–stream alone.
    pub fn record_step(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        flip: usize,
        moving: bool,
        clear: bool,
    ) {
        let (gx, gy) = self.workgroups;
        let Some(imm) = &self.immersed else {
            self.dispatches.fetch_add(1, Ordering::Relaxed);
            pass.set_pipeline(&self.main_pipe);
            pass.set_bind_group(0, &self.main_groups[flip % 2], &[]);
            pass.dispatch_workgroups(gx, gy, self.cases as u32);
            return;
        };
        let mut n = 3;
        if moving {
            n += imm.cover.record_moving_cover(pass, clear);
        }
        self.dispatches.fetch_add(n, Ordering::Relaxed);
        pass.set_pipeline(&self.main_pipe);
        pass.set_bind_group(0, &self.main_groups[flip % 2], &[]);
        pass.set_bind_group(1, &imm.main_group1, &[]);
        pass.dispatch_workgroups(gx, gy, self.cases as u32);
        imm.record(pass, flip);
    }

    /// Dispatches recorded by [`BatchStep::record_step`] so far (the clearing included).
    pub fn dispatches(&self) -> u64 {
        self.dispatches.load(Ordering::Relaxed)
    }

    /// Writes every case's guard limit (Mach number, `mach[case]`) as (Ma c_s)², lowered by
    /// [`GUARD_MARGIN`] so that the f32 kernel flags every cell the host's f64 check would;
    /// returns the bytes.
    pub fn set_guard_limits(&self, ctx: &GpuContext, mach: &[f64]) -> u64 {
        assert_eq!(mach.len(), self.cases, "a limit per case");
        let table: Vec<[f32; 4]> = mach
            .iter()
            .map(|&m| [(m * m / 3.0 * (1.0 - GUARD_MARGIN)) as f32, 0.0, 0.0, 0.0])
            .collect();
        ctx.queue
            .write_buffer(&self.guard_limits, 0, bytemuck::cast_slice(&table));
        16 * self.cases as u64
    }

    /// Every case's guard over the half its control row's phase names, one dispatch, one
    /// submit and one wait: true where some fluid cell of the case failed it.
    pub fn guard_flags(&self, ctx: &GpuContext) -> Result<Vec<bool>, GpuError> {
        let dev = &ctx.device;
        let size = self.guard_result.size();
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("batch guard read-back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.guard_result, 0, None);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.guard_pipe);
            pass.set_bind_group(0, &self.guard_group, &[]);
            let (gx, gy) = self.workgroups;
            pass.dispatch_workgroups(gx, gy, self.cases as u32);
        }
        enc.copy_buffer_to_buffer(&self.guard_result, 0, &staging, 0, size);
        ctx.queue.submit([enc.finish()]);
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&map_read(dev, &staging)?);
        Ok(words[..self.cases].iter().map(|&w| w != 0).collect())
    }

    /// Byte offset of a case's block in half `half` of a population buffer.
    fn block(&self, case: usize, half: u32) -> u64 {
        (half as u64 * self.cases as u64 + case as u64) * self.block_bytes
    }

    /// Records the copy of case `case`'s populations in half `half` into its snapshot.
    pub fn record_snapshot(&self, enc: &mut wgpu::CommandEncoder, case: usize, half: u32) {
        let (live, saved) = (self.block(case, half), self.block(case, 0));
        for (pops, snap) in self.pops.iter().zip(&self.snapshot) {
            enc.copy_buffer_to_buffer(pops, live, snap, saved, self.block_bytes);
        }
    }

    /// Records the copy of case `case`'s snapshot into its populations' half `half`.
    pub fn record_restore(&self, enc: &mut wgpu::CommandEncoder, case: usize, half: u32) {
        let (live, saved) = (self.block(case, half), self.block(case, 0));
        for (pops, snap) in self.pops.iter().zip(&self.snapshot) {
            enc.copy_buffer_to_buffer(snap, saved, pops, live, self.block_bytes);
        }
    }

    /// Writes case `case`'s populations (CPU layout) into half `half`; returns the bytes.
    pub fn upload(&self, ctx: &GpuContext, case: usize, half: u32, f: &[T]) -> u64 {
        let at = self.block(case, half);
        for (b, src) in to_gpu_layout(f, self.grid.0, self.grid.1)
            .iter()
            .enumerate()
        {
            ctx.queue
                .write_buffer(&self.pops[b], at, bytemuck::cast_slice(src));
        }
        BUFFERS as u64 * self.block_bytes
    }

    /// Case `case`'s populations in half `half`, in the CPU's layout: one submit, one wait.
    pub fn download(&self, ctx: &GpuContext, case: usize, half: u32) -> Result<Vec<T>, GpuError> {
        let dev = &ctx.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("batch case read-back"),
            size: self.state_bytes(),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        let at = self.block(case, half);
        for (b, src) in self.pops.iter().enumerate() {
            let to = b as u64 * self.block_bytes;
            enc.copy_buffer_to_buffer(src, at, &staging, to, self.block_bytes);
        }
        ctx.queue.submit([enc.finish()]);
        let bytes = map_read(dev, &staging)?;
        let per = self.block_bytes as usize;
        let bufs: [Vec<T>; BUFFERS] =
            std::array::from_fn(|b| bytemuck::pod_collect_to_vec(&bytes[b * per..(b + 1) * per]));
        Ok(from_gpu_layout(&bufs, self.grid.0, self.grid.1))
    }

    /// Byte offset and length of case `case`'s per-disc forces in a copy of all of them
    /// ([`BatchStep::record_forces`]): 12 · `disc_base`, 12 · its discs.
    pub fn force_range(&self, case: usize) -> (u64, u64) {
        let Some(cover) = self.cover() else {
            return (0, 0);
        };
        let discs = cover.layout().disc_range(case);
        (
            discs.start as u64 * FORCE_BYTES,
            discs.len() as u64 * FORCE_BYTES,
        )
    }

    /// Bytes of every case's per-disc forces (12 per disc).
    pub fn forces_bytes(&self) -> u64 {
        self.cover()
            .map_or(0, |c| c.layout().discs.len() as u64 * FORCE_BYTES)
    }

    /// Records one copy of every case's per-disc forces into `staging` at `at`; returns the
    /// bytes.
    pub fn record_forces(
        &self,
        enc: &mut wgpu::CommandEncoder,
        staging: &wgpu::Buffer,
        at: u64,
    ) -> u64 {
        let Some(imm) = &self.immersed else {
            return 0;
        };
        let size = self.forces_bytes();
        enc.copy_buffer_to_buffer(&imm.disc_force, 0, staging, at, size);
        size
    }

    /// Every case's per-disc forces by one copy, one submit and one wait (global disc order).
    pub fn all_forces(&self, ctx: &GpuContext) -> Result<Vec<[f64; 3]>, GpuError> {
        let dev = &ctx.device;
        let size = self.forces_bytes().max(16);
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("batch forces read-back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        let bytes = self.record_forces(&mut enc, &staging, 0) as usize;
        ctx.queue.submit([enc.finish()]);
        let raw = map_read(dev, &staging)?;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&raw[..bytes]);
        Ok(raw
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect())
    }

    /// Case `case`'s per-disc force and torque sums of its last step.
    pub fn forces(&self, ctx: &GpuContext, case: usize) -> Result<Vec<[f64; 3]>, GpuError> {
        let Some(imm) = &self.immersed else {
            return Ok(Vec::new());
        };
        let (at, bytes) = self.force_range(case);
        let raw = read_range(ctx, &imm.disc_force, at, bytes)?;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&raw);
        Ok(raw
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect())
    }
}
