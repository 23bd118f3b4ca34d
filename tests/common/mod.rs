//! Shared helpers of the contract tests: build a case from TOML text, run it on a backend.
#![allow(dead_code)]

use rockflow::backend::{create_solver, Solver};
use rockflow::case::{BackendChoice, Case, Precision};
use rockflow::fluid::macroscopic::Macroscopic;
use rockflow::scene::Scene;
use std::path::Path;

pub fn case(toml: &str, overrides: &[&str]) -> Case {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    rockflow::scene::case_from_toml(toml, Path::new("<test>"), &o).expect("valid test case")
}

pub fn shipped(name: &str, overrides: &[&str]) -> Case {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name);
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    rockflow::scene::load_case(&path, &o).expect("shipped case loads")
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

/// Why a missing GPU adapter is a failure here, or `None` where a skip is allowed: in CI (`CI`
/// set to any non-empty value) or with `ROCKFLOW_REQUIRE_GPU=1` (`.ci/run` sets it) no GPU test
/// may pass unrun.
pub fn gpu_required_by() -> Option<&'static str> {
    let set = |k: &str| std::env::var(k).is_ok_and(|v| !v.is_empty());
    if std::env::var("ROCKFLOW_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        Some("ROCKFLOW_REQUIRE_GPU=1")
    } else if set("CI") {
        Some("CI")
    } else {
        None
    }
}

/// The adapter the GPU backend takes (`best_adapter(true)`: hardware first, lavapipe counts),
/// probed once per test binary.
pub fn gpu_adapter_info() -> Option<wgpu::AdapterInfo> {
    static INFO: std::sync::OnceLock<Option<wgpu::AdapterInfo>> = std::sync::OnceLock::new();
    INFO.get_or_init(|| rockflow::gpu::context::best_adapter(true).map(|a| a.get_info()))
        .clone()
}

/// The GPU-test rule. With an adapter: true. Without one: panics where [`gpu_required_by`]
/// says so, naming the variable; elsewhere returns false after writing `SKIPPED <test>` to the
/// real stderr, which libtest does not capture, so the skip shows in the test output.
pub fn gpu_available() -> bool {
    if gpu_adapter_info().is_some() {
        return true;
    }
    let test = std::thread::current()
        .name()
        .unwrap_or("a GPU test")
        .to_string();
    if let Some(var) = gpu_required_by() {
        panic!(
            "{test}: no wgpu adapter, and {var} is set, so GPU tests must run: install \
             mesa-vulkan-drivers (lavapipe, software Vulkan) or a GPU driver"
        );
    }
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr().lock(),
        "SKIPPED {test}: no wgpu adapter (install mesa-vulkan-drivers for lavapipe; \
         CI or ROCKFLOW_REQUIRE_GPU=1 makes this a failure)"
    );
    false
}

/// Slack of a CPU–GPU round-off tolerance: the bounds are 3× what lavapipe measured; a hardware
/// adapter gets 10× more, since WGSL lets it divide to 2.5 ulp and take exp to 3 + 2|x| ulp
/// (WGSL spec, "Floating Point Accuracy") and no hardware GPU was measured here.
pub fn gpu_round_off_slack() -> f64 {
    match gpu_adapter_info() {
        Some(info) if info.device_type == wgpu::DeviceType::Cpu => 1.0,
        _ => 10.0,
    }
}

