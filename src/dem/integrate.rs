//! Equations of motion (Chen et al. 2019, Eq 8): m a = F_c + F_f + (ρ_p − ρ_f) V g + ρ_f V a_f
//! (a_f: the fluid's body acceleration, standing for a pressure gradient) and
//! I α = T_c + T_f, advanced by semi-implicit (symplectic) Euler — v += a dt, x += v dt,
//! ω += α dt. It needs one force evaluation per step and, unlike explicit Euler, does not
//! pump energy into an undamped spring contact when dt is well below the contact time.

use super::{DemDomain, DemParams, Particle};

/// Moves every non-fixed disc by one step `dt` under its stored contact and hydrodynamic
/// forces and buoyancy-reduced gravity; wraps positions on periodic axes.
pub fn step(particles: &mut [Particle], params: &DemParams, domain: &DemDomain, dt: f64) {
    for p in particles.iter_mut().filter(|p| !p.fixed) {
        let m = p.mass();
        // (ρ_p − ρ_f) V g / (ρ_p V)
        let reduced = 1.0 - params.fluid_density / p.density;
        // ρ_f a V / (ρ_p V): the pressure-gradient force the fluid's body force stands for.
        let carried = params.fluid_density / p.density;
        for a in 0..2 {
            let acc = (p.contact_force[a] + p.hydro_force[a]) / m
                + reduced * params.gravity[a]
                + carried * params.fluid_acceleration[a];
            p.vel[a] += acc * dt;
            p.pos[a] += p.vel[a] * dt;
        }
        p.omega += (p.contact_torque + p.hydro_torque) / p.inertia() * dt;
        p.pos = domain.wrap(p.pos);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_fall_with_buoyancy_and_wrap() {
        let params = DemParams {
            gravity: [0.0, -1e-3],
            substeps: 1,
            stiffness_normal: 1.0,
            stiffness_tangential: 0.0,
            damping_normal: 0.0,
            damping_tangential: 0.0,
            friction: 0.0,
            fluid_density: 1.0,
            fluid_acceleration: [0.0; 2],
            normal_force: Default::default(),
        };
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
}
