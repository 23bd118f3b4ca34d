//! Taylor–Green vortex decay: the kinetic energy of the shipped case decays as
//! exp(−2ν(kx² + ky²) t); the measured rate matches within 1 %, for MRT and BGK.

mod common;
use common::*;

fn kinetic_energy(m: &rockflow::fluid::macroscopic::Macroscopic) -> f64 {
    m.velocity.iter().map(|u| u[0] * u[0] + u[1] * u[1]).sum()
}

#[test]
fn decay_rate_within_one_percent() {
    for collision in ["mrt", "bgk"] {
        let c = shipped(
            "taylor_green.toml",
            &[&format!("run.collision=\"{collision}\"")],
        );
        let (nx, ny) = (c.domain.nx as f64, c.domain.ny as f64);
        let nu = c.fluid.plastic_viscosity();
        let k2 = (2.0 * std::f64::consts::PI).powi(2) * (1.0 / (nx * nx) + 1.0 / (ny * ny));
        let expected = 2.0 * nu * k2;
        let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
        let (t1, t2) = (200u64, 1200u64);
        s.advance(t1).unwrap();
        let e1 = kinetic_energy(&s.macroscopic().unwrap());
        s.advance(t2 - t1).unwrap();
        let e2 = kinetic_energy(&s.macroscopic().unwrap());
        let rate = (e1 / e2).ln() / (t2 - t1) as f64;
        let rel = (rate - expected).abs() / expected;
        eprintln!("{collision}: decay rate {rate:.6e}, analytic {expected:.6e}, error {rel:.2e}");
        assert!(rel < 0.01, "{collision}: decay rate off by {rel:.3e}");
    }
}
