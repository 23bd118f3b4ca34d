//! The passing study (paper §4.1, Eqs 14–15), above the run loop: a case's references (the
//! same scene with the rocks removed, and the hydraulic one: its rocks with no moving discs),
//! the runs, and the passing factors of the case against them. The run loop
//! (`crate::simulation`) only feeds the probes (`crate::probes`: the section flux meter and the
//! throat meter) and knows nothing of references; sweeps and replicas (`crate::sweep`) sit
//! above this.

// The probes the run loop feeds live below it (`crate::probes`); re-exported here under their
// former paths.
pub use crate::probes::{channels, flux, FluxStats, PassingResult};

use crate::backend::create_solver;
use crate::case::{BackendChoice, Case, SceneKind};
use crate::scene::Scene;
use crate::simulation::{self, RunOptions, Status, Summary};
use anyhow::Context;
use std::path::Path;

/// PF, PF_s, PF_f and φ_s^p of a run against its no-rock reference, and with the hydraulic
/// reference (rocks, no moving discs) PF_hyd and PF_rel.
pub fn passing_factor(
    run: &FluxStats,
    reference: &FluxStats,
    hydraulic: Option<&FluxStats>,
) -> PassingResult {
    let q0 = reference.q_s + reference.q_f;
    let per_window = |q: &[f64]| -> f64 {
        let v: Vec<f64> = q.iter().map(|x| x / q0).collect();
        std_dev(&v)
    };
    let total: Vec<f64> = run
        .q_s_windows
        .iter()
        .zip(&run.q_f_windows)
        .map(|(s, f)| s + f)
        .collect();
    let q = run.q_s + run.q_f;
    PassingResult {
        pf: q / q0,
        pf_s: run.q_s / q0,
        pf_f: run.q_f / q0,
        phi_s_passed: if q != 0.0 { run.q_s / q } else { 0.0 },
        q_s: run.q_s,
        q_f: run.q_f,
        q_s0: reference.q_s,
        q_f0: reference.q_f,
        windows: run.q_f_windows.len(),
        pf_window_std: per_window(&total),
        pf_s_window_std: per_window(&run.q_s_windows),
        pf_f_window_std: per_window(&run.q_f_windows),
        jammed: run.jammed,
        phi_s_reached: run.phi_s_reached,
        pf_hyd: hydraulic.map(|h| (h.q_s + h.q_f) / q0),
        pf_rel: hydraulic.map(|h| q / (h.q_s + h.q_f)),
    }
}

fn std_dev(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

/// The passing-factor reference (Q_s0, Q_f0) of a case:
/// - a single channel, or a case listing its own rocks: the same scene with the rocks
///   removed (Eq 14); a generated scene is regenerated without rocks (same packing rule and
///   seed, over the whole free area), a listed one loses its fixed particles;
/// - a porous rockfill: the same generator with no narrow channel (`narrow_channels = 0`).
///   Without rocks, a 400-cell-wide channel at the paper's Gn would flow at Mach > 1, so the
///   porous passing factor compares against the rockfill whose throats are all wide.
///
/// The result is regenerated and validated; parameters the reference does not use (the
/// single channel's `ar`) are set to their defaults, so cases that differ only in them share
/// one reference (and one identical case text).
pub fn reference_case(case: &Case, file: &Path) -> Result<Case, crate::case::CaseError> {
    let mut r = case.clone();
    match r.scene.kind {
        SceneKind::None => r.particles.retain(|p| !p.fixed),
        SceneKind::SingleChannel => {
            r.scene.rocks = false;
            r.scene.ar = crate::case::SceneCase::default().ar;
        }
        SceneKind::Porous => r.scene.narrow_channels = 0,
    }
    r.regenerated(file)
}

/// The hydraulic reference of a case: the same scene with its rocks and no moving discs
/// (fluid only). A generated scene is regenerated at φ_s = 0; a listed one loses its moving
/// particles. It depends only on the geometry, Gn and the fluid: parameters that then do not
/// matter are reset to their defaults, so cases that differ only in them (φ_s, and for the
/// single channel, whose rocks are not random, the seed) share one reference. A porous
/// rockfill keeps its seed: its rocks are placed at random.
pub fn hydraulic_case(case: &Case, file: &Path) -> Result<Case, crate::case::CaseError> {
    let mut r = case.clone();
    let defaults = crate::case::SceneCase::default();
    match r.scene.kind {
        SceneKind::None => r.particles.retain(|p| p.fixed),
        SceneKind::SingleChannel => {
            r.scene.phi_s = 0.0;
            r.scene.seed = defaults.seed;
            r.scene.particle_density = defaults.particle_density;
        }
        SceneKind::Porous => {
            r.scene.phi_s = 0.0;
            r.scene.particle_density = defaults.particle_density;
        }
    }
    r.regenerated(file)
}

/// Whether a case has rocks to remove (so its passing factor needs a reference run).
pub fn has_rocks(case: &Case) -> bool {
    match case.scene.kind {
        SceneKind::None => case.particles.iter().any(|p| p.fixed),
        SceneKind::SingleChannel => case.scene.rocks,
        SceneKind::Porous => case.scene.rocks && case.scene.narrow_channels > 0,
    }
}

/// The reference fluxes a case's passing factor is measured against.
#[derive(Clone, Copy, Debug, Default)]
pub struct References<'a> {
    /// The no-rock reference (Eq 14's Q_s0 + Q_f0); without it there is no passing factor.
    pub no_rock: Option<&'a FluxStats>,
    /// The hydraulic reference (rocks, no moving discs): PF_hyd and PF_rel.
    pub hydraulic: Option<&'a FluxStats>,
}

