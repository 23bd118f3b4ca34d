//! A run: step the solver, guard its stability, write outputs on schedule, and report.

use crate::backend::Solver;
use crate::case::Case;
use crate::dem::guard::{check_discs, BadDisc, DiscSample};
use crate::fluid::macroscopic::BadCell;
use crate::output::atomic::write_json_atomic;
use crate::output::writer::FieldWriter;
use crate::output::OutputError;
use crate::output::Precision as OutPrecision;
use crate::run::checkpoint;
use crate::scene::Scene;
use serde::Serialize;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How a run ended.
#[derive(Clone, Copy, Debug, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Completed,
    Unstable,
    Error,
    /// Stopped by SIGINT/SIGTERM (or `--interrupt-at`) after writing a checkpoint.
    Interrupted,
}

/// `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub status: Status,
    pub message: String,
    pub backend: String,
    pub adapter: String,
    pub precision: String,
    pub collision: String,
    /// `run::checkpoint::case_hash` of the case (`--resume` refuses another case's folder).
    pub case_hash: String,
    pub steps_done: u64,
    /// The checkpoint step a resumed run continued from (`--resume`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub resumed_from: Option<u64>,
    pub cells: usize,
    pub fluid_cells: usize,
    /// Whole run, outputs included.
    pub wall_seconds: f64,
    /// Seconds spent stepping the lattice.
    pub step_seconds: f64,
    /// Million lattice-cell updates per second while stepping.
    pub mlups: f64,
    pub mass_relative_drift: f64,
    /// Largest |u| in the final fields, case units.
    pub max_velocity: f64,
    /// Lattice units of the run.
    pub tau: f64,
    pub max_mach: f64,
    /// Where an instability happened.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unstable_cell: Option<[usize; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unstable_step: Option<u64>,
    /// The disc that failed the particle guard (`dem::guard`), when one did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unstable_disc: Option<usize>,
    /// Seconds of the coupled step's parts (fluid incl. covered cells / coverage rebuild /
    /// forces and DEM); absent without particles.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_split: Option<[f64; 3]>,
    /// Host–device traffic per step of the run (zeros on the CPU backend).
    pub transfer: TransferSummary,
    /// Fluxes through the section S, when `[flux]` is enabled.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flux: Option<crate::probes::FluxStats>,
    /// Flux through each throat between rocks (`flux.channels = true`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channels: Option<Vec<crate::probes::channels::ChannelFlux>>,
    /// The passing factor against the no-rock reference (paper Eqs 14–15).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub passing: Option<crate::probes::PassingResult>,
    /// Seconds spent in the flux meters (section and throats) while stepping, part of
    /// `step_seconds`; absent without `[flux]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meter_seconds: Option<f64>,
    /// Memory used: the host process's peak resident bytes and, on the GPU where the device
    /// reports it, the device bytes allocated at the end.
    pub memory_bytes: MemoryBytes,
}

/// `summary.json`'s `memory_bytes`.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct MemoryBytes {
    /// Peak resident set of the process (VmHWM), 0 where unknown.
    pub host_peak: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub device: Option<u64>,
}

/// `summary.json`'s `transfer`: what crossed the bus per step, averaged over the run's steps
/// (the guard's replay steps included): the coupled step, the guard, the snapshots and the
/// flux samples. Counted apart, in bytes over the whole run: the set-up uploads (initial
/// state, static tables, the first disc states, the flux probes) and the whole-state
/// downloads (field outputs, the mass, the guard's search for the failing cell).
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct TransferSummary {
    pub upload_bytes_per_step: f64,
    pub readback_bytes_per_step: f64,
    pub submits_per_step: f64,
    pub syncs_per_step: f64,
    pub setup_upload_bytes: u64,
    pub state_readback_bytes: u64,
    /// Set for a case of a GPU ensemble (`--batch K`): the counters above are then the whole
    /// batch's traffic (all K cases) per batch step, not this case's alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_cases: Option<usize>,
}

impl TransferSummary {
    pub fn new(t: &crate::coupling::TransferCount) -> Self {
        let steps = t.steps;
        let per = |v: u64| {
            if steps > 0 {
                v as f64 / steps as f64
            } else {
                0.0
            }
        };
        Self {
            upload_bytes_per_step: per(t.run.upload_bytes),
            readback_bytes_per_step: per(t.run.readback_bytes),
            submits_per_step: per(t.run.submits),
            syncs_per_step: per(t.run.syncs),
            setup_upload_bytes: t.setup.upload_bytes,
            state_readback_bytes: t.setup.state_bytes + t.run.state_bytes,
            batch_cases: t.batch_cases,
        }
    }
}

/// `particles.csv`, appended to a `.partial` file during the run and renamed into place at the
/// end, so an existing particles.csv is never left half-written.
struct ParticleCsv {
    file: Option<std::io::BufWriter<std::fs::File>>,
    partial: PathBuf,
    final_path: PathBuf,
}

impl ParticleCsv {
    /// A fresh file with its header row (`enabled`: the case has particles).
    fn new(out_dir: &std::path::Path, enabled: bool) -> anyhow::Result<Self> {
        Self::open(out_dir, enabled, |partial| {
            let mut f = std::io::BufWriter::new(std::fs::File::create(partial)?);
            use std::io::Write;
            writeln!(f, "step,time,id,x,y,vx,vy,omega,fx,fy,torque")?;
            Ok(f)
        })
    }

