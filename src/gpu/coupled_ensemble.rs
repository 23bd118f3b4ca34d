//! Coupled cases in a GPU ensemble (issue 9, item 3): K cases with discs (fixed rocks of the
//! immersed boundary and moving discs) of one grid and compiled variant, stepped in lock-step on
//! one device. Per batch step: one submission records every active case's coupled step
//! (rasterisation of the moving discs, collide–stream, the covered cells' collision, the
//! per-disc force reduction: [`GpuSolver::record_coupled_step`]) and the copy of all K cases'
//! per-disc forces into one staging buffer; one wait reads them all back; the K DEMs run on
//! the CPU, one rayon task per case ([`crate::coupling::CaseDem::after_fluid_step`], the
//! coupled step's DEM part as `CoupledSolver` runs it alone); one queue write uploads all K
//! cases' moving-disc states, copied into each case's disc-state buffer at the start of the
//! next step's submission. The K cases' guards go in one submission with one wait, and so do
//! their flux probes (cached until a state changes); their snapshots are recorded into the
//! next submission.
//!
//! Each case is a [`CoupledCase`], a [`FluidBackend`] that takes its case's DEM
//! ([`FluidBackend::attach_dem`]), so the run loop, meters, outputs, guard and checkpoints of
//! every case are those of a single run. Stepping is deferred as in the fluid-only ensemble
//! (`super::ensemble`): `step` books coupled steps, and the first call needing a state (guard,
//! sample, snapshot, download, the DEM's discs) runs the booked steps of every case, step by
//! step, the cases with nothing booked left out.
//!
//! Each case keeps the buffers, pipelines and bind groups of its own [`GpuSolver`], and its
//! commands in a batch step are those of its single run's step, so its numbers are the single
//! run's exactly (tests/gpu_ensemble.rs). What is batched is the host side: one submit, one
//! wait, one read-back and one upload per batch step for all K. The dispatches stay one per
//! case and kernel (the kernels of a case index its own buffers); merging them into one
//! dispatch per kernel (case = workgroup z, as `collide_stream_batch.wgsl` does for
//! fluid-only cases) is not done here yet: `super::coupled_batch` holds its design, layout
//! and batched rasteriser, not wired in.

use super::context::GpuContext;
use super::solver::{map_read, GpuSolver};
use super::GpuError;
use crate::coupling::probes::FluxProbe;
use crate::coupling::{
    Changed, FluidBackend, ParticleSystem, SharedDem, State, StateRef, Transfer,
};
use crate::fluid::imb::DiscState;
use crate::fluid::macroscopic::BadCell;
use crate::real::Real;
use crate::scene::Scene;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Steps of fixed-rock-only cases recorded into one submission at most (as a single run).
const STEPS_PER_SUBMIT: u64 = 256;

/// Whether a scene can join a coupled ensemble: it has discs (fixed rocks, moving discs).
pub fn coupled(scene: &Scene) -> bool {
    !scene.particles.is_empty()
}

/// The compiled variant of a coupled scene (its grid, operator, law, walls, solids, discs);
/// scenes of equal variants go into one ensemble.
pub fn variant_of(scene: &Scene, f64: bool) -> super::shadergen::ShaderVariant {
    super::shadergen::ShaderVariant {
        discs: true,
        ..super::ensemble::variant_of(scene, f64)
    }
}

/// The shared state of a coupled ensemble; each [`CoupledCase`] holds it behind one mutex.
struct Ensemble<T: Real> {
    ctx: GpuContext,
    /// Each case's lattice and coupling on the device.
    solvers: Vec<GpuSolver<T>>,
    /// Each case's DEM, once its coupled solver has attached it.
    dems: Vec<Option<SharedDem>>,
    /// Whether each case has moving discs (else no DEM runs and only the last step's forces of
    /// a submission are read).
    moving: Vec<bool>,
    /// Coupled steps each case asked for, and steps run.
    requested: Vec<u64>,
    stepped: Vec<u64>,
    /// Each case's per-disc forces in `staging`: byte offset and length.
    force_at: Vec<(u64, u64)>,
    staging: wgpu::Buffer,
    /// All cases' moving-disc states of the last DEM step, one queue write.
    upload: wgpu::Buffer,
    /// Copies of `upload` into the cases' disc-state buffers not yet recorded: (case, from,
    /// to, bytes). Recorded at the start of the next submission (a batch step, the probes,
    /// the guards, a restore); dropped for a case whose discs are written anew (`cover`).
    pending: Vec<(usize, u64, u64, u64)>,
    /// Cases whose snapshot was asked for and not yet copied: recorded at the start of the
    /// next submission, before anything changes a state.
    pending_snapshots: Vec<usize>,
    /// The disc states each case's coupling got at set-up (its coupled solver's first `cover`
    /// is then already done).
    initial: Vec<Option<Vec<DiscState>>>,
    /// The batch steps' own traffic (each solver counts the rest: set-up, guards, snapshots,
    /// probes, downloads).
    transfer: Transfer,
    /// A failed batch step fails every later call of every case.
    error: Option<String>,
    /// Counts the changes of any case's state (lattice or discs); the caches hold at one.
    epoch: u64,
    /// Each case's guard limit as last used (NaN: none yet), and the flags of every case's
    /// guard at an epoch.
    limits: Vec<f64>,
    guard_cache: Option<(u64, Vec<bool>)>,
    /// The fluxes of every case's probes at an epoch (None: a case without probes).
    probe_cache: Option<(u64, Vec<Option<Vec<f64>>>)>,
}

