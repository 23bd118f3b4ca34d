//! Numerical stability at the extremes of the parameter range the validator accepts:
//! τ just above the rejection threshold (s_ν = 1.98), the paper's extreme Papanastasiou
//! parameter (m = 1e8 lattice, so ν_app reaches 200 and τ ≈ 600 in the plug), a fast vortex
//! (Ma ≈ 0.26), and the Newtonian limit of the Bingham kernel (τ0 → 0, its difference from
//! the Newtonian kernel within the analytic bounds of the apparent viscosity). Each run must
//! stay finite and still match its analytic solution within the stated tolerance. τ → 1/2
//! (τ = 0.503 and 0.51) also with walls (the Poiseuille start-up series), obstacles
//! (bounce-back and immersed blocks), a Bingham mortar (ideal Bingham plug flow) and discs
//! (settling, rising, contacts), each run through the run loop: stable with the mass kept to
//! f64 round-off and Mach under the guard's limit, or stopped by the guard naming step, cell
//! or disc and cause, never a non-finite output; a τ closer to 1/2 is refused as bad input.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::simulation::{Status, Summary};
use std::path::Path;

fn decay_rate_error(nu: f64, u0: f64, collision: &str, steps: (u64, u64)) -> f64 {
    let c = shipped(
        "taylor_green.toml",
        &[
            &format!("fluid.viscosity={nu}"),
            &format!("initial.amplitude={u0}"),
            &format!("run.collision=\"{collision}\""),
        ],
    );
    let n = c.domain.nx as f64;
    let expected = 2.0 * nu * 2.0 * (2.0 * std::f64::consts::PI / n).powi(2);
    let (_, mut s) = solver(&c, BackendChoice::Cpu);
    let energy = |s: &mut Box<dyn rockflow::backend::Solver>| -> f64 {
        let m = s.macroscopic().unwrap();
        m.velocity.iter().map(|u| u[0] * u[0] + u[1] * u[1]).sum()
    };
    s.advance(steps.0).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "unstable");
    let e1 = energy(&mut s);
    s.advance(steps.1 - steps.0).unwrap();
    assert!(s.check(0.5).unwrap().is_none(), "unstable");
    let e2 = energy(&mut s);
    let rate = (e1 / e2).ln() / (steps.1 - steps.0) as f64;
    (rate - expected).abs() / expected
}

/// τ = 0.5051 (s_ν = 1.98, just inside the accepted range) at Ma ≈ 0.09: MRT stays stable
/// and the decay rate is still within 6e-3.
#[test]
fn lowest_accepted_viscosity_stays_stable_and_accurate() {
    let nu = (1.0 / 1.98 - 0.5) / 3.0;
    let err = decay_rate_error(nu, 0.05, "mrt", (500, 5000));
    eprintln!("τ = 0.5051, MRT: decay-rate error {err:.2e}");
    // Measured 2.26e-3 (CPU); bound 2.7x.
    assert!(err < 6e-3, "decay-rate error {err:.3e}");
}

/// Ma ≈ 0.26: compressibility error O(Ma²) ≈ 7 %, the rate must be within 1.5e-2 still
/// (the vortex's own density field is initialised, so the error stays far below Ma²).
#[test]
fn fast_vortex_stays_stable() {
    for collision in ["mrt", "bgk"] {
        let err = decay_rate_error(0.05, 0.15, collision, (200, 1200));
        eprintln!("Ma 0.26, {collision}: decay-rate error {err:.2e}");
        // Measured 5.0e-3 (MRT), 4.9e-3 (BGK), CPU; bound 3x.
        assert!(err < 1.5e-2, "{collision}: decay-rate error {err:.3e}");
    }
}

