//! The fluid backends and the choice between them. Each implements the narrow
//! `coupling::FluidBackend` interface; `create_solver` wraps the chosen one in the one
//! `CoupledSolver`.

pub mod cpu;

pub use crate::coupling::{Solver, State, TimeSplit, Transfer, TransferCount};

use crate::case::{BackendChoice, Precision};
use crate::coupling::CoupledSolver;
use crate::scene::Scene;
use cpu::CpuFluid;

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
        return Ok(match precision {
            Precision::F32 => Box::new(CoupledSolver::new(
                scene,
                crate::gpu::solver::GpuSolver::<f32>::new(ctx, scene)?,
            )?),
            Precision::F64 => Box::new(CoupledSolver::new(
                scene,
                crate::gpu::solver::GpuSolver::<f64>::new(ctx, scene)?,
            )?),
        });
    }
    Ok(match precision {
        Precision::F32 => Box::new(CoupledSolver::new(scene, CpuFluid::<f32>::new(scene))?),
        Precision::F64 => Box::new(CoupledSolver::new(scene, CpuFluid::<f64>::new(scene))?),
    })
}
