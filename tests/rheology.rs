//! Rheology as one piece: the `[fluid] model` keys, Herschel–Bulkley against the exact solution
//! of its own regularised, capped law, and Bingham as the n = 1 case bit for bit.
//!
//! * Bingham written three ways (the keys before `model` existed, `model = "bingham"`, and
//!   `model = "herschel_bulkley"` with n = 1, K = ρ ν_p) gives bitwise the same distribution
//!   state after N steps of shipped Bingham cases (a channel; a settling disc, which exercises
//!   the covered cells), MRT and BGK, f32 and f64.
//! * Herschel–Bulkley plane Poiseuille (H = 64, plug half-width τ0/G = 8, m = 1e5) for n = 0.6
//!   (with the cap ν_max = 10) and n = 1.5: relative L2 error against the exact solution below
//!   1.5e-3 and 1.0e-3, 2.9× the measured 5.1e-4 and 3.4e-4 (the issue asks < 2e-3).
//!   The exact solution is solved here, independently of the library: the shear stress is linear
//!   across the channel, |τ(y)| = G·|y − y_c|; each row's shear rate inverts
//!   τ = min(K γ̇ⁿ + τ0(1 − e^{−mγ̇}), ρ ν_max γ̇) by bisection, and u is its integral from the
//!   wall (Simpson, 200 panels per cell).
//! * Bad Herschel–Bulkley input is refused by `rockflow check` with exit code 2, naming the
//!   file, the field and the allowed range.

mod common;
use common::*;
use rockflow::backend::State;
use rockflow::case::{BackendChoice, Case};
use rockflow::fluid::rheology::RheologyKind;
use std::path::Path;
use std::process::Command;

fn state_after(c: &Case, steps: u64) -> State {
    let (_, mut s) = solver(c, BackendChoice::Cpu);
    s.advance(steps).unwrap();
    s.state().unwrap()
}

/// The same fluid as Herschel–Bulkley with n = 1 and K = ρ ν_p (re-validated).
fn as_herschel_bulkley(c: &Case) -> Case {
    let mut hb = c.clone();
    let f = &mut hb.fluid;
    f.model = Some(RheologyKind::HerschelBulkley);
    f.consistency = Some(f.density * f.plastic_viscosity());
    f.flow_index = Some(1.0);
    f.viscosity = None;
    rockflow::scene::regenerated(hb, Path::new("<hb>")).expect("valid HB case")
}

fn same_bits(a: &State, b: &State) -> bool {
    match (a, b) {
        (State::F32(a), State::F32(b)) => a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
        (State::F64(a), State::F64(b)) => a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
        _ => false,
    }
}

#[test]
fn bingham_is_herschel_bulkley_with_n_1_bit_for_bit() {
    for (name, steps) in [
        ("poiseuille_bingham.toml", 2000u64),
        ("settling_bingham.toml", 300),
    ] {
        for set in [
            &["run.precision=\"f32\""][..],
            &["run.precision=\"f64\""],
            &["run.collision=\"bgk\""],
        ] {
            let old_keys = shipped(name, set);
            assert_eq!(old_keys.fluid.model, None);
            let mut with_model = set.to_vec();
            with_model.push("fluid.model=\"bingham\"");
            let bingham = shipped(name, &with_model);
            let hb = as_herschel_bulkley(&old_keys);
            let reference = state_after(&old_keys, steps);
            let moved = (0..reference.len()).any(|k| reference.get(k) != 0.0);
            assert!(moved, "{name}: the state must be non-trivial");
            assert!(
                same_bits(&reference, &state_after(&bingham, steps)),
                "{name} {set:?}: model = \"bingham\" differs from the old keys"
            );
            assert!(
                same_bits(&reference, &state_after(&hb, steps)),
                "{name} {set:?}: herschel_bulkley n = 1 differs from Bingham"
            );
        }
    }
}