    /// The `.partial` file opened by `make` when `enabled` (its errors reported against it).
    fn open(
        out_dir: &std::path::Path,
        enabled: bool,
        make: impl FnOnce(&std::path::Path) -> std::io::Result<std::io::BufWriter<std::fs::File>>,
    ) -> anyhow::Result<Self> {
        let partial = out_dir.join("particles.csv.partial");
        let file = if enabled {
            Some(make(&partial).map_err(|e| OutputError::io(&partial, e))?)
        } else {
            None
        };
        Ok(Self {
            file,
            partial,
            final_path: out_dir.join("particles.csv"),
        })
    }

    fn write(
        &mut self,
        step: u64,
        rows: &[crate::coupling::ParticleRow],
        u: &crate::units::Units,
    ) -> anyhow::Result<()> {
        use std::io::Write;
        if let Some(f) = &mut self.file {
            let t = u.to_case_time(step as f64);
            for r in rows {
                let v = [
                    t,
                    u.to_case_length(r.pos[0]),
                    u.to_case_length(r.pos[1]),
                    u.to_case_velocity(r.vel[0]),
                    u.to_case_velocity(r.vel[1]),
                    u.to_case_rate(r.omega),
                    u.to_case_force(r.force[0]),
                    u.to_case_force(r.force[1]),
                    u.to_case_torque(r.torque),
                ];
                // The guard passed these rows; a value that overflows in case units is still
                // never written.
                if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                    return Err(OutputError::format(
                        &self.partial,
                        format!(
                            "step {step}, disc {}: column {} is {} in case units; nothing non-finite is written",
                            r.id,
                            ["time", "x", "y", "vx", "vy", "omega", "fx", "fy", "torque"][k],
                            v[k]
                        ),
                    )
                    .into());
                }
                writeln!(
                    f,
                    "{step},{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}",
                    v[0], r.id, v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]
                )
                .map_err(|e| OutputError::io(&self.partial, e))?;
            }
        }
        Ok(())
    }

    /// Continues the `.partial` file of an interrupted run, cut to the `bytes` its checkpoint
    /// counted (rows written after the checkpoint are dropped: the resumed run writes them).
    fn resume(out_dir: &std::path::Path, enabled: bool, bytes: u64) -> anyhow::Result<Self> {
        let done = out_dir.join("particles.csv");
        Self::open(out_dir, enabled, |partial| {
            if !partial.exists() && done.is_file() {
                // A kept checkpoint of a finished run: its rows were renamed into place.
                std::fs::rename(&done, partial)?;
            }
            let mut f = std::fs::OpenOptions::new().write(true).open(partial)?;
            f.set_len(bytes)?;
            use std::io::Seek;
            f.seek(std::io::SeekFrom::End(0))?;
            Ok(std::io::BufWriter::new(f))
        })
    }

    /// Flushes and returns the bytes written so far (what a checkpoint records).
    fn flushed_len(&mut self) -> anyhow::Result<u64> {
        use std::io::{Seek, Write};
        let Some(f) = &mut self.file else {
            return Ok(0);
        };
        let err = |e| OutputError::io(&self.partial, e);
        f.flush().map_err(err)?;
        Ok(f.get_mut().stream_position().map_err(err)?)
    }

    /// Renames the finished file into place (a second call does nothing).
    fn finish(&mut self) -> anyhow::Result<()> {
        if let Some(mut f) = self.file.take() {
            use std::io::Write;
            f.flush().map_err(|e| OutputError::io(&self.partial, e))?;
            drop(f);
            std::fs::rename(&self.partial, &self.final_path)
                .map_err(|e| OutputError::io(&self.final_path, e))?;
        }
        Ok(())
    }
}

/// Run settings beyond the case.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    pub out_dir: PathBuf,
    /// Show a progress bar (when stderr is a terminal) or periodic lines.
    pub progress: bool,
    /// Continue from `out_dir/checkpoint.bin` (`run::checkpoint`).
    pub resume: bool,
    /// Stop at this step as if SIGINT had arrived then (checkpoint, status "interrupted"):
    /// how the tests interrupt a run at an exact step.
    pub interrupt_at: Option<u64>,
}

/// Progress display: an indicatif bar on a terminal, plain lines otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    total: u64,
    last_line: Instant,
    enabled: bool,
}

