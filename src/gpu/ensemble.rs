//! Ensembles on the GPU (issue 9, item 3): K fluid-only cases of one compiled variant (same
//! grid, collision operator, rheology law, walls, solids, precision) stepped as one. Their
//! populations live in one set of buffers, each case in its own block, with a per-case
//! parameter table (relaxation rates, body force, ρ0, the rheology's coefficients: whatever
//! differs between the cases); one dispatch per kernel and step serves all K (workgroup z is
//! the case, `shaders/collide_stream_batch.wgsl`), one guard dispatch with one read-back
//! flags all K (`shaders/guard_batch.wgsl`), and one probe dispatch with one read-back gives
//! every case's flux probes (`batch_probe_main`).
//!
//! Each case is an [`EnsembleCase`], a [`FluidBackend`] of its own, so the run loop, the meters,
//! the outputs and the guard of every case are those of a single run. Stepping is deferred:
//! `step` only books the steps a case asks for, and the first call that needs a state (guard,
//! sample, snapshot, download) runs the booked steps of every case at once. A case that has
//! nothing booked (stopped: unstable, finished) is masked out of the dispatch; it keeps its
//! populations, which stay in whichever half of the ping-pong pair held them (`phase`).
//!
//! The numbers of a case are those of the same case in its own [`super::solver::GpuSolver`]: the
//! same generated arithmetic, only indexed through the case's block.

use super::context::GpuContext;
use super::probes::ProbeLists;
use super::shadergen::{self, ShaderVariant, POPS_PER_BUFFER, WORKGROUP_X};
use super::solver::{
    buffer_init, entry, from_gpu_layout, map_read, pipeline_entry, to_gpu_layout, BUFFERS,
};
use super::GpuError;
use crate::coupling::probes::FluxProbe;
use crate::coupling::{Changed, FluidBackend, State, StateRef, Transfer};
use crate::fluid::cpu::initial_state;
use crate::fluid::geometry::Geometry;
use crate::fluid::imb::DiscState;
use crate::fluid::macroscopic::{self, BadCell};
use crate::fluid::FluidModel;
use crate::lattice::Q;
use crate::real::Real;
use crate::scene::Scene;
use std::sync::{Arc, Mutex, MutexGuard};

/// Steps recorded into one submission at most.
const STEPS_PER_SUBMIT: u64 = 256;
/// u32 words per case in the control table (`CaseControl`: step, phase, -, -).
const CONTROL_WORDS: usize = 4;

/// Whether a scene can join a fluid-only ensemble: no discs and no immersed obstacle cells.
pub fn fluid_only(scene: &Scene) -> bool {
    scene.particles.is_empty() && scene.obstacle_cells.is_empty()
}

/// The compiled variant of a fluid-only scene in precision f64 / f32 (unbatched); scenes of
/// equal variants can share an ensemble.
pub fn variant_of(scene: &Scene, f64: bool) -> ShaderVariant {
    let m = &scene.derived.model;
    ShaderVariant::new(&scene.geometry, m.collision, m.rheology.kind(), f64)
}

/// The device objects of an ensemble: set up once, then only bound and copied.
struct Device {
    /// Per population group: [half][case][i % 3][y][x].
    pops: [wgpu::Buffer; BUFFERS],
    /// Per population group: [case][i % 3][y][x], the last state known good.
    snapshot: [wgpu::Buffer; BUFFERS],
    solid: wgpu::Buffer,
    params: wgpu::Buffer,
    control: wgpu::Buffer,
    limits: wgpu::Buffer,
    guard_result: wgpu::Buffer,
    step: wgpu::ComputePipeline,
    /// step_groups[t]: flip = t (the parity of the dispatch within its submission).
    step_groups: [wgpu::BindGroup; 2],
    guard: wgpu::ComputePipeline,
    guard_group: wgpu::BindGroup,
}

