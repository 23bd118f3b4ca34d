//! The particle guard (issue 12, item 3): a run whose discs blow up stops as unstable (exit 3,
//! `status = "unstable"`) with the step, the disc and the cause named, after a step-by-step
//! replay from the last good snapshot, and writes the last good state; nothing non-finite
//! reaches particles.csv. Each cause is provoked on purpose: an overflowing weight (NaN/Inf),
//! a contact a billion billion times too stiff (the disc is flung out of the domain), a heavy
//! disc falling until it outruns the Mach limit, and two discs driven through each other by a
//! contact far too soft.

mod common;

use rockflow::case::BackendChoice;
use rockflow::simulation::{Status, Summary};
use std::path::Path;

/// Runs `toml` on the CPU into a temporary folder.
fn run(toml: &str) -> (Summary, tempfile::TempDir) {
    common::run_in_folder(toml, BackendChoice::Cpu)
}

/// particles.csv rows as numbers; asserts every value is finite.
fn particle_rows(dir: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(dir.join("particles.csv")).expect("particles.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let row: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            assert!(row.iter().all(|v| v.is_finite()), "non-finite row {l}");
            row
        })
        .collect()
}

/// Asserts the common contract and returns the failing step.
fn assert_unstable(s: &Summary, dir: &Path, disc: usize, cause: &str) -> u64 {
    assert_eq!(s.status, Status::Unstable, "{}", s.message);
    assert_eq!(s.unstable_disc, Some(disc), "{}", s.message);
    assert_eq!(s.unstable_cell, None);
    let step = s.unstable_step.expect("step named");
    eprintln!("measured: {}", s.message);
    assert!(
        s.message.contains(&format!("step {step}, disc {disc}")),
        "{}",
        s.message
    );
    assert!(s.message.contains(cause), "{}", s.message);
    assert_eq!(s.steps_done, step - 1, "the last good step is kept");
    let rows = particle_rows(dir);
    let last = rows.last().expect("rows");
    assert_eq!(
        last[0] as u64,
        step - 1,
        "the last rows are of the last good step"
    );
    let summary = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    assert!(summary.contains("\"unstable_disc\""), "{summary}");
    step
}

const BOX: &str =
    "[boundary]\nx = \"wall\"\ny = \"wall\"\n[run]\nbackend = \"cpu\"\ncheck_every = 100\n";

#[test]
fn an_overflowing_force_is_named_at_step_1() {
    // A disc of density 0.3 (the lightest supported) in a fluid of density 1 under g = 1e308:
    // its buoyancy-reduced acceleration (1 − ρ_f/ρ_p)·g = 2.3e308 overflows f64, so its state
    // is infinite after the first DEM step.
    let case = format!(
        "{BOX}steps = 300\n[domain]\nnx = 30\nny = 30\n[dem]\ngravity = [0.0, -1e308]\n\
         [[particles]]\nx = 15.0\ny = 15.0\nradius = 3.0\ndensity = 0.3\n"
    );
    let (s, dir) = run(&case);
    let step = assert_unstable(&s, dir.path(), 0, "NaN or infinite");
    assert_eq!(step, 1);
}

/// Two heavy discs (ρ_p = 1000, so the fluid's drag barely slows them) of radius 4 on a
/// collision course, 12 cells apart, closing at 0.2 cells/step.
fn collision(stiffness: f64) -> String {
    format!(
        "{BOX}steps = 400\n[domain]\nnx = 50\nny = 30\n\
         [dem]\nsubsteps = 1\nstiffness_normal = {stiffness:e}\nstiffness_tangential = 0.0\n\
         [[particles]]\nx = 15.0\ny = 15.0\nradius = 4.0\ndensity = 1000.0\nvx = 0.1\n\
         [[particles]]\nx = 35.0\ny = 15.0\nradius = 4.0\ndensity = 1000.0\nvx = -0.1\n"
    )
}

#[test]
fn a_disc_flung_out_of_the_domain_is_named() {
    // k_n = 1e300: at first contact F = k_n δ ≈ 1e299 sends disc 0 to x ≈ −1e296.
    let (s, dir) = run(&collision(1e300));
    let step = assert_unstable(&s, dir.path(), 0, "outside the domain");
    // Contact needs the 12-cell gap closed at ≤ 0.2 cells/step (drag only slows): step > 60;
    // measured 62 (the heavy discs lose 2 % of their speed by then).
    assert!((61..70).contains(&step), "step {step}");
}

#[test]
fn discs_driven_through_each_other_are_named() {
    // k_n = 1e-6 cannot stop them: the overlap passes half a radius (2 cells) once the
    // closing distance exceeds 12 + 2 = 14 cells: step 71 at the closing speed 0.2 (measured
    // 71, 53 % of the radius).
    let (s, dir) = run(&collision(1e-6));
    let step = assert_unstable(&s, dir.path(), 0, "overlaps disc 1");
    assert!((71..76).contains(&step), "step {step}");
}

#[test]
fn the_guard_and_its_replay_work_on_the_gpu_backend() {
    // The guard reads the solver's disc rows, so it is the same on both backends; the replay
    // restores the GPU's populations and the DEM state. lavapipe where no GPU exists; without
    // any adapter the shared rule applies: a failure under CI or ROCKFLOW_REQUIRE_GPU=1, a
    // `SKIPPED` line elsewhere.
    if !common::gpu_available() {
        return;
    }
    let (s, dir) = common::run_in_folder(&collision(1e-6), BackendChoice::Gpu);
    let step = assert_unstable(&s, dir.path(), 0, "overlaps disc 1");
    assert!((71..76).contains(&step), "step {step}");
}

#[test]
fn a_disc_faster_than_the_mach_limit_is_named_at_the_exact_step() {
    // A heavy disc (ρ_p = 100) falls with (1 − 1/100)·1e-3 cells/step²; drag only slows it, so
    // it cannot pass 0.5 c_s = 0.2887 before step 292.
    let case = format!(
        "{BOX}steps = 2000\n[domain]\nnx = 40\nny = 200\n[dem]\ngravity = [0.0, -1e-3]\n\
         [[particles]]\nx = 20.0\ny = 180.0\nradius = 4.0\ndensity = 100.0\n"
    );
    let (s, dir) = run(&case);
    let step = assert_unstable(&s, dir.path(), 0, "Mach");
    // Measured 334: the drag in the 40-cell channel costs 13 %.
    assert!((292..1000).contains(&step), "step {step}");
    // The replay named the exact step: the last good state (written at step − 1) is below
    // the limit by less than one step's gain, ≤ 1e-3/c_s = 1.7e-3 in Mach.
    let rows = particle_rows(dir.path());
    let last = rows.last().unwrap();
    let mach = last[5].hypot(last[6]) / (1.0f64 / 3.0).sqrt();
    assert!(mach <= 0.5 && mach > 0.5 - 1.8e-3, "last good Mach {mach}");
}

#[test]
fn the_binary_exits_3_naming_the_disc() {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("soft.toml");
    std::fs::write(&case, collision(1e-6)).unwrap();
    let out = dir.path().join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args([
            "run",
            case.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(
        err.contains("disc 0") && err.contains("overlaps disc 1"),
        "{err}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "unstable");
    assert_eq!(summary["unstable_disc"], 0);
    particle_rows(&out);
}
