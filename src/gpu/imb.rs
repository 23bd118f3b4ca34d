//! The immersed moving boundary on the GPU: after the plain collide–stream dispatch, the
//! `covered_main` entry of the same shader recomputes the listed covered cells with the
//! partially saturated collision (src/fluid/imb.rs on the CPU), then `reduce_forces` sums
//! each disc's cell forces, so a step downloads three floats per disc. The covered-cell list
//! and the disc kinematics are built on the CPU (with the DEM) and uploaded each step.

use super::shadergen::{self, WORKGROUP_X};
use crate::fluid::imb::{Coverage, DiscState, NO_PARTICLE};
use crate::fluid::Geometry;

/// Covered-cell entry as the shader reads it.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct CoveredGpu {
    cell: u32,
    id0: u32,
    id1: u32,
    eps0: f32,
    eps1: f32,
}

/// GPU buffers and pipelines of the coupling.
pub struct GpuImb {
    covered_pipe: wgpu::ComputePipeline,
    reduce_pipe: wgpu::ComputePipeline,
    /// covered_main's group 0 for each parity (its own auto layout).
    groups0: [wgpu::BindGroup; 2],
    group1: wgpu::BindGroup,
    reduce_group: wgpu::BindGroup,
    covered: wgpu::Buffer,
    discs: wgpu::Buffer,
    cell_force: wgpu::Buffer,
    couple: wgpu::Buffer,
    offsets: wgpu::Buffer,
    pairs: wgpu::Buffer,
    pub disc_force: wgpu::Buffer,
    capacity: usize,
    count: u32,
    n_discs: usize,
}

