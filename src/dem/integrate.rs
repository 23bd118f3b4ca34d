//! Equations of motion (Chen et al. 2019, Eq 8): m a = F_c + F_f + (ρ_p − ρ_f) V g + ρ_f V a_f
//! (a_f: the fluid's body acceleration, standing for a pressure gradient) and
//! I α = T_c + T_f, advanced by semi-implicit (symplectic) Euler — v += a dt, x += v dt,
//! ω += α dt. It needs one force evaluation per step and, unlike explicit Euler, does not
//! pump energy into an undamped spring contact when dt is well below the contact time.
//!
//! # Light discs: virtual mass
//! The Noble–Torczynski force of a fluid step holds the reaction of the disc's inner fluid,
//! which that step drives from the disc's previous velocity to its current one:
//! F_f = F_surface − ρ_f V (v^n − v^{n−1})/Δt (Kempe & Fröhlich 2012, J. Comput. Phys. 231,
//! Eq 17: the inner-fluid term). Taken explicitly, m_p a^{n+1} = … − m_f a^n multiplies an
//! acceleration error by −ρ_f/ρ_p every fluid step: stable for heavy discs, unstable for any
//! disc lighter than the fluid (ρ_p/ρ_f = 0.8 blew up in 95 steps). A light disc therefore gets
//! the virtual mass of Schwarz, Kempe & Fröhlich (2015, J. Comput. Phys. 281, Eq 12), added to
//! both sides, implicitly on the left and with the last fluid step's acceleration on the right:
//! (m_p + C_V m_f) a^{n+1} = F + C_V m_f â^n, â^n = (v^n − v^{n−1})/Δt, and likewise for the
//! rotation with I_f = ½ m_f R². With C_V = 1 the inner-fluid reaction cancels: the error
//! factor is (1 − C_V) m_f/(m_p + C_V m_f) = 0. The term vanishes in steady motion (â = 0), so
//! terminal velocities do not depend on it; heavy discs keep C_V = 0 (their explicit scheme is
//! stable, factor ρ_f/ρ_p < 1) and move exactly as before.

use super::{DemDomain, DemParams, Particle};

/// The lightest moving disc a case may have, as ρ_p/ρ_f. Measured with the virtual mass:
/// ρ_p/ρ_f = 0.3 rises steadily on both backends (`tests/light_discs.rs`); below it the
/// coupling is unverified, so `check` and `run` refuse it.
pub const MIN_DENSITY_RATIO: f64 = 0.3;

/// The virtual-mass coefficient C_V of a disc of density `density` in a fluid of density
/// `fluid_density`: 1 for a disc lighter than the fluid, else 0 (see the module docs).
pub fn virtual_mass_coefficient(density: f64, fluid_density: f64) -> f64 {
    if density < fluid_density {
        1.0
    } else {
        0.0
    }
}

/// Moves every non-fixed disc by one step `dt` under its stored contact and hydrodynamic
/// forces and buoyancy-reduced gravity; wraps positions on periodic axes.
pub fn step(particles: &mut [Particle], params: &DemParams, domain: &DemDomain, dt: f64) {
    for p in particles.iter_mut().filter(|p| !p.fixed) {
        let m = p.mass();
        // (ρ_p − ρ_f) V g / (ρ_p V)
        let reduced = 1.0 - params.fluid_density / p.density;
        // ρ_f a V / (ρ_p V): the pressure-gradient force the fluid's body force stands for.
        let carried = params.fluid_density / p.density;
        // C_V m_f / m_p, which is also C_V I_f / I_p (both discs uniform).
        let virtual_ratio = virtual_mass_coefficient(p.density, params.fluid_density) * carried;
        let with_virtual_mass = |acc: f64, estimate: f64| {
            // (m_p a + C_V m_f â) / (m_p + C_V m_f), divided through by m_p.
            if virtual_ratio > 0.0 {
                (acc + virtual_ratio * estimate) / (1.0 + virtual_ratio)
            } else {
                acc
            }
        };
        for a in 0..2 {
            let acc = (p.contact_force[a] + p.hydro_force[a]) / m
                + reduced * params.gravity[a]
                + carried * params.fluid_acceleration[a];
            p.vel[a] += with_virtual_mass(acc, p.virtual_acceleration[a]) * dt;
            p.pos[a] += p.vel[a] * dt;
        }
        let alpha = (p.contact_torque + p.hydro_torque) / p.inertia();
        p.omega += with_virtual_mass(alpha, p.virtual_acceleration[2]) * dt;
        p.pos = domain.wrap(p.pos);
    }
}