/// The shared state of an ensemble; each [`EnsembleCase`] holds it behind one mutex.
struct Ensemble<T: Real> {
    ctx: GpuContext,
    dev: Device,
    cases: usize,
    /// Bytes of one case block in one population buffer.
    block_bytes: u64,
    workgroups: (u32, u32),
    rho0: Vec<f64>,
    /// Which half of `pops` holds each case's state.
    half: Vec<u32>,
    /// Steps each case asked for, and steps dispatched.
    requested: Vec<u64>,
    stepped: Vec<u64>,
    /// The control table as last written (None: not written yet).
    control: Option<Vec<[u32; CONTROL_WORDS]>>,
    /// Each case's guard limit as last written (NaN: none yet).
    limits: Vec<f64>,
    /// Counts the changes of any case's state; the guard flags of `guard_cache` hold at one.
    epoch: u64,
    guard_cache: Option<(u64, Vec<bool>)>,
    /// Cases whose snapshot was asked for and not yet copied: the copies of all of them go in
    /// one submission, before anything changes a state.
    pending_snapshots: Vec<usize>,
    /// Each case's flux probes; their device tables (None: to be built at the next sample)
    /// and the fluxes of all probes at one epoch.
    probes: Vec<Vec<FluxProbe>>,
    probe_tables: Option<ProbeTables>,
    probe_cache: Option<(u64, Vec<f64>)>,
    /// The batched probe kernel, kept from set-up to build `probe_tables`.
    probe_pipe: wgpu::ComputePipeline,
    /// The whole ensemble's traffic.
    transfer: Transfer,
    _real: std::marker::PhantomData<T>,
}

/// One case of an ensemble: a fluid backend for its own run.
pub struct EnsembleCase<T: Real> {
    shared: Arc<Mutex<Ensemble<T>>>,
    case: usize,
    cases: usize,
    geometry: Geometry,
    model: FluidModel,
    host_state: Vec<T>,
}

/// Builds the ensemble of `scenes` (fluid-only, all of one variant) on `ctx`: one backend per
/// scene, in order.
pub fn ensemble<T: Real>(
    ctx: GpuContext,
    scenes: &[&Scene],
) -> Result<Vec<EnsembleCase<T>>, GpuError> {
    let f64 = T::WGSL == "f64";
    let base = variant_of(scenes[0], f64);
    assert!(
        scenes
            .iter()
            .all(|s| fluid_only(s) && variant_of(s, f64) == base),
        "an ensemble's scenes are fluid-only and share one variant"
    );
    let variant = ShaderVariant {
        batch: Some(scenes.len() as u32),
        ..base
    };
    let (dev, setup_bytes) = device::<T>(&ctx, scenes, &variant)?;
    let probe_pipe = pipeline_entry(
        &ctx.device,
        "ensemble probes",
        &shadergen::batch_collide_source(&variant),
        "batch_probe_main",
    );
    let cells = scenes[0].geometry.cells() as u64;
    let k = scenes.len();
    let ens = Ensemble::<T> {
        ctx,
        dev,
        cases: k,
        block_bytes: POPS_PER_BUFFER as u64 * cells * std::mem::size_of::<T>() as u64,
        workgroups: (variant.nx.div_ceil(WORKGROUP_X), variant.ny),
        rho0: scenes.iter().map(|s| s.derived.model.density).collect(),
        half: vec![0; k],
        requested: vec![0; k],
        stepped: vec![0; k],
        control: None,
        limits: vec![f64::NAN; k],
        epoch: 0,
        guard_cache: None,
        pending_snapshots: Vec::new(),
        probes: vec![Vec::new(); k],
        probe_tables: None,
        probe_cache: None,
        probe_pipe,
        transfer: Transfer {
            upload_bytes: setup_bytes,
            ..Default::default()
        },
        _real: std::marker::PhantomData,
    };
    let shared = Arc::new(Mutex::new(ens));
    Ok(scenes
        .iter()
        .enumerate()
        .map(|(case, s)| EnsembleCase {
            shared: shared.clone(),
            case,
            cases: k,
            geometry: s.geometry.clone(),
            model: s.derived.model.clone(),
            host_state: Vec::new(),
        })
        .collect())
}

