//! The discs of a scene (paper §2): the DEM that moves them and the fluid's view of them. After
//! each fluid step the hydrodynamic force and torque per disc drive the DEM substeps (contacts,
//! gravity, Eq 8); the discs' new states then set the covered cells of the next fluid step. A
//! scene with only fixed rocks runs no DEM.

use crate::case::CouplingCase;
use crate::dem::Dem;
use crate::fluid::imb::{rasterize, Coverage, DiscState};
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
    /// How a disc's cells get their solid fraction ε (shared by both backends).
    pub coupling: CouplingCase,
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
            dem: Dem::new(scene.particles.clone(), scene.dem.clone(), scene.dem_domain)
                .with_field(scene.rock_field.clone()),
            coupling: scene.coupling.clone(),
            moving: scene.particles.iter().any(|p| !p.fixed),
        })
    }

    /// What the fluid sees of each disc (a fixed rock has no velocity; a moving disc covers
    /// cells with its hydraulic radius).
    pub fn discs(&self) -> Vec<DiscState> {
        self.dem
            .particles
            .iter()
            .map(|p| DiscState {
                pos: p.pos,
                vel: if p.fixed { [0.0; 2] } else { p.vel },
                omega: if p.fixed { 0.0 } else { p.omega },
                // The immersed boundary's radius (coupling.hydraulic_radius), not the contacts'.
                radius: self.coupling.coverage_radius(p.radius, p.fixed),
            })
            .collect()
    }

    /// The covered cells of the discs' current positions (the CPU rasterisation).
    pub fn coverage(&self, geo: &Geometry) -> Coverage {
        rasterize(
            &self.discs(),
            geo,
            self.coupling.solid_fraction,
            self.coupling.samples,
        )
    }

    /// Takes the per-disc (fx, fy, torque) of the fluid step just done and, when discs move,
    /// advances the DEM over one fluid step. Returns true when the covered cells must move.
    pub fn apply_forces(&mut self, forces: &[[f64; 3]]) -> bool {
        for (p, f) in self.dem.particles.iter_mut().zip(forces) {
            p.hydro_force = [f[0], f[1]];
            p.hydro_torque = f[2];
        }
        if self.moving {
            // The virtual mass of light discs needs the last fluid step's acceleration.
            crate::dem::integrate::estimate_accelerations(&mut self.dem.particles, 1.0);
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

    pub fn radii(&self) -> Vec<f64> {
        self.dem.particles.iter().map(|p| p.radius).collect()
    }

    /// Which discs are fixed rocks, in order.
    pub fn fixed(&self) -> Vec<bool> {
        self.dem.particles.iter().map(|p| p.fixed).collect()
    }
}
