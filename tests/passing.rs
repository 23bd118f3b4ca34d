//! Passing-ability guarantees (paper §4.1):
//! - the fluid flux the section meter reports in the empty single channel is the analytic
//!   slit flux G·W³/(12 μ), corrected by three stated analytic terms (the midpoint sum over the
//!   cells, the half-way bounce-back slip of the MRT scheme, the Bingham plug), to 6e-7 in f64
//!   and 6e-5 in f32;
//! - on an explicit rockfill, the throat's line integral equals the section meter on the same
//!   row to f64 round-off, and the open channel below carries 0–5 % more than the throat's
//!   (1 − ε)-weighted integral (the rocks' partially covered edge cells);
//! - a tiny single-channel pair through the real sweep runner: the wide gap (Ar = 6) passes
//!   most of the reference flux and the narrow one (Ar = 1.3) almost none and jams, against a
//!   reference whose flux is positive and finite; a rerun reruns nothing.

mod common;
use common::*;
use rockflow::case::BackendChoice;
use rockflow::passing::{self, FluxStats};

use rockflow::simulation::RunOptions;
use std::path::Path;

fn run(c: &rockflow::case::Case) -> (rockflow::simulation::Summary, FluxStats) {
    let dir = tempfile::tempdir().unwrap();
    passing::run_flux(
        c,
        Path::new("<test>"),
        BackendChoice::Cpu,
        passing::References::default(),
        &RunOptions {
            out_dir: dir.path().to_path_buf(),
            progress: false,
            ..Default::default()
        },
    )
    .unwrap()
}

/// The flux the meter should report in the empty channel (per unit depth, ρ = 1): the slit
/// flux Q = G·W³/(12 ν) times 1 plus three terms:
/// - 1/(2W²): the meter sums u at the cell centres x + ½, x = 0..W, between walls at 0 and W;
///   for a parabola that midpoint sum exceeds the integral by −Σu''/24 = G·W/(24 ν);
/// - (16Λ − 3)/(2W²): the slip u_s = (16Λ − 3)·G/(24 ν) that the half-way bounce-back leaves
///   on the two-relaxation-time (here MRT: s_ν, s_q) Poiseuille solution, zero at the "magic"
///   Λ = (1/s_ν − ½)(1/s_q − ½) = 3/16 (He et al., J. Stat. Phys. 87, 115 (1997) for BGK;
///   Ginzburg & d'Humières, Phys. Rev. E 68, 066614 (2003) for TRT/MRT); checked on this
///   code: for s_q = 0.8, 1.2, 1.52 and 1.9 the flux moves with this term to within 4e-6;
/// - −3/2·b + ½·b³, b = τ0/(G·W/2): the Bingham plug of half-width τ0/G (Bird, Stewart &
///   Lightfoot, Transport Phenomena, Bingham slit flow), exact here for Papanastasiou m = 1e8.
fn expected_channel_flux(c: &rockflow::case::Case) -> f64 {
    let g = -c.fluid.body_force[1] * c.fluid.density;
    let (w, nu) = (c.domain.nx as f64, c.fluid.plastic_viscosity());
    let lambda = 3.0 * nu * (1.0 / c.fluid.s_q - 0.5);
    let b = c.fluid.yield_stress / (g * w / 2.0);
    let q = g * w.powi(3) / (12.0 * nu);
    q * (1.0 + 1.0 / (2.0 * w * w) + (16.0 * lambda - 3.0) / (2.0 * w * w) - 1.5 * b
        + 0.5 * b.powi(3))
}

