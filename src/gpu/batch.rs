//! The GPU fluid batch: K cases of one grid and compiled variant (a single run is K = 1) in
//! one set of buffers ([`BatchStep`], layout in `super::layout`), stepped in lock-step. Per
//! batch step one submission holds one dispatch per kernel for all K (with discs: the moving
//! discs' rasterisation, collide–stream, the covered cells' collision, the per-disc force
//! sums, [`super::step::DISPATCHES_PER_STEP`]; without, the collide–stream alone, up to
//! [`STEPS_PER_SUBMIT`] steps per submission) and, with discs, one copy of all K cases'
//! per-disc forces; one wait reads them back; the K DEMs run on the CPU (the coupled loop,
//! `coupling::lockstep`); one queue write uploads all K cases' moving-disc states, copied
//! into place at the start of the next submission. Every
//! case's guard is one dispatch with one wait reading K flags, and every case's flux probes
//! one dispatch with one wait ([`BatchProbes`]); snapshots are block copies recorded into
//! the next submission.
//!
//! [`GpuBatch`] is a [`FluidBatch`]: every case's run loop, meters, outputs, guard and
//! checkpoints are those of a single run, through its `coupling::CoupledSolver`, and the
//! batch defers its steps (the coupled loop runs every case's booked steps at the first call
//! needing a state), the cases with nothing booked left out (their control rows do not
//! step). Each case's moving discs are rasterised exactly when they moved (`stale`, `live`),
//! so a case's numbers do not depend on its batch-mates (tests/gpu_ensemble.rs).
//!
//! Control rows are `[step, phase, live, 0]` with `phase` = the case's half XOR the
//! batch's step parity, so while the same cases go on stepping the rows stay as written
//! (no upload per step); the guard kernel reads `phase` alone and gets rows with the parity 0.

use super::context::GpuContext;
use super::device::map_read;
use super::layout::DISC_STATE_BYTES;
use super::probes::BatchProbes;
use super::step::{variant_of, BatchStep};
use super::GpuError;
use crate::coupling::probes::FluxProbe;
use crate::coupling::{Changed, FluidBatch, State, StateRef, Transfer};
use crate::fluid::geometry::Geometry;
use crate::fluid::imb::{Coverage, DiscState};
use crate::fluid::macroscopic::{self, BadCell};
use crate::fluid::FluidModel;
use crate::lattice::Q;
use crate::real::Real;
use crate::scene::Scene;

/// Steps recorded into one submission at most when no case has moving discs.
pub const STEPS_PER_SUBMIT: u64 = 256;

/// A control row: step, phase, live, 0.
type Row = [u32; 4];

/// The GPU batch of K cases: one set of device buffers and the per-case bookkeeping.
pub struct GpuBatch<T: Real> {
    ctx: GpuContext,
    batch: BatchStep<T>,
    /// Whether each case has moving discs (rasterised again after they move).
    moving: Vec<bool>,
    /// Which half holds each case's state, and the parity of the batch steps run so far.
    half: Vec<u32>,
    parity: u32,
    /// Per case: its moving discs' states changed since their last
    /// rasterisation (`stale`), and that rasterisation is in the lists unused by a step
    /// (`live`: cleared before the next).
    stale: Vec<bool>,
    live: Vec<bool>,
    /// The control rows as last written (None: not yet).
    control: Option<Vec<Row>>,
    /// All cases' per-disc forces of the last batch step, mapped for reading.
    staging: wgpu::Buffer,
    /// All cases' moving-disc states of the last DEM step, one queue write.
    upload: wgpu::Buffer,
    /// Copies of `upload` into the disc-state buffer not yet recorded: (case, from, to,
    /// bytes). Recorded at the start of the next submission; dropped for a case whose discs
    /// are written anew (`cover`).
    pending: Vec<(usize, u64, u64, u64)>,
    /// Cases whose snapshot was asked for and not yet copied: recorded at the start of the
    /// next submission, before anything changes a state.
    pending_snapshots: Vec<usize>,
    /// The disc states each case got at set-up (its coupled solver's first `cover` is then
    /// already done).
    initial: Vec<Option<Vec<DiscState>>>,
    /// Each case's grid and fluid model (the guard's cell search).
    geometry: Vec<Geometry>,
    models: Vec<FluidModel>,
    /// The whole ensemble's traffic, set-up included.
    transfer: Transfer,
    /// Counts the changes of any case's state (lattice or discs); the caches hold at one.
    epoch: u64,
    /// Each case's guard limit as last written (NaN: none yet), and the flags of every case's
    /// guard at an epoch.
    limits: Vec<f64>,
    guard_cache: Option<(u64, Vec<bool>)>,
    /// Each case's flux probes, their device tables (None: built at the next sample), and
    /// the fluxes of all probes at an epoch.
    probes: Vec<Vec<FluxProbe>>,
    probe_tables: Option<BatchProbes>,
    probe_cache: Option<(u64, Vec<f64>)>,
    /// The batched probe kernel, compiled at the first sample.
    probe_pipe: Option<wgpu::ComputePipeline>,
    /// The last download.
    host_state: Vec<T>,
}

