//! The GPU solver: ping-pong distribution buffers (three storage buffers of three populations
//! each, layout `[i % 3][y][x]`), two pre-built bind groups picked by step parity, the
//! collide–stream pipeline, the stability guard, and device-side snapshots.

use super::context::GpuContext;
use super::imb::GpuImb;
use super::shadergen::{self, ShaderVariant, POPS_PER_BUFFER, WORKGROUP_X};
use super::GpuError;
use crate::backend::{IntoState, Solver, State, TimeSplit};
use crate::case::Precision;
use crate::coupling::{ParticleRow, ParticleSystem};
use crate::fluid::cpu::initial_state;
use crate::fluid::geometry::Geometry;
use crate::fluid::imb::{coverage_fraction, Coverage};
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::fluid::FluidModel;
use crate::lattice::Q;
use crate::real::Real;
use crate::scene::Scene;
use std::marker::PhantomData;

const BUFFERS: usize = Q / POPS_PER_BUFFER;

/// Builds the GPU solver in the case's precision.
pub fn create(
    ctx: GpuContext,
    scene: &Scene,
    precision: Precision,
) -> anyhow::Result<Box<dyn Solver>> {
    Ok(match precision {
        Precision::F32 => Box::new(GpuSolver::<f32>::new(ctx, scene)?),
        Precision::F64 => Box::new(GpuSolver::<f64>::new(ctx, scene)?),
    })
}

