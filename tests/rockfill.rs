//! The size-graded rockfill generator (`[scene] kind = "rockfill"`, src/scene/generate/
//! rockfill.rs): reproducible from the seed, the rock fraction and φ_s reached within their
//! tolerances, the rocks' area-weighted size distribution following the grading (a
//! Kolmogorov–Smirnov bound), and bad keys named.

use rockflow::backend::create_solver;
use rockflow::case::{BackendChoice, Case, SceneKind};
use rockflow::probes::channels::ChannelMeter;
use rockflow::scene::generate::rockfill::{grading_cdf, ROCK_FRACTION_TOLERANCE};
use rockflow::scene::generate::{rockfill, RockShape, RockfillParams};
use rockflow::scene::polygon::{segment_distance, Polygon};
use rockflow::scene::Scene;
use std::path::Path;

const CASE: &str = "[scene]\nkind = \"rockfill\"\nwidth = 240\nheight = 240\n\
                    grading = [[20.0, 0.0], [32.0, 0.5], [48.0, 1.0]]\nrock_fraction = 0.35\n\
                    min_gap = 1.0\nphi_s = 0.25\nparticle_diameter = 6.0\nseed = 5\n[run]\nsteps = 10\n";

fn load(extra: &[&str]) -> Result<Case, rockflow::case::CaseError> {
    let o: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    rockflow::scene::case_from_toml(CASE, Path::new("rockfill.toml"), &o)
}

#[test]
fn same_seed_same_rockfill_other_seed_another() {
    let (a, b) = (load(&[]).unwrap(), load(&[]).unwrap());
    assert_eq!(a.scene.kind, SceneKind::Rockfill);
    assert_eq!(a.particles, b.particles);
    let c = load(&["scene.seed=6"]).unwrap();
    assert_ne!(a.particles, c.particles);
    let (p, q) = (
        load(&["scene.rock_shape=\"polygon\"", "scene.rock_fraction=0.25"]).unwrap(),
        load(&["scene.rock_shape=\"polygon\"", "scene.rock_fraction=0.25"]).unwrap(),
    );
    assert!(!p.obstacles.is_empty() && p.obstacles == q.obstacles);
    assert!(
        p.particles.iter().all(|d| !d.fixed),
        "polygon rocks are obstacles"
    );
}

#[test]
fn fractions_reached_within_tolerance() {
    for seed in 1..=4 {
        let c = load(&[&format!("scene.seed={seed}")]).unwrap();
        let r = c.scene_report.as_ref().unwrap();
        assert!(
            (r.rock_fraction - 0.35).abs() <= ROCK_FRACTION_TOLERANCE,
            "seed {seed}: rock fraction {}",
            r.rock_fraction
        );
        // The packing's tolerance (src/scene/generate/packing.rs PHI_TOLERANCE).
        assert!(
            (r.phi_s - 0.25).abs() <= 0.02,
            "seed {seed}: phi_s {}",
            r.phi_s
        );
        // The rocks' exact area over the domain is the reported fraction.
        let area: f64 = c
            .particles
            .iter()
            .filter(|p| p.fixed)
            .map(|p| std::f64::consts::PI * p.radius * p.radius)
            .sum();
        assert!((area / (240.0 * 240.0) - r.rock_fraction).abs() < 1e-12);
        assert!(!r.throat_ar.is_empty(), "seed {seed}: no throats found");
        // min_gap = 1 d: no throat is narrower than one disc (Ar ≥ 1).
        assert!(
            r.throat_ar.iter().all(|&a| a >= 1.0 - 1e-9),
            "{:?}",
            r.throat_ar
        );
    }
}

#[test]
fn grading_is_respected_kolmogorov_smirnov() {
    // Area-weighted empirical CDF of the rock diameters against the grading's. For weights w
    // the effective sample size is (Σw)²/Σw²; the KS critical value at α = 0.01 is
    // 1.63/√n_eff (Stephens 1974). The placement (largest first, rejects re-drawn) must not
    // bias the sizes beyond it. Measured: D = 0.045 with n_eff = 188 (bound 0.119).
    let grading = vec![[16.0, 0.0], [24.0, 0.3], [32.0, 0.6], [48.0, 1.0]];
    let r = rockfill(&RockfillParams {
        width: 640,
        height: 640,
        grading: grading.clone(),
        rock_fraction: 0.35,
        min_gap: 1.0,
        phi_s: 0.0,
        particle_diameter: 6.0,
        seed: 11,
        rocks: true,
        shape: RockShape::Disc,
        max_ar: 6.0,
    })
    .unwrap();
    let mut rocks: Vec<(f64, f64)> = r
        .rock_diameters
        .iter()
        .zip(&r.rock_areas)
        .map(|(&d, &a)| (d, a))
        .collect();
    rocks.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = rocks.iter().map(|r| r.1).sum();
    let n_eff = total * total / rocks.iter().map(|r| r.1 * r.1).sum::<f64>();
    let mut acc = 0.0;
    let mut ks: f64 = 0.0;
    for &(d, a) in &rocks {
        let f = grading_cdf(&grading, d);
        ks = ks.max((acc / total - f).abs());
        acc += a;
        ks = ks.max((acc / total - f).abs());
    }
    let bound = 1.63 / n_eff.sqrt();
    assert!(ks < bound, "KS D = {ks} ≥ {bound} (n_eff {n_eff})");
    assert!(rocks[0].0 >= 16.0 && rocks[rocks.len() - 1].0 <= 48.0);
}