/// A GPU test of a `harness = false` target: its name and body.
pub type GpuTest = (&'static str, fn());

/// `main` of a GPU test target with `harness = false`: runs the tests libtest-style (name
/// filters, `--exact`, `--skip`, `--list`; other flags such as `--nocapture` are accepted and
/// ignored, nothing is captured) and reports each as ok, FAILED or skipped, with skips counted
/// in the summary line. Each test first applies [`gpu_available`], so without an adapter it
/// fails in CI and is skipped elsewhere. Exit code 101 on any failure, as libtest.
pub fn gpu_test_main(tests: &[GpuTest]) -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mut filters, mut skips) = (Vec::new(), Vec::new());
    let (mut exact, mut list, mut ignored_only) = (false, false, false);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--exact" => exact = true,
            "--list" => list = true,
            "--ignored" => ignored_only = true,
            "--skip" => skips.extend(it.next().cloned()),
            "--test-threads" | "--format" | "--color" | "--logfile" | "-Z" | "--shuffle-seed" => {
                it.next();
            }
            f if f.starts_with('-') => {}
            f => filters.push(f.to_string()),
        }
    }
    let matches = |name: &str, pat: &str| {
        if exact {
            name == pat
        } else {
            name.contains(pat)
        }
    };
    let selected: Vec<&GpuTest> = tests
        .iter()
        .filter(|(name, _)| {
            !ignored_only
                && (filters.is_empty() || filters.iter().any(|f| matches(name, f)))
                && !skips.iter().any(|s| matches(name, s))
        })
        .collect();
    if list {
        for (name, _) in &selected {
            println!("{name}: test");
        }
        return std::process::ExitCode::SUCCESS;
    }
    let plural = |n: usize| if n == 1 { "" } else { "s" };
    println!(
        "\nrunning {} test{}",
        selected.len(),
        plural(selected.len())
    );
    let (mut passed, mut skipped, mut failed) = (0, 0, Vec::new());
    for &&(name, body) in &selected {
        let outcome = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                if gpu_available() {
                    body();
                    true
                } else {
                    false
                }
            })
            .expect("spawn test thread")
            .join();
        match outcome {
            Ok(true) => {
                passed += 1;
                println!("test {name} ... ok");
            }
            Ok(false) => {
                skipped += 1;
                println!("test {name} ... skipped (no wgpu adapter)");
            }
            Err(_) => {
                failed.push(name);
                println!("test {name} ... FAILED");
            }
        }
    }
    if !failed.is_empty() {
        println!("\nfailures:");
        for name in &failed {
            println!("    {name}");
        }
    }
    let why = if skipped > 0 {
        " (no wgpu adapter: install mesa-vulkan-drivers; CI or ROCKFLOW_REQUIRE_GPU=1 fails instead)"
    } else {
        ""
    };
    println!(
        "\ntest result: {}. {passed} passed; {} failed; {skipped} skipped{why}; {} filtered out\n",
        if failed.is_empty() { "ok" } else { "FAILED" },
        failed.len(),
        tests.len() - selected.len()
    );
    if failed.is_empty() {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(101)
    }
}

/// The checkpoint tests' case (`tests/checkpoint_resume.rs`, `tests/gpu_particles.rs`): a
/// 40 × 48 Bingham single channel (Gn = 266, φ_s = 0.46: 31 moving discs, 2 rocks), `[flux]`
/// with the section and throat meters, 800 steps, checkpoints every 100.
pub const RESUME_CASE: &str = r#"
[scene]
kind = "single_channel"
ar = 3.0
phi_s = 0.46
gn = 266
particle_diameter = 6
width = 40
height = 48
seed = 3
[dem]
substeps = 4
stiffness_normal = 2.0
stiffness_tangential = 1.0
friction = 0.5
[flux]
section = 12.0
warmup = 200
window = 200
windows = 3
sample_every = 10
channels = true
channel_every = 20
[run]
backend = "cpu"
check_every = 50
particles_every = 25
fields_every = 400
frames_every = 400
checkpoint_every = 100
"#;

/// The coupled f32 GPU solver of `scene` on the best adapter (lavapipe allowed); with
/// `f64_positions` false the rasteriser's f64 disc positions are turned off.
pub fn coupled_gpu_solver(
    scene: &Scene,
    f64_positions: bool,
) -> rockflow::coupling::CoupledSolver<rockflow::gpu::batch::GpuBatch<f32>> {
    let mut ctx = rockflow::gpu::context::GpuContext::new(true, Precision::F32).expect("adapter");
    ctx.has_f64 &= f64_positions;
    let gpu = rockflow::gpu::batch::batch::<f32>(ctx, &[scene]).expect("gpu batch");
    rockflow::coupling::CoupledSolver::new(scene, gpu).expect("coupled")
}

/// The discs' states at `rows` as the coverage sees them (the coupling's covering radius).
pub fn disc_states(
    rows: &[rockflow::coupling::ParticleRow],
    scene: &Scene,
) -> Vec<rockflow::fluid::imb::DiscState> {
    rows.iter()
        .zip(&scene.particles)
        .map(|(r, p)| rockflow::fluid::imb::DiscState {
            pos: r.pos,
            vel: r.vel,
            omega: r.omega,
            radius: scene.coupling.coverage_radius(p.radius, p.fixed),
        })
        .collect()
}

/// Every file under `dir`, relative, sorted.
pub fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p.strip_prefix(dir).unwrap().to_path_buf());
            }
        }
    }
    out.sort();
    out
}

