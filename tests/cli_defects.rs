//! The defects found by probing the release binary as a new user (issue 12, item 4), each with
//! the test that keeps it fixed: a huge generated scene is refused before any allocation;
//! step counts use checked arithmetic; a closed stdout/stderr pipe never panics; `--out` is
//! checked before the run and I/O errors name their path once; a second sweep into a live
//! sweep's folder refuses and deletes nothing; stale outputs of an earlier run are removed (and
//! only those); results survive a JSON round trip bit for bit; bad input names the field and the
//! allowed values, with the input cut to 200 characters; `--steps` or `--set run.steps` on a
//! [flux] case is refused;
//! an initial velocity above the Mach limit is bad input; and the two warnings that cried wolf
//! are quiet.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

const BAD_INPUT: i32 = 2;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rockflow"));
    c.env("RUST_BACKTRACE", "1");
    c
}

fn rockflow(args: &[&str]) -> Output {
    bin().args(args).output().expect("the rockflow binary runs")
}

fn stderr_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn shipped(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
        .display()
        .to_string()
}

/// A tiny Newtonian channel, 20 steps: runs in milliseconds.
const TINY: &str = "[domain]\nnx = 8\nny = 10\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\
[fluid]\nviscosity = 0.1\nbody_force = [1e-6, 0.0]\n[run]\nsteps = 20\nbackend = \"cpu\"\n\
check_every = 10\nframes_every = 10\nfields_every = 10\n";

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Exit 2, every fragment in stderr, no panic.
fn assert_bad(what: &str, o: &Output, fragments: &[&str]) {
    let err = stderr_of(o);
    assert_eq!(o.status.code(), Some(BAD_INPUT), "{what}: stderr:\n{err}");
    for f in fragments {
        assert!(err.contains(f), "{what}: stderr lacks {f:?}:\n{err}");
    }
    assert!(!err.contains("panicked"), "{what} panicked:\n{err}");
}

#[test]
fn huge_generated_scene_is_refused_before_any_allocation() {
    // 32769 × 32768 cells (hundreds of GiB) aborted in the allocator before. Under an
    // 8 GB address-space limit an attempted allocation would abort (exit 134) instead of exit 2.
    let case = shipped("single_channel.toml");
    let o = Command::new("sh")
        .args([
            "-c",
            "ulimit -v 8000000; exec \"$@\"",
            "sh",
            env!("CARGO_BIN_EXE_rockflow"),
            "check",
            &case,
            "--set",
            "scene.width=32769",
            "--set",
            "scene.height=32768",
        ])
        .output()
        .unwrap();
    assert_bad(
        "scene 32769 × 32768",
        &o,
        &["scene.width", "scene.height", "GiB", "1073774592 cells"],
    );
    // Within the cell cap but beyond this machine's memory (1.5 · 10⁹ cells estimated 253 GiB):
    // refused by the memory estimate, again before the generator runs.
    let o = Command::new("sh")
        .args([
            "-c",
            "ulimit -v 8000000; exec \"$@\"",
            "sh",
            env!("CARGO_BIN_EXE_rockflow"),
            "check",
            &case,
            "--set",
            "scene.width=30000",
            "--set",
            "scene.height=35000",
        ])
        .output()
        .unwrap();
    assert_bad(
        "scene 30000 × 35000",
        &o,
        &["scene.width", "GiB", "available"],
    );
}

#[test]
fn flux_window_overflow_is_refused() {
    // warmup + window × windows = 4000 + 2^62 × 10 wrapped to a short run with PF NaN before.
    let o = rockflow(&[
        "check",
        &shipped("single_channel.toml"),
        "--set",
        "flux.window=4611686018427387904",
    ]);
    assert_bad(
        "flux.window = 2^62",
        &o,
        &["flux.window", "2^53", "beyond 2^64"],
    );
    let o = rockflow(&[
        "check",
        &shipped("single_channel.toml"),
        "--set",
        "flux.windows=10000000",
    ]);
    assert_bad("flux.windows = 1e7", &o, &["flux.windows", "1000000"]);
}

