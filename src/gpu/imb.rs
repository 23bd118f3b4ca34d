//! The immersed moving boundary resident on the GPU. The discs' covered cells are rasterised
//! on the device (shaders/cover.wgsl, the twin of src/fluid/imb.rs::rasterize) from the disc
//! states; the plain collide–stream dispatch skips the covered cells and the `covered_main`
//! entry of the same shader computes them with the partially saturated collision;
//! `reduce_forces` sums each disc's forces. A step uploads only the moving discs' states
//! (28 bytes each) and reads back three floats per disc: nothing of the size of the grid or of
//! the covered cells crosses the bus.
//!
//! Layout: disc k owns a fixed region of `side_k²` entries (its bounding box, side from its
//! radius), the rocks' regions first; so the regions never move and every kernel indexes them
//! directly. Each cell lists up to `MAX_SLOTS` entries (`cell_count`, `cell_slots`), and the
//! covered cells are listed for `covered_main`. The rocks are rasterised once.

use super::shadergen::{self, CoverVariant, DISC_STATE, MAX_SLOTS};
use super::GpuError;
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
pub(super) const ENTRY_BYTES: u64 = 20;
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
pub(super) fn disc_record(d: &DiscState) -> [f32; DISC_STATE as usize] {
    let [xh, xl] = split(d.pos[0]);
    let [yh, yl] = split(d.pos[1]);
    let v = [d.vel[0] as f32, d.vel[1] as f32, d.omega as f32];
    [xh, xl, yh, yl, v[0], v[1], v[2]]
}

/// A 2-D grid of workgroups within the per-dimension limit: `n` threads in workgroups of 64,
/// or with `one_per_item`, `n` workgroups.
pub(super) fn dispatch_size(n: u64, one_per_item: bool, max_dim: u32) -> (u32, u32) {
    let groups = if one_per_item { n } else { n.div_ceil(64) }.max(1);
    let x = groups.min(max_dim as u64);
    (x as u32, groups.div_ceil(x) as u32)
}

pub(super) fn storage(
    dev: &wgpu::Device,
    label: &str,
    bytes: u64,
    extra: wgpu::BufferUsages,
) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

pub(super) fn group(
    dev: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    bufs: &[(u32, &wgpu::Buffer)],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = bufs
        .iter()
        .map(|&(binding, buf)| wgpu::BindGroupEntry {
            binding,
            resource: buf.as_entire_binding(),
        })
        .collect();
    dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

pub(super) fn numbered<'a>(bufs: &[&'a wgpu::Buffer]) -> Vec<(u32, &'a wgpu::Buffer)> {
    bufs.iter()
        .enumerate()
        .map(|(b, &x)| (b as u32, x))
        .collect()
}

