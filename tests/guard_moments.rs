//! The stability guard checks what the outputs report (issue 23, item 2): it evaluates the
//! streamed populations with u = (j + F/2)/ρ, as `fluid::macroscopic` does for the fields
//! and summary.json. So every state the guard passes has max |u|/c_s ≤ run.max_mach in its
//! fields, and every state it fails has a cell above it (or a NaN / ρ ≤ 0). Checked step by
//! step on the two repros, a Taylor–Green vortex pushed past the limit by its
//! amplitude and a body-forced channel whose half-force alone carries it past, on the CPU and
//! (the same assertions, for the GPU guard kernels, ignored until they match) on the GPU; and
//! through the binary, where an unstable run's last good fields and summary.json's max_mach
//! stay within the limit.

mod common;
use common::*;
use rockflow::case::BackendChoice;

const CS: f64 = 0.577_350_269_189_625_8; // 1/√3

/// (shipped case, overrides, steps to follow).
const REPROS: [(&str, &[&str], u64); 2] = [
    (
        "taylor_green.toml",
        &["fluid.viscosity=8.4e-4", "initial.amplitude=0.28"],
        400,
    ),
    (
        "poiseuille_newtonian.toml",
        &["fluid.body_force=[0.2,0]"],
        5,
    ),
];

/// Steps each repro until the guard fails, comparing its verdict at every step with the
/// output fields' Mach number.
fn guard_agrees_with_outputs(backend: BackendChoice) {
    for (name, sets, steps) in REPROS {
        let c = shipped(name, sets);
        let limit = c.run.max_mach;
        let (_, mut s) = solver(&c, backend);
        let mut failed_at = None;
        for step in 0..=steps {
            if step > 0 {
                s.advance(1).unwrap();
            }
            let verdict = s.check(limit).unwrap();
            let m = s.macroscopic().unwrap();
            let mach = m.max_speed() / CS;
            match verdict {
                None => assert!(
                    mach <= limit,
                    "{name}, {backend:?}, step {step}: the guard passed a state whose fields \
                     reach Mach {mach:.6} > {limit}"
                ),
                Some(bad) => {
                    assert!(
                        mach > limit || mach.is_nan(),
                        "{name}, {backend:?}, step {step}: the guard failed ({bad:?}) a state \
                         whose fields stay at Mach {mach:.6} ≤ {limit}"
                    );
                    failed_at = Some(step);
                    break;
                }
            }
        }
        eprintln!("{name}, {backend:?}: guard failed at step {failed_at:?}");
        // Both repros exceed the limit (measured: steps 148 and 1 on the CPU), so the
        // comparison covered a failing state as well as passing ones.
        assert!(
            failed_at.is_some(),
            "{name}: the repro must go past the limit"
        );
    }
}

#[test]
fn cpu_guard_checks_the_moments_the_outputs_report() {
    guard_agrees_with_outputs(BackendChoice::Cpu);
}

/// The GPU guard kernels must evaluate the same moments (the lead's shaders/guard*.wgsl):
/// today they pass the Taylor–Green state of step 13 whose fields reach Mach 0.5009.
#[test]
fn gpu_guard_checks_the_moments_the_outputs_report() {
    if gpu_available() {
        guard_agrees_with_outputs(BackendChoice::Gpu);
    }
}

/// Through the binary: an unstable run writes its last good fields, whose Mach number
/// (summary.json's max_mach) never exceeds run.max_mach (the issue measured 0.515 and 0.520
/// with the limit 0.5).
fn last_good_fields_stay_within_the_limit(backend: &str) {
    let dir = tempfile::tempdir().unwrap();
    for (name, sets, _) in REPROS {
        let out = dir.path().join(name);
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"));
        cmd.arg("run")
            .arg(
                std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("cases")
                    .join(name),
            )
            .args(["--quiet", "--backend", backend, "--out"])
            .arg(&out);
        for s in sets {
            cmd.args(["--set", s]);
        }
        let o = cmd.output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(3),
            "{name} on {backend} must stop unstable"
        );
        let text: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let (mach, limit) = (
            text["max_mach"].as_f64().unwrap(),
            shipped(name, sets).run.max_mach,
        );
        assert!(
            mach <= limit,
            "{name} on {backend}: last good max_mach {mach} > run.max_mach {limit}"
        );
    }
}

#[test]
fn cpu_last_good_fields_stay_within_the_limit() {
    last_good_fields_stay_within_the_limit("cpu");
}

/// Measured on lavapipe today: Taylor–Green's last good max_mach 0.5154 (the GPU guard).
#[test]
fn gpu_last_good_fields_stay_within_the_limit() {
    if gpu_available() {
        last_good_fields_stay_within_the_limit("gpu");
    }
}