#[test]
fn empty_channel_flux_is_plane_poiseuille() {
    use rockflow::case::Precision;
    // No rocks, no particles. The flow is steady after 8000 steps (ν = 0.4, W = 48: the
    // slowest mode decays as exp(−π²νt/W²), e^−14 by then; 16k and 32k steps give the same
    // flux to all digits).
    let base = case(
        TINY_CHANNEL,
        &[
            "scene.rocks=false",
            "scene.phi_s=0.0",
            "flux.warmup=8000",
            "flux.windows=2",
        ],
    );
    assert!(
        base.fluid.yield_stress > 0.0,
        "the scene's mortar is Bingham"
    );
    let mut newtonian = base.clone();
    newtonian.fluid.yield_stress = 0.0;
    // Relative error vs expected_channel_flux:
    // f64: measured −2.1e-7 (Newtonian), −1.7e-7 (Bingham); bound 6e-7 (3×).
    // f32 (the default state): measured +2.5e-5 (Newtonian), +2.0e-5 (Bingham): the f32
    // round-off of the stored populations; bound 6e-5 (3×). For scale, the raw slit flux is
    // off by −4.4e-4 (Bingham −1.4e-3, slip +7.4e-4, midpoint sum +2.2e-4).
    for (name, fluid_of, precision, tol) in [
        ("Newtonian, f64", &newtonian, Precision::F64, 6e-7),
        ("Bingham, f64", &base, Precision::F64, 6e-7),
        ("Newtonian, f32", &newtonian, Precision::F32, 6e-5),
        ("Bingham, f32", &base, Precision::F32, 6e-5),
    ] {
        let mut c = fluid_of.clone();
        c.run.precision = precision;
        let (_, stats) = run(&c);
        let expected = expected_channel_flux(&c);
        let err = (stats.q_f - expected) / expected;
        let a = -c.fluid.body_force[1];
        let raw = a * (c.domain.nx as f64).powi(3) / (12.0 * c.fluid.plastic_viscosity());
        eprintln!(
            "{name}: Q_f = {:.9e}, expected {expected:.9e}, error {err:.2e} (raw slit flux {:.2e})",
            stats.q_f,
            (stats.q_f - raw) / raw
        );
        assert!(err.abs() < tol, "{name}: flux off by {err:.3e}");
        assert_eq!(stats.q_s, 0.0);
    }
}

/// The issue's CI pair, through the real sweep runner: one shared no-rock reference, Ar well
/// above and well below 2; the wide gap passes more, the reference flux is positive and
/// finite, and a second invocation reruns nothing (resumable).
#[test]
fn sweep_of_a_wide_and_a_narrow_gap() {
    use rockflow::sweep::{run_sweep, SimulationRunner, SweepOptions};
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY_CHANNEL).unwrap();
    let spec = dir.path().join("sweep.toml");
    std::fs::write(&spec, "base = \"tiny.toml\"\n[axes]\nar = [6.0, 1.3]\n").unwrap();
    let out = dir.path().join("out");
    let opts = SweepOptions {
        jobs: 2,
        shard: None,
        progress: false,
        plots: true,
        batch: None,
    };
    let runner = SimulationRunner {
        backend: Some(BackendChoice::Cpu),
    };
    let report = run_sweep(&spec, &out, &opts, &runner).unwrap();
    assert_eq!(
        (
            report.cases,
            report.references,
            report.hydraulic,
            report.open
        ),
        (2, 1, 2, 1)
    );
    assert!(!report.any_failed());
    let table = rockflow::sweep::results::read_csv(&out.join("results.csv")).unwrap();
    let pf: Vec<(f64, rockflow::passing::PassingResult)> = table
        .rows
        .iter()
        .map(|r| (r.axis_f64("ar").unwrap(), r.passing.clone().unwrap()))
        .collect();
    for (ar, p) in &pf {
        eprintln!(
            "Ar = {ar}: PF = {:.3} (PF_s {:.3}, PF_f {:.3}), Q_s0 + Q_f0 = {:.4e}, jammed {:?}",
            p.pf,
            p.pf_s,
            p.pf_f,
            p.q_s0 + p.q_f0,
            p.jammed
        );
        eprintln!(
            "  PF_hyd = {:.3}, PF_rel = {:.3}",
            p.pf_hyd.unwrap(),
            p.pf_rel.unwrap()
        );
        let q0 = p.q_s0 + p.q_f0;
        assert!(q0.is_finite() && q0 > 0.0, "reference flux {q0}");
        assert!(p.pf.is_finite());
    }
    let (wide, narrow) = (&pf[0], &pf[1]);
    assert_eq!((wide.0, narrow.0), (6.0, 1.3));
    // Both cases share the one reference.
    assert_eq!((wide.1.q_s0, wide.1.q_f0), (narrow.1.q_s0, narrow.1.q_f0));
    // The wide gap passes most of the flux but not all (the rocks narrow the channel):
    // measured PF = 0.861, so 1 − PF = 0.139; bound 1 − PF < 0.42 (3×).
    assert!(
        wide.1.pf < 1.0 && 1.0 - wide.1.pf < 0.42,
        "PF(Ar 6) = {}",
        wide.1.pf
    );
    assert_eq!(
        wide.1.jammed,
        Some(false),
        "particles keep passing at Ar = 6"
    );
    // The narrow gap (7.8 cells for 6-cell particles, below the paper's critical Ar ≈ 2)
    // passes almost nothing and jams: measured PF = 0.014; bound 0.042 (3×).
    assert!(narrow.1.pf < 0.042, "PF(Ar 1.3) = {}", narrow.1.pf);
    assert_eq!(
        narrow.1.jammed,
        Some(true),
        "no particle crosses at Ar = 1.3 late in the run"
    );
    let again = run_sweep(&spec, &out, &opts, &runner).unwrap();
    assert_eq!(
        (again.cases_run, again.references_run, again.hydraulic_run),
        (0, 0, 0)
    );
}