#[test]
fn bad_rockfill_keys_are_named() {
    let err = |set: &[&str]| load(set).unwrap_err().to_string();
    let e = err(&["scene.grading=[[10.0, 0.2], [20.0, 1.0]]"]);
    assert!(
        e.contains("scene.grading") && e.contains("start at 0"),
        "{e}"
    );
    let e = err(&["scene.grading=[[20.0, 0.0], [10.0, 1.0]]"]);
    assert!(e.contains("scene.grading") && e.contains("increase"), "{e}");
    let e = err(&["scene.rock_fraction=0.8"]);
    assert!(
        e.contains("scene.rock_fraction") && e.contains("[0, 0.7)"),
        "{e}"
    );
    let e = err(&["scene.rock_fraction=0.6"]);
    assert!(
        e.contains("scene.rock_fraction") && e.contains("reached"),
        "{e}"
    );
    let e = err(&["scene.min_gap=-1"]);
    assert!(e.contains("scene.min_gap"), "{e}");
    let e = err(&["scene.rock_shape=\"polygon\"", "scene.vertices=2"]);
    assert!(e.contains("scene.vertices"), "{e}");
    let e = err(&["scene.rock_shape=\"polygon\"", "scene.roughness=1.5"]);
    assert!(e.contains("scene.roughness"), "{e}");
    let e = err(&["scene.rock_shape=\"cube\""]);
    assert!(
        e.contains("scene.rock_shape") && e.contains("polygon"),
        "{e}"
    );
    let e = err(&["scene.grading=[[20.0, 0.0], [400.0, 1.0]]"]);
    assert!(
        e.contains("scene.grading") && e.contains("does not fit"),
        "{e}"
    );
    let text = CASE.replace(
        "grading = [[20.0, 0.0], [32.0, 0.5], [48.0, 1.0]]\n",
        "rock_d_min = 30.0\n",
    );
    let e = rockflow::scene::case_from_toml(&text, Path::new("r.toml"), &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("scene.rock_d_max") && e.contains("missing"),
        "{e}"
    );
    let e = rockflow::scene::case_from_toml(
        &text,
        Path::new("r.toml"),
        &["scene.rock_d_max=20".into()],
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("scene.rock_d_max") && e.contains("> rock_d_min"),
        "{e}"
    );
    let ok = rockflow::scene::case_from_toml(
        &text,
        Path::new("r.toml"),
        &["scene.rock_d_max=40".into()],
    );
    assert!(ok.is_ok(), "{:?}", ok.err());
}

/// The gap between two polygons (with the nearest periodic image in y), brute force: 400
/// points along every edge of each against every edge of the other.
fn brute_gap(a: &Polygon, b: &Polygon, height: Option<f64>) -> f64 {
    let shifts: Vec<f64> = match height {
        Some(h) => vec![0.0, -h, h],
        None => vec![0.0],
    };
    let mut best = f64::INFINITY;
    for sh in shifts {
        let b = Polygon {
            points: b.points.iter().map(|p| [p[0], p[1] + sh]).collect(),
        };
        for (p, q) in [(a, &b), (&b, a)] {
            for (e0, e1) in p.edges() {
                for k in 0..=400 {
                    let t = k as f64 / 400.0;
                    let s = [e0[0] + t * (e1[0] - e0[0]), e0[1] + t * (e1[1] - e0[1])];
                    for (f0, f1) in q.edges() {
                        best = best.min(segment_distance(s, f0, f1));
                    }
                }
            }
        }
    }
    best
}

