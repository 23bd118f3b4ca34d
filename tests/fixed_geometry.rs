//! Fixed geometry through one representation (src/scene/sdf.rs): polygons and image masks
//! rasterise into the same solid cells, solid fractions and distance field as circles and
//! rectangles, and moving discs touch them through the field (src/dem/wall_sdf.rs). Each
//! tolerance is stated at its assertion.

use rockflow::case::{BackendChoice, Case};
use rockflow::dem::wall_sdf::DistanceField;
use rockflow::dem::{contact, Particle};
use rockflow::scene::polygon::Polygon;
use rockflow::scene::sdf::{FixedGeometry, Shape};
use rockflow::scene::Scene;
use std::path::Path;

/// Writes `toml` as case.toml in `dir` and loads it (images resolve against `dir`).
fn case_in(dir: &Path, toml: &str) -> Result<Case, rockflow::case::CaseError> {
    let path = dir.join("case.toml");
    std::fs::write(&path, toml).unwrap();
    rockflow::scene::load_case(&path, &[])
}

fn scene_in(dir: &Path, c: &Case) -> Scene {
    Scene::build(c, &dir.join("case.toml")).expect("scene")
}

/// x-flux Σ u_x over the fluid after `steps` CPU steps.
fn flux(dir: &Path, c: &Case, steps: u64) -> f64 {
    let scene = scene_in(dir, c);
    let mut s = rockflow::backend::create_solver(&scene, BackendChoice::Cpu, c.run.precision)
        .expect("solver");
    s.advance(steps).unwrap();
    let m = s.macroscopic().unwrap();
    m.velocity.iter().map(|u| u[0]).sum()
}

#[test]
fn polygon_solid_fraction_is_its_exact_area() {
    // A rotated pentagon: ε per cell is the exact clipped area, so Σε = shoelace area up to
    // the f32 storage of ε (≤ 6e-8 relative per cell, 200 boundary cells: < 1e-4 cells²).
    let pts: Vec<[f64; 2]> = (0..5)
        .map(|k| {
            let a = 0.3 + k as f64 * 2.0 * std::f64::consts::PI / 5.0;
            [20.0 + 11.3 * a.cos(), 18.0 + 11.3 * a.sin()]
        })
        .collect();
    let poly = Polygon::new(pts).unwrap();
    let g = FixedGeometry::build(&[Shape::Polygon(poly.clone())], 40, 36, [false; 2], None, 4);
    assert!(
        (g.solid_area() - poly.area()).abs() < 1e-4,
        "Σε = {} vs area {}",
        g.solid_area(),
        poly.area()
    );
    // Per cell against brute-force sampling (400² points: error ≤ perimeter/400 per cell,
    // ≤ 2.5e-3 of a cell).
    for &(x, y) in &[(28usize, 12usize), (12, 20), (20, 28), (9, 18)] {
        let n = 400;
        let mut inside = 0;
        for a in 0..n {
            for b in 0..n {
                let p = [
                    x as f64 + (a as f64 + 0.5) / n as f64,
                    y as f64 + (b as f64 + 0.5) / n as f64,
                ];
                inside += usize::from(poly.contains(p));
            }
        }
        let brute = inside as f64 / (n * n) as f64;
        let eps = g.fraction[x + 40 * y] as f64;
        assert!(
            (eps - brute).abs() < 2.5e-3,
            "cell ({x}, {y}): {eps} vs {brute}"
        );
    }
}

#[test]
fn axis_aligned_square_polygon_equals_the_rectangle() {
    let dir = tempfile::tempdir().unwrap();
    let base = "[domain]\nnx = 30\nny = 24\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\
                [fluid]\nviscosity = 0.1\nbody_force = [1e-6, 0.0]\n[run]\nsteps = 10\n";
    let rect = case_in(
        dir.path(),
        &format!("{base}[[obstacles]]\nshape = \"rectangle\"\nx0 = 7.2\ny0 = 5.7\nx1 = 19.4\ny1 = 14.1\n"),
    )
    .unwrap();
    let poly = case_in(
        dir.path(),
        &format!(
            "{base}[[obstacles]]\nshape = \"polygon\"\npoints = [[7.2, 5.7], [19.4, 5.7], [19.4, 14.1], [7.2, 14.1]]\n"
        ),
    )
    .unwrap();
    let (a, b) = (scene_in(dir.path(), &rect), scene_in(dir.path(), &poly));
    assert_eq!(a.geometry.solid_fraction, b.geometry.solid_fraction);
    // ε: the rectangle's exact overlap and the polygon's clipped area agree to f32 round-off.
    for (k, (x, y)) in a
        .obstacle_fraction
        .iter()
        .zip(&b.obstacle_fraction)
        .enumerate()
    {
        assert!((x - y).abs() < 1e-6, "cell {k}: {x} vs {y}");
    }
    let area: f64 = a.obstacle_fraction.iter().map(|&e| e as f64).sum();
    assert!((area - 12.2 * 8.4).abs() < 1e-4, "{area}");
}

