//! Plane Poiseuille flow between half-way bounce-back walls against the analytic solutions:
//! Newtonian (parabola), Papanastasiou–Bingham (the exact solution of the regularised model,
//! integrated numerically) and ideal Bingham (plug of half-width τ0/G), the last within the
//! regularisation error predicted to leading order in 1/M, M = m·G·H/μ_p. For both operators
//! and both precisions: f32 is as accurate as f64, and for Bingham flow BGK is about 35x less
//! accurate than MRT.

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

/// Newtonian Poiseuille (H = 41, τ = 0.8) for both operators in both precisions: the L2 error
/// against the parabola, and f32 as accurate as f64 (the shifted populations keep f32's
/// round-off below the lattice error).
#[test]
fn newtonian_poiseuille_accuracy_per_operator_and_precision() {
    let mut runs = Vec::new();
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
        // Measured 4.3e-4 (MRT f32), 4.5e-4 (BGK f32), 3.8e-4 (MRT f64), 4.2e-4 (BGK f64),
        // CPU; bound 2.2x to 2.6x.
        assert!(err < 1e-3, "{collision} {precision}: L2 error {err:.3e}");
        runs.push((collision, precision, err, u));
    }
    for collision in ["mrt", "bgk"] {
        let run = |p: &str| runs.iter().find(|r| r.0 == collision && r.1 == p).unwrap();
        let (e32, e64) = (run("f32").2, run("f64").2);
        let roundoff = rel_l2(&run("f32").3, &run("f64").3);
        let gap = (e32 - e64).abs() / e64;
        eprintln!(
            "{collision}: f32 {e32:.3e} vs f64 {e64:.3e}: |Δerr|/err_f64 {gap:.3}, \
             f32 round-off ‖u32 − u64‖/‖u64‖ {roundoff:.2e}"
        );
        // Measured |Δerr|/err_f64 0.13 (MRT), 0.067 (BGK), CPU; bound 2.3x.
        assert!(gap < 0.3, "{collision}: f32 {e32:.3e} vs f64 {e64:.3e}");
        // Measured 5.7e-5 (MRT), 3.4e-5 (BGK), CPU; bound 3x (below the lattice error 3.8e-4).
        assert!(
            roundoff < 1.7e-4,
            "{collision}: f32 round-off {roundoff:.3e}"
        );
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

/// Leading order in 1/m of the regularised solution's excess over ideal Bingham, at the cell
/// centres. With z = m γ̇, B = τ0 m/μ_p and ξ = (s − y0) m G/μ_p, the momentum balance
/// μ_p γ̇ + τ0 (1 − e^{−mγ̇}) = G s reads z − B e^{−z} = ξ. The excess shear rate integrates
/// to exactly y0/m over the half-channel (∫ (z − max(ξ, 0)) dξ = B), and for B ≫ 1 it sits in
/// the plug, where 1 − e^{−z} = s/y0: Δu(s) = (y0/m) F(s/y0), F(σ) = (1 − σ)(1 − ln(1 − σ)),
/// and Δu = 0 in the yielded layers (their share is O(ln² B / B)). Relative to the ideal
/// profile this is C/M with M = m G H/μ_p; C = 0.875 for y0/H = 1/8 (continuum integral).
fn regularisation_excess(ny: usize, g: f64, tau0: f64, m: f64) -> Vec<f64> {
    let h = ny as f64 / 2.0;
    let y0 = tau0 / g;
    (0..ny)
        .map(|y| {
            let sigma = (y as f64 + 0.5 - h).abs() / y0;
            if sigma < 1.0 {
                y0 / m * (1.0 - sigma) * (1.0 - (1.0 - sigma).ln())
            } else {
                0.0
            }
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

/// MRT Bingham Poiseuille at m = 1e4 and 1e5 (M = 64 and 640) against the exact regularised
/// solution, and against ideal Bingham within the regularisation error predicted to leading
/// order in 1/M (see `regularisation_excess`).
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
        let excess = regularisation_excess(ny, g, f.yield_stress, m);
        let predicted = excess.iter().map(|d| d * d).sum::<f64>().sqrt()
            / ideal.iter().map(|u| u * u).sum::<f64>().sqrt();
        let err_reg = rel_l2(&u, &exact);
        let err_ideal = rel_l2(&u, &ideal);
        let reg_vs_ideal = rel_l2(&exact, &ideal);
        let big_m = m * g * ny as f64 / mu_p;
        eprintln!(
            "m = {m:e} (M = {big_m:.0}): LBM vs regularised {err_reg:.2e}, LBM vs ideal {err_ideal:.2e} \
             ({:.3}/M), regularised vs ideal {reg_vs_ideal:.2e} ({:.3}/M), leading order {predicted:.2e} \
             ({:.3}/M): LBM/predicted − 1 = {:+.3}",
            err_ideal * big_m,
            reg_vs_ideal * big_m,
            predicted * big_m,
            err_ideal / predicted - 1.0
        );
        // Measured 2.1e-4 at both m (CPU); bound 2.9x.
        assert!(err_reg < 6e-4, "m = {m}: vs regularised {err_reg:.3e}");
        // Measured LBM/predicted − 1 = +0.056 (M = 64: the O(ln² B/B) terms, B = 8), +0.028
        // (M = 640, B = 80), CPU; bound 2.7x.
        assert!(
            (err_ideal / predicted - 1.0).abs() < 0.15,
            "m = {m}: vs ideal {err_ideal:.3e}, leading-order regularisation error {predicted:.3e}"
        );
        ideal_errors.push(err_ideal);
    }
    assert!(
        ideal_errors[1] < ideal_errors[0],
        "larger m must approach ideal Bingham"
    );
}

/// The accuracy half of the speed/accuracy table: MRT in either precision reproduces the
/// regularised Bingham solution (m = 1e5, M = 640). BGK relaxes every moment at the plug's
/// τ ≈ 25, where its steady state carries a τ-dependent error (the reason the paper uses
/// MRT): it is about 35x less accurate than MRT, in both precisions. f32 is as accurate as f64.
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
            // Measured (CPU): MRT 2.1e-4 (f32 and f64), bound 2.8x; BGK 7.5e-3 (f32),
            // 7.6e-3 (f64), bound 2.6x.
            let tol = if collision == "mrt" { 6e-4 } else { 2e-2 };
            assert!(err < tol, "{collision} {precision}: {err:.3e}");
            errors.push((collision, precision, err));
        }
    }
    let err = |c: &str, p: &str| errors.iter().find(|e| e.0 == c && e.1 == p).unwrap().2;
    for precision in ["f32", "f64"] {
        let ratio = err("bgk", precision) / err("mrt", precision);
        eprintln!("{precision}: BGK/MRT error ratio {ratio:.1}");
        // Measured 35.3 (f32), 35.6 (f64), CPU (docs/performance.md, "Speed against
        // accuracy": "about 35×"); band 3x either side.
        assert!(
            (12.0..105.0).contains(&ratio),
            "{precision}: BGK/MRT error ratio {ratio:.1}"
        );
    }
    for collision in ["mrt", "bgk"] {
        let (e32, e64) = (err(collision, "f32"), err(collision, "f64"));
        let gap = (e32 - e64).abs() / e64;
        eprintln!("{collision}: Bingham f32 {e32:.3e} vs f64 {e64:.3e}: |Δerr|/err_f64 {gap:.3}");
        // Measured 0.008 (MRT), 0.017 (BGK), CPU; bound 3x.
        let tol = if collision == "mrt" { 0.025 } else { 0.05 };
        assert!(gap < tol, "{collision}: f32 {e32:.3e} vs f64 {e64:.3e}");
    }
}

