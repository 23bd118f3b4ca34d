//! Physical (SI) ↔ lattice unit conversion: the only place that knows dx, dt and the density
//! scale. Case files hold case units; everything inside the solver is lattice units.

use serde::{Deserialize, Serialize};

/// Which units a case file is written in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum UnitSystem {
    /// Lattice units: dx = dt = 1, densities as given.
    #[default]
    Lattice,
    /// SI: metres, seconds, kg/m³, Pa.
    Si,
}

/// Scales between case units and lattice units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Units {
    pub system: UnitSystem,
    /// Cell size (m in SI, 1 in lattice units).
    pub dx: f64,
    /// Time step (s in SI, 1 in lattice units).
    pub dt: f64,
    /// Case density that maps to lattice density 1 (the fluid density in SI, 1 in lattice
    /// units, where the given density is used as the lattice density directly).
    pub density_scale: f64,
}

impl Units {
    pub fn lattice() -> Self {
        Self {
            system: UnitSystem::Lattice,
            dx: 1.0,
            dt: 1.0,
            density_scale: 1.0,
        }
    }

    pub fn si(dx: f64, dt: f64, fluid_density: f64) -> Self {
        Self {
            system: UnitSystem::Si,
            dx,
            dt,
            density_scale: fluid_density,
        }
    }

    /// Length → cells.
    pub fn length(&self, l: f64) -> f64 {
        l / self.dx
    }
    /// Time → steps.
    pub fn time(&self, t: f64) -> f64 {
        t / self.dt
    }
    /// Density → lattice density.
    pub fn density(&self, rho: f64) -> f64 {
        rho / self.density_scale
    }
    /// Velocity → lattice velocity.
    pub fn velocity(&self, u: f64) -> f64 {
        u * self.dt / self.dx
    }
    /// Kinematic viscosity → lattice viscosity.
    pub fn kinematic_viscosity(&self, nu: f64) -> f64 {
        nu * self.dt / (self.dx * self.dx)
    }
    /// Herschel–Bulkley consistency K (Pa·sⁿ) of a fluid of density ρ (case units) → the
    /// lattice kinematic consistency K/ρ0: K γ̇ⁿ is a stress, so K/ρ scales as dx²·dt^(n−2).
    /// For n = 1 this is `kinematic_viscosity(K/ρ)` operation for operation.
    pub fn kinematic_consistency(&self, k: f64, flow_index: f64, rho: f64) -> f64 {
        (k / rho) * self.dt.powf(2.0 - flow_index) / (self.dx * self.dx)
    }
    /// Acceleration → lattice acceleration.
    pub fn acceleration(&self, a: f64) -> f64 {
        a * self.dt * self.dt / self.dx
    }
    /// Stress (Pa) → lattice stress.
    pub fn stress(&self, tau: f64) -> f64 {
        tau * self.dt * self.dt / (self.density_scale * self.dx * self.dx)
    }

    /// Angular velocity or any rate (1/s) → per step.
    pub fn rate(&self, r: f64) -> f64 {
        r * self.dt
    }
    /// Contact stiffness (N/m for a disc slab one cell thick) → lattice. Mass scales as
    /// ρ_ref dx³, force as ρ_ref dx⁴/dt².
    pub fn stiffness(&self, k: f64) -> f64 {
        k * self.dt * self.dt / (self.density_scale * self.dx.powi(3))
    }
    /// Lattice force → N (slab one cell thick).
    pub fn to_case_force(&self, f: f64) -> f64 {
        f * self.density_scale * self.dx.powi(4) / (self.dt * self.dt)
    }
    /// Lattice torque → N·m.
    pub fn to_case_torque(&self, t: f64) -> f64 {
        self.to_case_force(t) * self.dx
    }

    /// Lattice → case units, for outputs.
    pub fn to_case_length(&self, l: f64) -> f64 {
        l * self.dx
    }
    pub fn to_case_time(&self, steps: f64) -> f64 {
        steps * self.dt
    }
    pub fn to_case_density(&self, rho: f64) -> f64 {
        rho * self.density_scale
    }
    pub fn to_case_velocity(&self, u: f64) -> f64 {
        u * self.dx / self.dt
    }
    pub fn to_case_kinematic_viscosity(&self, nu: f64) -> f64 {
        nu * self.dx * self.dx / self.dt
    }
    pub fn to_case_rate(&self, r: f64) -> f64 {
        r / self.dt
    }
    pub fn to_case_acceleration(&self, a: f64) -> f64 {
        a * self.dx / (self.dt * self.dt)
    }

    /// Lattice kinematic consistency → K (Pa·sⁿ) of a fluid of density ρ (case units).
    pub fn to_case_consistency(&self, k: f64, flow_index: f64, rho: f64) -> f64 {
        k * rho * self.dx * self.dx / self.dt.powf(2.0 - flow_index)
    }

    /// Name of a quantity's unit in this system, for messages.
    pub fn unit_name(&self, quantity: &str) -> &'static str {
        match (self.system, quantity) {
            (UnitSystem::Lattice, _) => "lu",
            (UnitSystem::Si, "length") => "m",
            (UnitSystem::Si, "time") => "s",
            (UnitSystem::Si, "velocity") => "m/s",
            (UnitSystem::Si, "viscosity") => "m²/s",
            (UnitSystem::Si, "stress") => "Pa",
            (UnitSystem::Si, "density") => "kg/m³",
            (UnitSystem::Si, "acceleration") => "m/s²",
            (UnitSystem::Si, "rate") => "1/s",
            (UnitSystem::Si, "consistency") => "Pa·sⁿ",
            (UnitSystem::Si, _) => "SI",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's §3.1 numbers: ν = 1e-6 m²/s, dx = 1e-4 m, dt = 5e-4 s give ν = 0.05 lu.
    #[test]
    fn paper_viscosity_conversion() {
        let u = Units::si(1e-4, 5e-4, 1000.0);
        assert!((u.kinematic_viscosity(1e-6) - 0.05).abs() < 1e-15);
        assert!((u.length(0.02) - 200.0).abs() < 1e-9);
        let rt = u.to_case_velocity(u.velocity(0.013));
        assert!((rt - 0.013).abs() < 1e-15);
        assert!((u.stress(1000.0 * 0.2 * 0.2) - u.velocity(0.2).powi(2)).abs() < 1e-15);
    }

    /// K γ̇ⁿ converts as a stress: lattice (K/ρ0)·(γ̇ dt)ⁿ = stress(K γ̇ⁿ)/ρ0, here for a
    /// shear-thinning mortar (K = 12 Pa·s^0.6, ρ = 2200 kg/m³, γ̇ = 7/s); n = 1 is the viscosity
    /// conversion exactly.
    #[test]
    fn consistency_converts_as_a_stress() {
        let u = Units::si(1e-3, 2e-4, 2200.0);
        let (k, n, gamma) = (12.0, 0.6, 7.0);
        let lattice = u.kinematic_consistency(k, n, 2200.0) * u.rate(gamma).powf(n);
        let expect = u.stress(k * gamma.powf(n)) / u.density(2200.0);
        assert!(
            (lattice - expect).abs() < 1e-12 * expect,
            "{lattice} vs {expect}"
        );
        let back = u.to_case_consistency(u.kinematic_consistency(k, n, 2200.0), n, 2200.0);
        assert!((back - k).abs() < 1e-12 * k);
        let nu = 0.01;
        assert_eq!(
            u.kinematic_consistency(2200.0 * nu, 1.0, 2200.0).to_bits(),
            u.kinematic_viscosity(nu).to_bits()
        );
    }
}
