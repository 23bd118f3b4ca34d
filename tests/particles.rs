//! Coupled fluid–particle guarantees (CPU backend unless stated): a disc settling at low
//! Reynolds number in a tall closed box reaches the terminal velocity predicted by Faxén's
//! wall-corrected drag for a disc midway between walls, F/(μU) = 4π/[ln(1/k) − 0.9157 +
//! 1.7244k² − 1.7302k⁴ + 2.4056k⁶ − 4.5913k⁸], k = d/W, and the hydrodynamic force then
//! balances the buoyancy-reduced weight; the error against Faxén falls strictly from R = 4 to
//! 6 to 8, both for the settling disc and for a disc held at constant velocity; a disc twice
//! as dense as the fluid, in a periodic box driven by a uniform body acceleration, is dragged
//! into co-acceleration with the fluid by the hydrodynamic force the momentum budget demands
//! (CPU and GPU), and a neutrally buoyant one feels no net hydrodynamic force and moves with
//! the fluid; a case with only fixed rocks runs without moving them. Each tolerance is stated
//! at its assertion.

mod common;
use common::*;

fn faxen_drag_coefficient(k: f64) -> f64 {
    4.0 * std::f64::consts::PI
        / ((1.0 / k).ln() - 0.9157 + 1.7244 * k.powi(2) - 1.7302 * k.powi(4) + 2.4056 * k.powi(6)
            - 4.5913 * k.powi(8))
}

/// A disc of density 2 settling in a closed box 8R × 40R from 0.75 of its height, with
/// g ∝ 1/R² (the same terminal velocity at every R: Re = 0.08, 0.12, 0.16 at R = 4, 6, 8)
/// and 25 000 (R/6)² steps, long enough to reach the terminal velocity. R = 6 is the
/// 48 × 240 box of docs/validation.md and docs/light-discs.md.
struct Settled {
    /// Settling speed (cells/step).
    speed: f64,
    /// Its relative error against Faxén.
    error: f64,
    /// |F_y / (buoyant weight) − 1|.
    balance: f64,
    /// Sideways drift of the centred disc (cells).
    drift: f64,
}

fn settle(r: f64, method: &str) -> Settled {
    let (w, h) = (8.0 * r, 40.0 * r);
    let (nu, drho) = (0.1, 1.0);
    let g = 1.94e-5 * 36.0 / (r * r);
    let c = case(
        &format!(
            "[domain]\nnx = {w}\nny = {h}\n[boundary]\nx = \"wall\"\ny = \"wall\"\n[fluid]\nviscosity = {nu}\n\
             [[particles]]\nx = {}\ny = {}\nradius = {r}\ndensity = 2.0\n[dem]\ngravity = [0.0, -{g}]\n",
            w / 2.0,
            0.75 * h
        ),
        &[&format!("coupling.solid_fraction=\"{method}\"")],
    );
    let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    s.advance((25000.0 * r * r / 36.0) as u64).unwrap();
    let p = s.particle_rows()[0];
    assert!(p.vel[1] < 0.0, "R = {r}, {method}: the disc must sink");
    let weight = drho * std::f64::consts::PI * r * r * g;
    let faxen = weight / (nu * faxen_drag_coefficient(2.0 * r / w));
    let out = Settled {
        speed: -p.vel[1],
        error: (-p.vel[1] - faxen).abs() / faxen,
        balance: (p.force[1] - weight).abs() / weight,
        drift: p.pos[0] - w / 2.0,
    };
    eprintln!(
        "R = {r}, {method}: U = {:.4e}, Faxén {faxen:.4e}, error {:.3e}, Re {:.3}, \
         force/weight − 1 = {:.2e}, x drift {:.2e}",
        out.speed,
        out.error,
        out.speed * 2.0 * r / nu,
        out.balance,
        out.drift
    );
    out
}

/// The R = 6 sampled-ε run, shared by the two tests that need it (computed once).
fn settled_r6() -> &'static Settled {
    static R6: std::sync::OnceLock<Settled> = std::sync::OnceLock::new();
    R6.get_or_init(|| settle(6.0, "sampled"))
}

#[test]
fn settling_disc_reaches_faxen_terminal_velocity() {
    let linear = settle(6.0, "linear");
    // (method, run, velocity tolerance, balance tolerance): measured errors vs Faxén 1.52e-2
    // (sampled), 1.90e-2 (linear); |F/W − 1| 5.7e-4 (sampled), 4.9e-5 (linear); bounds ≈ 3×.
    for (method, s, tol_u, tol_f) in [
        ("sampled", settled_r6(), 4.5e-2, 1.7e-3),
        ("linear", &linear, 5.5e-2, 1.5e-4),
    ] {
        assert!(
            s.error < tol_u,
            "{method}: terminal velocity off by {:.3e}",
            s.error
        );
        assert!(
            s.balance < tol_f,
            "{method}: drag does not balance the weight ({:.3e})",
            s.balance
        );
        // A centred disc falls straight; the drift is round-off only (measured 3.0e-8 sampled,
        // 5.5e-8 linear, f32 fluid): 1e-6 leaves room for round-off growth across platforms.
        assert!(
            s.drift.abs() < 1e-6,
            "{method}: a centred disc must fall straight (drift {:.2e})",
            s.drift
        );
    }
}

