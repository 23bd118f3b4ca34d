//! Fuzzing the case input (issue 12, item 5): proptest mutates small valid cases with random
//! `--set` overrides (known keys and random ones; values of every TOML type: NaN, ±inf, huge
//! and negative numbers, 2^63 and 2^64, empty arrays and tables, enum words) and runs each
//! through the library's load → scene → run path in-process, as `rockflow run` does. The
//! assertions: never a panic; the outcome is one of the binary's exit classes 0 (completed),
//! 2 (bad input: a `CaseError`) or 3 (unstable), never 1 (a failure of the program itself);
//! and no non-finite number in any output file (summary.json, particles.csv, fluxes.csv,
//! channels.csv, fields/*.vti). 500 cases in-process plus 24 through the binary (exit code,
//! no panic message), on grids of at most 6 000 cells and at most 100 steps (longer [flux]
//! cases and larger grids are validated but not run). Each fuzz test prints its seed; a
//! failure is replayed with `ROCKFLOW_FUZZ_SEED=<seed>` (docs/testing.md).

mod common;
use common::non_finite_output;

use proptest::prelude::*;
use rockflow::backend::create_solver;
use rockflow::case::{BackendChoice, CaseError};
use rockflow::scene::Scene;
use rockflow::simulation::{self, RunOptions, Status};
use std::path::Path;

/// Valid tiny cases the mutations start from.
const BASES: [&str; 5] = [
    // A Newtonian channel with frames and fields.
    "[domain]\nnx = 8\nny = 10\n[boundary]\ny = \"wall\"\n[fluid]\nviscosity = 0.1\n\
     body_force = [1e-6, 0.0]\n[run]\nsteps = 20\nbackend = \"cpu\"\ncheck_every = 10\n\
     frames_every = 10\nfields_every = 10\n",
    // Bingham past an obstacle, in SI units.
    "[domain]\nunits = \"si\"\nnx = 16\nny = 12\ndx = 1e-3\ndt = 1e-5\n[boundary]\ny = \"wall\"\n\
     [fluid]\ndensity = 2200.0\nviscosity = 0.01\nyield_stress = 5.0\nbody_force = [9.81, 0.0]\n\
     [run]\nsteps = 30\nbackend = \"cpu\"\ncheck_every = 10\n\
     [[obstacles]]\nshape = \"circle\"\nx = 8e-3\ny = 6e-3\nradius = 2e-3\n",
    // A moving disc beside a fixed rock in a closed box, with gravity.
    "[domain]\nnx = 30\nny = 30\n[boundary]\nx = \"wall\"\ny = \"wall\"\n[run]\nsteps = 40\n\
     backend = \"cpu\"\ncheck_every = 20\nparticles_every = 10\n[dem]\ngravity = [0.0, -1e-4]\n\
     [[particles]]\nx = 10.0\ny = 20.0\nradius = 3.0\ndensity = 2.0\n\
     [[particles]]\nx = 20.0\ny = 8.0\nradius = 4.0\nfixed = true\n",
    // Taylor–Green in a periodic box.
    "[domain]\nnx = 12\nny = 12\n[initial]\nkind = \"taylor_green\"\namplitude = 0.01\n\
     [run]\nsteps = 20\nbackend = \"cpu\"\nprecision = \"f64\"\ncollision = \"bgk\"\n",
    // A generated single channel with flux windows and throats.
    "[scene]\nkind = \"single_channel\"\nwidth = 48\nheight = 60\nparticle_diameter = 6.0\n\
     phi_s = 0.25\n[flux]\nwindows = 2\nwindow = 10\nwarmup = 5\nchannels = true\n\
     channel_every = 5\n[run]\nbackend = \"cpu\"\n",
];

/// The type of a case key and a typical magnitude of its value.
#[derive(Clone, Copy, Debug)]
enum Kind {
    Float(f64),
    Int(i64),
    Bool,
    Enum(&'static [&'static str]),
    Pair(f64),
}

use Kind::{Bool, Enum, Float, Int, Pair};

