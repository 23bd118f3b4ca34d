//! CPU vs GPU equivalence of the coupled step (lavapipe in CI): a moving disc settling past a
//! fixed rock in a walled box on an odd grid (41 × 67, not a workgroup multiple), MRT and
//! Bingham, BGK with linear ε. After 400 coupled steps the disc's velocity (|Δv|/|v|), position
//! (|Δx| in cells) and hydrodynamic force (|ΔF|/|F|) agree within about 3× the difference
//! measured on lavapipe (10× more on a hardware adapter, see `common::gpu_round_off_slack`):
//! both backends solve the same equations in f32, and the remaining difference is round-off
//! (FMA, summation order, f32 velocities, torque arms and forces on the GPU) fed back through
//! the DEM each step.
//! The command line runs a particle case on `--backend gpu` end to end.
//! A coupled `[flux]` run stopped at a step and resumed (`--resume`) on the GPU writes the same
//! outputs byte for byte as the uninterrupted GPU run (measured bitwise on lavapipe).
//! Runs under its own harness (`harness = false`): without an adapter every test FAILS where
//! `CI` or `ROCKFLOW_REQUIRE_GPU=1` is set, and is reported as skipped in the summary elsewhere.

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

/// Bounds on |Δv|/|v|, |Δx| (cells) and |ΔF|/|F| of the moving disc.
struct Tol {
    v: f64,
    x: f64,
    f: f64,
}

impl Tol {
    const fn new(v: f64, x: f64, f: f64) -> Self {
        Self { v, x, f }
    }
}

fn compare(overrides: &[&str], tol: Tol) {
    let c = case(CASE, overrides);
    let (_, mut cpu) = solver(&c, BackendChoice::Cpu);
    let (_, mut gpu) = solver(&c, BackendChoice::Gpu);
    cpu.advance(400).unwrap();
    gpu.advance(400).unwrap();
    let (a, b) = (cpu.particle_rows()[0], gpu.particle_rows()[0]);
    let speed = a.vel[0].hypot(a.vel[1]);
    assert!(speed > 1e-4, "the disc must move: {speed}");
    let force = a.force[0].hypot(a.force[1]);
    assert!(force > 0.0, "the fluid must push the disc: |F| = {force}");
    let dv = (a.vel[0] - b.vel[0]).hypot(a.vel[1] - b.vel[1]) / speed;
    let dx = (a.pos[0] - b.pos[0]).hypot(a.pos[1] - b.pos[1]);
    let df = (a.force[0] - b.force[0]).hypot(a.force[1] - b.force[1]) / force;
    let slack = gpu_round_off_slack();
    let (tv, tx, tf) = (tol.v * slack, tol.x * slack, tol.f * slack);
    eprintln!(
        "{overrides:?}: |Δv|/|v| = {dv:.2e} (< {tv:.1e}), |Δx| = {dx:.2e} cells (< {tx:.1e}), \
         |ΔF|/|F| = {df:.2e} (< {tf:.1e}), |F| = {force:.2e} ({})",
        gpu.adapter()
    );
    assert!(
        dv < tv && dx < tx && df < tf,
        "{overrides:?} on {}: Δv {dv:.2e} (bound {tv:.1e}), Δx {dx:.2e} (bound {tx:.1e}), \
         ΔF {df:.2e} (bound {tf:.1e})",
        gpu.adapter()
    );
}

fn main() -> std::process::ExitCode {
    gpu_test_main(&[
        ("coupled_cpu_and_gpu_agree", coupled_cpu_and_gpu_agree),
        (
            "particle_case_runs_on_the_gpu_backend",
            particle_case_runs_on_the_gpu_backend,
        ),
        ("resume_on_the_gpu_is_bitwise", resume_on_the_gpu_is_bitwise),
    ])
}