/// Builds the batch of `scenes` (all of one [`variant_of`]) on `ctx`, one case per scene in
/// order. The cases' initial disc states are uploaded and every case's discs rasterised
/// (rocks, obstacles and moving discs) in one set-up submission.
pub fn batch<T: Real>(ctx: GpuContext, scenes: &[&Scene]) -> Result<GpuBatch<T>, GpuError> {
    let f64 = T::WGSL == "f64";
    let base = variant_of(scenes[0], f64, 1);
    assert!(
        scenes.iter().all(|s| variant_of(s, f64, 1) == base),
        "a batch's scenes share one variant"
    );
    let k = scenes.len();
    let batch = BatchStep::<T>::new(&ctx, scenes)?;
    let mut submits = 0;
    if let Some(cover) = batch.cover() {
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            // The control rows as set up: every case steps (so every case is rasterised).
            let mut pass = enc.begin_compute_pass(&Default::default());
            cover.record_first_cover(&mut pass);
        }
        ctx.queue.submit([enc.finish()]);
        submits = 1;
    }
    let buffer = |label: &str, size: u64, usage| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage,
            mapped_at_creation: false,
        })
    };
    use wgpu::BufferUsages as U;
    let force_bytes = batch.forces_bytes();
    let staging = buffer("ensemble forces", force_bytes, U::MAP_READ | U::COPY_DST);
    let moving_bytes: u64 = scenes
        .iter()
        .map(|s| s.particles.iter().filter(|p| !p.fixed).count() as u64)
        .sum::<u64>()
        * DISC_STATE_BYTES;
    let upload = buffer(
        "ensemble disc states",
        moving_bytes,
        U::COPY_SRC | U::COPY_DST,
    );
    let moving: Vec<bool> = (0..k)
        .map(|c| batch.cover().is_some_and(|cv| cv.has_moving(c)))
        .collect();
    // The disc states written at set-up (none without particles).
    let initial = scenes
        .iter()
        .map(|s| {
            let p = crate::coupling::ParticleSystem::from_scene(s);
            Some(p.map_or_else(Vec::new, |p| p.discs()))
        })
        .collect();
    Ok(GpuBatch::<T> {
        transfer: Transfer {
            upload_bytes: batch.setup_bytes(),
            submits,
            ..Default::default()
        },
        ctx,
        batch,
        live: moving.clone(),
        moving,
        half: vec![0; k],
        parity: 0,
        stale: vec![false; k],
        // As `BatchCover` set them up.
        control: Some(vec![[1, 0, 0, 0]; k]),
        staging,
        upload,
        pending: Vec::new(),
        pending_snapshots: Vec::new(),
        initial,
        geometry: scenes.iter().map(|s| s.geometry.clone()).collect(),
        models: scenes.iter().map(|s| s.derived.model.clone()).collect(),
        epoch: 0,
        limits: vec![f64::NAN; k],
        guard_cache: None,
        probes: vec![Vec::new(); k],
        probe_tables: None,
        probe_cache: None,
        probe_pipe: None,
        host_state: Vec::new(),
    })
}

impl<T: Real> GpuBatch<T> {
    /// Dispatches of the batch steps recorded so far (every case's together): grows by
    /// [`super::step::DISPATCHES_PER_STEP`] per batch step with moving discs, whatever K.
    pub fn dispatches(&self) -> u64 {
        self.batch.dispatches()
    }

    /// The control rows: `step[c]` steps case c, `live[c]` clears its last rasterisation
    /// first; phases against the ensemble's parity (or 0 for the guard, `flipped` false).
    fn rows(&self, step: &[bool], live: &[bool], flipped: bool) -> Vec<Row> {
        let p = if flipped { self.parity } else { 0 };
        (0..self.half.len())
            .map(|c| [u32::from(step[c]), self.half[c] ^ p, u32::from(live[c]), 0])
            .collect()
    }