/// Before the substeps of a coupled fluid step of length `dt_fluid`: each moving disc's
/// acceleration estimate â^n = (v^n − v^{n−1})/Δt from the motion the fluid step just done
/// saw and the one the step before saw (the virtual-mass term of the module docs).
pub fn estimate_accelerations(particles: &mut [Particle], dt_fluid: f64) {
    for p in particles.iter_mut().filter(|p| !p.fixed) {
        let now = [p.vel[0], p.vel[1], p.omega];
        for k in 0..3 {
            p.virtual_acceleration[k] = (now[k] - p.seen_motion[k]) / dt_fluid;
        }
        p.seen_motion = now;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// No contact forces to speak of, fluid density 1, gravity `g` along y.
    fn contactless(g: f64) -> DemParams {
        DemParams {
            gravity: [0.0, g],
            substeps: 1,
            stiffness_normal: 1.0,
            stiffness_tangential: 0.0,
            damping_normal: 0.0,
            damping_tangential: 0.0,
            friction: 0.0,
            fluid_density: 1.0,
            fluid_acceleration: [0.0; 2],
            normal_force: Default::default(),
        }
    }

    #[test]
    fn free_fall_with_buoyancy_and_wrap() {
        let params = contactless(-1e-3);
        let domain = DemDomain {
            lx: 10.0,
            ly: 10.0,
            wall_x: true,
            wall_y: false,
        };
        let mut ps = vec![Particle::new([5.0, 0.05], 1.0, 2.0)];
        ps[0].hydro_torque = 0.5 * ps[0].inertia();
        ps.push(Particle {
            fixed: true,
            ..Particle::new([2.0, 2.0], 1.0, 2.0)
        });
        let n = 100;
        for _ in 0..n {
            step(&mut ps, &params, &domain, 1.0);
        }
        // Reduced gravity (1 − ρ_f/ρ_p) g = −5e-4; y wraps below 0 to near 10.
        assert!((ps[0].vel[1] + 5e-4 * n as f64).abs() < 1e-12);
        assert!(ps[0].pos[1] > 0.0 && ps[0].pos[1] < 10.0);
        let fallen = 5e-4 * (n * (n + 1) / 2) as f64;
        let expect = (0.05 - fallen).rem_euclid(10.0);
        assert!((ps[0].pos[1] - expect).abs() < 1e-9);
        assert!((ps[0].omega - 0.5 * n as f64).abs() < 1e-12);
        assert_eq!(ps[1].pos, [2.0, 2.0]);
    }

    /// The inner-fluid reaction of the module docs as the only hydrodynamic force,
    /// F^n = −m_f (v^n − v^{n−1}): the coupled step's fixed point is
    /// a = (ρ_p − ρ_f) g / (ρ_p + ρ_f) (the disc carries its inner fluid). Heavy discs reach it
    /// explicitly (error factor −ρ_f/ρ_p); light ones, whose explicit error factor exceeds 1
    /// (0.3: ×3.3 a step), reach it only through the virtual mass.
    #[test]
    fn virtual_mass_cancels_the_inner_fluid_reaction() {
        let params = contactless(-1e-5);
        let domain = DemDomain {
            lx: 1e9,
            ly: 1e9,
            wall_x: true,
            wall_y: true,
        };
        for rho_p in [0.3, 0.5, 0.99, 1.5, 3.0] {
            let mut ps = vec![Particle::new([5e8, 5e8], 1.0, rho_p)];
            let m_f = std::f64::consts::PI;
            let (mut v_prev, mut acc) = (0.0, 0.0);
            for _ in 0..200 {
                let p = &mut ps[0];
                p.hydro_force[1] = -m_f * (p.vel[1] - p.seen_motion[1]);
                p.hydro_torque = -0.5 * m_f * (p.omega - p.seen_motion[2]);
                estimate_accelerations(&mut ps, 1.0);
                step(&mut ps, &params, &domain, 1.0);
                acc = ps[0].vel[1] - v_prev;
                v_prev = ps[0].vel[1];
            }
            let expected = (rho_p - 1.0) / (rho_p + 1.0) * params.gravity[1];
            assert!(
                (acc - expected).abs() < 1e-9 * expected.abs(),
                "ρ_p = {rho_p}: a = {acc:e}, expected {expected:e}"
            );
            assert_eq!(ps[0].omega, 0.0);
        }
    }
}
