//! Immersed obstacles (`[coupling] obstacles = "immersed"`) on the GPU (lavapipe in CI): the
//! static covered cells of a polygon rock, listed once on the device, equal the CPU's (the
//! same cells, slots and ε, with a fixed and a moving disc over the rock's cells); the coupled
//! step agrees with the CPU within f32 round-off; and the per-step traffic is the discs' own,
//! exactly as without the obstacle (the static cells are uploaded once at set-up).
//! Runs under its own harness (`harness = false`): without an adapter every test FAILS where
//! `CI` or `ROCKFLOW_REQUIRE_GPU=1` is set, and is reported as skipped in the summary elsewhere.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::coupling::Solver;
use rockflow::fluid::coverage::IncrementalCoverage;
use rockflow::fluid::imb::Coverage;
use rockflow::scene::Scene;
use std::path::Path;

/// A walled box with a triangular rock, a fixed disc over its right corner (cells shared by
/// the rock and a disc) and a disc settling towards it.
const CASE: &str = r#"
[domain]
nx = 41
ny = 67
[boundary]
x = "wall"
y = "wall"
[fluid]
viscosity = 0.1
[coupling]
obstacles = "immersed"
[[obstacles]]
shape = "polygon"
points = [[6.3, 8.2], [34.7, 12.9], [19.4, 27.1]]
[[particles]]
x = 20.3
y = 40.6
radius = 5.2
density = 2.0
[[particles]]
x = 33.0
y = 15.0
radius = 4.0
fixed = true
[dem]
gravity = [0.0, -2e-5]
stiffness_normal = 1.0
"#;

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        (
            "gpu_static_cells_equal_the_cpu_cells",
            gpu_static_cells_equal_the_cpu_cells,
        ),
        (
            "immersed_rock_cpu_and_gpu_agree",
            immersed_rock_cpu_and_gpu_agree,
        ),
        (
            "immersed_slabs_without_discs_agree",
            immersed_slabs_without_discs_agree,
        ),
        (
            "static_cells_add_no_per_step_traffic",
            static_cells_add_no_per_step_traffic,
        ),
    ])
}

/// The CPU's covered cells of the scene's discs at `rows` plus the static obstacle cells.
fn cpu_coverage(scene: &Scene, rows: &[rockflow::coupling::ParticleRow]) -> Coverage {
    let discs = disc_states(rows, scene);
    let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
    let g = &scene.geometry;
    let c = &scene.coupling;
    let mut inc = IncrementalCoverage::new(&fixed, c.solid_fraction, c.samples).with_static(
        &scene.obstacle_cells,
        g.nx,
        g.ny,
    );
    let mut cov = Coverage::default();
    inc.rebuild(&discs, g, &mut cov);
    cov
}

fn gpu_static_cells_equal_the_cpu_cells() {
    let scene = Scene::build(&case(CASE, &[]), Path::new("<test>")).unwrap();
    assert!(scene.obstacle_cells.len() > 50, "the rock's edge cells");
    let pseudo = scene.particles.len() as u32;
    let mut gpu = coupled_gpu_solver(&scene, true);
    for steps in [0u64, 30] {
        gpu.advance(steps).unwrap();
        let cpu = cpu_coverage(&scene, &gpu.particle_rows());
        let dev = gpu
            .fluid(|b, c| b.coverage(c))
            .unwrap()
            .unwrap()
            .expect("covered");
        let (mut shared, mut rock) = (0, 0);
        for (y, (a, b)) in cpu.rows.iter().zip(&dev.rows).enumerate() {
            let key = |c: &rockflow::fluid::imb::CoveredCell| (c.x, c.ids, c.eps.map(f32::to_bits));
            let ka: Vec<_> = a.iter().map(key).collect();
            let kb: Vec<_> = b.iter().map(key).collect();
            // The rock's ε is computed once on the host; the discs' on the device in f64:
            // equal to the bit (as tests/gpu_coverage.rs measured for discs).
            assert_eq!(ka, kb, "row {y}");
            for c in a {
                rock += usize::from(c.ids.contains(&pseudo));
                shared += usize::from(c.ids[0] != pseudo && c.ids[1] == pseudo);
            }
        }
        eprintln!("after {steps} steps: {rock} rock cells, {shared} shared with a disc");
        assert!(shared > 0, "the fixed disc shares cells with the rock");
    }
}