    /// Writes the control rows where they differ from the last written.
    fn write_control(&mut self, want: Vec<Row>) {
        if self.control.as_ref() == Some(&want) {
            return;
        }
        self.batch.set_control(&self.ctx, &want);
        self.transfer.upload_bytes += 16 * want.len() as u64;
        self.control = Some(want);
    }

    /// Writes the rows that rasterise the moving discs of the cases in `step` that need it
    /// (all of them when any does: those still in the lists are cleared first, `clear`);
    /// returns whether a rasterisation is needed and whether it clears.
    fn cover_rows(&mut self, step: &[bool]) -> (bool, bool) {
        let k = step.len();
        let needs = (0..k).any(|c| step[c] && self.moving[c] && self.stale[c]);
        let live: Vec<bool> = (0..k).map(|c| needs && step[c] && self.live[c]).collect();
        let rows = self.rows(step, &live, true);
        self.write_control(rows);
        (needs, live.contains(&true))
    }

    /// Case `j`'s per-disc (fx, fy, torque) in the read-back `raw` of all cases' forces.
    fn forces_of(&self, j: usize, raw: &[u8]) -> Vec<[f64; 3]> {
        let (at, bytes) = self.batch.force_range(j);
        let floats: Vec<f32> =
            bytemuck::pod_collect_to_vec(&raw[at as usize..(at + bytes) as usize]);
        floats
            .chunks_exact(3)
            .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
            .collect()
    }

