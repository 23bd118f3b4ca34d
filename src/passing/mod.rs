//! Passing ability (paper §4.1, Eqs 14–15): fluxes of fluid and particles through a
//! cross-section, averaged over windows, and the passing factor against the same scene with
//! the rocks removed.

pub mod channels;
pub mod flux;
pub mod throat_bins;

use crate::backend::create_solver;
use crate::case::{BackendChoice, Case, SceneKind};
use crate::scene::Scene;
use crate::simulation::{self, RunOptions, Summary};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Per-window and mean fluxes through the section S of one run (lattice units: area per
/// time step, positive downstream, i.e. along the body force).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct FluxStats {
    /// Fluid flux Q_f = Σ_section (1 − ε)·u_n of each window.
    pub q_f_windows: Vec<f64>,
    /// Solid flux Q_s = particle area crossing per step, of each window.
    pub q_s_windows: Vec<f64>,
    /// Means over the windows.
    pub q_f: f64,
    pub q_s: f64,
    /// The particle flux was zero over the last `jam_windows` windows.
    pub jammed: bool,
    /// Moving-particle solid fraction the packing reached (φ_s actually used).
    pub phi_s_reached: f64,
    /// Steps per window.
    pub window: u64,
}

/// `summary.json`'s `passing` object (Eqs 14–15).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct PassingResult {
    pub pf: f64,
    pub pf_s: f64,
    pub pf_f: f64,
    /// φ_s^p = Q_s/(Q_s + Q_f).
    pub phi_s_passed: f64,
    pub q_s: f64,
    pub q_f: f64,
    pub q_s0: f64,
    pub q_f0: f64,
    pub windows: usize,
    /// Standard deviation of PF over the windows (each window against the reference mean).
    pub pf_window_std: f64,
    pub pf_s_window_std: f64,
    pub pf_f_window_std: f64,
    pub jammed: bool,
    pub phi_s_reached: f64,
}

/// PF, PF_s, PF_f and φ_s^p of a run against its no-rock reference.
pub fn passing_factor(run: &FluxStats, reference: &FluxStats) -> PassingResult {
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
        // The same box and packing seed without rocks (as the single channel).
        SceneKind::Rockfill => r.scene.rocks = false,
    }
    r.regenerated(file)
}

/// Whether a case has rocks to remove (so its passing factor needs a reference run).
pub fn has_rocks(case: &Case) -> bool {
    match case.scene.kind {
        SceneKind::None => case.particles.iter().any(|p| p.fixed),
        SceneKind::SingleChannel => case.scene.rocks,
        SceneKind::Porous => case.scene.rocks && case.scene.narrow_channels > 0,
        // A rockfill's no-rock box is as wide as the section: at the rockfill's gradient it
        // flows far past the Mach limit (rockfill_large: bound Mach 61), so no reference is
        // run; compare rockfills with one another (channels.csv).
        SceneKind::Rockfill => false,
    }
}

/// Runs a case with `[flux]` statistics and returns them; writes the usual outputs to
/// `opts.out_dir`, and with a `reference` the passing factor into summary.json's `passing`.
pub fn run_flux(
    case: &Case,
    case_file: &Path,
    backend: BackendChoice,
    reference: Option<&FluxStats>,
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
    if let Some(r) = reference {
        summary.passing = Some(passing_factor(&stats, r));
        simulation::write_summary(opts, &summary)?;
    }
    Ok((summary, stats))
}