/// One case of a coupled ensemble: a fluid backend for its own run.
pub struct CoupledCase<T: Real> {
    shared: Arc<Mutex<Ensemble<T>>>,
    case: usize,
    cases: usize,
    /// The last download.
    host_state: State,
}

/// Builds the coupled ensemble of `scenes` (with discs, all of one [`variant_of`]) on `ctx`:
/// one backend per scene, in order. Each case's coupling gets its scene's initial disc states.
pub fn coupled_ensemble<T: Real>(
    ctx: GpuContext,
    scenes: &[&Scene],
) -> Result<Vec<CoupledCase<T>>, GpuError> {
    let f64 = T::WGSL == "f64";
    let base = variant_of(scenes[0], f64);
    assert!(
        scenes
            .iter()
            .all(|s| coupled(s) && variant_of(s, f64) == base),
        "a coupled ensemble's scenes have discs and share one variant"
    );
    let k = scenes.len();
    let (mut solvers, initial) = case_solvers::<T>(&ctx, scenes)?;
    let (mut force_at, mut at) = (Vec::with_capacity(k), 0u64);
    for s in &mut solvers {
        let bytes = s.imb_mut().expect("coupled").force_bytes();
        force_at.push((at, bytes));
        at += bytes;
    }
    let moving_bytes: u64 = scenes
        .iter()
        .map(|s| s.particles.iter().filter(|p| !p.fixed).count() as u64)
        .sum::<u64>()
        * super::imb::DISC_STATE_BYTES;
    let buffer = |label: &str, size: u64, usage| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage,
            mapped_at_creation: false,
        })
    };
    use wgpu::BufferUsages as U;
    let staging = buffer("ensemble forces", at, U::MAP_READ | U::COPY_DST);
    let upload = buffer(
        "ensemble disc states",
        moving_bytes,
        U::COPY_SRC | U::COPY_DST,
    );
    let ens = Ensemble::<T> {
        ctx,
        solvers,
        dems: vec![None; k],
        moving: scenes
            .iter()
            .map(|s| s.particles.iter().any(|p| !p.fixed))
            .collect(),
        requested: vec![0; k],
        stepped: vec![0; k],
        force_at,
        staging,
        upload,
        pending: Vec::new(),
        pending_snapshots: Vec::new(),
        initial,
        transfer: Transfer::default(),
        error: None,
        epoch: 0,
        limits: vec![f64::NAN; k],
        guard_cache: None,
        probe_cache: None,
    };
    let shared = Arc::new(Mutex::new(ens));
    Ok((0..k)
        .map(|case| CoupledCase {
            shared: shared.clone(),
            case,
            cases: k,
            host_state: State::F32(Vec::new()),
        })
        .collect())
}

/// The cases' solvers and the disc states their couplings got at set-up.
type CaseSolvers<T> = (Vec<GpuSolver<T>>, Vec<Option<Vec<DiscState>>>);

/// Each scene's own solver on the shared device, its coupling given the scene's initial disc
/// states (what its coupled solver's first `cover` would upload), and those states.
fn case_solvers<T: Real>(ctx: &GpuContext, scenes: &[&Scene]) -> Result<CaseSolvers<T>, GpuError> {
    let (mut solvers, mut initial) = (Vec::new(), Vec::new());
    for s in scenes {
        let mut solver = GpuSolver::<T>::new(ctx.clone(), s)?;
        let discs = ParticleSystem::from_scene(s).expect("discs").discs();
        // A GPU solver's cover only writes the queue: it does not fail.
        solver.cover(&discs, Changed::All).expect("a GPU cover");
        solvers.push(solver);
        initial.push(Some(discs));
    }
    Ok((solvers, initial))
}

