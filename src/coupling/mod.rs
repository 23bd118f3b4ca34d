//! The coupled step (paper §2), written once over any fluid backend: fluid with the discs'
//! immersed boundary → hydrodynamic force and torque per disc → DEM substeps (contacts,
//! gravity, Eq 8) → new disc states → new covered cells for the next fluid step. The
//! `CoupledSolver` owns the DEM, the disc states the coverage is built from, the snapshot of
//! the DEM, the time split, the flux probes and the transfer counters; a `FluidBackend` (CPU or
//! GPU) owns only the lattice. A scene with only fixed rocks covers its cells once and runs no
//! DEM; a scene without particles has none of this.

pub mod fluid_backend;
pub mod particles;
pub mod probes;

pub use fluid_backend::{
    Changed, FluidBackend, SolverState, State, StateRef, Transfer, TransferCount,
};
pub use particles::{ParticleRow, ParticleSystem};
pub use probes::FluxProbe;

use crate::dem::DemState;
use crate::fluid::imb::{coverage_fraction, DiscState};
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::fluid::{FluidModel, Geometry};
use crate::scene::Scene;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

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
    /// Books one coupled step: fluid until `forces_ready`, DEM until `dem_done`, and the
    /// coverage rebuild from then until now.
    pub fn record(&mut self, start: Instant, forces_ready: Instant, dem_done: Instant) {
        self.fluid += forces_ready - start;
        self.dem += dem_done - forces_ready;
        self.coverage += dem_done.elapsed();
    }

    /// Books the parts' durations directly (a coupled ensemble, whose fluid part is the
    /// whole batch's step).
    pub fn add(&mut self, fluid: Duration, dem: Duration, coverage: Duration) {
        self.fluid += fluid;
        self.dem += dem;
        self.coverage += coverage;
    }
}

/// The DEM side of a case's coupled step: its discs and where the coupled step's time went.
/// Shared ([`SharedDem`]) with a backend that runs the DEM itself: a coupled GPU ensemble
/// (`gpu::batch`) steps the DEMs of all its cases in lock-step with their lattices.
pub struct CaseDem {
    pub particles: ParticleSystem,
    pub split: TimeSplit,
}

/// A case's DEM as the coupled solver and its backend share it.
pub type SharedDem = Arc<Mutex<CaseDem>>;

impl CaseDem {
    /// The DEM half of one coupled step (paper §2): the fluid step's per-disc forces drive the
    /// DEM substeps; returns the discs' new states when the covered cells must move. The one
    /// place the coupled step's DEM part is written: [`CoupledSolver`] and the coupled
    /// ensemble both call it.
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

/// The coupled solver over fluid backend `B`.
pub struct CoupledSolver<B: FluidBackend> {
    fluid: B,
    geometry: Geometry,
    model: FluidModel,
    particles: Option<SharedDem>,
    /// The backend steps the DEM itself ([`FluidBackend::attach_dem`]).
    backend_dem: bool,
    dem_snapshot: DemState,
    probes: Vec<FluxProbe>,
    /// The last probe evaluation and the step it was taken at.
    probe_cache: Option<(u64, Vec<f64>)>,
    /// Steps advanced (replays included), for the per-step transfer figures.
    steps: u64,
    /// The backend's traffic when set-up was done.
    setup: Transfer,
    /// The scene has immersed obstacle cells (static covered cells, also without discs).
    static_cover: bool,
}

impl<B: FluidBackend> CoupledSolver<B> {
    /// Couples the scene's discs (if any) to a backend built for the same scene.
    pub fn new(scene: &Scene, fluid: B) -> anyhow::Result<Self> {
        let mut fluid = fluid;
        let particles = ParticleSystem::from_scene(scene);
        let dem_snapshot = particles
            .as_ref()
            .map_or_else(Default::default, |p| p.dem.save());
        let particles = particles.map(|particles| {
            Arc::new(Mutex::new(CaseDem {
                particles,
                split: TimeSplit::default(),
            }))
        });
        let backend_dem = particles.as_ref().is_some_and(|d| fluid.attach_dem(d));
        let mut s = Self {
            fluid,
            geometry: scene.geometry.clone(),
            model: scene.derived.model.clone(),
            particles,
            backend_dem,
            dem_snapshot,
            probes: Vec::new(),
            probe_cache: None,
            steps: 0,
            setup: Transfer::default(),
            static_cover: !scene.obstacle_cells.is_empty(),
        };
        s.cover(Changed::All)?;
        s.setup = s.fluid.transfer();
        Ok(s)
    }

    /// The fluid backend (for benchmarks and tests of the backend itself).
    pub fn fluid(&mut self) -> &mut B {
        &mut self.fluid
    }

    /// The case's DEM, once the backend has run every step booked (None without particles).
    /// The lock is never held across a call into the backend, which may lock it to step.
    fn dem(&self) -> Option<MutexGuard<'_, CaseDem>> {
        self.fluid.settle();
        self.particles
            .as_ref()
            .map(|d| d.lock().expect("a DEM step panicked"))
    }

    fn cover(&mut self, changed: Changed) -> anyhow::Result<()> {
        let discs = self.dem().map(|d| d.particles.discs());
        if let Some(discs) = discs {
            self.fluid.cover(&discs, changed)?;
        } else if self.static_cover && changed == Changed::All {
            // Immersed obstacles without discs: their static cells only.
            self.fluid.cover(&[], changed)?;
        }
        Ok(())
    }

