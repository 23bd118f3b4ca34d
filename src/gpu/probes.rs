//! The flux probes of every case of a batch in one dispatch: `probe_main` of
//! shaders/lbm_step.wgsl, one workgroup per probe, over the concatenated probes of all cases
//! in case order (the case of probe p is written after the probes' offsets,
//! `offsets[count + 1 + p]`), so one read-back returns all cases' fluxes; each probe's pieces,
//! weights, summation order and ε do not depend on its batch-mates.

use super::cover::buf;
use super::device::{buffer_init, entry, pipeline_entry};
use super::step::BatchStep;
use crate::coupling::FluxProbe;
use crate::real::Real;
use std::ops::Range;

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

/// The concatenated probes of a batch's cases on the device.
pub struct BatchProbes {
    pipe: wgpu::ComputePipeline,
    /// Group 0 (populations, solid, parameters, control rows, flip) for flip 0 and 1.
    groups0: [wgpu::BindGroup; 2],
    /// The covered cells' entries and slots (variants with covered cells).
    group1: Option<wgpu::BindGroup>,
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
        let params = [count, 0, 0, 0];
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
        let groups0 = [0, 1].map(|t| step.state_group(dev, &pipe, t));
        let group1 = step.cover().map(|cover| {
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("batch probe coverage"),
                layout: &pipe.get_bind_group_layout(1),
                entries: &[
                    entry(0, cover.buffer(buf::ENTRIES)),
                    entry(2, cover.buffer(buf::CELL_COUNT)),
                    entry(3, cover.buffer(buf::CELL_SLOTS)),
                ],
            })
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
        if let Some(g) = &self.group1 {
            pass.set_bind_group(1, g, &[]);
        }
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
