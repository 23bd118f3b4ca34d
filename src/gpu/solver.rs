//! The GPU solver: ping-pong distribution buffers (three storage buffers of three populations
//! each, layout `[i % 3][y][x]`), two pre-built bind groups picked by step parity, the
//! collide–stream pipeline, the stability guard, and device-side snapshots.

use super::context::GpuContext;
use super::imb::{GpuImb, ImbSetup};
use super::probes::{GpuProbes, ProbeInputs};
use super::shadergen::{self, CoverVariant, ShaderVariant, POPS_PER_BUFFER, WORKGROUP_X};
use super::GpuError;
use crate::case::SolidFractionMethod;
use crate::coupling::{Changed, FluidBackend, FluxProbe, State, StateRef, Transfer};
use crate::fluid::cpu::initial_state;
use crate::fluid::geometry::Geometry;
use crate::fluid::imb::{Coverage, DiscState};
use crate::fluid::macroscopic::{self, BadCell};
use crate::fluid::FluidModel;
use crate::lattice::Q;
use crate::real::Real;
use crate::scene::Scene;
use std::marker::PhantomData;

pub(crate) const BUFFERS: usize = Q / POPS_PER_BUFFER;

/// CPU layout `[y][i][x]` → GPU layout: buffer b holds `[i % 3][y][x]` for i = 3b..3b+2.
pub(crate) fn to_gpu_layout<T: Real>(f: &[T], nx: usize, ny: usize) -> [Vec<T>; BUFFERS] {
    let n = nx * ny;
    std::array::from_fn(|b| {
        let mut out = vec![T::zero(); POPS_PER_BUFFER * n];
        for y in 0..ny {
            for k in 0..POPS_PER_BUFFER {
                let i = b * POPS_PER_BUFFER + k;
                let src = &f[(y * Q + i) * nx..(y * Q + i + 1) * nx];
                out[k * n + y * nx..k * n + (y + 1) * nx].copy_from_slice(src);
            }
        }
        out
    })
}

pub(crate) fn from_gpu_layout<T: Real>(bufs: &[Vec<T>; BUFFERS], nx: usize, ny: usize) -> Vec<T> {
    let n = nx * ny;
    let mut f = vec![T::zero(); Q * n];
    for (b, buf) in bufs.iter().enumerate() {
        for y in 0..ny {
            for k in 0..POPS_PER_BUFFER {
                let i = b * POPS_PER_BUFFER + k;
                f[(y * Q + i) * nx..(y * Q + i + 1) * nx]
                    .copy_from_slice(&buf[k * n + y * nx..k * n + (y + 1) * nx]);
            }
        }
    }
    f
}

/// Lattice Boltzmann on a wgpu device in precision T.
pub struct GpuSolver<T: Real> {
    ctx: GpuContext,
    geometry: Geometry,
    model: FluidModel,
    collide: wgpu::ComputePipeline,
    guard: wgpu::ComputePipeline,
    /// step_groups[c]: read set c, write set 1 − c.
    step_groups: [wgpu::BindGroup; 2],
    /// guard_groups[c]: check set c.
    guard_groups: [wgpu::BindGroup; 2],
    sets: [[wgpu::Buffer; BUFFERS]; 2],
    snapshot: [wgpu::Buffer; BUFFERS],
    guard_result: wgpu::Buffer,
    guard_limit: wgpu::Buffer,
    buffer_bytes: u64,
    /// Which set holds the current state.
    current: usize,
    workgroups: (u32, u32),
    /// The coupled discs, when the scene has any.
    imb: Option<GpuImb>,
    /// The per-disc forces of the last step were copied for reading.
    forces_staged: bool,
    /// The flux probes, once registered.
    probes: Option<GpuProbes>,
    collide_source: String,
    solid: wgpu::Buffer,
    params: wgpu::Buffer,
    /// The last download, in CPU layout.
    host_state: Vec<T>,
    /// The guard limit last written.
    guard_written: Option<f64>,
    transfer: Transfer,
    _real: PhantomData<T>,
}

