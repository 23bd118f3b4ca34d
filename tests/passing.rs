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

fn run(c: &rockflow::case::Case) -> (rockflow::simulation::Summary, FluxStats) {
    let dir = tempfile::tempdir().unwrap();
    passing::run_flux(
        c,
        Path::new("<test>"),
        BackendChoice::Cpu,
        None,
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
    let (_, stats) = run(&c);
    let a = -c.fluid.body_force[1];
    let (w, nu) = (c.domain.nx as f64, c.fluid.plastic_viscosity());
    let expected = a * w.powi(3) / (12.0 * nu);
    let err = (stats.q_f - expected).abs() / expected;
    eprintln!(
        "Q_f = {:.5e}, Poiseuille {expected:.5e}, error {err:.2e}",
        stats.q_f
    );
    assert!(err < 0.02, "flux off by {err:.3}");
    assert_eq!(stats.q_s, 0.0);
}

/// The issue's CI pair, through the real sweep runner: one shared no-rock reference, Ar well
/// above and well below 2; the wide gap passes more, the reference flux is positive and
/// finite, and a second invocation reruns nothing (resumable).
#[test]
fn sweep_of_a_wide_and_a_narrow_gap() {
    use rockflow::sweep::{run_sweep, SimulationRunner, SweepOptions};
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY).unwrap();
    let spec = dir.path().join("sweep.toml");
    std::fs::write(&spec, "base = \"tiny.toml\"\n[axes]\nar = [6.0, 1.3]\n").unwrap();
    let out = dir.path().join("out");
    let opts = SweepOptions {
        jobs: 2,
        shard: None,
        progress: false,
        plots: true,
    };
    let runner = SimulationRunner {
        backend: Some(BackendChoice::Cpu),
    };
    let report = run_sweep(&spec, &out, &opts, &runner).unwrap();
    assert_eq!((report.cases, report.references), (2, 1));
    assert!(!report.any_failed());
    let table = rockflow::sweep::results::read_csv(&out.join("results.csv")).unwrap();
    let pf: Vec<(f64, rockflow::passing::PassingResult)> = table
        .rows
        .iter()
        .map(|r| (r.axis_f64("ar").unwrap(), r.passing.clone().unwrap()))
        .collect();
    for (ar, p) in &pf {
        eprintln!(
            "Ar = {ar}: PF = {:.3} (PF_s {:.3}, PF_f {:.3}), Q_s0 + Q_f0 = {:.4e}, jammed {}",
            p.pf,
            p.pf_s,
            p.pf_f,
            p.q_s0 + p.q_f0,
            p.jammed
        );
        let q0 = p.q_s0 + p.q_f0;
        assert!(q0.is_finite() && q0 > 0.0, "reference flux {q0}");
        assert!(p.pf.is_finite());
    }
    let (wide, narrow) = (&pf[0], &pf[1]);
    assert_eq!((wide.0, narrow.0), (6.0, 1.3));
    assert!(
        wide.1.pf > narrow.1.pf,
        "PF(Ar 6) = {} must exceed PF(Ar 1.3) = {}",
        wide.1.pf,
        narrow.1.pf
    );
    let again = run_sweep(&spec, &out, &opts, &runner).unwrap();
    assert_eq!((again.cases_run, again.references_run), (0, 0));
}

/// A rockfill given as a list of fixed discs (not generated): the two rocks of a single channel
/// leave one throat, found automatically, 16 cells wide. At steady state all the fluid must pass
/// it: with the section S through the throat's own row, the throat's line integral equals Q_f
/// to 1e-3 (the same cells, integrated along the segment); with S in the open channel below,
/// they agree within 5 %, the share the (1 − ε) weight takes from the rocks' partially covered
/// edge cells, which carry part of the LBM flow there but none in the open channel.
#[test]
fn explicit_rockfill_throat_carries_the_section_flux() {
    let text = r#"
[domain]
nx = 48
ny = 60
[boundary]
x = "wall"
y = "periodic"
[fluid]
viscosity = 0.4
body_force = [0.0, -2e-5]
[[particles]]
x = 8.0
y = 30.0
radius = 8.0
fixed = true
[[particles]]
x = 40.0
y = 30.0
radius = 8.0
fixed = true
[flux]
warmup = 6000
window = 1000
windows = 2
channels = true
channel_every = 50
"#;
    for (section, tol) in [(30.0, 1e-3), (10.0, 0.05)] {
        let c = case(text, &[&format!("flux.section={section}")]);
        let (s, stats) = run(&c);
        let ch = s.channels.expect("channel table");
        let rock_rock: Vec<_> = ch
            .iter()
            .filter(|t| t.between == "rock 0 – rock 1")
            .collect();
        assert_eq!(rock_rock.len(), 1, "one throat between the rocks: {ch:?}");
        let t = rock_rock[0];
        assert!((t.width - 16.0).abs() < 1e-9, "throat width {}", t.width);
        let err = (t.q_f - stats.q_f).abs() / stats.q_f;
        eprintln!(
            "section y = {section}: throat q_f = {:.5e}, section Q_f = {:.5e}, difference {err:.2e}; {} throats",
            t.q_f,
            stats.q_f,
            ch.len()
        );
        assert!(stats.q_f > 0.0);
        assert!(err < tol, "throat and section fluxes differ by {err:.3}");
        assert_eq!(t.role, "main");
    }
}

/// The shipped sweep files plan without error: the paper's matrix is 135 cases sharing 9
/// no-rock references (one per (φ_s, Gn)); the porous sweep shares one reference.
#[test]
fn shipped_sweeps_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/sweeps");
    for (file, cases, refs) in [
        ("paper_single_channel.toml", 135, 9),
        ("porous.toml", 3, 1),
        ("hydraulic_baseline.toml", 15, 1),
    ] {
        let plan = rockflow::sweep::SweepSpec::load(&dir.join(file))
            .unwrap()
            .plan()
            .unwrap();
        assert_eq!(
            (plan.cases.len(), plan.references.len()),
            (cases, refs),
            "{file}"
        );
    }
}