/// Keys of the schema (with array indices, existing and new) the mutations aim at.
const KEYS: &[(&str, Kind)] = &[
    ("domain.units", Enum(&["lattice", "si"])),
    ("domain.nx", Int(16)),
    ("domain.ny", Int(16)),
    ("domain.dx", Float(1e-3)),
    ("domain.dt", Float(1e-5)),
    ("boundary.x", Enum(&["periodic", "wall"])),
    ("boundary.y", Enum(&["periodic", "wall"])),
    ("fluid.density", Float(1.0)),
    ("fluid.viscosity", Float(0.1)),
    ("fluid.yield_stress", Float(1e-5)),
    ("fluid.regularization", Float(1e4)),
    ("fluid.body_force", Pair(1e-5)),
    ("fluid.body_force.0", Float(1e-5)),
    ("fluid.s_e", Float(1.1)),
    ("fluid.s_eps", Float(1.0)),
    ("fluid.s_q", Float(1.2)),
    ("initial.kind", Enum(&["uniform", "taylor_green"])),
    ("initial.velocity", Pair(0.05)),
    ("initial.velocity.1", Float(0.05)),
    ("initial.amplitude", Float(0.05)),
    ("run.steps", Int(50)),
    ("run.precision", Enum(&["f32", "f64"])),
    ("run.collision", Enum(&["mrt", "bgk"])),
    ("run.frames_every", Int(10)),
    ("run.fields_every", Int(10)),
    ("run.check_every", Int(10)),
    ("run.max_mach", Float(0.5)),
    ("run.particles_every", Int(10)),
    ("obstacles.0.shape", Enum(&["circle", "rectangle"])),
    ("obstacles.0.x", Float(5.0)),
    ("obstacles.0.radius", Float(2.0)),
    ("obstacles.1.x0", Float(2.0)),
    ("particles.0.x", Float(10.0)),
    ("particles.0.y", Float(10.0)),
    ("particles.0.radius", Float(3.0)),
    ("particles.0.density", Float(2.0)),
    ("particles.0.vx", Float(0.05)),
    ("particles.0.omega", Float(0.01)),
    ("particles.0.fixed", Bool),
    ("particles.1.radius", Float(3.0)),
    ("particles.2.x", Float(10.0)),
    ("dem.gravity", Pair(1e-4)),
    ("dem.substeps", Int(4)),
    ("dem.stiffness_normal", Float(1.0)),
    ("dem.stiffness_tangential", Float(0.5)),
    ("dem.damping_normal", Float(0.3)),
    ("dem.friction", Float(0.5)),
    ("dem.normal_force", Enum(&["repulsive", "linear"])),
    ("coupling.solid_fraction", Enum(&["sampled", "linear"])),
    ("coupling.samples", Int(4)),
    ("scene.kind", Enum(&["none", "single_channel", "porous"])),
    ("scene.ar", Float(3.0)),
    ("scene.phi_s", Float(0.25)),
    ("scene.gn", Float(133.0)),
    ("scene.particle_diameter", Float(6.0)),
    ("scene.width", Int(48)),
    ("scene.height", Int(60)),
    ("scene.seed", Int(5)),
    ("scene.rocks", Bool),
    ("scene.narrow_channels", Int(2)),
    ("scene.yield_stress", Float(2e-6)),
    ("scene.plastic_viscosity", Float(0.4)),
    ("flux.section", Float(10.0)),
    ("flux.window", Int(10)),
    ("flux.windows", Int(2)),
    ("flux.warmup", Int(5)),
    ("flux.jam_windows", Int(2)),
    ("flux.sample_every", Int(5)),
    ("flux.channels", Bool),
    ("flux.channel_every", Int(5)),
    ("flux.channel_max_ar", Float(6.0)),
];

/// A value of any TOML type, extreme ones included.
fn any_value() -> BoxedStrategy<String> {
    prop_oneof![
        prop::sample::select(vec![
            "nan",
            "-nan",
            "inf",
            "-inf",
            "1e308",
            "-1e308",
            "1e-320",
            "0",
            "-0.0",
            "1",
            "-1",
            "9223372036854775807",
            "-9223372036854775808",
            "18446744073709551616",
            "4611686018427387904",
            "true",
            "\"wall\"",
            "\"si\"",
            "\"circle\"",
            "\"porous\"",
            "\"gpu\"",
            "\"\"",
            "[1, 2]",
            "[nan, 0]",
            "[inf, -inf]",
            "[]",
            "[[1]]",
            "{}",
            "{x = 1}",
            "1979-05-27",
        ])
        .prop_map(String::from),
        (-5i64..200).prop_map(|v| v.to_string()),
        (-1e3f64..1e3).prop_map(|v| format!("{v:e}")),
        "[a-z]{1,8}",
    ]
    .boxed()
}

