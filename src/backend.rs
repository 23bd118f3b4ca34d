//! The stepping interface both backends implement, and the choice between them.

use crate::case::{BackendChoice, Precision};
use crate::coupling::{ParticleRow, ParticleSystem};
use crate::fluid::cpu::CpuSolver;
use crate::fluid::imb::{coverage_fraction, row_coverage_fraction};
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::fluid::FluidModel;
use crate::real::Real;
use crate::scene::Scene;
use std::time::Instant;

/// A distribution state in either precision, layout `f[(y·Q + i)·nx + x]`.
#[derive(Clone, Debug)]
pub enum State {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl State {
    pub fn len(&self) -> usize {
        match self {
            State::F32(v) => v.len(),
            State::F64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Value k widened to f64.
    pub fn get(&self, k: usize) -> f64 {
        match self {
            State::F32(v) => v[k] as f64,
            State::F64(v) => v[k],
        }
    }
}

/// One fluid solver: advances the lattice and reads it back.
pub trait Solver {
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
    /// "cpu" or "gpu".
    fn backend(&self) -> &'static str;
    /// Device description.
    fn adapter(&self) -> String;
    /// The discs' current state (empty without particles).
    fn particle_rows(&self) -> Vec<ParticleRow> {
        Vec::new()
    }
    /// Per-cell solid fraction the discs cover now, when there are discs.
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        None
    }
    /// Radii of the discs (cells), in the order of `particle_rows`.
    fn particle_radii(&self) -> Vec<f64> {
        Vec::new()
    }
    /// Where the coupled step's time went so far (fluid / immersed boundary / DEM).
    fn time_split(&self) -> TimeSplit {
        TimeSplit::default()
    }
    /// Fluid flux through row y, Σ_x (1 − ε)·u·n (ε: the discs' solid fraction; solid cells
    /// carry no flow).
    fn section_flux(&mut self, y: usize, normal: [f64; 2]) -> anyhow::Result<f64>;
}

/// Accumulated time of the parts of a coupled step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TimeSplit {
    /// Lattice step, covered cells (partially saturated collision) included.
    pub fluid: std::time::Duration,
    /// Rebuilding the covered cells from the disc positions.
    pub coverage: std::time::Duration,
    /// Force sums and the DEM substeps.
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

/// The rayon CPU path, with the coupled discs when the scene has any.
pub struct CpuBackend<T: Real> {
    solver: CpuSolver<T>,
    model: FluidModel,
    snapshot: Vec<T>,
    particles: Option<ParticleSystem>,
    particle_snapshot: crate::dem::DemState,
    split: TimeSplit,
}

impl<T: Real> CpuBackend<T> {
    pub fn new(scene: &Scene) -> Self {
        let mut solver =
            CpuSolver::new(scene.geometry.clone(), &scene.derived.model, &scene.initial);
        let particles = ParticleSystem::from_scene(scene);
        if let Some(ps) = &particles {
            solver.discs = ps.discs();
            solver.coverage = ps.coverage(&solver.geometry);
        }
        let snapshot = solver.state().to_vec();
        let particle_snapshot = particles
            .as_ref()
            .map_or_else(Default::default, |p| p.dem.save());
        Self {
            solver,
            model: scene.derived.model.clone(),
            snapshot,
            particles,
            particle_snapshot,
            split: TimeSplit::default(),
        }
    }

