//! The coupled step (paper §2), written once over any fluid batch: fluid with the discs'
//! immersed boundary → hydrodynamic force and torque per disc → DEM substeps (contacts,
//! gravity, Eq 8) → new disc states → new covered cells for the next fluid step. A
//! [`FluidBatch`] (the CPU lattice, the GPU batch of K cases) owns only the lattices; the
//! coupled loop (`lockstep`) owns each case's DEM, the DEM's snapshot, the time split, the
//! flux probes and the transfer counters, and steps the cases in lock-step. Each case's
//! [`CoupledSolver`] is its run's view of the batch. A scene with only fixed rocks covers its
//! cells once and runs no DEM; a scene without particles has none of this.

pub mod fluid_batch;
mod lockstep;
pub mod particles;
pub mod probes;

pub use fluid_batch::{Changed, FluidBatch, SolverState, State, StateRef, Transfer, TransferCount};
pub use particles::{ParticleRow, ParticleSystem};
pub use probes::FluxProbe;

use crate::fluid::imb::{coverage_fraction, DiscState};
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::scene::Scene;
use lockstep::{CaseCoupling, Coupled};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// Accumulated time of the parts of a coupled step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TimeSplit {
    /// Lattice step, covered cells (partially saturated collision) and force read-back.
    pub fluid: std::time::Duration,
    /// Moving the covered cells to the new disc states.
    pub coverage: std::time::Duration,
    /// The DEM substeps.
    pub dem: std::time::Duration,
}

impl TimeSplit {
    /// Books the parts' durations (in a batch the fluid part is the whole batch's step).
    pub fn add(&mut self, fluid: Duration, dem: Duration, coverage: Duration) {
        self.fluid += fluid;
        self.dem += dem;
        self.coverage += coverage;
    }
}

/// The DEM side of a case's coupled step: its discs and where the coupled step's time went.
pub struct CaseDem {
    pub particles: ParticleSystem,
    pub split: TimeSplit,
}

impl CaseDem {
    /// The DEM half of one coupled step (paper §2): the fluid step's per-disc forces drive the
    /// DEM substeps; returns the discs' new states when the covered cells must move. The one
    /// place the coupled step's DEM part is written (the coupled loop calls it per case).
    pub fn after_fluid_step(&mut self, forces: &[[f64; 3]]) -> Option<Vec<DiscState>> {
        self.particles
            .apply_forces(forces)
            .then(|| self.particles.discs())
    }
}

/// A run's solver as the run loop, the meters and the tests see it.
pub trait Solver: Send {
    /// Advances `steps` time steps.
    fn advance(&mut self, steps: u64) -> anyhow::Result<()>;
    /// Keeps a copy of the current state (the last state known good).
    fn snapshot(&mut self) -> anyhow::Result<()>;
    /// Returns to the last snapshot.
    fn restore_snapshot(&mut self) -> anyhow::Result<()>;
    /// Stability guard: the first cell with NaN, ρ ≤ 0 or Mach above the limit.
    fn check(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>>;
    /// Output fields of the current state.
    fn macroscopic(&mut self) -> anyhow::Result<Macroscopic>;
    /// Σ f over the domain.
    fn total_mass(&mut self) -> anyhow::Result<f64>;
    /// The raw state (for equivalence tests and restarts).
    fn state(&mut self) -> anyhow::Result<State>;
    /// Everything a checkpoint must keep to continue bit for bit: the populations and the DEM.
    fn save_state(&mut self) -> anyhow::Result<SolverState>;
    /// Continues from `state` (of a solver built for the same scene); it is also the new
    /// snapshot, the last state known good.
    fn load_state(&mut self, state: &SolverState) -> anyhow::Result<()>;
    /// "cpu" or "gpu".
    fn backend(&self) -> &'static str;
    /// Device description.
    fn adapter(&self) -> String;
    /// The discs' current state (empty without particles).
    fn particle_rows(&self) -> Vec<ParticleRow>;
    /// Per-cell solid fraction the discs cover now, when there are discs.
    fn particle_solid_fraction(&self) -> Option<Vec<f32>>;
    /// Radii of the discs (cells), in the order of `particle_rows`.
    fn particle_radii(&self) -> Vec<f64>;
    /// Where the coupled step's time went so far (fluid / covered cells / DEM).
    fn time_split(&self) -> TimeSplit;
    /// Host–device traffic so far: the set-up and the stepping since.
    fn transfer(&self) -> TransferCount;
    /// Registers a flux probe; returns its index in `probe_fluxes`.
    fn add_probe(&mut self, probe: FluxProbe) -> anyhow::Result<usize>;
    /// All registered probes' fluxes in the current state (evaluated once per step reached).
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>>;
    /// Device memory allocated now (bytes), where the device reports it (None on the CPU).
    fn device_memory_bytes(&self) -> Option<u64> {
        None
    }
}

/// One case's solver: its view of the coupled batch it is stepped in (a single run is a
/// batch of one). Every call that needs a state first runs the booked steps of every case.
pub struct CoupledSolver<B: FluidBatch> {
    shared: Arc<Mutex<Coupled<B>>>,
    case: usize,
    cases: usize,
}

impl<B: FluidBatch> CoupledSolver<B> {
    /// Couples the scene's discs (if any) to a fluid batch of one built for the same scene.
    pub fn new(scene: &Scene, fluid: B) -> anyhow::Result<Self> {
        Ok(Self::batch(&[scene], fluid)?.remove(0))
    }

