//! The fluid backends and the choice between them. Each implements the narrow
//! `coupling::FluidBatch` interface; `create_solver` wraps the chosen one in the one
//! `CoupledSolver`. On a GPU every run is a batch (`gpu::batch`): a single run is a batch of
//! one case, and `--batch K` puts the scenes of one grid and compiled variant into one.

pub mod cpu;

pub use crate::coupling::{Solver, State, TimeSplit, Transfer, TransferCount};

use crate::case::{BackendChoice, Precision};
use crate::coupling::CoupledSolver;
use crate::scene::Scene;
use cpu::CpuFluid;

/// Whether `choice` runs on a GPU (`auto` takes a hardware GPU when wgpu finds one).
fn wants_gpu(choice: BackendChoice) -> bool {
    match choice {
        BackendChoice::Cpu => false,
        BackendChoice::Gpu => true,
        BackendChoice::Auto => crate::gpu::context::hardware_gpu_available(),
    }
}

/// Creates the solver a case asks for: on a GPU, a batch of one.
pub fn create_solver(
    scene: &Scene,
    choice: BackendChoice,
    precision: Precision,
) -> anyhow::Result<Box<dyn Solver>> {
    if wants_gpu(choice) {
        let mut solvers = gpu_batch(&[scene], choice, precision)?;
        return Ok(solvers.remove(0));
    }
    Ok(match precision {
        Precision::F32 => Box::new(CoupledSolver::new(scene, CpuFluid::<f32>::new(scene))?),
        Precision::F64 => Box::new(CoupledSolver::new(scene, CpuFluid::<f64>::new(scene))?),
    })
}

/// The solvers of one batch (`--batch K`), in order: on a GPU, the scenes of one compiled
/// variant (grid included) share a [`crate::gpu::batch`] (one set of buffers, one dispatch
/// per kernel and step for all of them; with discs one submission, one wait, one force
/// read-back and one disc upload per step, their DEMs run in lock-step); on the CPU each
/// scene gets its own solver. Where a batch cannot be set up, its scenes get batches of one;
/// a scene whose solver cannot be built fails alone.
pub fn create_batch_solvers(
    scenes: &[&Scene],
    choice: BackendChoice,
    precision: Precision,
) -> Vec<anyhow::Result<Box<dyn Solver>>> {
    let mut out: Vec<Option<anyhow::Result<Box<dyn Solver>>>> =
        scenes.iter().map(|_| None).collect();
    if wants_gpu(choice) {
        for group in batch_groups(scenes, precision) {
            let members: Vec<&Scene> = group.iter().map(|&k| scenes[k]).collect();
            if let Ok(solvers) = gpu_batch(&members, choice, precision) {
                for (k, s) in group.into_iter().zip(solvers) {
                    out[k] = Some(Ok(s));
                }
            }
        }
    }
    out.into_iter()
        .zip(scenes)
        .map(|(s, scene)| s.unwrap_or_else(|| create_solver(scene, choice, precision)))
        .collect()
}

/// The scenes that can share a batch, grouped by compiled variant (grid included), in order.
fn batch_groups(scenes: &[&Scene], precision: Precision) -> Vec<Vec<usize>> {
    use crate::gpu::{shadergen::ShaderVariant, step::variant_of};
    let f64 = precision == Precision::F64;
    let mut groups: Vec<(ShaderVariant, Vec<usize>)> = Vec::new();
    for (k, s) in scenes.iter().enumerate() {
        let key = variant_of(s, f64, 1);
        match groups.iter_mut().find(|(g, _)| *g == key) {
            Some((_, members)) => members.push(k),
            None => groups.push((key, vec![k])),
        }
    }
    groups.into_iter().map(|(_, m)| m).collect()
}

/// One GPU batch of `scenes` (one variant), one solver per scene.
fn gpu_batch(
    scenes: &[&Scene],
    choice: BackendChoice,
    precision: Precision,
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    let ctx = crate::gpu::context::GpuContext::new(choice == BackendChoice::Gpu, precision)?;
    match precision {
        Precision::F32 => solvers_of::<f32>(ctx, scenes),
        Precision::F64 => solvers_of::<f64>(ctx, scenes),
    }
}

fn solvers_of<T: crate::real::Real>(
    ctx: crate::gpu::context::GpuContext,
    scenes: &[&Scene],
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    let batch = crate::gpu::batch::batch::<T>(ctx, scenes)?;
    Ok(CoupledSolver::batch(scenes, batch)?
        .into_iter()
        .map(|s| Box::new(s) as Box<dyn Solver>)
        .collect())
}
