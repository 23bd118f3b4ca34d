//! The vectorised (SIMD-lane) Bingham yield solve of the CPU bulk kernels against the scalar
//! per-cell solve on every shipped Bingham case: after N steps (particles and rocks included),
//! the two are bitwise equal (the issue asks max |Δu| / |u|max and max |Δρ|/ρ < 1e-6): both
//! solves use the same branch-free exp and the same operations, so the lanes, the default in
//! both precisions, change no number. `ROCKFLOW_SCALAR_YIELD` and `ROCKFLOW_YIELD_LANES` select
//! the solve when a solver is built; this file has one test so nothing else reads the variables
//! meanwhile. (Before, the scalar solve used libm's expf and the two differed by up to 6e-5 in a
//! long f32 run: see `bingham::LANES_ENV`.)

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::fluid::rheology::bingham::{LANES_ENV, SCALAR_ENV};

#[test]
fn lanes_equal_the_scalar_solve_on_the_shipped_bingham_cases() {
    let cases: [(&str, u64, &[&str]); 7] = [
        ("poiseuille_bingham.toml", 3000, &[]),
        ("poiseuille_bingham.toml", 3000, &["run.precision=\"f64\""]),
        ("settling_bingham.toml", 400, &[]),
        ("channel_obstacles.toml", 400, &[]),
        ("single_channel.toml", 400, &[]),
        ("porous_n4.toml", 100, &[]),
        ("dkt_bingham.toml", 100, &[]),
    ];
    for (name, steps, set) in cases {
        let c = shipped(name, set);
        assert!(c.fluid.yield_stress > 0.0, "{name} is a Bingham case");
        let run = |scalar: bool| {
            std::env::set_var(if scalar { SCALAR_ENV } else { LANES_ENV }, "1");
            let (_, mut s) = solver(&c, BackendChoice::Cpu);
            std::env::remove_var(SCALAR_ENV);
            std::env::remove_var(LANES_ENV);
            s.advance(steps).unwrap();
            s.macroscopic().unwrap()
        };
        let (lanes, scalar) = (run(false), run(true));
        let umax = scalar.max_speed();
        assert!(umax > 0.0, "{name}: the flow must move");
        let mut du: f64 = 0.0;
        let mut drho: f64 = 0.0;
        for k in 0..scalar.density.len() {
            drho = drho.max((lanes.density[k] - scalar.density[k]).abs() / scalar.density[k]);
            for d in 0..2 {
                du = du.max((lanes.velocity[k][d] - scalar.velocity[k][d]).abs() / umax);
            }
        }
        eprintln!("{name} {set:?}, {steps} steps: max |Δu|/|u|max {du:.2e}, max |Δρ|/ρ {drho:.2e}");
        assert!(
            du == 0.0 && drho == 0.0,
            "{name}: Δu {du:.2e}, Δρ {drho:.2e}: the lane and scalar solves must be bitwise equal"
        );
    }
}
