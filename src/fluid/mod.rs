//! The fluid (mortar): D2Q9 lattice Boltzmann on the CPU, and the pieces both backends share.
//!
//! `cell` holds the per-cell operators (moments, equilibrium, MRT, BGK, the partially saturated
//! collision), written once over a lane type and instantiated per cell and in AVX2 lanes
//! (`avx2`); `collision` and `rheology` (one file per law: Newtonian, Bingham,
//! Herschel–Bulkley) are the per-cell equations of the paper around them, `geometry` the domain's walls and solid cells, `cpu` the rayon solver, `macroscopic` the fields read back from a
//! distribution state (used for outputs of both backends and for the stability guard).

#[cfg(target_arch = "x86_64")]
pub mod avx2;
#[cfg(all(test, target_arch = "x86_64"))]
mod avx2_tests;
pub mod cell;
pub mod collision;
pub mod coverage;
pub mod cpu;
pub mod geometry;
pub mod imb;
pub mod macroscopic;
pub mod rheology;
pub mod stream_store;

pub use collision::CollisionKind;
pub use geometry::Geometry;

use crate::real::Real;
use collision::CollisionParams;
use rheology::{Rheology, RheologyKernel};

pub use crate::domain::BoundaryKind;

/// The fluid model in lattice units: what every backend needs besides the geometry.
#[derive(Clone, Debug, PartialEq)]
pub struct FluidModel {
    pub collision: CollisionKind,
    /// Reference density ρ0 (initial density of the fluid).
    pub density: f64,
    /// Plastic kinematic viscosity ν_p: the Newtonian viscosity, Bingham's μ_p/ρ0; for
    /// Herschel–Bulkley the smallest apparent viscosity the law reaches (validation), which
    /// only the fully covered cells of the immersed boundary use (B = 1 whatever τ).
    pub plastic_viscosity: f64,
    /// The law of the apparent viscosity (Newtonian skips all viscosity work).
    pub rheology: Rheology,
    /// Body acceleration [ax, ay].
    pub body_force: [f64; crate::lattice::D],
    /// MRT relaxation rates of the non-hydrodynamic moments.
    pub s_e: f64,
    pub s_eps: f64,
    pub s_q: f64,
}

impl FluidModel {
    /// Whether the viscosity is solved per cell (every law but the Newtonian one).
    pub fn is_non_newtonian(&self) -> bool {
        self.rheology.is_shear_dependent()
    }

    /// Relaxation time τ = 3ν + 1/2 of the plastic viscosity.
    pub fn tau_plastic(&self) -> f64 {
        3.0 * self.plastic_viscosity + 0.5
    }

    /// The rheology's coefficients in precision T.
    pub fn rheology_kernel<T: Real>(&self) -> RheologyKernel<T> {
        self.rheology.kernel(self.plastic_viscosity)
    }

    /// Kernel parameters in precision T.
    pub fn collision_params<T: Real>(&self) -> CollisionParams<T> {
        let s_nu = 1.0 / self.tau_plastic();
        let (s_e, s_eps, s_q) = match self.collision {
            CollisionKind::Mrt => (self.s_e, self.s_eps, self.s_q),
            CollisionKind::Bgk => (s_nu, s_nu, s_nu),
        };
        CollisionParams {
            kind: self.collision,
            s_e: T::lit(s_e),
            s_eps: T::lit(s_eps),
            s_q: T::lit(s_q),
            s_nu: T::lit(s_nu),
            accel: [T::lit(self.body_force[0]), T::lit(self.body_force[1])],
            rho0: T::lit(self.density),
        }
    }
}

/// Initial velocity field, lattice units.
#[derive(Clone, Debug, PartialEq)]
pub enum InitialFlow {
    /// Uniform velocity (zero = fluid at rest).
    Uniform([f64; crate::lattice::D]),
    /// Taylor–Green vortex u = u0 (−cos kx sin ky, sin kx cos ky)·… with one period over the
    /// domain, and its pressure field.
    TaylorGreen { u0: f64 },
}

impl InitialFlow {
    /// (ρ, ux, uy) at cell (x, y).
    pub fn at(&self, x: usize, y: usize, nx: usize, ny: usize, rho0: f64) -> (f64, f64, f64) {
        match *self {
            InitialFlow::Uniform(u) => (rho0, u[0], u[1]),
            InitialFlow::TaylorGreen { u0 } => {
                let kx = 2.0 * std::f64::consts::PI / nx as f64;
                let ky = 2.0 * std::f64::consts::PI / ny as f64;
                let (px, py) = (kx * (x as f64 + 0.5), ky * (y as f64 + 0.5));
                let ux = -u0 * (ky / kx).sqrt() * px.cos() * py.sin();
                let uy = u0 * (kx / ky).sqrt() * px.sin() * py.cos();
                // p = −ρ0 u0²/4 (ky/kx cos 2kx x + kx/ky cos 2ky y), ρ = ρ0 + p / c_s².
                let p = -rho0 * u0 * u0 / 4.0
                    * ((ky / kx) * (2.0 * px).cos() + (kx / ky) * (2.0 * py).cos());
                (rho0 + 3.0 * p, ux, uy)
            }
        }
    }
}