impl<T: Real> GpuSolver<T> {
    pub fn new(ctx: GpuContext, scene: &Scene) -> Result<Self, GpuError> {
        fits_device(&ctx, scene, std::mem::size_of::<T>() as u64)?;
        let geo = scene.geometry.clone();
        let model = scene.derived.model.clone();
        let n = geo.cells() as u64;
        let buffer_bytes = POPS_PER_BUFFER as u64 * n * std::mem::size_of::<T>() as u64;
        let workgroups = ((geo.nx as u32).div_ceil(WORKGROUP_X), geo.ny as u32);
        let mut variant = ShaderVariant::new(
            &geo,
            model.collision,
            model.rheology.kind(),
            T::WGSL == "f64",
        );
        // Discs or immersed obstacles cover cells.
        let immersed = !scene.particles.is_empty() || !scene.obstacle_cells.is_empty();
        variant.discs = immersed;
        let dev = &ctx.device;
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let make = |label: &str| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: buffer_bytes,
                usage,
                mapped_at_creation: false,
            })
        };
        let sets = [
            std::array::from_fn(|b| make(&format!("f set A {b}"))),
            std::array::from_fn(|b| make(&format!("f set B {b}"))),
        ];
        let snapshot = std::array::from_fn(|b| make(&format!("f snapshot {b}")));
        let init = to_gpu_layout(
            &initial_state::<T>(&geo, model.density, &scene.initial),
            geo.nx,
            geo.ny,
        );
        for b in 0..BUFFERS {
            ctx.queue
                .write_buffer(&sets[0][b], 0, bytemuck::cast_slice(&init[b]));
        }
        // Set-up uploads: the initial state, the solid fraction and the parameters.
        let mut setup_bytes = BUFFERS as u64 * buffer_bytes;
        let solid_data: Vec<f32> = if geo.solid_fraction.is_empty() {
            vec![0.0]
        } else {
            geo.solid_fraction.clone()
        };
        let solid = buffer_init(
            dev,
            "solid fraction",
            bytemuck::cast_slice(&solid_data),
            wgpu::BufferUsages::STORAGE,
        );
        let params = shadergen::collide_params::<T>(&model);
        setup_bytes += (std::mem::size_of_val(solid_data.as_slice())
            + bytemuck::cast_slice::<T, u8>(&params).len()) as u64;
        let params = buffer_init(
            dev,
            "params",
            bytemuck::cast_slice(&params),
            wgpu::BufferUsages::UNIFORM,
        );
        let guard_result = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("guard result"),
            size: 16,
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let guard_limit = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("guard limit"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });

        let collide_source = shadergen::collide_stream_source(&variant);
        let collide = pipeline(dev, "collide_stream", &collide_source);
        let guard = pipeline(dev, "guard", &shadergen::guard_source(&variant));
        let layout = collide.get_bind_group_layout(0);
        let step_group = |c: usize| {
            let mut entries: Vec<wgpu::BindGroupEntry> = Vec::new();
            for b in 0..BUFFERS {
                entries.push(entry(b as u32, &sets[c][b]));
            }
            for b in 0..BUFFERS {
                entries.push(entry((BUFFERS + b) as u32, &sets[1 - c][b]));
            }
            entries.push(entry(6, &solid));
            entries.push(entry(7, &params));
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("step"),
                layout: &layout,
                entries: &entries,
            })
        };
        let step_groups = [step_group(0), step_group(1)];
        let glayout = guard.get_bind_group_layout(0);
        let guard_group = |c: usize| {
            let mut entries: Vec<wgpu::BindGroupEntry> = Vec::new();
            for b in 0..BUFFERS {
                entries.push(entry(b as u32, &sets[c][b]));
            }
            entries.push(entry(3, &solid));
            entries.push(entry(4, &guard_result));
            entries.push(entry(5, &guard_limit));
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("guard"),
                layout: &glayout,
                entries: &entries,
            })
        };
        let guard_groups = [guard_group(0), guard_group(1)];
        let imb = if !immersed {
            None
        } else {
            let step = StepBuffers {
                sets: &sets,
                solid: &solid,
                params: &params,
            };
            let (imb, bytes) = coupling(&ctx, scene, &collide, &collide_source, &step)?;
            setup_bytes += bytes;
            Some(imb)
        };
        Ok(Self {
            ctx,
            geometry: geo,
            model,
            collide,
            guard,
            step_groups,
            guard_groups,
            sets,
            snapshot,
            guard_result,
            guard_limit,
            buffer_bytes,
            current: 0,
            workgroups,
            imb,
            forces_staged: false,
            probes: None,
            collide_source,
            solid,
            params,
            host_state: Vec::new(),
            guard_written: None,
            transfer: Transfer {
                upload_bytes: setup_bytes,
                ..Default::default()
            },
            _real: PhantomData,
        })
    }

    /// Records `steps` collide–stream dispatches into one submission.
    fn submit_steps(&mut self, steps: u64) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("steps"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.collide);
            for _ in 0..steps {
                pass.set_bind_group(0, &self.step_groups[self.current], &[]);
                pass.dispatch_workgroups(self.workgroups.0, self.workgroups.1, 1);
                self.current = 1 - self.current;
            }
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// `steps` steps with the covered cells in one submission, each: the rasterisation of
    /// the moving discs, collide–stream, the partially saturated collision of the covered
    /// cells and the per-disc force reduction; with `forces`, the copy of the last step's
    /// forces for reading.
    fn submit_coupled(&mut self, steps: u64, forces: bool) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for _ in 0..steps {
                self.record_coupled_step(&mut pass);
            }
        }
        let imb = self.imb.as_ref().expect("coupled");
        if forces {
            imb.record_force_copy(&mut enc);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
        self.forces_staged = forces;
    }

    /// Records one step with the covered cells into `pass`: the rasterisation of the moving
    /// discs (when they moved), collide–stream, the covered cells' collision and the per-disc
    /// force reduction.
    fn record_coupled_step(&mut self, pass: &mut wgpu::ComputePass<'_>) {
        let imb = self.imb.as_mut().expect("coupled");
        imb.record_cover(pass);
        pass.set_pipeline(&self.collide);
        pass.set_bind_group(0, &self.step_groups[self.current], &[]);
        pass.set_bind_group(1, imb.main_group1(), &[]);
        pass.dispatch_workgroups(self.workgroups.0, self.workgroups.1, 1);
        imb.record_step(pass, self.current);
        self.current = 1 - self.current;
    }

    /// The covered cells of the discs' current states as the device rasterised them, in the
    /// CPU's form (for checks against `fluid::imb::rasterize`; booked as a state download).
    pub fn download_coverage(&mut self) -> Result<Option<Coverage>, GpuError> {
        let Some(imb) = &mut self.imb else {
            return Ok(None);
        };
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            imb.record_cover(&mut pass);
        }
        self.ctx.queue.submit([enc.finish()]);
        let bufs = [
            imb.entries.clone(),
            imb.cell_count.clone(),
            imb.cell_slots.clone(),
        ];
        let mut raw = Vec::new();
        for b in &bufs {
            raw.push(self.read_bytes(b, b.size(), true)?);
        }
        Ok(Some(GpuImb::coverage_from(
            &raw[0],
            &raw[1],
            &raw[2],
            self.geometry.nx,
        )))
    }

    /// Copies `size` bytes of `src` to the host (one submit and one wait); `state` books them
    /// as a whole-state download (bytes only, apart from the stepping's traffic).
    fn read_bytes(
        &mut self,
        src: &wgpu::Buffer,
        size: u64,
        state: bool,
    ) -> Result<Vec<u8>, GpuError> {
        let dev = &self.ctx.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(src, 0, &staging, 0, size);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = map_read(dev, &staging)?;
        let t = &mut self.transfer;
        if state {
            t.state_bytes += size;
        } else {
            t.submits += 1;
            t.syncs += 1;
            t.readback_bytes += size;
        }
        Ok(bytes)
    }

    /// Downloads the state into `host_state` (CPU layout).
    fn download_state(&mut self) -> Result<(), GpuError> {
        let mut bufs: [Vec<T>; BUFFERS] = Default::default();
        for (b, buf) in bufs.iter_mut().enumerate() {
            let src = self.sets[self.current][b].clone();
            let bytes = self.read_bytes(&src, self.buffer_bytes, true)?;
            *buf = bytemuck::pod_collect_to_vec(&bytes);
        }
        self.host_state = from_gpu_layout(&bufs, self.geometry.nx, self.geometry.ny);
        Ok(())
    }

    fn copy_set(&mut self, from_snapshot: bool) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_copy_set(&mut enc, from_snapshot);
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
    }

    /// Records the copy of the current state to the snapshot (`from_snapshot`: back) into
    /// `enc`.
    fn record_copy_set(&self, enc: &mut wgpu::CommandEncoder, from_snapshot: bool) {
        let (from, to) = if from_snapshot {
            (&self.snapshot, &self.sets[self.current])
        } else {
            (&self.sets[self.current], &self.snapshot)
        };
        for b in 0..BUFFERS {
            enc.copy_buffer_to_buffer(&from[b], 0, &to[b], 0, self.buffer_bytes);
        }
    }

    /// Runs the guard kernel; true when some cell failed it.
    fn guard_flags(&mut self, mach_limit: f64) -> Result<bool, GpuError> {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_guard(&mut enc, mach_limit);
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
        let result = self.guard_result.clone();
        let bytes = self.read_bytes(&result, 16, false)?;
        Ok(bytemuck::pod_read_unaligned::<u32>(&bytes[..4]) != 0)
    }

    /// Records the guard kernel over the current state into `enc` (writing the limit first when
    /// it changed); returns the 16-byte buffer whose first word is nonzero when some cell
    /// failed.
    fn record_guard(&mut self, enc: &mut wgpu::CommandEncoder, mach_limit: f64) -> &wgpu::Buffer {
        if self.guard_written != Some(mach_limit) {
            let lim2 = (mach_limit * mach_limit / 3.0) as f32;
            let rho0 = self.model.density as f32;
            let limit = [lim2, rho0, 0.0, 0.0];
            self.ctx
                .queue
                .write_buffer(&self.guard_limit, 0, bytemuck::cast_slice(&limit));
            self.transfer.upload_bytes += std::mem::size_of_val(&limit) as u64;
            self.guard_written = Some(mach_limit);
        }
        enc.clear_buffer(&self.guard_result, 0, None);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.guard);
            pass.set_bind_group(0, &self.guard_groups[self.current], &[]);
            pass.dispatch_workgroups(self.workgroups.0, self.workgroups.1, 1);
        }
        &self.guard_result
    }

    /// Records the flux probes' reduction over the current state into `enc`, the covered
    /// cells of the discs' current states first; returns the buffer of their fluxes (one value
    /// of T per probe) and its bytes, None without probes.
    fn record_probes(&mut self, enc: &mut wgpu::CommandEncoder) -> Option<(&wgpu::Buffer, u64)> {
        let probes = self.probes.as_ref()?;
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            if let Some(imb) = &mut self.imb {
                imb.record_cover(&mut pass);
            }
            probes.record(&mut pass, self.current);
        }
        Some((probes.out(), probes.out_bytes()))
    }
}

