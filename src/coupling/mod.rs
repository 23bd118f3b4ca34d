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
use crate::fluid::imb::coverage_fraction;
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::fluid::{FluidModel, Geometry};
use crate::scene::Scene;
use std::time::Instant;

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
    particles: Option<ParticleSystem>,
    dem_snapshot: DemState,
    split: TimeSplit,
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
        let particles = ParticleSystem::from_scene(scene);
        let dem_snapshot = particles
            .as_ref()
            .map_or_else(Default::default, |p| p.dem.save());
        let mut s = Self {
            fluid,
            geometry: scene.geometry.clone(),
            model: scene.derived.model.clone(),
            particles,
            dem_snapshot,
            split: TimeSplit::default(),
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

    fn cover(&mut self, changed: Changed) -> anyhow::Result<()> {
        if let Some(ps) = &self.particles {
            self.fluid.cover(&ps.discs(), changed)?;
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
        let ps = self.particles.as_mut().expect("coupled");
        let moved = ps.apply_forces(&forces);
        let t2 = Instant::now();
        if moved {
            self.cover(Changed::Moving)?;
        }
        self.split.record(t0, t1, t2);
        Ok(())
    }
}

impl<B: FluidBackend + Send> Solver for CoupledSolver<B> {
    fn advance(&mut self, steps: u64) -> anyhow::Result<()> {
        match &mut self.particles {
            None => self.fluid.step(steps, false)?,
            Some(ps) if !ps.moving => {
                // Fixed rocks only: the covered cells never change and no DEM runs, so the
                // steps go as one batch and only the last step's forces (for the outputs) are
                // needed, exactly as if taken every step.
                if steps > 0 {
                    let t0 = Instant::now();
                    self.fluid.step(steps, true)?;
                    let forces = self.fluid.disc_forces()?;
                    let t1 = Instant::now();
                    ps.apply_forces(&forces);
                    self.split.record(t0, t1, Instant::now());
                }
            }
            Some(_) => {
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
        if let Some(ps) = &self.particles {
            self.dem_snapshot = ps.dem.save();
        }
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        self.fluid.restore()?;
        if let Some(ps) = &mut self.particles {
            ps.dem.restore(&self.dem_snapshot);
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
        Ok(SolverState {
            populations: self.fluid.download()?.to_owned(),
            dem: self.particles.as_ref().map(|ps| ps.dem.save()),
        })
    }
    fn load_state(&mut self, state: &SolverState) -> anyhow::Result<()> {
        match (&mut self.particles, &state.dem) {
            (Some(ps), Some(dem)) => {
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
        self.particles.as_ref().map_or(Vec::new(), |p| p.rows())
    }
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        // Rasterised here on the host for outputs: the same cells and ε as the backend's.
        self.particles.as_ref().map(|ps| {
            let g = &self.geometry;
            coverage_fraction(&ps.coverage(g), g.nx, g.ny)
        })
    }
    fn particle_radii(&self) -> Vec<f64> {
        self.particles.as_ref().map_or(Vec::new(), |p| p.radii())
    }
    fn time_split(&self) -> TimeSplit {
        self.split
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
