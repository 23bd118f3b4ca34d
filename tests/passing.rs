//! Passing-ability guarantees (paper §4.1): the fluid flux the section meter reports equals
//! the analytic plane-Poiseuille flux G·W³/(12 μ) of the empty channel (tolerance 2 %: the
//! half-way bounce-back wall and the development time), and a tiny single-channel pair passes
//! more through a wide gap than through a narrow one, against a reference whose flux is
//! positive and finite.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::passing::{self, FluxStats};
use rockflow::simulation::RunOptions;
use std::path::Path;

const TINY: &str = r#"
[scene]
kind = "single_channel"
ar = 6.0
phi_s = 0.25
gn = 266
particle_diameter = 6
width = 48
height = 60
seed = 3
[dem]
substeps = 4
stiffness_normal = 2.0
stiffness_tangential = 1.0
friction = 0.5
[flux]
section = 15.0
warmup = 1500
window = 1500
windows = 3
jam_windows = 2
sample_every = 10
[run]
check_every = 100
particles_every = 0
"#;

fn run(
    c: &rockflow::case::Case,
    reference: Option<&FluxStats>,
) -> (rockflow::simulation::Summary, FluxStats) {
    let dir = tempfile::tempdir().unwrap();
    passing::run_flux(
        c,
        Path::new("<test>"),
        BackendChoice::Cpu,
        reference,
        &RunOptions {
            out_dir: dir.path().to_path_buf(),
            progress: false,
        },
    )
    .unwrap()
}

#[test]
fn empty_channel_flux_is_plane_poiseuille() {
    // No rocks, no particles: Q = a·W³/(12 ν) per unit depth (ρ = 1).
    let c = case(
        TINY,
        &[
            "scene.rocks=false",
            "scene.phi_s=0.0",
            "flux.warmup=8000",
            "flux.windows=2",
        ],
    );
    let (_, stats) = run(&c, None);
    let a = -c.fluid.body_force[1];
    let (w, nu) = (c.domain.nx as f64, c.fluid.viscosity);
    let expected = a * w.powi(3) / (12.0 * nu);
    let err = (stats.q_f - expected).abs() / expected;
    eprintln!(
        "Q_f = {:.5e}, Poiseuille {expected:.5e}, error {err:.2e}",
        stats.q_f
    );
    assert!(err < 0.02, "flux off by {err:.3}");
    assert_eq!(stats.q_s, 0.0);
}

#[test]
fn wide_gap_passes_more_than_narrow_gap() {
    let base = case(TINY, &[]);
    let reference = passing::reference_case(&base)
        .regenerated(Path::new("<test>"))
        .unwrap();
    let (_, r) = run(&reference, None);
    let q0 = r.q_f + r.q_s;
    eprintln!("reference: Q_f0 = {:.4e}, Q_s0 = {:.4e}", r.q_f, r.q_s);
    assert!(q0.is_finite() && q0 > 0.0, "reference flux {q0}");
    assert!(r.q_s > 0.0, "particles must pass the open channel");
    let mut pf = Vec::new();
    for ar in [6.0, 1.3] {
        let c = case(TINY, &[&format!("scene.ar={ar}")]);
        let (s, _) = run(&c, Some(&r));
        let p = s.passing.expect("passing object");
        eprintln!(
            "Ar = {ar}: PF = {:.3} (PF_s {:.3}, PF_f {:.3}), jammed {}",
            p.pf, p.pf_s, p.pf_f, p.jammed
        );
        assert!(p.pf.is_finite());
        pf.push(p.pf);
    }
    assert!(
        pf[0] > pf[1],
        "PF(Ar 6) = {} must exceed PF(Ar 1.3) = {}",
        pf[0],
        pf[1]
    );
}