/// Runs with stdout and stderr connected to pipes whose read ends are already closed.
fn run_with_closed_pipes(args: &[&str]) -> std::process::ExitStatus {
    let mut child = bin()
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    child.wait().unwrap()
}

#[test]
fn a_closed_pipe_never_panics() {
    // `rockflow run CASE --quiet 2>&1 | head -1` exited 101 (a panic in eprintln!) before.
    let dir = tempfile::tempdir().unwrap();
    let case = write(dir.path(), "tiny.toml", TINY);
    let out = dir.path().join("out");
    let s = run_with_closed_pipes(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(s.code(), Some(0), "run into closed pipes: {s:?}");
    assert!(
        out.join("summary.json").is_file(),
        "the run still wrote its outputs"
    );
    // stdout (check prints there) and the bad-input path.
    assert_eq!(
        run_with_closed_pipes(&["check", case.to_str().unwrap()]).code(),
        Some(0)
    );
    let s = run_with_closed_pipes(&["check", case.to_str().unwrap(), "--set", "run.steps=-1"]);
    assert_eq!(s.code(), Some(BAD_INPUT));
    // The same through a shell pipe into head, as a user types it; fd 3 carries rockflow's
    // exit status past the pipe.
    let o = Command::new("sh")
        .args([
            "-c",
            "exec 3>&1; { \"$0\" run \"$1\" --out \"$2\" 2>&1; echo \"rc=$?\" >&3; } | head -c 1 >/dev/null",
            env!("CARGO_BIN_EXE_rockflow"),
            case.to_str().unwrap(),
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("rc=0"), "{o:?}");
}

#[test]
fn bad_out_is_refused_before_the_run_and_io_errors_name_their_path_once() {
    let dir = tempfile::tempdir().unwrap();
    let case = write(dir.path(), "tiny.toml", TINY);
    let file = write(dir.path(), "a_file", "keep me");
    let o = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        file.to_str().unwrap(),
    ]);
    assert_bad(
        "--out a regular file",
        &o,
        &["--out", "a_file", "regular file"],
    );
    let nested = file.join("sub");
    let o = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        nested.to_str().unwrap(),
    ]);
    assert_bad("--out below a regular file", &o, &["--out", "regular file"]);
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");

    // fields/ is a regular file: the write fails; the message names the path and the OS error
    // once each ("File exists (os error 17)" was repeated, once without a path).
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    write(&out, "fields", "not a folder");
    let o = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let error_line = err.lines().find(|l| l.starts_with("error:")).unwrap_or("");
    assert_eq!(error_line.matches("os error").count(), 1, "{err}");
    assert_eq!(error_line.matches("fields").count(), 1, "{err}");
}