/// What one batch step's DEMs hand back per case: the discs to re-cover (when they moved)
/// and the DEM's time.
type DemResult = (usize, Option<Vec<DiscState>>, Duration);

impl<T: Real> Ensemble<T> {
    /// Runs the booked steps of every case (step by step while any case has moving discs);
    /// a failure is kept and fails every later call.
    fn flush(&mut self) -> anyhow::Result<()> {
        if let Some(e) = &self.error {
            anyhow::bail!("the coupled ensemble failed: {e}");
        }
        let r = self.run_booked();
        if let Err(e) = &r {
            self.error = Some(format!("{e:#}"));
        }
        r
    }

    fn run_booked(&mut self) -> anyhow::Result<()> {
        loop {
            let active: Vec<usize> = (0..self.solvers.len())
                .filter(|&j| self.requested[j] > self.stepped[j])
                .collect();
            let Some(least) = active
                .iter()
                .map(|&j| self.requested[j] - self.stepped[j])
                .min()
            else {
                break;
            };
            // The DEM needs the forces of every step; fixed rocks only need the last one.
            let n = if active.iter().any(|&j| self.moving[j]) {
                1
            } else {
                least.min(STEPS_PER_SUBMIT)
            };
            self.batch_step(&active, n)?;
        }
        Ok(())
    }

