//! The passing study (paper §4.1, Eqs 14–15), above the run loop: a case's references (the
//! same scene with the rocks removed; the hydraulic one, its rocks with no moving discs; and
//! the open channel, neither rocks nor moving discs),
//! the runs, and the passing factors of the case against them. The run loop
//! (`crate::simulation`) only feeds the probes (`crate::probes`: the section flux meter and the
//! throat meter) and knows nothing of references; sweeps and replicas (`crate::sweep`) sit
//! above this.

// The probes the run loop feeds live below it (`crate::probes`); re-exported here under their
// former paths.
pub use crate::probes::{channels, flux, throat_bins, FluxStats, PassingResult};

use crate::backend::create_solver;
use crate::case::{BackendChoice, Case, SceneKind};
use crate::scene::Scene;
use crate::simulation::{self, RunOptions, Status, Summary};
use anyhow::Context;
use std::path::Path;

/// The value of the first `run.steps=…` among `--set`-style overrides, if any.
pub fn steps_override(set: &[String]) -> Option<&str> {
    set.iter().find_map(|a| {
        let (key, value) = a.split_once('=')?;
        (key.trim() == "run.steps").then(|| value.trim())
    })
}

/// `run.steps` given to a `[flux]` case, whose length its windows set, is refused (bad input,
/// exit 2) naming `field` (where it came from: `--steps`, `--set run.steps`, a sweep's
/// `set` or axis), the value and the run's real length. Any other case passes.
pub fn refuse_steps_on_flux(
    file: &Path,
    case: &Case,
    field: &str,
    value: &str,
) -> Result<(), crate::case::CaseError> {
    if case.flux.windows == 0 {
        return Ok(());
    }
    Err(crate::case::CaseError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        value: value.into(),
        reason: format!(
            "a [flux] case runs flux.warmup + flux.window × flux.windows = {} steps; set those instead (e.g. --set flux.windows=N)",
            case.total_steps()
        ),
    })
}

/// The hydraulic pair of references: the case's rocks with no moving discs, and the open
/// channel (no rocks, no moving discs). Both are fluid only.
#[derive(Clone, Copy, Debug)]
pub struct Hydraulic<'a> {
    /// The rocks kept, no moving discs: Q_hyd.
    pub rocks: &'a FluxStats,
    /// No rocks, no moving discs: Q_open.
    pub open: &'a FluxStats,
}