#[test]
fn polygon_channel_walls_carry_the_rectangle_channels_flow() {
    // Plane Poiseuille between two slabs given as polygons, and as rectangles: the same
    // solid cells, so the same flow to the bit; and the flux is the Poiseuille one across the
    // open width H = 14 (bounce-back walls half-way between cells: 14 − 0 cells), within 2 %
    // (the halfway bounce-back is second order: Ladd 1994).
    let dir = tempfile::tempdir().unwrap();
    let (nu, a) = (0.1, 1e-6);
    let base = format!(
        "[domain]\nnx = 8\nny = 24\n[boundary]\nx = \"periodic\"\ny = \"periodic\"\n\
         [fluid]\nviscosity = {nu}\nbody_force = [{a}, 0.0]\n[run]\nsteps = 10\n"
    );
    let rect = case_in(
        dir.path(),
        &format!(
            "{base}[[obstacles]]\nshape = \"rectangle\"\nx0 = 0.0\ny0 = 0.0\nx1 = 8.0\ny1 = 5.0\n\
             [[obstacles]]\nshape = \"rectangle\"\nx0 = 0.0\ny0 = 19.0\nx1 = 8.0\ny1 = 24.0\n"
        ),
    )
    .unwrap();
    let poly = case_in(
        dir.path(),
        &format!(
            "{base}[[obstacles]]\nshape = \"polygon\"\npoints = [[0.0, 0.0], [8.0, 0.0], [8.0, 5.0], [0.0, 5.0]]\n\
             [[obstacles]]\nshape = \"polygon\"\npoints = [[0.0, 19.0], [8.0, 19.0], [8.0, 24.0], [0.0, 24.0]]\n"
        ),
    )
    .unwrap();
    let steps = 6000;
    let (qr, qp) = (
        flux(dir.path(), &rect, steps),
        flux(dir.path(), &poly, steps),
    );
    assert_eq!(qr, qp, "same cells, same flow");
    let h = 14.0;
    // Σ u_x over nx columns of the parabola: nx · a H³ / (12 ν).
    let exact = 8.0 * a * h * h * h / (12.0 * nu);
    assert!(((qp - exact) / exact).abs() < 0.02, "flux {qp} vs {exact}");
}

/// A PNG of `w × h` pixels, black inside any of the `circles` (pixel units).
fn write_disc_png(path: &Path, w: u32, h: u32, circles: &[[f64; 3]]) {
    let img = image::GrayImage::from_fn(w, h, |i, j| {
        // Row j = 0 is the top of the picture: y = h − 1 − j.
        let (x, y) = (i as f64 + 0.5, (h - 1 - j) as f64 + 0.5);
        let inside = circles
            .iter()
            .any(|c| (x - c[0]).powi(2) + (y - c[1]).powi(2) <= c[2] * c[2]);
        image::Luma([if inside { 0 } else { 255 }])
    });
    img.save(path).unwrap();
}

