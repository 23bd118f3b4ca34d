//! Scenes: a validated case turned into lattice-unit geometry, fluid model and initial flow.

pub mod obstacles;

use crate::case::{derived_parameters, Case, CaseError, DerivedParameters, InitialKind};
use crate::fluid::{Geometry, InitialFlow};
use std::path::Path;

/// Everything a solver needs, in lattice units.
#[derive(Clone, Debug)]
pub struct Scene {
    pub derived: DerivedParameters,
    pub geometry: Geometry,
    pub initial: InitialFlow,
}

impl Scene {
    /// Builds the scene of a validated case; `file` names the case in errors.
    pub fn build(case: &Case, file: &Path) -> Result<Scene, CaseError> {
        let derived = derived_parameters(case);
        let u = &derived.units;
        let (nx, ny) = (case.domain.nx, case.domain.ny);
        let solid = obstacles::rasterize(&case.obstacles, nx, ny, u);
        if !solid.is_empty() && solid.iter().all(|&e| e >= 1.0) {
            return Err(CaseError::Invalid {
                file: file.to_path_buf(),
                field: "obstacles".into(),
                value: format!("{} shapes", case.obstacles.len()),
                reason: "the obstacles cover every cell: no fluid is left".into(),
            });
        }
        let geometry = Geometry::new(nx, ny, case.boundary.x, case.boundary.y, solid);
        let initial = match case.initial.kind {
            InitialKind::Uniform => InitialFlow::Uniform([
                u.velocity(case.initial.velocity[0]),
                u.velocity(case.initial.velocity[1]),
            ]),
            InitialKind::TaylorGreen => InitialFlow::TaylorGreen {
                u0: u.velocity(case.initial.amplitude),
            },
        };
        Ok(Scene {
            derived,
            geometry,
            initial,
        })
    }
}