/// Everything `GpuImb::new` needs besides the device.
pub struct ImbSetup<'a> {
    pub collide_source: &'a str,
    /// The collide–stream pipeline (its group 1 reads the cell counts).
    pub collide: &'a wgpu::ComputePipeline,
    pub cover: CoverVariant,
    /// The eight group-0 buffers of the collide–stream step for each parity, binding order.
    pub step_buffers: [[&'a wgpu::Buffer; 8]; 2],
    /// The solid fraction buffer (binding 6 of the step).
    pub solid: &'a wgpu::Buffer,
    pub radii: &'a [f64],
    pub fixed: &'a [bool],
    /// Static covered cells (x + nx·y, ε) of the immersed obstacles (`Scene::obstacle_cells`),
    /// slots of the pseudo disc `radii.len()` at rest.
    pub obstacle: &'a [(u32, f32)],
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
/// for the batched layout (`super::coupled_batch`) and its checks.
pub fn regions_of(radii: &[f64], fixed: &[bool], n_static: u64) -> (Vec<[u32; 4]>, EntryLayout) {
    let (table, at) = regions(radii, fixed, n_static);
    let rows = table
        .iter()
        .map(|d| [d.r_hi.to_bits(), d.r_lo.to_bits(), d.offset, d.side])
        .collect();
    (rows, at)
}

/// The rasteriser's buffers, pipelines and bind groups (shaders/cover.wgsl).
struct Cover {
    init_pipe: wgpu::ComputePipeline,
    clear_pipe: wgpu::ComputePipeline,
    cover_pipe: wgpu::ComputePipeline,
    args_pipe: wgpu::ComputePipeline,
    static_pipe: wgpu::ComputePipeline,
    /// Bound for the rocks' one-time pass, the obstacles' one-time listing and the moving
    /// discs' passes.
    rocks_group: wgpu::BindGroup,
    static_group: wgpu::BindGroup,
    moving_group: wgpu::BindGroup,
    disc_groups: (u32, u32),
    rocks_groups: (u32, u32),
    static_groups: (u32, u32),
    moving_groups: (u32, u32),
}

/// GPU buffers and pipelines of the coupling.
pub struct GpuImb {
    cover: Cover,
    covered_pipe: wgpu::ComputePipeline,
    /// covered_main's group 0 for each parity (its own auto layout), and its group 1.
    covered_groups0: [wgpu::BindGroup; 2],
    covered_group1: wgpu::BindGroup,
    /// The plain step's group 1 (the cell counts it skips covered cells by).
    main_group1: wgpu::BindGroup,
    reduce_pipe: wgpu::ComputePipeline,
    reduce_group: wgpu::BindGroup,
    pub entries: wgpu::Buffer,
    pub cell_count: wgpu::Buffer,
    pub cell_slots: wgpu::Buffer,
    covered_args: wgpu::Buffer,
    disc_state: wgpu::Buffer,
    disc_force: wgpu::Buffer,
    force_staging: wgpu::Buffer,
    n_discs: usize,
    reduce_groups: (u32, u32),
    /// [start, end) runs of moving discs, the only ones uploaded after a DEM step.
    moving_runs: Vec<(usize, usize)>,
    has_rocks: bool,
    has_static: bool,
    has_moving: bool,
    /// The regions are not marked and the rocks not rasterised yet.
    needs_init: bool,
    /// The moving discs' cells are to be rasterised (their states changed, or the last step
    /// used up their cell lists).
    stale: bool,
    /// The moving discs' cells are rasterised and no step has used them yet.
    live: bool,
}

/// The explicit layout the rasteriser's entry points share: bindings 0–6 read–write storage,
/// 7–9 read-only storage, 10 the uniform parameters, 11 the covered cells' dispatch size.
fn cover_layout(dev: &wgpu::Device) -> wgpu::BindGroupLayout {
    let entries: Vec<wgpu::BindGroupLayoutEntry> = (0..12)
        .map(|binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: if binding == 10 {
                    wgpu::BufferBindingType::Uniform
                } else {
                    wgpu::BufferBindingType::Storage {
                        read_only: (7..10).contains(&binding),
                    }
                },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("cover"),
        entries: &entries,
    })
}

fn cover_pipelines(
    dev: &wgpu::Device,
    v: &CoverVariant,
    layout: &wgpu::BindGroupLayout,
) -> [wgpu::ComputePipeline; 5] {
    rasteriser_pipelines(dev, "cover", &shadergen::cover_source(v), layout)
}

/// The rasteriser's five passes (init, clear, cover, args, static) compiled from `source`
/// (the single run's `cover.wgsl` or its batched rewrite) over one bind group `layout`.
pub(crate) fn rasteriser_pipelines(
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

/// The coupling's device buffers.
struct Buffers {
    entries: wgpu::Buffer,
    entry_disc: wgpu::Buffer,
    entry_force: wgpu::Buffer,
    cell_count: wgpu::Buffer,
    cell_slots: wgpu::Buffer,
    covered_cells: wgpu::Buffer,
    list_count: wgpu::Buffer,
    covered_args: wgpu::Buffer,
    disc_state: wgpu::Buffer,
    disc_static: wgpu::Buffer,
    disc_force: wgpu::Buffer,
    force_staging: wgpu::Buffer,
}

impl Buffers {
    /// `n_discs` discs; `records` disc states (one more than the discs with the obstacles'
    /// pseudo disc).
    fn new(dev: &wgpu::Device, n_entries: u64, cells: u64, n_discs: u64, records: u64) -> Self {
        let none = wgpu::BufferUsages::empty();
        // The covered cells can be read back for checks (`GpuSolver::download_coverage`).
        let readable = wgpu::BufferUsages::COPY_SRC;
        Self {
            entries: storage(dev, "cover entries", n_entries * ENTRY_BYTES, readable),
            entry_disc: storage(dev, "entry disc", n_entries * 4, none),
            entry_force: storage(dev, "entry force", n_entries * 12, none),
            cell_count: storage(dev, "cell count", cells * 8, readable),
            cell_slots: storage(dev, "cell slots", cells * 4 * MAX_SLOTS as u64, readable),
            covered_cells: storage(dev, "covered cells", n_entries * 4, none),
            list_count: storage(dev, "covered lists", 16, none),
            covered_args: storage(dev, "covered dispatch", 16, wgpu::BufferUsages::INDIRECT),
            disc_state: storage(dev, "disc state", records * DISC_STATE_BYTES, none),
            disc_static: storage(dev, "disc static", n_discs * 16, none),
            disc_force: storage(dev, "disc force", n_discs * FORCE_BYTES, readable),
            force_staging: dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("disc force staging"),
                size: n_discs * FORCE_BYTES,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        }
    }
}

/// Bytes of the coupling's device buffers for discs of `radii` and `n_static` obstacle cells
/// on `cells` cells: the sizes [`Buffers::new`] allocates (each at least 16 B), for
/// `rockflow check`'s device-memory estimate.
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
        n_discs * FORCE_BYTES,
    ]
    .iter()
    .map(|&b| b.max(16))
    .sum::<u64>()
        + n_discs * FORCE_BYTES
}