/// Solid obstacle cells bounce back half-way exactly like the boundary walls: the same channel
/// built from two solid rows (rectangle obstacles, periodic in y) gives the boundary-wall
/// profile to f64 round-off, and so the parabola within the wall test's tolerance. This is the
/// test of the solid-link bounce-back of the CPU row kernel (`fluid::cpu::gather_row`).
#[test]
fn solid_rows_bounce_back_like_walls() {
    let walls = shipped("poiseuille_newtonian.toml", &["run.precision=\"f64\""]);
    let ny = walls.domain.ny;
    let solid = shipped(
        "poiseuille_newtonian.toml",
        &[
            "run.precision=\"f64\"",
            "boundary.y=\"periodic\"",
            &format!("domain.ny={}", ny + 2),
            "obstacles.0.shape=\"rectangle\"",
            "obstacles.0.x0=0",
            "obstacles.0.y0=0",
            "obstacles.0.x1=16",
            "obstacles.0.y1=1",
            "obstacles.1.shape=\"rectangle\"",
            "obstacles.1.x0=0",
            &format!("obstacles.1.y0={}", ny + 1),
            "obstacles.1.x1=16",
            &format!("obstacles.1.y1={}", ny + 2),
        ],
    );
    let nx = walls.domain.nx;
    let steps = 20000;
    let (_, mw) = run_cpu(&walls, steps);
    let (_, ms) = run_cpu(&solid, steps);
    let uw = ux_profile(&mw, nx, ny);
    let us: Vec<f64> = ux_profile(&ms, nx, ny + 2)[1..=ny].to_vec();
    let diff = rel_l2(&us, &uw);
    let exact = newtonian_analytic(
        ny,
        walls.fluid.body_force[0],
        walls.fluid.plastic_viscosity(),
    );
    let err = rel_l2(&us, &exact);
    eprintln!("solid rows vs walls: {diff:.2e}; vs parabola {err:.3e}");
    // The two bounce-backs are the same arithmetic: measured 0 (bitwise equal, CPU); the bound
    // allows a few ulp of reordering.
    assert!(diff < 1e-14, "solid rows differ from walls by {diff:.3e}");
    // The wall test's bound; measured 3.87e-4 (MRT f64, 20 000 steps), 2.6x.
    assert!(err < 1e-3, "solid-row channel vs parabola {err:.3e}");
}

