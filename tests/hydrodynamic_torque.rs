//! The hydrodynamic torque on a spinning disc against circular Couette flow, a check of the
//! torque independent of the settling tests (which see the torque only through a disc's
//! rotation). A disc of radius R1 spins at ω about its fixed centre inside a fixed cylinder of
//! radius R2 (two immersed polygons that leave a circular hole of fluid). Steady Stokes flow
//! between the cylinders is u_θ = ω R1² (R2²/r − r)/(R2² − R1²), whose wall shear stress
//! gives the torque per unit depth on the inner cylinder (Landau & Lifshitz, Fluid Mechanics,
//! §18, problem 2; Batchelor 1967, §4.2)
//!   T = −4π μ ω R1² R2² / (R2² − R1²),
//! opposite to ω. The disc is held by its inertia: ρ_p = 10⁶ makes its spin-down over the run
//! ∫T dt / I < 10⁻⁵ ω and, the geometry being symmetric, its drift negligible, so it is a
//! prescribed rotation as far as the fluid can tell.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use std::f64::consts::PI;

/// Points of the half-circle of radius `r` about (`cx`, `cy`) from angle `from` to `to`.
fn arc(cx: f64, cy: f64, r: f64, from: f64, to: f64, n: usize) -> Vec<[f64; 2]> {
    (0..=n)
        .map(|k| {
            let t = from + (to - from) * k as f64 / n as f64;
            [cx + r * t.cos(), cy + r * t.sin()]
        })
        .collect()
}

fn points(p: &[[f64; 2]]) -> String {
    let list: Vec<String> = p.iter().map(|[x, y]| format!("[{x}, {y}]")).collect();
    format!("[{}]", list.join(", "))
}

/// A square box of side `n` with a circular hole of radius `r2` in its middle (the upper and
/// the lower half of the frame, each a simple polygon; 256 vertices on the circle, whose
/// inscribed polygon's area is that of a circle of radius r2·(1 − 1.0e-4)), and in the hole a
/// disc of radius `r1` spinning at `omega`.
fn couette_case(n: usize, r1: f64, r2: f64, omega: f64, nu: f64) -> String {
    let (c, l) = (n as f64 / 2.0, n as f64);
    let mut upper = vec![[0.0, c]];
    upper.extend(arc(c, c, r2, PI, 0.0, 128));
    upper.extend([[l, c], [l, l], [0.0, l]]);
    let mut lower = vec![[0.0, c], [0.0, 0.0], [l, 0.0], [l, c]];
    lower.extend(arc(c, c, r2, 0.0, -PI, 128));
    format!(
        "[domain]\nnx = {n}\nny = {n}\n[boundary]\nx = \"wall\"\ny = \"wall\"\n\
         [fluid]\nviscosity = {nu}\n[coupling]\nobstacles = \"immersed\"\n\
         [[obstacles]]\nshape = \"polygon\"\npoints = {}\n\
         [[obstacles]]\nshape = \"polygon\"\npoints = {}\n\
         [[particles]]\nx = {c}\ny = {c}\nradius = {r1}\ndensity = 1e6\nomega = {omega}\n",
        points(&upper),
        points(&lower)
    )
}

/// The analytic Couette torque per unit depth on the inner cylinder (module doc).
fn couette_torque(mu: f64, omega: f64, r1: f64, r2: f64) -> f64 {
    -4.0 * PI * mu * omega * r1 * r1 * r2 * r2 / (r2 * r2 - r1 * r1)
}

/// The torque on the disc after `steps`, and its change over the last tenth of them (the
/// distance from the steady state), on the CPU in f64.
fn measured_torque(text: &str, steps: u64) -> (f64, f64) {
    let mut c = case(text, &[]);
    f64_precision(&mut c);
    let (_, mut s) = solver(&c, BackendChoice::Cpu);
    let start = s.particle_rows()[0].pos;
    s.advance(steps - steps / 10).unwrap();
    let before = s.particle_rows()[0].torque;
    s.advance(steps / 10).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "run went unstable");
    let row = s.particle_rows()[0];
    let drift = (row.pos[0] - start[0]).hypot(row.pos[1] - start[1]);
    assert!(drift < 1e-6, "the disc moved by {drift:e} cells");
    (row.torque, (row.torque - before).abs())
}

#[test]
fn spinning_disc_torque_matches_circular_couette_flow() {
    // τ = 1 (ν = 1/6), where the Noble–Torczynski weighting is B = ε/2 and the method is best
    // documented. ω R1 = 1e-3: Re = ω R1 (R2 − R1)/ν ≤ 0.1, so Stokes flow.
    let nu = 1.0 / 6.0;
    let mut errors = Vec::new();
    for (r1, r2, n) in [(8.0, 16.0, 36), (12.0, 24.0, 52)] {
        let omega = 1e-3 / r1;
        // (R2 − R1)²/ν diffusion times: 6 of them for the slowest mode's decay, e^{−6π²}.
        let steps = (6.0 * (r2 - r1) * (r2 - r1) / nu) as u64;
        let (t, change) = measured_torque(&couette_case(n, r1, r2, omega, nu), steps);
        let exact = couette_torque(nu, omega, r1, r2);
        let err = (t - exact) / exact;
        eprintln!(
            "R1 = {r1}, R2 = {r2}: torque {t:.5e}, Couette {exact:.5e}, error {err:+.4}, \
             change over the last {} steps {:.1e}",
            steps / 10,
            change / exact.abs()
        );
        assert!(change < 1e-3 * exact.abs(), "not steady: change {change:e}");
        errors.push(err);
    }
    // Tolerance from the discretisation. The immersed boundary puts a wall where its solid
    // fraction says only to within a fraction of a cell (sampled ε of 4×4 points per cell, the
    // staircase of covered cells): read as an offset δ of the inner radius, the error is
    // δ·∂ln T/∂R1 with ∂ln T/∂R1 = 2/R1 + 2R1/(R2² − R1²) = 2.67/R1 at R2 = 2R1, so it falls
    // as 1/R1 at a fixed δ. Measured (CPU, f64): −1.48 % at R1 = 8 and −0.96 % at R1 = 12,
    // δ = −0.044 and −0.043 cell: the hydrodynamic radius is 0.04 cell inside R. Bound:
    // |δ| < 0.1 cell (2.3× that), i.e. 3.3 % at R1 = 8 and 2.2 % at R1 = 12, and the error
    // shrinks as R1 grows.
    for (&err, (r1, r2)) in errors.iter().zip([(8.0, 16.0), (12.0, 24.0)]) {
        let dlnt_dr1 = 2.0 / r1 + 2.0 * r1 / (r2 * r2 - r1 * r1);
        let delta = err / dlnt_dr1;
        eprintln!("R1 = {r1}: effective radius offset {delta:+.4} cell");
        assert!(
            delta.abs() < 0.1,
            "R1 = {r1}: torque error {err:+.4}, offset {delta:+.4}"
        );
    }
    assert!(
        errors[1].abs() < errors[0].abs(),
        "the torque error does not shrink with the radius: {errors:?}"
    );
}
