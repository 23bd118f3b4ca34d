//! CPU vs GPU equivalence: the same case stepped on the rayon path and on wgpu (lavapipe in CI)
//! gives the same density and velocity to round-off. Grids are odd (37 × 23: not a multiple of
//! the 64-wide workgroup) and carry walls and a solid obstacle; Newtonian and Bingham, MRT and
//! BGK, plus f64; Herschel–Bulkley (n = 0.6 capped, n = 1.5), MRT and BGK. Each case has its own bounds on max |Δρ|/ρ and max |Δu|/|u|max after 300
//! steps, about 3× the value measured on lavapipe (10× more on a hardware adapter, see
//! `common::gpu_round_off_slack`): f32 differs by ~1e-7 (differently ordered and fused
//! arithmetic), f64 by ~1e-15, and f64 Bingham by ~1e-9, since its GPU kernel evaluates exp()
//! in f32. A doubled round-off difference fails the test.
//! Runs under its own harness (`harness = false`): without an adapter every test FAILS where
//! `CI` or `ROCKFLOW_REQUIRE_GPU=1` is set, and is reported as skipped in the summary elsewhere.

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

/// Bounds on max |Δρ|/ρ and max |Δu|/|u|max.
struct Tol {
    rho: f64,
    u: f64,
}

impl Tol {
    const fn new(rho: f64, u: f64) -> Self {
        Self { rho, u }
    }
}

fn compare(overrides: &[&str], tol: Tol) {
    compare_case(CASE, overrides, tol);
}

fn compare_case(text: &str, overrides: &[&str], tol: Tol) {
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
    let slack = gpu_round_off_slack();
    let (tr, tu) = (tol.rho * slack, tol.u * slack);
    eprintln!(
        "{overrides:?}: max |Δρ|/ρ = {drho:.2e} (< {tr:.1e}), max |Δu|/|u|max = {du:.2e} (< {tu:.1e}) ({})",
        gpu.adapter()
    );
    assert!(
        drho < tr && du < tu,
        "{overrides:?} on {}: Δρ {drho:.2e} (bound {tr:.1e}), Δu {du:.2e} (bound {tu:.1e})",
        gpu.adapter()
    );
}

const BINGHAM: [&str; 2] = ["fluid.yield_stress=2e-5", "fluid.regularization=1e4"];

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        (
            "cpu_and_gpu_agree_to_round_off",
            cpu_and_gpu_agree_to_round_off,
        ),
        (
            "cpu_and_gpu_agree_for_herschel_bulkley",
            cpu_and_gpu_agree_for_herschel_bulkley,
        ),
    ])
}

// Measured values: lavapipe (llvmpipe, Mesa 22.3.6, LLVM 15) vs the CPU backend, identical
// with 1, 2 and 8 rayon threads; each bound is 3.0–3.1× its measurement.
fn cpu_and_gpu_agree_to_round_off() {
    let mrt = "run.collision=\"mrt\"";
    let bgk = "run.collision=\"bgk\"";
    // measured Δρ 7.2e-10, Δu 2.2e-7
    compare(&[mrt], Tol::new(2.2e-9, 6.6e-7));
    // measured Δρ 6.7e-10, Δu 1.8e-7
    compare(&[mrt, BINGHAM[0], BINGHAM[1]], Tol::new(2.0e-9, 5.5e-7));
    // measured Δρ 1.2e-9, Δu 2.7e-7
    compare(&[bgk], Tol::new(3.6e-9, 8.1e-7));
    // measured Δρ 7.3e-10, Δu 2.7e-7
    compare(&[bgk, BINGHAM[0], BINGHAM[1]], Tol::new(2.2e-9, 8.2e-7));
    // measured Δρ 1.2e-9, Δu 3.0e-7
    compare(
        &[
            "boundary.x=\"wall\"",
            "boundary.y=\"periodic\"",
            "fluid.body_force=[3e-6,2e-5]",
            BINGHAM[0],
            BINGHAM[1],
        ],
        Tol::new(3.5e-9, 9.1e-7),
    );
    // f64: measured Δρ 2.2e-16 (1 ulp of ρ ≈ 1), Δu 3.8e-15 (~35 unit round-offs of umax,
    // grown over 300 steps); bounds 3 ulp and 3×.
    compare(&["run.precision=\"f64\""], Tol::new(6.7e-16, 1.2e-14));
    // f64 kernels evaluate exp() in f32 (SPIR-V has no f64 exp), ~6e-8 relative in ν_app:
    // measured Δρ 4.5e-12, Δu 3.6e-9.
    compare(
        &["run.precision=\"f64\"", BINGHAM[0], BINGHAM[1]],
        Tol::new(1.4e-11, 1.1e-8),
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

const SHEAR_THINNING: [&str; 3] = [
    "fluid.flow_index=0.6",
    "fluid.consistency=1e-2",
    "fluid.max_viscosity=5.0",
];
const SHEAR_THICKENING: [&str; 2] = ["fluid.flow_index=1.5", "fluid.consistency=2.0"];

// Measured on lavapipe (llvmpipe, Mesa 22.3.6, LLVM 15) against the CPU; bounds 3×.
fn cpu_and_gpu_agree_for_herschel_bulkley() {
    let mrt = "run.collision=\"mrt\"";
    let bgk = "run.collision=\"bgk\"";
    let with = |c: &'static str, law: &[&'static str]| {
        let mut v = vec![c];
        v.extend_from_slice(law);
        v
    };
    // measured Δρ 2.8e-10, Δu 4.1e-7
    compare_case(
        HB_CASE,
        &with(mrt, &SHEAR_THINNING),
        Tol::new(8.5e-10, 1.2e-6),
    );
    // measured Δρ 1.0e-9, Δu 2.2e-7
    compare_case(
        HB_CASE,
        &with(mrt, &SHEAR_THICKENING),
        Tol::new(3.0e-9, 6.5e-7),
    );
    // measured Δρ 1.8e-10, Δu 3.1e-7
    compare_case(
        HB_CASE,
        &with(bgk, &SHEAR_THINNING),
        Tol::new(5.3e-10, 9.4e-7),
    );
    // measured Δρ 1.0e-9, Δu 2.8e-7
    compare_case(
        HB_CASE,
        &with(bgk, &SHEAR_THICKENING),
        Tol::new(3.1e-9, 8.3e-7),
    );
}
