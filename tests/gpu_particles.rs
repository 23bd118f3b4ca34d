//! CPU vs GPU equivalence of the coupled step (lavapipe in CI): a moving disc settling past a
//! fixed rock in a walled box on an odd grid (41 × 67, not a workgroup multiple), MRT and
//! Bingham, BGK with linear ε. After 400 coupled steps the disc's velocity agrees to 1e-5 relative and its
//! position to 1e-6 cells: both backends solve the same equations in f32, and the remaining
//! difference is round-off (FMA, summation order, f32 disc kinematics on the GPU) fed back
//! through the DEM each step. Skips with a visible message only when no adapter exists.

mod common;
use common::*;
use rockflow::case::BackendChoice;

const CASE: &str = r#"
[domain]
nx = 41
ny = 67
[boundary]
x = "wall"
y = "wall"
[fluid]
viscosity = 0.1
[[particles]]
x = 18.3
y = 44.6
radius = 5.2
density = 2.0
[[particles]]
x = 26.0
y = 20.0
radius = 6.0
fixed = true
[dem]
gravity = [0.0, -2e-5]
stiffness_normal = 1.0
"#;

fn compare(overrides: &[&str]) {
    let c = case(CASE, overrides);
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let (_, mut gpu) = solver(&c, BackendChoice::Gpu);
    cpu.advance(400).unwrap();
    gpu.advance(400).unwrap();
    let (a, b) = (cpu.particle_rows()[0], gpu.particle_rows()[0]);
    let speed = a.vel[0].hypot(a.vel[1]);
    assert!(speed > 1e-4, "the disc must move: {speed}");
    let dv = (a.vel[0] - b.vel[0]).hypot(a.vel[1] - b.vel[1]) / speed;
    let dx = (a.pos[0] - b.pos[0]).hypot(a.pos[1] - b.pos[1]);
    let df =
        (a.force[0] - b.force[0]).hypot(a.force[1] - b.force[1]) / a.force[0].hypot(a.force[1]);
    eprintln!(
        "{overrides:?}: |Δv|/|v| = {dv:.2e}, |Δx| = {dx:.2e} cells, |ΔF|/|F| = {df:.2e} ({})",
        gpu.adapter()
    );
    assert!(
        dv < 1e-5 && dx < 1e-6,
        "{overrides:?}: Δv {dv:.2e}, Δx {dx:.2e}"
    );
}

#[test]
fn coupled_cpu_and_gpu_agree() {
    if !gpu_available() {
        return;
    }
    compare(&[]);
    compare(&["fluid.yield_stress=2e-6", "fluid.regularization=1e5"]);
    compare(&[
        "coupling.solid_fraction=\"linear\"",
        "run.collision=\"bgk\"",
    ]);
}

/// The command line runs a particle case on the gpu backend end to end.
#[test]
fn particle_case_runs_on_the_gpu_backend() {
    if !gpu_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case.toml");
    std::fs::write(&case, CASE.replace("[dem]", "[run]\nsteps = 20\n[dem]")).unwrap();
    let out = dir.path().join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args([
            "run",
            case.to_str().unwrap(),
            "--backend",
            "gpu",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"backend\": \"gpu\""), "{summary}");
    let csv = std::fs::read_to_string(out.join("particles.csv")).unwrap();
    assert!(csv.lines().count() >= 3, "{csv}");
}