/// Two replicas of a tiny two-point sweep through the real runner, end to end: 4 case runs
/// with 2 seeds (distinct packings), one shared no-rock reference, one hydraulic reference
/// per Ar; results.csv has a row per run, summary.csv a row per point with a finite t interval
/// over the two replicas, findings.md reads both normalisations, the plots include PF_rel.
#[test]
fn two_replica_sweep_end_to_end() {
    use rockflow::sweep::{run_sweep, SimulationRunner, SweepOptions};
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY_CHANNEL).unwrap();
    let spec = dir.path().join("sweep.toml");
    std::fs::write(
        &spec,
        "base = \"tiny.toml\"\nset = [\"flux.warmup=300\", \"flux.window=300\", \"flux.windows=2\", \"flux.jam_windows=1\"]\nreplicas = 2\n[axes]\nar = [6.0, 1.5]\nphi_s = [0.25]\ngn = [266]\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let opts = SweepOptions {
        jobs: 2,
        ..Default::default()
    };
    let runner = SimulationRunner {
        backend: Some(BackendChoice::Cpu),
    };
    let report = run_sweep(&spec, &out, &opts, &runner).unwrap();
    assert!(!report.any_failed(), "{:?}", report.failed);
    assert_eq!(
        (report.cases, report.references, report.hydraulic),
        (4, 1, 2)
    );
    let table = rockflow::sweep::results::read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(table.rows.len(), 4);
    let seed_of = |name: &str| -> u64 {
        let text = std::fs::read_to_string(out.join("cases").join(name).join("case.toml")).unwrap();
        let v: toml::Table = toml::from_str(&text).unwrap();
        v["scene"]["seed"].as_integer().unwrap() as u64
    };
    let (s0, s1) = (
        seed_of("ar=6.0_phi_s=0.25_gn=266_replica=0"),
        seed_of("ar=6.0_phi_s=0.25_gn=266_replica=1"),
    );
    assert_eq!(s0, 3, "replica 0 keeps scene.seed");
    assert_eq!(s1, rockflow::sweep::spec::replica_seed(3, 1));
    assert_ne!(s0, s1);
    let text = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let (_, rows) = rockflow::sweep::summary::parse_csv(&text).unwrap();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        eprintln!("{r:?}");
        assert_eq!(r.runs, 2);
        let (m, h) = (r.pf_mean.unwrap(), r.pf_ci95.unwrap());
        assert!(m.is_finite() && h.is_finite() && h >= 0.0);
        assert!(r.pf_rel_mean.unwrap().is_finite() && r.pf_rel_ci95.is_some());
        let (lo, hi) = (r.jam_ci_low.unwrap(), r.jam_ci_high.unwrap());
        assert!(0.0 <= lo && lo <= r.jam_probability.unwrap() && hi <= 1.0);
    }
    let md = std::fs::read_to_string(out.join("findings.md")).unwrap();
    assert!(
        md.contains("Runs per point: 2.") && md.contains("PF_rel"),
        "{md}"
    );
    assert!(out.join("plots/pf_rel_vs_ar_by_gn.png").is_file());
}

