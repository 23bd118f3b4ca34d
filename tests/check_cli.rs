//! `rockflow check` on cases written to a temporary directory: it warns when BGK is chosen
//! for a Bingham case (naming the unyielded τ), and only then (not for MRT + Bingham, not for
//! BGK + Newtonian); the τ → 1/2 boundary of validation is at s_ν = 1.99: s_ν = 1.98 is
//! accepted (exit 0, with the "close to 1/2" warning), s_ν = 1.99 is rejected as bad input
//! (exit 2) naming `fluid.viscosity` and the minimum viscosity in case units, and that
//! minimum is accepted.

use std::process::{Command, Output};

/// Runs `rockflow check` on `toml` written to a fresh temporary directory.
fn check(toml: &str) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("case.toml");
    std::fs::write(&case, toml).unwrap();
    Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("check")
        .arg(&case)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Plane Poiseuille in lattice units, `fluid` lines and the operator given.
fn poiseuille(fluid: &str, collision: &str) -> String {
    format!(
        "[domain]\nunits = \"lattice\"\nnx = 4\nny = 64\n[boundary]\ny = \"wall\"\n\
         [fluid]\nviscosity = 0.1\nbody_force = [1e-5, 0.0]\n{fluid}\n\
         [run]\ncollision = \"{collision}\"\n"
    )
}

const BGK_WARNING: &str = "BGK relaxes every moment";

#[test]
fn check_warns_on_bgk_for_bingham_only() {
    // The shipped Bingham Poiseuille: zero-shear ν_app = ν_p + τ0·m/ρ = 8.1, τ = 3ν + 1/2.
    let (nu_p, tau0, m) = (0.1, 8e-5, 1e5);
    let bingham = format!("yield_stress = {tau0:e}\nregularization = {m:e}");
    let tau_plug = 3.0 * (nu_p + tau0 * m) + 0.5;

    let o = check(&poiseuille(&bingham, "bgk"));
    let err = stderr(&o);
    eprintln!("BGK + Bingham:\n{err}");
    assert_eq!(o.status.code(), Some(0), "a warning is not an error: {err}");
    let warning = err
        .lines()
        .find(|l| l.contains(BGK_WARNING))
        .unwrap_or_else(|| panic!("no BGK warning for BGK + Bingham:\n{err}"));
    assert!(warning.starts_with("warning: "), "{warning}");
    assert!(
        warning.contains(&format!("unyielded τ = {tau_plug:.1}"))
            && warning.contains("collision = \"mrt\""),
        "{warning}"
    );

    for (what, toml) in [
        ("MRT + Bingham", poiseuille(&bingham, "mrt")),
        ("BGK + Newtonian", poiseuille("", "bgk")),
    ] {
        let o = check(&toml);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "{what}: {err}");
        assert!(
            !err.contains(BGK_WARNING),
            "{what} warned about BGK:\n{err}"
        );
    }
}

/// SI units as in `dkt_newtonian.toml`: lattice ν = ν·dt/dx².
const DX: f64 = 1e-4;
const DT: f64 = 5e-4;

fn si_case(viscosity: f64) -> String {
    format!(
        "[domain]\nunits = \"si\"\nnx = 32\nny = 32\ndx = {DX:e}\ndt = {DT:e}\n\
         [fluid]\ndensity = 1000.0\nviscosity = {viscosity:e}\n"
    )
}

/// The SI viscosity giving s_ν = 1/(3ν + 1/2) in lattice units.
fn viscosity_for(s_nu: f64) -> f64 {
    (1.0 / s_nu - 0.5) / 3.0 * DX * DX / DT
}

#[test]
fn check_accepts_s_nu_1_98_and_rejects_1_99_naming_the_minimum_viscosity() {
    let o = check(&si_case(viscosity_for(1.98)));
    let err = stderr(&o);
    eprintln!("s_ν = 1.98:\n{err}");
    assert_eq!(
        o.status.code(),
        Some(0),
        "s_ν = 1.98 must be accepted: {err}"
    );
    assert!(err.contains("s_ν = 1.980"), "{err}");
    assert!(err.contains("close to 1/2"), "s_ν > 1.9 warns: {err}");

    // Exactly the threshold: the rule is s_ν ≥ 1.99 (src/case/validate.rs).
    let o = check(&si_case(viscosity_for(1.99)));
    let err = stderr(&o);
    eprintln!("s_ν = 1.99:\n{err}");
    assert_eq!(o.status.code(), Some(2), "s_ν = 1.99 is bad input: {err}");
    assert!(err.contains("`fluid.viscosity`"), "{err}");
    assert!(err.contains("too close to 1/2"), "{err}");
    let minimum = format!("need ν ≥ {:.4e} m²/s", viscosity_for(1.99));
    assert!(err.contains(&minimum), "expected {minimum:?} in\n{err}");

    // The minimum it names (5 digits) is accepted once rounded up: the boundary is at 1.99,
    // not anywhere between 1.98 and 1.99.
    let named: f64 = err[err.find("need ν ≥ ").unwrap() + "need ν ≥ ".len()..]
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    let o = check(&si_case(named * (1.0 + 1e-4)));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
}

/// `check` estimates the wall time from a measured speed probe: the line names the case's
/// steps × cells, a positive MLUPS, and the time they give (steps × cells / MLUPS, to the
/// rounding of the printed numbers).
#[test]
fn check_estimates_the_wall_time() {
    let o = check(&format!(
        "{}[run]\nsteps = 5000\nbackend = \"cpu\"\n",
        poiseuille("", "mrt").replace("[run]\ncollision = \"mrt\"\n", "")
    ));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("estimated wall time: 1 run × 5000 steps × 256 cells at "))
        .unwrap_or_else(|| panic!("no estimate in\n{err}"));
    let mlups: f64 = line
        .split(" at ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(mlups > 0.0, "{line}");
    let secs: f64 = line
        .rsplit("≈ ")
        .next()
        .and_then(|r| r.strip_suffix(" s"))
        .unwrap()
        .parse()
        .unwrap();
    let want = 5000.0 * 256.0 / (mlups * 1e6);
    // The printed MLUPS has 2 decimals and the seconds none: ±0.5 s plus the MLUPS rounding.
    assert!(
        (secs - want).abs() <= 0.5 + want * 0.005 / mlups,
        "{line}: {secs} s vs {want} s"
    );
}
