//! Guarantees of the command line on bad input: every malformed case (unknown key, wrong
//! type, out-of-range value, τ too close to 1/2, obstacles outside the domain or inverted,
//! illegal relaxation rates, oversized grids, Taylor–Green with walls, unparsable `--set`,
//! missing file; particles that overlap at start, lie outside the domain or cross a wall,
//! non-positive radius or density, DEM and coupling settings out of range) makes both `rockflow check` and `rockflow run` exit with code 2 and a
//! one-line diagnosis on stderr that names the case file, the offending field and the allowed
//! range or the reason, never a panic or a backtrace. Bad input writes nothing: `run` creates
//! no output directory, and files a previous run left in `--out` stay byte-identical. Every
//! shipped case in `cases/` passes `rockflow check`. A disc below 2 cells of radius is a
//! warning, not an error. A grid larger than the GPU adapter's storage-buffer limit is bad input
//! for `--backend gpu`; that test needs an adapter, fails without one under `CI` or
//! `ROCKFLOW_REQUIRE_GPU=1`, and elsewhere writes `SKIPPED` to the uncaptured stderr.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;

/// The exit code for bad input (see `src/main.rs`).
const BAD_INPUT: i32 = 2;

/// Runs the built binary with a backtrace requested, so that a panic would be visible.
fn rockflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("the rockflow binary runs")
}

fn stderr_of(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A malformed case: its text, extra `--set` arguments, and what stderr must contain.
struct Bad {
    name: &'static str,
    toml: &'static str,
    set: &'static [&'static str],
    /// The offending field as the message names it.
    field: &'static str,
    /// Fragments of the allowed range or reason.
    reason: &'static [&'static str],
}

/// Writes `text` as `case.toml` in `dir`.
fn write_case(dir: &Path, text: &str) -> PathBuf {
    let path = dir.join("case.toml");
    std::fs::write(&path, text).expect("write the case file");
    path
}

/// Asserts the common contract of a bad-input failure.
fn assert_bad_input(what: &str, out: &Output, must_contain: &[&str]) {
    let err = stderr_of(out);
    assert_eq!(
        out.status.code(),
        Some(BAD_INPUT),
        "{what}: expected exit code {BAD_INPUT}, got {:?}; stderr:\n{err}",
        out.status.code()
    );
    for s in must_contain {
        assert!(
            err.contains(s),
            "{what}: stderr lacks {s:?}; stderr:\n{err}"
        );
    }
    assert!(
        err.contains("error:"),
        "{what}: stderr lacks `error:`:\n{err}"
    );
    assert!(
        !err.contains("panicked"),
        "{what}: the binary panicked:\n{err}"
    );
    assert!(
        !err.contains("stack backtrace"),
        "{what}: stderr has a backtrace:\n{err}"
    );
}

/// Runs `check` and `run` on `case` with `set`, asserting both fail as bad input naming
/// everything in `must_contain`, and that `run` wrote nothing.
fn assert_rejected(what: &str, case: &Path, set: &[&str], must_contain: &[&str]) {
    let dir = case.parent().expect("the case has a directory");
    let case_arg = case.to_str().expect("UTF-8 temp path");
    let out_dir = dir.join("out");
    let out_arg = out_dir.to_str().expect("UTF-8 temp path");
    let mut sets = Vec::new();
    for s in set {
        sets.extend(["--set", *s]);
    }

    let mut check = vec!["check", case_arg];
    check.extend(&sets);
    assert_bad_input(&format!("{what} (check)"), &rockflow(&check), must_contain);

    let mut run = vec![
        "run",
        case_arg,
        "--out",
        out_arg,
        "--backend",
        "cpu",
        "--quiet",
    ];
    run.extend(&sets);
    assert_bad_input(&format!("{what} (run)"), &rockflow(&run), must_contain);
    assert!(
        !out_dir.exists(),
        "{what}: `run` on bad input created {}",
        out_dir.display()
    );
}