/// The open contacts' tangential springs ξ ≠ 0 that involve a moving disc (a moving disc with
/// any partner, or a rock with a moving disc), in the checkpoint of a `case` run of
/// `total_steps` on `backend` in `out`: what a resume must restore for the contacts to go on
/// as if never stopped.
pub fn open_springs_of_moving_discs(
    out: &Path,
    case: &Case,
    backend: &str,
    total_steps: u64,
) -> usize {
    let ck = rockflow::run::checkpoint::read(out, case, backend, total_steps).unwrap();
    let dem = ck.state.solver.dem.expect("discs");
    dem.springs()
        .filter(|&(i, p, xi)| {
            let partner_moves = matches!(p, rockflow::dem::Partner::Disc(j) if !dem.fixed(j));
            (!dem.fixed(i) || partner_moves) && xi != [0.0; 2]
        })
        .count()
}

/// The first non-finite number in the run's output files, if any.
pub fn non_finite_output(out: &Path) -> Option<String> {
    if let Ok(text) = std::fs::read_to_string(out.join("summary.json")) {
        // serde_json writes NaN and ±inf as null; every optional field is skipped when absent.
        let v: serde_json::Value = serde_json::from_str(&text).expect("summary.json parses");
        if let Some(p) = find_null(&v, "summary") {
            return Some(p);
        }
    }
    for csv in ["particles.csv", "fluxes.csv", "channels.csv"] {
        let Ok(text) = std::fs::read_to_string(out.join(csv)) else {
            continue;
        };
        for line in text.lines().skip(1) {
            for field in line.split(',') {
                if let Ok(x) = field.parse::<f64>() {
                    if !x.is_finite() {
                        return Some(format!("{csv}: {line}"));
                    }
                } else if ["nan", "inf", "NaN"].iter().any(|w| field.contains(w)) {
                    return Some(format!("{csv}: {line}"));
                }
            }
        }
    }
    let fields = out.join("fields");
    for e in std::fs::read_dir(&fields).into_iter().flatten().flatten() {
        let f = rockflow::output::vti::read_vti(&e.path()).expect("a written .vti reads back");
        for a in &f.arrays {
            if let Some(x) = a.data.iter().find(|x| !x.is_finite()) {
                return Some(format!("{}: {} has {x}", e.path().display(), a.name));
            }
        }
    }
    None
}

pub fn find_null(v: &serde_json::Value, at: &str) -> Option<String> {
    match v {
        // `jammed` is a boolean that is null by design without moving discs (nothing can jam).
        serde_json::Value::Null if at.ends_with(".jammed") => None,
        serde_json::Value::Null => Some(at.to_string()),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(k, x)| find_null(x, &format!("{at}[{k}]"))),
        serde_json::Value::Object(o) => o
            .iter()
            .find_map(|(k, x)| find_null(x, &format!("{at}.{k}"))),
        _ => None,
    }
}

/// Runs the case `toml` through the run loop as `rockflow run` does (guard, replay, outputs)
/// on `backend`, into a new temporary folder; returns the summary and the folder.
pub fn run_in_folder(
    toml: &str,
    backend: BackendChoice,
) -> (rockflow::simulation::Summary, tempfile::TempDir) {
    let case = rockflow::scene::case_from_toml(toml, Path::new("<test>"), &[]).expect("valid case");
    let scene = Scene::build(&case, Path::new("<test>")).expect("scene");
    let mut solver = create_solver(&scene, backend, case.run.precision).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = rockflow::simulation::RunOptions {
        out_dir: dir.path().to_path_buf(),
        progress: false,
        ..Default::default()
    };
    let s = rockflow::simulation::run(&case, &scene, solver.as_mut(), &opts)
        .expect("the run itself works");
    (s, dir)
}

/// The tiny single channel of the passing and clog tests (48 × 60, d = 6, φ_s = 0.25, Ar 6):
/// 1 500 warm-up steps and 3 windows of 1 500.
pub const TINY_CHANNEL: &str = r#"
[scene]
kind = "single_channel"
ar = 6.0
phi_s = 0.25
gn = 266
particle_diameter = 6
width = 48
height = 60
seed = 3
[dem]
substeps = 4
stiffness_normal = 2.0
stiffness_tangential = 1.0
friction = 0.5
[flux]
section = 15.0
warmup = 1500
window = 1500
windows = 3
jam_windows = 2
sample_every = 10
[run]
check_every = 100
particles_every = 0
"#;
