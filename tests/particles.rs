//! Coupled fluid–particle guarantees (CPU backend): a disc settling at low Reynolds number in
//! a tall closed box reaches the terminal velocity predicted by Faxén's wall-corrected drag for
//! a disc midway between walls, F/(μU) = 4π/[ln(1/k) − 0.9157 + 1.7244k² − 1.7302k⁴ +
//! 2.4056k⁶ − 4.5913k⁸], k = d/W, within 10 %, and the hydrodynamic force then balances the
//! buoyancy-reduced weight, and the error falls as the disc is better resolved; a disc held at
//! constant velocity feels Faxén's drag; a neutrally buoyant disc moves with a uniformly driven
//! fluid; a case with only fixed rocks runs without moving them.

mod common;
use common::*;

fn faxen_drag_coefficient(k: f64) -> f64 {
    4.0 * std::f64::consts::PI
        / ((1.0 / k).ln() - 0.9157 + 1.7244 * k.powi(2) - 1.7302 * k.powi(4) + 2.4056 * k.powi(6)
            - 4.5913 * k.powi(8))
}

const SETTLING: &str = r#"
[domain]
nx = 48
ny = 240
[boundary]
x = "wall"
y = "wall"
[fluid]
viscosity = 0.1
[[particles]]
x = 24.0
y = 180.0
radius = 6.0
density = 2.0
[dem]
gravity = [0.0, -1.94e-5]
"#;

