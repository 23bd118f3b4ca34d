//! Flux probes on the GPU (`probe_main` of shaders/collide_stream.wgsl, the twin of
//! src/coupling/probes.rs::evaluate): each probe's Σ w (1 − ε)·u·n is reduced on the device
//! from the current state and the device's covered cells, so a flux sample reads back one
//! number per probe.

use super::imb::GpuImb;
use super::GpuError;
use crate::coupling::FluxProbe;
use crate::real::Real;

/// The registered probes' buffers and pipeline.
pub struct GpuProbes {
    pipe: wgpu::ComputePipeline,
    /// Group 0 (the current state, solid fraction, parameters) for each parity.
    groups0: [wgpu::BindGroup; 2],
    group1: wgpu::BindGroup,
    group2: wgpu::BindGroup,
    out: wgpu::Buffer,
    staging: wgpu::Buffer,
    count: u32,
    out_bytes: u64,
}

fn buffer(
    dev: &wgpu::Device,
    label: &str,
    bytes: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    // Storage bindings must not be empty.
    let padded;
    let contents = if bytes.len() < 16 {
        padded = [bytes, &[0u8; 16][..16 - bytes.len()]].concat();
        &padded[..]
    } else {
        bytes
    };
    dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents,
        usage,
    })
}

fn bind<'a>(binding: u32, buf: &'a wgpu::Buffer) -> wgpu::BindGroupEntry<'a> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

/// The buffers `GpuProbes::new` binds besides its own.
pub struct ProbeInputs<'a> {
    /// The three distribution buffers of set 0 and of set 1.
    pub sets: [[&'a wgpu::Buffer; 3]; 2],
    pub solid: &'a wgpu::Buffer,
    pub params: &'a wgpu::Buffer,
    /// The device's covered cells, when the scene has discs.
    pub imb: Option<&'a GpuImb>,
}

/// The device tables of flux probes given per case (one list per case, grids `nx` wide), in
/// `probe_main`'s form: every probe's pieces (cells, weights), its offsets into them, its
/// normal and its case, and each case's range of probes. A single run has one case.
pub struct ProbeLists<T> {
    pub cells: Vec<u32>,
    pub weights: Vec<T>,
    pub offsets: Vec<u32>,
    pub normals: Vec<T>,
    pub case_of: Vec<u32>,
    pub ranges: Vec<std::ops::Range<usize>>,
}

impl<T: Real> ProbeLists<T> {
    pub fn new<'a>(lists: impl IntoIterator<Item = &'a [FluxProbe]>, nx: usize) -> Self {
        let mut t = Self {
            cells: Vec::new(),
            weights: Vec::new(),
            offsets: vec![0],
            normals: Vec::new(),
            case_of: Vec::new(),
            ranges: Vec::new(),
        };
        for (case, list) in lists.into_iter().enumerate() {
            t.ranges.push(t.case_of.len()..t.case_of.len() + list.len());
            for p in list {
                for (c, w) in p.pieces(nx) {
                    t.cells.push(c as u32);
                    t.weights.push(T::lit(w));
                }
                t.offsets.push(t.cells.len() as u32);
                t.normals.extend(p.normal().map(T::lit));
                t.case_of.push(case as u32);
            }
        }
        t
    }
}

