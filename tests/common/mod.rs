//! Shared helpers of the contract tests: build a case from TOML text, run it on a backend.
#![allow(dead_code)]

use rockflow::backend::{create_solver, Solver};
use rockflow::case::{BackendChoice, Case, Precision};
use rockflow::fluid::macroscopic::Macroscopic;
use rockflow::scene::Scene;
use std::path::Path;

pub fn case(toml: &str, overrides: &[&str]) -> Case {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Case::from_toml_str(toml, Path::new("<test>"), &o).expect("valid test case")
}

pub fn shipped(name: &str, overrides: &[&str]) -> Case {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name);
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    Case::load(&path, &o).expect("shipped case loads")
}

pub fn solver(case: &Case, backend: BackendChoice) -> (Scene, Box<dyn Solver>) {
    let scene = Scene::build(case, Path::new("<test>")).expect("scene");
    let s = create_solver(&scene, backend, case.run.precision).expect("solver");
    (scene, s)
}

/// Runs `steps` on the CPU and returns the fields.
pub fn run_cpu(case: &Case, steps: u64) -> (Scene, Macroscopic) {
    let (scene, mut s) = solver(case, BackendChoice::Cpu);
    s.advance(steps).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "run went unstable");
    let m = s.macroscopic().unwrap();
    (scene, m)
}

/// Column x = 0 of the x-velocity, y = 0..ny.
pub fn ux_profile(m: &Macroscopic, nx: usize, ny: usize) -> Vec<f64> {
    (0..ny).map(|y| m.velocity[y * nx][0]).collect()
}

pub fn f64_precision(case: &mut Case) {
    case.run.precision = Precision::F64;
}

/// Relative L2 error ‖a − b‖ / ‖b‖.
pub fn rel_l2(a: &[f64], b: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum();
    let den: f64 = b.iter().map(|y| y * y).sum();
    (num / den).sqrt()
}

/// Whether a GPU adapter exists (lavapipe counts); tests print why they skip otherwise.
pub fn gpu_available() -> bool {
    let ok = rockflow::gpu::context::best_adapter(true).is_some();
    if !ok {
        eprintln!("SKIPPED: no wgpu adapter at all (install mesa-vulkan-drivers for lavapipe)");
    }
    ok
}