/// CPU layout `[y][i][x]` → GPU layout: buffer b holds `[i % 3][y][x]` for i = 3b..3b+2.
fn to_gpu_layout<T: Real>(f: &[T], nx: usize, ny: usize) -> [Vec<T>; BUFFERS] {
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

fn from_gpu_layout<T: Real>(bufs: &[Vec<T>; BUFFERS], nx: usize, ny: usize) -> Vec<T> {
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
    particles: Option<ParticleSystem>,
    coverage: Coverage,
    particle_snapshot: crate::dem::DemState,
    /// fluid = GPU step + covered cells + force reduction + readback; coverage = rebuild and
    /// upload; dem = the DEM substeps on the CPU.
    split: TimeSplit,
    _real: PhantomData<T>,
}

impl<T: Real> GpuSolver<T> {
    pub fn new(ctx: GpuContext, scene: &Scene) -> Result<Self, GpuError> {
        let geo = scene.geometry.clone();
        let model = scene.derived.model.clone();
        let n = geo.cells() as u64;
        let buffer_bytes = POPS_PER_BUFFER as u64 * n * std::mem::size_of::<T>() as u64;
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
        let (fits, why) = super::imb::particle_capacity(&radii, geo.cells(), &ctx.limits);
        if let Some(why) = why {
            return Err(GpuError::TooManyParticles {
                adapter: ctx.describe(),
                first_excess: fits,
                max: fits,
                count: radii.len(),
                why,
            });
        }
        let variant = ShaderVariant::new(
            &geo,
            model.collision,
            model.rheology.kind(),
            T::WGSL == "f64",
        );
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
        let particles = ParticleSystem::from_scene(scene);
        let mut coverage = Coverage::default();
        let imb = particles.as_ref().map(|ps| {
            coverage = ps.coverage(&geo);
            let bufs = |c: usize| {
                [
                    &sets[c][0],
                    &sets[c][1],
                    &sets[c][2],
                    &sets[1 - c][0],
                    &sets[1 - c][1],
                    &sets[1 - c][2],
                    &solid,
                    &params,
                ]
            };
            let mut imb = GpuImb::new(
                dev,
                &collide_source,
                [bufs(0), bufs(1)],
                ps.dem.particles.len(),
            );
            imb.upload(dev, &ctx.queue, &coverage, &ps.discs(), &geo);
            imb
        });
        let particle_snapshot = particles
            .as_ref()
            .map_or_else(Default::default, |p| p.dem.save());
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
            particles,
            coverage,
            particle_snapshot,
            split: TimeSplit::default(),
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

    /// One coupled step: collide–stream, covered cells, force reduction; then the DEM on the
    /// CPU with the downloaded forces, and the new covered cells uploaded.
    fn coupled_step(&mut self) -> Result<(), GpuError> {
        let t0 = std::time::Instant::now();
        let imb = self.imb.as_ref().expect("coupled");
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.collide);
            pass.set_bind_group(0, &self.step_groups[self.current], &[]);
            pass.dispatch_workgroups(self.workgroups.0, self.workgroups.1, 1);
            imb.record(&mut pass, self.current);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.current = 1 - self.current;
        let bytes = self.read_bytes(&imb.disc_force, imb.force_bytes())?;
        let raw: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        let forces: Vec<[f64; 3]> = raw
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect();
        let t1 = std::time::Instant::now();
        let ps = self.particles.as_mut().expect("coupled");
        let moved = ps.apply_forces(&forces);
        let t2 = std::time::Instant::now();
        if moved {
            self.refresh_coverage();
        }
        self.split.record(t0, t1, t2);
        Ok(())
    }

    /// Rebuilds the covered cells from the disc positions and uploads them with the kinematics.
    fn refresh_coverage(&mut self) {
        let (Some(ps), Some(imb)) = (&self.particles, &mut self.imb) else {
            return;
        };
        self.coverage = ps.coverage(&self.geometry);
        let discs = ps.discs();
        imb.upload(
            &self.ctx.device,
            &self.ctx.queue,
            &self.coverage,
            &discs,
            &self.geometry,
        );
    }

    /// Copies `size` bytes of `src` to the host.
    fn read_bytes(&self, src: &wgpu::Buffer, size: u64) -> Result<Vec<u8>, GpuError> {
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

    /// The state in CPU layout.
    pub fn download(&self) -> Result<Vec<T>, GpuError> {
        let mut bufs: [Vec<T>; BUFFERS] = Default::default();
        for (b, buf) in bufs.iter_mut().enumerate() {
            let bytes = self.read_bytes(&self.sets[self.current][b], self.buffer_bytes)?;
            *buf = bytemuck::pod_collect_to_vec(&bytes);
        }
        Ok(from_gpu_layout(&bufs, self.geometry.nx, self.geometry.ny))
    }

    fn copy_set(&self, from: &[wgpu::Buffer; BUFFERS], to: &[wgpu::Buffer; BUFFERS]) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        for b in 0..BUFFERS {
            enc.copy_buffer_to_buffer(&from[b], 0, &to[b], 0, self.buffer_bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Runs the guard kernel; true when some cell failed it.
    fn guard_flags(&self, mach_limit: f64) -> Result<bool, GpuError> {
        let lim2 = (mach_limit * mach_limit / 3.0) as f32;
        let rho0 = self.model.density as f32;
        self.ctx.queue.write_buffer(
            &self.guard_limit,
            0,
            bytemuck::cast_slice(&[lim2, rho0, 0.0, 0.0]),
        );
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.guard_result, 0, None);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.guard);
            pass.set_bind_group(0, &self.guard_groups[self.current], &[]);
            pass.dispatch_workgroups(self.workgroups.0, self.workgroups.1, 1);
        }
        self.ctx.queue.submit([enc.finish()]);
        let bytes = self.read_bytes(&self.guard_result, 16)?;
        Ok(bytemuck::pod_read_unaligned::<u32>(&bytes[..4]) != 0)
    }
}

fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

fn buffer_init(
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

impl<T: Real + IntoState> Solver for GpuSolver<T> {
    fn advance(&mut self, steps: u64) -> anyhow::Result<()> {
        if self.imb.is_some() {
            for _ in 0..steps {
                self.coupled_step()?;
            }
            return Ok(());
        }
        // Bound the commands per submission so a long advance does not build a huge buffer.
        let mut left = steps;
        while left > 0 {
            let n = left.min(256);
            self.submit_steps(n);
            left -= n;
        }
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.copy_set(&self.sets[self.current], &self.snapshot);
        if let Some(ps) = &self.particles {
            self.particle_snapshot = ps.dem.save();
        }
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        self.copy_set(&self.snapshot, &self.sets[self.current]);
        if let Some(ps) = &mut self.particles {
            ps.dem.restore(&self.particle_snapshot);
            self.refresh_coverage();
        }
        Ok(())
    }
    fn particle_rows(&self) -> Vec<ParticleRow> {
        self.particles.as_ref().map_or(Vec::new(), |p| p.rows())
    }
    fn section_flux(&mut self, y: usize, normal: [f64; 2]) -> anyhow::Result<f64> {
        // The whole state comes back: cheap on the small grids of passing studies, and the
        // sampling interval (flux.sample_every) bounds the cost.
        let f = self.download()?;
        let u = macroscopic::row_velocity(&f, &self.geometry, &self.model, y);
        let nx = self.geometry.nx;
        let eps = if self.particles.is_some() {
            crate::fluid::imb::row_coverage_fraction(&self.coverage, y, nx)
        } else {
            vec![0.0; nx]
        };
        Ok(macroscopic::row_flux(&u, &eps, normal))
    }
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        self.particles
            .as_ref()
            .map(|_| coverage_fraction(&self.coverage, self.geometry.nx, self.geometry.ny))
    }
    fn particle_radii(&self) -> Vec<f64> {
        self.particles.as_ref().map_or(Vec::new(), |p| {
            p.dem.particles.iter().map(|q| q.radius).collect()
        })
    }
    fn time_split(&self) -> TimeSplit {
        self.split
    }
    fn check(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        if !self.guard_flags(mach_limit)? {
            return Ok(None);
        }
        let f = self.download()?;
        Ok(macroscopic::find_instability(
            &f,
            &self.geometry,
            self.model.density,
            mach_limit,
        ))
    }
    fn macroscopic(&mut self) -> anyhow::Result<Macroscopic> {
        let f = self.download()?;
        Ok(macroscopic::macroscopic(&f, &self.geometry, &self.model))
    }
    fn total_mass(&mut self) -> anyhow::Result<f64> {
        Ok(macroscopic::total_mass(
            &self.download()?,
            &self.geometry,
            self.model.density,
        ))
    }
    fn state(&mut self) -> anyhow::Result<State> {
        Ok(T::into_state(self.download()?))
    }
    fn backend(&self) -> &'static str {
        "gpu"
    }
    fn adapter(&self) -> String {
        self.ctx.describe()
    }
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