/// The malformed cases whose diagnosis names the case file.
fn bad_cases() -> Vec<Bad> {
    vec![
        Bad {
            name: "flux section outside the domain",
            toml: "[flux]\nwindows = 2\nsection = 500.0\n",
            set: &[],
            field: "flux.section",
            reason: &["inside the domain", "[0, 64)"],
        },
        Bad {
            name: "flux window of zero steps",
            toml: "[flux]\nwindows = 2\nwindow = 0\n",
            set: &[],
            field: "flux.window",
            reason: &["≥ 1"],
        },
        Bad {
            name: "generated scene: phi_s out of range",
            toml: "[scene]\nkind = \"single_channel\"\nphi_s = 0.9\n",
            set: &[],
            field: "scene.phi_s",
            reason: &["0.9", "[0, 0.6]"],
        },
        Bad {
            name: "generated scene: negative gap ratio",
            toml: "[scene]\nkind = \"single_channel\"\n",
            set: &["scene.ar=-1"],
            field: "scene.ar",
            reason: &["> 0"],
        },
        Bad {
            name: "porous scene: too many narrow channels",
            toml: "[scene]\nkind = \"porous\"\nwidth = 400\nheight = 300\nnarrow_channels = 30\n",
            set: &[],
            field: "scene.narrow_channels",
            reason: &["30", "0..=18"],
        },
        Bad {
            name: "generated scene in SI units",
            toml: "[domain]\nunits = \"si\"\ndx = 1e-3\ndt = 1e-3\n[scene]\nkind = \"single_channel\"\n",
            set: &[],
            field: "domain.units",
            reason: &["lattice units"],
        },
        Bad {
            name: "unknown key",
            toml: "[fluid]\nviscosty = 0.1\n",
            set: &[],
            field: "viscosty",
            reason: &["unknown field", "fluid", "expected one of", "`viscosity`"],
        },
        Bad {
            name: "wrong type",
            toml: "[domain]\nnx = \"big\"\n",
            set: &[],
            field: "domain.nx",
            reason: &["invalid type", "\"big\"", "expected"],
        },
        Bad {
            name: "negative viscosity",
            toml: "[fluid]\nviscosity = -0.1\n",
            set: &[],
            field: "fluid.viscosity",
            reason: &["-0.1", "must be a finite number > 0"],
        },
        Bad {
            name: "zero-sized grid",
            toml: "[domain]\nnx = 0\nny = 8\n",
            set: &[],
            field: "domain.nx",
            reason: &["must be ≥ 1"],
        },
        Bad {
            name: "tau too close to 1/2",
            toml: "[domain]\nunits = \"lattice\"\n[fluid]\nviscosity = 1e-5\n",
            set: &[],
            field: "fluid.viscosity",
            reason: &["too close to 1/2", "τ = 0.50003", "need ν ≥"],
        },
        Bad {
            name: "circle outside the domain",
            toml: "[domain]\nnx = 32\nny = 32\n\n[[obstacles]]\nshape = \"circle\"\n\
                   x = 40.0\ny = 10.0\nradius = 3.0\n",
            set: &[],
            field: "obstacles[0].x",
            reason: &["outside the domain", "[0, 32]"],
        },
        Bad {
            name: "rectangle with x1 <= x0",
            toml: "[domain]\nnx = 32\nny = 32\n\n[[obstacles]]\nshape = \"rectangle\"\n\
                   x0 = 10.0\ny0 = 2.0\nx1 = 6.0\ny1 = 8.0\n",
            set: &[],
            field: "obstacles[0].x1",
            reason: &["must be > x0 = 10"],
        },
        Bad {
            name: "relaxation rate s_q = 2.5",
            toml: "[fluid]\ns_q = 2.5\n",
            set: &[],
            field: "fluid.s_q",
            reason: &["2.5", "(0, 2)"],
        },
        Bad {
            name: "grid too large",
            toml: "[domain]\nnx = 100000\nny = 100000\n",
            set: &[],
            field: "domain.nx × domain.ny",
            reason: &["grid too large", "10000000000", "1073741824"],
        },
        Bad {
            name: "taylor_green with walls",
            toml: "[boundary]\ny = \"wall\"\n\n[initial]\nkind = \"taylor_green\"\n\
                   amplitude = 0.01\n",
            set: &[],
            field: "initial.kind",
            reason: &["taylor_green", "periodic"],
        },
        Bad {
            name: "TOML syntax error",
            toml: "[fluid\nviscosity = 0.1\n",
            set: &[],
            field: "fluid",
            reason: &["line 1", "unclosed table"],
        },
        Bad {
            name: "out-of-range value given by --set",
            toml: "[domain]\nnx = 8\nny = 8\n",
            set: &["fluid.viscosity=-1"],
            field: "fluid.viscosity",
            reason: &["must be a finite number > 0"],
        },
        Bad {
            name: "wrong type given by --set",
            toml: "[domain]\nnx = 8\nny = 8\n",
            set: &["run.steps=many"],
            field: "run.steps",
            reason: &["invalid type", "\"many\""],
        },
        Bad {
            name: "particles overlapping at start",
            toml: "[domain]\nnx = 32\nny = 32\n\n\
                   [[particles]]\nx = 10.0\ny = 16.0\nradius = 4.0\n\n\
                   [[particles]]\nx = 15.0\ny = 16.0\nradius = 4.0\n",
            set: &[],
            field: "particles[1]",
            reason: &["overlaps particles[0]", "by 3.000 lu", "at start"],
        },
        Bad {
            name: "particles overlapping across a periodic side",
            toml: "[domain]\nnx = 32\nny = 32\n\n\
                   [[particles]]\nx = 2.0\ny = 16.0\nradius = 3.0\n\n\
                   [[particles]]\nx = 30.0\ny = 16.0\nradius = 3.0\n",
            set: &[],
            field: "particles[1]",
            reason: &["overlaps particles[0]", "by 2.000 lu"],
        },
        Bad {
            name: "particle outside the domain",
            toml: "[domain]\nnx = 32\nny = 32\n\n\
                   [[particles]]\nx = 40.0\ny = 16.0\nradius = 3.0\n",
            set: &[],
            field: "particles[0].x",
            reason: &["40", "outside the domain", "[0, 32]"],
        },
        Bad {
            name: "rock layout of a porous scene",
            toml: "[scene]\nkind = \"porous\"\nrock_layout = \"centred_on_walls\"\n",
            set: &[],
            field: "scene.rock_layout",
            reason: &["only the single channel", "touching_walls"],
        },
        Bad {
            name: "unknown rock layout",
            toml: "[scene]\nkind = \"single_channel\"\nrock_layout = \"inside\"\n",
            set: &[],
            field: "scene.rock_layout",
            reason: &["inside", "touching_walls", "centred_on_walls"],
        },
        Bad {
            name: "disc crossing a wall",
            toml: "[domain]\nnx = 32\nny = 32\n\n[boundary]\ny = \"wall\"\n\n\
                   [[particles]]\nx = 16.0\ny = 2.0\nradius = 4.0\n",
            set: &[],
            field: "particles[0].y",
            reason: &["crosses a wall", "radius 4", "[4, 28]"],
        },
        Bad {
            name: "disc crossing a wall, SI units",
            toml: "[domain]\nunits = \"si\"\nnx = 32\nny = 32\ndx = 1e-3\ndt = 1e-3\n\n\
                   [boundary]\ny = \"wall\"\n\n\
                   [fluid]\ndensity = 1000.0\nviscosity = 1e-4\n\n\
                   [[particles]]\nx = 0.016\ny = 0.002\nradius = 0.004\ndensity = 2500.0\n",
            set: &[],
            field: "particles[0].y",
            reason: &["crosses a wall", "[0.004, 0.028] m"],
        },
        Bad {
            name: "zero particle radius",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 0.0\n",
            set: &[],
            field: "particles[0].radius",
            reason: &["must be a finite number > 0"],
        },
        Bad {
            name: "negative particle radius given by --set",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\n",
            set: &["particles.0.radius=-2"],
            field: "particles[0].radius",
            reason: &["-2", "must be a finite number > 0"],
        },
        Bad {
            name: "zero density of a moving disc",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\ndensity = 0.0\n",
            set: &[],
            field: "particles[0].density",
            reason: &["must be a finite number > 0"],
        },
        Bad {
            name: "negative density of a moving disc",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\ndensity = -1.5\n",
            set: &[],
            field: "particles[0].density",
            reason: &["-1.5", "must be a finite number > 0"],
        },
        Bad {
            name: "particle without a radius",
            toml: "[domain]\nnx = 16\nny = 16\n\n[[particles]]\nx = 8.0\ny = 8.0\n",
            set: &[],
            field: "particles",
            reason: &["missing field `radius`"],
        },
        Bad {
            name: "dem.substeps = 0",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\n\n[dem]\nsubsteps = 0\n",
            set: &[],
            field: "dem.substeps",
            reason: &["must lie in [1, 1000]"],
        },
        Bad {
            name: "dem.damping_normal = 1.0",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\n\n\
                   [dem]\ndamping_normal = 1.0\n",
            set: &[],
            field: "dem.damping_normal",
            reason: &["critical damping", "[0, 1)"],
        },
        Bad {
            name: "coupling.samples = 0",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\n\n\
                   [coupling]\nsamples = 0\n",
            set: &[],
            field: "coupling.samples",
            reason: &["must lie in [1, 16]"],
        },
        Bad {
            // Without particles too: a circle obstacle's ε is sub-sampled samples² times per
            // cell, and a huge value hung the scene build (found by tests/fuzz_cases.rs).
            name: "coupling.samples = 100000 with an obstacle and no particles",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[obstacles]]\nshape = \"circle\"\nx = 8.0\ny = 8.0\nradius = 3.0\n\n\
                   [coupling]\nsamples = 100000\n",
            set: &[],
            field: "coupling.samples",
            reason: &["must lie in [1, 16]"],
        },
        Bad {
            name: "unknown solid_fraction method",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[particles]]\nx = 8.0\ny = 8.0\nradius = 3.0\n\n\
                   [coupling]\nsolid_fraction = \"cubic\"\n",
            set: &[],
            field: "coupling.solid_fraction",
            reason: &["unknown variant `cubic`", "`linear`", "`sampled`"],
        },
        Bad {
            name: "unknown obstacle coupling",
            toml: "[domain]\nnx = 16\nny = 16\n\n\
                   [[obstacles]]\nshape = \"circle\"\nx = 8.0\ny = 8.0\nradius = 3.0\n\n\
                   [coupling]\nobstacles = \"porous\"\n",
            set: &[],
            field: "coupling.obstacles",
            reason: &["unknown variant `porous`", "`bounce_back`", "`immersed`"],
        },
    ]
}