/// Runs a case with `[flux]` statistics and returns them; writes the usual outputs to
/// `opts.out_dir`, and with a no-rock reference the passing factor into summary.json's
/// `passing`.
pub fn run_flux(
    case: &Case,
    case_file: &Path,
    backend: BackendChoice,
    references: References<'_>,
    opts: &RunOptions,
) -> anyhow::Result<(Summary, FluxStats)> {
    if case.flux.windows == 0 {
        anyhow::bail!(
            "{}: `flux.windows` = 0: a passing study needs flux windows (set flux.windows and flux.window)",
            case_file.display()
        );
    }
    // The case comes generated and validated (Case::load, reference_case).
    let scene = Scene::build(case, case_file)?;
    let mut solver = create_solver(&scene, backend, case.run.precision)?;
    let mut summary = simulation::run(case, &scene, solver.as_mut(), opts)?;
    let stats = summary
        .flux
        .clone()
        .ok_or_else(|| anyhow::anyhow!("the run produced no flux statistics"))?;
    if let Some(r) = references.no_rock {
        summary.passing = Some(passing_factor(&stats, r, references.hydraulic));
        simulation::write_summary(opts, &summary)?;
    }
    Ok((summary, stats))
}

/// The passing study of one case (`rockflow run` of a case with `[flux]` windows): when the
/// case has rocks, the no-rock reference (into OUT/reference) and the hydraulic reference, the
/// same rocks with no moving discs (into OUT/hydraulic), then the case itself with its
/// passing factors.
pub fn run_study(
    c: &Case,
    case: &std::path::Path,
    out: &std::path::Path,
    progress: bool,
) -> anyhow::Result<Summary> {
    let reference_run = |rc: &Case, what: &str, folder: &str| -> anyhow::Result<FluxStats> {
        let dir = out.join(folder);
        crate::errln!(
            "{what} ({} moving discs) → {}",
            rc.particles.iter().filter(|p| !p.fixed).count(),
            dir.display()
        );
        let (s, stats) = run_flux(
            rc,
            case,
            c.run.backend,
            References::default(),
            &RunOptions {
                out_dir: dir,
                progress,
            },
        )
        .with_context(|| format!("{what} of {}", case.display()))?;
        if s.status != Status::Completed {
            anyhow::bail!("the {what} did not complete: {}", s.message);
        }
        Ok(stats)
    };
    let (reference, hydraulic) = if has_rocks(c) {
        let no_rock = reference_run(&reference_case(c, case)?, "reference run", "reference")?;
        let hydraulic = reference_run(
            &hydraulic_case(c, case)?,
            "hydraulic reference run (the rocks, no moving discs)",
            "hydraulic",
        )?;
        (Some(no_rock), Some(hydraulic))
    } else {
        (None, None)
    };
    crate::errln!("running {} → {}", case.display(), out.display());
    let (summary, _) = run_flux(
        c,
        case,
        c.run.backend,
        References {
            no_rock: reference.as_ref(),
            hydraulic: hydraulic.as_ref(),
        },
        &RunOptions {
            out_dir: out.to_path_buf(),
            progress,
        },
    )
    .with_context(|| format!("running {}", case.display()))?;
    Ok(summary)
}
