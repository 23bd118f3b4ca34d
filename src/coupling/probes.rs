//! Flux probes: the fluid flux Q = Σ_k w_k (1 − ε_k)·u_k·n through a line of cells (paper
//! §4.1: the section S; §4.2: each throat between rocks), ε the discs' solid fraction (capped
//! at 1) and u the velocity with the Guo half-force shift (zero in solid cells). The meters
//! register their probes once; a sample asks the backend for all of them, so on the GPU a
//! sample reads back one number per probe, not the state.

use crate::fluid::cpu::gather_cell;
use crate::fluid::imb::{row_coverage_fraction, Coverage};
use crate::fluid::macroscopic::{density_velocity, row_flux, row_velocity};
use crate::fluid::{FluidModel, Geometry};
use crate::lattice::{Q, W};
use crate::real::Real;

/// One flux probe, lattice units.
#[derive(Clone, Debug, PartialEq)]
pub enum FluxProbe {
    /// Σ_x (1 − ε)·u·n over row y (weights 1): the section S.
    Row { y: usize, normal: [f64; 2] },
    /// Σ_k w_k (1 − ε(c_k))·u(c_k)·n over (cell index c_k = x + nx·y, weight w_k): a throat
    /// segment sampled every w_k cells along its length.
    Cells {
        cells: Vec<(usize, f64)>,
        normal: [f64; 2],
    },
}

impl FluxProbe {
    /// The probe as (cell, weight) pieces, in summation order.
    pub fn pieces(&self, nx: usize) -> Vec<(usize, f64)> {
        match self {
            FluxProbe::Row { y, .. } => (0..nx).map(|x| (x + nx * y, 1.0)).collect(),
            FluxProbe::Cells { cells, .. } => cells.clone(),
        }
    }

    pub fn normal(&self) -> [f64; 2] {
        match self {
            FluxProbe::Row { normal, .. } | FluxProbe::Cells { normal, .. } => *normal,
        }
    }
}

/// The discs' total solid fraction (capped at 1) of cell (x, y).
fn covered_fraction(cov: &Coverage, x: usize, y: usize) -> f32 {
    cov.rows.get(y).map_or(0.0, |row| {
        row.binary_search_by_key(&(x as u32), |c| c.x)
            .map_or(0.0, |k| (row[k].eps[0] + row[k].eps[1]).min(1.0))
    })
}

/// Evaluates a probe on a CPU state with its coverage (host reference of the GPU reduction).
pub fn evaluate<T: Real>(
    probe: &FluxProbe,
    state: &[T],
    geo: &Geometry,
    model: &FluidModel,
    cov: &Coverage,
) -> f64 {
    match probe {
        FluxProbe::Row { y, normal } => {
            let u = row_velocity(state, geo, model, *y);
            let eps = if cov.rows.is_empty() {
                vec![0.0; geo.nx]
            } else {
                row_coverage_fraction(cov, *y, geo.nx)
            };
            row_flux(&u, &eps, *normal)
        }
        FluxProbe::Cells { cells, normal: n } => {
            let mut q = 0.0;
            for &(cell, w) in cells {
                let (x, y) = (cell % geo.nx, cell / geo.nx);
                let u = if geo.is_solid(x, y) {
                    [0.0; 2]
                } else {
                    let g = gather_cell(state, geo, x, y);
                    let f: [f64; Q] =
                        std::array::from_fn(|i| g[i].to_f64_lossless() + W[i] * model.density);
                    density_velocity(&f, model.body_force).1
                };
                let e = covered_fraction(cov, x, y).min(1.0) as f64;
                q += (1.0 - e) * (u[0] * n[0] + u[1] * n[1]) * w;
            }
            q
        }
    }
}