fn immersed_rock_cpu_and_gpu_agree() {
    let c = case(CASE, &[]);
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let (_, mut gpu) = solver(&c, BackendChoice::Gpu);
    cpu.advance(400).unwrap();
    gpu.advance(400).unwrap();
    let (a, b) = (cpu.particle_rows()[0], gpu.particle_rows()[0]);
    let speed = a.vel[0].hypot(a.vel[1]);
    let force = a.force[0].hypot(a.force[1]);
    assert!(speed > 1e-4 && force > 0.0, "v {speed}, F {force}");
    let dv = (a.vel[0] - b.vel[0]).hypot(a.vel[1] - b.vel[1]) / speed;
    let df = (a.force[0] - b.force[0]).hypot(a.force[1] - b.force[1]) / force;
    let (ma, mb) = (cpu.macroscopic().unwrap(), gpu.macroscopic().unwrap());
    let ua: Vec<f64> = ma.velocity.iter().flat_map(|u| [u[0], u[1]]).collect();
    let ub: Vec<f64> = mb.velocity.iter().flat_map(|u| [u[0], u[1]]).collect();
    let du = rel_l2(&ub, &ua);
    let slack = gpu_round_off_slack();
    eprintln!(
        "|Δv|/|v| = {dv:.2e}, |ΔF|/|F| = {df:.2e}, field ‖Δu‖/‖u‖ = {du:.2e} ({})",
        gpu.adapter()
    );
    // Bounds 3× the lavapipe measurement (below).
    assert!(dv < DV * slack, "Δv {dv:e}");
    assert!(df < DF * slack, "ΔF {df:e}");
    assert!(du < DU * slack, "Δu {du:e}");
}
// Measured on lavapipe (llvmpipe, Mesa 22.3.6, LLVM 15) vs the CPU backend, f32: Δv 6.3e-9,
// ΔF 1.1e-7, field Δu 1.1e-7; the slab profile 7.5e-7. Each bound is 3× its measurement.
const DV: f64 = 1.9e-8;
const DF: f64 = 3.4e-7;
const DU: f64 = 3.3e-7;

/// The immersed slabs of tests/immersed_obstacles.rs, no discs: the static cells alone.
fn immersed_slabs_without_discs_agree() {
    let text = "[domain]\nnx = 4\nny = 24\n[boundary]\nx = \"periodic\"\ny = \"periodic\"\n\
         [fluid]\nviscosity = 0.1\nbody_force = [1e-6, 0.0]\n[run]\nsteps = 10\n\
         [coupling]\nobstacles = \"immersed\"\n\
         [[obstacles]]\nshape = \"rectangle\"\nx0 = 0.0\ny0 = 0.0\nx1 = 4.0\ny1 = 5.5\n\
         [[obstacles]]\nshape = \"rectangle\"\nx0 = 0.0\ny0 = 18.5\nx1 = 4.0\ny1 = 24.0\n";
    let c = case(text, &[]);
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let (_, mut gpu) = solver(&c, BackendChoice::Gpu);
    cpu.advance(3000).unwrap();
    gpu.advance(3000).unwrap();
    let (ua, ub) = (
        ux_profile(&cpu.macroscopic().unwrap(), 4, 24),
        ux_profile(&gpu.macroscopic().unwrap(), 4, 24),
    );
    let d = rel_l2(&ub, &ua);
    eprintln!("slab profile CPU vs GPU: {d:.2e}");
    assert!(ua[12] > 1e-5, "the channel flows: {}", ua[12]);
    assert!(d < DSLAB * gpu_round_off_slack(), "Δu {d:e}");
}
const DSLAB: f64 = 2.3e-6;

/// Ten coupled steps move exactly what they move without the obstacle: 28 bytes up for the
/// moving disc and 2 × 12 bytes of forces back per step, one submit and one wait.
fn static_cells_add_no_per_step_traffic() {
    let mut per_step = Vec::new();
    for coupling in ["immersed", "bounce_back"] {
        let c = case(CASE, &[&format!("coupling.obstacles=\"{coupling}\"")]);
        let scene = Scene::build(&c, Path::new("<test>")).unwrap();
        let mut s = coupled_gpu_solver(&scene, true);
        let t0 = s.transfer().run;
        s.advance(10).unwrap();
        let t = s.transfer().run - t0;
        per_step.push(t);
        if coupling == "immersed" {
            // Set-up carries the rock's static entries once (20 bytes each).
            let setup = s.transfer().setup.upload_bytes;
            assert!(setup >= 20 * scene.obstacle_cells.len() as u64, "{setup}");
        }
    }
    assert_eq!(per_step[0], per_step[1]);
    assert_eq!(
        (per_step[0].upload_bytes, per_step[0].readback_bytes),
        (10 * 28, 10 * 24)
    );
    assert_eq!((per_step[0].submits, per_step[0].syncs), (10, 10));
}
