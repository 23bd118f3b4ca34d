//! CPU vs GPU equivalence: the same case stepped on the rayon path and on wgpu (lavapipe in CI)
//! gives the same density and velocity to f32 round-off. Grids are odd (37 × 23: not a
//! multiple of the 64-wide workgroup) and carry walls and a solid obstacle; Newtonian and
//! Bingham, MRT and BGK, plus f64; Herschel–Bulkley (n = 0.6 capped, n = 1.5). Tolerance: 1e-5 relative (f32 round-off, ~1e-7 per
//! operation, grown over 300 steps of differently ordered and fused arithmetic); f64: 1e-10,
//! and 1e-7 for f64 Bingham, whose GPU kernel evaluates exp() in f32.
//! Skips with a visible message only when no adapter at all exists.

mod common;
use common::*;
use rockflow::case::BackendChoice;

const CASE: &str = r#"
[domain]
nx = 37
ny = 23
[boundary]
x = "periodic"
y = "wall"
[fluid]
viscosity = 0.08
body_force = [2e-5, 3e-6]
[[obstacles]]
shape = "circle"
x = 12.3
y = 10.7
radius = 4.2
[run]
steps = 300
"#;

fn compare(overrides: &[&str], tol: f64) {
    compare_case(CASE, overrides, tol);
}

fn compare_case(text: &str, overrides: &[&str], tol: f64) {
    let c = case(text, overrides);
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let (_, mut gpu) = solver(&c, BackendChoice::Gpu);
    cpu.advance(c.run.steps).unwrap();
    gpu.advance(c.run.steps).unwrap();
    let (a, b) = (cpu.macroscopic().unwrap(), gpu.macroscopic().unwrap());
    let umax = a.max_speed();
    assert!(umax > 1e-3, "the test flow must move: max |u| = {umax}");
    let mut drho: f64 = 0.0;
    let mut du: f64 = 0.0;
    for k in 0..a.density.len() {
        drho = drho.max((a.density[k] - b.density[k]).abs() / a.density[k]);
        for d in 0..2 {
            du = du.max((a.velocity[k][d] - b.velocity[k][d]).abs() / umax);
        }
    }
    eprintln!(
        "{overrides:?}: max |Δρ|/ρ = {drho:.2e}, max |Δu|/|u|max = {du:.2e} ({})",
        gpu.adapter()
    );
    assert!(
        drho < tol && du < tol,
        "{overrides:?}: Δρ {drho:.2e}, Δu {du:.2e} > {tol:e}"
    );
}

#[test]
fn cpu_and_gpu_agree_to_round_off() {
    if !gpu_available() {
        return;
    }
    for collision in ["mrt", "bgk"] {
        let coll = format!("run.collision=\"{collision}\"");
        compare(&[&coll], 1e-5);
        compare(
            &[&coll, "fluid.yield_stress=2e-5", "fluid.regularization=1e4"],
            1e-5,
        );
    }
    compare(
        &[
            "boundary.x=\"wall\"",
            "boundary.y=\"periodic\"",
            "fluid.body_force=[3e-6,2e-5]",
            "fluid.yield_stress=2e-5",
            "fluid.regularization=1e4",
        ],
        1e-5,
    );
    compare(&["run.precision=\"f64\""], 1e-10);
    // f64 kernels evaluate exp() in f32 (SPIR-V has no f64 exp): 1e-7 relative in ν_app.
    compare(
        &[
            "run.precision=\"f64\"",
            "fluid.yield_stress=2e-5",
            "fluid.regularization=1e4",
        ],
        1e-7,
    );
}

/// The CASE channel with a Herschel–Bulkley mortar (no `viscosity`: K replaces it).
const HB_CASE: &str = r#"
[domain]
nx = 37
ny = 23
[boundary]
x = "periodic"
y = "wall"
[fluid]
model = "herschel_bulkley"
yield_stress = 2e-5
regularization = 1e4
body_force = [2e-5, 3e-6]
[[obstacles]]
shape = "circle"
x = 12.3
y = 10.7
radius = 4.2
[run]
steps = 300
"#;

#[test]
fn cpu_and_gpu_agree_for_herschel_bulkley() {
    if !gpu_available() {
        return;
    }
    for collision in ["mrt", "bgk"] {
        let coll = format!("run.collision=\"{collision}\"");
        compare_case(
            HB_CASE,
            &[
                &coll,
                "fluid.flow_index=0.6",
                "fluid.consistency=1e-2",
                "fluid.max_viscosity=5.0",
            ],
            1e-5,
        );
        compare_case(
            HB_CASE,
            &[&coll, "fluid.flow_index=1.5", "fluid.consistency=2.0"],
            1e-5,
        );
    }
}
