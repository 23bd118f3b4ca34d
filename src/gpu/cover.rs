//! The discs' covered cells rasterised on the device for K cases in one set of buffers
//! (shaders/cover.wgsl, the twin of src/fluid/imb.rs::rasterize; layout in `super::layout`):
//! each pass — the rocks' and the immersed obstacles' once, the moving discs' before every
//! step they moved — is one dispatch for all K. A step uploads only the moving discs' states
//! (28 bytes each) and reads back three floats per disc: nothing of the size of the grid or
//! of the covered cells crosses the bus. Per submission the control rows (step, phase, live)
//! say which cases step: a case that does not is left untouched (its counts would double if
//! rasterised twice), and `live` marks a rasterisation no step used (`clear_main` first).
//!
//! The rasteriser binds 14 storage buffers and a uniform, and so does `covered_main`: the
//! context asks for the adapter's limits (lavapipe and Vulkan GPUs allow far more; WebGPU's
//! default is 8).

use super::context::GpuContext;
use super::device::{dispatch_size, group, map_read, numbered, storage};
use super::layout::{
    changed_records, coverage_from, disc_record, moving_runs, BatchLayout, CaseDiscs,
    DISC_STATE_BYTES, ENTRY_BYTES,
};
use super::shadergen::{self, CoverVariant, MAX_SLOTS};
use super::GpuError;
use crate::case::SolidFractionMethod;
use crate::coupling::{Changed, ParticleSystem};
use crate::fluid::imb::{Coverage, DiscState};
use crate::scene::Scene;

/// The buffers the rasteriser shares with the step: every case's solid fractions and the
/// per-submission control rows.
pub struct SharedBuffers {
    pub solid: wgpu::Buffer,
    pub control: wgpu::Buffer,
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
    rasteriser_pipelines(dev, "batch cover", &shadergen::cover_source(v), layout)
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
    shared: &SharedBuffers,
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
        shared.solid.clone(),
        storage(
            dev,
            "batch covered dispatch",
            16,
            wgpu::BufferUsages::INDIRECT,
        ),
        storage(dev, "batch case table", k * 32, none),
        storage(dev, "batch disc case", n_discs * 4, none),
        shared.control.clone(),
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

/// Writes the static tables, the obstacles' entries, the list starts and every case's initial
/// disc states; returns the bytes written.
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
    let lists: Vec<[u32; 4]> = l.cases.iter().map(|c| [0, 0, c.moving_list, 0]).collect();
    write(&b[6], 0, bytemuck::cast_slice(&lists));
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
        let discs = ParticleSystem::from_scene(s).map_or_else(Vec::new, |p| p.discs());
        let records: Vec<_> = discs.iter().map(disc_record).collect();
        let at = row.record_base as u64 * DISC_STATE_BYTES;
        write(&b[7], at, bytemuck::cast_slice(&records));
    }
    bytes.iter().sum()
}

impl BatchCover {
    /// The rasteriser of `scenes` (one variant with covered cells) with their initial disc
    /// states, over the step's solid fractions and control rows (`shared`).
    pub fn new(ctx: &GpuContext, scenes: &[&Scene], shared: &SharedBuffers) -> Self {
        let v = cover_variant(ctx, scenes[0]);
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
        let b = batch_buffers(ctx, &l, cells, shared);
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
    /// each one dispatch for all cases.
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
    /// shared disc-state buffer, bytes), shifted to the case's `record_base`.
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

    /// Records the moving discs' pass of the cases that step: first the clearing of those
    /// whose last rasterisation no step used (`live`, when `clear`);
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

    /// Case `case`'s covered cells, read back in the CPU's form (`layout::coverage_from`),
    /// and the bytes read.
    pub fn coverage(&self, ctx: &GpuContext, case: usize) -> Result<(Coverage, u64), GpuError> {
        let c = case as u64;
        let slots = 4 * MAX_SLOTS as u64 * self.cells;
        let b = &self.bufs;
        let entries = read_range(ctx, &b[buf::ENTRIES], 0, b[buf::ENTRIES].size())?;
        let counts = read_range(ctx, &b[buf::CELL_COUNT], c * 8 * self.cells, 8 * self.cells)?;
        let slots = read_range(ctx, &b[buf::CELL_SLOTS], c * slots, slots)?;
        let bytes = (entries.len() + counts.len() + slots.len()) as u64;
        Ok((coverage_from(&entries, &counts, &slots, self.nx), bytes))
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
    map_read(&ctx.device, &staging)
}

/// The rasteriser's five passes (init, clear, cover, args, static) compiled from `source`
/// (the single run's `cover.wgsl` or its batched rewrite) over one bind group `layout`.
fn rasteriser_pipelines(
    dev: &wgpu::Device,
    label: &str,
    source: &str,
    layout: &wgpu::BindGroupLayout,
) -> [wgpu::ComputePipeline; 5] {
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    let shared = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &[Some(layout)],
        immediate_size: 0,
    });
    [
        "init_main",
        "clear_main",
        "cover_main",
        "args_main",
        "static_main",
    ]
    .map(|entry_point| {
        dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(entry_point),
            layout: Some(&shared),
            module: &module,
            entry_point: Some(entry_point),
            compilation_options: Default::default(),
            cache: None,
        })
    })
}

/// The rasteriser variant of a scene on this device: f64 positions and ε where the device has
/// SHADER_F64, so the covered cells match the CPU's to round-off.
pub(crate) fn cover_variant(ctx: &GpuContext, scene: &Scene) -> CoverVariant {
    let geo = &scene.geometry;
    CoverVariant {
        f64: ctx.has_f64,
        linear: scene.coupling.solid_fraction == SolidFractionMethod::Linear,
        samples: scene.coupling.samples as u32,
        nx: geo.nx as u32,
        ny: geo.ny as u32,
        periodic_x: geo.boundary_x == crate::fluid::BoundaryKind::Periodic,
        periodic_y: geo.boundary_y == crate::fluid::BoundaryKind::Periodic,
        solids: geo.has_solids(),
    }
}
