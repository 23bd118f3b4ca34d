//! Conservation and stability guarantees: the collision conserves mass and adds exactly the
//! body force to the momentum (property test over random populations); mass is conserved
//! over a long periodic run with obstacles to f32 round-off; a run that exceeds the Mach limit
//! is stopped at the exact step predicted analytically, with status "unstable", the cell, a
//! non-zero exit code and finite last-good fields; a run that blows up to NaN is caught too.

mod common;
use common::*;
use proptest::prelude::*;
use rockflow::fluid::collision::{collide, to_moments, CollisionKind, CollisionParams};
use rockflow::fluid::rheology::bingham::BinghamCoefficients;
use rockflow::fluid::rheology::herschel_bulkley::{HerschelBulkley, HerschelBulkleyCoefficients};
use rockflow::fluid::rheology::newtonian::NewtonianRate;
use rockflow::output::vti::read_vti;
use std::process::Command;

proptest! {
    #[test]
    fn collision_conserves_mass_and_momentum(
        f in proptest::array::uniform9(0.01f64..0.5),
        ax in -1e-3f64..1e-3, ay in -1e-3f64..1e-3,
        s_nu in 0.05f64..1.95, mrt in any::<bool>(), law in 0..3u8,
    ) {
        let p = CollisionParams {
            kind: if mrt { CollisionKind::Mrt } else { CollisionKind::Bgk },
            s_e: 1.1, s_eps: 1.0, s_q: 1.2, s_nu,
            accel: [ax, ay],
            rho0: 0.0,
        };
        let mut g = f;
        match law {
            0 => collide(&mut g, &p, &NewtonianRate { s_nu }),
            1 => collide(&mut g, &p, &BinghamCoefficients::new(0.1, 1e-4, 1e4)),
            _ => {
                let hb = HerschelBulkley {
                    consistency: 0.02, flow_index: 0.6, yield_stress: 1e-4,
                    regularization: 1e4, max_viscosity: Some(20.0),
                };
                collide(&mut g, &p, &HerschelBulkleyCoefficients::new(&hb))
            }
        }
        let (m0, m1) = (to_moments(&f), to_moments(&g));
        prop_assert!((m1[0] - m0[0]).abs() < 1e-14);
        prop_assert!((m1[3] - m0[3] - m0[0] * ax).abs() < 1e-14);
        prop_assert!((m1[5] - m0[5] - m0[0] * ay).abs() < 1e-14);
    }
}

const PERIODIC_WITH_ROCKS: &str = r#"
[domain]
nx = 48
ny = 40
[fluid]
viscosity = 0.05
yield_stress = 1e-5
regularization = 1e4
body_force = [2e-6, 1e-6]
[[obstacles]]
shape = "circle"
x = 20.0
y = 18.0
radius = 7.0
[[obstacles]]
shape = "rectangle"
x0 = 35.0
y0 = 0.0
x1 = 40.0
y1 = 12.0
"#;

#[test]
fn mass_is_conserved_over_a_long_periodic_run() {
    let c = case(PERIODIC_WITH_ROCKS, &[]);
    let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    let m0 = s.total_mass().unwrap();
    s.advance(50_000).unwrap();
    let m1 = s.total_mass().unwrap();
    let drift = (m1 - m0).abs() / m0;
    let umax = s.macroscopic().unwrap().max_speed();
    eprintln!("mass drift after 50000 steps: {drift:.2e}, max |u| {umax:.3e}");
    assert!(umax > 1e-4, "the flow must move");
    // f32 round-off: ~1e-7 per population update, random-walking over 5e4 steps.
    assert!(drift < 1e-5, "relative mass drift {drift:.3e}");
}

fn run_cli(case_text: &str) -> (std::process::Output, tempfile::TempDir, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case.toml");
    std::fs::write(&case, case_text).unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args([
            "run",
            case.to_str().unwrap(),
            "--backend",
            "cpu",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (o, dir, summary)
}

/// Uniform acceleration a in a periodic box: after t steps |j|/ρ = a t, so |u|/c_s passes
/// 0.5 first at t = ceil(0.5 c_s / a) = 289 for a = 1e-3.
#[test]
fn mach_limit_stops_the_run_at_the_predicted_step() {
    let (o, dir, s) = run_cli(
        "[domain]\nnx = 12\nny = 9\n[fluid]\nviscosity = 0.1\nbody_force = [1e-3, 0.0]\n[run]\nsteps = 1000\ncheck_every = 100\n",
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{stderr}");
    assert_eq!(s["status"], "unstable");
    let expected = (0.5 * (1.0f64 / 3.0).sqrt() / 1e-3).ceil() as u64;
    assert_eq!(s["unstable_step"].as_u64(), Some(expected), "{s}");
    assert_eq!(s["steps_done"].as_u64(), Some(expected - 1));
    let msg = s["message"].as_str().unwrap();
    assert!(
        msg.contains(&format!("step {expected}"))
            && msg.contains("cell (x=0, y=0)")
            && msg.contains("Mach"),
        "{msg}"
    );
    assert!(stderr.contains("unstable at step"), "{stderr}");
    let fields = read_vti(&dir.path().join("out/fields/final.vti")).unwrap();
    assert!(fields
        .arrays
        .iter()
        .all(|a| a.data.iter().all(|v| v.is_finite())));
}

#[test]
fn blow_up_to_nan_is_caught_with_cell_and_step() {
    // τ near 1/2 with a violent force: densities go negative or NaN within a few steps.
    let (o, dir, s) = run_cli(
        "[domain]\nnx = 16\nny = 16\n[boundary]\ny = \"wall\"\n[fluid]\nviscosity = 0.001\nbody_force = [0.3, 0.2]\n[[obstacles]]\nshape = \"circle\"\nx = 8.0\ny = 8.0\nradius = 3.0\n[run]\nsteps = 500\nmax_mach = 2.0\n",
    );
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(s["status"], "unstable");
    assert!(s["unstable_step"].as_u64().unwrap() >= 1);
    assert!(s["unstable_cell"].is_array());
    let fields = read_vti(&dir.path().join("out/fields/final.vti")).unwrap();
    assert!(fields
        .arrays
        .iter()
        .all(|a| a.data.iter().all(|v| v.is_finite())));
}
