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
/// kernel and step for all of them), and the scenes with discs of one grid and variant a
/// [`crate::gpu::coupled_ensemble`] (one submission, one wait, one force read-back and one
/// disc upload per step for all of them, their DEMs run in lock-step), when there are two or
/// more of them; every other scene (immersed obstacles without discs, the CPU) gets the
/// solver [`create_solver`] makes. Where an ensemble cannot be set up, its scenes get their
/// own solvers. A scene whose solver cannot be built fails alone.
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
        for (coupled, group) in ensemble_groups(scenes, precision) {
            let members: Vec<&Scene> = group.iter().map(|&k| scenes[k]).collect();
            if let Ok(solvers) = ensemble_solvers(&members, coupled, choice, precision) {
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

/// The scenes that can share an ensemble, grouped by kind (true: with discs) and compiled
/// variant (grid included): groups of two or more, in order.
fn ensemble_groups(scenes: &[&Scene], precision: Precision) -> Vec<(bool, Vec<usize>)> {
    use crate::gpu::{coupled_ensemble, ensemble};
    let f64 = precision == Precision::F64;
    let mut groups: Vec<((bool, crate::gpu::shadergen::ShaderVariant), Vec<usize>)> = Vec::new();
    for (k, s) in scenes.iter().enumerate() {
        let key = if ensemble::fluid_only(s) {
            (false, ensemble::variant_of(s, f64))
        } else if coupled_ensemble::coupled(s) {
            (true, coupled_ensemble::variant_of(s, f64))
        } else {
            continue;
        };
        match groups.iter_mut().find(|(g, _)| *g == key) {
            Some((_, members)) => members.push(k),
            None => groups.push((key, vec![k])),
        }
    }
    groups
        .into_iter()
        .filter(|(_, m)| m.len() > 1)
        .map(|((coupled, _), m)| (coupled, m))
        .collect()
}

/// One ensemble of `scenes` (one kind, one variant), one solver per scene.
fn ensemble_solvers(
    scenes: &[&Scene],
    coupled: bool,
    choice: BackendChoice,
    precision: Precision,
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    let ctx = crate::gpu::context::GpuContext::new(choice == BackendChoice::Gpu, precision)?;
    match precision {
        Precision::F32 => solvers_of::<f32>(ctx, scenes, coupled),
        Precision::F64 => solvers_of::<f64>(ctx, scenes, coupled),
    }
}

fn solvers_of<T: crate::real::Real>(
    ctx: crate::gpu::context::GpuContext,
    scenes: &[&Scene],
    coupled: bool,
) -> anyhow::Result<Vec<Box<dyn Solver>>> {
    fn wrap<B: crate::coupling::FluidBackend + Send + 'static>(
        scenes: &[&Scene],
        cases: Vec<B>,
    ) -> anyhow::Result<Vec<Box<dyn Solver>>> {
        scenes
            .iter()
            .zip(cases)
            .map(|(s, f)| -> anyhow::Result<Box<dyn Solver>> {
                Ok(Box::new(CoupledSolver::new(s, f)?))
            })
            .collect()
    }
    if coupled {
        wrap(
            scenes,
            crate::gpu::coupled_ensemble::coupled_ensemble::<T>(ctx, scenes)?,
        )
    } else {
        wrap(scenes, crate::gpu::ensemble::ensemble::<T>(ctx, scenes)?)
    }
}
