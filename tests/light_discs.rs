//! Discs lighter than the fluid (issue 23, item 1), which the virtual mass of `dem::integrate`
//! (Schwarz, Kempe & Fröhlich 2015) keeps stable: in the Newtonian 48 × 240 box of
//! `cases/settling_bingham.toml` (R = 6, ν = 0.1, g = 1.94e-5, Re ≈ 0.06) a disc of
//! ρ_p/ρ_f = 0.5 rises at the speed its mirror image, ρ_p/ρ_f = 1.5, settles at (the same
//! |ρ_p − ρ_f|, so the same drag balance), and both match Faxén's wall-corrected drag as the
//! settling tests do (tests/settling_bingham.rs); ρ_p/ρ_f = 0.3, the lightest supported, rises
//! stably at its Faxén speed on the CPU and the GPU alike; below 0.3 `check` refuses the case.

mod common;
use common::*;
use rockflow::case::BackendChoice;

/// Faxén's drag F/(μU) on a disc midway between walls, k = d/W (tests/particles.rs).
fn faxen_drag_coefficient(k: f64) -> f64 {
    4.0 * std::f64::consts::PI
        / ((1.0 / k).ln() - 0.9157 + 1.7244 * k.powi(2) - 1.7302 * k.powi(4) + 2.4056 * k.powi(6)
            - 4.5913 * k.powi(8))
}

/// Faxén's terminal speed of a disc of density `rho_p` in the case's box (ρ_f = 1):
/// |ρ_p − ρ_f| g π R² / (ν F/(μU)).
fn faxen_speed(rho_p: f64) -> f64 {
    let weight = (rho_p - 1.0f64).abs() * 1.94e-5 * std::f64::consts::PI * 36.0;
    weight / (0.1 * faxen_drag_coefficient(12.0 / 48.0))
}

/// The disc's mean vertical speed over steps [`FROM`, `TO`] (positive up) and whether the
/// guard passed at every 1000th step, for density `rho_p` starting at height `y0`.
const FROM: u64 = 4000;
const TO: u64 = 8000;
fn mean_vertical_speed(rho_p: f64, y0: f64, backend: BackendChoice) -> f64 {
    let c = shipped(
        "settling_bingham.toml",
        &[
            "fluid.yield_stress=0",
            &format!("particles.0.density={rho_p}"),
            &format!("particles.0.y={y0}"),
        ],
    );
    let (_, mut s) = solver(&c, backend);
    let mut y_from = f64::NAN;
    for step in (1000..=TO).step_by(1000) {
        s.advance(1000).unwrap();
        let bad = s.check(c.run.max_mach).unwrap();
        assert!(
            bad.is_none(),
            "ρ_p = {rho_p}, {backend:?}: unstable at step {step}: {bad:?}"
        );
        let p = s.particle_rows()[0];
        assert!(
            p.vel.iter().chain(&p.force).all(|v| v.is_finite()),
            "ρ_p = {rho_p}: {p:?}"
        );
        if step == FROM {
            y_from = p.pos[1];
        }
    }
    // The mean over 4000 steps (two cells of travel) averages out the ripple of the disc
    // crossing cells (±0.3 % step to step).
    (s.particle_rows()[0].pos[1] - y_from) / (TO - FROM) as f64
}

