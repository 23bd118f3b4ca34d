//! Two discs settling in a Bingham fluid at the paper's largest Bingham number (shipped
//! `cases/dkt_bingham.toml`, Bn = 18 τ0/(Δρ g d) = 1.78, paper Fig 7): the discs never kiss and
//! their separation stays nearly constant (within 2 % over 1 s, while in water the same pair
//! closes 18 % of the gap in that time, tests/dkt.rs), falling at the same, much reduced speed.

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
    eprintln!("Bn 1.78 after 1 s: gap change {change:.2e}, velocities {v0:.3e} and {v1:.3e} m/s");
    assert!(change < 0.02, "separation changed by {change:.3}");
    // Newtonian settling in this channel reaches ~1.2e-2 m/s after 1 s (tests/dkt.rs case).
    assert!(
        v0.abs() < 1.2e-3 && v1.abs() < 1.2e-3,
        "the discs must be strongly retarded"
    );
}
