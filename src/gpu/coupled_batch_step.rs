//! The batched coupled step on the device (issue 9, item 3, steps 3–4; design and layout in
//! `super::coupled_batch`): the populations of K coupled cases in one set of buffers (the
//! fluid-only ensemble's layout, `[half][case][i % 3][y][x]`), and each step one dispatch per
//! kernel for all K:
//! 1. the moving discs' rasterisation ([`BatchCover`], when they moved or their lists were
//!    used up);
//! 2. the plain collide–stream, covered cells skipped (`main` of the batched collide_stream,
//!    workgroup z = case);
//! 3. the covered cells' partially saturated collision (`covered_main`, workgroup z = case,
//!    sized by `args_main` from the largest case's lists);
//! 4. the per-disc force and torque sums (reduce_forces.wgsl over the global discs), which also
//!    empty each stepping case's moving list.
//!
//! A case whose control row does not step is left untouched by all four. The kernels are the
//! single run's WGSL with index rewrites (`shadergen::batch_collide_source`,
//! `batch_reduce_source`), so each case's numbers are its single run's, bitwise
//! (tests/gpu_ensemble.rs `batched_coupled_step_equals_single_runs`). `super::coupled_ensemble`
//! steps its cases with it (step 5).
//!
//! Step 5's pieces (tests/gpu_ensemble.rs `batched_coupled_snapshot_and_dispatches`), which
//! `super::coupled_ensemble` uses:
//! the dispatches `record_step` recorded ([`BatchStep::dispatches`]: [`DISPATCHES_PER_STEP`]
//! per step with moving discs, for K = 1 and K = 3), and a case's snapshot, restore and upload
//! as block copies of the fluid-only ensemble's layout (its populations only: the disc states
//! a restore needs are written anew by the coupling's `cover`); every case's guard in one
//! dispatch (`shaders/guard_batch.wgsl` of the batched coupled variant, each case's half from
//! its control row's phase) with one read-back of K flags ([`BatchStep::guard_flags`]).

use super::context::GpuContext;
use super::coupled_batch::{buf, read_range, BatchCover};
use super::imb::{dispatch_size, group, storage};
use super::shadergen::{self, ShaderVariant, POPS_PER_BUFFER, WORKGROUP_X};
use super::solver::{
    buffer_init, entry, from_gpu_layout, map_read, pipeline_entry, to_gpu_layout, BUFFERS,
};
use super::GpuError;
use crate::real::Real;
use crate::scene::Scene;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};

/// Dispatches of one batched coupled step with moving discs (rasterisation, its dispatch
/// sizing, collide–stream, covered cells, force sums), whatever K: the count that grew by 5
/// per case when each case recorded its own step.
pub const DISPATCHES_PER_STEP: u64 = 5;

/// Bytes of one disc's force and torque (3 × f32).
const FORCE_BYTES: u64 = 12;