/// Runs `c` with the given references and returns its summary's passing factors.
fn passing_of(
    c: &rockflow::case::Case,
    no_rock: &FluxStats,
    hydraulic: &FluxStats,
    open: &FluxStats,
) -> rockflow::passing::PassingResult {
    let dir = tempfile::tempdir().unwrap();
    let (s, _) = passing::run_flux(
        c,
        Path::new("<test>"),
        BackendChoice::Cpu,
        passing::References {
            no_rock: Some(no_rock),
            hydraulic: Some(hydraulic),
            open: Some(open),
        },
        &RunOptions {
            out_dir: dir.path().to_path_buf(),
            progress: false,
            ..Default::default()
        },
    )
    .unwrap();
    let text = std::fs::read_to_string(dir.path().join("summary.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert!(json["passing"]["pf_hyd"].is_f64() && json["passing"]["pf_rel"].is_f64());
    s.passing.unwrap()
}

/// The hydraulic references: the same scene with its rocks and no moving discs, and the open
/// channel with neither (both fluid only).
/// - A scene with no moving discs (φ_s = 0) is its own hydraulic reference, and its no-rock
///   reference is its open channel: each pair run twice gives the same fluxes (the CPU run is
///   deterministic), so PF_rel = 1 within 1e-6, and it reports `jammed` as null, not as a jam.
/// - PF_hyd of a case with particles is the fluid-only section flux ratio Q_f(rocks, no
///   discs)/Q_f(no rocks, no discs), and PF_rel = PF/PF_hyd.
#[test]
fn hydraulic_reference_of_the_same_rocks() {
    let f = Path::new("<test>");
    let short = ["flux.warmup=500", "flux.window=500", "flux.windows=2"];
    let c = case(TINY_CHANNEL, &[&["scene.ar=1.5"][..], &short].concat());
    let no_rock = run(&passing::reference_case(&c, f).unwrap()).1;
    let hyd_case = passing::hydraulic_case(&c, f).unwrap();
    assert!(hyd_case.particles.iter().all(|p| p.fixed) && hyd_case.particles.len() == 2);
    let hydraulic = run(&hyd_case).1;
    assert_eq!(hydraulic.q_s, 0.0);
    assert_eq!(hydraulic.jammed, None, "no moving disc, nothing to jam");
    let open_case = passing::open_case(&c, f).unwrap();
    assert!(
        open_case.particles.is_empty(),
        "the open channel has no discs"
    );
    let open = run(&open_case).1;
    assert_eq!(open.q_s, 0.0);

    // The fluid-only scene against its own references.
    let fluid_only = case(
        TINY_CHANNEL,
        &[&["scene.ar=1.5", "scene.phi_s=0.0"][..], &short].concat(),
    );
    assert_eq!(passing::hydraulic_case(&fluid_only, f).unwrap(), hyd_case);
    assert_eq!(passing::open_case(&fluid_only, f).unwrap(), open_case);
    // The hydraulic radius shrinks only moving discs: a case at r_h = 0.8 shares both
    // fluid-only references with r_h = 1 (its no-rock reference, with moving discs, does not).
    let slim = case(
        TINY_CHANNEL,
        &[
            &["scene.ar=1.5", "coupling.hydraulic_radius=0.8"][..],
            &short,
        ]
        .concat(),
    );
    assert_eq!(passing::hydraulic_case(&slim, f).unwrap(), hyd_case);
    assert_eq!(passing::open_case(&slim, f).unwrap(), open_case);
    assert_ne!(
        passing::reference_case(&slim, f).unwrap(),
        passing::reference_case(&c, f).unwrap()
    );
    let own_no_rock = run(&passing::reference_case(&fluid_only, f).unwrap()).1;
    let p = passing_of(&fluid_only, &own_no_rock, &hydraulic, &open);
    eprintln!(
        "fluid only: PF = {}, PF_hyd = {:?}, PF_rel = {:?}",
        p.pf, p.pf_hyd, p.pf_rel
    );
    assert!(
        (p.pf_rel.unwrap() - 1.0).abs() < 1e-6,
        "PF_rel {:?}",
        p.pf_rel
    );
    assert_eq!(p.jammed, None);

    // With particles: PF_hyd is the fluid-only flux ratio, PF_rel = PF/PF_hyd (f64 division:
    // a few ulp).
    let p = passing_of(&c, &no_rock, &hydraulic, &open);
    let want = hydraulic.q_f / open.q_f;
    eprintln!(
        "Ar 1.5, φ_s 0.25: PF = {:.4}, PF_hyd = {:.4}, PF_rel = {:.4}",
        p.pf,
        p.pf_hyd.unwrap(),
        p.pf_rel.unwrap()
    );
    assert!((p.pf_hyd.unwrap() - want).abs() <= 1e-12 * want);
    assert!((p.pf_rel.unwrap() * p.pf_hyd.unwrap() - p.pf).abs() <= 1e-12 * p.pf);
    assert!(p.jammed.is_some());
}

/// A rockfill given as a list of fixed discs (not generated): the two rocks of a single channel
/// leave one throat, found automatically, 16 cells wide. All the fluid passes it:
/// - with the section S through the throat's own row and both meters sampling the same steps,
///   the throat's line integral (76 pieces of ¼ cell) and the section's row sum add the same
///   (1 − ε)·u of the same cells, so they agree to f64 round-off;
/// - with S in the open channel below, S carries 0–5 % more than the throat's integral: the
///   rocks' partially covered edge cells still carry LBM flow, which the (1 − ε) weight
///   counts only in part, and there are no such cells in the open channel.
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
channel_every = 10
sample_every = 10
"#;
    // Same row: measured 2.4e-16; bound 1e-14, the f64 summation bound N·u = 76 × 1.1e-16
    // for terms of one sign (Higham, Accuracy and Stability of Numerical Algorithms, §4.2).
    // (With the channel meter sampling every 50 steps instead, the two differ by 3.6e-6: the
    // flow still drifts by ~1e-3 per 6000 steps.)
    // Below: the gap (Q_S − q_throat)/Q_S measured 2.87 % after 6000–8000 steps; it shrinks
    // slowly as the flow in the edge cells decays (3.0 % at 2000 steps, 2.0 % at 56 000).
    // Bound 5 % (1.7×).
    for (section, lo, hi) in [(30.0, -1e-14, 1e-14), (10.0, 0.0, 0.05)] {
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
        let gap = (stats.q_f - t.q_f) / stats.q_f;
        eprintln!(
            "section y = {section}: throat q_f = {:.9e}, section Q_f = {:.9e}, gap {gap:.2e}; {} throats",
            t.q_f,
            stats.q_f,
            ch.len()
        );
        assert!(stats.q_f > 0.0);
        assert!(
            gap > lo && gap < hi,
            "section y = {section}: (Q_S − q_throat)/Q_S = {gap:.3e}, outside ({lo}, {hi})"
        );
        assert_eq!(t.role, "main");
    }
}

/// The shipped sweep files plan without error: the paper's matrix is 135 cases sharing 9
/// no-rock references (one per (φ_s, Gn)); the porous sweep shares one reference.
#[test]
fn shipped_sweeps_plan() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("cases/sweeps");
    // Hydraulic references: one per (Ar, Gn) in the paper's matrix (not per φ_s), one per
    // porous case (the rockfills differ), one per Ar in the fluid-only baseline. Open channels:
    // one per Gn of a single-channel sweep; the porous cases share one (the same seed's
    // rockfill with every throat wide, fluid only).
    for (file, cases, refs, hydraulic, open) in [
        // 135 points × 4 replicas: the replicas share their point's references.
        ("paper_single_channel.toml", 540, 9, 45, 3),
        // 15 Ar × 2 φ_s × 4 replicas at one Gn.
        ("paper_single_channel_replicas.toml", 120, 2, 15, 1),
        // The Gn = 133 slice at hydraulic radius 0.9 R and 0.8 R: as the slice at R.
        ("paper_single_channel_replicas_rh09.toml", 120, 2, 15, 1),
        ("paper_single_channel_replicas_rh08.toml", 120, 2, 15, 1),
        ("porous.toml", 3, 1, 3, 1),
        // 3 N × 4 replicas: each replica's seed lays out its own rockfill, so each run has its
        // own hydraulic reference and each seed its own open channel; the no-rock reference is
        // the point's (the base seed's), shared as in the single channel.
        ("porous_replicas.toml", 12, 1, 12, 4),
        ("hydraulic_baseline.toml", 15, 1, 15, 1),
    ] {
        let plan = rockflow::sweep::SweepSpec::load(&dir.join(file))
            .unwrap()
            .plan()
            .unwrap();
        assert_eq!(
            (
                plan.cases.len(),
                plan.references.len(),
                plan.hydraulic.len(),
                plan.open.len()
            ),
            (cases, refs, hydraulic, open),
            "{file}"
        );
    }
}