/// Maps a MAP_READ buffer, waits for the device, and copies its contents out.
pub(crate) fn map_read(dev: &wgpu::Device, staging: &wgpu::Buffer) -> Result<Vec<u8>, GpuError> {
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, .., move |r| {
        let _ = tx.send(r);
    });
    dev.poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    rx.recv()
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .map_err(|e| GpuError::Readback(e.to_string()))?;
    let bytes = staging
        .get_mapped_range(..)
        .map_err(|e| GpuError::Readback(e.to_string()))?
        .to_vec();
    staging.unmap();
    Ok(bytes)
}

/// The buffers the collide–stream step binds in group 0.
struct StepBuffers<'a> {
    sets: &'a [[wgpu::Buffer; BUFFERS]; 2],
    solid: &'a wgpu::Buffer,
    params: &'a wgpu::Buffer,
}

/// The scene's discs on the device; returns the coupling and the bytes uploaded.
fn coupling(
    ctx: &GpuContext,
    scene: &Scene,
    collide: &wgpu::ComputePipeline,
    collide_source: &str,
    step: &StepBuffers,
) -> Result<(GpuImb, u64), GpuError> {
    let sets = step.sets;
    // Group 0 of parity c: read set c, write set 1 − c, solid fraction, parameters.
    let bufs = |c: usize| {
        [
            &sets[c][0],
            &sets[c][1],
            &sets[c][2],
            &sets[1 - c][0],
            &sets[1 - c][1],
            &sets[1 - c][2],
            step.solid,
            step.params,
        ]
    };
    // The rasteriser's radii: the immersed boundary's (coupling.hydraulic_radius for the moving
    // discs), not the contacts'.
    let radii: Vec<f64> = scene
        .particles
        .iter()
        .map(|p| scene.coupling.coverage_radius(p.radius, p.fixed))
        .collect();
    let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
    let setup = ImbSetup {
        collide_source,
        collide,
        cover: cover_variant(ctx, scene),
        step_buffers: [bufs(0), bufs(1)],
        solid: step.solid,
        radii: &radii,
        fixed: &fixed,
        obstacle: &scene.obstacle_cells,
    };
    GpuImb::new(&ctx.device, &ctx.queue, &ctx.limits, &setup)
}

