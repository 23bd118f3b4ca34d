//! A disc settling in a Papanastasiou–Bingham fluid (paper Fig 4 trends), shipped case
//! `cases/settling_bingham.toml` at several yield numbers Y = τ0/(Δρ g d): at Y = 0 the
//! Newtonian (Faxén) terminal velocity; velocity decreasing strictly with Y; a disc at
//! Y = 0.2, well above the critical ≈ 0.07, essentially stops (over 50× slower than
//! Newtonian: measured 63×; the regularised "solid" creeps, and that creep did not fall
//! further at Y = 0.5); one at Y = 0.01, well below, keeps at least half its Newtonian speed.

mod common;
use common::*;

fn faxen_drag_coefficient(k: f64) -> f64 {
    // Faxén's wall-corrected drag on a disc midway between walls (as in tests/particles.rs).
    4.0 * std::f64::consts::PI
        / ((1.0 / k).ln() - 0.9157 + 1.7244 * k.powi(2) - 1.7302 * k.powi(4) + 2.4056 * k.powi(6)
            - 4.5913 * k.powi(8))
}

#[test]
fn terminal_velocity_falls_with_yield_number() {
    let weight_per_d = 1.0 * 1.94e-5 * 12.0;
    let mut speeds = Vec::new();
    for y in [0.0, 0.01, 0.03, 0.2] {
        let c = shipped(
            "settling_bingham.toml",
            &[&format!("fluid.yield_stress={}", y * weight_per_d)],
        );
        let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
        s.advance(15000).unwrap();
        assert!(s.check(0.5).unwrap().is_none());
        let v = -s.particle_rows()[0].vel[1];
        eprintln!("Y = {y}: settling velocity {v:.4e}");
        speeds.push(v);
    }
    let newtonian = speeds[0];
    assert!(newtonian > 0.0);
    for w in speeds.windows(2) {
        assert!(w[1] < w[0], "velocity must fall with Y: {speeds:?}");
    }
    // Measured 0.79 of Newtonian: the loss 0.21 is within 2.4× of the allowed 0.5.
    assert!(
        speeds[1] > 0.5 * newtonian,
        "Y = 0.01 must keep moving: {speeds:?}"
    );
    // Measured 1/63 = 1.6e-2 of Newtonian; the bound, 1/50, is 1.25× the measured value.
    assert!(
        speeds[3] < 2e-2 * newtonian,
        "Y = 0.2 must essentially stop: {speeds:?}"
    );
    // Faxén for the case's disc (R = 6, ν = 0.1, k = d/W = 12/48): U = Δρ g π R² / (ν F/(μU)).
    let weight = weight_per_d * std::f64::consts::PI * 36.0 / 12.0;
    let faxen = weight / (0.1 * faxen_drag_coefficient(0.25));
    let err = (newtonian - faxen).abs() / faxen;
    eprintln!("Y = 0 vs Faxén {faxen:.4e}: error {err:.3e}");
    // Measured 1.46e-2 (15 000 steps; tests/particles.rs reaches 1.52e-2 at 25 000); bound 3×.
    assert!(err < 4.4e-2, "Y = 0 must be Newtonian: {newtonian:.4e}");
}