#[test]
fn a_second_sweep_into_a_live_sweeps_folder_refuses_and_deletes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "base.toml",
        "[scene]\nkind = \"single_channel\"\nwidth = 48\nheight = 60\nparticle_diameter = 6\nphi_s = 0.25\n\
         [flux]\nwindows = 2\nwindow = 10\n",
    );
    let spec = write(
        dir.path(),
        "sweep.toml",
        "base = \"base.toml\"\n[axes]\nar = [2.0, 4.0]\n",
    );
    let out = dir.path().join("sweep-out");
    let marker = out.join("cases").join("ar=2.0").join("result.json");
    std::fs::create_dir_all(marker.parent().unwrap()).unwrap();
    std::fs::write(&marker, "results of the live sweep").unwrap();
    // This test process is a live sweep on this host.
    let me = rockflow::sweep::lock::LockInfo::current(None);
    std::fs::write(out.join("sweep.lock"), serde_json::to_string(&me).unwrap()).unwrap();
    let o = rockflow(&[
        "sweep",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_bad(
        "second sweep",
        &o,
        &[
            "sweep.lock",
            &format!("pid {}", std::process::id()),
            "still running",
        ],
    );
    assert_eq!(
        std::fs::read_to_string(&marker).unwrap(),
        "results of the live sweep",
        "nothing deleted"
    );
    assert!(out.join("sweep.lock").is_file(), "the live lock stays");
}

#[test]
fn stale_outputs_are_removed_and_unrelated_files_survive() {
    let dir = tempfile::tempdir().unwrap();
    let case = write(dir.path(), "tiny.toml", TINY);
    let out = dir.path().join("out");
    for sub in ["fields", "frames", "fields/keep", "elsewhere"] {
        std::fs::create_dir_all(out.join(sub)).unwrap();
    }
    // What a killed run of 500 steps left, none of which this 20-step run rewrites.
    let stale = [
        ".rockflow-Ab3xYz.tmp",
        "particles.csv.partial",
        "particles.csv",
        "fluxes.csv",
        "fields/step_00000500.vti",
        "fields/.rockflow-Qq1.tmp",
        "frames/velocity_00000500.png",
        "frames/yielded_00000500.png",
        "velocity.gif",
    ];
    let unrelated = [
        "my_animation.gif",
        "notes.txt",
        "step_00000500.vti",
        "fields/my_step_00000500.vti",
        "fields/step_1.vti",
        "fields/keep/step_00000500.vti",
        "frames/velocity_00000500.png.bak",
        "elsewhere/summary.json",
    ];
    for f in stale.iter().chain(&unrelated) {
        std::fs::write(out.join(f), format!("content of {f}")).unwrap();
    }
    // A link named like an output, to a file outside --out: neither is touched.
    let outside = write(dir.path(), "outside.vti", "outside");
    std::os::unix::fs::symlink(&outside, out.join("fields/step_00000600.vti")).unwrap();
    let o = rockflow(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_of(&o));
    for f in stale {
        assert!(!out.join(f).exists(), "stale {f} was not removed");
    }
    for f in unrelated {
        assert_eq!(
            std::fs::read_to_string(out.join(f)).unwrap(),
            format!("content of {f}"),
            "{f} was touched"
        );
    }
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "outside");
    assert!(out.join("fields/step_00000600.vti").is_symlink());
    // This run's own outputs are there.
    for f in [
        "summary.json",
        "fields/final.vti",
        "fields/step_00000020.vti",
        "frames/velocity_00000020.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
}

/// splitmix64: a reproducible stream of bit patterns.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[test]
fn results_survive_the_json_round_trip_bit_for_bit() {
    // A resumed sweep writes results.csv from result.json; with serde_json's default float
    // parser 3 values of a real sweep came back 1 ulp off. 20 000 finite f64 of every
    // magnitude must parse back to the same bits, and results.csv must be byte-identical.
    use rockflow::passing::{FluxStats, PassingResult};
    use rockflow::sweep::results::{to_csv, CaseResult, ResultRow};
    let mut s = 12;
    let mut bad = Vec::new();
    for _ in 0..20_000 {
        let x = f64::from_bits(splitmix(&mut s));
        if !x.is_finite() {
            continue;
        }
        let back: f64 = serde_json::from_str(&serde_json::to_string(&x).unwrap()).unwrap();
        if back.to_bits() != x.to_bits() {
            bad.push(x);
        }
    }
    assert!(
        bad.is_empty(),
        "{} values changed, e.g. {:?}",
        bad.len(),
        &bad[..bad.len().min(3)]
    );
    let mut v = || f64::from_bits(0x3FF0_0000_0000_0000 | (splitmix(&mut s) >> 12)) - 1.0;
    let r = CaseResult {
        index: 0,
        name: "ar=1.3".into(),
        case_hash: "h".into(),
        reference: "r".into(),
        hydraulic: "h".into(),
        open: "o".into(),
        axes: vec![("ar".into(), "1.3".into())],
        flux: FluxStats::default(),
        passing: PassingResult {
            pf: v(),
            pf_s: v(),
            pf_f: v(),
            phi_s_passed: v(),
            q_s: v() * 1e-3,
            q_f: v() * 1e-2,
            q_s0: v() * 1e-3,
            q_f0: v(),
            windows: 10,
            pf_window_std: v() * 1e-4,
            pf_s_window_std: v(),
            pf_f_window_std: v(),
            jammed: Some(false),
            phi_s_reached: v(),
            pf_hyd: Some(v()),
            pf_rel: Some(v()),
            ..Default::default()
        },
        seconds: 1.0,
    };
    let back: CaseResult =
        serde_json::from_str(&serde_json::to_string_pretty(&r).unwrap()).unwrap();
    let keys = vec!["ar".to_string()];
    assert_eq!(
        to_csv(&keys, &[ResultRow::from(&back)]),
        to_csv(&keys, &[ResultRow::from(&r)])
    );
}

#[test]
fn messages_name_the_field_and_the_allowed_values() {
    let dir = tempfile::tempdir().unwrap();
    let case = write(dir.path(), "tiny.toml", TINY);
    let c = case.to_str().unwrap();
    let o = rockflow(&["check", c, "--set", "boundary.y=1"]);
    assert_bad(
        "boundary.y = 1",
        &o,
        &["`boundary.y` = 1", "`periodic` or `wall`"],
    );
    let big = write(
        dir.path(),
        "big.toml",
        "[run]\nsteps = 18446744073709551616\n",
    );
    let o = rockflow(&["check", big.to_str().unwrap()]);
    assert_bad(
        "run.steps = 2^64",
        &o,
        &["`run.steps`", "9223372036854775807"],
    );
    let o = rockflow(&["check", c, "--set", "run.steps=18446744073709551616"]);
    assert_bad(
        "--set run.steps = 2^64",
        &o,
        &["run.steps", "9223372036854775807"],
    );
    let o = rockflow(&["check", c, "--set", "run.steps=9007199254740993"]);
    assert_bad(
        "run.steps = 2^53 + 1",
        &o,
        &["`run.steps`", "[0, 9007199254740992]"],
    );
    let o = rockflow(&["check", c, "--set", "obstacles.99999999999999999999.x=1"]);
    assert_bad(
        "--set obstacles.<huge>.x",
        &o,
        &[
            "obstacles",
            "99999999999999999999",
            "out of range",
            "allowed 0 to 0",
        ],
    );
    let particles = "[[particles]]\nx = 2.0\ny = 3.0\nradius = 1.0\n\
                     [[particles]]\nx = 5.0\ny = 6.0\nradius = 1.0\nfixed = 3\n";
    let p = write(dir.path(), "particles.toml", &format!("{TINY}{particles}"));
    let o = rockflow(&["check", p.to_str().unwrap()]);
    assert_bad(
        "particles[1].fixed = 3",
        &o,
        &["`particles[1].fixed` = 3", "boolean"],
    );
    let o = rockflow(&["run", c, "--steps", "-1"]);
    assert_bad("--steps -1", &o, &["--steps", "[0, 9007199254740992]"]);
    // A 2 MB string (in the file; an argument is limited to 128 kB) is cut to 200 characters
    // in the message, and so are a 2 MB line that does not parse and a 100 kB --set.
    let long = "a".repeat(2_000_000);
    for (what, text) in [
        ("2 MB string", format!("[fluid]\nviscosity = \"{long}\"\n")),
        ("2 MB bad line", format!("[fluid]\nviscosity = {long}\n")),
    ] {
        let f = write(dir.path(), "long.toml", &text);
        let o = rockflow(&["check", f.to_str().unwrap()]);
        assert_bad(what, &o, &["fluid.viscosity", "characters)"]);
        assert!(
            stderr_of(&o).len() < 2000,
            "{what}: {} bytes of stderr",
            stderr_of(&o).len()
        );
    }
    let set = format!("fluid.viscosity=\"{}\"", &long[..100_000]);
    let o = rockflow(&["check", c, "--set", &set]);
    assert_bad("100 kB --set", &o, &["fluid.viscosity", "characters)"]);
    assert!(
        stderr_of(&o).len() < 2000,
        "{} bytes of stderr",
        stderr_of(&o).len()
    );
}

#[test]
fn steps_on_a_flux_case_is_refused_and_check_reports_the_real_length() {
    let sc = shipped("single_channel.toml");
    let o = rockflow(&["run", &sc, "--steps", "10", "--out", "/nonexistent/never"]);
    assert_bad(
        "--steps on [flux]",
        &o,
        &["--steps", "flux.windows", "24000 steps"],
    );
    // The same through --set, on run and on check (before, run.steps was silently unused).
    for cmd in ["run", "check"] {
        let o = rockflow(
            &[
                cmd,
                &sc,
                "--set",
                "run.steps=10",
                "--out",
                "/nonexistent/never",
            ][..if cmd == "run" { 6 } else { 4 }],
        );
        assert_bad(
            &format!("{cmd} --set run.steps on [flux]"),
            &o,
            &["--set run.steps", "flux.windows", "24000 steps"],
        );
    }
    let o = rockflow(&["check", &sc]);
    assert_eq!(o.status.code(), Some(0));
    // 4 000 warm-up steps + 10 windows × 2 000.
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("24000 steps"),
        "{o:?}"
    );
}