// Measured values: lavapipe (llvmpipe, Mesa 22.3.6, LLVM 15) vs the CPU backend, with the
// coupled step resident on the GPU (covered cells rasterised there in f64, torque arms from
// them, per-disc force sums in region order); each bound is 3× its measurement. (With the
// covered cells rasterised on the CPU and uploaded, the measurements were Δv 3.1e-8, 5.2e-8,
// 1.1e-8; Δx 3.4e-10, 3.5e-10, 1.6e-9; ΔF 2.3e-6, 3.5e-6, 1.3e-6: the same round-off, moved.)
// The force is the instantaneous sum over the covered cells, so it differs more than the
// integrated v and x.
fn coupled_cpu_and_gpu_agree() {
    // measured Δv 2.64e-8, Δx 2.01e-9 cells, ΔF 2.18e-6
    compare(&[], Tol::new(7.9e-8, 6.0e-9, 6.5e-6));
    // measured Δv 1.78e-8, Δx 8.3e-10 cells, ΔF 2.02e-6
    compare(
        &["fluid.yield_stress=2e-6", "fluid.regularization=1e5"],
        Tol::new(5.3e-8, 2.5e-9, 6.1e-6),
    );
    // measured Δv 4.6e-9, Δx 5.5e-10 cells, ΔF 1.56e-6
    compare(
        &[
            "coupling.solid_fraction=\"linear\"",
            "run.collision=\"bgk\"",
        ],
        Tol::new(1.4e-8, 1.6e-9, 4.7e-6),
    );
}

/// The command line runs a particle case on the gpu backend end to end.
fn particle_case_runs_on_the_gpu_backend() {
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

/// A run on the GPU backend stopped at a step and resumed with `--resume` writes the same
/// outputs, byte for byte, as the uninterrupted GPU run. Measured on lavapipe: bitwise (not
/// only within f32 round-off), because nothing of the state is recomputed or rounded: the
/// populations go down and back up as their f32 bits, the DEM lives on the host in f64 and
/// comes back bit for bit, the covered cells are rasterised again from the same disc states,
/// and the device sums (per-disc forces, flux probes) run in a fixed order with no float
/// atomics, so the same inputs give the same bits on the same adapter.
fn resume_on_the_gpu_is_bitwise() {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case.toml");
    std::fs::write(&case, RESUME_CASE).unwrap();
    let run = |out: &std::path::Path, extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args([
                "run",
                case.to_str().unwrap(),
                "--backend",
                "gpu",
                "--quiet",
                "--out",
            ])
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let whole = dir.path().join("whole");
    let (code, err) = run(&whole, &[]);
    assert_eq!(code, Some(0), "{err}");
    let out = dir.path().join("resumed");
    // Stopped where a moving disc holds a rock contact, so the checkpoint carries an open
    // tangential spring that the resumed DEM must go on from (dropped springs change the
    // contact forces at once and the outputs after it). On the CPU such a contact is open
    // from about step 690 on (tests/checkpoint_resume.rs); on lavapipe the checkpoint of step
    // KILL_STEP holds 2 of them (measured).
    const KILL_STEP: u64 = 760;
    let (code, err) = run(&out, &["--interrupt-at", &KILL_STEP.to_string()]);
    assert_eq!(code, Some(130), "{err}");
    let parsed = rockflow::scene::load_case(&case, &[]).unwrap();
    let springs = open_springs_of_moving_discs(&out, &parsed, "gpu", 800);
    eprintln!("open springs of moving discs at step {KILL_STEP}: {springs}");
    assert!(
        springs > 0,
        "no open contact of a moving disc in the checkpoint of step {KILL_STEP}"
    );
    let (code, err) = run(&out, &["--resume"]);
    assert_eq!(code, Some(0), "{err}");
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(
        summary.contains("\"backend\": \"gpu\"")
            && summary.contains(&format!("\"resumed_from\": {KILL_STEP}")),
        "{summary}"
    );
    for f in [
        "particles.csv",
        "fluxes.csv",
        "channels.csv",
        "fields/final.vti",
        "fields/step_00000800.vti",
    ] {
        let a = std::fs::read(whole.join(f)).unwrap();
        let b = std::fs::read(out.join(f)).unwrap();
        assert!(
            a == b,
            "{f}: the resumed GPU run differs from the uninterrupted one"
        );
    }
}
