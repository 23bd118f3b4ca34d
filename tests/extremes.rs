//! Numerical stability at the extremes of the parameter range the validator accepts:
//! τ just above the rejection threshold (s_ν = 1.98), the paper's extreme Papanastasiou
//! parameter (m = 1e8 lattice, so ν_app reaches 200 and τ ≈ 600 in the plug), a fast vortex
//! (Ma ≈ 0.26), and the Newtonian limit of the Bingham kernel (τ0 → 0, its difference from
//! the Newtonian kernel within the analytic bounds of the apparent viscosity). Each run must
//! stay finite and still match its analytic solution within the stated tolerance.

mod common;
use common::*;
use rockflow::case::BackendChoice;

fn decay_rate_error(nu: f64, u0: f64, collision: &str, steps: (u64, u64)) -> f64 {
    let c = shipped(
        "taylor_green.toml",
        &[
            &format!("fluid.viscosity={nu}"),
            &format!("initial.amplitude={u0}"),
            &format!("run.collision=\"{collision}\""),
        ],
    );
    let n = c.domain.nx as f64;
    let expected = 2.0 * nu * 2.0 * (2.0 * std::f64::consts::PI / n).powi(2);
    let (_, mut s) = solver(&c, BackendChoice::Cpu);
    let energy = |s: &mut Box<dyn rockflow::backend::Solver>| -> f64 {
        let m = s.macroscopic().unwrap();
        m.velocity.iter().map(|u| u[0] * u[0] + u[1] * u[1]).sum()
    };
    s.advance(steps.0).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "unstable");
    let e1 = energy(&mut s);
    s.advance(steps.1 - steps.0).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "unstable");
    let e2 = energy(&mut s);
    let rate = (e1 / e2).ln() / (steps.1 - steps.0) as f64;
    (rate - expected).abs() / expected
}

/// τ = 0.5051 (s_ν = 1.98, just inside the accepted range) at Ma ≈ 0.09: MRT stays stable
/// and the decay rate is still within 6e-3.
#[test]
fn lowest_accepted_viscosity_stays_stable_and_accurate() {
    let nu = (1.0 / 1.98 - 0.5) / 3.0;
    let err = decay_rate_error(nu, 0.05, "mrt", (500, 5000));
    eprintln!("τ = 0.5051, MRT: decay-rate error {err:.2e}");
    // Measured 2.26e-3 (CPU); bound 2.7x.
    assert!(err < 6e-3, "decay-rate error {err:.3e}");
}

/// Ma ≈ 0.26: compressibility error O(Ma²) ≈ 7 %, the rate must be within 1.5e-2 still
/// (the vortex's own density field is initialised, so the error stays far below Ma²).
#[test]
fn fast_vortex_stays_stable() {
    for collision in ["mrt", "bgk"] {
        let err = decay_rate_error(0.05, 0.15, collision, (200, 1200));
        eprintln!("Ma 0.26, {collision}: decay-rate error {err:.2e}");
        // Measured 5.0e-3 (MRT), 4.9e-3 (BGK), CPU; bound 3x.
        assert!(err < 1.5e-2, "{collision}: decay-rate error {err:.3e}");
    }
}

/// The paper's regularisation m = 1e8 (ν_app up to 200 in the plug, s_ν ≈ 1.7e-3) with its
/// μ_p = 0.4 and τ0 = 2e-6: the plug is exactly the 2τ0/G = 16 cells whose stress is below
/// τ0, and the profile matches ideal Bingham (M = m G H/μ_p = 4e3, regularisation error
/// 0.875/M = 2.2e-4, see tests/poiseuille.rs) within 2e-3.
#[test]
fn paper_regularisation_is_stable_and_matches_ideal_bingham() {
    let c = shipped(
        "poiseuille_bingham.toml",
        &[
            "domain.nx=4",
            "fluid.viscosity=0.4",
            "fluid.yield_stress=2e-6",
            "fluid.regularization=1e8",
            "fluid.body_force=[2.5e-7,0]",
        ],
    );
    let (nx, ny) = (c.domain.nx, c.domain.ny);
    let (g, mu_p, tau0) = (2.5e-7, 0.4, 2e-6);
    let (_, m) = run_cpu(&c, 40000);
    let u = ux_profile(&m, nx, ny);
    let h = ny as f64 / 2.0;
    let y0 = tau0 / g;
    let ideal: Vec<f64> = (0..ny)
        .map(|y| {
            let s = (y as f64 + 0.5 - h).abs().max(y0);
            g / (2.0 * mu_p) * ((h * h - s * s) - 2.0 * y0 * (h - s))
        })
        .collect();
    let err = rel_l2(&u, &ideal);
    let plug_cells = m
        .yielded
        .iter()
        .take(nx * ny)
        .step_by(nx)
        .filter(|y| !**y)
        .count();
    eprintln!("m = 1e8: L2 vs ideal Bingham {err:.2e}, unyielded cells in a column {plug_cells} (ideal 16)");
    // Measured 9.6e-4 (CPU); bound 2.1x.
    assert!(err < 2e-3, "L2 vs ideal {err:.3e}");
    // The cells nearest the yield surfaces have centres 0.5 cell from it, where the stress
    // G·s differs from τ0 by G/2 = 6 % of τ0: far beyond the lattice error, so exactly 2·y0.
    assert_eq!(
        plug_cells,
        (2.0 * y0).round() as usize,
        "plug of {plug_cells} cells"
    );
}

/// τ0 → 0: the Bingham kernel converges to the Newtonian one, by the amount its apparent
/// viscosity predicts. μ_app − μ_p = τ0 (1 − e^{−m γ̇})/γ̇ lies between its value at the
/// wall shear rate γ̇_w = G H/(2μ_p) and its zero-shear limit τ0·m; in Poiseuille flow
/// u(s) = ∫ G s'/μ_app ds', so the relative slow-down of every cell, hence the relative L2
/// difference, lies between ε_lo/(1 + ε_lo) and ε_hi, ε = (μ_app − μ_p)/μ_p.
#[test]
fn vanishing_yield_stress_recovers_newtonian() {
    let newtonian = shipped("poiseuille_newtonian.toml", &["run.precision=\"f64\""]);
    let (nx, ny) = (newtonian.domain.nx, newtonian.domain.ny);
    let (_, a) = run_cpu(&newtonian, 20000);
    let (tau0, m) = (1e-12, 1e4);
    let mut c = newtonian.clone();
    c.fluid.yield_stress = tau0;
    c.fluid.regularization = Some(m);
    let (_, b) = run_cpu(&c, 20000);
    let err = rel_l2(&ux_profile(&b, nx, ny), &ux_profile(&a, nx, ny));
    let f = &newtonian.fluid;
    let mu_p = f.plastic_viscosity() * f.density;
    let gamma_wall = f.body_force[0] * f.density * ny as f64 / (2.0 * mu_p);
    let eps_lo = tau0 * (1.0 - (-m * gamma_wall).exp()) / gamma_wall / mu_p;
    let eps_hi = tau0 * m / mu_p;
    eprintln!(
        "τ0 = 1e-12 vs Newtonian: {err:.2e}, analytic bounds [{:.2e}, {eps_hi:.2e}]",
        eps_lo / (1.0 + eps_lo)
    );
    // Analytic bounds; f64 round-off (~1e-15) is negligible next to them. Measured 5.3e-8.
    assert!(
        err > eps_lo / (1.0 + eps_lo) && err < eps_hi,
        "{err:.3e} outside [{:.3e}, {eps_hi:.3e}]",
        eps_lo / (1.0 + eps_lo)
    );
}