#[test]
fn malformed_cases_exit_2_naming_file_field_and_reason() {
    for bad in bad_cases() {
        let dir = tempfile::tempdir().expect("temp dir");
        let case = write_case(dir.path(), bad.toml);
        let file = case.display().to_string();
        let mut must = vec![file.as_str(), bad.field];
        must.extend(bad.reason);
        assert_rejected(bad.name, &case, bad.set, &must);
    }
}

#[test]
fn missing_case_file_exits_2_naming_the_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = dir.path().join("no_such_case.toml");
    let file = case.display().to_string();
    assert_rejected(
        "missing case file",
        &case,
        &[],
        &[file.as_str(), "cannot read", "No such file"],
    );
}

/// `--set` arguments that cannot be applied: the message quotes the argument and the reason.
/// It does not name the case file (see `bad_set_names_the_case_file`).
#[test]
fn bad_set_exits_2_naming_the_argument_and_reason() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = write_case(
        dir.path(),
        "[domain]\nnx = 8\nny = 8\n\n[fluid]\nviscosity = 0.1\n",
    );
    for (arg, reason) in [
        (
            "fluid..viscosity=1",
            "empty component in key path `fluid..viscosity`",
        ),
        ("fluid.viscosity", "expected key=value"),
        ("fluid.viscosity.x=1", "inside a plain value"),
    ] {
        assert_rejected(
            &format!("--set {arg}"),
            &case,
            &[arg],
            &[&format!("--set {arg}"), reason],
        );
    }
}

