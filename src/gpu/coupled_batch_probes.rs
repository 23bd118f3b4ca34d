//! The flux probes of every case of a coupled ensemble in one dispatch (issue 9, item 2's
//! probes over item 3's batch): `probe_main` of the batched collide–stream source
//! (`shadergen::batch_collide_source`, entered per probe by `PROBE_BATCH_REWRITE`), so each
//! probe is its single run's `super::probes::GpuProbes` reduction over its case's state and
//! covered cells — the same pieces, weights, summation order and ε — and one read-back
//! returns all cases' fluxes. The probes of all cases are concatenated in case order; the
//! case of probe p is written after the probes' offsets (`offsets[count + 1 + p]`).

use super::coupled_batch::buf;
use super::coupled_batch_step::BatchStep;
use super::probes::ProbeLists;
use super::solver::{buffer_init, entry, pipeline_entry, BUFFERS};
use crate::coupling::FluxProbe;
use crate::real::Real;
use std::ops::Range;

/// The concatenated probes of a coupled ensemble's cases on the device.
pub struct BatchProbes {
    pipe: wgpu::ComputePipeline,
    /// Group 0 (populations, solid, parameters, control rows, flip) for flip 0 and 1.
    groups0: [wgpu::BindGroup; 2],
    group1: wgpu::BindGroup,
    group2: wgpu::BindGroup,
    out: wgpu::Buffer,
    /// The probes of case c are `ranges[c]` of the concatenated list.
    ranges: Vec<Range<usize>>,
    count: u32,
    value_bytes: u64,
}

/// A storage table of at least 16 bytes (bindings must not be empty).
fn table(dev: &wgpu::Device, label: &str, raw: &[u8], usage: wgpu::BufferUsages) -> wgpu::Buffer {
    let mut raw = raw.to_vec();
    raw.resize(raw.len().max(16), 0);
    buffer_init(dev, label, &raw, usage)
}

impl BatchProbes {
    /// The batched probe kernel of `step` (compiled once per ensemble: the tables change with
    /// every case's `set_probes`, the kernel does not).
    pub fn pipeline<T: Real>(dev: &wgpu::Device, step: &BatchStep<T>) -> wgpu::ComputePipeline {
        pipeline_entry(dev, "batch coupled probes", &step.source, "probe_main")
    }

    /// The probes of every case (`probes[c]`, grids `nx` wide) over `step`'s buffers, for the
    /// kernel `pipe` ([`BatchProbes::pipeline`]); returns them and the bytes uploaded.
    pub fn new<T: Real>(
        dev: &wgpu::Device,
        pipe: &wgpu::ComputePipeline,
        step: &BatchStep<T>,
        probes: &[Vec<FluxProbe>],
        nx: usize,
    ) -> (Self, u64) {
        let ProbeLists {
            cells,
            weights,
            mut offsets,
            normals,
            case_of,
            ranges,
        } = ProbeLists::<T>::new(probes.iter().map(|l| l.as_slice()), nx);
        // Each probe's case after the offsets (read by `enter_probe_case`).
        offsets.extend(case_of);
        let count = ranges.last().map_or(0, |r| r.end) as u32;
        let storage = wgpu::BufferUsages::STORAGE;
        let raw: [&[u8]; 4] = [
            bytemuck::cast_slice(&cells),
            bytemuck::cast_slice(&weights),
            bytemuck::cast_slice(&offsets),
            bytemuck::cast_slice(&normals),
        ];
        let params = [count, 1, 0, 0];
        let uploaded = raw.iter().map(|r| r.len() as u64).sum::<u64>() + 16;
        let bufs = raw.map(|r| table(dev, "batch probe table", r, storage));
        let uniform = table(
            dev,
            "batch probe params",
            bytemuck::cast_slice(&params),
            wgpu::BufferUsages::UNIFORM,
        );
        let value_bytes = std::mem::size_of::<T>() as u64;
        let out = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("batch probe out"),
            size: (count as u64 * value_bytes).max(16),
            usage: storage | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let pipe = pipe.clone();
        let cover = |i| step.cover().buffer(i);
        let groups0 = [0, 1].map(|t| {
            let mut e: Vec<_> = (0..BUFFERS)
                .map(|b| entry(b as u32, &step.pops[b]))
                .collect();
            e.extend([entry(6, cover(buf::SOLID)), entry(7, &step.params)]);
            e.extend([entry(8, cover(buf::CONTROL)), entry(9, &step.flips[t])]);
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("batch probe state"),
                layout: &pipe.get_bind_group_layout(0),
                entries: &e,
            })
        });
        let group1 = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("batch probe coverage"),
            layout: &pipe.get_bind_group_layout(1),
            entries: &[
                entry(0, cover(buf::ENTRIES)),
                entry(2, cover(buf::CELL_COUNT)),
                entry(3, cover(buf::CELL_SLOTS)),
            ],
        });
        let mut e: Vec<_> = bufs
            .iter()
            .enumerate()
            .map(|(k, b)| entry(k as u32, b))
            .collect();
        e.extend([entry(4, &out), entry(5, &uniform)]);
        let group2 = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("batch probes"),
            layout: &pipe.get_bind_group_layout(2),
            entries: &e,
        });
        let probes = Self {
            pipe,
            groups0,
            group1,
            group2,
            out,
            ranges,
            count,
            value_bytes,
        };
        (probes, uploaded)
    }

    /// Records every probe's reduction, each over the half its case's control row and `flip`
    /// name (the covered cells of the discs' current states must be rasterised before).
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, flip: usize) {
        if self.count == 0 {
            return;
        }
        pass.set_pipeline(&self.pipe);
        pass.set_bind_group(0, &self.groups0[flip % 2], &[]);
        pass.set_bind_group(1, &self.group1, &[]);
        pass.set_bind_group(2, &self.group2, &[]);
        pass.dispatch_workgroups(self.count, 1, 1);
    }

    /// The fluxes as the reduction leaves them, and their bytes (one value per probe).
    pub fn out(&self) -> (&wgpu::Buffer, u64) {
        (&self.out, self.count as u64 * self.value_bytes)
    }

    /// The probes of case `case` in the concatenated list.
    pub fn range(&self, case: usize) -> Range<usize> {
        self.ranges[case].clone()
    }
}