/// The paper's regularisation m = 1e8 (ν_app up to 200 in the plug, s_ν ≈ 1.7e-3) with its
/// μ_p = 0.4 and τ0 = 2e-6: the plug is exactly the 2τ0/G = 16 cells whose stress is below
/// τ0, and the profile matches ideal Bingham (M = m G H/μ_p = 4e3, regularisation error
/// 0.875/M = 2.2e-4, see tests/poiseuille.rs) within 2e-3.
#[test]
fn paper_regularisation_is_stable_and_matches_ideal_bingham() {
    let c = shipped(
        "poiseuille_bingham.toml",
        &[
            "domain.nx=4",
            "fluid.viscosity=0.4",
            "fluid.yield_stress=2e-6",
            "fluid.regularization=1e8",
            "fluid.body_force=[2.5e-7,0]",
        ],
    );
    let (nx, ny) = (c.domain.nx, c.domain.ny);
    let (g, mu_p, tau0) = (2.5e-7, 0.4, 2e-6);
    let (_, m) = run_cpu(&c, 40000);
    let u = ux_profile(&m, nx, ny);
    let h = ny as f64 / 2.0;
    let y0 = tau0 / g;
    let ideal: Vec<f64> = (0..ny)
        .map(|y| {
            let s = (y as f64 + 0.5 - h).abs().max(y0);
            g / (2.0 * mu_p) * ((h * h - s * s) - 2.0 * y0 * (h - s))
        })
        .collect();
    let err = rel_l2(&u, &ideal);
    let plug_cells = m
        .yielded
        .iter()
        .take(nx * ny)
        .step_by(nx)
        .filter(|y| !**y)
        .count();
    eprintln!("m = 1e8: L2 vs ideal Bingham {err:.2e}, unyielded cells in a column {plug_cells} (ideal 16)");
    // Measured 9.6e-4 (CPU); bound 2.1x.
    assert!(err < 2e-3, "L2 vs ideal {err:.3e}");
    // The cells nearest the yield surfaces have centres 0.5 cell from it, where the stress
    // G·s differs from τ0 by G/2 = 6 % of τ0: far beyond the lattice error, so exactly 2·y0.
    assert_eq!(
        plug_cells,
        (2.0 * y0).round() as usize,
        "plug of {plug_cells} cells"
    );
}

/// τ0 → 0: the Bingham kernel converges to the Newtonian one, by the amount its apparent
/// viscosity predicts. μ_app − μ_p = τ0 (1 − e^{−m γ̇})/γ̇ lies between its value at the
/// wall shear rate γ̇_w = G H/(2μ_p) and its zero-shear limit τ0·m; in Poiseuille flow
/// u(s) = ∫ G s'/μ_app ds', so the relative slow-down of every cell, hence the relative L2
/// difference, lies between ε_lo/(1 + ε_lo) and ε_hi, ε = (μ_app − μ_p)/μ_p.
#[test]
fn vanishing_yield_stress_recovers_newtonian() {
    let newtonian = shipped("poiseuille_newtonian.toml", &["run.precision=\"f64\""]);
    let (nx, ny) = (newtonian.domain.nx, newtonian.domain.ny);
    let (_, a) = run_cpu(&newtonian, 20000);
    let (tau0, m) = (1e-12, 1e4);
    let mut c = newtonian.clone();
    c.fluid.yield_stress = tau0;
    c.fluid.regularization = Some(m);
    let (_, b) = run_cpu(&c, 20000);
    let err = rel_l2(&ux_profile(&b, nx, ny), &ux_profile(&a, nx, ny));
    let f = &newtonian.fluid;
    let mu_p = f.plastic_viscosity() * f.density;
    let gamma_wall = f.body_force[0] * f.density * ny as f64 / (2.0 * mu_p);
    let eps_lo = tau0 * (1.0 - (-m * gamma_wall).exp()) / gamma_wall / mu_p;
    let eps_hi = tau0 * m / mu_p;
    eprintln!(
        "τ0 = 1e-12 vs Newtonian: {err:.2e}, analytic bounds [{:.2e}, {eps_hi:.2e}]",
        eps_lo / (1.0 + eps_lo)
    );
    // Analytic bounds; f64 round-off (~1e-15) is negligible next to them. Measured 5.3e-8.
    assert!(
        err > eps_lo / (1.0 + eps_lo) && err < eps_hi,
        "{err:.3e} outside [{:.3e}, {eps_hi:.3e}]",
        eps_lo / (1.0 + eps_lo)
    );
}