    /// `n` coupled steps of the `active` cases: one submission, one read-back of all their
    /// forces, their DEMs, one upload of their moved discs.
    fn batch_step(&mut self, active: &[usize], n: u64) -> anyhow::Result<()> {
        let t0 = Instant::now();
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for &j in active {
                for _ in 0..n {
                    self.solvers[j].record_coupled_step(&mut pass);
                }
            }
        }
        for &j in active {
            let (at, bytes) = self.force_at[j];
            let imb = self.solvers[j].imb_mut().expect("coupled");
            enc.copy_buffer_to_buffer(imb.disc_force_buffer(), 0, &self.staging, at, bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
        let raw = map_read(&self.ctx.device, &self.staging)?;
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += self.staging.size();
        for &j in active {
            self.stepped[j] += n;
        }
        self.epoch += 1;
        let t1 = Instant::now();
        let moved = self.run_dems(active, &raw)?;
        let t2 = Instant::now();
        self.stage_uploads(&moved);
        let upload = t2.elapsed();
        for &(j, _, dem) in &moved {
            let d = self.dems[j].as_ref().expect("attached");
            let mut d = d.lock().expect("a DEM step panicked");
            d.split.add(t1 - t0, dem, upload);
        }
        Ok(())
    }

    /// The DEM part of the coupled step of each active case from its forces in `raw`, one
    /// rayon task per case.
    fn run_dems(&self, active: &[usize], raw: &[u8]) -> anyhow::Result<Vec<DemResult>> {
        use rayon::prelude::*;
        let jobs: Vec<(usize, SharedDem)> = active
            .iter()
            .map(|&j| {
                let d = self.dems[j].clone();
                d.map(|d| (j, d))
                    .ok_or_else(|| anyhow::anyhow!("case {j} of a coupled ensemble has no DEM"))
            })
            .collect::<anyhow::Result<_>>()?;
        Ok(jobs
            .into_par_iter()
            .map(|(j, dem)| {
                let (at, bytes) = self.force_at[j];
                let floats: Vec<f32> =
                    bytemuck::pod_collect_to_vec(&raw[at as usize..(at + bytes) as usize]);
                let forces: Vec<[f64; 3]> = floats
                    .chunks_exact(3)
                    .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
                    .collect();
                let t = Instant::now();
                let moved = dem.lock().expect("DEM").after_fluid_step(&forces);
                (j, moved, t.elapsed())
            })
            .collect())
    }

    /// Writes the moved discs' states of all cases with one queue write; their copies into
    /// place are recorded at the start of the next submission.
    fn stage_uploads(&mut self, moved: &[DemResult]) {
        let mut all = Vec::new();
        for (j, discs, _) in moved {
            let Some(discs) = discs else { continue };
            let imb = self.solvers[*j].imb_mut().expect("coupled");
            for (to, raw) in imb.state_records(discs, Changed::Moving) {
                let bytes = raw.len() as u64;
                self.pending.push((*j, all.len() as u64, to, bytes));
                all.extend_from_slice(&raw);
            }
        }
        if !all.is_empty() {
            self.ctx.queue.write_buffer(&self.upload, 0, &all);
            self.transfer.upload_bytes += all.len() as u64;
        }
    }

    /// Records the pending snapshots and the pending copies of the uploaded disc states.
    fn record_pending(&mut self, enc: &mut wgpu::CommandEncoder) {
        for j in std::mem::take(&mut self.pending_snapshots) {
            self.solvers[j].record_copy_set(enc, false);
        }
        for (j, from, to, bytes) in std::mem::take(&mut self.pending) {
            let imb = self.solvers[j].imb_mut().expect("coupled");
            enc.copy_buffer_to_buffer(&self.upload, from, imb.disc_state_buffer(), to, bytes);
        }
    }

    /// The guard flag of `case` with limit `mach_limit`: from the last guard submission when
    /// no state changed since and the case's limit is the same, else from a new one over all
    /// cases (each case's guard kernel, one submit, one wait reading back K flags).
    fn guard(&mut self, case: usize, mach_limit: f64) -> anyhow::Result<bool> {
        self.flush()?;
        if let Some((epoch, flags)) = &self.guard_cache {
            if *epoch == self.epoch && self.limits[case] == mach_limit {
                return Ok(flags[case]);
            }
        }
        self.limits[case] = mach_limit;
        for l in self.limits.iter_mut().filter(|l| l.is_nan()) {
            *l = mach_limit;
        }
        let k = self.solvers.len() as u64;
        let staging = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ensemble guard read-back"),
            size: 16 * k,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        for (j, s) in self.solvers.iter_mut().enumerate() {
            let flag = s.record_guard(&mut enc, self.limits[j]);
            enc.copy_buffer_to_buffer(flag, 0, &staging, 16 * j as u64, 16);
        }
        self.ctx.queue.submit([enc.finish()]);
        let raw = map_read(&self.ctx.device, &staging)?;
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += 16 * k;
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(&raw);
        let flags: Vec<bool> = (0..k as usize).map(|j| words[4 * j] != 0).collect();
        let bad = flags[case];
        self.guard_cache = Some((self.epoch, flags));
        Ok(bad)
    }

    /// The fluxes of `case`'s probes: from the last probe submission when no state changed
    /// since, else from a new one over every case's probes (one submit, one wait).
    fn probe_fluxes(&mut self, case: usize) -> anyhow::Result<Vec<f64>> {
        self.flush()?;
        if let Some((epoch, values)) = &self.probe_cache {
            if *epoch == self.epoch {
                return Ok(values[case].clone().unwrap_or_default());
            }
        }
        let dev = self.ctx.device.clone();
        let mut enc = dev.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        // Each case's fluxes into its own staging buffer: mapped together, one wait.
        let mut staged = Vec::with_capacity(self.solvers.len());
        for s in &mut self.solvers {
            staged.push(s.record_probes(&mut enc).map(|(out, bytes)| {
                let staging = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("ensemble probe read-back"),
                    size: bytes,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                enc.copy_buffer_to_buffer(out, 0, &staging, 0, bytes);
                staging
            }));
        }
        self.ctx.queue.submit([enc.finish()]);
        let buffers: Vec<&wgpu::Buffer> = staged.iter().flatten().collect();
        let raw = map_read_all(&dev, &buffers)?;
        let mut raw = raw.into_iter();
        let values: Vec<Option<Vec<f64>>> = staged
            .iter()
            .map(|b| {
                b.as_ref().map(|_| {
                    let v: Vec<T> = bytemuck::pod_collect_to_vec(&raw.next().expect("mapped"));
                    v.into_iter().map(|x| x.to_f64_lossless()).collect()
                })
            })
            .collect();
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += buffers.iter().map(|b| b.size()).sum::<u64>();
        let mine = values[case].clone().unwrap_or_default();
        self.probe_cache = Some((self.epoch, values));
        Ok(mine)
    }

    /// Submits the pending copies and snapshots (with `restore`, then `case`'s return to its
    /// snapshot), when there is anything to submit.
    fn commit_pending(&mut self, restore: Option<usize>) {
        if self.pending.is_empty() && self.pending_snapshots.is_empty() && restore.is_none() {
            return;
        }
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        if let Some(j) = restore {
            self.solvers[j].record_copy_set(&mut enc, true);
            self.epoch += 1;
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
    }
}

/// Maps several MAP_READ buffers with one wait for the device, and copies their contents out.
fn map_read_all(dev: &wgpu::Device, bufs: &[&wgpu::Buffer]) -> Result<Vec<Vec<u8>>, GpuError> {
    let err = |e: &dyn std::fmt::Display| GpuError::Readback(e.to_string());
    let waits: Vec<_> = bufs
        .iter()
        .map(|b| {
            let (tx, rx) = std::sync::mpsc::channel();
            b.map_async(wgpu::MapMode::Read, .., move |r| {
                let _ = tx.send(r);
            });
            rx
        })
        .collect();
    dev.poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| err(&e))?;
    let mut out = Vec::with_capacity(bufs.len());
    for (b, rx) in bufs.iter().zip(waits) {
        rx.recv().map_err(|e| err(&e))?.map_err(|e| err(&e))?;
        out.push(b.get_mapped_range(..).map_err(|e| err(&e))?.to_vec());
        b.unmap();
    }
    Ok(out)
}

impl<T: Real> CoupledCase<T> {
    fn ens(&self) -> MutexGuard<'_, Ensemble<T>> {
        self.shared
            .lock()
            .expect("a coupled ensemble case panicked")
    }

