//! The device plumbing every GPU kernel shares (wgpu `examples/`: the device is set up once,
//! apart from the work): buffers, bind groups, pipelines, read-backs, the population layout
//! conversions, the workgroup grid, and what `rockflow check` and `rockflow bench` ask of a
//! device (its memory estimate, whether a scene fits, its copy bandwidth).

use super::context::GpuContext;
use super::shadergen::{self, POPS_PER_BUFFER, WORKGROUP_X};
use super::GpuError;
use crate::lattice::Q;
use crate::real::Real;
use crate::scene::Scene;

/// Population buffers (three populations each).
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

/// A 2-D grid of workgroups within the per-dimension limit: `n` threads in workgroups of 64,
/// or with `one_per_item`, `n` workgroups.
pub(crate) fn dispatch_size(n: u64, one_per_item: bool, max_dim: u32) -> (u32, u32) {
    let groups = if one_per_item { n } else { n.div_ceil(64) }.max(1);
    let x = groups.min(max_dim as u64);
    (x as u32, groups.div_ceil(x) as u32)
}

pub(crate) fn storage(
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

pub(crate) fn group(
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

pub(crate) fn numbered<'a>(bufs: &[&'a wgpu::Buffer]) -> Vec<(u32, &'a wgpu::Buffer)> {
    bufs.iter()
        .enumerate()
        .map(|(b, &x)| (b as u32, x))
        .collect()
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
        super::layout::device_bytes(&radii, scene.obstacle_cells.len() as u64, n)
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
    let (fits, why) = super::layout::particle_capacity(
        &radii,
        scene.obstacle_cells.len(),
        geo.cells(),
        &ctx.limits,
    );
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
