//! Taylor–Green vortex decay: the kinetic energy of the shipped case decays as
//! exp(−2ν(kx² + ky²) t); the measured rate matches within 4.5e-4 (MRT) and 1.5e-4 (BGK).

mod common;
use common::*;

fn kinetic_energy(m: &rockflow::fluid::macroscopic::Macroscopic) -> f64 {
    m.velocity.iter().map(|u| u[0] * u[0] + u[1] * u[1]).sum()
}

#[test]
fn decay_rate_matches_the_analytic_rate() {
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
        // Measured 1.45e-4 (MRT), 4.8e-5 (BGK), CPU; bound 3x.
        let tol = if collision == "mrt" { 4.5e-4 } else { 1.5e-4 };
        assert!(rel < tol, "{collision}: decay rate off by {rel:.3e}");
    }
}

/// The initial Taylor–Green state (`InitialFlow::at`) is the steady inviscid vortex on a
/// rectangular box (kx ≠ ky): divergence-free, and its pressure ρ0 + 3p balances the
/// convective acceleration, ∇p = −ρ0 (u·∇)u. Checked by central differences at every cell;
/// their truncation error is (kh)²/6 relative per derivative, so the bound is a few times
/// (ky h)²/6 with h = 1.
#[test]
fn initial_vortex_is_divergence_free_and_in_pressure_balance() {
    use rockflow::fluid::InitialFlow;
    let (nx, ny, rho0, u0) = (64usize, 32usize, 1.0, 0.05);
    let tg = InitialFlow::TaylorGreen { u0 };
    let at = |x: i64, y: i64| {
        let (x, y) = (
            x.rem_euclid(nx as i64) as usize,
            y.rem_euclid(ny as i64) as usize,
        );
        tg.at(x, y, nx, ny, rho0)
    };
    let ky = 2.0 * std::f64::consts::PI / ny as f64;
    let trunc = ky * ky / 6.0;
    let (mut div, mut vel_scale, mut bal_x, mut bal_y, mut grad_scale) =
        (0f64, 0f64, 0f64, 0f64, 0f64);
    for y in 0..ny as i64 {
        for x in 0..nx as i64 {
            let (rho, ux, uy) = at(x, y);
            let d = |dx: i64, dy: i64| {
                let (r1, u1, v1) = at(x + dx, y + dy);
                let (r0, u0_, v0) = at(x - dx, y - dy);
                ((r1 - r0) / 6.0, (u1 - u0_) / 2.0, (v1 - v0) / 2.0)
            };
            // p = (ρ − ρ0)/3, so ∂p = ∂ρ/3, and a central difference halves the span.
            let (px, ux_x, uy_x) = d(1, 0);
            let (py, ux_y, uy_y) = d(0, 1);
            div = div.max((ux_x + uy_y).abs());
            vel_scale = vel_scale.max(ux_x.abs()).max(uy_y.abs());
            bal_x = bal_x.max((px + rho0 * (ux * ux_x + uy * ux_y)).abs());
            bal_y = bal_y.max((py + rho0 * (ux * uy_x + uy * uy_y)).abs());
            grad_scale = grad_scale.max(px.abs()).max(py.abs());
            assert!(rho > 0.0);
        }
    }
    let (div, bal) = (div / vel_scale, bal_x.max(bal_y) / grad_scale);
    eprintln!(
        "divergence {div:.2e}, momentum balance {bal:.2e} (truncation (ky h)²/6 = {trunc:.2e})"
    );
    assert!(
        div < 3.0 * trunc,
        "initial vortex not divergence-free: {div:.3e}"
    );
    assert!(
        bal < 3.0 * trunc,
        "initial pressure does not balance (u·∇)u: {bal:.3e}"
    );
}