impl Progress {
    fn new(total: u64, enabled: bool) -> Self {
        let bar = (enabled && std::io::stderr().is_terminal()).then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40.cyan/blue} {pos}/{len} steps  {msg}  ETA {eta}",
                )
                .expect("valid template"),
            );
            b
        });
        Self {
            bar,
            total,
            last_line: Instant::now(),
            enabled,
        }
    }

    fn update(&mut self, done: u64, mlups: f64) {
        if let Some(b) = &self.bar {
            b.set_position(done);
            b.set_message(format!("{mlups:.1} MLUPS"));
        } else if self.enabled
            && (self.last_line.elapsed() > Duration::from_secs(10) || done == self.total)
        {
            crate::errln!(
                "step {done}/{} ({:.0}%), {mlups:.1} MLUPS",
                self.total,
                100.0 * done as f64 / self.total.max(1) as f64
            );
            self.last_line = Instant::now();
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Runs a case to its end or to its first instability. Output failures are errors; an
/// instability is a normal outcome reported in the summary. A single run is a batch of one:
/// the same [`CaseRun`] that [`run_batch`] steps K at a time.
pub fn run(
    case: &Case,
    scene: &Scene,
    solver: &mut dyn Solver,
    opts: &RunOptions,
) -> anyhow::Result<Summary> {
    let mut state = CaseRun::start(case, scene, solver, opts)?;
    while state.active() {
        state.segment(solver)?;
    }
    state.finish(solver)
}

/// One case of a batch: its case, scene, solver and run options.
pub struct BatchCase<'a> {
    pub case: &'a Case,
    pub scene: &'a Scene,
    pub solver: &'a mut dyn Solver,
    pub opts: RunOptions,
}

/// Steps a case of a batch advances per round (at least; a round ends on a segment boundary).
/// Results do not depend on it: each case does the same segments in the same order.
pub const BATCH_ROUND_STEPS: u64 = 500;

/// Runs K cases as one batch (`rockflow sweep --batch K`): every case has its own [`CaseRun`]
/// (its meters, outputs, guard, checkpoints), and the batch steps them in lockstep rounds:
/// per round each case does its segments (the steps up to its next guard, sample, output or
/// checkpoint) until it has advanced [`BATCH_ROUND_STEPS`].
/// On the CPU a round is one rayon pass over the active cases: each task steps its case's
/// lattice rows, coverage and DEM through the segment, so the batch forks and joins once per
/// round, not once per case and step (grids of 16 384 cells and more split their rows into
/// row-block tasks of the same pool). On a GPU a round is one segment of every case: all
/// book their steps first (`CaseRun::begin_segment`), then each ends its segment, so the cases
/// of a GPU ensemble (`backend::create_batch_solvers`) step together; cases with solvers of
/// their own go one after another. A case that goes unstable or fails stops alone with its own
/// result; the others go on. The numbers of each case are those of [`run`] of it alone: the
/// same code steps it, and no step reads another case's state.
pub fn run_batch<'a>(cases: Vec<BatchCase<'a>>) -> Vec<anyhow::Result<Summary>> {
    use rayon::prelude::*;
    let parallel = cases.iter().all(|c| c.solver.backend() == "cpu");
    let mut slots: Vec<Slot<'_>> = if parallel {
        cases.into_par_iter().map(Slot::start).collect()
    } else {
        cases.into_iter().map(Slot::start).collect()
    };
    let any_active = |slots: &[Slot<'_>]| {
        slots
            .iter()
            .any(|s| s.run.as_ref().is_some_and(|r| r.active()))
    };
    while any_active(&slots) {
        if parallel {
            slots.par_iter_mut().for_each(Slot::round);
        } else {
            device_round(&mut slots);
        }
    }
    if parallel {
        slots.par_iter_mut().for_each(Slot::finish);
    } else {
        slots.iter_mut().for_each(Slot::finish);
    }
    slots
        .into_iter()
        .map(|s| s.result.expect("every case finished or failed"))
        .collect()
}

/// One case of [`run_batch`]: its solver, its run while it goes on, its result once it ends.
struct Slot<'a> {
    solver: &'a mut dyn Solver,
    run: Option<CaseRun<'a>>,
    result: Option<anyhow::Result<Summary>>,
}

impl<'a> Slot<'a> {
    fn start(c: BatchCase<'a>) -> Self {
        let BatchCase {
            case,
            scene,
            solver,
            opts,
        } = c;
        let (run, result) = match CaseRun::start(case, scene, &mut *solver, &opts) {
            Ok(r) => (Some(r), None),
            Err(e) => (None, Some(Err(e))),
        };
        Slot {
            solver,
            run,
            result,
        }
    }

    /// Ends the case with an error; the others go on.
    fn fail(&mut self, e: anyhow::Error) {
        (self.run, self.result) = (None, Some(Err(e)));
    }

    /// One round of one case: segments until it has advanced BATCH_ROUND_STEPS or stopped, so
    /// that a thread keeps one case's lattice in its cache for a while rather than switching
    /// case every flux sample. An error ends that case alone.
    fn round(&mut self) {
        let Some(run) = &mut self.run else { return };
        let from = run.done;
        while run.active() && run.done - from < BATCH_ROUND_STEPS {
            if let Err(e) = run.segment(&mut *self.solver) {
                self.fail(e);
                return;
            }
        }
    }

    fn finish(&mut self) {
        if let Some(run) = self.run.take() {
            self.result = Some(run.finish(&mut *self.solver));
        }
    }
}