#[test]
fn settling_disc_reaches_faxen_terminal_velocity() {
    for method in ["sampled", "linear"] {
        let c = case(
            SETTLING,
            &[&format!("coupling.solid_fraction=\"{method}\"")],
        );
        let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
        s.advance(25000).unwrap();
        let p = s.particle_rows()[0];
        let (r, nu, drho, g) = (6.0, 0.1, 1.0, 1.94e-5);
        let k = 2.0 * r / c.domain.nx as f64;
        let expected = drho * std::f64::consts::PI * r * r * g / (nu * faxen_drag_coefficient(k));
        let rel = (p.vel[1].abs() - expected).abs() / expected;
        let weight = drho * std::f64::consts::PI * r * r * g;
        let balance = (p.force[1] - weight).abs() / weight;
        let re = p.vel[1].abs() * 2.0 * r / nu;
        eprintln!(
            "{method}: U = {:.4e}, Faxén {expected:.4e}, error {rel:.2e}, Re {re:.3}, force/weight − 1 = {balance:.2e}, x drift {:.2e}",
            p.vel[1].abs(),
            p.pos[0] - 24.0
        );
        assert!(p.vel[1] < 0.0, "the disc must sink");
        assert!(rel < 0.10, "{method}: terminal velocity off by {rel:.3}");
        assert!(
            balance < 0.02,
            "{method}: drag does not balance the weight ({balance:.3})"
        );
        assert!(
            (p.pos[0] - 24.0).abs() < 0.05,
            "a centred disc must fall straight"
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

/// The same settling test at R = 4 and 8 (box 8R × 40R, g ∝ 1/R² so Re stays ≈ 0.1): the
/// error against Faxén falls as the disc is resolved better (measured 3.5 % → 0.8 %; R = 6
/// above gives 1.5 %).
#[test]
fn settling_drag_error_falls_with_resolution() {
    let mut errors = Vec::new();
    for r in [4.0f64, 8.0] {
        let (w, h) = (8.0 * r, 40.0 * r);
        let g = 1.94e-5 * 36.0 / (r * r);
        let c = case(
            &format!(
                "[domain]\nnx = {w}\nny = {h}\n[boundary]\nx = \"wall\"\ny = \"wall\"\n[fluid]\nviscosity = 0.1\n\
                 [[particles]]\nx = {}\ny = {}\nradius = {r}\ndensity = 2.0\n[dem]\ngravity = [0.0, -{g}]\n",
                w / 2.0,
                0.75 * h
            ),
            &[],
        );
        let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
        s.advance((25000.0 * r * r / 36.0) as u64).unwrap();
        let v = -s.particle_rows()[0].vel[1];
        let expected = std::f64::consts::PI * r * r * g / (0.1 * faxen_drag_coefficient(0.25));
        let err = (v - expected).abs() / expected;
        eprintln!("R = {r}: U = {v:.4e}, Faxén {expected:.4e}, error {err:.2e}");
        errors.push(err);
    }
    assert!(
        errors[1] < errors[0],
        "error must fall with resolution: {errors:?}"
    );
    assert!(errors[1] < 0.10, "R = 8 error {:.3}", errors[1]);
}

/// Drag on a disc held at constant velocity U on the centreline of a long closed channel,
/// W = 2R/k (in the disc's frame: a fixed disc in a channel whose walls move past it, with
/// zero mean flux far away, Faxén's setting). The immersed-boundary force, summed over the
/// covered cells, must oppose the motion and match F/(μU) of Faxén within 10 % at R ≥ 6,
/// and the error must fall from R = 4 to R = 8.
fn prescribed_disc_drag_error(r: f64, k: f64) -> f64 {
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
        radius: r,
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
    assert!(
        force[0].abs() < 1e-3 * force[1],
        "a centred disc feels no side force"
    );
    err
}

#[test]
fn prescribed_disc_drag_matches_faxen_and_improves_with_resolution() {
    let errors: Vec<f64> = [4.0, 6.0, 8.0]
        .iter()
        .map(|&r| prescribed_disc_drag_error(r, 0.25))
        .collect();
    assert!(errors[1] < 0.10, "R = 6: {:.3}", errors[1]);
    assert!(errors[2] < 0.10, "R = 8: {:.3}", errors[2]);
    assert!(
        errors[2] < errors[0],
        "error must fall with resolution: {errors:?}"
    );
}

/// A neutrally buoyant disc in a fully periodic box whose fluid is driven by a uniform body
/// acceleration a (a stand-in for a pressure gradient) must accelerate with the fluid: the
/// whole mixture gains momentum a·t per unit mass, since the disc feels the pressure-gradient
/// force ρ_f·a·V. Tolerance 2 % of a·t (the lag of a resolved disc in uniform acceleration).
#[test]
fn neutrally_buoyant_disc_moves_with_a_uniformly_driven_fluid() {
    let a = 1e-6;
    let c = case(
        &format!(
            "[domain]\nnx = 64\nny = 64\n[fluid]\nviscosity = 0.1\nbody_force = [0.0, -{a}]\n\
             [[particles]]\nx = 32.0\ny = 32.0\nradius = 8.0\ndensity = 1.0\n"
        ),
        &[],
    );
    let mut backends = vec![rockflow::case::BackendChoice::Cpu];
    if gpu_available() {
        backends.push(rockflow::case::BackendChoice::Gpu);
    }
    for backend in backends {
        let (_, mut s) = solver(&c, backend);
        let steps = 2000;
        s.advance(steps).unwrap();
        let v = s.particle_rows()[0].vel[1];
        let expected = -a * steps as f64;
        let m = s.macroscopic().unwrap();
        let n = m.velocity.len() as f64;
        let fluid_mean: f64 = m.velocity.iter().map(|u| u[1]).sum::<f64>() / n;
        eprintln!(
            "{backend:?}: disc v = {v:.4e}, a·t = {expected:.4e}, fluid mean {fluid_mean:.4e}"
        );
        assert!(
            (v - expected).abs() < 0.02 * expected.abs(),
            "{backend:?}: disc {v:.4e} vs a·t {expected:.4e}"
        );
        assert!(
            (fluid_mean - expected).abs() < 0.02 * expected.abs(),
            "{backend:?}: fluid {fluid_mean:.4e} vs a·t {expected:.4e}"
        );
    }
}