/// The rasteriser variant of a scene on this device: f64 positions and ε where the device has
/// SHADER_F64, so the covered cells match the CPU's to round-off.
pub(super) fn cover_variant(ctx: &GpuContext, scene: &Scene) -> CoverVariant {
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

pub(crate) fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

pub(crate) fn buffer_init(
    dev: &wgpu::Device,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytes,
        usage,
    })
}

fn pipeline(dev: &wgpu::Device, label: &str, source: &str) -> wgpu::ComputePipeline {
    pipeline_entry(dev, label, source, "main")
}

/// A compute pipeline for one entry point, with the layout derived from the shader.
pub(crate) fn pipeline_entry(
    dev: &wgpu::Device,
    label: &str,
    source: &str,
    entry_point: &str,
) -> wgpu::ComputePipeline {
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: None,
        module: &module,
        entry_point: Some(entry_point),
        compilation_options: Default::default(),
        cache: None,
    })
}

impl<T: Real> FluidBackend for GpuSolver<T> {
    fn device_memory_bytes(&self) -> Option<u64> {
        self.ctx.allocated_bytes()
    }
    fn step(&mut self, steps: u64, forces: bool) -> anyhow::Result<()> {
        if self.imb.is_some() {
            let mut left = steps;
            while left > 0 {
                let n = left.min(256);
                left -= n;
                self.submit_coupled(n, forces && left == 0);
            }
            return Ok(());
        }
        // Bound the commands per submission so a long advance does not build a huge buffer.
        let mut left = steps;
        while left > 0 {
            let n = left.min(256);
            self.submit_steps(n);
            self.transfer.submits += 1;
            left -= n;
        }
        Ok(())
    }
    fn disc_forces(&mut self) -> anyhow::Result<Vec<[f64; 3]>> {
        let imb = self.imb.as_ref().expect("coupled");
        if !self.forces_staged {
            // Not asked for with the step: copy them now.
            let mut enc = self.ctx.device.create_command_encoder(&Default::default());
            imb.record_force_copy(&mut enc);
            self.ctx.queue.submit([enc.finish()]);
            self.transfer.submits += 1;
        }
        let forces = imb.read_forces(&self.ctx.device)?;
        self.forces_staged = false;
        self.transfer.syncs += 1;
        self.transfer.readback_bytes += imb.force_bytes();
        Ok(forces)
    }
    fn cover(&mut self, discs: &[DiscState], changed: Changed) -> anyhow::Result<()> {
        if let Some(imb) = &mut self.imb {
            self.transfer.upload_bytes += imb.upload(&self.ctx.queue, discs, changed);
        }
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.copy_set(false);
        Ok(())
    }
    fn restore(&mut self) -> anyhow::Result<()> {
        self.copy_set(true);
        Ok(())
    }
    fn download(&mut self) -> anyhow::Result<StateRef<'_>> {
        self.download_state()?;
        Ok(StateRef::of(&self.host_state))
    }
    fn upload(&mut self, state: &State) -> anyhow::Result<()> {
        let (nx, ny) = (self.geometry.nx, self.geometry.ny);
        let bufs = to_gpu_layout(state.expect::<T>(Q * nx * ny)?, nx, ny);
        for (b, buf) in bufs.iter().enumerate() {
            self.ctx
                .queue
                .write_buffer(&self.sets[self.current][b], 0, bytemuck::cast_slice(buf));
        }
        self.transfer.upload_bytes += BUFFERS as u64 * self.buffer_bytes;
        Ok(())
    }
    fn guard(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        if !self.guard_flags(mach_limit)? {
            return Ok(None);
        }
        self.download_state()?;
        Ok(macroscopic::find_instability(
            &self.host_state,
            &self.geometry,
            self.model.density,
            mach_limit,
        ))
    }
    fn set_probes(&mut self, probes: &[FluxProbe]) -> anyhow::Result<()> {
        let inputs = ProbeInputs {
            sets: [0, 1].map(|c| [&self.sets[c][0], &self.sets[c][1], &self.sets[c][2]]),
            solid: &self.solid,
            params: &self.params,
            imb: self.imb.as_ref(),
        };
        let (p, bytes) = GpuProbes::new::<T>(
            &self.ctx.device,
            &self.collide_source,
            &inputs,
            probes,
            self.geometry.nx,
        )?;
        self.probes = Some(p);
        self.transfer.upload_bytes += bytes;
        Ok(())
    }
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>> {
        // The covered cells of the discs' current states, then the reduction; one number per
        // probe comes back.
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        if self.record_probes(&mut enc).is_none() {
            return Ok(Vec::new());
        }
        let probes = self.probes.as_ref().expect("registered");
        probes.record_copy(&mut enc);
        self.ctx.queue.submit([enc.finish()]);
        let values = probes.read::<T>(&self.ctx.device)?;
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += probes.out_bytes();
        Ok(values)
    }
    fn transfer(&self) -> Transfer {
        self.transfer
    }
    fn name(&self) -> &'static str {
        "gpu"
    }
    fn adapter(&self) -> String {
        self.ctx.describe()
    }
}