/// One round on a device: every active case books its segment's steps, then each does what is
/// due at its segment's end; the first of them to need a state runs the booked steps of all
/// (a GPU ensemble: one dispatch per step for the K cases).
fn device_round(slots: &mut [Slot<'_>]) {
    let mut begun = Vec::with_capacity(slots.len());
    for s in slots.iter_mut() {
        let b = match &mut s.run {
            Some(run) if run.active() => run.begin_segment(&mut *s.solver),
            _ => {
                begun.push(None);
                continue;
            }
        };
        match b {
            Ok(b) => begun.push(Some(b)),
            Err(e) => {
                s.fail(e);
                begun.push(None);
            }
        }
    }
    for (s, b) in slots.iter_mut().zip(begun) {
        let (Some(run), Some(b)) = (&mut s.run, b) else {
            continue;
        };
        if let Err(e) = run.end_segment(&mut *s.solver, b) {
            s.fail(e);
        }
    }
}

/// A run in progress, resumable segment by segment: set up by [`CaseRun::start`], stepped by
/// [`CaseRun::segment`] (the steps to the next guard, sample, output or checkpoint, then
/// those), closed by [`CaseRun::finish`] (final outputs, summary.json).
pub struct CaseRun<'a> {
    case: &'a Case,
    scene: &'a Scene,
    opts: RunOptions,
    start: Instant,
    resumed_from: Option<u64>,
    discs: DiscGuard,
    writer: FieldWriter,
    has_particles: bool,
    meter: Option<crate::probes::flux::FluxMeter>,
    channel_meter: Option<crate::probes::channels::ChannelMeter>,
    total: u64,
    sample_every: u64,
    csv: ParticleCsv,
    done: u64,
    mass0: f64,
    step_time: Duration,
    wall0: f64,
    meter_time: Duration,
    progress: Progress,
    unstable: Option<(u64, Fault)>,
    stop_at: Option<u64>,
    interrupted: Option<i32>,
    last_good: u64,
}

/// The flux meter of a `[flux]` run and, with `flux.channels`, its channel meter.
#[allow(clippy::type_complexity)]
fn meters(
    case: &Case,
    scene: &Scene,
    solver: &mut dyn Solver,
) -> anyhow::Result<(
    Option<crate::probes::flux::FluxMeter>,
    Option<crate::probes::channels::ChannelMeter>,
)> {
    let meter = flux_meter(case, scene, solver)?;
    let channels = if meter.is_some() && case.flux.channels {
        channel_meter(case, scene, solver)?
    } else {
        None
    };
    Ok((meter, channels))
}

/// The field and frame writer of a run into `opts.out_dir`.
fn field_writer(case: &Case, scene: &Scene, opts: &RunOptions) -> FieldWriter {
    let geo = &scene.geometry;
    FieldWriter {
        out_dir: opts.out_dir.clone(),
        nx: geo.nx,
        ny: geo.ny,
        units: scene.derived.units,
        precision: match case.run.precision {
            crate::case::Precision::F32 => OutPrecision::F32,
            crate::case::Precision::F64 => OutPrecision::F64,
        },
        solid_fraction: geo.solid_fraction.clone(),
        has_yield_stress: scene.derived.model.rheology.yield_stress() > 0.0,
        discs: Vec::new(),
        full_size_frames: case.run.frames_full_size,
    }
}

/// The step-0 outputs of a fresh run: the particles' first rows, and the fields and frames if
/// due at step 0. Returns the particle CSV.
fn initial_outputs(
    case: &Case,
    scene: &Scene,
    solver: &mut dyn Solver,
    writer: &mut FieldWriter,
    opts: &RunOptions,
) -> anyhow::Result<ParticleCsv> {
    let r = &case.run;
    let mut csv = ParticleCsv::new(&opts.out_dir, !scene.particles.is_empty())?;
    csv.write(0, &solver.particle_rows(), &scene.derived.units)?;
    if due(r.fields_every, 0) || due(r.frames_every, 0) {
        let m = with_particles(solver.macroscopic()?, solver, writer, &scene.geometry);
        if due(r.fields_every, 0) {
            writer.write_fields(&format!("step_{:08}", 0), &m)?;
        }
        if due(r.frames_every, 0) {
            writer.write_frames(0, &m)?;
        }
    }
    Ok(csv)
}

fn due(every: u64, step: u64) -> bool {
    every > 0 && step.is_multiple_of(every)
}

impl<'a> CaseRun<'a> {
    /// Everything before the first step: the checkpoint (with `opts.resume`), the output
    /// folder, the meters, the step-0 outputs.
    pub fn start(
        case: &'a Case,
        scene: &'a Scene,
        solver: &mut dyn Solver,
        opts: &RunOptions,
    ) -> anyhow::Result<Self> {
        let start = Instant::now();
        // Checked before anything in --out is touched: a refused checkpoint changes nothing.
        let resumed = opts
            .resume
            .then(|| {
                checkpoint::resume_point(&opts.out_dir, case, solver.backend(), case.total_steps())
            })
            .transpose()?
            .flatten();
        std::fs::create_dir_all(&opts.out_dir).map_err(|e| OutputError::io(&opts.out_dir, e))?;
        if resumed.is_some() {
            crate::output::out_dir::remove_temporary(&opts.out_dir)?;
        } else {
            crate::output::out_dir::remove_stale(&opts.out_dir)?;
        }
        let discs = DiscGuard::new(scene);
        let mut writer = field_writer(case, scene, opts);
        let has_particles = !scene.particles.is_empty();
        let (mut meter, mut channel_meter) = meters(case, scene, solver)?;
        let total = meter.as_ref().map_or(case.run.steps, |m| m.total_steps());
        let sample_every = if meter.is_some() {
            case.flux.sample_every
        } else {
            0
        };
        let (csv, done, mass0, step_time, wall0) = match &resumed {
            Some(ck) => {
                let st = &ck.state;
                solver.load_state(&st.solver)?;
                if let (Some(m), Some(s)) = (&mut meter, &st.flux) {
                    m.restore(s)?;
                }
                if let (Some(c), Some(s)) = (&mut channel_meter, &st.channels) {
                    c.restore(s)?;
                }
                let csv =
                    ParticleCsv::resume(&opts.out_dir, has_particles, st.particles_csv_bytes)?;
                let step_time = Duration::from_secs_f64(st.step_seconds);
                (csv, ck.header.step, st.mass0, step_time, st.wall_seconds)
            }
            None => {
                let csv = initial_outputs(case, scene, solver, &mut writer, opts)?;
                (csv, 0, solver.total_mass()?, Duration::ZERO, 0.0)
            }
        };
        Ok(Self {
            case,
            scene,
            opts: opts.clone(),
            start,
            resumed_from: resumed.as_ref().map(|c| c.header.step),
            discs,
            writer,
            has_particles,
            meter,
            channel_meter,
            total,
            sample_every,
            csv,
            done,
            mass0,
            step_time,
            wall0,
            meter_time: Duration::ZERO,
            progress: Progress::new(total, opts.progress),
            unstable: None,
            stop_at: opts.interrupt_at.filter(|&k| k > done && k < total),
            interrupted: None,
            last_good: done,
        })
    }