/// The section flux Σ(1 − ε)u·n of a uniform flow is the width times the velocity, at any
/// fluid density: a uniform flow in a periodic box stays uniform (Galilean invariance of the
/// collision), and the meter's velocity is j/ρ, not j (densities 0.5 and 2 tell them apart).
/// f64 state: round-off only.
#[test]
fn uniform_flow_flux_is_width_times_velocity_at_any_density() {
    for density in [0.5, 2.0] {
        let c = case(
            &format!(
                r#"
[domain]
units = "lattice"
nx = 12
ny = 10
[boundary]
x = "periodic"
y = "periodic"
[fluid]
density = {density}
viscosity = 0.1
[initial]
kind = "uniform"
velocity = [0.01, 0.05]
[run]
steps = 20
precision = "f64"
"#
            ),
            &[],
        );
        let (_, mut s) = solver(&c, rockflow::case::BackendChoice::Cpu);
        s.advance(20).unwrap();
        let probes = [([0.0, 1.0], 0.05), ([0.0, -1.0], -0.05)].map(|(normal, u)| {
            let k = s
                .add_probe(rockflow::coupling::probes::FluxProbe::Row { y: 5, normal })
                .unwrap();
            (k, u)
        });
        let fluxes = s.probe_fluxes().unwrap();
        for (k, u) in probes {
            let q = fluxes[k];
            let want = 12.0 * u;
            // f64 round-off of Σ over 12 cells of (j + F/2)/ρ: a few ulp, bound 1e-13.
            assert!(
                ((q - want) / want).abs() < 1e-13,
                "density {density}: flux {q} vs {want}"
            );
        }
    }
}