fn storage(dev: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

impl GpuImb {
    /// `step_buffers[c]` are the eight group-0 buffers of parity c, in binding order.
    pub fn new(
        dev: &wgpu::Device,
        collide_source: &str,
        step_buffers: [[&wgpu::Buffer; 8]; 2],
        n_discs: usize,
    ) -> Self {
        let covered_pipe =
            super::solver::pipeline_entry(dev, "covered", collide_source, "covered_main");
        let reduce_pipe = super::solver::pipeline_entry(
            dev,
            "reduce_forces",
            shadergen::REDUCE_FORCES_SHADER,
            "main",
        );
        let layout0 = covered_pipe.get_bind_group_layout(0);
        let groups0 = [0, 1].map(|c| {
            let entries: Vec<wgpu::BindGroupEntry> = step_buffers[c]
                .iter()
                .enumerate()
                .map(|(b, buf)| entry(b as u32, buf))
                .collect();
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("covered step"),
                layout: &layout0,
                entries: &entries,
            })
        });
        let capacity = 1024;
        let covered = storage(
            dev,
            "covered",
            (capacity * 20) as u64,
            wgpu::BufferUsages::empty(),
        );
        let discs = storage(
            dev,
            "discs",
            (n_discs * 24) as u64,
            wgpu::BufferUsages::empty(),
        );
        let cell_force = storage(
            dev,
            "cell force",
            (capacity * 24) as u64,
            wgpu::BufferUsages::empty(),
        );
        let couple = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("couple params"),
            size: 16,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let offsets = storage(
            dev,
            "disc offsets",
            ((n_discs + 1) * 4) as u64,
            wgpu::BufferUsages::empty(),
        );
        let pairs = storage(
            dev,
            "disc pairs",
            (capacity * 2 * 4) as u64,
            wgpu::BufferUsages::empty(),
        );
        let disc_force = storage(
            dev,
            "disc force",
            (n_discs * 12) as u64,
            wgpu::BufferUsages::COPY_SRC,
        );
        let (group1, reduce_group) = Self::groups(
            dev,
            &covered_pipe,
            &reduce_pipe,
            &covered,
            &discs,
            &cell_force,
            &couple,
            &offsets,
            &pairs,
            &disc_force,
        );
        Self {
            covered_pipe,
            reduce_pipe,
            groups0,
            group1,
            reduce_group,
            covered,
            discs,
            cell_force,
            couple,
            offsets,
            pairs,
            disc_force,
            capacity,
            count: 0,
            n_discs,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn groups(
        dev: &wgpu::Device,
        covered_pipe: &wgpu::ComputePipeline,
        reduce_pipe: &wgpu::ComputePipeline,
        covered: &wgpu::Buffer,
        discs: &wgpu::Buffer,
        cell_force: &wgpu::Buffer,
        couple: &wgpu::Buffer,
        offsets: &wgpu::Buffer,
        pairs: &wgpu::Buffer,
        disc_force: &wgpu::Buffer,
    ) -> (wgpu::BindGroup, wgpu::BindGroup) {
        let g1 = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("coupling"),
            layout: &covered_pipe.get_bind_group_layout(1),
            entries: &[
                entry(0, covered),
                entry(1, discs),
                entry(2, cell_force),
                entry(3, couple),
            ],
        });
        let gr = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("reduce"),
            layout: &reduce_pipe.get_bind_group_layout(0),
            entries: &[
                entry(0, cell_force),
                entry(1, offsets),
                entry(2, pairs),
                entry(3, disc_force),
            ],
        });
        (g1, gr)
    }

    /// Uploads the covered cells (growing the buffers when needed) and the disc kinematics;
    /// returns the bytes written.
    pub fn upload(
        &mut self,
        dev: &wgpu::Device,
        queue: &wgpu::Queue,
        cov: &Coverage,
        discs: &[DiscState],
        geo: &Geometry,
    ) -> u64 {
        let mut list = Vec::new();
        let mut per_disc: Vec<Vec<u32>> = vec![Vec::new(); self.n_discs];
        for (y, row) in cov.rows.iter().enumerate() {
            for c in row {
                let e = list.len() as u32;
                list.push(CoveredGpu {
                    cell: c.x + (geo.nx * y) as u32,
                    id0: c.ids[0],
                    id1: c.ids[1],
                    eps0: c.eps[0],
                    eps1: c.eps[1],
                });
                for s in 0..2 {
                    if c.ids[s] != NO_PARTICLE {
                        per_disc[c.ids[s] as usize].push(e * 2 + s as u32);
                    }
                }
            }
        }
        if list.len() > self.capacity {
            self.capacity = list.len().next_power_of_two();
            self.covered = storage(
                dev,
                "covered",
                (self.capacity * 20) as u64,
                wgpu::BufferUsages::empty(),
            );
            self.cell_force = storage(
                dev,
                "cell force",
                (self.capacity * 24) as u64,
                wgpu::BufferUsages::empty(),
            );
            self.pairs = storage(
                dev,
                "disc pairs",
                (self.capacity * 2 * 4) as u64,
                wgpu::BufferUsages::empty(),
            );
            let (g1, gr) = Self::groups(
                dev,
                &self.covered_pipe,
                &self.reduce_pipe,
                &self.covered,
                &self.discs,
                &self.cell_force,
                &self.couple,
                &self.offsets,
                &self.pairs,
                &self.disc_force,
            );
            self.group1 = g1;
            self.reduce_group = gr;
        }
        let mut offsets = Vec::with_capacity(self.n_discs + 1);
        let mut pairs = Vec::new();
        offsets.push(0u32);
        for d in &per_disc {
            pairs.extend_from_slice(d);
            offsets.push(pairs.len() as u32);
        }
        let kin: Vec<f32> = discs
            .iter()
            .flat_map(|d| {
                [d.pos[0], d.pos[1], d.vel[0], d.vel[1], d.omega, d.radius].map(|v| v as f32)
            })
            .collect();
        self.count = list.len() as u32;
        if !list.is_empty() {
            queue.write_buffer(&self.covered, 0, bytemuck::cast_slice(&list));
        }
        if !pairs.is_empty() {
            queue.write_buffer(&self.pairs, 0, bytemuck::cast_slice(&pairs));
        }
        queue.write_buffer(&self.offsets, 0, bytemuck::cast_slice(&offsets));
        queue.write_buffer(&self.discs, 0, bytemuck::cast_slice(&kin));
        queue.write_buffer(
            &self.couple,
            0,
            bytemuck::cast_slice(&[self.count, 0, 0, 0]),
        );
        (std::mem::size_of_val(list.as_slice())
            + std::mem::size_of_val(pairs.as_slice())
            + std::mem::size_of_val(offsets.as_slice())
            + std::mem::size_of_val(kin.as_slice())
            + 16) as u64
    }

    /// Records the covered-cell pass (after the plain step of parity `current`) and the force
    /// reduction.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, current: usize) {
        if self.count > 0 {
            pass.set_pipeline(&self.covered_pipe);
            pass.set_bind_group(0, &self.groups0[current], &[]);
            pass.set_bind_group(1, &self.group1, &[]);
            pass.dispatch_workgroups(self.count.div_ceil(WORKGROUP_X), 1, 1);
        }
        pass.set_pipeline(&self.reduce_pipe);
        pass.set_bind_group(0, &self.reduce_group, &[]);
        pass.dispatch_workgroups((self.n_discs as u32).div_ceil(64).max(1), 1, 1);
    }

    pub fn force_bytes(&self) -> u64 {
        (self.n_discs * 12) as u64
    }
}

