//! `[coupling] obstacles = "immersed"`: the `[[obstacles]]` reach the fluid through their
//! solid fraction ε in the partially saturated collision (solid velocity 0), as fixed rocks
//! do, instead of as bounce-back cells. Each tolerance is stated at its assertion.

mod common;
use common::*;
use rockflow::case::BackendChoice;

/// Plane Poiseuille across a periodic column between two slabs whose faces sit mid-cell.
fn slab_channel(coupling: &str, shape: &str) -> String {
    let slab = |y0: f64, y1: f64| match shape {
        "rectangle" => format!(
            "[[obstacles]]\nshape = \"rectangle\"\nx0 = 0.0\ny0 = {y0}\nx1 = 4.0\ny1 = {y1}\n"
        ),
        _ => format!(
            "[[obstacles]]\nshape = \"polygon\"\n\
             points = [[0.0, {y0}], [4.0, {y0}], [4.0, {y1}], [0.0, {y1}]]\n"
        ),
    };
    format!(
        "[domain]\nnx = 4\nny = 24\n[boundary]\nx = \"periodic\"\ny = \"periodic\"\n\
         [fluid]\nviscosity = 0.1\nbody_force = [1e-6, 0.0]\n[run]\nsteps = 10\n\
         [coupling]\nobstacles = \"{coupling}\"\n{}{}",
        slab(0.0, 5.5),
        slab(18.5, 24.0)
    )
}

/// u_x(y) of the analytic plane Poiseuille flow between walls at y0 and y1.
fn poiseuille(y: f64, y0: f64, y1: f64) -> f64 {
    1e-6 / (2.0 * 0.1) * (y - y0) * (y1 - y)
}

#[test]
fn immersed_slabs_put_the_wall_where_the_solid_fraction_says() {
    // Walls at y = 5.5 and 18.5 (rows 5 and 18 have ε = ½). Bounce-back makes rows 0–5 and
    // 18–23 solid (cell centre inside, boundary inclusive) and puts the walls half-way, at
    // 6 and 18: a channel 12 wide instead of 13. The immersed slabs keep the ε = ½ rows as
    // partially saturated cells. The profile over the open rows 6–17 against the analytic one
    // for the true walls:
    let steps = 8000; // 4.7 diffusion times H²/ν.
    let mut err = Vec::new();
    for coupling in ["bounce_back", "immersed"] {
        let c = case(&slab_channel(coupling, "rectangle"), &[]);
        let (_, m) = run_cpu(&c, steps);
        let u = ux_profile(&m, 4, 24);
        let ys: Vec<usize> = (6..18).collect();
        let num: Vec<f64> = ys.iter().map(|&y| u[y]).collect();
        let exact: Vec<f64> = ys
            .iter()
            .map(|&y| poiseuille(y as f64 + 0.5, 5.5, 18.5))
            .collect();
        err.push(rel_l2(&num, &exact));
    }
    let (bb, imm) = (err[0], err[1]);
    eprintln!("relative L2 error: bounce-back {bb:.4}, immersed {imm:.4}");
    // Measured (CPU, f32): bounce-back 0.198 (the channel is 12 wide, not 13), immersed
    // 0.0055; the bound on the immersed error is 3× that.
    assert!(imm < 0.5 * bb, "immersed {imm} vs bounce-back {bb}");
    assert!(imm < 0.017, "immersed error {imm}");
}

#[test]
fn immersed_square_polygon_equals_the_immersed_rectangle() {
    // The exact-area ε of an axis-aligned square polygon and of the rectangle agree to f32
    // round-off of the clipped areas (1e-6), so the static covered cells and the flow do.
    let (rect, poly) = (
        case(&slab_channel("immersed", "rectangle"), &[]),
        case(&slab_channel("immersed", "polygon"), &[]),
    );
    let (sa, ma) = run_cpu(&rect, 2000);
    let (sb, mb) = run_cpu(&poly, 2000);
    assert_eq!(sa.obstacle_cells.len(), sb.obstacle_cells.len());
    assert_eq!(sa.geometry.solid_fraction, sb.geometry.solid_fraction);
    // Rows 5 and 18, 4 cells each, ε = ½; the slabs' interiors stay bounce-back solids.
    assert_eq!(sa.obstacle_cells.len(), 4 * 4, "rows 4, 5, 18, 19");
    const EPS_AGREEMENT: f64 = 1e-6;
    let mut d_eps = 0.0f64;
    for (a, b) in sa.obstacle_cells.iter().zip(&sb.obstacle_cells) {
        assert_eq!(a.0, b.0);
        let diff = (a.1 as f64 - b.1 as f64).abs();
        assert!(diff < EPS_AGREEMENT, "cell {}: {} vs {}", a.0, a.1, b.1);
        d_eps = d_eps.max(diff);
    }
    let (ua, ub) = (ux_profile(&ma, 4, 24), ux_profile(&mb, 4, 24));
    // Same ε to 1e-6 ⇒ the same flow to first order in the difference: an ε row that differs
    // by δ moves its wall by δ cells, and the profile u ∝ (y − y0)(y1 − y) over the open rows
    // 6–17 changes by (‖∂u/∂y0‖ + ‖∂u/∂y1‖)/‖u‖ · δ = 0.458 δ in relative L2 (both walls
    // moved, the worst case), so the bound is 0.458 × 1e-6. Measured (CPU, f32, 2000 steps):
    // 0 exactly, with the largest ε difference 0: the polygon's clipped areas equal the
    // rectangle's bit for bit and the solver is deterministic.
    let (y0, y1) = (5.5, 18.5);
    let centres: Vec<f64> = (6..18).map(|y| y as f64 + 0.5).collect();
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let profile: Vec<f64> = centres.iter().map(|y| (y - y0) * (y1 - y)).collect();
    let d_wall0: Vec<f64> = centres.iter().map(|y| y1 - y).collect();
    let d_wall1: Vec<f64> = centres.iter().map(|y| y - y0).collect();
    let sensitivity = (norm(&d_wall0) + norm(&d_wall1)) / norm(&profile);
    let d = rel_l2(&ub[6..18], &ua[6..18]);
    eprintln!(
        "square polygon vs rectangle: profiles {d:e}, largest ε difference {d_eps:e}, \
         wall sensitivity {sensitivity:.3}"
    );
    assert!(
        d <= sensitivity * EPS_AGREEMENT,
        "profiles differ by {d:e} > {sensitivity:.3} × {EPS_AGREEMENT:e}"
    );
}

#[test]
fn obstacle_coupling_defaults_to_bounce_back() {
    // Without the key every validated result keeps its bounce-back cells.
    let text = slab_channel("immersed", "rectangle").replace("obstacles = \"immersed\"\n", "");
    let c = case(&text, &[]);
    let (s, _) = solver(&c, BackendChoice::Cpu);
    assert!(s.obstacle_cells.is_empty());
    assert_eq!(s.geometry.fluid_cells(), 4 * 12);
}
