//! Conservation and stability guarantees: the collision conserves mass and adds exactly the
//! body force to the momentum to f64 round-off (property test over random populations); mass
//! is conserved over a long periodic run with obstacles to f32 round-off. The stability guard:
//! a run that exceeds the Mach limit is stopped by the Mach guard at the exact step predicted
//! analytically, with status "unstable", the cell, the Mach number just past the limit, exit
//! code 3 and finite last-good fields; a violent force is stopped by the Mach guard before any
//! NaN; a rarefaction to negative density is stopped by the density guard; on hand-made
//! states the guard names NaN/Inf, density ≤ 0 and Mach at the first failing cell.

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
        // f64 round-off: the largest errors over 400 000 draws from these ranges were
        // 2.2e-15 (mass, about 2 ulp of ρ ≤ 4.5) and 1.0e-15 (momentum); bounds 3x.
        prop_assert!((m1[0] - m0[0]).abs() < 7e-15);
        prop_assert!((m1[3] - m0[3] - m0[0] * ax).abs() < 3e-15);
        prop_assert!((m1[5] - m0[5] - m0[0] * ay).abs() < 3e-15);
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
    // f32 round-off of the shifted populations: measured 9.6e-9 (CPU; docs/validation.md:
    // 9.55e-9); bound 3x.
    assert!(drift < 3e-8, "relative mass drift {drift:.3e}");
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

/// Which stability guard a summary message names (the `Instability` display texts of
/// src/fluid/macroscopic.rs).
#[derive(Debug, PartialEq)]
enum Guard {
    NotFinite,
    Density,
    Mach,
}

fn guard(msg: &str) -> Guard {
    let named = [
        ("is NaN or infinite", Guard::NotFinite),
        ("is not positive", Guard::Density),
        ("exceeds the limit", Guard::Mach),
    ];
    let mut found: Vec<Guard> = named
        .into_iter()
        .filter(|(text, _)| msg.contains(text))
        .map(|(_, g)| g)
        .collect();
    assert_eq!(
        found.len(),
        1,
        "the message must name exactly one guard: {msg}"
    );
    found.pop().unwrap()
}

/// The Mach number in "Mach number 0.501 exceeds the limit".
fn mach_in(msg: &str) -> f64 {
    let rest = &msg[msg.find("Mach number ").expect(msg) + "Mach number ".len()..];
    rest.split_whitespace().next().unwrap().parse().expect(msg)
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
    eprintln!("{msg}");
    assert!(
        msg.contains(&format!("step {expected}")) && msg.contains("cell (x=0, y=0)"),
        "{msg}"
    );
    // The Mach guard fired, not the NaN/Inf or density guard.
    assert_eq!(guard(msg), Guard::Mach, "{msg}");
    // The reported Mach number is past the limit 0.5 by at most one step's increment a/c_s
    // (plus the half-force shift of the velocity and the 3-decimal rounding of the message).
    let ma = mach_in(msg);
    let step_increment = 1e-3 / (1.0f64 / 3.0).sqrt();
    assert!(
        ma > 0.5 && ma <= 0.5 + 1.5 * step_increment + 5e-4,
        "Mach {ma} should be just past 0.5: {msg}"
    );
    assert!(stderr.contains("unstable at step"), "{stderr}");
    let fields = read_vti(&dir.path().join("out/fields/final.vti")).unwrap();
    assert!(fields
        .arrays
        .iter()
        .all(|a| a.data.iter().all(|v| v.is_finite())));
}

/// τ near 1/2 with a violent force past a rock: the flow runs away and is stopped by the Mach
/// guard (max_mach = 2) before any population turns NaN, with finite last-good fields.
#[test]
fn violent_forcing_is_caught_by_the_mach_guard_before_nan() {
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
    let msg = s["message"].as_str().unwrap();
    eprintln!("{msg}");
    assert_eq!(guard(msg), Guard::Mach, "{msg}");
    assert!(mach_in(msg) > 2.0, "{msg}");
    // Free acceleration |a| t reaches Mach 2 at step ⌈2 c_s/|a|⌉ = 4; measured: step 3 (the
    // pressure field around the rock accelerates cell (4, 3) further).
    let free = (2.0 * (1.0f64 / 3.0).sqrt() / 0.3f64.hypot(0.2)).ceil() as u64;
    let step = s["unstable_step"].as_u64().unwrap();
    assert!(
        (1..=free).contains(&step),
        "step {step}, free acceleration {free}"
    );
    assert!(s["unstable_cell"].is_array());
    let fields = read_vti(&dir.path().join("out/fields/final.vti")).unwrap();
    assert!(fields
        .arrays
        .iter()
        .all(|a| a.data.iter().all(|v| v.is_finite())));
}