/// Bytes per disc in the disc buffer (x, y, vx, vy, ω, R) and per covered-cell entry
/// (the entry itself and its two force slots).
const DISC_BYTES: u64 = 24;
const COVERED_ENTRY_BYTES: u64 = 20 + 24;

/// How many of `radii` (cells) the device's buffers and dispatch limits can hold on a grid of
/// `cells`: every disc's worst-case covered cells, π(R + 1.5)², must fit one covered list
/// (rounded up to a power of two, as it grows) and one dispatch; the disc buffers must fit a
/// storage binding. Returns the count that fits and the first limit hit, if any.
pub fn particle_capacity(
    radii: &[f64],
    cells: usize,
    limits: &wgpu::Limits,
) -> (usize, Option<String>) {
    let binding = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    let max_entries_by_bytes = binding / COVERED_ENTRY_BYTES;
    let max_entries_by_dispatch =
        limits.max_compute_workgroups_per_dimension as u64 * WORKGROUP_X as u64;
    let mut covered = 0u64;
    for (k, r) in radii.iter().enumerate() {
        if (k as u64 + 1) * DISC_BYTES > binding {
            return (k, Some(format!("disc buffer limit {binding} bytes")));
        }
        if (k as u64 + 1).div_ceil(64) > limits.max_compute_workgroups_per_dimension as u64 {
            return (k, Some("force-reduction dispatch limit".into()));
        }
        covered = (covered + (std::f64::consts::PI * (r + 1.5) * (r + 1.5)).ceil() as u64)
            .min(cells as u64);
        if covered.next_power_of_two() > max_entries_by_bytes {
            return (k, Some(format!("covered-cell list limit {binding} bytes")));
        }
        if covered > max_entries_by_dispatch {
            return (k, Some("covered-cell dispatch limit".into()));
        }
    }
    (radii.len(), None)
}

#[cfg(test)]
mod capacity_tests {
    use super::*;

    #[test]
    fn capacity_names_the_first_disc_that_does_not_fit() {
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: 1 << 16,
            max_buffer_size: 1 << 20,
            ..wgpu::Limits::default()
        };
        // 65 536 / 44 = 1489 entries → 1024 after power-of-two growth; a disc of R = 2 may
        // cover ⌈π·3.5²⌉ = 39 cells, so 1024 / 39 = 26 discs fit.
        let radii = vec![2.0; 100];
        let (fits, why) = particle_capacity(&radii, 1 << 20, &limits);
        assert_eq!(fits, 26);
        assert!(why.unwrap().contains("covered-cell list"));
        // A small grid bounds the covered cells whatever the disc count.
        let (fits, why) = particle_capacity(&radii, 1000, &limits);
        assert_eq!((fits, why), (100, None));
    }
}