    /// Whether the run has steps left and has not stopped (unstable, interrupted).
    pub fn active(&self) -> bool {
        self.done < self.total && self.unstable.is_none() && self.interrupted.is_none()
    }

    /// The steps to the next step at which something is due: the guard, a sample, an output,
    /// a checkpoint, the interrupt.
    fn segment_length(&self) -> u64 {
        let (r, done) = (&self.case.run, self.done);
        let mut n = (self.total - done).min(r.check_every - done % r.check_every);
        let particles_every = if self.has_particles {
            r.particles_every
        } else {
            0
        };
        for every in [
            r.fields_every,
            r.frames_every,
            particles_every,
            self.sample_every,
            r.checkpoint_every,
        ] {
            if every > 0 {
                n = n.min(every - done % every);
            }
        }
        if let Some(k) = self.stop_at {
            n = n.min(k - done);
        }
        n
    }

    /// Steps to the next due step and does what is due there (guard and snapshot, flux
    /// samples, outputs, checkpoint); an instability or a stop signal ends the run.
    pub fn segment(&mut self, solver: &mut dyn Solver) -> anyhow::Result<()> {
        let begun = self.begin_segment(solver)?;
        self.end_segment(solver, begun)
    }

    /// The first half of [`CaseRun::segment`]: asks the solver for the steps to the next due
    /// step (a GPU ensemble only books them, to run them with the other cases' at the next
    /// sync). Returns the steps and when they were asked for.
    pub fn begin_segment(&mut self, solver: &mut dyn Solver) -> anyhow::Result<(u64, Instant)> {
        let n = self.segment_length();
        let t = Instant::now();
        solver.advance(n)?;
        Ok((n, t))
    }

    /// The second half of [`CaseRun::segment`]: what is due at the step reached.
    pub fn end_segment(
        &mut self,
        solver: &mut dyn Solver,
        (n, t): (u64, Instant),
    ) -> anyhow::Result<()> {
        let r = &self.case.run;
        let end = self.done + n;
        // The guard (a device sync on the GPU) and the snapshot run every check_every steps
        // and before anything is written, not after every flux sample.
        let writes =
            due(r.particles_every, end) || due(r.fields_every, end) || due(r.frames_every, end);
        let stop = crate::run::signals::pending()
            .or((self.stop_at == Some(end)).then_some(crate::run::signals::INTERRUPT));
        let checkpoint_due = due(r.checkpoint_every, end) || stop.is_some();
        let guard_due = due(r.check_every, end) || end == self.total || writes || checkpoint_due;
        let bad = if guard_due {
            guard(solver, &self.discs, r.max_mach)?
        } else {
            None
        };
        self.step_time += t.elapsed();
        if bad.is_some() {
            let (step, fault) = locate_instability(
                solver,
                &self.discs,
                self.last_good,
                end - self.last_good,
                r.max_mach,
            )?;
            self.done = step - 1;
            self.unstable = Some((step, fault));
            return Ok(());
        }
        self.done = end;
        let done = end;
        if guard_due {
            solver.snapshot()?;
            self.last_good = done;
        }
        self.sample_meters(solver)?;
        // `[flux] until = "clog"`: the run ends at a guarded step, with its outputs and summary.
        if let Some(why) = self.meter.as_ref().and_then(|m| m.ended_by()) {
            if guard_due && self.opts.progress {
                crate::errln!("step {done}: flux.until = \"clog\" ends the run ({why})");
            }
            if guard_due {
                self.total = done;
            }
        }
        self.write_outputs(solver)?;
        let geo = &self.scene.geometry;
        self.progress
            .update(done, mlups(geo.cells(), done, self.step_time));
        if checkpoint_due {
            self.write_checkpoint(solver)?;
        }
        if stop.is_some() {
            self.interrupted = stop;
        }
        Ok(())
    }

    /// The flux samples due at the current step.
    fn sample_meters(&mut self, solver: &mut dyn Solver) -> anyhow::Result<()> {
        let done = self.done;
        if let Some(m) = &mut self.meter {
            if due(self.sample_every, done) {
                // Timed with the stepping: on the GPU the sample's read-back is where the
                // queued steps finish.
                let t = Instant::now();
                m.sample(done, solver)?;
                if let Some(c) = &mut self.channel_meter {
                    c.sample(done, solver, due(self.case.flux.channel_every, done))?;
                }
                self.step_time += t.elapsed();
                self.meter_time += t.elapsed();
            }
        }
        Ok(())
    }

