//! `rockflow sweep --batch K` (issue 9, item 3) on the CPU, through the binary:
//! - a mixed sweep in batches of 3, in which the references of the highest Gn go unstable
//!   (Mach > the limit at step ~280) while the others of their batch complete, writes every
//!   output file of every run byte for byte as the same sweep with `--batch 1`, summary.json
//!   and result.json apart from their timings, results.csv apart from its seconds column;
//!   the unstable reference stops alone at the same step with the same message, and its
//!   cases are recorded as failed, as without batches;
//! - a batched sweep stopped by SIGINT while its cases run marks them interrupted, and the
//!   next sweep resumes them to the same outputs as the uninterrupted batched sweep.

mod common;
use common::files;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A 36×48 single channel: 900 steps (300 warm-up + 2 windows of 300), 0.1–0.3 s a run.
const TINY: &str = r#"
[scene]
kind = "single_channel"
ar = 3.0
phi_s = 0.25
gn = 266
particle_diameter = 6
width = 36
height = 48
seed = 3
[dem]
substeps = 2
stiffness_normal = 2.0
stiffness_tangential = 1.0
friction = 0.5
[flux]
section = 12.0
warmup = 300
window = 300
windows = 2
jam_windows = 2
sample_every = 10
[run]
backend = "cpu"
check_every = 100
particles_every = 200
frames_every = 300
fields_every = 900
"#;

/// Gn = 4000 drives the reference past the Mach limit: measured "unstable at step 283, cell
/// (x=18, y=23): Mach number 0.501 exceeds the limit".
const AXES: &str = "[axes]\nar = [2.0, 4.0]\ngn = [133, 266, 4000]\n";

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rockflow"));
    c.env("RUST_BACKTRACE", "1");
    c
}

fn sweep(spec: &Path, out: &Path, args: &[&str]) -> Command {
    let mut c = bin();
    c.arg("sweep")
        .arg(spec)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(args);
    c
}

/// A folder with tiny.toml and sweep.toml (`extra` lines after `base`).
fn setup(extra: &str) -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("tiny.toml"), TINY).unwrap();
    let spec = d.path().join("sweep.toml");
    std::fs::write(&spec, format!("base = \"tiny.toml\"\n{extra}\n{AXES}")).unwrap();
    (d, spec)
}

/// A JSON file without the keys that are measurements of this machine's time and memory.
fn json_without_timings(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    if let Some(o) = v.as_object_mut() {
        for k in [
            "wall_seconds",
            "step_seconds",
            "mlups",
            "time_split",
            "meter_seconds",
            "memory_bytes",
            "seconds",
            "adapter",
        ] {
            o.remove(k);
        }
    }
    v
}

/// results.csv without its seconds column.
fn csv_without_seconds(path: &Path) -> Vec<String> {
    let t = std::fs::read_to_string(path).unwrap();
    let col = t
        .lines()
        .next()
        .unwrap()
        .split(',')
        .position(|h| h == "seconds")
        .unwrap();
    t.lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            if f.len() > col {
                f.remove(col);
            }
            f.join(",")
        })
        .collect()
}

/// The two sweep folders hold the same files with the same bytes (JSON without timings).
fn assert_same_outputs(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(fa, fb, "the same files");
    for f in &fa {
        let name = f.file_name().unwrap().to_str().unwrap();
        // An unstable run keeps its last checkpoint, which holds its timings.
        if name == "sweep.lock" || name == "checkpoint.bin" {
            continue;
        }
        if name.ends_with(".json") {
            assert_eq!(
                json_without_timings(&a.join(f)),
                json_without_timings(&b.join(f)),
                "{}",
                f.display()
            );
        } else if name.starts_with("results") && name.ends_with(".csv") {
            assert_eq!(
                csv_without_seconds(&a.join(f)),
                csv_without_seconds(&b.join(f)),
                "{}",
                f.display()
            );
        } else if f.starts_with("plots") || name == "summary.csv" || name == "findings.md" {
            // Made from results.csv (compared above); PNG and text encoders only.
            continue;
        } else {
            let (x, y) = (
                std::fs::read(a.join(f)).unwrap(),
                std::fs::read(b.join(f)).unwrap(),
            );
            assert!(x == y, "{} differs", f.display());
        }
    }
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_batched_sweep_equals_the_unbatched_one_and_an_unstable_run_stops_alone() {
    let (d, spec) = setup("batch = 3");
    let (one, three) = (d.path().join("one"), d.path().join("three"));
    let o = sweep(&spec, &one, &["--batch", "1"]).output().unwrap();
    // Exit 1: the Gn = 4000 references went unstable and their cases failed.
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = sweep(&spec, &three, &[]).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let csv = std::fs::read_to_string(three.join("results.csv")).unwrap();
    assert_eq!(csv.matches(",ok,").count(), 4, "{csv}");
    assert_eq!(csv.matches(",error,").count(), 2, "{csv}");
    // The unstable no-rock reference of Gn = 4000 stopped alone with its own status: the
    // other references of its batch completed.
    let refs: Vec<serde_json::Value> = std::fs::read_dir(three.join("references"))
        .unwrap()
        .map(|e| json(&e.unwrap().path().join("summary.json")))
        .collect();
    assert_eq!(refs.len(), 3);
    let unstable: Vec<_> = refs.iter().filter(|s| s["status"] == "unstable").collect();
    assert_eq!(unstable.len(), 1, "{refs:?}");
    assert_eq!(unstable[0]["unstable_step"], 283);
    assert_eq!(
        refs.iter().filter(|s| s["status"] == "completed").count(),
        2
    );
    assert_same_outputs(&one, &three);
}

#[test]
fn an_interrupted_batched_sweep_resumes_to_the_same_outputs() {
    // Longer runs (2 100 steps) so that the signal arrives while the cases run.
    let extra = "batch = 4\nset = [\"run.checkpoint_every=50\", \"flux.windows=6\"]";
    let (d, spec) = setup(extra);
    let (whole, out) = (d.path().join("whole"), d.path().join("out"));
    let o = sweep(&spec, &whole, &[]).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let mut child = sweep(&spec, &out, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let cases = out.join("cases");
    let t0 = Instant::now();
    let any_checkpoint = || {
        std::fs::read_dir(&cases).is_ok_and(|rd| {
            rd.flatten()
                .any(|e| e.path().join("checkpoint.bin").exists())
        })
    };
    while !any_checkpoint() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the sweep ended ({status}) before a case's first checkpoint");
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "no checkpoint");
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) },
        0
    );
    let o = child.wait_with_output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let interrupted = csv.matches(",interrupted,").count();
    assert!(interrupted >= 1, "results.csv:\n{csv}");
    let o = sweep(&spec, &out, &[]).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let resumed = std::fs::read_dir(&cases)
        .unwrap()
        .flatten()
        .filter(|e| e.path().join("summary.json").is_file())
        .filter(|e| !json(&e.path().join("summary.json"))["resumed_from"].is_null())
        .count();
    assert_eq!(resumed, interrupted, "every interrupted case resumed");
    // Apart from `resumed_from`, the outputs of the uninterrupted batched sweep.
    for e in std::fs::read_dir(&cases).unwrap().flatten() {
        let p = e.path().join("summary.json");
        if !p.is_file() {
            continue;
        }
        let mut v = json(&p);
        v.as_object_mut().unwrap().remove("resumed_from");
        std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    }
    assert_same_outputs(&whole, &out);
}