    /// The case's own solver, after every booked step has run.
    fn with<R>(&self, f: impl FnOnce(&mut GpuSolver<T>) -> anyhow::Result<R>) -> anyhow::Result<R> {
        let mut ens = self.ens();
        ens.flush()?;
        f(&mut ens.solvers[self.case])
    }
}

impl<T: Real> FluidBackend for CoupledCase<T> {
    /// Books `steps` coupled steps (DEM included), run with the other cases' when a state is
    /// needed.
    fn step(&mut self, steps: u64, _forces: bool) -> anyhow::Result<()> {
        let mut ens = self.ens();
        anyhow::ensure!(
            ens.dems[self.case].is_some(),
            "a coupled ensemble case steps only with its DEM attached"
        );
        ens.requested[self.case] += steps;
        Ok(())
    }
    fn disc_forces(&mut self) -> anyhow::Result<Vec<[f64; 3]>> {
        anyhow::bail!("a coupled ensemble case hands its forces to its DEM itself")
    }
    fn cover(&mut self, discs: &[DiscState], changed: Changed) -> anyhow::Result<()> {
        let case = self.case;
        let mut ens = self.ens();
        ens.flush()?;
        if changed == Changed::All && ens.initial[case].as_deref() == Some(discs) {
            // Uploaded at set-up.
            ens.initial[case] = None;
            return Ok(());
        }
        ens.initial[case] = None;
        ens.epoch += 1;
        // The discs written now supersede the case's pending copies (every moving disc).
        ens.pending.retain(|p| p.0 != case);
        ens.solvers[case].cover(discs, changed)
    }
    /// Booked, and copied at the start of the ensemble's next submission.
    fn snapshot(&mut self) -> anyhow::Result<()> {
        let mut ens = self.ens();
        ens.flush()?;
        if !ens.pending_snapshots.contains(&self.case) {
            ens.pending_snapshots.push(self.case);
        }
        Ok(())
    }
    fn restore(&mut self) -> anyhow::Result<()> {
        let mut ens = self.ens();
        ens.flush()?;
        ens.commit_pending(Some(self.case));
        Ok(())
    }
    fn download(&mut self) -> anyhow::Result<StateRef<'_>> {
        // Kept in the case: the state outlives the lock.
        self.host_state = self.with(|s| Ok(s.download()?.to_owned()))?;
        Ok(match &self.host_state {
            State::F32(v) => StateRef::F32(v),
            State::F64(v) => StateRef::F64(v),
        })
    }
    fn upload(&mut self, state: &State) -> anyhow::Result<()> {
        let mut ens = self.ens();
        ens.flush()?;
        // A queue write lands before the next submission's copies: those go first.
        ens.commit_pending(None);
        ens.epoch += 1;
        ens.solvers[self.case].upload(state)
    }
    /// Every case's guard in one submission; the failing cell is then searched on the case's
    /// own (its solver's guard and download).
    fn guard(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        if !self.ens().guard(self.case, mach_limit)? {
            return Ok(None);
        }
        self.with(|s| s.guard(mach_limit))
    }
    fn set_probes(&mut self, probes: &[FluxProbe]) -> anyhow::Result<()> {
        self.ens().probe_cache = None;
        self.with(|s| s.set_probes(probes))
    }
    /// Every case's probes in one submission; one wait reads back all their fluxes.
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>> {
        self.ens().probe_fluxes(self.case)
    }
    /// The whole ensemble's traffic (all K cases): per batch step, not per case.
    fn transfer(&self) -> Transfer {
        let ens = self.ens();
        ens.solvers
            .iter()
            .map(|s| s.transfer())
            .fold(ens.transfer, |a, b| a + b)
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
    fn attach_dem(&mut self, dem: &SharedDem) -> bool {
        self.ens().dems[self.case] = Some(dem.clone());
        true
    }
    fn settle(&self) {
        // A failure is kept in the ensemble and returned by the next fallible call.
        let _ = self.ens().flush();
    }
}