/// PF, PF_s, PF_f and φ_s^p of a run against its no-rock reference (Eqs 14–15), and with the
/// hydraulic pair PF_hyd = Q_hyd/Q_open (the rocks' hydraulic resistance, fluid only) and
/// PF_rel = PF/PF_hyd.
///
/// PF_rel is a double ratio, (Q/Q_hyd)·(Q_open/Q0): the suspension's flux through the rocks
/// against the fluid's through the same rocks, over the same ratio in the open channel. It is
/// 1 where the rocks leave the particles as free as the open channel does (a case without rocks,
/// or a scene without moving discs), whatever the particles cost in the open channel.
pub fn passing_factor(
    run: &FluxStats,
    reference: &FluxStats,
    hydraulic: Option<Hydraulic<'_>>,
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
    let pf = q / q0;
    let pf_hyd = hydraulic.map(|h| (h.rocks.q_s + h.rocks.q_f) / (h.open.q_s + h.open.q_f));
    PassingResult {
        pf,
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
        pf_hyd,
        pf_rel: pf_hyd.map(|h| pf / h),
        passages: run.passages,
        clogs: run.clogs.clone(),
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
    crate::scene::regenerated(r, file)
}

/// The hydraulic reference of a case: the same scene with its rocks and no moving discs
/// (fluid only). A generated scene is regenerated at φ_s = 0; a listed one loses its moving
/// particles. It depends only on the geometry, Gn and the fluid: parameters that then do not
/// matter are reset to their defaults, so cases that differ only in them (φ_s, and for the
/// single channel, whose rocks are not random, the seed) share one reference. A porous scene
/// or a rockfill keeps its seed: its rocks are placed at random. `coupling.hydraulic_radius`
/// shrinks only moving discs (fixed rocks always cover with R), so it is reset too: the r_h
/// slices of a study share the r_h = 1 hydraulic and open-channel references.
pub fn hydraulic_case(case: &Case, file: &Path) -> Result<Case, crate::case::CaseError> {
    let mut r = case.clone();
    let defaults = crate::case::SceneCase::default();
    r.coupling.hydraulic_radius = crate::case::CouplingCase::default().hydraulic_radius;
    match r.scene.kind {
        SceneKind::None => r.particles.retain(|p| p.fixed),
        SceneKind::SingleChannel => {
            r.scene.phi_s = 0.0;
            r.scene.seed = defaults.seed;
            r.scene.particle_density = defaults.particle_density;
        }
        // Random rocks: the seed stays.
        SceneKind::Porous | SceneKind::Rockfill => {
            r.scene.phi_s = 0.0;
            r.scene.particle_density = defaults.particle_density;
        }
    }
    crate::scene::regenerated(r, file)
}

/// The open-channel reference of a case: no rocks and no moving discs (fluid only), the
/// hydraulic reference with its rocks removed as for the no-rock reference. PF_hyd is the
/// hydraulic reference's flux against it. Like the hydraulic reference it depends only on the
/// geometry, Gn and the fluid, so a sweep shares it among cases.
pub fn open_case(case: &Case, file: &Path) -> Result<Case, crate::case::CaseError> {
    reference_case(&hydraulic_case(case, file)?, file)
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

/// The reference fluxes a case's passing factor is measured against.
#[derive(Clone, Copy, Debug, Default)]
pub struct References<'a> {
    /// The no-rock reference (Eq 14's Q_s0 + Q_f0); without it there is no passing factor.
    pub no_rock: Option<&'a FluxStats>,
    /// The hydraulic reference (rocks, no moving discs): with `open`, PF_hyd and PF_rel.
    pub hydraulic: Option<&'a FluxStats>,
    /// The open-channel reference (no rocks, no moving discs).
    pub open: Option<&'a FluxStats>,
}

impl<'a> References<'a> {
    /// The hydraulic pair, when both of its runs are there.
    pub fn hydraulic_pair(&self) -> Option<Hydraulic<'a>> {
        Some(Hydraulic {
            rocks: self.hydraulic?,
            open: self.open?,
        })
    }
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
    // The case comes generated and validated (scene::load_case, reference_case).
    let scene = Scene::build(case, case_file)?;
    let mut solver = create_solver(&scene, backend, case.run.precision)?;
    let mut summary = simulation::run(case, &scene, solver.as_mut(), opts)?;
    let stats = summary
        .flux
        .clone()
        .ok_or_else(|| anyhow::anyhow!("the run produced no flux statistics"))?;
    if let Some(r) = references.no_rock {
        summary.passing = Some(passing_factor(&stats, r, references.hydraulic_pair()));
        simulation::write_summary(opts, &summary)?;
    }
    Ok((summary, stats))
}

/// One run of a [`run_flux_batch`]: the case, its file, its backend, references and options.
pub struct FluxRun<'a> {
    pub case: &'a Case,
    pub case_file: &'a Path,
    pub backend: BackendChoice,
    pub references: References<'a>,
    pub opts: RunOptions,
}