/// The device buffers and pipelines of an ensemble, with the initial states, solid fractions
/// and parameter tables uploaded; returns them and the bytes uploaded.
fn device<T: Real>(
    ctx: &GpuContext,
    scenes: &[&Scene],
    v: &ShaderVariant,
) -> Result<(Device, u64), GpuError> {
    let k = scenes.len() as u64;
    let cells = scenes[0].geometry.cells() as u64;
    let block_bytes = POPS_PER_BUFFER as u64 * cells * std::mem::size_of::<T>() as u64;
    let limit = ctx
        .limits
        .max_storage_buffer_binding_size
        .min(ctx.limits.max_buffer_size);
    if 2 * k * block_bytes > limit {
        return Err(GpuError::GridTooLarge {
            adapter: ctx.describe(),
            needed: 2 * k * block_bytes,
            limit,
        });
    }
    let d = &ctx.device;
    let usage =
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST;
    let make = |label: &str, size: u64| {
        d.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        })
    };
    let pops = std::array::from_fn(|b| make(&format!("ensemble f {b}"), 2 * k * block_bytes));
    let snapshot =
        std::array::from_fn(|b| make(&format!("ensemble snapshot {b}"), k * block_bytes));
    let mut bytes = initial_states::<T>(ctx, scenes, &pops, block_bytes);
    let (solid, params) = (solid_table(scenes, v.solids), param_table::<T>(scenes));
    bytes +=
        (std::mem::size_of_val(solid.as_slice()) + std::mem::size_of_val(params.as_slice())) as u64;
    let storage = wgpu::BufferUsages::STORAGE;
    let solid = buffer_init(d, "ensemble solid", bytemuck::cast_slice(&solid), storage);
    let params = buffer_init(d, "ensemble params", bytemuck::cast_slice(&params), storage);
    let control = make("ensemble control", 16 * k);
    let limits = make("ensemble guard limits", 16 * k);
    let guard_result = make("ensemble guard result", (4 * k).max(16));
    let flips = [0u32, 1].map(|t| {
        let u = wgpu::BufferUsages::UNIFORM;
        buffer_init(d, "ensemble flip", bytemuck::cast_slice(&[t, 0, 0, 0]), u)
    });
    let step = pipeline_entry(
        d,
        "ensemble collide_stream",
        &shadergen::batch_collide_source(v),
        "main",
    );
    let guard = pipeline_entry(
        d,
        "ensemble guard",
        &shadergen::batch_guard_source(v),
        "main",
    );
    let step_groups = [0, 1].map(|t| {
        let mut e: Vec<_> = (0..BUFFERS).map(|b| entry(b as u32, &pops[b])).collect();
        e.extend([entry(6, &solid), entry(7, &params), entry(8, &control)]);
        e.push(entry(9, &flips[t]));
        d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("ensemble step"),
            layout: &step.get_bind_group_layout(0),
            entries: &e,
        })
    });
    let mut e: Vec<_> = (0..BUFFERS).map(|b| entry(b as u32, &pops[b])).collect();
    e.extend([entry(3, &solid), entry(4, &guard_result), entry(5, &limits)]);
    e.push(entry(6, &control));
    let guard_group = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("ensemble guard"),
        layout: &guard.get_bind_group_layout(0),
        entries: &e,
    });
    let dev = Device {
        pops,
        snapshot,
        solid,
        params,
        control,
        limits,
        guard_result,
        step,
        step_groups,
        guard,
        guard_group,
    };
    Ok((dev, bytes))
}

/// Writes each case's initial state into its block of half 0; returns the bytes.
pub(super) fn initial_states<T: Real>(
    ctx: &GpuContext,
    scenes: &[&Scene],
    pops: &[wgpu::Buffer; BUFFERS],
    block_bytes: u64,
) -> u64 {
    for (case, s) in scenes.iter().enumerate() {
        let geo = &s.geometry;
        let f = initial_state::<T>(geo, s.derived.model.density, &s.initial);
        let init = to_gpu_layout(&f, geo.nx, geo.ny);
        for b in 0..BUFFERS {
            let at = case as u64 * block_bytes;
            ctx.queue
                .write_buffer(&pops[b], at, bytemuck::cast_slice(&init[b]));
        }
    }
    BUFFERS as u64 * block_bytes * scenes.len() as u64
}