/// wgpu's own device memory in a solver: its zero-initialisation buffer (512 KiB, from the
/// allocator's report on lavapipe, wgpu 30).
pub const WGPU_INTERNAL_BYTES: u64 = 512 << 10;

/// Device bytes a solver of `scene` allocates with `value_bytes`-byte populations: the
/// population sets A and B and the guard's snapshot (3 × Q values per cell), the solid
/// fraction (f32), the coupling's buffers when discs or obstacles cover cells
/// ([`super::imb::device_bytes`]), and the one state-sized staging buffer an output download
/// maps (Q values per cell), and wgpu's own [`WGPU_INTERNAL_BYTES`]. What `rockflow check` compares with the adapter's memory;
/// tests/gpu_memory.rs checks it against the allocator's own report.
pub fn device_bytes_estimate(scene: &Scene, value_bytes: u64) -> u64 {
    let n = scene.geometry.cells() as u64;
    let populations = 4 * Q as u64 * n * value_bytes;
    let solid = 4 * n.max(1);
    let immersed = !scene.particles.is_empty() || !scene.obstacle_cells.is_empty();
    let coupling = if immersed {
        let radii: Vec<f64> = scene.particles.iter().map(|p| p.radius).collect();
        super::imb::device_bytes(&radii, scene.obstacle_cells.len() as u64, n)
    } else {
        0
    };
    populations + solid + coupling + WGPU_INTERNAL_BYTES
}