    fn refresh_coverage(&mut self) {
        if let Some(ps) = &self.particles {
            self.solver.discs = ps.discs();
            self.solver.coverage = ps.coverage(&self.solver.geometry);
        }
    }
}

/// Wraps a typed state.
pub trait IntoState {
    fn into_state(v: Vec<Self>) -> State
    where
        Self: Sized;
}
impl IntoState for f32 {
    fn into_state(v: Vec<f32>) -> State {
        State::F32(v)
    }
}
impl IntoState for f64 {
    fn into_state(v: Vec<f64>) -> State {
        State::F64(v)
    }
}

impl<T: Real + IntoState> Solver for CpuBackend<T> {
    fn advance(&mut self, steps: u64) -> anyhow::Result<()> {
        if self.particles.is_none() {
            self.solver.step(steps as usize);
            return Ok(());
        }
        for _ in 0..steps {
            let t0 = Instant::now();
            self.solver.step(1);
            let t1 = Instant::now();
            let ps = self.particles.as_mut().expect("particles");
            let moved = ps.after_fluid_step(&self.solver.coverage);
            let t2 = Instant::now();
            if moved {
                self.refresh_coverage();
            }
            self.split.record(t0, t1, t2);
        }
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.snapshot.copy_from_slice(self.solver.state());
        if let Some(ps) = &self.particles {
            self.particle_snapshot = ps.dem.save();
        }
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        self.solver.set_state(&self.snapshot);
        if let Some(ps) = &mut self.particles {
            ps.dem.restore(&self.particle_snapshot);
        }
        self.refresh_coverage();
        Ok(())
    }
    fn check(&mut self, mach_limit: f64) -> anyhow::Result<Option<BadCell>> {
        Ok(macroscopic::find_instability(
            self.solver.state(),
            &self.solver.geometry,
            self.model.density,
            mach_limit,
        ))
    }
    fn macroscopic(&mut self) -> anyhow::Result<Macroscopic> {
        Ok(macroscopic::macroscopic(
            self.solver.state(),
            &self.solver.geometry,
            &self.model,
        ))
    }
    fn total_mass(&mut self) -> anyhow::Result<f64> {
        Ok(macroscopic::total_mass(
            self.solver.state(),
            &self.solver.geometry,
            self.model.density,
        ))
    }
    fn state(&mut self) -> anyhow::Result<State> {
        Ok(T::into_state(self.solver.state().to_vec()))
    }
    fn backend(&self) -> &'static str {
        "cpu"
    }
    fn adapter(&self) -> String {
        format!("rayon, {} threads", rayon::current_num_threads())
    }
    fn particle_rows(&self) -> Vec<ParticleRow> {
        self.particles.as_ref().map_or(Vec::new(), |p| p.rows())
    }
    fn time_split(&self) -> TimeSplit {
        self.split
    }
    fn particle_radii(&self) -> Vec<f64> {
        self.particles.as_ref().map_or(Vec::new(), |p| {
            p.dem.particles.iter().map(|q| q.radius).collect()
        })
    }
    fn particle_solid_fraction(&self) -> Option<Vec<f32>> {
        self.particles.as_ref().map(|_| {
            let g = &self.solver.geometry;
            coverage_fraction(&self.solver.coverage, g.nx, g.ny)
        })
    }
    fn section_flux(&mut self, y: usize, normal: [f64; 2]) -> anyhow::Result<f64> {
        let g = &self.solver.geometry;
        let u = macroscopic::row_velocity(self.solver.state(), g, &self.model, y);
        let eps = row_coverage_fraction(&self.solver.coverage, y, g.nx);
        Ok(macroscopic::row_flux(&u, &eps, normal))
    }
}

/// Creates the solver a case asks for. `auto` takes a hardware GPU when wgpu finds one.
pub fn create_solver(
    scene: &Scene,
    choice: BackendChoice,
    precision: Precision,
) -> anyhow::Result<Box<dyn Solver>> {
    let want_gpu = match choice {
        BackendChoice::Cpu => false,
        BackendChoice::Gpu => true,
        BackendChoice::Auto => crate::gpu::context::hardware_gpu_available(),
    };
    if want_gpu {
        let ctx = crate::gpu::context::GpuContext::new(choice == BackendChoice::Gpu, precision)?;
        return crate::gpu::solver::create(ctx, scene, precision);
    }
    Ok(match precision {
        Precision::F32 => Box::new(CpuBackend::<f32>::new(scene)),
        Precision::F64 => Box::new(CpuBackend::<f64>::new(scene)),
    })
}