#[test]
fn fixed_rocks_never_move() {
    let c = case(
        r#"
[domain]
nx = 60
ny = 30
[boundary]
y = "wall"
[fluid]
viscosity = 0.1
body_force = [1e-5, 0.0]
[[particles]]
x = 20.0
y = 15.0
radius = 5.0
fixed = true
"#,
        &[],
    );
    let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
    s.advance(2000).unwrap();
    let p = s.particle_rows()[0];
    assert_eq!(p.pos, [20.0, 15.0]);
    assert!(
        p.force[0] > 0.0,
        "the flow pushes the rock downstream: fx = {}",
        p.force[0]
    );
}

/// The settling test at R = 4, 6 and 8 (same k = d/W = 0.25, Re ≤ 0.16): the error against
/// Faxén falls strictly as the disc is resolved better, at least at first order in R.
#[test]
fn settling_drag_error_falls_with_resolution() {
    let e4 = settle(4.0, "sampled").error;
    let e6 = settled_r6().error;
    let e8 = settle(8.0, "sampled").error;
    let order = (e4 / e8).log2();
    eprintln!("errors R = 4, 6, 8: {e4:.3e}, {e6:.3e}, {e8:.3e}; observed order {order:.2}");
    assert!(
        e4 > e6 && e6 > e8,
        "error must fall strictly with resolution: {e4:.3e}, {e6:.3e}, {e8:.3e}"
    );
    // Measured 8.1e-3 at R = 8; bound ≈ 3×.
    assert!(e8 < 2.4e-2, "R = 8 error {e8:.3e}");
    // Measured order 2.1 (3.5e-2 → 8.1e-3); the bound asks for at least first order.
    assert!(order > 1.0, "observed order {order:.2} from R = 4 to 8");
}

/// Drag on a disc held at constant velocity U on the centreline of a long closed channel,
/// W = 2R/k (in the disc's frame: a fixed disc in a channel whose walls move past it, with
/// zero mean flux far away, Faxén's setting). The immersed-boundary force, summed over the
/// covered cells, must oppose the motion and match F/(μU) of Faxén, and the error must fall
/// strictly from R = 4 to 6 to 8.
fn prescribed_disc_drag_error(r: f64, k: f64) -> f64 {
    prescribed_disc_drag(r, k, 1.0) / (0.1 * (2.5e-4 * 6.0 / r) * faxen_drag_coefficient(k)) - 1.0
}

/// The drag F_y of [`prescribed_disc_drag_error`]'s set-up with the disc covering the lattice
/// with radius r_h·R (`coupling.hydraulic_radius`), the channel sized by R.
fn prescribed_disc_drag(r: f64, k: f64, r_h: f64) -> f64 {
    use rockflow::fluid::cpu::CpuSolver;
    use rockflow::fluid::imb::{rasterize, total_forces, DiscState};
    let nu = 0.1;
    let w = (2.0 * r / k).round();
    let h = 6.0 * w;
    let c = case(
        &format!(
            "[domain]\nnx = {w}\nny = {h}\n[boundary]\nx = \"wall\"\ny = \"wall\"\n[fluid]\nviscosity = {nu}\n"
        ),
        &[],
    );
    let scene = rockflow::scene::Scene::build(&c, std::path::Path::new("<test>")).unwrap();
    let mut s: CpuSolver<f64> =
        CpuSolver::new(scene.geometry.clone(), &scene.derived.model, &scene.initial);
    // Re = U·2R/ν = 0.06; the flow settles over a viscous time of a few W²/ν.
    let u = -2.5e-4 * 6.0 / r;
    let mut disc = DiscState {
        pos: [w / 2.0, 0.8 * h],
        vel: [0.0, u],
        omega: 0.0,
        radius: r_h * r,
    };
    let steps = (1.2 * w * w / nu) as usize;
    let mut force = [0.0; 3];
    for _ in 0..steps {
        s.discs = vec![disc];
        s.coverage = rasterize(
            &s.discs,
            &s.geometry,
            rockflow::case::SolidFractionMethod::Sampled,
            4,
        );
        s.step(1);
        force = total_forces(&s.coverage, 1)[0];
        disc.pos[1] += u;
    }
    let expected = nu * u.abs() * faxen_drag_coefficient(k);
    let err = (force[1] - expected).abs() / expected;
    eprintln!(
        "R = {r}, k = {k}: F_y = {:.4e} (U = {u:.2e}), Faxén {expected:.4e}, error {err:.2e}, F_x = {:.1e}, torque {:.1e}",
        force[1], force[0], force[2]
    );
    assert!(
        force[1] > 0.0,
        "the drag must oppose the disc's (downward) motion"
    );
    // Round-off only (f64 solver, mirror-symmetric set-up): measured |F_x|/F_y ≤ 2e-16;
    // 1e-12 leaves room for round-off growth over the run.
    assert!(
        force[0].abs() < 1e-12 * force[1],
        "a centred disc feels no side force: F_x = {:.2e}",
        force[0]
    );
    let _ = err;
    force[1]
}