/// The channel table of a scene as `channels.csv` reports it (before any step).
fn channel_rows(c: &Case) -> Vec<rockflow::probes::channels::ChannelFlux> {
    let scene = Scene::build(c, Path::new("rockfill.toml")).unwrap();
    let mut s = create_solver(&scene, BackendChoice::Cpu, c.run.precision).unwrap();
    let fixed: Vec<bool> = scene.particles.iter().map(|p| p.fixed).collect();
    let d = c.scene.particle_diameter;
    let meter = ChannelMeter::new(
        s.as_mut(),
        &fixed,
        &scene.rock_polygons,
        (scene.geometry.nx, scene.geometry.ny),
        c.boundary.y == rockflow::fluid::BoundaryKind::Periodic,
        d,
        c.flux.channel_max_ar * d,
        0,
    )
    .unwrap()
    .expect("polygon rocks have throats");
    meter.finish()
}

#[test]
fn polygon_rockfill_throats_are_the_polygon_gaps() {
    // Polygon rocks (fixed seed): the throats come from the polygons themselves, and each
    // rock–rock width equals the brute-force polygon gap within ½ cell (the bound;
    // measured 1.4e-14: the closest vertex–edge pair is exact and the brute force's points
    // include the vertices); a rock–wall width is the distance of its nearest vertex.
    let c = load(&["scene.rock_shape=\"polygon\"", "scene.rock_fraction=0.25"]).unwrap();
    let scene = Scene::build(&c, Path::new("rockfill.toml")).unwrap();
    let polys = &scene.rock_polygons;
    let rows = channel_rows(&c);
    assert!(rows.len() >= 5, "{} throats", rows.len());
    let h = scene.geometry.ny as f64;
    let (mut pairs, mut worst) = (0, 0.0f64);
    for r in &rows {
        let ids: Vec<usize> = r
            .between
            .split(" – ")
            .filter_map(|s| s.strip_prefix("rock ").and_then(|n| n.parse().ok()))
            .collect();
        let brute = match (ids.as_slice(), r.between.as_str()) {
            ([i, j], _) => {
                pairs += 1;
                brute_gap(&polys[*i], &polys[*j], Some(h))
            }
            ([i], b) if b.ends_with("left wall") => polys[*i]
                .points
                .iter()
                .map(|p| p[0])
                .fold(f64::INFINITY, f64::min),
            ([i], _) => {
                scene.geometry.nx as f64 - polys[*i].points.iter().map(|p| p[0]).fold(0.0, f64::max)
            }
            _ => panic!("unexpected throat {}", r.between),
        };
        worst = worst.max((r.width - brute).abs());
        assert!(
            (r.width - brute).abs() < 0.5,
            "{}: {} vs {brute}",
            r.between,
            r.width
        );
    }
    eprintln!(
        "{} throats, {pairs} rock–rock, worst |w − brute| = {worst:.2e}",
        rows.len()
    );
    assert!(pairs > 0, "no rock–rock throat");
}

#[test]
fn square_polygons_give_the_analytic_gap() {
    // Two squares side by side 7 apart (faces overlapping in y) and a third off the corner of
    // the first by (5, 5): throats 7 and 5√2 exactly (to round-off), and the first square's
    // 10-wide passage to the left wall.
    let square = |x: f64, y: f64| {
        format!(
            "[[obstacles]]\nshape = \"polygon\"\n\
             points = [[{x}, {y}], [{}, {y}], [{}, {}], [{x}, {}]]\n",
            x + 10.0,
            x + 10.0,
            y + 10.0,
            y + 10.0
        )
    };
    let text = format!(
        "[domain]\nnx = 60\nny = 50\n[boundary]\nx = \"wall\"\ny = \"wall\"\n\
         [fluid]\nviscosity = 0.1\n[flux]\nchannel_max_ar = 2.0\n[scene]\nparticle_diameter = 6.0\n\
         [run]\nsteps = 10\n{}{}{}",
        square(10.0, 10.0),
        square(27.0, 12.0),
        square(25.0, 25.0)
    );
    let c = rockflow::scene::case_from_toml(&text, Path::new("squares.toml"), &[]).unwrap();
    let rows = channel_rows(&c);
    let width = |between: &str| {
        rows.iter()
            .find(|r| r.between == between)
            .unwrap_or_else(|| panic!("no throat {between}: {rows:?}"))
            .width
    };
    assert!((width("rock 0 – rock 1") - 7.0).abs() < 1e-12);
    assert!((width("rock 0 – rock 2") - 5.0 * 2f64.sqrt()).abs() < 1e-12);
    assert!((width("rock 0 – left wall") - 10.0).abs() < 1e-12);
    // Squares 1 and 2 are 3 apart in y (their faces overlap in x over [27, 35]).
    assert!((width("rock 1 – rock 2") - 3.0).abs() < 1e-12);
}