/// Every case error names the file, `--set` errors included (they used not to).
#[test]
fn bad_set_names_the_case_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = write_case(dir.path(), "[domain]\nnx = 8\nny = 8\n");
    let file = case.display().to_string();
    assert_rejected(
        "--set fluid..viscosity=1",
        &case,
        &["fluid..viscosity=1"],
        &[file.as_str(), "fluid..viscosity"],
    );
}

/// Every file under `dir`, relative path → contents.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, files: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for entry in std::fs::read_dir(dir).expect("read output dir") {
            let path = entry.expect("dir entry").path();
            if path.is_dir() {
                walk(root, &path, files);
            } else {
                let rel = path.strip_prefix(root).expect("under root").to_path_buf();
                files.insert(rel, std::fs::read(&path).expect("read output file"));
            }
        }
    }
    let mut files = BTreeMap::new();
    walk(dir, dir, &mut files);
    files
}

#[test]
fn bad_input_leaves_existing_outputs_untouched() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out_dir = dir.path().join("out");
    let out_arg = out_dir.to_str().expect("UTF-8 temp path");
    // Bingham, so that yielded frames are written too.
    let good = dir.path().join("good.toml");
    std::fs::write(
        &good,
        "[domain]\nnx = 8\nny = 8\n\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\n\
         [fluid]\nviscosity = 0.1\nyield_stress = 1e-6\nbody_force = [1e-5, 0.0]\n\n\
         [run]\nsteps = 20\nfields_every = 10\nframes_every = 10\ncheck_every = 5\n",
    )
    .expect("write the good case");
    let ok = rockflow(&[
        "run",
        good.to_str().expect("UTF-8 temp path"),
        "--out",
        out_arg,
        "--backend",
        "cpu",
        "--quiet",
    ]);
    assert_eq!(
        ok.status.code(),
        Some(0),
        "the tiny valid case failed:\n{}",
        stderr_of(&ok)
    );
    let before = snapshot(&out_dir);
    for expected in [
        "summary.json",
        "fields/final.vti",
        "fields/step_00000010.vti",
        "frames/velocity_00000020.png",
        "frames/yielded_00000020.png",
    ] {
        assert!(
            before.contains_key(Path::new(expected)),
            "the valid run did not write {expected}; it wrote {:?}",
            before.keys().collect::<Vec<_>>()
        );
    }
    let summary = String::from_utf8_lossy(&before[Path::new("summary.json")]).into_owned();
    assert!(summary.contains("\"completed\""), "summary.json: {summary}");

    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[domain]\nnx = 8\nny = 8\n\n[fluid]\nviscosity = -0.1\n",
    )
    .expect("write the bad case");
    let missing = dir.path().join("missing.toml");
    let runs: [(&str, &Path, &[&str]); 3] = [
        ("negative viscosity", &bad, &[]),
        ("bad --set", &good, &["--set", "fluid..viscosity=1"]),
        ("missing case file", &missing, &[]),
    ];
    for (what, case, extra) in runs {
        let mut args = vec![
            "run",
            case.to_str().expect("UTF-8 temp path"),
            "--out",
            out_arg,
            "--backend",
            "cpu",
            "--quiet",
        ];
        args.extend(extra);
        assert_bad_input(what, &rockflow(&args), &[]);
        let after = snapshot(&out_dir);
        assert_eq!(
            before.keys().collect::<Vec<_>>(),
            after.keys().collect::<Vec<_>>(),
            "{what}: the set of output files changed"
        );
        for (path, bytes) in &before {
            assert!(after[path] == *bytes, "{what}: {} changed", path.display());
        }
    }
}