/// A value for a key of `kind`: mostly of the right type, near the typical magnitude or at an
/// extreme (NaN, ±inf, 0, negative, 2^62, 1e308), sometimes of any type.
fn value_for(kind: Kind) -> BoxedStrategy<String> {
    let extreme_float = prop::sample::select(vec![
        "nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0.0", "-0.0", "-1.0",
    ])
    .prop_map(String::from);
    let extreme_int = prop::sample::select(vec![
        "0",
        "-1",
        "1",
        "9223372036854775807",
        "-9223372036854775808",
        "4611686018427387904",
        "100000",
    ])
    .prop_map(String::from);
    let typed: BoxedStrategy<String> = match kind {
        Float(t) => prop_oneof![
            3 => (0.2f64..3.0).prop_map(move |m| format!("{:e}", t * m)),
            1 => extreme_float,
        ]
        .boxed(),
        Int(t) => prop_oneof![
            3 => (0..=2 * t.max(1)).prop_map(|v| v.to_string()),
            1 => extreme_int,
        ]
        .boxed(),
        Bool => any::<bool>().prop_map(|b| b.to_string()).boxed(),
        Enum(list) => prop::sample::select(list)
            .prop_map(|v| format!("\"{v}\""))
            .boxed(),
        Pair(t) => (-3.0f64..3.0, -3.0f64..3.0, prop::bool::weighted(0.2))
            .prop_map(move |(a, b, nan)| {
                if nan {
                    format!("[{:e}, nan]", a * t)
                } else {
                    format!("[{:e}, {:e}]", a * t, b * t)
                }
            })
            .boxed(),
    };
    prop_oneof![4 => typed, 1 => any_value()].boxed()
}

/// One `key=value` override: a schema key with a value for it, or (rarely) a random key.
fn override_arg() -> BoxedStrategy<String> {
    prop_oneof![
        8 => prop::sample::select(KEYS)
            .prop_flat_map(|(k, kind)| value_for(kind).prop_map(move |v| format!("{k}={v}"))),
        1 => ("[a-z_]{1,6}(\\.[a-z0-9_]{1,6}){0,2}", any_value())
            .prop_map(|(k, v)| format!("{k}={v}")),
    ]
    .boxed()
}

/// A base case and 1–3 `--set key=value` overrides.
fn mutated() -> impl Strategy<Value = (usize, Vec<String>)> {
    (0..BASES.len(), prop::collection::vec(override_arg(), 1..4))
}

/// The largest run the fuzzer steps (cells × steps stay small: CI time).
const MAX_CELLS: usize = 6000;
const MAX_STEPS: u64 = 100;

/// The exit class `rockflow run` would give, from the library: 0, 2 or 3; a failure (class 1)
/// is returned as Err with its message. Runs at most MAX_STEPS steps of at most MAX_CELLS.
fn outcome(text: &str, set: &[String], out: &Path) -> Result<i32, String> {
    let file = Path::new("fuzz.toml");
    let mut case = match rockflow::scene::case_from_toml(text, file, set) {
        Ok(c) => c,
        Err(_) => return Ok(2),
    };
    let cells = case.domain.nx * case.domain.ny;
    if case.flux.windows == 0 {
        case.run.steps = case.run.steps.min(MAX_STEPS);
    }
    // Before the scene is built: rasterising fixed geometry (the solid fraction, sub-sampled,
    // and the distance field) over a valid grid of 10⁷ cells takes minutes, which is set-up
    // the product may spend but this test may not.
    if cells > MAX_CELLS || case.total_steps() > 3 * MAX_STEPS {
        return Ok(0);
    }
    let scene = match Scene::build(&case, file) {
        Ok(s) => s,
        Err(_) => return Ok(2),
    };
    let mut solver = match create_solver(&scene, BackendChoice::Cpu, case.run.precision) {
        Ok(s) => s,
        Err(e) if e.downcast_ref::<CaseError>().is_some() => return Ok(2),
        Err(e) => return Err(format!("creating the solver: {e:#}")),
    };
    let opts = RunOptions {
        out_dir: out.to_path_buf(),
        progress: false,
        ..Default::default()
    };
    match simulation::run(&case, &scene, solver.as_mut(), &opts) {
        Ok(s) => Ok(match s.status {
            Status::Completed => 0,
            Status::Unstable => 3,
            Status::Error => 1,
            // No signal is sent here: an interrupted run would be a fault of the harness.
            Status::Interrupted => 130,
        }),
        Err(e) => Err(format!("{e:#}")),
    }
}

#[test]
fn every_base_case_runs() {
    for (k, text) in BASES.iter().enumerate() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(outcome(text, &[], dir.path()), Ok(0), "base {k}");
        assert_eq!(non_finite_output(dir.path()), None, "base {k}");
    }
}