// τ → 1/2 with walls, obstacles, a Bingham mortar and discs. The validator accepts
// s_ν < 1.99 (τ > 0.50251); the runs below sit at τ = 0.503 (s_ν = 1.988) and τ = 0.51. Each
// run either completes stable and physical or is stopped by the guard (exit 3) naming the
// step and the cell or disc and the cause; never a non-finite number in an output, never a
// completed status after a blow-up.

/// Lattice ν of relaxation time `tau`.
fn nu_of_tau(tau: f64) -> f64 {
    (tau - 0.5) / 3.0
}

/// f64 round-off of the mass over `steps`: a step changes Σf only by rounding in each cell's
/// sums of 9 populations (collision, forcing, streaming), a relative error of at most
/// (n − 1)u = 8u per sum of n = 9 positive terms (Higham 2002, §4.2), u = 2⁻⁵³, and the steps'
/// errors add. Measured (CPU, f64): 0 to the last bit in every run below, so a leak of one
/// part in 10¹⁰ of the mass fails.
fn mass_round_off(steps: u64) -> f64 {
    steps as f64 * 8.0 * f64::EPSILON / 2.0
}

/// Whether the run completed; asserts the contract either way (module comment above).
fn assert_stable_or_stopped(what: &str, s: &Summary, dir: &Path, steps: u64, tau: f64) -> bool {
    assert_eq!(non_finite_output(dir), None, "{what}: a non-finite output");
    assert!((s.tau - tau).abs() < 1e-9, "{what}: τ = {}", s.tau);
    match s.status {
        Status::Completed => {
            eprintln!(
                "{what}: completed, mass drift {:.1e} (round-off bound {:.1e}), Mach {:.3}",
                s.mass_relative_drift,
                mass_round_off(steps),
                s.max_mach
            );
            assert_eq!(s.steps_done, steps, "{what}");
            assert!(
                s.mass_relative_drift.abs() <= mass_round_off(steps),
                "{what}: mass drift {:e}",
                s.mass_relative_drift
            );
            // The guard's limit (run.max_mach = 0.5), evaluated on the written moments.
            assert!(s.max_mach <= 0.5, "{what}: Mach {}", s.max_mach);
            true
        }
        Status::Unstable => {
            eprintln!("{what}: stopped: {}", s.message);
            let step = s.unstable_step.expect("the step is named");
            assert!(
                step <= steps && s.steps_done == step - 1,
                "{what}: {}",
                s.message
            );
            assert!(
                s.unstable_cell.is_some() || s.unstable_disc.is_some(),
                "{what}: neither cell nor disc named: {}",
                s.message
            );
            assert!(s.message.contains(&format!("step {step}")), "{}", s.message);
            assert!(
                ["Mach", "NaN", "density", "overlaps", "outside"]
                    .iter()
                    .any(|c| s.message.contains(c)),
                "{what}: no cause in {}",
                s.message
            );
            false
        }
        other => panic!("{what}: status {other:?}: {}", s.message),
    }
}

/// A periodic-x column between walls at y = 0 and ny (half-way bounce-back), f64.
fn walled_column(nx: usize, ny: usize, nu: f64, g: f64, steps: u64, extra: &str) -> String {
    format!(
        "[domain]\nnx = {nx}\nny = {ny}\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\
         [fluid]\nviscosity = {nu:e}\nbody_force = [{g:e}, 0.0]\n{extra}\n\
         [run]\nsteps = {steps}\nprecision = \"f64\"\ncheck_every = 500\n"
    )
}

/// Start-up of plane Poiseuille flow from rest between walls at 0 and H (the Fourier series
/// of the diffusion equation; Batchelor 1967, §4.3):
///   u(y, t) = g y (H − y)/(2ν) − Σ_{n odd} 4 g H²/(ν π³ n³) sin(nπy/H) e^{−n²π²νt/H²}.
fn poiseuille_start_up(y: f64, t: f64, h: f64, nu: f64, g: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let transient: f64 = (1..2000)
        .step_by(2)
        .map(|n| {
            let n = n as f64;
            4.0 * g * h * h / (nu * pi.powi(3) * n.powi(3))
                * (n * pi * y / h).sin()
                * (-(n * pi / h).powi(2) * nu * t).exp()
        })
        .sum();
    g * y * (h - y) / (2.0 * nu) - transient
}