/// The batched coupled step's device objects.
pub struct BatchStep<T: Real> {
    cover: BatchCover,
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
    /// The batched collide–stream source (its `probe_main` serves the batched probes).
    pub(super) source: String,
    /// Bytes written at set-up (initial states, parameters, the rasteriser's tables).
    setup_bytes: u64,
    /// Per population group: [case][i % 3][y][x], each case's last snapshot.
    snapshot: [wgpu::Buffer; BUFFERS],
    /// Dispatches recorded by `record_step` so far.
    dispatches: AtomicU64,
    /// Each case's ρ0 (the stored shift), for the guard limits.
    rho0: Vec<f64>,
    /// The batched guard: per case (lim2, ρ0, -, -) and its flag.
    guard_pipe: wgpu::ComputePipeline,
    guard_group: wgpu::BindGroup,
    guard_limits: wgpu::Buffer,
    guard_result: wgpu::Buffer,
    /// Per global disc: fx, fy, torque.
    disc_force: wgpu::Buffer,
    main_pipe: wgpu::ComputePipeline,
    covered_pipe: wgpu::ComputePipeline,
    reduce_pipe: wgpu::ComputePipeline,
    /// Group 0 of the plain step and of the covered cells, per flip (parity of the step in its
    /// submission); their groups 1.
    main_groups: [wgpu::BindGroup; 2],
    main_group1: wgpu::BindGroup,
    covered_groups: [wgpu::BindGroup; 2],
    covered_group1: wgpu::BindGroup,
    reduce_group: wgpu::BindGroup,
    reduce_size: (u32, u32),
    _real: PhantomData<T>,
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
    let mut bytes = super::ensemble::initial_states::<T>(ctx, scenes, &pops, block_bytes);
    let params = super::ensemble::param_table::<T>(scenes);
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

impl<T: Real> BatchStep<T> {
    /// The batched step of `scenes` (coupled, one variant), their initial states and discs.
    pub fn new(ctx: &GpuContext, scenes: &[&Scene]) -> Result<Self, GpuError> {
        let k = scenes.len();
        let v = ShaderVariant {
            batch: Some(k as u32),
            ..super::coupled_ensemble::variant_of(scenes[0], T::WGSL == "f64")
        };
        let cover = BatchCover::new(ctx, scenes);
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
        let dev = &ctx.device;
        let snapshot = std::array::from_fn(|b| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(&format!("batch coupled snapshot {b}")),
                size: k as u64 * block_bytes,
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        let n_discs = cover.layout().discs.len() as u64;
        let disc_force = storage(
            dev,
            "batch disc force",
            n_discs * FORCE_BYTES,
            wgpu::BufferUsages::COPY_SRC,
        );
        let source = shadergen::batch_collide_source(&v);
        let main_pipe = pipeline_entry(dev, "batch coupled step", &source, "main");
        let covered_pipe = pipeline_entry(dev, "batch covered", &source, "covered_main");
        let reduce_pipe = pipeline_entry(
            dev,
            "batch reduce",
            &shadergen::batch_reduce_source(),
            "main",
        );
        let b = |i| cover.buffer(i);
        // Group 0 of both step kernels: populations, solid, parameters, control, flip.
        let group0 = |pipe: &wgpu::ComputePipeline, t: usize| {
            let mut e: Vec<_> = (0..BUFFERS).map(|i| entry(i as u32, &pops[i])).collect();
            e.extend([entry(6, b(buf::SOLID)), entry(7, &params)]);
            e.extend([entry(8, b(buf::CONTROL)), entry(9, &flips[t])]);
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("batch coupled step"),
                layout: &pipe.get_bind_group_layout(0),
                entries: &e,
            })
        };
        let main_groups = [0, 1].map(|t| group0(&main_pipe, t));
        let covered_groups = [0, 1].map(|t| group0(&covered_pipe, t));
        let main_group1 = group(
            dev,
            "batch step coverage",
            &main_pipe.get_bind_group_layout(1),
            &[(2, b(buf::CELL_COUNT))],
        );
        let covered = [
            buf::ENTRIES,
            buf::ENTRY_FORCE,
            buf::CELL_COUNT,
            buf::CELL_SLOTS,
            buf::DISC_STATE,
            buf::COVERED_CELLS,
            buf::LIST_COUNT,
            buf::CASE_COVER,
        ];
        let covered: Vec<(u32, &wgpu::Buffer)> = covered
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
        let guard_pipe = pipeline_entry(
            dev,
            "batch coupled guard",
            &shadergen::batch_guard_source(&v),
            "main",
        );
        let none = wgpu::BufferUsages::empty();
        let guard_limits = storage(dev, "batch guard limits", 16 * k as u64, none);
        let guard_result = storage(
            dev,
            "batch guard result",
            4 * k as u64,
            wgpu::BufferUsages::COPY_SRC,
        );
        let mut e: Vec<_> = (0..BUFFERS).map(|i| entry(i as u32, &pops[i])).collect();
        e.extend([entry(3, b(buf::SOLID)), entry(4, &guard_result)]);
        e.extend([entry(5, &guard_limits), entry(6, b(buf::CONTROL))]);
        let guard_group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("batch coupled guard"),
            layout: &guard_pipe.get_bind_group_layout(0),
            entries: &e,
        });
        let max_dim = ctx.limits.max_compute_workgroups_per_dimension;
        Ok(Self {
            cases: k,
            block_bytes,
            workgroups: (v.nx.div_ceil(WORKGROUP_X), v.ny),
            grid: (v.nx as usize, v.ny as usize),
            pops,
            params,
            flips,
            source,
            setup_bytes: lattice_bytes + cover.setup_bytes(),
            snapshot,
            dispatches: AtomicU64::new(0),
            rho0: scenes.iter().map(|s| s.derived.model.density).collect(),
            guard_pipe,
            guard_group,
            guard_limits,
            guard_result,
            disc_force,
            main_pipe,
            covered_pipe,
            reduce_pipe,
            main_groups,
            main_group1,
            covered_groups,
            covered_group1,
            reduce_group,
            // Thread c < K also empties case c's moving list.
            reduce_size: dispatch_size(n_discs.max(k as u64), false, max_dim),
            cover,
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

    /// The batched rasteriser (its control rows say which cases step).
    pub fn cover(&self) -> &BatchCover {
        &self.cover
    }

    /// Records one coupled step of the cases whose control rows step, as the `flip`-th (mod 2)
    /// step of its submission: the moving discs' rasterisation when `moving` (cleared first
    /// when `clear`), then collide–stream, the covered cells and the force sums — each one
    /// dispatch for all K ([`DISPATCHES_PER_STEP`] with `moving`, not counting the clearing).
    pub fn record_step(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        flip: usize,
        moving: bool,
        clear: bool,
    ) {
        let mut n = 3;
        if moving {
            n += self.cover.record_moving_cover(pass, clear);
        }
        self.dispatches.fetch_add(n, Ordering::Relaxed);
        let (gx, gy) = self.workgroups;
        pass.set_pipeline(&self.main_pipe);
        pass.set_bind_group(0, &self.main_groups[flip % 2], &[]);
        pass.set_bind_group(1, &self.main_group1, &[]);
        pass.dispatch_workgroups(gx, gy, self.cases as u32);
        pass.set_pipeline(&self.covered_pipe);
        pass.set_bind_group(0, &self.covered_groups[flip % 2], &[]);
        pass.set_bind_group(1, &self.covered_group1, &[]);
        pass.dispatch_workgroups_indirect(self.cover.buffer(buf::COVERED_ARGS), 0);
        pass.set_pipeline(&self.reduce_pipe);
        pass.set_bind_group(0, &self.reduce_group, &[]);
        pass.dispatch_workgroups(self.reduce_size.0, self.reduce_size.1, 1);
    }

    /// Dispatches recorded by [`BatchStep::record_step`] so far (the clearing included).
    pub fn dispatches(&self) -> u64 {
        self.dispatches.load(Ordering::Relaxed)
    }

    /// Writes every case's guard limit (Mach number, `mach[case]`); returns the bytes.
    pub fn set_guard_limits(&self, ctx: &GpuContext, mach: &[f64]) -> u64 {
        assert_eq!(mach.len(), self.cases, "a limit per case");
        let table: Vec<[f32; 4]> = mach
            .iter()
            .zip(&self.rho0)
            .map(|(&m, &rho0)| [(m * m / 3.0) as f32, rho0 as f32, 0.0, 0.0])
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
        let discs = self.cover.layout().disc_range(case);
        (
            discs.start as u64 * FORCE_BYTES,
            discs.len() as u64 * FORCE_BYTES,
        )
    }

    /// Bytes of every case's per-disc forces (12 per disc).
    pub fn forces_bytes(&self) -> u64 {
        self.cover.layout().discs.len() as u64 * FORCE_BYTES
    }

    /// Records one copy of every case's per-disc forces into `staging` at `at`; returns the
    /// bytes.
    pub fn record_forces(
        &self,
        enc: &mut wgpu::CommandEncoder,
        staging: &wgpu::Buffer,
        at: u64,
    ) -> u64 {
        let size = self.cover.layout().discs.len() as u64 * FORCE_BYTES;
        enc.copy_buffer_to_buffer(&self.disc_force, 0, staging, at, size);
        size
    }

    /// Every case's per-disc forces by one copy, one submit and one wait (global disc order).
    pub fn all_forces(&self, ctx: &GpuContext) -> Result<Vec<[f64; 3]>, GpuError> {
        let dev = &ctx.device;
        let size = (self.cover.layout().discs.len() as u64 * FORCE_BYTES).max(16);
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
        let discs = self.cover.layout().disc_range(case);
        let at = discs.start as u64 * FORCE_BYTES;
        let raw = read_range(ctx, &self.disc_force, at, discs.len() as u64 * FORCE_BYTES)?;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&raw);
        Ok(raw
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect())
    }
}