/// The solid fraction of every case, one grid after another (a placeholder without solids).
fn solid_table(scenes: &[&Scene], solids: bool) -> Vec<f32> {
    if !solids {
        return vec![0.0];
    }
    scenes
        .iter()
        .flat_map(|s| s.geometry.solid_fraction.iter().copied())
        .collect()
}

/// The `Params` of every case (collide_stream.wgsl; [`shadergen::collide_params`]), in order.
pub(super) fn param_table<T: Real>(scenes: &[&Scene]) -> Vec<T> {
    scenes
        .iter()
        .flat_map(|s| shadergen::collide_params::<T>(&s.derived.model))
        .collect()
}

/// The concatenated flux probes of all cases on the device (`batch_probe_main`).
struct ProbeTables {
    group: wgpu::BindGroup,
    out: wgpu::Buffer,
    /// The probes of case j are `ranges[j]` of the concatenated list.
    ranges: Vec<std::ops::Range<usize>>,
    count: u32,
    value_bytes: u64,
}

/// The probe tables of `probes` (per case, in order) for the kernel `pipe`: the pieces, their
/// weights, each probe's offsets, normal and case; returns them and the bytes uploaded.
fn probe_tables<T: Real>(
    dev: &wgpu::Device,
    pipe: &wgpu::ComputePipeline,
    d: &Device,
    probes: &[Vec<FluxProbe>],
    nx: usize,
) -> (ProbeTables, u64) {
    let ProbeLists {
        cells,
        weights,
        offsets,
        normals,
        case_of,
        ranges,
    } = ProbeLists::<T>::new(probes.iter().map(|l| l.as_slice()), nx);
    let storage = wgpu::BufferUsages::STORAGE;
    let bytes = |v: &[u8]| {
        if v.is_empty() {
            vec![0u8; 16]
        } else {
            v.to_vec()
        }
    };
    let tables: [Vec<u8>; 5] = [
        bytes(bytemuck::cast_slice(&cells)),
        bytes(bytemuck::cast_slice(&weights)),
        bytes(bytemuck::cast_slice(&offsets)),
        bytes(bytemuck::cast_slice(&normals)),
        bytes(bytemuck::cast_slice(&case_of)),
    ];
    let uploaded = tables.iter().map(|t| t.len() as u64).sum();
    let bufs = tables.map(|t| buffer_init(dev, "ensemble probe table", &t, storage));
    let value_bytes = std::mem::size_of::<T>() as u64;
    let out = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("ensemble probe out"),
        size: (case_of.len() as u64 * value_bytes).max(16),
        usage: storage | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let mut e: Vec<_> = (0..BUFFERS).map(|b| entry(b as u32, &d.pops[b])).collect();
    e.extend([
        entry(6, &d.solid),
        entry(7, &d.params),
        entry(8, &d.control),
    ]);
    e.extend(
        bufs.iter()
            .enumerate()
            .map(|(k, b)| entry(10 + k as u32, b)),
    );
    e.push(entry(15, &out));
    let group = dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("ensemble probes"),
        layout: &pipe.get_bind_group_layout(0),
        entries: &e,
    });
    let count = case_of.len() as u32;
    let t = ProbeTables {
        group,
        out,
        ranges,
        count,
        value_bytes,
    };
    (t, uploaded)
}

impl<T: Real> Ensemble<T> {
    /// Byte offset of a case's block in half `half` of a population buffer.
    fn block(&self, case: usize, half: u32) -> u64 {
        (half as u64 * self.cases as u64 + case as u64) * self.block_bytes
    }

    /// Writes the control table where it differs from `want`.
    fn write_control(&mut self, want: Vec<[u32; CONTROL_WORDS]>) {
        if self.control.as_ref() == Some(&want) {
            return;
        }
        let words: Vec<u32> = want.iter().flatten().copied().collect();
        self.ctx
            .queue
            .write_buffer(&self.dev.control, 0, bytemuck::cast_slice(&words));
        self.transfer.upload_bytes += 4 * words.len() as u64;
        self.control = Some(want);
    }