#[test]
fn prescribed_disc_drag_matches_faxen_and_improves_with_resolution() {
    let errors: Vec<f64> = [4.0, 6.0, 8.0]
        .iter()
        .map(|&r| prescribed_disc_drag_error(r, 0.25).abs())
        .collect();
    // Measured 2.79e-2, 1.50e-2, 7.99e-3 at R = 4, 6, 8; bounds ≈ 3×.
    for (e, tol, r) in [
        (errors[0], 8.4e-2, 4),
        (errors[1], 4.5e-2, 6),
        (errors[2], 2.4e-2, 8),
    ] {
        assert!(e < tol, "R = {r}: error {e:.3e}");
    }
    assert!(
        errors[0] > errors[1] && errors[1] > errors[2],
        "error must fall strictly with resolution: {errors:?}"
    );
}

/// The hydraulic radius (`coupling.hydraulic_radius`): a disc of contact radius R = 4 covering
/// the lattice with r_h·R feels the drag of the smaller disc. Against Faxén's drag for R
/// (k = 2R/W = 0.25) the error grows as r_h falls; against Faxén for the disc the fluid sees
/// (k = 2 r_h R/W) it stays at the resolution error of r_h·R cells.
/// Measured (R = 4): F/F_Faxén(R) − 1 = −2.8e-2, −17.9 %, −27.7 % at r_h = 1, 0.9, 0.8;
/// against Faxén(r_h·R): −2.8e-2, −5.4e-2, −3.9e-2.
#[test]
fn hydraulic_radius_drag_follows_the_covered_disc() {
    let (r, k) = (4.0, 0.25);
    let faxen = |k: f64| 0.1 * (2.5e-4 * 6.0 / r) * faxen_drag_coefficient(k);
    let rows: Vec<(f64, f64, f64)> = [1.0, 0.9, 0.8]
        .iter()
        .map(|&rh| {
            let f = prescribed_disc_drag(r, k, rh);
            let (e_r, e_rh) = (f / faxen(k) - 1.0, f / faxen(rh * k) - 1.0);
            eprintln!(
                "r_h = {rh}: F = {f:.4e}, vs Faxén(R) {e_r:+.3e}, vs Faxén(r_h R) {e_rh:+.3e}"
            );
            (f, e_r, e_rh)
        })
        .collect();
    assert!(
        rows[0].0 > rows[1].0 && rows[1].0 > rows[2].0,
        "drag falls with r_h"
    );
    for (f, _, e_rh) in &rows {
        assert!(*f > 0.0);
        // Resolution error of the covered disc (largest measured 5.4e-2): bound 0.15 (2.8×).
        assert!(e_rh.abs() < 0.15, "vs Faxén(r_h R): {e_rh:.3e}");
    }
}