    /// Writes the moved discs' states of all cases with one queue write; their copies into
    /// place are recorded at the start of the next submission.
    fn stage_uploads(&mut self, moved: &[(usize, Vec<DiscState>)]) {
        let mut all = Vec::new();
        for (j, discs) in moved {
            let cover = self.batch.cover().expect("discs moved");
            for (to, raw) in cover.state_records(*j, discs, Changed::Moving) {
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
            self.batch.record_snapshot(enc, j, self.half[j]);
        }
        let Some(cover) = self.batch.cover() else {
            return;
        };
        let states = cover.disc_state_buffer();
        for (_, from, to, bytes) in std::mem::take(&mut self.pending) {
            enc.copy_buffer_to_buffer(&self.upload, from, states, to, bytes);
        }
    }

    /// The guard flag of `case` with limit `mach_limit`: from the last guard dispatch when no
    /// state changed since and the case's limit is the same, else from a new one over all
    /// cases (one dispatch, one submit, one wait reading back K flags).
    fn guard_flag(&mut self, case: usize, mach_limit: f64) -> anyhow::Result<bool> {
        if let Some((epoch, flags)) = &self.guard_cache {
            if *epoch == self.epoch && self.limits[case] == mach_limit {
                return Ok(flags[case]);
            }
        }
        let before = self.limits.clone();
        self.limits[case] = mach_limit;
        for l in self.limits.iter_mut().filter(|l| l.is_nan()) {
            *l = mach_limit;
        }
        if before
            .iter()
            .zip(&self.limits)
            .any(|(a, b)| a.to_bits() != b.to_bits())
        {
            self.transfer.upload_bytes += self.batch.set_guard_limits(&self.ctx, &self.limits);
        }
        let k = self.half.len();
        let rows = self.rows(&vec![false; k], &vec![false; k], false);
        self.write_control(rows);
        let flags = self.batch.guard_flags(&self.ctx)?;
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += 4 * k as u64;
        let bad = flags[case];
        self.guard_cache = Some((self.epoch, flags));
        Ok(bad)
    }

    /// The fluxes of `case`'s probes: from the last probe dispatch when no state changed
    /// since, else from a new one over every case's probes, the moving discs that moved
    /// rasterised first (one submit, one wait).
    fn fluxes_of(&mut self, case: usize) -> anyhow::Result<Vec<f64>> {
        let fresh = matches!(&self.probe_cache, Some((e, _)) if *e == self.epoch);
        if !fresh || self.probe_tables.is_none() {
            if self.probe_tables.is_none() {
                let nx = self.geometry[0].nx;
                let dev = self.ctx.device.clone();
                let pipe = self
                    .probe_pipe
                    .get_or_insert_with(|| BatchProbes::pipeline(&dev, &self.batch));
                let (t, bytes) = BatchProbes::new::<T>(&dev, pipe, &self.batch, &self.probes, nx);
                self.transfer.upload_bytes += bytes;
                self.probe_tables = Some(t);
            }
            let values = self.run_probes()?;
            self.probe_cache = Some((self.epoch, values));
        }
        let range = self.probe_tables.as_ref().expect("built").range(case);
        Ok(self.probe_cache.as_ref().expect("evaluated").1[range].to_vec())
    }

    /// One submission: the pending disc copies, the rasterisation of the cases whose moving
    /// discs moved since their last one, every case's probes; one wait reads the fluxes.
    fn run_probes(&mut self) -> anyhow::Result<Vec<f64>> {
        let k = self.half.len();
        let stale: Vec<bool> = (0..k).map(|c| self.moving[c] && self.stale[c]).collect();
        let (cover, clear) = self.cover_rows(&stale);
        let dev = self.ctx.device.clone();
        let (out, size) = {
            let (out, size) = self.probe_tables.as_ref().expect("built").out();
            (out.clone(), size)
        };
        let staging = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ensemble probe read-back"),
            size: size.max(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            if cover {
                let cover = self.batch.cover().expect("moving discs");
                cover.record_moving_cover(&mut pass, clear);
            }
            let probes = self.probe_tables.as_ref().expect("built");
            probes.record(&mut pass, self.parity as usize);
        }
        if size > 0 {
            enc.copy_buffer_to_buffer(&out, 0, &staging, 0, size);
        }
        self.ctx.queue.submit([enc.finish()]);
        let raw = map_read(&dev, &staging)?;
        for c in (0..k).filter(|&c| stale[c]) {
            (self.stale[c], self.live[c]) = (false, true);
        }
        let t = &mut self.transfer;
        t.submits += 1;
        t.syncs += 1;
        t.readback_bytes += size;
        let v: Vec<T> = bytemuck::pod_collect_to_vec(&raw[..size as usize]);
        Ok(v.into_iter().map(|x| x.to_f64_lossless()).collect())
    }

    /// Case `case`'s covered cells as the device rasterised them for its discs' current
    /// states, in the CPU's form (for checks against `fluid::imb::rasterize`; booked as a
    /// state download): the pending disc copies and the stale cases' rasterisation first.
    pub fn coverage(&mut self, case: usize) -> anyhow::Result<Option<Coverage>> {
        if self.batch.cover().is_none() {
            return Ok(None);
        }
        let k = self.half.len();
        let stale: Vec<bool> = (0..k).map(|c| self.moving[c] && self.stale[c]).collect();
        let (cover, clear) = self.cover_rows(&stale);
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        if cover {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let cover = self.batch.cover().expect("discs");
            cover.record_moving_cover(&mut pass, clear);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
        for c in (0..k).filter(|&c| stale[c]) {
            (self.stale[c], self.live[c]) = (false, true);
        }
        let (cov, bytes) = self
            .batch
            .cover()
            .expect("discs")
            .coverage(&self.ctx, case)?;
        self.transfer.state_bytes += bytes;
        Ok(Some(cov))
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
            self.batch.record_restore(&mut enc, j, self.half[j]);
            self.epoch += 1;
        }
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
    }

    /// Case `case`'s state (CPU layout); booked as a whole-state download.
    fn download_case(&mut self, case: usize) -> anyhow::Result<Vec<T>> {
        let f = self.batch.download(&self.ctx, case, self.half[case])?;
        self.transfer.state_bytes += self.batch.state_bytes();
        Ok(f)
    }

    /// Moves case `case`'s covered cells to `discs` (its disc records written now; its moving
    /// discs rasterised before its next step or probe).
    fn cover_case(
        &mut self,
        case: usize,
        discs: &[DiscState],
        changed: Changed,
    ) -> anyhow::Result<()> {
        if changed == Changed::All && self.initial[case].as_deref() == Some(discs) {
            // Written and rasterised at set-up.
            self.initial[case] = None;
            return Ok(());
        }
        self.initial[case] = None;
        self.epoch += 1;
        // The discs written now supersede the case's pending copies (every moving disc).
        self.pending.retain(|p| p.0 != case);
        let Some(cover) = self.batch.cover() else {
            return Ok(());
        };
        let states = cover.disc_state_buffer().clone();
        for (at, raw) in cover.state_records(case, discs, changed) {
            self.ctx.queue.write_buffer(&states, at, &raw);
            self.transfer.upload_bytes += raw.len() as u64;
        }
        self.stale[case] = self.moving[case];
        Ok(())
    }
}

impl<T: Real> FluidBatch for GpuBatch<T> {
    fn cases(&self) -> usize {
        self.half.len()
    }
    fn max_steps(&self) -> u64 {
        STEPS_PER_SUBMIT
    }
    /// A case's steps are booked and run with the other cases' when a state is needed.
    fn defers(&self) -> bool {
        true
    }
    /// `n` steps of the `active` cases: one submission, one read-back of the forces of those
    /// that want them.
    fn step(
        &mut self,
        active: &[usize],
        n: u64,
        wants: &[bool],
    ) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
        let k = self.half.len();
        let step: Vec<bool> = (0..k).map(|c| active.contains(&c)).collect();
        let (cover, clear) = self.cover_rows(&step);
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        self.record_pending(&mut enc);
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for t in 0..n {
                let flip = (self.parity as u64 + t) as usize;
                self.batch
                    .record_step(&mut pass, flip, cover && t == 0, clear);
            }
        }
        // Only cases with discs need their forces (their DEMs wait for them).
        let forces = wants.contains(&true);
        let bytes = if forces {
            self.batch.record_forces(&mut enc, &self.staging, 0)
        } else {
            0
        };
        self.ctx.queue.submit([enc.finish()]);
        self.transfer.submits += 1;
        let raw = if forces {
            self.transfer.syncs += 1;
            self.transfer.readback_bytes += bytes;
            map_read(&self.ctx.device, &self.staging)?
        } else {
            Vec::new()
        };
        for &j in active {
            self.half[j] ^= (n & 1) as u32;
            // The step used the moving discs' lists up: the next one rasterises again.
            self.stale[j] = self.moving[j];
            self.live[j] = false;
        }
        self.parity ^= (n & 1) as u32;
        self.epoch += 1;
        Ok(active
            .iter()
            .zip(wants)
            .map(|(&j, &w)| {
                if w {
                    self.forces_of(j, &raw)
                } else {
                    Vec::new()
                }
            })
            .collect())
    }

    fn cover(&mut self, case: usize, discs: &[DiscState], changed: Changed) -> anyhow::Result<()> {
        self.cover_case(case, discs, changed)
    }
    /// One queue write for all cases' moved discs.
    fn cover_moved(&mut self, moved: &[(usize, Vec<DiscState>)]) -> anyhow::Result<()> {
        self.stage_uploads(moved);
        Ok(())
    }
    /// Booked, and copied at the start of the batch's next submission.
    fn snapshot(&mut self, case: usize) -> anyhow::Result<()> {
        if !self.pending_snapshots.contains(&case) {
            self.pending_snapshots.push(case);
        }
        Ok(())
    }
    /// The populations only: the coupled loop writes the discs anew (`cover`).
    fn restore(&mut self, case: usize) -> anyhow::Result<()> {
        self.commit_pending(Some(case));
        Ok(())
    }
    fn download(&mut self, case: usize) -> anyhow::Result<StateRef<'_>> {
        self.host_state = self.download_case(case)?;
        Ok(StateRef::of(&self.host_state))
    }
    fn upload(&mut self, case: usize, state: &State) -> anyhow::Result<()> {
        let (nx, ny) = (self.geometry[case].nx, self.geometry[case].ny);
        let f = state.expect::<T>(Q * nx * ny)?;
        // A queue write lands before the next submission's copies: those go first.
        self.commit_pending(None);
        self.epoch += 1;
        let half = self.half[case];
        self.transfer.upload_bytes += self.batch.upload(&self.ctx, case, half, f);
        Ok(())
    }
    /// Every case's guard in one dispatch; the failing cell is then searched in the case's
    /// downloaded state, as the CPU does.
    fn guard(&mut self, case: usize, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        if !self.guard_flag(case, mach_limit)? {
            return Ok(None);
        }
        self.host_state = self.download_case(case)?;
        // The f64 verdict on the streamed moments, as the outputs write them.
        Ok(macroscopic::find_instability_streamed(
            &self.host_state,
            &self.geometry[case],
            &self.models[case],
            mach_limit,
        ))
    }
    fn set_probes(&mut self, case: usize, probes: &[FluxProbe]) -> anyhow::Result<()> {
        self.probes[case] = probes.to_vec();
        // Built again, for every case, at the next sample.
        (self.probe_tables, self.probe_cache) = (None, None);
        Ok(())
    }
    /// Every case's probes in one dispatch; one wait reads back all their fluxes.
    fn probe_fluxes(&mut self, case: usize) -> anyhow::Result<Vec<f64>> {
        self.fluxes_of(case)
    }
    /// The whole batch's traffic (all K cases): per batch step, not per case.
    fn transfer(&self) -> Transfer {
        self.transfer
    }
    fn name(&self) -> &'static str {
        "gpu"
    }
    fn adapter(&self) -> String {
        self.ctx.describe()
    }
    fn device_memory_bytes(&self) -> Option<u64> {
        self.ctx.allocated_bytes()
    }
}
