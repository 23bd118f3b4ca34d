//! `--resume` is requeue-safe and a run's folder is its own (issue 23, items 3 and 4), through
//! the release binary on a small settling case (24 × 60 cells, one disc, 300 steps):
//! - with no checkpoint yet, `--resume` starts from step 0 with a note, exits 0 and writes
//!   the same files, byte for byte, as a run without it (summary.json apart from timings);
//! - it refuses (exit 2, naming summary.json and "another case") a folder holding another
//!   case's outputs, and changes nothing there; a folder of the same finished case reruns;
//! - a checkpoint with one flipped bit in its body is refused as damaged (exit 2);
//! - `run` into a folder held by a live sweep (`sweep.lock` of a running process) exits 2
//!   naming the lock, and writes nothing there.

mod common;

use std::path::Path;
use std::process::{Command, Output};

const CASE: &str = "[domain]\nnx = 24\nny = 60\n[boundary]\nx = \"wall\"\ny = \"wall\"\n\
[fluid]\nviscosity = 0.1\n[[particles]]\nx = 12.0\ny = 40.0\nradius = 4.0\ndensity = 1.5\n\
[dem]\ngravity = [0.0, -2e-5]\n[run]\nsteps = 300\nparticles_every = 20\nfields_every = 100\n\
checkpoint_every = 100\n";

fn run(case: &Path, out: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("run")
        .arg(case)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(args)
        .output()
        .expect("the rockflow binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every file under `dir` with its bytes; summary.json without the fields that describe the
/// process rather than the physics (timings, memory, the resumed-from step).
fn contents(dir: &Path) -> Vec<(std::path::PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for rel in common::files(dir) {
        let mut bytes = std::fs::read(dir.join(&rel)).unwrap();
        if rel.ends_with("summary.json") {
            let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
            let process = [
                "wall_seconds",
                "step_seconds",
                "mlups",
                "time_split",
                "memory_bytes",
            ];
            for key in process.into_iter().chain(["resumed_from"]) {
                v.as_object_mut().unwrap().remove(key);
            }
            bytes = v.to_string().into_bytes();
        }
        out.push((rel, bytes));
    }
    out
}

/// Asserts two folders hold the same files with the same contents, naming the first that
/// differs.
fn assert_same(a: &Path, b: &Path, what: &str) {
    let (ca, cb) = (contents(a), contents(b));
    let names =
        |c: &[(std::path::PathBuf, Vec<u8>)]| c.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&ca), names(&cb), "{what}: other files");
    for ((name, x), (_, y)) in ca.iter().zip(&cb) {
        assert!(x == y, "{what}: {} differs", name.display());
    }
}

fn copy_dir(from: &Path, to: &Path) {
    for rel in common::files(from) {
        let dst = to.join(&rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::copy(from.join(&rel), dst).unwrap();
    }
}

fn case_in(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn resume_without_a_checkpoint_starts_from_step_0_and_refuses_another_cases_folder() {
    let d = tempfile::tempdir().unwrap();
    let case = case_in(d.path(), "case.toml", CASE);
    let plain = d.path().join("plain");
    let o = run(&case, &plain, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));

    // Requeued before any checkpoint: an empty folder and a folder not yet made.
    for name in ["requeued_empty", "requeued_new"] {
        let out = d.path().join(name);
        if name == "requeued_empty" {
            std::fs::create_dir(&out).unwrap();
        }
        let o = run(&case, &out, &["--resume"]);
        assert_eq!(o.status.code(), Some(0), "{name}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("starting from step 0"),
            "{}",
            stderr(&o)
        );
        assert_same(&out, &plain, name);
    }

    // The same finished case: it runs again, to the same outputs.
    let o = run(&case, &plain, &["--resume"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = d.path().join("before");
    copy_dir(&plain, &before);

    // Another case (another disc density) into that folder: refused, nothing changed.
    let other = case_in(
        d.path(),
        "other.toml",
        &CASE.replace("density = 1.5", "density = 1.6"),
    );
    let o = run(&other, &plain, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    for f in ["summary.json", "another case"] {
        assert!(stderr(&o).contains(f), "lacks {f:?}: {}", stderr(&o));
    }
    assert_same(&plain, &before, "a refusal must change nothing");
}

#[test]
fn a_checkpoint_with_a_flipped_bit_is_refused_as_damaged() {
    let d = tempfile::tempdir().unwrap();
    let case = case_in(d.path(), "case.toml", CASE);
    let out = d.path().join("out");
    let o = run(&case, &out, &["--interrupt-at", "200"]);
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let ck = out.join("checkpoint.bin");
    let good = std::fs::read(&ck).unwrap();
    // One bit in the body (past magic, version and checksum): a population or a disc value.
    let mut flipped = good.clone();
    let at = 20 + (good.len() - 20) * 2 / 3;
    flipped[at] ^= 0x10;
    std::fs::write(&ck, &flipped).unwrap();
    let o = run(&case, &out, &["--resume"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("damaged"), "{}", stderr(&o));
    // The intact checkpoint still resumes.
    std::fs::write(&ck, &good).unwrap();
    let o = run(&case, &out, &["--resume"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

#[test]
fn run_into_a_live_sweeps_folder_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let case = case_in(d.path(), "case.toml", CASE);
    let out = d.path().join("sweep");
    std::fs::create_dir(&out).unwrap();
    // This test process stands for the running sweep.
    let me = rockflow::sweep::lock::LockInfo::current(None);
    std::fs::write(out.join("sweep.lock"), serde_json::to_string(&me).unwrap()).unwrap();
    let o = run(&case, &out, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("sweep.lock"), "{}", stderr(&o));
    assert_eq!(
        common::files(&out),
        vec![std::path::PathBuf::from("sweep.lock")]
    );
    // A stale lock (a pid that is not running) does not stop a run.
    let stale = rockflow::sweep::lock::LockInfo {
        pid: u32::MAX - 1,
        ..me
    };
    std::fs::write(
        out.join("sweep.lock"),
        serde_json::to_string(&stale).unwrap(),
    )
    .unwrap();
    let o = run(&case, &out, &[]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}