/// The output shear rate (from the non-equilibrium second moments, paper Eq 5) is the
/// analytic |du/dy| = (g/ν)|y − H/2| of Newtonian Poiseuille flow, and the output viscosity is
/// ν: the per-cell strain rate the rheology sees, checked on the fields a user reads.
#[test]
fn shear_rate_and_viscosity_fields_match_poiseuille() {
    let c = shipped("poiseuille_newtonian.toml", &["run.precision=\"f64\""]);
    let (nx, ny) = (c.domain.nx, c.domain.ny);
    let (g, nu) = (c.fluid.body_force[0], c.fluid.plastic_viscosity());
    let (_, m) = run_cpu(&c, 20000);
    let rate: Vec<f64> = (0..ny).map(|y| m.shear_rate[y * nx]).collect();
    let exact: Vec<f64> = (0..ny)
        .map(|y| g / nu * (y as f64 + 0.5 - ny as f64 / 2.0).abs())
        .collect();
    let err = rel_l2(&rate, &exact);
    let visc = (0..ny)
        .map(|y| (m.viscosity[y * nx] - nu).abs() / nu)
        .fold(0.0, f64::max);
    eprintln!("shear rate L2 error {err:.3e}, viscosity max error {visc:.2e}");
    // Measured 7.9e-6 (MRT f64, CPU); bound 3x.
    assert!(err < 2.4e-5, "shear rate L2 error {err:.3e}");
    // Measured 0: a Newtonian cell's viscosity is ν itself; the bound is round-off.
    assert!(visc < 1e-12, "viscosity field off by {visc:.3e}");
}