#[test]
fn image_mask_of_two_circles_matches_the_circle_obstacles() {
    // 4 pixels per cell; the mask's solid cells may differ from the circles' only where the
    // circle boundary passes within one pixel (¼ cell) of the cell centre, its area by the
    // pixel staircase (≤ perimeter · pixel/2 = 2π·12·0.125 ≈ 9.4 cells² for two discs), and
    // the flux past them by < 1 % (the bound).
    let dir = tempfile::tempdir().unwrap();
    let circles = [[12.0, 10.0, 5.0], [27.0, 14.0, 7.0]];
    let px: Vec<[f64; 3]> = circles
        .iter()
        .map(|c| [c[0] * 4.0, c[1] * 4.0, c[2] * 4.0])
        .collect();
    write_disc_png(&dir.path().join("rocks.png"), 160, 96, &px);
    let base = "[domain]\nnx = 40\nny = 24\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\
                [fluid]\nviscosity = 0.1\nbody_force = [1e-6, 0.0]\n[run]\nsteps = 10\n";
    let mut circ_toml = base.to_string();
    for c in &circles {
        circ_toml += &format!(
            "[[obstacles]]\nshape = \"circle\"\nx = {}\ny = {}\nradius = {}\n",
            c[0], c[1], c[2]
        );
    }
    let img_toml = format!(
        "{base}[[obstacles]]\nshape = \"image\"\nfile = \"rocks.png\"\nx0 = 0.0\ny0 = 0.0\n\
         pixel_size = 0.25\nsolid = \"dark\"\nthreshold = 0.5\n"
    );
    let (cc, ci) = (
        case_in(dir.path(), &circ_toml).unwrap(),
        case_in(dir.path(), &img_toml).unwrap(),
    );
    let (sc, si) = (scene_in(dir.path(), &cc), scene_in(dir.path(), &ci));
    for y in 0..24 {
        for x in 0..40 {
            let k = x + 40 * y;
            if sc.geometry.solid_fraction[k] != si.geometry.solid_fraction[k] {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let near = circles
                    .iter()
                    .any(|c| ((cx - c[0]).hypot(cy - c[1]) - c[2]).abs() < 0.25 * 1.5);
                assert!(near, "cell ({x}, {y}) differs away from the boundary");
            }
        }
    }
    let area = |s: &Scene| s.obstacle_fraction.iter().map(|&e| e as f64).sum::<f64>();
    let exact = std::f64::consts::PI * (25.0 + 49.0);
    assert!(
        (area(&si) - exact).abs() < 9.4,
        "image area {} vs {exact}",
        area(&si)
    );
    let steps = 3000;
    let (qc, qi) = (flux(dir.path(), &cc, steps), flux(dir.path(), &ci, steps));
    assert!(((qi - qc) / qc).abs() < 0.01, "flux {qi} vs {qc}");
    // The same in `[coupling] obstacles = "immersed"`: the sub-sampled ε of the circles and
    // of the mask feed the partially saturated collision; the flux within the same 1 %
    // (measured: equal to the bit, since the 4 × 4 sample points of a cell are the centres of
    // its 4 × 4 pixels, each black exactly when its centre is inside a circle; bounce-back
    // differs by 0.57 % from its staircase).
    let immersed = "[coupling]\nobstacles = \"immersed\"\n";
    let (cc, ci) = (
        case_in(dir.path(), &format!("{circ_toml}{immersed}")).unwrap(),
        case_in(dir.path(), &format!("{img_toml}{immersed}")).unwrap(),
    );
    let (qc2, qi2) = (flux(dir.path(), &cc, steps), flux(dir.path(), &ci, steps));
    eprintln!("immersed: image {qi2} vs circles {qc2}; bounce-back {qi} vs {qc}");
    assert!(
        ((qi2 - qc2) / qc2).abs() < 0.01,
        "immersed flux {qi2} vs {qc2}"
    );
}

#[test]
fn field_contact_equals_the_analytic_circle_contact() {
    // A 256-gon of radius 20 (chord error R(1 − cos π/256) = 1.5e-3 cells) in the field
    // against the fixed disc of radius 20: at an overlap of 0.5 cells the normal forces agree
    // within 1 % (the polygon and bilinear errors, ~2e-3 cells each, are 0.8 % of 0.5).
    let n = 256;
    let pts: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let a = k as f64 * 2.0 * std::f64::consts::PI / n as f64;
            [40.0 + 20.0 * a.cos(), 40.0 + 20.0 * a.sin()]
        })
        .collect();
    let g = FixedGeometry::build(
        &[Shape::Polygon(Polygon::new(pts).unwrap())],
        80,
        80,
        [false; 2],
        Some(8.0),
        4,
    );
    let field: DistanceField = g.field.unwrap();
    let mut rock = Particle::new([40.0, 40.0], 20.0, 1.0);
    rock.fixed = true;
    let params = rockflow::dem::DemParams {
        gravity: [0.0; 2],
        substeps: 1,
        stiffness_normal: 1.0,
        stiffness_tangential: 0.5,
        damping_normal: 0.3,
        damping_tangential: 0.3,
        friction: 0.5,
        fluid_density: 0.0,
        fluid_acceleration: [0.0; 2],
        normal_force: Default::default(),
    };
    for angle in [0.1f64, 0.77, 2.0, 4.4] {
        let r = 4.0;
        let dist = 20.0 + r - 0.5;
        let mut disc = Particle::new(
            [40.0 + dist * angle.cos(), 40.0 + dist * angle.sin()],
            r,
            2.0,
        );
        disc.vel = [0.01, -0.02];
        let sep = [rock.pos[0] - disc.pos[0], rock.pos[1] - disc.pos[1]];
        let exact = contact::disc_disc(&disc, &rock, sep).unwrap();
        let sdf = contact::disc_field(&disc, &field).unwrap();
        let (mut x1, mut x2) = ([0.0; 2], [0.0; 2]);
        let fa = contact::resolve(&params, &exact, &mut x1, 0.1);
        let fb = contact::resolve(&params, &sdf, &mut x2, 0.1);
        assert!(
            ((fb.normal - fa.normal) / fa.normal).abs() < 0.01,
            "angle {angle}: {} vs {}",
            fb.normal,
            fa.normal
        );
        let dn = (sdf.normal[0] - exact.normal[0]).hypot(sdf.normal[1] - exact.normal[1]);
        assert!(dn < 1e-2, "normal {:?} vs {:?}", sdf.normal, exact.normal);
    }
}