/// The light disc starts at 1/4 of the height, its mirror at 3/4: the same distances to the
/// walls ahead and behind. By step 4000 (11 viscous times R²/ν) both have reached their
/// terminal speeds, set by the same drag balance, so they may differ only by what is left of
/// the transient, in which the two inertias differ. Measured: rise 5.0671e-4, settle
/// 5.0674e-4 cells/step (relative difference 5.7e-5); Faxén 4.9947e-4 (errors 1.45e-2, the
/// settling tests' 1.46e-2).
#[test]
fn light_disc_rises_as_fast_as_its_mirror_settles() {
    let rise = mean_vertical_speed(0.5, 60.0, BackendChoice::Cpu);
    let settle = -mean_vertical_speed(1.5, 180.0, BackendChoice::Cpu);
    let faxen = faxen_speed(0.5);
    let mirror = (rise - settle).abs() / settle;
    let (e_rise, e_settle) = ((rise - faxen) / faxen, (settle - faxen) / faxen);
    eprintln!(
        "ρ_p/ρ_f = 0.5 rises at {rise:.5e}, 1.5 settles at {settle:.5e} (relative difference \
         {mirror:.2e}); Faxén {faxen:.5e}: errors {e_rise:+.3e}, {e_settle:+.3e}"
    );
    assert!(rise > 0.0, "the light disc must rise: {rise:.4e}");
    // 1e-3 is 17× the measured difference, and a fourteenth of the lattice's own error
    // against Faxén, which the mirror comparison cancels.
    assert!(mirror < 1e-3, "rise {rise:.5e} vs settle {settle:.5e}");
    // The settling tests' bound: 3× their measured 1.46e-2.
    assert!(e_rise.abs() < 4.4e-2, "rise vs Faxén: {e_rise:.3e}");
}

/// ρ_p/ρ_f = 0.3, the lightest supported: stable and rising at Faxén's speed on the CPU
/// (measured 7.0941e-4 against Faxén 6.9926e-4, error 1.45e-2; bound 3× as above) and on the
/// GPU with the same speed (lavapipe: 1.9e-8 relative; bound 1e-4, the f32 round-off of 8000
/// steps with margin).
#[test]
fn lightest_supported_disc_rises_stably_on_both_backends() {
    let mut backends = vec![BackendChoice::Cpu];
    if gpu_available() {
        backends.push(BackendChoice::Gpu);
    }
    let faxen = faxen_speed(0.3);
    let speeds: Vec<f64> = backends
        .iter()
        .map(|&b| mean_vertical_speed(0.3, 60.0, b))
        .collect();
    eprintln!("ρ_p/ρ_f = 0.3: rise {speeds:?} ({backends:?}), Faxén {faxen:.5e}");
    let err = (speeds[0] - faxen) / faxen;
    assert!(err.abs() < 4.4e-2, "CPU rise vs Faxén: {err:.3e}");
    for (b, v) in backends.iter().zip(&speeds).skip(1) {
        let diff = (v - speeds[0]).abs() / speeds[0];
        assert!(
            diff < 1e-4,
            "{b:?} rises at {v:.6e}, the CPU at {:.6e}",
            speeds[0]
        );
    }
}

/// Below ρ_p/ρ_f = 0.3 `check` exits 2 naming the field, the ratio and the limit, for a
/// disc of the case and for a generated scene's aggregates; 0.3 itself is accepted.
#[test]
fn discs_below_the_supported_ratio_are_refused() {
    let check = |sets: &[&str]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"));
        c.arg("check").arg(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/settling_bingham.toml"),
        );
        for s in sets {
            c.arg("--set").arg(s);
        }
        let out = c.output().unwrap();
        let text = String::from_utf8_lossy(&out.stderr).to_string();
        (out.status.code(), text)
    };
    let (code, text) = check(&["particles.0.density=0.29"]);
    assert_eq!(code, Some(2), "{text}");
    for needed in ["particles[0].density", "0.290", "0.3"] {
        assert!(
            text.contains(needed),
            "the message must name {needed}: {text}"
        );
    }
    let (code, text) = check(&["particles.0.density=0.3"]);
    assert_eq!(code, Some(0), "{text}");
    let (code, text) = check(&["fluid.density=2.0", "particles.0.density=0.5"]);
    assert_eq!(code, Some(2), "ρ_p/ρ_f = 0.25: {text}");
    assert!(text.contains("0.250"), "{text}");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/single_channel.toml");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
        .arg("check")
        .arg(scene)
        .args(["--set", "scene.particle_density=0.2"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.contains("scene.particle_density") && text.contains("0.200"),
        "{text}"
    );
}