/// A generated scene (`[scene] kind`) takes its mortar from `[scene]`, but keeps a
/// `[fluid] model = "herschel_bulkley"` with its K, n and cap: at n = 1, K = μ_p it is the
/// generated Bingham mortar bit for bit (the single channel with its discs and rocks, so the
/// covered cells and the DEM are in it); at n = 0.6 the flow index reaches the solver and
/// changes the state; `model = "newtonian"` is refused, naming the field.
#[test]
fn generated_scenes_keep_a_herschel_bulkley_mortar() {
    let base = ["run.frames_every=0", "run.particles_every=0"];
    let hb = |n: &str, cap: &str| {
        let mut set = base.to_vec();
        set.extend(["fluid.model=\"herschel_bulkley\"", "fluid.consistency=0.4"]);
        let n = format!("fluid.flow_index={n}");
        set.push(&n);
        if !cap.is_empty() {
            set.push(cap);
        }
        shipped("single_channel.toml", &set)
    };
    let bingham = shipped("single_channel.toml", &base);
    assert_eq!(bingham.fluid.rheology_kind(), RheologyKind::Bingham);
    let (hb1, hb06) = (hb("1.0", ""), hb("0.6", "fluid.max_viscosity=1000.0"));
    assert_eq!(hb06.fluid.rheology_kind(), RheologyKind::HerschelBulkley);
    assert_eq!(hb06.fluid.flow_index, Some(0.6));
    assert_eq!(hb06.fluid.yield_stress, bingham.fluid.yield_stress);
    assert_eq!(
        hb06.fluid.body_force, bingham.fluid.body_force,
        "Gn keeps its meaning"
    );
    let steps = 200;
    let reference = state_after(&bingham, steps);
    assert!(
        same_bits(&reference, &state_after(&hb1, steps)),
        "n = 1 differs from Bingham"
    );
    assert!(
        !same_bits(&reference, &state_after(&hb06, steps)),
        "n = 0.6 did not reach the solver"
    );

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("newtonian_scene.toml");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/single_channel.toml"),
    )
    .unwrap();
    std::fs::write(&file, format!("{text}\n[fluid]\nmodel = \"newtonian\"\n")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("check")
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("fluid.model") && err.contains("herschel_bulkley"),
        "{err}"
    );
}

