//! Checkpoint and resume (issue 12, items 1 and 2), through the release binary on a small
//! coupled Bingham case: a 40 × 48 single channel (Gn = 266, φ_s = 0.46) with 31 moving discs carried
//! through a gap between two rocks, `[flux]` with the section and throat meters, 800 steps
//! after its no-rock reference. Guarantees:
//! - a run stopped at any step k (`--interrupt-at k`, the same path as SIGINT) and resumed
//!   with `--resume` writes every output file byte for byte as the uninterrupted run
//!   (final fields, frames, particles.csv, fluxes.csv, channels.csv, and summary.json apart
//!   from its timings), at 5 seeded random k;
//! - so does a run killed with SIGKILL after a checkpoint (the last checkpoint survives: it is
//!   written atomically; particles.csv is cut back to the checkpoint's step, so no row is lost
//!   or doubled);
//! - SIGINT and SIGTERM write a checkpoint and summary.json "interrupted" and exit 130 / 143;
//!   a second SIGINT ends the process at once and leaves a resumable folder;
//! - a checkpoint of another case, format version or precision and a damaged one are refused
//!   with exit 2 naming which, and change nothing; a missing one starts from step 0;
//! - a finished run deletes its checkpoint unless `run.keep_checkpoints`;
//! - an interrupted sweep marks its running case "interrupted" and the next sweep resumes it
//!   from its checkpoint, with the same outputs.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::files;
use common::RESUME_CASE as CASE;
const TOTAL: u64 = 800;
const BAD_INPUT: i32 = 2;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rockflow"));
    c.env("RUST_BACKTRACE", "1");
    c
}

/// `rockflow run CASE --out OUT --quiet ARGS…`.
fn run(out: &Path, args: &[&str]) -> Output {
    bin()
        .args(["run", case_file().to_str().unwrap(), "--out"])
        .arg(out)
        .arg("--quiet")
        .args(args)
        .output()
        .expect("the rockflow binary runs")
}

fn spawn(out: &Path, args: &[&str]) -> Child {
    bin()
        .args(["run", case_file().to_str().unwrap(), "--out"])
        .arg(out)
        .arg("--quiet")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the rockflow binary starts")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Shared by every test: a folder with the case file and the uninterrupted run's outputs.
fn shared_dir() -> &'static Path {
    static D: OnceLock<tempfile::TempDir> = OnceLock::new();
    D.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("case.toml"), CASE).unwrap();
        dir
    })
    .path()
}

fn case_file() -> PathBuf {
    shared_dir().join("case.toml")
}

/// The uninterrupted run (made once).
fn whole() -> PathBuf {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| {
        let out = shared_dir().join("whole");
        let o = run(&out, &[]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        out
    })
    .clone()
}

fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn summary(out: &Path) -> serde_json::Value {
    json(&out.join("summary.json"))
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// summary.json without what describes the process rather than the run: timings, traffic,
/// and the step a resumed run started from.
fn physics_of(v: &serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
    let m = v.as_object_mut().unwrap();
    for k in [
        "wall_seconds",
        "step_seconds",
        "mlups",
        "time_split",
        "transfer",
        "resumed_from",
        // Host peak memory and the meters' time vary from run to run.
        "memory_bytes",
        "meter_seconds",
    ] {
        m.remove(k);
    }
    v
}

/// The same files in both folders, byte for byte (summary.json: all but its timings).
fn assert_same_outputs(what: &str, a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(fa, fb, "{what}: the folders hold different files");
    for f in &fa {
        if f.file_name().unwrap() == "summary.json" {
            let (sa, sb) = (json(&a.join(f)), json(&b.join(f)));
            assert_eq!(physics_of(&sa), physics_of(&sb), "{what}: {}", f.display());
        } else {
            let (x, y) = (
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
            );
            assert!(x == y, "{what}: {} differs", f.display());
        }
    }
}

/// Interrupted at `k`: exit 130, status "interrupted" at step k, a checkpoint, and the csv
/// outputs not yet in place.
fn assert_interrupted_at(out: &Path, o: &Output, k: u64) {
    assert_eq!(o.status.code(), Some(130), "{}", stderr(o));
    let s = summary(out);
    assert_eq!(s["status"], "interrupted");
    assert_eq!(s["steps_done"], k);
    assert!(out.join("checkpoint.bin").is_file());
    assert!(!out.join("particles.csv").exists() && !out.join("fluxes.csv").exists());
}

fn resume_and_compare(what: &str, out: &Path, from: Option<u64>) {
    let o = run(out, &["--resume"]);
    assert_eq!(o.status.code(), Some(0), "{what}: {}", stderr(&o));
    let s = summary(out);
    assert_eq!(s["status"], "completed", "{what}");
    if let Some(k) = from {
        assert_eq!(s["resumed_from"], k, "{what}");
    }
    assert_same_outputs(what, &whole(), out);
}

/// Tangential springs of open contacts that involve a moving disc, in the checkpoint in `out`.
fn moving_springs(out: &Path) -> usize {
    let case = rockflow::scene::load_case(&case_file(), &[]).unwrap();
    common::open_springs_of_moving_discs(out, &case, "cpu", TOTAL)
}

#[test]
fn resume_is_bitwise_at_five_seeded_kill_points() {
    use rand_chacha::rand_core::{RngCore, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
    // The uninterrupted run moved discs across the section: the solid flux is part of what
    // must come back.
    let q_s = summary(&whole())["flux"]["q_s"].as_f64().unwrap();
    assert!(q_s > 0.0, "no disc crossed the section (q_s = {q_s})");
    // Four kill points in each quarter of steps 1..700, one in 700..800. A moving disc holds
    // a rock contact from about step 690 on (measured), so the last checkpoint carries an open
    // contact's tangential spring: with the springs dropped on resume (`Dem::restore` without
    // the history) this test fails at that point; kill points up to 672 did not catch it.
    let mut springs = 0;
    for i in 0..5 {
        let (lo, width) = if i < 4 { (1 + i * 175, 175) } else { (700, 99) };
        let k = lo + rng.next_u64() % width;
        eprintln!("kill point: step {k}");
        let d = scratch();
        let out = d.path().join("out");
        let o = run(&out, &["--interrupt-at", &k.to_string()]);
        assert_interrupted_at(&out, &o, k);
        springs += moving_springs(&out);
        resume_and_compare(&format!("interrupted at step {k}"), &out, Some(k));
        assert!(
            !out.join("checkpoint.bin").exists(),
            "a finished run deletes its checkpoint"
        );
    }
    assert!(
        springs > 0,
        "no kill point had an open contact of a moving disc"
    );
}

/// Waits until `out/checkpoint.bin` exists (the run is past its first checkpoint).
fn wait_for_checkpoint(child: &mut Child, out: &Path) {
    let t0 = Instant::now();
    while !out.join("checkpoint.bin").exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before its first checkpoint");
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no checkpoint after 120 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    let r = unsafe { libc::kill(child.id() as libc::pid_t, sig) };
    assert_eq!(r, 0, "kill failed");
}

#[test]
fn a_run_killed_after_a_checkpoint_resumes_bitwise() {
    let d = scratch();
    let out = d.path().join("out");
    // Checkpoints every 50 steps here (the uninterrupted run wrote every 100: the key changes
    // neither the case hash nor the results).
    let mut child = spawn(&out, &["--set", "run.checkpoint_every=50"]);
    wait_for_checkpoint(&mut child, &out);
    signal(&child, libc::SIGKILL);
    let status = child.wait().unwrap();
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(
        status.signal(),
        Some(libc::SIGKILL),
        "the run finished before the kill"
    );
    // What the killed process left: its last checkpoint, and no finished csv.
    assert!(out.join("checkpoint.bin").is_file());
    assert!(!out.join("fluxes.csv").exists());
    let o = run(&out, &["--resume", "--set", "run.checkpoint_every=50"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let from = summary(&out)["resumed_from"].as_u64().unwrap();
    assert!(
        from > 0 && from.is_multiple_of(50),
        "resumed from step {from}"
    );
    assert_same_outputs("killed with SIGKILL", &whole(), &out);
}

#[test]
fn sigint_and_sigterm_checkpoint_and_exit_with_128_plus_the_signal() {
    for (sig, code, name) in [
        (libc::SIGINT, 130, "SIGINT"),
        (libc::SIGTERM, 143, "SIGTERM"),
    ] {
        let d = scratch();
        let out = d.path().join("out");
        let mut child = spawn(&out, &["--set", "run.checkpoint_every=50"]);
        wait_for_checkpoint(&mut child, &out);
        signal(&child, sig);
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "{name}: {}", stderr(&o));
        let s = summary(&out);
        assert_eq!(s["status"], "interrupted", "{name}");
        let k = s["steps_done"].as_u64().unwrap();
        assert!(k > 0 && k < TOTAL, "{name}: stopped at step {k}");
        assert!(s["message"].as_str().unwrap().contains(name), "{s}");
        resume_and_compare(name, &out, Some(k));
    }
}

#[test]
fn a_second_sigint_ends_the_run_at_once_and_leaves_it_resumable() {
    let d = scratch();
    let out = d.path().join("out");
    let mut child = spawn(&out, &["--set", "run.checkpoint_every=50"]);
    wait_for_checkpoint(&mut child, &out);
    signal(&child, libc::SIGINT);
    signal(&child, libc::SIGINT);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    // Whichever came first (the immediate exit or the orderly one), the checkpoint on disk is
    // whole: it resumes to the uninterrupted outputs.
    resume_and_compare("two SIGINTs", &out, None);
}

#[test]
fn a_checkpoint_of_another_case_format_or_precision_is_refused() {
    let d = scratch();
    let out = d.path().join("out");
    let o = run(&out, &["--interrupt-at", "300"]);
    assert_interrupted_at(&out, &o, 300);
    let ck = out.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();
    let refused = |what: &str, args: &[&str], fragments: &[&str]| {
        let o = run(&out, args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(BAD_INPUT), "{what}: {err}");
        for f in fragments {
            assert!(err.contains(f), "{what}: stderr lacks {f:?}:\n{err}");
        }
        assert!(!err.contains("panicked"), "{what}: {err}");
    };
    refused(
        "another case",
        &["--resume", "--set", "dem.friction=0.4"],
        &["checkpoint.bin", "another case"],
    );
    refused(
        "another precision",
        &["--resume", "--set", "run.precision=\"f64\""],
        &["checkpoint.bin", "precision f32", "f64"],
    );
    let mut v1 = good.clone();
    v1[8..12].copy_from_slice(&1u32.to_le_bytes());
    std::fs::write(&ck, &v1).unwrap();
    refused(
        "format 1",
        &["--resume"],
        &["checkpoint.bin", "format version 1", "reads version 2"],
    );
    std::fs::write(&ck, &good[..good.len() / 2]).unwrap();
    refused(
        "cut in half",
        &["--resume"],
        &["checkpoint.bin", "truncated or damaged"],
    );
    std::fs::write(&ck, b"not a checkpoint").unwrap();
    refused(
        "foreign file",
        &["--resume"],
        &["not a rockflow checkpoint"],
    );
    let empty = d.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    // No checkpoint yet (a job requeued before its first one): from step 0, exit 0
    // (tests/resume_requeue.rs checks the outputs).
    let o = run(&empty, &["--resume"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("starting from step 0"),
        "{}",
        stderr(&o)
    );
    // The refusals changed nothing: the good checkpoint still resumes to the same outputs.
    assert!(out.join("particles.csv.partial").is_file());
    std::fs::write(&ck, &good).unwrap();
    resume_and_compare("after the refusals", &out, Some(300));
}

#[test]
fn a_finished_run_deletes_its_checkpoint_unless_kept() {
    assert!(!whole().join("checkpoint.bin").exists());
    let d = scratch();
    let out = d.path().join("out");
    let o = run(&out, &["--set", "run.keep_checkpoints=true"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let bytes = std::fs::read(out.join("checkpoint.bin")).expect("kept");
    assert_eq!(&bytes[..8], b"RFLOWCKP");
    // The last one, at step 800 = 8 × checkpoint_every: resuming from it only writes the end.
    let o = run(&out, &["--resume", "--set", "run.keep_checkpoints=true"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(summary(&out)["resumed_from"], TOTAL);
    // Kept by every run (the no-rock, hydraulic and open-channel references' too); apart from
    // them, the same outputs.
    std::fs::remove_file(out.join("checkpoint.bin")).expect("kept after the resume");
    std::fs::remove_file(out.join("reference/checkpoint.bin")).expect("the reference's kept");
    std::fs::remove_file(out.join("hydraulic/checkpoint.bin")).expect("the hydraulic one's kept");
    std::fs::remove_file(out.join("open/checkpoint.bin")).expect("the open channel's kept");
    assert_same_outputs("kept checkpoint", &whole(), &out);
}

#[test]
fn an_interrupted_sweep_marks_its_case_interrupted_and_resumes_it() {
    let d = scratch();
    std::fs::write(d.path().join("base.toml"), CASE).unwrap();
    std::fs::write(
        d.path().join("sweep.toml"),
        "base = \"base.toml\"\nset = [\"run.checkpoint_every=50\"]\n",
    )
    .unwrap();
    let out = d.path().join("sweep");
    let sweep = || {
        let mut c = bin();
        c.arg("sweep")
            .arg(d.path().join("sweep.toml"))
            .arg("--out")
            .arg(&out)
            .arg("--quiet");
        c
    };
    let case_dir = out.join("cases").join("base");
    let mut child = sweep()
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_checkpoint(&mut child, &case_dir);
    signal(&child, libc::SIGINT);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(csv.contains(",interrupted,"), "results.csv:\n{csv}");
    assert_eq!(json(&case_dir.join("error.json"))["status"], "interrupted");
    let k = summary(&case_dir)["steps_done"].as_u64().unwrap();
    assert!(!out.join("sweep.lock").exists(), "the lock is released");

    let o = sweep().output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(summary(&case_dir)["resumed_from"], k);
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert!(
        csv.contains(",ok,") && !csv.contains("interrupted"),
        "{csv}"
    );
    assert!(!case_dir.join("checkpoint.bin").exists());
    // The case's own outputs equal the uninterrupted `rockflow run` of the same case.
    for f in [
        "particles.csv",
        "fluxes.csv",
        "channels.csv",
        "fields/final.vti",
    ] {
        let (a, b) = (
            std::fs::read(whole().join(f)).unwrap(),
            std::fs::read(case_dir.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs after the sweep resumed");
    }
}