    /// The particle rows, fields and frames due at the current step.
    fn write_outputs(&mut self, solver: &mut dyn Solver) -> anyhow::Result<()> {
        let (r, done) = (&self.case.run, self.done);
        let geo = &self.scene.geometry;
        if due(r.particles_every, done) {
            self.csv
                .write(done, &solver.particle_rows(), &self.scene.derived.units)?;
        }
        if due(r.fields_every, done) || due(r.frames_every, done) {
            let m = with_particles(solver.macroscopic()?, solver, &mut self.writer, geo);
            if due(r.fields_every, done) {
                self.writer.write_fields(&format!("step_{done:08}"), &m)?;
            }
            if due(r.frames_every, done) {
                self.writer.write_frames(done, &m)?;
            }
        }
        Ok(())
    }

    fn write_checkpoint(&mut self, solver: &mut dyn Solver) -> anyhow::Result<()> {
        let state = checkpoint::RunState {
            solver: solver.save_state()?,
            flux: self.meter.as_ref().map(|m| m.save()),
            channels: self.channel_meter.as_ref().map(|c| c.save()),
            particles_csv_bytes: self.csv.flushed_len()?,
            mass0: self.mass0,
            step_seconds: self.step_time.as_secs_f64(),
            wall_seconds: self.wall0 + self.start.elapsed().as_secs_f64(),
        };
        checkpoint::write(
            &self.opts.out_dir,
            &checkpoint_header(self.case, solver, self.done),
            &state,
        )?;
        Ok(())
    }

    /// The last particle rows, the final fields and frames of a finished run; an interrupted
    /// run leaves its outputs for the resumed one to complete.
    fn write_final_outputs(
        &mut self,
        solver: &dyn Solver,
        m: &crate::fluid::macroscopic::Macroscopic,
        finished: bool,
    ) -> anyhow::Result<()> {
        let (r, done) = (&self.case.run, self.done);
        if finished {
            if done > 0 && !due(r.particles_every, done) {
                self.csv
                    .write(done, &solver.particle_rows(), &self.scene.derived.units)?;
            }
            self.csv.finish()?;
            self.writer.write_fields("final", m)?;
            if !due(r.frames_every, done) || done == 0 {
                self.writer.write_frames(done, m)?;
            }
        } else {
            self.csv.flushed_len()?;
        }
        Ok(())
    }

    /// The final outputs (of a finished run) and summary.json.
    pub fn finish(mut self, solver: &mut dyn Solver) -> anyhow::Result<Summary> {
        let (case, scene, opts) = (self.case, self.scene, self.opts.clone());
        let (r, geo, d) = (&case.run, &scene.geometry, &scene.derived);
        let done = self.done;
        self.progress.finish();
        let finished = self.interrupted.is_none();
        // After an instability the solver holds the last good state (see locate_instability).
        let m = with_particles(solver.macroscopic()?, solver, &mut self.writer, geo);
        self.write_final_outputs(solver, &m, finished)?;
        let has_meters = self.meter.is_some();
        if let (true, Some(m)) = (finished, &self.meter) {
            write_passages_csv(&opts.out_dir, m.passages())?;
        }
        let flux = self.meter.map(|m| m.finish(moving_solid_fraction(scene)));
        let channels = self.channel_meter.map(|c| c.finish());
        if finished {
            if let Some(fx) = &flux {
                write_fluxes_csv(&opts.out_dir, fx, case.flux.warmup, done)?;
            }
            if let Some(ch) = &channels {
                write_channels_csv(&opts.out_dir, ch)?;
            }
        }
        let mass1 = solver.total_mass()?;
        let (status, message, cell, disc, ustep) = outcome(&self.unstable, self.interrupted, done);
        let summary = Summary {
            status,
            message,
            backend: solver.backend().into(),
            adapter: solver.adapter(),
            precision: format!("{:?}", case.run.precision).to_lowercase(),
            collision: format!("{:?}", case.run.collision).to_lowercase(),
            case_hash: checkpoint::case_hash(case),
            steps_done: done,
            resumed_from: self.resumed_from,
            cells: geo.cells(),
            fluid_cells: geo.fluid_cells(),
            wall_seconds: self.wall0 + self.start.elapsed().as_secs_f64(),
            step_seconds: self.step_time.as_secs_f64(),
            mlups: mlups(geo.cells(), done, self.step_time),
            mass_relative_drift: (mass1 - self.mass0) / self.mass0,
            max_velocity: d.units.to_case_velocity(m.max_speed()),
            tau: d.tau,
            max_mach: m.max_speed() / (1.0f64 / 3.0).sqrt(),
            unstable_cell: cell,
            unstable_step: ustep,
            unstable_disc: disc,
            time_split: self.has_particles.then(|| {
                let t = solver.time_split();
                [
                    t.fluid.as_secs_f64(),
                    t.coverage.as_secs_f64(),
                    t.dem.as_secs_f64(),
                ]
            }),
            transfer: TransferSummary::new(&solver.transfer()),
            flux,
            channels,
            passing: None,
            meter_seconds: has_meters.then_some(self.meter_time.as_secs_f64()),
            memory_bytes: MemoryBytes {
                host_peak: crate::case::memory::peak_host_bytes().unwrap_or(0),
                device: solver.device_memory_bytes(),
            },
        };
        write_summary(&opts, &summary)?;
        if status == Status::Completed && !r.keep_checkpoints {
            checkpoint::remove(&opts.out_dir)?;
        }
        Ok(summary)
    }
}