    /// One coupled step: fluid with the current covered cells, the forces to the DEM, the
    /// DEM substeps, the covered cells moved with the discs.
    fn coupled_step(&mut self) -> anyhow::Result<()> {
        let t0 = Instant::now();
        self.fluid.step(1, true)?;
        let forces = self.fluid.disc_forces()?;
        let t1 = Instant::now();
        let moved = self.dem().expect("coupled").after_fluid_step(&forces);
        let t2 = Instant::now();
        if let Some(discs) = moved {
            self.fluid.cover(&discs, Changed::Moving)?;
        }
        self.dem().expect("coupled").split.record(t0, t1, t2);
        Ok(())
    }
}

impl<B: FluidBackend + Send> Solver for CoupledSolver<B> {
    fn advance(&mut self, steps: u64) -> anyhow::Result<()> {
        // Not `dem()`: booking steps must not run those already booked (a fixed property).
        let moving = self
            .particles
            .as_ref()
            .map(|d| d.lock().expect("DEM").particles.moving);
        match moving {
            None => self.fluid.step(steps, false)?,
            // The backend runs the coupled steps (DEM included) when a state is needed.
            Some(_) if self.backend_dem => self.fluid.step(steps, true)?,
            Some(false) => {
                // Fixed rocks only: the covered cells never change and no DEM runs, so the
                // steps go as one batch and only the last step's forces (for the outputs) are
                // needed, exactly as if taken every step.
                if steps > 0 {
                    let t0 = Instant::now();
                    self.fluid.step(steps, true)?;
                    let forces = self.fluid.disc_forces()?;
                    let t1 = Instant::now();
                    let mut d = self.dem().expect("coupled");
                    d.particles.apply_forces(&forces);
                    d.split.record(t0, t1, Instant::now());
                }
            }
            Some(true) => {
                for _ in 0..steps {
                    self.coupled_step()?;
                }
            }
        }
        self.steps += steps;
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.fluid.snapshot()?;
        if let Some(saved) = self.dem().map(|d| d.particles.dem.save()) {
            self.dem_snapshot = saved;
        }
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        self.fluid.restore()?;
        if let Some(mut d) = self.dem() {
            d.particles.dem.restore(&self.dem_snapshot);
        }
        self.probe_cache = None;
        self.cover(Changed::All)
    }
    fn check(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        self.fluid.guard(mach_limit)
    }
    fn macroscopic(&mut self) -> anyhow::Result<Macroscopic> {
        let (geo, model) = (&self.geometry, &self.model);
        Ok(match self.fluid.download()? {
            StateRef::F32(f) => macroscopic::macroscopic(f, geo, model),
            StateRef::F64(f) => macroscopic::macroscopic(f, geo, model),
        })
    }
    fn total_mass(&mut self) -> anyhow::Result<f64> {
        let (geo, rho0) = (&self.geometry, self.model.density);
        Ok(match self.fluid.download()? {
            StateRef::F32(f) => macroscopic::total_mass(f, geo, rho0),
            StateRef::F64(f) => macroscopic::total_mass(f, geo, rho0),
        })
    }
    fn state(&mut self) -> anyhow::Result<State> {
        Ok(self.fluid.download()?.to_owned())
    }
    fn save_state(&mut self) -> anyhow::Result<SolverState> {
        let populations = self.fluid.download()?.to_owned();
        Ok(SolverState {
            populations,
            dem: self.dem().map(|d| d.particles.dem.save()),
        })
    }
    fn load_state(&mut self, state: &SolverState) -> anyhow::Result<()> {
        match (self.dem(), &state.dem) {
            (Some(mut d), Some(dem)) => {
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
        self.fluid.upload(&state.populations)?;
        self.probe_cache = None;
        self.cover(Changed::All)?;
        self.snapshot()
    }
    fn backend(&self) -> &'static str {
        self.fluid.name()
    }
    fn adapter(&self) -> String {
        self.fluid.adapter()
    }
    fn particle_rows(&self) -> Vec<ParticleRow> {
        self.dem().map_or(Vec::new(), |d| d.particles.rows())
    }
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        // Rasterised here on the host for outputs: the same cells and ε as the backend's.
        self.dem().map(|d| {
            let g = &self.geometry;
            coverage_fraction(&d.particles.coverage(g), g.nx, g.ny)
        })
    }
    fn particle_radii(&self) -> Vec<f64> {
        self.dem().map_or(Vec::new(), |d| d.particles.radii())
    }
    fn time_split(&self) -> TimeSplit {
        self.dem().map_or_else(TimeSplit::default, |d| d.split)
    }
    fn transfer(&self) -> TransferCount {
        TransferCount {
            setup: self.setup,
            run: self.fluid.transfer() - self.setup,
            steps: self.steps,
            batch_cases: self.fluid.batch_cases(),
        }
    }
    fn add_probe(&mut self, probe: FluxProbe) -> anyhow::Result<usize> {
        self.probes.push(probe);
        self.probe_cache = None;
        self.fluid.set_probes(&self.probes)?;
        if self.steps == 0 {
            // Probes registered before the first step are part of the set-up.
            self.setup = self.fluid.transfer();
        }
        Ok(self.probes.len() - 1)
    }
    fn device_memory_bytes(&self) -> Option<u64> {
        self.fluid.device_memory_bytes()
    }
    fn probe_fluxes(&mut self) -> anyhow::Result<Vec<f64>> {
        if let Some((step, values)) = &self.probe_cache {
            if *step == self.steps {
                return Ok(values.clone());
            }
        }
        let values = self.fluid.probe_fluxes()?;
        self.probe_cache = Some((self.steps, values.clone()));
        Ok(values)
    }
}