    /// Runs the steps every case has booked: submissions of up to STEPS_PER_SUBMIT steps in
    /// which the cases with steps left are stepped and the others masked out.
    fn flush(&mut self) {
        loop {
            let left: Vec<u64> = (0..self.cases)
                .map(|j| self.requested[j] - self.stepped[j])
                .collect();
            let Some(n) = left.iter().copied().filter(|&l| l > 0).min() else {
                return;
            };
            let n = n.min(STEPS_PER_SUBMIT);
            self.commit_snapshots();
            let want = (0..self.cases)
                .map(|j| [(left[j] > 0) as u32, self.half[j], 0, 0])
                .collect();
            self.write_control(want);
            self.submit_steps(n);
            for j in (0..self.cases).filter(|&j| left[j] > 0) {
                self.stepped[j] += n;
                self.half[j] ^= (n & 1) as u32;
            }
            self.epoch += 1;
        }
    }

    /// Records `n` batched collide–stream dispatches (flip 0, 1, 0, …) into one submission.
    fn submit_steps(&mut self, n: u64) {
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.dev.step);
            for t in 0..n {
                pass.set_bind_group(0, &self.dev.step_groups[(t % 2) as usize], &[]);
                let (gx, gy) = self.workgroups;
                pass.dispatch_workgroups(gx, gy, self.cases as u32);
            }
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
    }

    /// The guard flag of `case` with limit `mach_limit`: from the last guard dispatch when no
    /// state changed since and the case's limit is the same, else from a new one over all
    /// cases (one submit, one read-back of K flags).
    fn guard(&mut self, case: usize, mach_limit: f64) -> Result<bool, GpuError> {
        self.flush();
        if let Some((epoch, flags)) = &self.guard_cache {
            if *epoch == self.epoch && self.limits[case] == mach_limit {
                return Ok(flags[case]);
            }
        }
        self.write_limits(case, mach_limit);
        self.write_phases();
        let flags = self.run_guard()?;
        self.guard_cache = Some((self.epoch, flags.clone()));
        Ok(flags[case])
    }

    /// Writes each case's current half as its `phase` (read by the guard and the probes); the
    /// step bits are kept as they are.
    fn write_phases(&mut self) {
        let want = (0..self.cases)
            .map(|j| {
                let step = self.control.as_ref().map_or(0, |c| c[j][0]);
                [step, self.half[j], 0, 0]
            })
            .collect();
        self.write_control(want);
    }

    /// The fluxes of `case`'s probes: from the last probe dispatch when no state changed
    /// since, else from a new one over every case's probes (one submit, one read-back).
    fn probe_fluxes(&mut self, case: usize, nx: usize) -> Result<Vec<f64>, GpuError> {
        self.flush();
        let fresh = matches!(&self.probe_cache, Some((e, _)) if *e == self.epoch);
        if !fresh || self.probe_tables.is_none() {
            if self.probe_tables.is_none() {
                let (t, bytes) = probe_tables::<T>(
                    &self.ctx.device,
                    &self.probe_pipe,
                    &self.dev,
                    &self.probes,
                    nx,
                );
                self.transfer.upload_bytes += bytes;
                self.probe_tables = Some(t);
            }
            self.write_phases();
            let values = self.run_probes()?;
            self.probe_cache = Some((self.epoch, values));
        }
        let range = self.probe_tables.as_ref().expect("built").ranges[case].clone();
        Ok(self.probe_cache.as_ref().expect("evaluated").1[range].to_vec())
    }

    /// One dispatch of every case's probes and the read-back of their fluxes.
    fn run_probes(&mut self) -> Result<Vec<f64>, GpuError> {
        let t = self.probe_tables.as_ref().expect("built");
        if t.count == 0 {
            return Ok(Vec::new());
        }
        let dev = &self.ctx.device;
        let size = t.count as u64 * t.value_bytes;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ensemble probe read-back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.probe_pipe);
            pass.set_bind_group(0, &t.group, &[]);
            pass.dispatch_workgroups(t.count, 1, 1);
        }
        enc.copy_buffer_to_buffer(&t.out, 0, &staging, 0, size);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = map_read(dev, &staging)?;
        let tr = &mut self.transfer;
        tr.submits += 1;
        tr.syncs += 1;
        tr.readback_bytes += size;
        let v: Vec<T> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(v.into_iter().map(|x| x.to_f64_lossless()).collect())
    }

    /// Sets `case`'s guard limit (and that of the cases with none yet) and writes the table.
    fn write_limits(&mut self, case: usize, mach_limit: f64) {
        let before = self.limits.clone();
        self.limits[case] = mach_limit;
        for l in self.limits.iter_mut().filter(|l| l.is_nan()) {
            *l = mach_limit;
        }
        if before.iter().zip(&self.limits).all(|(a, b)| a == b) {
            return;
        }
        let table: Vec<[f32; 4]> = (0..self.cases)
            .map(|j| {
                let lim2 = (self.limits[j] * self.limits[j] / 3.0) as f32;
                [lim2, self.rho0[j] as f32, 0.0, 0.0]
            })
            .collect();
        self.ctx
            .queue
            .write_buffer(&self.dev.limits, 0, bytemuck::cast_slice(&table));
        self.transfer.upload_bytes += 16 * self.cases as u64;
    }

    /// One guard dispatch over all cases and the read-back of their flags.
    fn run_guard(&mut self) -> Result<Vec<bool>, GpuError> {
        let dev = &self.ctx.device;
        let size = self.dev.guard_result.size();
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ensemble guard read-back"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        enc.clear_buffer(&self.dev.guard_result, 0, None);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.dev.guard);
            pass.set_bind_group(0, &self.dev.guard_group, &[]);
            let (gx, gy) = self.workgroups;
            pass.dispatch_workgroups(gx, gy, self.cases as u32);
        }
        enc.copy_buffer_to_buffer(&self.dev.guard_result, 0, &staging, 0, size);
        self.ctx.queue.submit([enc.finish()]);
        let bytes = map_read(dev, &staging)?;
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += 4 * self.cases as u64;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(words[..self.cases].iter().map(|&w| w != 0).collect())
    }

    /// A case's state in the CPU layout (one submit and one wait; booked as a state download).
    fn download(&mut self, case: usize, nx: usize, ny: usize) -> Result<Vec<T>, GpuError> {
        self.flush();
        let dev = &self.ctx.device;
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ensemble case read-back"),
            size: BUFFERS as u64 * self.block_bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        let at = self.block(case, self.half[case]);
        for (b, src) in self.dev.pops.iter().enumerate() {
            let to = b as u64 * self.block_bytes;
            enc.copy_buffer_to_buffer(src, at, &staging, to, self.block_bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
        let bytes = map_read(dev, &staging)?;
        self.transfer.state_bytes += BUFFERS as u64 * self.block_bytes;
        let per = self.block_bytes as usize;
        let bufs: [Vec<T>; BUFFERS] =
            std::array::from_fn(|b| bytemuck::pod_collect_to_vec(&bytes[b * per..(b + 1) * per]));
        Ok(from_gpu_layout(&bufs, nx, ny))
    }

    /// Keeps a copy of a case's current state: booked, and copied with the other cases'
    /// snapshots before the next change of any state ([`Ensemble::commit_snapshots`]).
    fn snapshot(&mut self, case: usize) {
        self.flush();
        if !self.pending_snapshots.contains(&case) {
            self.pending_snapshots.push(case);
        }
    }

    /// Copies the booked snapshots, all cases in one submission.
    fn commit_snapshots(&mut self) {
        if self.pending_snapshots.is_empty() {
            return;
        }
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        for case in std::mem::take(&mut self.pending_snapshots) {
            let (live, snap) = (self.block(case, self.half[case]), self.block(case, 0));
            for b in 0..BUFFERS {
                let (pops, saved) = (&self.dev.pops[b], &self.dev.snapshot[b]);
                enc.copy_buffer_to_buffer(pops, live, saved, snap, self.block_bytes);
            }
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
    }

    /// Returns a case to its last snapshot.
    fn restore(&mut self, case: usize) {
        self.flush();
        self.commit_snapshots();
        let (live, snap) = (self.block(case, self.half[case]), self.block(case, 0));
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        for b in 0..BUFFERS {
            let (pops, saved) = (&self.dev.pops[b], &self.dev.snapshot[b]);
            enc.copy_buffer_to_buffer(saved, snap, pops, live, self.block_bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
        self.epoch += 1;
    }

    /// Replaces a case's state (CPU layout).
    fn upload(&mut self, case: usize, f: &[T], nx: usize, ny: usize) {
        self.flush();
        self.commit_snapshots();
        let at = self.block(case, self.half[case]);
        for (b, buf) in to_gpu_layout(f, nx, ny).iter().enumerate() {
            self.ctx
                .queue
                .write_buffer(&self.dev.pops[b], at, bytemuck::cast_slice(buf));
        }
        self.transfer.upload_bytes += BUFFERS as u64 * self.block_bytes;
        self.epoch += 1;
    }
}

impl<T: Real> EnsembleCase<T> {
    fn ens(&self) -> MutexGuard<'_, Ensemble<T>> {
        self.shared.lock().expect("an ensemble case panicked")
    }

    fn download_state(&mut self) -> anyhow::Result<()> {
        let (nx, ny) = (self.geometry.nx, self.geometry.ny);
        let state = self.ens().download(self.case, nx, ny)?;
        self.host_state = state;
        Ok(())
    }
}

impl<T: Real> FluidBackend for EnsembleCase<T> {
    fn step(&mut self, steps: u64, forces: bool) -> anyhow::Result<()> {
        anyhow::ensure!(!forces, "a fluid-only ensemble case has no discs");
        self.ens().requested[self.case] += steps;
        Ok(())
    }
    fn disc_forces(&mut self) -> anyhow::Result<Vec<[f64; 3]>> {
        anyhow::bail!("a fluid-only ensemble case has no discs")
    }
    fn cover(&mut self, discs: &[DiscState], _changed: Changed) -> anyhow::Result<()> {
        anyhow::ensure!(discs.is_empty(), "a fluid-only ensemble case has no discs");
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.ens().snapshot(self.case);
        Ok(())
    }
    fn restore(&mut self) -> anyhow::Result<()> {
        self.ens().restore(self.case);
        Ok(())
    }
    fn download(&mut self) -> anyhow::Result<StateRef<'_>> {
        self.download_state()?;
        Ok(StateRef::of(&self.host_state))
    }
    fn upload(&mut self, state: &State) -> anyhow::Result<()> {
        let (nx, ny) = (self.geometry.nx, self.geometry.ny);
        let f = state.expect::<T>(Q * nx * ny)?;
        self.ens().upload(self.case, f, nx, ny);
        Ok(())
    }
    fn guard(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        if !self.ens().guard(self.case, mach_limit)? {
            return Ok(None);
        }
        self.download_state()?;
        let (geo, rho0) = (&self.geometry, self.model.density);
        Ok(macroscopic::find_instability(
            &self.host_state,
            geo,
            rho0,
            mach_limit,
        ))
    }
    fn set_probes(&mut self, probes: &[FluxProbe]) -> anyhow::Result<()> {
        let mut ens = self.ens();
        ens.probes[self.case] = probes.to_vec();
        // Built again, for every case, at the next sample.
        (ens.probe_tables, ens.probe_cache) = (None, None);
        Ok(())
    }
    /// Every case's probes reduced on the device in one dispatch; one number per probe of
    /// the batch comes back.
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>> {
        let nx = self.geometry.nx;
        Ok(self.ens().probe_fluxes(self.case, nx)?)
    }
    /// The whole ensemble's traffic (all K cases): per batch step, not per case.
    fn transfer(&self) -> Transfer {
        self.ens().transfer
    }
    fn batch_cases(&self) -> Option<usize> {
        Some(self.cases)
    }
    fn name(&self) -> &'static str {
        "gpu"
    }
    fn adapter(&self) -> String {
        self.ens().ctx.describe()
    }
    fn device_memory_bytes(&self) -> Option<u64> {
        self.ens().ctx.allocated_bytes()
    }
}