/// Status, message, unstable cell, disc and step of a run that stopped at step `done`.
#[allow(clippy::type_complexity)]
fn outcome(
    unstable: &Option<(u64, Fault)>,
    interrupted: Option<i32>,
    done: u64,
) -> (
    Status,
    String,
    Option<[usize; 2]>,
    Option<usize>,
    Option<u64>,
) {
    match (unstable, interrupted) {
        (None, Some(signal)) => (
            Status::Interrupted,
            format!(
                "interrupted by {} at step {done}; checkpoint.bin written: continue with --resume",
                crate::run::signals::name(signal)
            ),
            None,
            None,
            None,
        ),
        (None, None) => (
            Status::Completed,
            format!("completed {done} steps"),
            None,
            None,
            None,
        ),
        (Some((step, Fault::Cell(bad))), _) => (
            Status::Unstable,
            format!(
                "unstable at step {step}, cell (x={}, y={}): {}; fields of step {} (the last good one) were written",
                bad.x,
                bad.y,
                bad.cause,
                step - 1
            ),
            Some([bad.x, bad.y]),
            None,
            Some(*step),
        ),
        (Some((step, Fault::Disc(bad))), _) => (
            Status::Unstable,
            format!(
                "unstable at step {step}, disc {}: {}; fields and particles of step {} (the last good one) were written",
                bad.id,
                bad.cause,
                step - 1
            ),
            None,
            Some(bad.id),
            Some(*step),
        ),
    }
}

/// The header of a checkpoint of `case` at step `step`.
fn checkpoint_header(case: &Case, solver: &dyn Solver, step: u64) -> checkpoint::Header {
    checkpoint::Header {
        case_hash: checkpoint::case_hash(case),
        step,
        backend: solver.backend().into(),
        precision: checkpoint::precision_name(case),
    }
}

/// The section meter of a case with `[flux]` windows (None otherwise). The section defaults to
/// a quarter of the height; downstream is along the body force (−y when there is none).
fn flux_meter(
    case: &Case,
    scene: &Scene,
    solver: &mut dyn Solver,
) -> anyhow::Result<Option<crate::probes::flux::FluxMeter>> {
    let f = &case.flux;
    if f.windows == 0 {
        return Ok(None);
    }
    let u = &scene.derived.units;
    let ny = scene.geometry.ny;
    let section = f.section.map_or(0.25 * ny as f64, |y| u.length(y));
    let ay = scene.derived.model.body_force[1];
    let downstream = if ay > 0.0 { 1.0 } else { -1.0 };
    let period = (case.boundary.y == crate::fluid::BoundaryKind::Periodic).then_some(ny as f64);
    let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
    crate::probes::flux::FluxMeter::new(
        section,
        ny,
        downstream,
        period,
        f.warmup,
        f.window,
        f.windows,
        f.jam_windows,
        crate::probes::flux::Ending::of(f),
        solver,
        &fixed,
    )
    .map(Some)
}

/// The throat meter of a case with rocks; throats up to `flux.channel_max_ar` moving-disc
/// diameters wide are channels.
fn channel_meter(
    case: &Case,
    scene: &Scene,
    solver: &mut dyn Solver,
) -> anyhow::Result<Option<crate::probes::channels::ChannelMeter>> {
    let moving: Vec<f64> = scene
        .particles
        .iter()
        .filter(|p| !p.fixed)
        .map(|p| 2.0 * p.radius)
        .collect();
    let d = if moving.is_empty() {
        case.scene.particle_diameter
    } else {
        moving.iter().sum::<f64>() / moving.len() as f64
    };
    let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
    crate::probes::channels::ChannelMeter::new(
        solver,
        &fixed,
        &scene.rock_polygons,
        (scene.geometry.nx, scene.geometry.ny),
        case.boundary.y == crate::fluid::BoundaryKind::Periodic,
        d,
        case.flux.channel_max_ar * d,
        case.flux.warmup,
    )
}

/// `channels.csv`: one row per throat.
fn write_channels_csv(
    out_dir: &std::path::Path,
    channels: &[crate::probes::channels::ChannelFlux],
) -> anyhow::Result<()> {
    let mut text = String::from("id,between,x0,y0,x1,y1,width,ar,q_f,q_s,q_total,role\n");
    for c in channels {
        text += &format!(
            "{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:e},{:e},{:e},{}\n",
            c.id, c.between, c.x0, c.y0, c.x1, c.y1, c.width, c.ar, c.q_f, c.q_s, c.q_total, c.role
        );
    }
    crate::output::atomic::write_atomic(&out_dir.join("channels.csv"), text.as_bytes())?;
    Ok(())
}

/// Area of the moving discs over the free area (cells minus fixed rocks, clipped at the
/// walls): φ_s of Eq 12.
pub fn moving_solid_fraction(scene: &Scene) -> f64 {
    let area = |fixed: bool| -> f64 {
        scene
            .particles
            .iter()
            .filter(|p| p.fixed == fixed)
            .map(|p| crate::scene::area_inside(p, &scene.dem_domain))
            .sum()
    };
    let free = scene.geometry.fluid_cells() as f64 - area(true);
    if free > 0.0 {
        area(false) / free
    } else {
        0.0
    }
}