    /// One solver per case of `fluid`, built for `scenes` in order, stepped in lock-step.
    pub fn batch(scenes: &[&Scene], fluid: B) -> anyhow::Result<Vec<Self>> {
        let shared = Arc::new(Mutex::new(Coupled::new(scenes, fluid)?));
        Ok((0..scenes.len())
            .map(|case| Self {
                shared: shared.clone(),
                case,
                cases: scenes.len(),
            })
            .collect())
    }

    fn lock(&self) -> MutexGuard<'_, Coupled<B>> {
        self.shared.lock().expect("a case of the batch panicked")
    }

    /// The batch with every booked step run, with this case's index, the fluid batch and
    /// this case's coupling.
    fn settled(&self) -> anyhow::Result<MutexGuard<'_, Coupled<B>>> {
        let mut c = self.lock();
        c.flush()?;
        Ok(c)
    }

    /// Calls `f` on the fluid batch and this case's index, once every booked step has run
    /// (for benchmarks and tests of the backend itself).
    pub fn fluid<R>(&self, f: impl FnOnce(&mut B, usize) -> R) -> anyhow::Result<R> {
        let mut c = self.settled()?;
        Ok(f(&mut c.fluid, self.case))
    }

    /// This case's coupling and the fluid batch, settled; for the reads that cannot fail
    /// (a failed batch shows in the next fallible call).
    fn read<R>(&self, f: impl FnOnce(&CaseCoupling, &B) -> R) -> R {
        let mut c = self.lock();
        let _ = c.flush();
        f(&c.cases[self.case], &c.fluid)
    }

    /// The output fields or the mass of this case's current state.
    fn with_state<R>(
        &mut self,
        f: impl FnOnce(StateRef<'_>, &CaseCoupling) -> R,
    ) -> anyhow::Result<R> {
        let mut c = self.settled()?;
        let Coupled { fluid, cases, .. } = &mut *c;
        let state = fluid.download(self.case)?;
        Ok(f(state, &cases[self.case]))
    }
}