impl Cover {
    /// The rasteriser over `b` with the entries laid out as `at`; writes its parameters and
    /// the lists' start; returns it and the bytes uploaded.
    #[allow(clippy::too_many_arguments)]
    fn new(
        dev: &wgpu::Device,
        queue: &wgpu::Queue,
        v: &CoverVariant,
        b: &Buffers,
        solid: &wgpu::Buffer,
        at: EntryLayout,
        n_discs: u64,
        max_dim: u32,
    ) -> (Self, u64) {
        let uniform = |label: &str, v: [u32; 4]| {
            let buf = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 16,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            queue.write_buffer(&buf, 0, bytemuck::cast_slice(&v));
            buf
        };
        let (n, r, f, d) = (
            at.total as u32,
            at.rocks as u32,
            at.statics as u32,
            n_discs as u32,
        );
        let rocks_params = uniform("cover rocks", [0, r, d, 1]);
        let static_params = uniform("cover obstacles", [r, f - r, d, 1]);
        let moving_params = uniform("cover moving", [f, n - f, d, 0]);
        // The moving discs' covered-cell list starts after every static entry.
        queue.write_buffer(&b.list_count, 0, bytemuck::cast_slice(&[0u32, 0, f, 0]));
        let layout = cover_layout(dev);
        let [init_pipe, clear_pipe, cover_pipe, args_pipe, static_pipe] =
            cover_pipelines(dev, v, &layout);
        let bind = |params: &wgpu::Buffer| {
            let bufs = [
                &b.entries,
                &b.entry_disc,
                &b.entry_force,
                &b.cell_count,
                &b.cell_slots,
                &b.covered_cells,
                &b.list_count,
                &b.disc_state,
                &b.disc_static,
                solid,
                params,
                &b.covered_args,
            ];
            group(dev, "cover", &layout, &numbered(&bufs))
        };
        let cover = Self {
            init_pipe,
            clear_pipe,
            cover_pipe,
            args_pipe,
            static_pipe,
            rocks_group: bind(&rocks_params),
            static_group: bind(&static_params),
            moving_group: bind(&moving_params),
            disc_groups: dispatch_size(n_discs, true, max_dim),
            rocks_groups: dispatch_size(at.rocks, false, max_dim),
            static_groups: dispatch_size(at.statics - at.rocks, false, max_dim),
            moving_groups: dispatch_size(at.total - at.statics, false, max_dim),
        };
        (cover, 4 * 16)
    }
}

