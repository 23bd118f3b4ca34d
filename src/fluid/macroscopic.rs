//! Fields read back from a post-collision distribution state: density, velocity, shear rate,
//! apparent viscosity and the yielded map for outputs, total mass, and the stability guard.
//! Both backends hand their state to these functions, so outputs are computed one way only.

use super::cell::{momentum, population_sum, stress_inputs};
use super::cpu::gather_row;
use super::geometry::Geometry;
use super::FluidModel;
use crate::lattice::{D, Q, W};
use crate::real::Real;
use rayon::prelude::*;

/// Cell fields in lattice units (index x + nx·y).
#[derive(Clone, Debug, Default)]
pub struct Macroscopic {
    pub density: Vec<f64>,
    pub velocity: Vec<[f64; D]>,
    pub shear_rate: Vec<f64>,
    pub viscosity: Vec<f64>,
    pub yielded: Vec<bool>,
    pub solid: Vec<bool>,
}

impl Macroscopic {
    pub fn max_speed(&self) -> f64 {
        self.velocity
            .iter()
            .map(|u| (u[0] * u[0] + u[1] * u[1]).sqrt())
            .fold(0.0, f64::max)
    }
}

/// (ρ, u, |γ̇|, ν_app, yielded, solid) of one cell.
type CellFields = (f64, [f64; D], f64, f64, bool, bool);

/// Computes the macroscopic fields of the streamed (pre-collision) populations, the same
/// moments the collision sees: ρ, u = (j + F/2)/ρ, and the strain rate from the corrected
/// non-equilibrium second moments.
pub fn macroscopic<T: Real>(state: &[T], geo: &Geometry, model: &FluidModel) -> Macroscopic {
    let (nx, ny) = (geo.nx, geo.ny);
    let law = model.rheology_kernel::<f64>();
    let tau0 = model.rheology.yield_stress();
    let s_plastic = 1.0 / model.tau_plastic();
    let [ax, ay] = model.body_force;
    let rows: Vec<Vec<CellFields>> = (0..ny)
        .into_par_iter()
        .map(|y| {
            let mut row = vec![T::zero(); Q * nx];
            gather_row(state, &mut row, y, geo);
            (0..nx)
                .map(|x| {
                    if geo.is_solid(x, y) {
                        return (model.density, [0.0; D], 0.0, 0.0, false, true);
                    }
                    let f: [f64; Q] = std::array::from_fn(|i| {
                        row[i * nx + x].to_f64_lossless() + W[i] * model.density
                    });
                    let (rho, u) = density_velocity(&f, model.body_force);
                    let force = [rho * ax, rho * ay];
                    let (pxx, pxy) = stress_inputs(&f, rho, u, force);
                    let (gamma, nu, yielded) = if model.is_non_newtonian() {
                        let (_, gamma) = law.relaxation_rate(rho, pxx, pxy);
                        let nu =
                            model
                                .rheology
                                .apparent_viscosity(model.plastic_viscosity, rho, gamma);
                        (gamma, nu, rho * nu * gamma > tau0)
                    } else {
                        let amp = 3.0 / rho * (0.25 * pxx * pxx + pxy * pxy).sqrt();
                        (s_plastic * amp, model.plastic_viscosity, true)
                    };
                    (rho, u, gamma, nu, yielded, false)
                })
                .collect()
        })
        .collect();
    let mut out = Macroscopic::default();
    for (rho, u, g, nu, yl, solid) in rows.into_iter().flatten() {
        out.density.push(rho);
        out.velocity.push(u);
        out.shear_rate.push(g);
        out.viscosity.push(nu);
        out.yielded.push(yl);
        out.solid.push(solid);
    }
    out
}

/// ρ and u = (j + F/2)/ρ (Guo's half-force shift, F = ρ a) of one cell's unshifted streamed
/// populations, in f64: the one place the output fields and the flux probes take them from.
/// The sums are `cell`'s; u is divided by ρ (the collision multiplies by 1/ρ), as the outputs
/// always were.
#[inline]
pub fn density_velocity(f: &[f64; Q], accel: [f64; D]) -> (f64, [f64; D]) {
    let rho = population_sum(f);
    let j = momentum(f);
    let mut u = [0.0; D];
    for a in 0..D {
        u[a] = (j[a] + 0.5 * (rho * accel[a])) / rho;
    }
    (rho, u)
}

/// Velocity (with the Guo half-force shift) of the cells of row y; zero in solid cells.
pub fn row_velocity<T: Real>(
    state: &[T],
    geo: &Geometry,
    model: &FluidModel,
    y: usize,
) -> Vec<[f64; D]> {
    let nx = geo.nx;
    let mut row = vec![T::zero(); Q * nx];
    gather_row(state, &mut row, y, geo);
    (0..nx)
        .map(|x| {
            if geo.is_solid(x, y) {
                return [0.0; D];
            }
            let f: [f64; Q] =
                std::array::from_fn(|i| row[i * nx + x].to_f64_lossless() + W[i] * model.density);
            density_velocity(&f, model.body_force).1
        })
        .collect()
}