impl<B: FluidBatch> Solver for CoupledSolver<B> {
    fn advance(&mut self, steps: u64) -> anyhow::Result<()> {
        self.lock().book(self.case, steps)
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        let mut c = self.settled()?;
        c.fluid.snapshot(self.case)?;
        let case = &mut c.cases[self.case];
        if let Some(d) = &case.dem {
            case.dem_snapshot = d.particles.dem.save();
        }
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        let mut c = self.settled()?;
        c.fluid.restore(self.case)?;
        let case = &mut c.cases[self.case];
        if let Some(d) = &mut case.dem {
            d.particles.dem.restore(&case.dem_snapshot);
        }
        case.probe_cache = None;
        c.cover(self.case, Changed::All)
    }
    fn check(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        self.settled()?.fluid.guard(self.case, mach_limit)
    }
    fn macroscopic(&mut self) -> anyhow::Result<Macroscopic> {
        self.with_state(|f, c| match f {
            StateRef::F32(f) => macroscopic::macroscopic(f, &c.geometry, &c.model),
            StateRef::F64(f) => macroscopic::macroscopic(f, &c.geometry, &c.model),
        })
    }
    fn total_mass(&mut self) -> anyhow::Result<f64> {
        self.with_state(|f, c| match f {
            StateRef::F32(f) => macroscopic::total_mass(f, &c.geometry, c.model.density),
            StateRef::F64(f) => macroscopic::total_mass(f, &c.geometry, c.model.density),
        })
    }
    fn state(&mut self) -> anyhow::Result<State> {
        self.with_state(|f, _| f.to_owned())
    }
    fn save_state(&mut self) -> anyhow::Result<SolverState> {
        self.with_state(|f, c| SolverState {
            populations: f.to_owned(),
            dem: c.dem.as_ref().map(|d| d.particles.dem.save()),
        })
    }
    fn load_state(&mut self, state: &SolverState) -> anyhow::Result<()> {
        {
            let mut c = self.settled()?;
            match (&mut c.cases[self.case].dem, &state.dem) {
                (Some(d), Some(dem)) => {
                    let ps = &mut d.particles;
                    if dem.len() != ps.dem.particles.len() {
                        anyhow::bail!(
                            "the saved state has {} discs but the scene {}",
                            dem.len(),
                            ps.dem.particles.len()
                        );
                    }
                    ps.dem.restore(dem);
                }
                (None, None) => {}
                _ => anyhow::bail!("the saved state and the scene differ in having discs"),
            }
            c.fluid.upload(self.case, &state.populations)?;
            c.cases[self.case].probe_cache = None;
            c.cover(self.case, Changed::All)?;
        }
        self.snapshot()
    }
    fn backend(&self) -> &'static str {
        self.lock().fluid.name()
    }
    fn adapter(&self) -> String {
        self.lock().fluid.adapter()
    }
    fn particle_rows(&self) -> Vec<ParticleRow> {
        self.read(|c, _| c.dem.as_ref().map_or(Vec::new(), |d| d.particles.rows()))
    }
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        // Rasterised here on the host for outputs: the same cells and ε as the backend's.
        self.read(|c, _| {
            let g = &c.geometry;
            c.dem
                .as_ref()
                .map(|d| coverage_fraction(&d.particles.coverage(g), g.nx, g.ny))
        })
    }
    fn particle_radii(&self) -> Vec<f64> {
        self.read(|c, _| c.dem.as_ref().map_or(Vec::new(), |d| d.particles.radii()))
    }
    fn time_split(&self) -> TimeSplit {
        self.read(|c, _| c.dem.as_ref().map_or_else(TimeSplit::default, |d| d.split))
    }
    fn transfer(&self) -> TransferCount {
        // The booked steps first, so the counters hold what the steps asked for moved.
        let cases = self.cases;
        self.read(|c, fluid| TransferCount {
            setup: c.setup,
            run: fluid.transfer() - c.setup,
            steps: c.steps,
            batch_cases: (cases > 1).then_some(cases),
        })
    }
    fn add_probe(&mut self, probe: FluxProbe) -> anyhow::Result<usize> {
        let mut c = self.settled()?;
        let Coupled { fluid, cases, .. } = &mut *c;
        let case = &mut cases[self.case];
        case.probes.push(probe);
        case.probe_cache = None;
        fluid.set_probes(self.case, &case.probes)?;
        if case.steps == 0 {
            // Probes registered before the first step are part of the set-up.
            case.setup = fluid.transfer();
        }
        Ok(case.probes.len() - 1)
    }
    fn device_memory_bytes(&self) -> Option<u64> {
        self.lock().fluid.device_memory_bytes()
    }
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>> {
        let mut c = self.settled()?;
        let Coupled { fluid, cases, .. } = &mut *c;
        let case = &mut cases[self.case];
        if let Some((step, values)) = &case.probe_cache {
            if *step == case.steps {
                return Ok(values.clone());
            }
        }
        let values = fluid.probe_fluxes(self.case)?;
        case.probe_cache = Some((case.steps, values.clone()));
        Ok(values)
    }
}
