//! Plane Poiseuille flow between half-way bounce-back walls against the analytic solutions:
//! Newtonian (parabola), Papanastasiou–Bingham (the exact solution of the regularised model,
//! integrated numerically) and ideal Bingham (plug of half-width τ0/G), the last within the
//! regularisation error expected for M = m·G·H/μ_p.

mod common;
use common::*;

fn newtonian_analytic(ny: usize, g: f64, nu: f64) -> Vec<f64> {
    let h = ny as f64;
    (0..ny)
        .map(|y| {
            let yc = y as f64 + 0.5;
            g / (2.0 * nu) * yc * (h - yc)
        })
        .collect()
}

#[test]
fn newtonian_poiseuille_l2_error_below_1e_3() {
    for (collision, precision) in [
        ("mrt", "f32"),
        ("bgk", "f32"),
        ("mrt", "f64"),
        ("bgk", "f64"),
    ] {
        let c = shipped(
            "poiseuille_newtonian.toml",
            &[
                &format!("run.collision=\"{collision}\""),
                &format!("run.precision=\"{precision}\""),
            ],
        );
        let (nx, ny) = (c.domain.nx, c.domain.ny);
        let (_, m) = run_cpu(&c, 40000);
        let u = ux_profile(&m, nx, ny);
        let exact = newtonian_analytic(ny, c.fluid.body_force[0], c.fluid.plastic_viscosity());
        let err = rel_l2(&u, &exact);
        eprintln!(
            "{collision} {precision}: L2 error {err:.3e}, centre {:.6e} vs {:.6e}",
            u[ny / 2],
            exact[ny / 2]
        );
        assert!(err < 1e-3, "{collision} {precision}: L2 error {err:.3e}");
    }
}

/// γ̇ solving μ_p γ̇ + τ0 (1 − e^{−mγ̇}) = τ (bisection: the left side is increasing).
fn regularised_shear_rate(tau: f64, mu_p: f64, tau0: f64, m: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, tau / mu_p);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if mu_p * mid + tau0 * (1.0 - (-m * mid).exp()) < tau {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Exact velocity of the regularised model at the cell centres: u(s) = ∫_s^h γ̇(G s') ds',
/// s the distance from the centreline, h = H/2 (Simpson quadrature, 200 panels per cell).
fn regularised_analytic(ny: usize, g: f64, mu_p: f64, tau0: f64, m: f64) -> Vec<f64> {
    let h = ny as f64 / 2.0;
    (0..ny)
        .map(|y| {
            let s = (y as f64 + 0.5 - h).abs();
            let panels = 200 * ((h - s).ceil() as usize).max(1);
            let dx = (h - s) / panels as f64;
            let f = |t: f64| regularised_shear_rate(g * t, mu_p, tau0, m);
            let mut sum = f(s) + f(h);
            for k in 1..panels {
                sum += f(s + k as f64 * dx) * if k % 2 == 1 { 4.0 } else { 2.0 };
            }
            sum * dx / 3.0
        })
        .collect()
}

/// Ideal Bingham: plug of half-width y0 = τ0/G.
fn ideal_bingham(ny: usize, g: f64, mu_p: f64, tau0: f64) -> Vec<f64> {
    let h = ny as f64 / 2.0;
    let y0 = tau0 / g;
    (0..ny)
        .map(|y| {
            let s = (y as f64 + 0.5 - h).abs().max(y0);
            g / (2.0 * mu_p) * ((h * h - s * s) - 2.0 * y0 * (h - s))
        })
        .collect()
}

#[test]
fn bingham_poiseuille_matches_regularised_and_ideal_solutions() {
    let mut ideal_errors = Vec::new();
    for (m, steps) in [(1e4, 60000), (1e5, 60000)] {
        let c = shipped(
            "poiseuille_bingham.toml",
            &["domain.nx=4", &format!("fluid.regularization={m}")],
        );
        let (nx, ny) = (c.domain.nx, c.domain.ny);
        let f = &c.fluid;
        let g = f.body_force[0] * f.density;
        let mu_p = f.plastic_viscosity() * f.density;
        let (_, fields) = run_cpu(&c, steps);
        let u = ux_profile(&fields, nx, ny);
        let exact = regularised_analytic(ny, g, mu_p, f.yield_stress, m);
        let ideal = ideal_bingham(ny, g, mu_p, f.yield_stress);
        let err_reg = rel_l2(&u, &exact);
        let err_ideal = rel_l2(&u, &ideal);
        let reg_vs_ideal = rel_l2(&exact, &ideal);
        let big_m = m * g * ny as f64 / mu_p;
        eprintln!(
            "m = {m:e} (M = {big_m:.0}): LBM vs regularised {err_reg:.2e}, LBM vs ideal {err_ideal:.2e}, \
             regularised vs ideal {reg_vs_ideal:.2e}, 1.2/M = {:.2e}",
            1.2 / big_m
        );
        assert!(err_reg < 2e-3, "m = {m}: vs regularised {err_reg:.3e}");
        // The regularisation error plus the lattice error of the Newtonian case (4e-4).
        assert!(
            err_ideal < 1.2 / big_m + 1e-3,
            "m = {m}: vs ideal {err_ideal:.3e} > 1.2/M + 1e-3"
        );
        ideal_errors.push(err_ideal);
    }
    assert!(
        ideal_errors[1] < ideal_errors[0],
        "larger m must approach ideal Bingham"
    );
}

/// The accuracy half of the speed/accuracy table: MRT in either precision reproduces the
/// regularised Bingham solution (m = 1e5, M = 640) within 2e-3. BGK relaxes every moment at
/// the plug's τ ≈ 25, where its steady state carries a τ-dependent error (the reason the paper
/// uses MRT); it is held to 2e-2 and must stay less accurate than MRT.
#[test]
fn bingham_poiseuille_accuracy_per_operator_and_precision() {
    let mut errors = Vec::new();
    for collision in ["mrt", "bgk"] {
        for precision in ["f32", "f64"] {
            let c = shipped(
                "poiseuille_bingham.toml",
                &[
                    "domain.nx=4",
                    &format!("run.collision=\"{collision}\""),
                    &format!("run.precision=\"{precision}\""),
                ],
            );
            let (nx, ny) = (c.domain.nx, c.domain.ny);
            let f = &c.fluid;
            let m = f.regularization.unwrap();
            let exact = regularised_analytic(
                ny,
                f.body_force[0],
                f.plastic_viscosity(),
                f.yield_stress,
                m,
            );
            let (_, fields) = run_cpu(&c, 60000);
            let err = rel_l2(&ux_profile(&fields, nx, ny), &exact);
            eprintln!("{collision} {precision}: Bingham L2 vs regularised {err:.2e}");
            let tol = if collision == "mrt" { 2e-3 } else { 2e-2 };
            assert!(err < tol, "{collision} {precision}: {err:.3e}");
            errors.push((collision, err));
        }
    }
    let worst_mrt = errors
        .iter()
        .filter(|e| e.0 == "mrt")
        .map(|e| e.1)
        .fold(0.0, f64::max);
    let best_bgk = errors
        .iter()
        .filter(|e| e.0 == "bgk")
        .map(|e| e.1)
        .fold(1.0, f64::min);
    assert!(
        worst_mrt < best_bgk,
        "MRT {worst_mrt:.2e} should beat BGK {best_bgk:.2e}"
    );
}