impl GpuProbes {
    /// Uploads the probes' cells, weights and normals; returns the probes and the bytes
    /// uploaded.
    pub fn new<T: Real>(
        dev: &wgpu::Device,
        collide_source: &str,
        inputs: &ProbeInputs,
        probes: &[FluxProbe],
        nx: usize,
    ) -> Result<(Self, u64), GpuError> {
        let ProbeLists {
            cells,
            weights,
            offsets,
            normals,
            ..
        } = ProbeLists::<T>::new([probes], nx);
        let storage = wgpu::BufferUsages::STORAGE;
        let count = probes.len() as u32;
        let has_discs = u32::from(inputs.imb.is_some());
        let params = [count, has_discs, 0, 0];
        let b_cells = buffer(dev, "probe cells", bytemuck::cast_slice(&cells), storage);
        let b_weights = buffer(
            dev,
            "probe weights",
            bytemuck::cast_slice(&weights),
            storage,
        );
        let b_offsets = buffer(
            dev,
            "probe offsets",
            bytemuck::cast_slice(&offsets),
            storage,
        );
        let b_normals = buffer(
            dev,
            "probe normals",
            bytemuck::cast_slice(&normals),
            storage,
        );
        let b_params = buffer(
            dev,
            "probe params",
            bytemuck::cast_slice(&params),
            wgpu::BufferUsages::UNIFORM,
        );
        let out_bytes = (probes.len() * std::mem::size_of::<T>()) as u64;
        let out = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("probe out"),
            size: out_bytes.max(16),
            usage: storage | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("probe staging"),
            size: out_bytes.max(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let uploaded = [
            std::mem::size_of_val(cells.as_slice()),
            std::mem::size_of_val(weights.as_slice()),
            std::mem::size_of_val(offsets.as_slice()),
            std::mem::size_of_val(normals.as_slice()),
            std::mem::size_of_val(&params),
        ]
        .iter()
        .sum::<usize>() as u64;

        let pipe = super::solver::pipeline_entry(dev, "probes", collide_source, "probe_main");
        let layout0 = pipe.get_bind_group_layout(0);
        let groups0 = [0, 1].map(|c| {
            let s = &inputs.sets[c];
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("probe state"),
                layout: &layout0,
                entries: &[
                    bind(0, s[0]),
                    bind(1, s[1]),
                    bind(2, s[2]),
                    bind(6, inputs.solid),
                    bind(7, inputs.params),
                ],
            })
        });
        // Without discs the coverage bindings get placeholders the kernel never reads: one
        // each (`cell_count` is read-write, the others read-only), each sized for one `Entry`
        // (20 bytes), the smallest binding the layout accepts.
        let placeholders = [0; 3].map(|_| buffer(dev, "no coverage", &[0; 32], storage));
        let (entries, count_buf, slots) = match inputs.imb {
            Some(imb) => (&imb.entries, &imb.cell_count, &imb.cell_slots),
            None => (&placeholders[0], &placeholders[1], &placeholders[2]),
        };
        let group1 = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("probe coverage"),
            layout: &pipe.get_bind_group_layout(1),
            entries: &[bind(0, entries), bind(2, count_buf), bind(3, slots)],
        });
        let group2 = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("probes"),
            layout: &pipe.get_bind_group_layout(2),
            entries: &[
                bind(0, &b_cells),
                bind(1, &b_weights),
                bind(2, &b_offsets),
                bind(3, &b_normals),
                bind(4, &out),
                bind(5, &b_params),
            ],
        });
        Ok((
            Self {
                pipe,
                groups0,
                group1,
                group2,
                out,
                staging,
                count,
                out_bytes,
            },
            uploaded,
        ))
    }

    /// Records the reduction of every probe over the state of parity `current`.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, current: usize) {
        if self.count == 0 {
            return;
        }
        pass.set_pipeline(&self.pipe);
        pass.set_bind_group(0, &self.groups0[current], &[]);
        pass.set_bind_group(1, &self.group1, &[]);
        pass.set_bind_group(2, &self.group2, &[]);
        pass.dispatch_workgroups(self.count, 1, 1);
    }

    pub fn record_copy(&self, enc: &mut wgpu::CommandEncoder) {
        if self.out_bytes > 0 {
            enc.copy_buffer_to_buffer(&self.out, 0, &self.staging, 0, self.out_bytes);
        }
    }

    /// The probes' fluxes (waits for the submission that copied them).
    pub fn read<T: Real>(&self, dev: &wgpu::Device) -> Result<Vec<f64>, GpuError> {
        if self.count == 0 {
            return Ok(Vec::new());
        }
        let bytes = super::solver::map_read(dev, &self.staging)?;
        let v: Vec<T> = bytemuck::pod_collect_to_vec(&bytes[..self.out_bytes as usize]);
        Ok(v.into_iter().map(|x| x.to_f64_lossless()).collect())
    }

    /// The probes' fluxes as the reduction leaves them (`out_bytes` of them).
    pub fn out(&self) -> &wgpu::Buffer {
        &self.out
    }

    /// Bytes one sample reads back.
    pub fn out_bytes(&self) -> u64 {
        self.out_bytes
    }
}
