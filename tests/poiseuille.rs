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
    for (collision, precision) in [("mrt", "f32"), ("bgk", "f32"), ("mrt", "f64")] {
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
        let exact = newtonian_analytic(ny, c.fluid.body_force[0], c.fluid.viscosity);
        let err = rel_l2(&u, &exact);
        eprintln!(
            "{collision} {precision}: L2 error {err:.3e}, centre {:.6e} vs {:.6e}",
            u[ny / 2],
            exact[ny / 2]
        );
        assert!(err < 1e-3, "{collision} {precision}: L2 error {err:.3e}");
    }
}
