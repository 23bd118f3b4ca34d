//! Two discs settling in a Bingham fluid at the paper's largest Bingham number (shipped
//! `cases/dkt_bingham.toml`, Bn = 18 τ0/(Δρ g d) = 1.78, paper Fig 7): the discs never kiss,
//! their separation stays constant over 1 s (to a bound tied to the measured change, while in
//! water the same pair closes 18 % of the centre distance in that time, tests/dkt.rs), and
//! they fall at the same speed (paper §3.2: "They fall at the same velocity and their distance
//! remains constant"), over 100× slower than in water.

mod common;
use common::*;

#[test]
fn discs_never_kiss_at_the_largest_bingham_number() {
    let c = shipped("dkt_bingham.toml", &[]);
    let (scene, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    let u = scene.derived.units;
    let steps = (1.0 / u.dt) as u64;
    let gap0 = scene.particles[0].pos[1] - scene.particles[1].pos[1];
    s.advance(steps).unwrap();
    assert!(s.check(0.5).unwrap().is_none());
    let p = s.particle_rows();
    let gap = p[0].pos[1] - p[1].pos[1];
    let change = (gap - gap0).abs() / gap0;
    let (v0, v1) = (
        u.to_case_velocity(p[0].vel[1]),
        u.to_case_velocity(p[1].vel[1]),
    );
    let mismatch = (v0 - v1).abs() / (0.5 * (v0 + v1)).abs();
    eprintln!(
        "Bn 1.78 after 1 s: gap change {change:.2e}, velocities {v0:.4e} and {v1:.4e} m/s, \
         speed mismatch {mismatch:.2e}"
    );
    // Measured 2.2e-4 (2.4e-4 in an earlier run; docs/validation.md: 2.23e-4); bound ≈ 3×.
    assert!(change < 7e-4, "separation changed by {change:.3e}");
    // Same speed: measured |v0 − v1| / mean 1.0e-2; bound 3×.
    assert!(mismatch < 3e-2, "speeds {v0:.4e} and {v1:.4e} m/s differ");
    // Strongly retarded: measured 4.1e-5 and 4.2e-5 m/s (in water the pair falls at
    // 1.2e-2 to 1.5e-2 m/s after 1 s, tests/dkt.rs); bound ≈ 3×.
    assert!(
        v0 < 0.0 && v1 < 0.0 && v0.abs() < 1.25e-4 && v1.abs() < 1.25e-4,
        "the discs must sink, strongly retarded: {v0:.4e}, {v1:.4e} m/s"
    );
}