#[test]
fn an_initial_velocity_above_the_mach_limit_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let case = write(dir.path(), "tiny.toml", TINY);
    let c = case.to_str().unwrap();
    // max_mach 0.5 · c_s = 0.2887 lattice.
    let o = rockflow(&["check", c, "--set", "initial.velocity=[0.29,0]"]);
    assert_bad(
        "initial.velocity 0.29",
        &o,
        &["initial.velocity", "2.886751e-1"],
    );
    let o = rockflow(&["check", c, "--set", "initial.velocity=[0.28,0]"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr_of(&o));
    let disc = "[[particles]]\nx = 4.0\ny = 5.0\nradius = 1.0\nvx = 0.3\n";
    let p = write(dir.path(), "disc.toml", &format!("{TINY}{disc}"));
    let o = rockflow(&["check", p.to_str().unwrap()]);
    assert_bad(
        "particles[0].vx 0.3",
        &o,
        &["particles[0].vx", "Mach limit"],
    );
}

#[test]
fn warnings_do_not_cry_wolf() {
    // porous_n4: the wall-to-wall bound is Mach 3.6, the run stays at Ma ≈ 0.02.
    let o = rockflow(&["check", &shipped("porous_n4.toml")]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(!err.contains("warning: estimated Mach"), "{err}");
    assert!(err.contains("upper bound"), "{err}");
    // A periodic box driven past a fixed rock: held by the rock, no "without bound".
    let dir = tempfile::tempdir().unwrap();
    let open_box = "[domain]\nnx = 40\nny = 40\n[fluid]\nbody_force = [1e-6, 0.0]\n";
    let rock = "[[particles]]\nx = 20.0\ny = 20.0\nradius = 6.0\nfixed = true\n";
    let with_rock = write(dir.path(), "rock.toml", &format!("{open_box}{rock}"));
    let err = stderr_of(&rockflow(&["check", with_rock.to_str().unwrap()]));
    assert!(!err.contains("without bound"), "{err}");
    // Without the rock the warning is right, and given.
    let bare = write(dir.path(), "bare.toml", open_box);
    let err = stderr_of(&rockflow(&["check", bare.to_str().unwrap()]));
    assert!(err.contains("without bound"), "{err}");
}
