//! The coupled step (paper §2): fluid with the discs' immersed boundary → hydrodynamic force
//! and torque per disc → DEM substeps (contacts, gravity, Eq 8) → new disc positions → new
//! covered cells for the next fluid step. A scene with only fixed rocks rasterises them once
//! and runs no DEM; a scene without particles has none of this.

use crate::dem::Dem;
use crate::fluid::imb::{rasterize, total_forces, Coverage, DiscState};
use crate::fluid::Geometry;
use crate::scene::Scene;

/// One disc's output row, lattice units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleRow {
    pub id: usize,
    pub pos: [f64; 2],
    pub vel: [f64; 2],
    pub omega: f64,
    /// Hydrodynamic force and torque of the last step.
    pub force: [f64; 2],
    pub torque: f64,
}

/// The discs of a scene and how they cover the lattice.
pub struct ParticleSystem {
    pub dem: Dem,
    scene_coupling: crate::case::CouplingCase,
    /// Whether any disc can move (else the coverage never changes and no DEM runs).
    pub moving: bool,
}

impl ParticleSystem {
    /// None for a scene without particles.
    pub fn from_scene(scene: &Scene) -> Option<Self> {
        if scene.particles.is_empty() {
            return None;
        }
        Some(Self {
            dem: Dem::new(scene.particles.clone(), scene.dem.clone(), scene.dem_domain),
            scene_coupling: scene.coupling.clone(),
            moving: scene.particles.iter().any(|p| !p.fixed),
        })
    }

    pub fn discs(&self) -> Vec<DiscState> {
        self.dem
            .particles
            .iter()
            .map(|p| DiscState {
                pos: p.pos,
                vel: if p.fixed { [0.0; 2] } else { p.vel },
                omega: if p.fixed { 0.0 } else { p.omega },
                radius: p.radius,
            })
            .collect()
    }

    pub fn coverage(&self, geo: &Geometry) -> Coverage {
        rasterize(
            &self.discs(),
            geo,
            self.scene_coupling.solid_fraction,
            self.scene_coupling.samples,
        )
    }

    /// Takes the fluid's forces of the step just done and, when discs move, advances the DEM
    /// over one fluid step. Returns true when the coverage must be rebuilt.
    pub fn after_fluid_step(&mut self, coverage: &Coverage) -> bool {
        let forces = total_forces(coverage, self.dem.particles.len());
        self.apply_forces(&forces)
    }

    /// The same with the per-disc (fx, fy, torque) already summed (the GPU reduces them).
    pub fn apply_forces(&mut self, forces: &[[f64; 3]]) -> bool {
        for (p, f) in self.dem.particles.iter_mut().zip(forces) {
            p.hydro_force = [f[0], f[1]];
            p.hydro_torque = f[2];
        }
        if self.moving {
            self.dem.advance(1.0);
        }
        self.moving
    }

    pub fn rows(&self) -> Vec<ParticleRow> {
        self.dem
            .particles
            .iter()
            .enumerate()
            .map(|(id, p)| ParticleRow {
                id,
                pos: p.pos,
                vel: if p.fixed { [0.0; 2] } else { p.vel },
                omega: if p.fixed { 0.0 } else { p.omega },
                force: p.hydro_force,
                torque: p.hydro_torque,
            })
            .collect()
    }
}