/// The device records of `discs` that `changed` names (every disc, or the `moving` runs), as
/// (byte offset from the first disc's record, bytes): one run each.
pub(super) fn changed_records(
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
pub(super) fn moving_runs(fixed: &[bool]) -> Vec<(usize, usize)> {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (k, _) in fixed.iter().enumerate().filter(|(_, &f)| !f) {
        match runs.last_mut() {
            Some(run) if run.1 == k => run.1 = k + 1,
            _ => runs.push((k, k + 1)),
        }
    }
    runs
}

impl GpuImb {
    /// Builds the buffers and pipelines and uploads the static disc table; returns the
    /// coupling and the bytes uploaded.
    pub fn new(
        dev: &wgpu::Device,
        queue: &wgpu::Queue,
        limits: &wgpu::Limits,
        s: &ImbSetup,
    ) -> Result<(Self, u64), GpuError> {
        let n_discs = s.radii.len();
        let n_static = s.obstacle.len() as u64;
        let (table, at) = regions(s.radii, s.fixed, n_static);
        let cells = s.cover.nx as u64 * s.cover.ny as u64;
        let records = n_discs as u64 + u64::from(n_static > 0);
        let b = Buffers::new(dev, at.total, cells, n_discs as u64, records);
        queue.write_buffer(&b.disc_static, 0, bytemuck::cast_slice(&table));
        let mut uploaded = std::mem::size_of_val(table.as_slice()) as u64;
        if n_static > 0 {
            // The obstacles' entries, written once (the pseudo disc's state stays zero: at rest).
            let pseudo = n_discs as u32;
            let raw: Vec<[u32; 5]> = s
                .obstacle
                .iter()
                .map(|&(cell, eps)| [cell, pseudo, eps.to_bits(), 0, 0])
                .collect();
            let raw: &[u8] = bytemuck::cast_slice(&raw);
            queue.write_buffer(&b.entries, at.rocks * ENTRY_BYTES, raw);
            uploaded += raw.len() as u64;
        }
        let max_dim = limits.max_compute_workgroups_per_dimension;
        let (cover, bytes) = Cover::new(
            dev,
            queue,
            &s.cover,
            &b,
            s.solid,
            at,
            n_discs as u64,
            max_dim,
        );
        uploaded += bytes;

        let covered_pipe =
            super::solver::pipeline_entry(dev, "covered", s.collide_source, "covered_main");
        let layout0 = covered_pipe.get_bind_group_layout(0);
        let covered_groups0 =
            [0, 1].map(|c| group(dev, "covered step", &layout0, &numbered(&s.step_buffers[c])));
        let covered_bufs = [
            &b.entries,
            &b.entry_force,
            &b.cell_count,
            &b.cell_slots,
            &b.disc_state,
            &b.covered_cells,
            &b.list_count,
        ];
        let covered_group1 = group(
            dev,
            "covered",
            &covered_pipe.get_bind_group_layout(1),
            &numbered(&covered_bufs),
        );
        let main_group1 = group(
            dev,
            "step coverage",
            &s.collide.get_bind_group_layout(1),
            &[(2, &b.cell_count)],
        );
        let reduce_pipe = super::solver::pipeline_entry(
            dev,
            "reduce_forces",
            shadergen::REDUCE_FORCES_SHADER,
            "main",
        );
        let reduce_bufs = [&b.entry_force, &b.disc_static, &b.disc_force, &b.list_count];
        let reduce_group = group(
            dev,
            "reduce",
            &reduce_pipe.get_bind_group_layout(0),
            &numbered(&reduce_bufs),
        );
        let runs = moving_runs(s.fixed);
        let imb = Self {
            cover,
            covered_pipe,
            covered_groups0,
            covered_group1,
            main_group1,
            reduce_pipe,
            reduce_group,
            entries: b.entries,
            cell_count: b.cell_count,
            cell_slots: b.cell_slots,
            covered_args: b.covered_args,
            disc_state: b.disc_state,
            disc_force: b.disc_force,
            force_staging: b.force_staging,
            n_discs,
            reduce_groups: dispatch_size(n_discs as u64, false, max_dim),
            has_rocks: at.rocks > 0,
            has_static: n_static > 0,
            has_moving: !runs.is_empty(),
            moving_runs: runs,
            needs_init: true,
            stale: true,
            live: false,
        };
        Ok((imb, uploaded))
    }

    /// Uploads the states of the discs that changed; returns the bytes written.
    pub fn upload(&mut self, queue: &wgpu::Queue, discs: &[DiscState], changed: Changed) -> u64 {
        let mut bytes = 0;
        for (at, raw) in self.state_records(discs, changed) {
            queue.write_buffer(&self.disc_state, at, &raw);
            bytes += raw.len() as u64;
        }
        bytes
    }

    /// The device records of the discs that changed, as (byte offset in the disc-state buffer,
    /// bytes), and marks the moving discs for rasterisation (`upload` writes them).
    fn state_records(&mut self, discs: &[DiscState], changed: Changed) -> Vec<(u64, Vec<u8>)> {
        self.stale = true;
        changed_records(discs, &self.moving_runs, changed)
    }

    /// Whether any disc moves (only then are states uploaded after a DEM step).
    pub fn has_moving(&self) -> bool {
        self.has_moving
    }

    /// Records the rasterisation: once the rocks, and the moving discs when they moved.
    pub fn record_cover(&mut self, pass: &mut wgpu::ComputePass<'_>) {
        let c = &self.cover;
        if self.needs_init {
            pass.set_bind_group(0, &c.rocks_group, &[]);
            pass.set_pipeline(&c.init_pipe);
            pass.dispatch_workgroups(c.disc_groups.0, c.disc_groups.1, 1);
            if self.has_rocks {
                pass.set_pipeline(&c.cover_pipe);
                pass.dispatch_workgroups(c.rocks_groups.0, c.rocks_groups.1, 1);
            }
            if self.has_static {
                pass.set_bind_group(0, &c.static_group, &[]);
                pass.set_pipeline(&c.static_pipe);
                pass.dispatch_workgroups(c.static_groups.0, c.static_groups.1, 1);
            }
            pass.set_pipeline(&c.args_pipe);
            pass.dispatch_workgroups(1, 1, 1);
            self.needs_init = false;
        }
        if self.stale && self.has_moving {
            pass.set_bind_group(0, &c.moving_group, &[]);
            if self.live {
                pass.set_pipeline(&c.clear_pipe);
                pass.dispatch_workgroups(c.moving_groups.0, c.moving_groups.1, 1);
            }
            pass.set_pipeline(&c.cover_pipe);
            pass.dispatch_workgroups(c.moving_groups.0, c.moving_groups.1, 1);
            pass.set_pipeline(&c.args_pipe);
            pass.dispatch_workgroups(1, 1, 1);
            self.live = true;
        }
        self.stale = false;
    }

    /// The plain step's group 1.
    pub fn main_group1(&self) -> &wgpu::BindGroup {
        &self.main_group1
    }

    /// Records the covered-cell pass (after the plain step of parity `current`) and the force
    /// reduction. They use up the moving discs' cell lists: the next step rasterises again.
    pub fn record_step(&mut self, pass: &mut wgpu::ComputePass<'_>, current: usize) {
        self.stale = self.has_moving;
        self.live = false;
        pass.set_pipeline(&self.covered_pipe);
        pass.set_bind_group(0, &self.covered_groups0[current], &[]);
        pass.set_bind_group(1, &self.covered_group1, &[]);
        pass.dispatch_workgroups_indirect(&self.covered_args, 0);
        pass.set_pipeline(&self.reduce_pipe);
        pass.set_bind_group(0, &self.reduce_group, &[]);
        pass.dispatch_workgroups(self.reduce_groups.0, self.reduce_groups.1, 1);
    }

    /// Records the copy of the per-disc forces into the staging buffer.
    pub fn record_force_copy(&self, enc: &mut wgpu::CommandEncoder) {
        enc.copy_buffer_to_buffer(
            &self.disc_force,
            0,
            &self.force_staging,
            0,
            self.force_bytes(),
        );
    }

    /// Reads the staged forces (waits for the submission that copied them).
    pub fn read_forces(&self, dev: &wgpu::Device) -> Result<Vec<[f64; 3]>, GpuError> {
        let bytes = super::solver::map_read(dev, &self.force_staging)?;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(raw
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect())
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

    pub fn force_bytes(&self) -> u64 {
        self.n_discs as u64 * FORCE_BYTES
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