/// A disc in a fully periodic box whose fluid is driven by a uniform body acceleration a
/// (standing for a pressure gradient). The fluid is forced with weight 1 − B, the disc takes
/// the shielded share Σ B·ρ·a through its hydrodynamic force F (`fluid::imb`) and the
/// pressure-gradient force ρ_f·a·V directly (`DemParams::fluid_acceleration`), so the whole
/// system — the lattice fluid of mass M = Σρ (the fluid inside the disc included) and the
/// disc of mass ρ_p·V — receives exactly (M + ρ_f·V)·a per step. At long times no relative
/// motion is left (the slip relaxes with the box's slowest viscous mode, L²/(4π²ν) ≈ 350
/// steps here; added mass plays no part once the relative acceleration is gone), so fluid and
/// disc share one acceleration
///   a' = a·(M + ρ_f·V)/(M + ρ_p·V),
/// and the disc's equation ρ_p·V·a' = F + ρ_f·V·a leaves the hydrodynamic force
///   F = (ρ_p − ρ_f)·V·a·M/(M + ρ_p·V),
/// which tends to (ρ_p − ρ_f)·V·a in an unbounded fluid (M → ∞) and vanishes only when
/// ρ_p = ρ_f. With ρ_p = 2ρ_f the disc reaches a' only if the fluid drags it there: with no
/// fluid-to-disc force it would accelerate at a·ρ_f/ρ_p = a/2. Checked by mutation: zeroing
/// the force in `ParticleSystem::apply_forces` (disc acceleration off a' by 48 %) or dropping
/// the shielded share B·ρ·a in `fluid::imb` (F off by 9.4 %, accelerations by 4.5 %) fails
/// this test. The neutrally buoyant disc moves with the fluid (a' = a, F = 0); that case
/// alone would pass with no coupling at all. Lighter discs are not tested: ρ_p/ρ_f = 0.8
/// oscillates without bound and 0.5 turns NaN within 200 steps (the explicit coupling of the
/// fluid the disc covers). Measured over steps 2000–3000 (48² box, R = 6, ν = 1/6, ρ_f = 1).
#[test]
fn disc_is_dragged_into_co_acceleration_with_a_uniformly_driven_fluid() {
    let (a, l, r) = (1e-6, 48.0, 6.0);
    let mut backends = vec![rockflow::case::BackendChoice::Cpu];
    if gpu_available() {
        backends.push(rockflow::case::BackendChoice::Gpu);
    }
    for backend in backends {
        for rho_p in [2.0, 1.0] {
            let c = case(
                &format!(
                    "[domain]\nnx = {l}\nny = {l}\n[fluid]\nviscosity = {}\nbody_force = [0.0, -{a}]\n\
                     [[particles]]\nx = {}\ny = {}\nradius = {r}\ndensity = {rho_p}\n",
                    1.0 / 6.0,
                    l / 2.0,
                    l / 2.0
                ),
                &[],
            );
            let (_, mut s) = solver(&c, backend);
            let lattice_momentum = |s: &mut Box<dyn rockflow::backend::Solver>| {
                let m = s.macroscopic().unwrap();
                let p: f64 = m
                    .velocity
                    .iter()
                    .zip(&m.density)
                    .map(|(u, d)| u[1] * d)
                    .sum();
                (p, m.density.iter().sum::<f64>())
            };
            let (t0, t1) = (2000u64, 3000u64);
            s.advance(t0).unwrap();
            let v0 = s.particle_rows()[0].vel[1];
            let (p0, mass) = lattice_momentum(&mut s);
            // Mean force over the window (it ripples as the disc crosses cells).
            let mut force = 0.0;
            for _ in t0..t1 {
                s.advance(1).unwrap();
                force += s.particle_rows()[0].force[1];
            }
            force /= (t1 - t0) as f64;
            let v1 = s.particle_rows()[0].vel[1];
            let (p1, _) = lattice_momentum(&mut s);
            let dt = (t1 - t0) as f64;
            let volume = std::f64::consts::PI * r * r;
            let a_mix = a * (mass + volume) / (mass + rho_p * volume);
            let f_expected = -(rho_p - 1.0) * volume * a * mass / (mass + rho_p * volume);
            let disc_acc = -(v1 - v0) / dt / a_mix - 1.0;
            let fluid_acc = -(p1 - p0) / dt / (mass * a_mix) - 1.0;
            // In units of the pressure-gradient force ρ_f·V·a, so that ρ_p = ρ_f has a scale.
            let force_err = (force - f_expected) / (volume * a);
            eprintln!(
                "{backend:?}, ρ_p/ρ_f = {rho_p}: F = {force:.5e} (expected {f_expected:.5e}, \
                 error {force_err:.2e} ρ_f·V·a), disc acceleration/a' − 1 = {disc_acc:.2e}, \
                 fluid acceleration/a' − 1 = {fluid_acc:.2e}, a'/a = {:.5}",
                a_mix / a
            );
            // Measured (CPU and lavapipe alike): ρ_p = 2: F 4.8e-4 ρ_f·V·a, disc acceleration
            // 2.5e-4, fluid 9.7e-5 (the slip's transient, still decaying); ρ_p = 1: F 4.6e-5,
            // disc 4.6e-5, fluid 3.7e-5 (the ripple of the disc crossing cells). Bounds ≈ 3×.
            let (tol_f, tol_disc, tol_fluid) = if rho_p == 1.0 {
                (1.4e-4, 1.4e-4, 1.1e-4)
            } else {
                (1.45e-3, 7.6e-4, 2.9e-4)
            };
            assert!(
                force_err.abs() < tol_f,
                "{backend:?}, ρ_p = {rho_p}: F = {force:.4e} vs {f_expected:.4e}"
            );
            assert!(
                disc_acc.abs() < tol_disc,
                "{backend:?}, ρ_p = {rho_p}: disc acceleration off a' by {disc_acc:.2e}"
            );
            assert!(
                fluid_acc.abs() < tol_fluid,
                "{backend:?}, ρ_p = {rho_p}: fluid acceleration off a' by {fluid_acc:.2e}"
            );
        }
    }
}
