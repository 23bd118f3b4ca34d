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

/// The solvers of one batch (`--batch K`), in order: on a GPU, the fluid-only scenes of one
/// compiled variant share a [`crate::gpu::ensemble`] (one set of buffers, one dispatch per
/// kernel and step for all of them) when there are two or more of them; every other scene
/// (discs, immersed obstacles, the CPU) gets the solver [`create_solver`] makes. Where an
/// ensemble cannot be set up, its scenes get their own solvers. A scene whose solver cannot
/// be built fails alone.
pub fn create_batch_solvers(
    scenes: &[&Scene],
    choice: BackendChoice,
    precision: Precision,
) -> Vec<anyhow::Result<Box<dyn Solver>>> {
    let mut out: Vec<Option<anyhow::Result<Box<dyn Solver>>>> =
        scenes.iter().map(|_| None).collect();
    let want_gpu = match choice {
        BackendChoice::Cpu => false,
        BackendChoice::Gpu => true,
        BackendChoice::Auto => crate::gpu::context::hardware_gpu_available(),
    };
    if want_gpu {
        for group in ensemble_groups(scenes, precision) {
            let members: Vec<&Scene> = group.iter().map(|&k| scenes[k]).collect();
            if let Ok(solvers) = ensemble_solvers(&members, choice, precision) {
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

/// The fluid-only scenes grouped by compiled variant (groups of two or more, in order).
fn ensemble_groups(scenes: &[&Scene], precision: Precision) -> Vec<Vec<usize>> {
    use crate::gpu::ensemble::{fluid_only, variant_of};
    let f64 = precision == Precision::F64;
    let mut groups: Vec<(crate::gpu::shadergen::ShaderVariant, Vec<usize>)> = Vec::new();
    for (k, s) in scenes.iter().enumerate().filter(|(_, s)| fluid_only(s)) {
        let v = variant_of(s, f64);
        match groups.iter_mut().find(|(g, _)| *g == v) {
            Some((_, members)) => members.push(k),
            None => groups.push((v, vec![k])),
        }
    }
    groups
        .into_iter()
        .map(|(_, m)| m)
        .filter(|m| m.len() > 1)
        .collect()
}

/// One ensemble of `scenes` (fluid-only, one variant), one solver per scene.
fn ensemble_solvers(
    scenes: &[&Scene],
    choice: BackendChoice,
    precision: Precision,
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    let ctx = crate::gpu::context::GpuContext::new(choice == BackendChoice::Gpu, precision)?;
    match precision {
        Precision::F32 => coupled_ensemble::<f32>(ctx, scenes),
        Precision::F64 => coupled_ensemble::<f64>(ctx, scenes),
    }
}

fn coupled_ensemble<T: crate::real::Real>(
    ctx: crate::gpu::context::GpuContext,
    scenes: &[&Scene],
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    let cases = crate::gpu::ensemble::ensemble::<T>(ctx, scenes)?;
    scenes
        .iter()
        .zip(cases)
        .map(|(s, f)| -> anyhow::Result<Box<dyn Solver>> {
            Ok(Box::new(CoupledSolver::new(s, f)?))
        })
        .collect()
}