/// |γ̇| of the capped regularised law at shear stress τ ≥ 0 (ρ = 1), by bisection.
fn shear_rate(tau: f64, k: f64, n: f64, tau0: f64, m: f64, cap: Option<f64>) -> f64 {
    let law = |g: f64| {
        let hb = k * g.powf(n) + tau0 * (1.0 - (-m * g).exp());
        cap.map_or(hb, |nu| hb.min(nu * g))
    };
    // Both branches exceed τ at the upper end.
    let mut hi = (tau / k).powf(1.0 / n).max(cap.map_or(0.0, |nu| tau / nu)) * 2.0 + 1e-300;
    let mut lo = 0.0;
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if law(mid) < tau {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Exact velocity at the cell centres: u(s) = ∫_s^h γ̇(G t) dt, s = distance from the centre.
fn exact_profile(ny: usize, g: f64, law: impl Fn(f64) -> f64) -> Vec<f64> {
    let h = ny as f64 / 2.0;
    (0..ny)
        .map(|y| {
            let s = (y as f64 + 0.5 - h).abs();
            let panels = 200 * ((h - s).ceil() as usize).max(1);
            let dx = (h - s) / panels as f64;
            let f = |t: f64| law(g * t);
            let mut sum = f(s) + f(h);
            for i in 1..panels {
                sum += f(s + i as f64 * dx) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            sum * dx / 3.0
        })
        .collect()
}

const HB_CHANNEL: &str = r#"
[domain]
nx = 4
ny = 64
[boundary]
x = "periodic"
y = "wall"
[fluid]
model = "herschel_bulkley"
yield_stress = 8e-5
regularization = 1e5
body_force = [1e-5, 0.0]
"#;

#[test]
fn herschel_bulkley_poiseuille_matches_the_exact_solution() {
    let (g, tau0, m) = (1e-5, 8e-5, 1e5);
    // K chosen for a wall shear rate ≈ 2.4e-3, as in the Bingham case (ν ≈ 0.13 there).
    // (n, K, cap, L2 bound): bounds 2.9× the measured 5.1e-4 and 3.4e-4.
    for (n, k, cap, tol) in [(0.6, 9e-3, Some(10.0), 1.5e-3), (1.5, 2.0, None, 1.0e-3)] {
        let mut set = vec![
            format!("fluid.flow_index={n}"),
            format!("fluid.consistency={k}"),
        ];
        if let Some(nu) = cap {
            set.push(format!("fluid.max_viscosity={nu}"));
        }
        let set: Vec<&str> = set.iter().map(|s| s.as_str()).collect();
        let c = case(HB_CHANNEL, &set);
        let (nx, ny) = (c.domain.nx, c.domain.ny);
        let (_, fields) = run_cpu(&c, 60000);
        let u = ux_profile(&fields, nx, ny);
        let exact = exact_profile(ny, g, |tau| shear_rate(tau, k, n, tau0, m, cap));
        let err = rel_l2(&u, &exact);
        // A plug: the centre rows (|y − y_c| < τ0/G = 8) move within 1 % of the centreline.
        let plug = (ny / 2 - 6..ny / 2 + 6)
            .map(|y| (u[y] - u[ny / 2]).abs())
            .fold(0.0, f64::max);
        eprintln!(
            "n = {n}: L2 vs exact {err:.2e}, centre {:.5e} vs {:.5e}, plug spread {:.2e}",
            u[ny / 2],
            exact[ny / 2],
            plug / u[ny / 2]
        );
        assert!(plug < 0.01 * u[ny / 2], "n = {n}: no plug ({plug:.3e})");
        assert!(err < tol, "n = {n}: L2 error {err:.3e} ≥ {tol:e}");
    }
}

/// `rockflow check` on a bad Herschel–Bulkley fluid: exit 2, file, field and range named.
#[test]
fn bad_herschel_bulkley_input_names_the_field_and_range() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hb.toml");
    let cases: [(&str, &str, &[&str]); 6] = [
        (
            "consistency = 0.01\nflow_index = 2.5\n",
            "fluid.flow_index",
            &["allowed [0.2, 2]"],
        ),
        (
            "consistency = 0.01\nflow_index = 0.5\n",
            "fluid.max_viscosity",
            &["required when fluid.flow_index < 1"],
        ),
        (
            "flow_index = 0.5\nmax_viscosity = 5.0\n",
            "fluid.consistency",
            &["required"],
        ),
        (
            "consistency = 0.01\nflow_index = 1.2\nviscosity = 0.1\n",
            "fluid.viscosity",
            &["not used by model = \"herschel_bulkley\""],
        ),
        (
            "consistency = -1.0\nflow_index = 1.2\n",
            "fluid.consistency",
            &["> 0"],
        ),
        (
            // Power law with n > 1 and no yield stress: ν → 0 at rest, τ → 1/2.
            "consistency = 0.01\nflow_index = 1.5\nyield_stress = 0.0\n",
            "fluid.consistency",
            &["s_ν", "too close to τ = 1/2"],
        ),
    ];
    for (keys, field, reason) in cases {
        let text = format!(
            "[domain]\nnx = 8\nny = 8\n[fluid]\nmodel = \"herschel_bulkley\"\nyield_stress = 1e-5\n{keys}"
        );
        // The last case overrides the yield stress; TOML forbids the duplicate key, so drop ours.
        let text = if keys.contains("yield_stress") {
            text.replacen("yield_stress = 1e-5\n", "", 1)
        } else {
            text
        };
        std::fs::write(&path, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args(["check", path.to_str().unwrap()])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{keys}: {err}");
        for want in [path.to_str().unwrap(), field].iter().chain(reason) {
            assert!(err.contains(want), "{keys}: `{want}` missing from: {err}");
        }
    }
    // Herschel–Bulkley keys on a Bingham fluid are refused too.
    std::fs::write(&path, "[fluid]\nyield_stress = 1e-5\nflow_index = 0.5\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .args(["check", path.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("fluid.flow_index") && err.contains("only used by"),
        "{err}"
    );
}
