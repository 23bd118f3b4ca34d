//! A disc settling in a Papanastasiou–Bingham fluid (paper Fig 4 trends), shipped case
//! `cases/settling_bingham.toml` at several yield numbers Y = τ0/(Δρ g d): at Y = 0 the
//! Newtonian (Faxén) terminal velocity; velocity decreasing monotonically with Y; a disc at
//! Y = 0.2, well above the critical ≈ 0.07, essentially stops (over 50× slower than
//! Newtonian: measured 63×; the regularised "solid" creeps, and that creep did not fall
//! further at Y = 0.5); one at Y = 0.01, well below, keeps at least half its Newtonian speed.

mod common;
use common::*;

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
    assert!(
        speeds[1] > 0.5 * newtonian,
        "Y = 0.01 must keep moving: {speeds:?}"
    );
    assert!(
        speeds[3] < 2e-2 * newtonian,
        "Y = 0.2 must essentially stop: {speeds:?}"
    );
    let faxen = 9.9894e-4; // tests/particles.rs, k = d/W = 0.25
    assert!(
        (newtonian - faxen).abs() / faxen < 0.1,
        "Y = 0 must be Newtonian: {newtonian:.4e}"
    );
}