/// `fluxes.csv`: one row per window (lattice units: area per step, positive downstream).
fn write_fluxes_csv(
    out_dir: &std::path::Path,
    flux: &crate::probes::FluxStats,
    warmup: u64,
    done: u64,
) -> anyhow::Result<()> {
    let mut text = String::from("window,first_step,last_step,q_f,q_s,q_total\n");
    for (w, (qf, qs)) in flux.q_f_windows.iter().zip(&flux.q_s_windows).enumerate() {
        let first = warmup + w as u64 * flux.window + 1;
        // The last window of a run that `until = "clog"` ended early ends with the run.
        let last = (first + flux.window - 1).min(done);
        text += &format!("{w},{first},{last},{qf:e},{qs:e},{:e}\n", qf + qs);
    }
    crate::output::atomic::write_atomic(&out_dir.join("fluxes.csv"), text.as_bytes())?;
    Ok(())
}

/// `passages.csv`: one row per downstream crossing of S by a moving disc centre, warm-up
/// included (lattice units: the sample step that saw it, the disc, its x then).
fn write_passages_csv(
    out_dir: &std::path::Path,
    passages: &[crate::probes::clogs::Passage],
) -> anyhow::Result<()> {
    let mut text = String::from("step,disc,x\n");
    for p in passages {
        text += &format!("{},{},{}\n", p.step, p.disc, p.x);
    }
    crate::output::atomic::write_atomic(&out_dir.join("passages.csv"), text.as_bytes())?;
    Ok(())
}

/// Adds the cells the discs cover to the output solid fraction and the frames' solid mask.
fn with_particles(
    mut m: crate::fluid::macroscopic::Macroscopic,
    solver: &dyn Solver,
    writer: &mut FieldWriter,
    geo: &crate::fluid::Geometry,
) -> crate::fluid::macroscopic::Macroscopic {
    if let Some(eps) = solver.particle_solid_fraction() {
        let base = &geo.solid_fraction;
        writer.solid_fraction = eps
            .iter()
            .enumerate()
            .map(|(k, &e)| (e + base.get(k).copied().unwrap_or(0.0)).min(1.0))
            .collect();
        for (k, &e) in eps.iter().enumerate() {
            m.solid[k] |= e >= 0.5;
        }
        writer.discs = solver
            .particle_rows()
            .iter()
            .zip(&solver.particle_radii())
            .map(|(p, &r)| [p.pos[0], p.pos[1], r])
            .collect();
    }
    m
}

/// Writes `summary.json` atomically.
pub fn write_summary(opts: &RunOptions, summary: &Summary) -> anyhow::Result<()> {
    write_json_atomic(&opts.out_dir.join("summary.json"), summary)?;
    Ok(())
}

fn mlups(cells: usize, steps: u64, t: Duration) -> f64 {
    let s = t.as_secs_f64();
    if s > 0.0 {
        cells as f64 * steps as f64 / s / 1e6
    } else {
        0.0
    }
}

/// Why a run stopped as unstable: a fluid cell or a disc.
#[derive(Clone, Debug)]
enum Fault {
    Cell(BadCell),
    Disc(BadDisc),
}

/// What the particle guard needs besides the solver's disc rows: the domain and which discs
/// are fixed (empty without particles).
struct DiscGuard {
    domain: crate::dem::DemDomain,
    fixed: Vec<bool>,
}

impl DiscGuard {
    fn new(scene: &Scene) -> Self {
        Self {
            domain: scene.dem_domain,
            fixed: scene.particles.iter().map(|p| p.fixed).collect(),
        }
    }
}

/// Both guards: the discs first (a disc that blows up drags the fluid with it, and naming the
/// disc is the useful diagnosis), then the fluid cells.
fn guard(
    solver: &mut dyn Solver,
    discs: &DiscGuard,
    mach_limit: f64,
) -> anyhow::Result<Option<Fault>> {
    if !discs.fixed.is_empty() {
        let samples: Vec<DiscSample> = solver
            .particle_rows()
            .iter()
            .zip(solver.particle_radii())
            .zip(&discs.fixed)
            .map(|((r, radius), &fixed)| DiscSample {
                pos: r.pos,
                vel: r.vel,
                omega: r.omega,
                force: r.force,
                torque: r.torque,
                radius,
                fixed,
            })
            .collect();
        if let Some(bad) = check_discs(&samples, &discs.domain, mach_limit) {
            return Ok(Some(Fault::Disc(bad)));
        }
    }
    Ok(solver.check(mach_limit)?.map(Fault::Cell))
}

/// Replays from the last good snapshot one step at a time to name the exact failing step and
/// cell or disc, then leaves the solver at the last good state.
fn locate_instability(
    solver: &mut dyn Solver,
    discs: &DiscGuard,
    good_step: u64,
    window: u64,
    mach_limit: f64,
) -> anyhow::Result<(u64, Fault)> {
    solver.restore_snapshot()?;
    for k in 1..=window {
        solver.advance(1)?;
        if let Some(bad) = guard(solver, discs, mach_limit)? {
            // The snapshot holds step good_step + k − 1, the last good one.
            solver.restore_snapshot()?;
            return Ok((good_step + k, bad));
        }
        solver.snapshot()?;
    }
    anyhow::bail!(
        "the instability seen over steps {good_step}..{} did not reproduce step by step",
        good_step + window
    )
}