#[test]
fn walls_at_tau_near_one_half_follow_the_poiseuille_start_up() {
    // H = 16, 20 000 steps: ν t/H² = 0.08 at τ = 0.503, the wall layers √(νt) ≈ 4.5 cells
    // thick; g = 2e-6 keeps u ≤ g t = 0.04 (Ma 0.07).
    let (ny, steps, g) = (16, 20_000u64, 2e-6);
    for tau in [0.503, 0.51] {
        let nu = nu_of_tau(tau);
        let what = format!("walls, τ = {tau}");
        let ux = completed_column(&what, &walled_column(4, ny, nu, g, steps, ""), tau);
        let exact: Vec<f64> = (0..ny)
            .map(|y| poiseuille_start_up(y as f64 + 0.5, steps as f64, ny as f64, nu, g))
            .collect();
        let err = rel_l2(&ux, &exact);
        eprintln!("{what}: start-up profile L2 error {err:.2e}");
        // Measured (CPU, f64): 5.0e-3 at τ = 0.503, 4.8e-3 at τ = 0.51; bound 2.4×.
        assert!(err < 1.2e-2, "{what}: L2 error {err:.3e}");
    }
}

/// Runs a `walled_column` case, asserts the contract and that it completed, and returns
/// u_x over the column x = 0 of its final field file.
fn completed_column(what: &str, text: &str, tau: f64) -> Vec<f64> {
    let c = case(text, &[]);
    let (nx, ny, steps) = (c.domain.nx, c.domain.ny, c.run.steps);
    let (s, dir) = run_in_folder(text, BackendChoice::Cpu);
    assert!(
        assert_stable_or_stopped(what, &s, dir.path(), steps, tau),
        "{what}: stopped"
    );
    let f = rockflow::output::vti::read_vti(&dir.path().join("fields/final.vti")).unwrap();
    let v = f
        .arrays
        .iter()
        .find(|a| a.name == "velocity")
        .expect("velocity array");
    (0..ny).map(|y| v.data[3 * y * nx]).collect()
}

#[test]
fn obstacles_at_tau_near_one_half_keep_the_contract() {
    // A square block (bounce-back cells, then the same block immersed: ε cells) in a forced
    // walled channel, 6 000 steps: the flow around it reaches u ≈ g t = 0.06, a block
    // Reynolds number u·8/ν ≈ 480 at τ = 0.503.
    let block = "[[obstacles]]\nshape = \"rectangle\"\nx0 = 20.0\ny0 = 8.0\nx1 = 28.0\ny1 = 16.0\n";
    let steps = 6000;
    for (tau, coupling) in [
        (0.503, "bounce_back"),
        (0.503, "immersed"),
        (0.51, "immersed"),
    ] {
        let extra = format!("{block}[coupling]\nobstacles = \"{coupling}\"\n");
        let text = walled_column(60, 24, nu_of_tau(tau), 1e-5, steps, &extra);
        let (s, dir) = run_in_folder(&text, BackendChoice::Cpu);
        assert_stable_or_stopped(
            &format!("block ({coupling}), τ = {tau}"),
            &s,
            dir.path(),
            steps,
            tau,
        );
    }
}