/// [`run_flux`] of K runs stepped as one batch ([`simulation::run_batch`]); one result per
/// run, in order. A run whose scene or solver cannot be built fails alone.
pub fn run_flux_batch(runs: &[FluxRun<'_>]) -> Vec<anyhow::Result<(Summary, FluxStats)>> {
    let mut results: Vec<Option<anyhow::Result<(Summary, FluxStats)>>> =
        runs.iter().map(|_| None).collect();
    // On the CPU the scenes (the packing) and solvers are built in parallel, like the runs of
    // `--jobs`; on a GPU the scenes are built one after another and the solvers as one batch
    // (`create_batch_solvers`: the fluid-only runs of one variant share an ensemble).
    use rayon::prelude::*;
    let scene = |r: &FluxRun<'_>| -> anyhow::Result<Scene> {
        if r.case.flux.windows == 0 {
            anyhow::bail!(
                "{}: `flux.windows` = 0: a passing study needs flux windows (set flux.windows and flux.window)",
                r.case_file.display()
            );
        }
        Ok(Scene::build(r.case, r.case_file)?)
    };
    let cpu = runs.iter().all(|r| r.backend == BackendChoice::Cpu);
    let made: Vec<anyhow::Result<(Scene, Box<dyn crate::backend::Solver>)>> = if cpu {
        runs.par_iter()
            .map(|r| {
                let scene = scene(r)?;
                let solver = create_solver(&scene, r.backend, r.case.run.precision)?;
                Ok((scene, solver))
            })
            .collect()
    } else {
        device_batch(runs, runs.iter().map(scene).collect())
    };
    let mut built: Vec<(usize, Scene, Box<dyn crate::backend::Solver>)> = Vec::new();
    for (k, m) in made.into_iter().enumerate() {
        match m {
            Ok((scene, solver)) => built.push((k, scene, solver)),
            Err(e) => results[k] = Some(Err(e)),
        }
    }
    let batch: Vec<simulation::BatchCase<'_>> = built
        .iter_mut()
        .map(|(k, scene, solver)| simulation::BatchCase {
            case: runs[*k].case,
            scene,
            solver: solver.as_mut(),
            opts: runs[*k].opts.clone(),
        })
        .collect();
    let summaries = simulation::run_batch(batch);
    for ((k, _, _), summary) in built.iter().zip(summaries) {
        let r = &runs[*k];
        results[*k] = Some(summary.and_then(|mut summary| {
            let stats = summary
                .flux
                .clone()
                .ok_or_else(|| anyhow::anyhow!("the run produced no flux statistics"))?;
            if let Some(no_rock) = r.references.no_rock {
                summary.passing = Some(passing_factor(
                    &stats,
                    no_rock,
                    r.references.hydraulic_pair(),
                ));
                simulation::write_summary(&r.opts, &summary)?;
            }
            Ok((summary, stats))
        }));
    }
    results
        .into_iter()
        .map(|r| r.expect("every run built or failed"))
        .collect()
}