/// Whether a solver of `scene` with `value_bytes`-byte populations fits `ctx`'s adapter: the
/// per-buffer and dispatch limits, the coupling's buffer limits, and the estimated total
/// against the device-local memory (where the backend reports it). Returns the estimate.
pub fn fits_device(ctx: &GpuContext, scene: &Scene, value_bytes: u64) -> Result<u64, GpuError> {
    let geo = &scene.geometry;
    let n = geo.cells() as u64;
    let buffer_bytes = POPS_PER_BUFFER as u64 * n * value_bytes;
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    if buffer_bytes > limit {
        return Err(GpuError::GridTooLarge {
            adapter: ctx.describe(),
            needed: buffer_bytes,
            limit,
        });
    }
    let workgroups = ((geo.nx as u32).div_ceil(WORKGROUP_X), geo.ny as u32);
    if workgroups.0 > ctx.limits.max_compute_workgroups_per_dimension
        || workgroups.1 > ctx.limits.max_compute_workgroups_per_dimension
    {
        return Err(GpuError::GridTooLarge {
            adapter: ctx.describe(),
            needed: workgroups.0.max(workgroups.1) as u64,
            limit: ctx.limits.max_compute_workgroups_per_dimension as u64,
        });
    }
    let radii: Vec<f64> = scene.particles.iter().map(|p| p.radius).collect();
    let (fits, why) =
        super::imb::particle_capacity(&radii, scene.obstacle_cells.len(), geo.cells(), &ctx.limits);
    if let Some(why) = why {
        return Err(GpuError::TooManyParticles {
            adapter: ctx.describe(),
            first_excess: fits,
            max: fits,
            count: radii.len(),
            why,
        });
    }
    let needed = device_bytes_estimate(scene, value_bytes);
    if let Some(available) = ctx.device_local_bytes {
        if needed > available {
            return Err(GpuError::OutOfDeviceMemory {
                adapter: ctx.describe(),
                needed,
                cells: n,
                per_cell: 4 * Q as u64 * value_bytes + 4,
                available,
            });
        }
    }
    Ok(needed)
}