#[test]
fn bingham_mortar_at_tau_near_one_half_matches_ideal_bingham() {
    // Plastic viscosity at τ_p = 0.503 (ν_p = 1e-3) and 0.51: G = 1e-6, H = 24, τ0 = 9e-6, so
    // a plug of half-width y0 = τ0/G = 9 and yielded layers 3 cells thick. m = 1e6: the
    // plug's apparent viscosity τ0·m = 9 lets it creep by G y0²/(2 τ0 m) relative to its
    // edge, μ_p y0/(m G (H/2 − y0)²) = 1.0e-3 (τ_p = 0.503) and 3.3e-3 (0.51) of the plug
    // speed. The plug's inertia over the layers' resistance, ρ y0 δ/μ_p = 27 000 steps at
    // τ_p = 0.503, sets the approach to the steady state; 150 000 steps are 5.6 of them.
    let (ny, steps, g, tau0) = (24, 150_000u64, 1e-6, 9e-6);
    for tau in [0.503, 0.51] {
        let nu = nu_of_tau(tau);
        let bingham = format!("yield_stress = {tau0:e}\nregularization = 1e6");
        let what = format!("Bingham, τ_p = {tau}");
        let u = completed_column(&what, &walled_column(4, ny, nu, g, steps, &bingham), tau);
        let (h, y0) = (ny as f64 / 2.0, tau0 / g);
        let ideal: Vec<f64> = (0..ny)
            .map(|y| {
                let r = (y as f64 + 0.5 - h).abs().max(y0);
                g / (2.0 * nu) * ((h * h - r * r) - 2.0 * y0 * (h - r))
            })
            .collect();
        let err = rel_l2(&u, &ideal);
        let plug = (u[ny / 2] - ideal[ny / 2]) / ideal[ny / 2];
        eprintln!("{what}: L2 vs ideal Bingham {err:.2e}, plug speed {plug:+.2e}");
        // Measured (CPU, f64): L2 1.68e-2 (τ_p = 0.503) and 1.54e-2 (0.51), from the 3-cell
        // yielded layers (the wall cells 9 % low); plug speed −0.39 % and +0.69 % (the creep
        // above and the layers' error). Bounds 2.4× and 2.9×.
        assert!(err < 4e-2, "{what}: L2 vs ideal Bingham {err:.3e}");
        assert!(plug.abs() < 2e-2, "{what}: plug speed off by {plug:+.3e}");
    }
}

#[test]
fn discs_at_tau_near_one_half_keep_the_contract() {
    // A heavy disc settling towards a fixed rock below it in a walled box, and a light one
    // rising, at τ = 0.503 and 0.51: wakes at disc Reynolds numbers of tens to hundreds.
    let steps = 4000;
    for tau in [0.503, 0.51] {
        let text = format!(
            "[domain]\nnx = 40\nny = 80\n[boundary]\nx = \"wall\"\ny = \"wall\"\n\
             [fluid]\nviscosity = {:e}\n[dem]\ngravity = [0.0, -1e-4]\n\
             [run]\nsteps = {steps}\nprecision = \"f64\"\ncheck_every = 200\n\
             [[particles]]\nx = 14.0\ny = 60.0\nradius = 5.0\ndensity = 2.0\n\
             [[particles]]\nx = 28.0\ny = 20.0\nradius = 4.0\ndensity = 0.5\n\
             [[particles]]\nx = 20.0\ny = 35.0\nradius = 4.0\nfixed = true\n",
            nu_of_tau(tau)
        );
        let (s, dir) = run_in_folder(&text, BackendChoice::Cpu);
        let what = format!("discs, τ = {tau}");
        if assert_stable_or_stopped(&what, &s, dir.path(), steps, tau) {
            // Completed: the discs stayed in the box and below the Mach limit (the guard's
            // checks on every row written).
            let csv = std::fs::read_to_string(dir.path().join("particles.csv")).unwrap();
            assert!(csv.lines().count() > 3, "{what}: {csv}");
        }
        // The binary agrees: exit 0 only for a completed run, 3 for a stopped one.
        let case = dir.path().join("case.toml");
        std::fs::write(&case, &text).unwrap();
        let out = dir.path().join("bin");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rockflow"))
            .args([
                "run",
                case.to_str().unwrap(),
                "--quiet",
                "--out",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let want = if s.status == Status::Completed { 0 } else { 3 };
        assert_eq!(
            o.status.code(),
            Some(want),
            "{what}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(non_finite_output(&out), None, "{what}: binary outputs");
    }
}

#[test]
fn tau_closer_to_one_half_than_accepted_is_bad_input() {
    // τ = 0.5005 (s_ν = 1.998) is past the validator's s_ν < 1.99: refused before any step,
    // naming the field and the smallest viscosity allowed.
    let text = walled_column(4, 16, nu_of_tau(0.5005), 1e-6, 10, "");
    let err = rockflow::scene::case_from_toml(&text, Path::new("near_half.toml"), &[])
        .expect_err("τ = 0.5005 is refused");
    let msg = err.to_string();
    assert!(
        msg.contains("near_half.toml") && msg.contains("fluid.viscosity") && msg.contains("ν ≥"),
        "{msg}"
    );
}