#[test]
fn disc_rests_on_a_polygon_rock_at_its_radius() {
    // A disc settling under gravity onto a polygon mound in a viscous fluid comes to rest with
    // its centre R − δ above the surface, δ = (ρ_p − ρ_f)πR²g / k_n the static overlap of the
    // spring (here 0.2 % of R): the height within 1 % of R (the bound), measured
    // with the exact distance to the mound's top edge.
    let dir = tempfile::tempdir().unwrap();
    let (r, g, k) = (4.0, 2e-4, 5.0);
    let toml = format!(
        "[domain]\nnx = 40\nny = 40\n[boundary]\nx = \"periodic\"\ny = \"wall\"\n\
         [fluid]\nviscosity = 0.1\n\
         [[obstacles]]\nshape = \"polygon\"\npoints = [[0.0, 0.0], [40.0, 0.0], [40.0, 6.0], [28.0, 12.3], [12.0, 12.3], [0.0, 6.0]]\n\
         [[particles]]\nx = 20.0\ny = 17.0\nradius = {r}\ndensity = 2.0\n\
         [dem]\ngravity = [0.0, -{g}]\nstiffness_normal = {k}\nstiffness_tangential = 2.0\ndamping_normal = 0.5\nsubsteps = 4\n"
    );
    let c = case_in(dir.path(), &toml).unwrap();
    let scene = scene_in(dir.path(), &c);
    assert!(
        scene.rock_field.is_some(),
        "a moving disc and a polygon: the field is built"
    );
    let mut s = rockflow::backend::create_solver(&scene, BackendChoice::Cpu, c.run.precision)
        .expect("solver");
    s.advance(6000).unwrap();
    let p = s.particle_rows()[0];
    let delta = (2.0 - 1.0) * std::f64::consts::PI * r * r * g / k;
    let height = p.pos[1] - 12.3;
    assert!(
        (height - (r - delta)).abs() < 0.01 * r,
        "centre {height} above the rock, expected {}",
        r - delta
    );
    assert!(p.vel[1].abs() < 1e-4, "at rest: v_y = {}", p.vel[1]);
}

#[test]
fn bad_polygon_and_image_keys_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let base = "[domain]\nnx = 20\nny = 20\n";
    let err = |tail: &str| {
        case_in(dir.path(), &format!("{base}[[obstacles]]\n{tail}"))
            .unwrap_err()
            .to_string()
    };
    let e = err("shape = \"polygon\"\npoints = [[1.0, 1.0], [5.0, 1.0]]\n");
    assert!(
        e.contains("obstacles[0].points") && e.contains("at least 3"),
        "{e}"
    );
    let e = err("shape = \"polygon\"\npoints = [[1.0, 1.0], [5.0, 5.0], [5.0, 1.0], [1.0, 5.0]]\n");
    assert!(
        e.contains("obstacles[0].points") && e.contains("edge 2"),
        "{e}"
    );
    let e = err("shape = \"polygon\"\npoints = [[1.0, 1.0], [25.0, 1.0], [5.0, 5.0]]\n");
    assert!(
        e.contains("obstacles[0].points[1]") && e.contains("outside"),
        "{e}"
    );
    let e =
        err("shape = \"image\"\nfile = \"missing.png\"\nx0 = 0.0\ny0 = 0.0\npixel_size = 1.0\n");
    assert!(
        e.contains("obstacles[0].file") && e.contains("missing.png"),
        "{e}"
    );
    std::fs::write(dir.path().join("junk.png"), b"not a png").unwrap();
    let e = err("shape = \"image\"\nfile = \"junk.png\"\nx0 = 0.0\ny0 = 0.0\npixel_size = 1.0\n");
    assert!(
        e.contains("obstacles[0].file") && e.contains("not a readable image"),
        "{e}"
    );
    write_disc_png(&dir.path().join("ok.png"), 8, 8, &[[4.0, 4.0, 2.0]]);
    let e = err("shape = \"image\"\nfile = \"ok.png\"\nx0 = 0.0\ny0 = 0.0\npixel_size = 0.0\n");
    assert!(e.contains("obstacles[0].pixel_size"), "{e}");
    let e = err("shape = \"image\"\nfile = \"ok.png\"\nx0 = 0.0\ny0 = 0.0\npixel_size = 1.0\nthreshold = 2.0\n");
    assert!(e.contains("obstacles[0].threshold"), "{e}");
    let e = err("shape = \"image\"\nfile = \"ok.png\"\nx0 = 0.0\ny0 = 0.0\npixel_size = 1.0\nsolid = \"grey\"\n");
    assert!(
        e.contains("obstacles[0].solid") || e.contains("grey"),
        "{e}"
    );
}