/// Copy bandwidth (bytes read + written per second) of the plain copy kernel.
pub fn copy_bandwidth(ctx: &GpuContext, seconds: f64) -> f64 {
    let dev = &ctx.device;
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    let bytes = (256u64 << 20).min(limit) / 16 * 16;
    let make = || {
        dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("copy bench"),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        })
    };
    let (src, dst) = (make(), make());
    let pipe = pipeline(dev, "copy", shadergen::COPY_SHADER);
    let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("copy"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &[entry(0, &src), entry(1, &dst)],
    });
    let vec4s = (bytes / 16) as u32;
    let groups = vec4s.div_ceil(256);
    let max = ctx.limits.max_compute_workgroups_per_dimension;
    let (gx, gy) = if groups <= max {
        (groups, 1)
    } else {
        (max, groups.div_ceil(max))
    };
    let run = |reps: u32| {
        let mut enc = dev.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipe);
            pass.set_bind_group(0, &group, &[]);
            for _ in 0..reps {
                pass.dispatch_workgroups(gx, gy, 1);
            }
        }
        ctx.queue.submit([enc.finish()]);
        let _ = dev.poll(wgpu::PollType::wait_indefinitely());
    };
    run(1);
    let mut reps = 0u32;
    let t = std::time::Instant::now();
    while t.elapsed().as_secs_f64() < seconds || reps < 3 {
        run(4);
        reps += 4;
    }
    2.0 * bytes as f64 * reps as f64 / t.elapsed().as_secs_f64()
}
