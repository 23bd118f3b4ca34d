//! The stepping interface both backends implement, and the choice between them.

use crate::case::{BackendChoice, Precision};
use crate::fluid::cpu::CpuSolver;
use crate::fluid::macroscopic::{self, BadCell, Macroscopic};
use crate::fluid::FluidModel;
use crate::real::Real;
use crate::scene::Scene;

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
}

/// The rayon CPU path.
pub struct CpuBackend<T: Real> {
    solver: CpuSolver<T>,
    model: FluidModel,
    snapshot: Vec<T>,
}

impl<T: Real> CpuBackend<T> {
    pub fn new(scene: &Scene) -> Self {
        let solver = CpuSolver::new(scene.geometry.clone(), &scene.derived.model, &scene.initial);
        let snapshot = solver.state().to_vec();
        Self {
            solver,
            model: scene.derived.model.clone(),
            snapshot,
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
        self.solver.step(steps as usize);
        Ok(())
    }
    fn snapshot(&mut self) -> anyhow::Result<()> {
        self.snapshot.copy_from_slice(self.solver.state());
        Ok(())
    }
    fn restore_snapshot(&mut self) -> anyhow::Result<()> {
        self.solver.set_state(&self.snapshot);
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