/// Σ_x (1 − ε_x)·u_x·n over one row: the fluid flux through it, ε the discs' solid fraction.
pub fn row_flux(velocity: &[[f64; D]], particle_fraction: &[f32], normal: [f64; D]) -> f64 {
    velocity
        .iter()
        .enumerate()
        .map(|(x, u)| {
            let eps = particle_fraction.get(x).map_or(0.0, |&e| e.min(1.0) as f64);
            (1.0 - eps) * (u[0] * normal[0] + u[1] * normal[1])
        })
        .sum()
}

/// Total mass Σ f over the fluid cells: ρ0 per fluid cell plus the stored deviations (solid
/// cells hold zeros).
pub fn total_mass<T: Real>(state: &[T], geo: &Geometry, rho0: f64) -> f64 {
    let deviation: f64 = state
        .par_chunks(4096)
        .map(|c| c.iter().map(|v| v.to_f64_lossless()).sum::<f64>())
        .sum();
    geo.fluid_cells() as f64 * rho0 + deviation
}

/// Why a cell failed the stability guard.
#[derive(Clone, Debug, PartialEq)]
pub enum Instability {
    NotFinite,
    NonPositiveDensity(f64),
    MachTooHigh(f64),
}

impl std::fmt::Display for Instability {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Instability::NotFinite => write!(f, "a distribution value is NaN or infinite"),
            Instability::NonPositiveDensity(r) => write!(f, "density {r:.3e} is not positive"),
            Instability::MachTooHigh(ma) => write!(f, "Mach number {ma:.3} exceeds the limit"),
        }
    }
}

/// First failing cell, in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct BadCell {
    pub x: usize,
    pub y: usize,
    pub cause: Instability,
}

/// Scans a state for NaN/Inf, non-positive density or |u|/c_s above `mach_limit`, with the
/// moments the outputs report ([`macroscopic`]): the streamed populations, u = (j + F/2)/ρ
/// ([`density_velocity`]), |u| = √(u_x² + u_y²). So a state the guard passes never has a
/// cell above the limit in its fields or in summary.json's max_mach (issue 23: 0.515 with
/// run.max_mach = 0.5, when the guard read the unstreamed j without the half-force).
pub fn find_instability_streamed<T: Real>(
    state: &[T],
    geo: &Geometry,
    model: &FluidModel,
    mach_limit: f64,
) -> Option<BadCell> {
    let nx = geo.nx;
    let cs = (1.0f64 / 3.0).sqrt();
    (0..geo.ny).into_par_iter().find_map_first(|y| {
        let mut row = vec![T::zero(); Q * nx];
        gather_row(state, &mut row, y, geo);
        (0..nx).find_map(|x| {
            if geo.is_solid(x, y) {
                return None;
            }
            let f: [f64; Q] =
                std::array::from_fn(|i| row[i * nx + x].to_f64_lossless() + W[i] * model.density);
            let (rho, [ux, uy]) = density_velocity(&f, model.body_force);
            let cause = if !f.iter().all(|v| v.is_finite()) {
                Some(Instability::NotFinite)
            } else if rho <= 0.0 {
                Some(Instability::NonPositiveDensity(rho))
            } else {
                let ma = (ux * ux + uy * uy).sqrt() / cs;
                (ma > mach_limit).then_some(Instability::MachTooHigh(ma))
            };
            cause.map(|cause| BadCell { x, y, cause })
        })
    })
}

/// Scans a state for NaN/Inf, non-positive density or |u|/c_s above `mach_limit` in the stored
/// (unstreamed) moments, u = j/ρ without the half-force: what the GPU guard kernels evaluate
/// today, used to name the cell they flag. The run's guard is [`find_instability_streamed`],
/// which the GPU guard must match (issue 23, item 2).
pub fn find_instability<T: Real>(
    state: &[T],
    geo: &Geometry,
    rho0: f64,
    mach_limit: f64,
) -> Option<BadCell> {
    let nx = geo.nx;
    let cs = (1.0f64 / 3.0).sqrt();
    state
        .par_chunks(Q * nx)
        .enumerate()
        .find_map_first(|(y, row)| {
            (0..nx).find_map(|x| {
                if geo.is_solid(x, y) {
                    return None;
                }
                let f: [f64; Q] = std::array::from_fn(|i| row[i * nx + x].to_f64_lossless());
                let finite = f.iter().all(|v| v.is_finite());
                let rho = rho0 + population_sum(&f);
                let j = momentum(&f);
                let (jx, jy) = (j[0], j[1]);
                let cause = if !finite {
                    Some(Instability::NotFinite)
                } else if rho <= 0.0 {
                    Some(Instability::NonPositiveDensity(rho))
                } else {
                    let ma = (jx * jx + jy * jy).sqrt() / rho / cs;
                    (ma > mach_limit).then_some(Instability::MachTooHigh(ma))
                };
                cause.map(|cause| BadCell { x, y, cause })
            })
        })
}