#[test]
fn shipped_cases_pass_check() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases");
    let mut cases: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("read cases/")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    cases.sort();
    assert!(!cases.is_empty(), "no cases in {}", dir.display());
    for case in &cases {
        let out = rockflow(&["check", case.to_str().expect("UTF-8 path")]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(
            out.status.code(),
            Some(0),
            "check {} failed:\n{}",
            case.display(),
            stderr_of(&out)
        );
        assert!(
            stdout.contains(": ok,"),
            "check {}: stdout {stdout:?}",
            case.display()
        );
    }
}

/// A grid whose distribution buffers exceed the adapter's storage-buffer limit is bad input
/// for the GPU backend: exit code 2, naming the file, the grid and the device limit, before
/// any output is written. Sized from the adapter's own limit (128 MiB on lavapipe).
#[test]
fn grid_too_large_for_the_gpu_exits_2() {
    if !common::gpu_available() {
        return;
    }
    let adapter = rockflow::gpu::context::best_adapter(true).expect("an adapter");
    let limit = adapter.limits().max_storage_buffer_binding_size;
    // Three populations per buffer, f32: 12 bytes per cell per buffer.
    let n = ((limit as f64 / 12.0).sqrt() as usize) + 2;
    let dir = tempfile::tempdir().expect("temp dir");
    let case = write_case(
        dir.path(),
        &format!("[domain]\nnx = {n}\nny = {n}\n[run]\nsteps = 1\n"),
    );
    let out_dir = dir.path().join("out");
    let out = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--backend",
        "gpu",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let file = case.display().to_string();
    assert_bad_input(
        "grid too large for the GPU",
        &out,
        &[&file, "domain.nx × domain.ny", "grid too large"],
    );
    assert!(!out_dir.exists(), "nothing may be written");
}