/// Fluid started at Ma 1.56 in a box closed by walls along x: the rarefaction it leaves at the
/// upstream wall drives the lattice density negative within a few steps, while no cell is
/// near Mach 2. The density guard fires there (not the Mach guard), with finite last-good
/// fields. (The isothermal continuum rarefaction would keep ρ = ρ0·e^{−Ma} > 0: the negative
/// density is the lattice's.)
#[test]
fn rarefaction_to_negative_density_is_caught_by_the_density_guard() {
    let (o, dir, s) = run_cli(
        "[domain]\nnx = 32\nny = 4\n[boundary]\nx = \"wall\"\ny = \"periodic\"\n[fluid]\nviscosity = 0.01\n[initial]\nvelocity = [0.9, 0.0]\n[run]\nsteps = 500\nmax_mach = 2.0\n",
    );
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(s["status"], "unstable");
    let msg = s["message"].as_str().unwrap();
    eprintln!("{msg}");
    assert_eq!(guard(msg), Guard::Density, "{msg}");
    let rho: f64 = msg[msg.find("density ").unwrap() + "density ".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .expect(msg);
    assert!(rho <= 0.0, "{msg}");
    // Measured: step 2, cell (1, 0), density −5.7e-2.
    let step = s["unstable_step"].as_u64().unwrap();
    assert!((1..=5).contains(&step), "{msg}");
    let x = s["unstable_cell"][0].as_u64().unwrap();
    assert!(
        x < 8,
        "the rarefaction is at the upstream wall x = 0: {msg}"
    );
    let fields = read_vti(&dir.path().join("out/fields/final.vti")).unwrap();
    assert!(fields
        .arrays
        .iter()
        .all(|a| a.data.iter().all(|v| v.is_finite())));
}

/// The guard itself on hand-made states (f − w ρ0 stored, ρ0 = 1): each cause is named at its
/// cell, the first failing cell in row-major order wins whatever its cause, a NaN in a solid
/// cell is ignored, and a fluid at rest passes.
#[test]
fn guard_names_nan_density_and_mach_at_their_cells() {
    use rockflow::fluid::geometry::Geometry;
    use rockflow::fluid::macroscopic::{find_instability, Instability};
    use rockflow::fluid::BoundaryKind;
    use rockflow::lattice::{C, Q};
    let (nx, ny) = (6usize, 5usize);
    let mut solid = vec![0.0f32; nx * ny];
    solid[2 + nx * 4] = 1.0;
    let geo = Geometry::new(nx, ny, BoundaryKind::Periodic, BoundaryKind::Wall, solid);
    let at = |x: usize, y: usize, i: usize| y * Q * nx + i * nx + x;
    let east = (0..Q).find(|&i| C[i] == [1, 0]).unwrap();
    let west = (0..Q).find(|&i| C[i] == [-1, 0]).unwrap();
    let rest = vec![0.0f64; Q * nx * ny];
    assert_eq!(find_instability(&rest, &geo, 1.0, 0.5), None);

    // jx = 0.8 at ρ = 1: Ma = 0.8/c_s = 1.386.
    let mut mach = rest.clone();
    mach[at(3, 2, east)] = 0.4;
    mach[at(3, 2, west)] = -0.4;
    let bad = find_instability(&mach, &geo, 1.0, 0.5).expect("Mach 1.39 > 0.5");
    assert_eq!((bad.x, bad.y), (3, 2));
    match bad.cause {
        Instability::MachTooHigh(ma) => assert!((ma - 0.8 * 3f64.sqrt()).abs() < 1e-12, "{ma}"),
        c => panic!("expected the Mach guard, got {c:?}"),
    }
    assert_eq!(
        find_instability(&mach, &geo, 1.0, 1.5),
        None,
        "Ma 1.39 < 1.5"
    );

    let mut density = mach.clone();
    density[at(1, 1, 0)] = -1.5; // ρ = 1 − 1.5
    let bad = find_instability(&density, &geo, 1.0, 0.5).unwrap();
    assert_eq!(
        (bad.x, bad.y),
        (1, 1),
        "row-major first: (1, 1) before (3, 2)"
    );
    assert_eq!(bad.cause, Instability::NonPositiveDensity(-0.5));

    let mut nan = density.clone();
    nan[at(2, 4, 5)] = f64::NAN; // solid cell: ignored
    assert_eq!(
        find_instability(&nan, &geo, 1.0, 0.5).unwrap().cause,
        bad.cause
    );
    nan[at(5, 0, 7)] = f64::INFINITY;
    let bad = find_instability(&nan, &geo, 1.0, 0.5).unwrap();
    assert_eq!((bad.x, bad.y, bad.cause), (5, 0, Instability::NotFinite));
}