/// The solvers of a device batch for the scenes that were built: one
/// [`crate::backend::create_batch_solvers`] batch when the runs share backend and precision
/// (they do within one batch key), else one solver each.
fn device_batch(
    runs: &[FluxRun<'_>],
    scenes: Vec<anyhow::Result<Scene>>,
) -> Vec<anyhow::Result<(Scene, Box<dyn crate::backend::Solver>)>> {
    let (backend, precision) = (runs[0].backend, runs[0].case.run.precision);
    let shared = runs
        .iter()
        .all(|r| r.backend == backend && r.case.run.precision == precision);
    let ok: Vec<&Scene> = scenes.iter().filter_map(|s| s.as_ref().ok()).collect();
    let mut solvers = if shared {
        crate::backend::create_batch_solvers(&ok, backend, precision)
    } else {
        let ok_runs = runs.iter().zip(&scenes).filter(|(_, s)| s.is_ok());
        ok_runs
            .map(|(r, s)| create_solver(s.as_ref().expect("ok"), r.backend, r.case.run.precision))
            .collect()
    }
    .into_iter();
    scenes
        .into_iter()
        .map(|s| {
            let scene = s?;
            Ok((scene, solvers.next().expect("one solver per scene")?))
        })
        .collect()
}

/// The passing study of one case (`rockflow run` of a case with `[flux]` windows): when the
/// case has rocks, the no-rock reference (into OUT/reference), the hydraulic reference, the
/// same rocks with no moving discs (into OUT/hydraulic), and the open channel, neither rocks
/// nor moving discs (into OUT/open), then the case itself with its passing factors. With
/// `opts.resume` a completed reference is reused from its summary.json and an interrupted one
/// resumed from its checkpoint; an interrupted reference ends the study with its own summary
/// (status `interrupted`).
pub fn run_study(c: &Case, case: &std::path::Path, opts: &RunOptions) -> anyhow::Result<Summary> {
    use crate::run::checkpoint;
    let out = opts.out_dir.as_path();
    let rocks = has_rocks(c);
    let any_checkpoint = checkpoint::exists(out)
        || (rocks
            && ["reference", "hydraulic", "open"]
                .iter()
                .any(|f| checkpoint::exists(&out.join(f))));
    if opts.resume && !any_checkpoint {
        // None yet (a requeued job): the study starts from step 0 (`checkpoint::resume_point`).
        checkpoint::fresh_start(out, c)?;
    }
    let mut main_resume = opts.resume && any_checkpoint;
    // The no-rock, hydraulic and open-channel fluxes, in that order.
    let mut fluxes: Vec<FluxStats> = Vec::new();
    if rocks {
        // With --resume, the case starts afresh when only its references got to a checkpoint.
        main_resume = opts.resume && checkpoint::exists(out);
        let runs = [
            (reference_case(c, case)?, "reference run", "reference"),
            (
                hydraulic_case(c, case)?,
                "hydraulic reference run (the rocks, no moving discs)",
                "hydraulic",
            ),
            (
                open_case(c, case)?,
                "open-channel reference run (no rocks, no moving discs)",
                "open",
            ),
        ];
        for (rc, what, folder) in &runs {
            match study_reference(c, case, opts, rc, what, folder)? {
                Ok(stats) => fluxes.push(stats),
                Err(interrupted) => return Ok(interrupted),
            }
        }
    }
    crate::errln!("running {} → {}", case.display(), out.display());
    let (summary, _) = run_flux(
        c,
        case,
        c.run.backend,
        References {
            no_rock: fluxes.first(),
            hydraulic: fluxes.get(1),
            open: fluxes.get(2),
        },
        &RunOptions {
            resume: main_resume,
            ..opts.clone()
        },
    )
    .with_context(|| format!("running {}", case.display()))?;
    Ok(summary)
}

/// One reference `rc` of the study of `c` (`what`, in `OUT/folder`), on the case's backend:
/// Ok(stats) of a completed reference (with --resume, one completed earlier is not rerun),
/// Err(summary) of an interrupted one.
fn study_reference(
    c: &Case,
    case: &std::path::Path,
    opts: &RunOptions,
    rc: &Case,
    what: &str,
    folder: &str,
) -> anyhow::Result<Result<FluxStats, Summary>> {
    use crate::run::checkpoint;
    let dir = opts.out_dir.join(folder);
    if opts.resume {
        if let Some(stats) = completed_flux(&dir) {
            crate::errln!("{what}: completed earlier, in {}", dir.display());
            return Ok(Ok(stats));
        }
    }
    crate::errln!(
        "{what} ({} moving discs) → {}",
        rc.particles.iter().filter(|p| !p.fixed).count(),
        dir.display()
    );
    let resume = opts.resume && checkpoint::exists(&dir);
    let (s, stats) = run_flux(
        rc,
        case,
        c.run.backend,
        References::default(),
        &RunOptions {
            out_dir: dir,
            progress: opts.progress,
            resume,
            interrupt_at: None,
        },
    )
    .with_context(|| format!("{what} of {}", case.display()))?;
    if s.status == Status::Interrupted {
        return Ok(Err(s));
    }
    if s.status == Status::Unstable {
        // The study ends unstable (exit 3), its summary.json at the top as well.
        let mut top = s;
        top.message = format!("the {what} went unstable: {}", top.message);
        top.case_hash = checkpoint::case_hash(c);
        crate::simulation::write_summary(opts, &top)?;
        return Ok(Err(top));
    }
    if s.status != Status::Completed {
        anyhow::bail!("the {what} did not complete: {}", s.message);
    }
    Ok(Ok(stats))
}

/// The fluxes of a completed run in `dir` (its summary.json), if there is one.
fn completed_flux(dir: &std::path::Path) -> Option<FluxStats> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    if v.get("status")?.as_str()? != "completed" {
        return None;
    }
    serde_json::from_value(v.get("flux")?.clone()).ok()
}