/// A disc under 2 cells of radius is accepted (exit 0) with a warning naming its radius.
#[test]
fn small_particle_radius_is_a_warning() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = write_case(
        dir.path(),
        "[domain]\nnx = 16\nny = 16\n\n\
         [[particles]]\nx = 8.0\ny = 8.0\nradius = 1.5\n\n[run]\nsteps = 1\n",
    );
    let out = rockflow(&["check", case.to_str().expect("UTF-8 temp path")]);
    let err = stderr_of(&out);
    assert_eq!(
        out.status.code(),
        Some(0),
        "check of a small disc failed:\n{err}"
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(": ok,"),
        "check: stdout {:?}",
        String::from_utf8_lossy(&out.stdout)
    );
    let warning = err
        .lines()
        .find(|l| l.starts_with("warning:") && l.contains("particles[0].radius"))
        .unwrap_or_else(|| panic!("no warning naming particles[0].radius:\n{err}"));
    assert!(
        warning.contains("1.50 cells") && warning.contains("unresolved"),
        "warning: {warning}"
    );
    assert!(!err.contains("error:"), "check printed an error:\n{err}");
}

/// Fixed rocks may touch each other and need no density; moving discs may not overlap them.
#[test]
fn fixed_rocks_may_overlap_and_need_no_density() {
    let dir = tempfile::tempdir().expect("temp dir");
    let rocks = "[domain]\nnx = 32\nny = 32\n\n\
                 [[particles]]\nx = 10.0\ny = 16.0\nradius = 4.0\nfixed = true\ndensity = 0.0\n\n\
                 [[particles]]\nx = 15.0\ny = 16.0\nradius = 4.0\nfixed = true\n";
    let case = write_case(dir.path(), rocks);
    let out = rockflow(&["check", case.to_str().expect("UTF-8 temp path")]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "two overlapping fixed rocks were refused:\n{}",
        stderr_of(&out)
    );
    let file = case.display().to_string();
    assert_rejected(
        "a moving disc overlapping a fixed rock",
        &case,
        &["particles.1.fixed=false"],
        &[&file, "particles[1]", "overlaps particles[0]"],
    );
}

/// A periodic side not longer than twice the largest contact distance makes the nearest image
/// ambiguous: refused by validation (it used to pass `check` and panic in `Dem::new`).
#[test]
fn disc_too_large_for_a_periodic_side_exits_2() {
    let dir = tempfile::tempdir().expect("temp dir");
    let case = write_case(
        dir.path(),
        "[domain]\nnx = 16\nny = 16\n\n\
         [[particles]]\nx = 8.0\ny = 8.0\nradius = 5.0\n\n[run]\nsteps = 1\n",
    );
    let file = case.display().to_string();
    assert_rejected(
        "disc too large for a periodic side",
        &case,
        &[],
        &[&file, "domain.nx", "periodic side"],
    );
}