#[test]
fn mutated_cases_never_panic_and_write_only_finite_numbers() {
    use std::cell::RefCell;
    let (mut runner, seed) = seeded_runner(500);
    // Cases refused as bad input, completed after stepping, and unstable.
    let counts = RefCell::new([0usize; 4]);
    let result = runner.run(&mutated(), |(base, set)| {
        let dir = tempfile::tempdir().unwrap();
        let class = outcome(BASES[base], &set, dir.path());
        prop_assert!(
            matches!(class, Ok(0 | 2 | 3)),
            "base {base}, --set {set:?}: {class:?}"
        );
        let bad = non_finite_output(dir.path());
        prop_assert!(bad.is_none(), "base {base}, --set {set:?}: {bad:?}");
        let ran = dir.path().join("summary.json").is_file();
        let k = match class {
            Ok(2) => 0,
            Ok(3) => 2,
            _ if ran => 1,
            _ => 3,
        };
        counts.borrow_mut()[k] += 1;
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}\nreplay with ROCKFLOW_FUZZ_SEED={seed}");
    }
    let [refused, completed, unstable, not_run] = counts.into_inner();
    eprintln!(
        "fuzz: {refused} refused (exit 2), {completed} completed, {unstable} unstable (exit 3), \
         {not_run} valid but too large to step"
    );
    // The mutations must reach the solver, not only the parser.
    assert!(
        completed + unstable >= 100,
        "only {} runs stepped",
        completed + unstable
    );
}

/// The binary on the bases without [flux] windows (whose length the fuzzer cannot cap by
/// `--steps`); `--steps 30` comes last, so no mutation makes a run long.
#[test]
fn the_binary_exits_0_2_or_3() {
    let (mut runner, seed) = seeded_runner(24);
    let result = runner.run(&mutated(), |(base, set)| {
        let base = base % 4;
        let dir = tempfile::tempdir().unwrap();
        let case = dir.path().join("case.toml");
        std::fs::write(&case, BASES[base]).unwrap();
        let mut args: Vec<String> = vec![
            "run".into(),
            case.display().to_string(),
            "--out".into(),
            dir.path().join("out").display().to_string(),
            "--quiet".into(),
        ];
        for s in &set {
            args.push("--set".into());
            args.push(s.clone());
        }
        args.extend(["--steps".into(), "30".into()]);
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args(&args)
            .env("RUST_BACKTRACE", "1")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        prop_assert!(
            matches!(o.status.code(), Some(0 | 2 | 3)),
            "{args:?}: {:?}\n{err}",
            o.status
        );
        prop_assert!(!err.contains("panicked"), "{args:?}:\n{err}");
        let bad = non_finite_output(&dir.path().join("out"));
        prop_assert!(bad.is_none(), "{args:?}: {bad:?}");
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}\nreplay with ROCKFLOW_FUZZ_SEED={seed}");
    }
}

/// The environment variable that replays a fuzz run: every run prints its seed (and a failure
/// repeats it in its message); `ROCKFLOW_FUZZ_SEED=<that number>` generates the same cases in
/// the same order, hence the same failure and the same shrinking.
const SEED_VAR: &str = "ROCKFLOW_FUZZ_SEED";

/// The fuzz seed: `ROCKFLOW_FUZZ_SEED` where set, else a fresh one (std's per-process random
/// hasher keys); printed to the real stderr, so it shows also when libtest captures output.
fn fuzz_seed() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let seed = match std::env::var(SEED_VAR) {
        Ok(v) => v
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("{SEED_VAR}={v:?} is not an unsigned 64-bit integer")),
        Err(_) => std::collections::hash_map::RandomState::new()
            .build_hasher()
            .finish(),
    };
    let test = std::thread::current().name().unwrap_or("fuzz").to_string();
    use std::io::Write;
    let _ = writeln!(
        std::io::stderr().lock(),
        "{test}: fuzz seed {seed} (replay with {SEED_VAR}={seed})"
    );
    seed
}

/// A proptest runner of `cases` cases drawn from the ChaCha generator seeded by [`fuzz_seed`]
/// (proptest's own `PROPTEST_RNG_SEED` is overridden).
fn seeded_runner(cases: u32) -> (proptest::test_runner::TestRunner, u64) {
    use proptest::test_runner::{Config, RngAlgorithm, RngSeed, TestRunner};
    let seed = fuzz_seed();
    let config = Config {
        cases,
        failure_persistence: None,
        rng_algorithm: RngAlgorithm::ChaCha,
        rng_seed: RngSeed::Fixed(seed),
        ..Config::default()
    };
    (TestRunner::new(config), seed)
}
