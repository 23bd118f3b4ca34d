//! Turns a `[scene]` section into an ordinary case: the generator (`scene::generate`) places
//! the rocks and packs the moving discs, and this module writes them, the domain, the
//! boundaries and the paper's mortar into the case, in lattice units. Everything the scene
//! does not set (dem, coupling, run, flux, obstacles) is the case's own.

use crate::case::{Case, CaseError, Fluid, ParticleCase, SceneKind};
use crate::fluid::rheology::RheologyKind;
use crate::fluid::BoundaryKind;
use crate::units::UnitSystem;
use std::path::Path;

use super::generate::{self, GeneratedScene};

/// Reads a case file, applies `--set key=value` overrides, generates its `[scene]` and
/// validates it: the case a run, a sweep or `check` starts from.
pub fn load_case(path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
    regenerated(Case::read(path, overrides)?, path)
}

/// [`load_case`] of case text; `path` is only used in messages.
pub fn case_from_toml(text: &str, path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
    regenerated(Case::parse(text, path, overrides)?, path)
}

/// Generates the `[scene]` (when it has a kind) into domain, fluid and particles, then
/// validates. Call it again after changing `[scene]` keys.
pub fn regenerated(mut case: Case, file: &Path) -> Result<Case, CaseError> {
    expand(&mut case, file)?;
    case.validate(file)?;
    Ok(case)
}

/// Fills `case` from its `[scene]` section (nothing to do when `scene.kind = "none"`).
/// Idempotent: calling it again after changing `[scene]` keys regenerates the scene.
pub fn expand(case: &mut Case, file: &Path) -> Result<(), CaseError> {
    let sc = case.scene.clone();
    if sc.kind != SceneKind::SingleChannel && sc.rock_layout != crate::case::RockLayout::default() {
        return Err(CaseError::Invalid {
            file: file.to_path_buf(),
            field: "scene.rock_layout".into(),
            value: "\"centred_on_walls\"".into(),
            reason: "only the single channel (scene.kind = \"single_channel\") has a rock layout; allowed: \"touching_walls\" (the default), \"centred_on_walls\"".into(),
        });
    }
    if sc.kind == SceneKind::None {
        return Ok(());
    }
    let invalid = |field: &str, value: String, reason: String| CaseError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        value,
        reason,
    };
    check_scene_keys(case, &invalid)?;
    let (g, polygons) = generate_scene(case, &invalid)?;
    write_scene(case, &g, polygons);
    Ok(())
}

/// The `[scene]` keys (and the case keys a generated scene constrains) the generator needs
/// before it runs, and the memory of the scene it would make.
fn check_scene_keys(
    case: &Case,
    invalid: &dyn Fn(&str, String, String) -> CaseError,
) -> Result<(), CaseError> {
    let sc = &case.scene;
    if case.domain.units != UnitSystem::Lattice {
        return Err(invalid(
            "domain.units",
            "\"si\"".into(),
            "generated scenes ([scene] kind) are defined in lattice units: use units = \"lattice\""
                .into(),
        ));
    }
    if !(sc.yield_stress > 0.0 && sc.yield_stress.is_finite()) {
        return Err(invalid(
            "scene.yield_stress",
            sc.yield_stress.to_string(),
            "must be > 0: the pressure gradient is set by Gn = G·d/τ0".into(),
        ));
    }
    if !(sc.gn >= 0.0 && sc.gn.is_finite()) {
        return Err(invalid(
            "scene.gn",
            sc.gn.to_string(),
            "must be finite and ≥ 0".into(),
        ));
    }
    for (name, v) in [
        ("scene.plastic_viscosity", sc.plastic_viscosity),
        ("scene.regularization", sc.regularization),
        ("scene.particle_density", sc.particle_density),
    ] {
        if !(v > 0.0 && v.is_finite()) {
            return Err(invalid(
                name,
                v.to_string(),
                "must be finite and > 0".into(),
            ));
        }
    }
    if case.fluid.model == Some(RheologyKind::Newtonian) {
        return Err(invalid(
            "fluid.model",
            "\"newtonian\"".into(),
            "a generated scene's mortar has a yield stress (Gn = G·d/τ0 sets its pressure gradient): allowed \"bingham\" (the default) or \"herschel_bulkley\"".into(),
        ));
    }
    check_scene_memory(sc, case.run.precision, invalid)
}

/// A `[scene]` key the generator refused, named.
fn generator_error(
    e: generate::GenerateError,
    invalid: &dyn Fn(&str, String, String) -> CaseError,
) -> CaseError {
    use generate::GenerateError as G;
    let (field, value) = match &e {
        G::BadParameter { name, value, .. } => (format!("scene.{name}"), value.clone()),
        G::PhiNotReached { target, .. } => ("scene.phi_s".into(), target.to_string()),
        G::NarrowChannels { requested, .. } => {
            ("scene.narrow_channels".into(), requested.to_string())
        }
    };
    let reason = match &e {
        G::BadParameter { reason, .. } | G::NarrowChannels { reason, .. } => reason.clone(),
        other => other.to_string(),
    };
    invalid(&field, value, reason)
}

/// Runs the generator of `case.scene` (setting `case.scene_report` for a rockfill): the scene
/// and, for polygon rocks, their outlines.
#[allow(clippy::type_complexity)]
fn generate_scene(
    case: &mut Case,
    invalid: &dyn Fn(&str, String, String) -> CaseError,
) -> Result<(GeneratedScene, Vec<Vec<[f64; 2]>>), CaseError> {
    let sc = case.scene.clone();
    let scene_error = |e| generator_error(e, invalid);
    let mut polygons = Vec::new();
    case.scene_report = None;
    let g: GeneratedScene = match sc.kind {
        SceneKind::Rockfill => {
            if sc.grading.is_none() {
                check_rock_sizes(&sc, invalid)?;
            }
            let r = generate::rockfill(&rockfill_params(&sc, case.flux.channel_max_ar))
                .map_err(scene_error)?;
            case.scene_report = Some(crate::case::SceneReport {
                rock_fraction: r.rock_fraction_reached,
                phi_s: r.scene.phi_s_reached,
                rocks: r.rock_diameters.len(),
                moving_discs: r.scene.particles.len(),
                throat_ar: r.throat_ar.clone(),
            });
            polygons = r.polygons;
            r.scene
        }
        SceneKind::SingleChannel => generate::single_channel(&generate::SingleChannelParams {
            ar: sc.ar,
            phi_s: sc.phi_s,
            particle_diameter: sc.particle_diameter,
            width: sc.width,
            height: sc.height,
            seed: sc.seed,
            rocks: sc.rocks,
            rock_layout: match sc.rock_layout {
                crate::case::RockLayout::TouchingWalls => generate::RockLayout::TouchingWalls,
                crate::case::RockLayout::CentredOnWalls => generate::RockLayout::CentredOnWalls,
            },
        })
        .map_err(scene_error)?,
        SceneKind::Porous => generate::porous(&generate::PorousParams {
            narrow_channels: sc.narrow_channels,
            phi_s: sc.phi_s,
            particle_diameter: sc.particle_diameter,
            width: sc.width,
            height: sc.height,
            seed: sc.seed,
            rocks: sc.rocks,
        })
        .map_err(scene_error)?,
        SceneKind::None => unreachable!(),
    };
    Ok((g, polygons))
}

/// Writes a generated scene into the case: the domain and walls, the paper's mortar driven by
/// Gn, the rocks (fixed) and moving discs, and polygon rocks as obstacles.
fn write_scene(case: &mut Case, g: &GeneratedScene, polygons: Vec<Vec<[f64; 2]>>) {
    let sc = case.scene.clone();
    case.domain.nx = g.width;
    case.domain.ny = g.height;
    case.domain.dx = 1.0;
    case.domain.dt = 1.0;
    case.boundary.x = BoundaryKind::Wall;
    case.boundary.y = BoundaryKind::Periodic;
    let rho = 1.0;
    case.fluid = generated_mortar(&sc, &case.fluid, rho);
    // Gn = G·d/τ0 (Eq 11); the gradient G drives the flow down (−y) as a body force G/ρ.
    let gradient = sc.gn * sc.yield_stress / sc.particle_diameter;
    case.fluid.body_force = [0.0, -gradient / rho];
    let disc = |d: &generate::Disc, fixed: bool| ParticleCase {
        x: d.x,
        y: d.y,
        radius: d.radius,
        density: if fixed { rho } else { sc.particle_density },
        vx: 0.0,
        vy: 0.0,
        omega: 0.0,
        fixed,
    };
    case.particles = g
        .rocks
        .iter()
        .map(|d| disc(d, true))
        .chain(g.particles.iter().map(|d| disc(d, false)))
        .collect();
    if sc.kind == SceneKind::Rockfill && sc.rock_shape == crate::case::RockShapeKind::Polygon {
        // Polygon rocks replace the case's obstacles (so regenerating stays idempotent).
        case.obstacles = polygons
            .into_iter()
            .map(|points| crate::case::Obstacle::Polygon { points })
            .collect();
    }
}

/// The mortar of a generated scene: the paper's Bingham fluid from the `[scene]` keys
/// (μ_p = `plastic_viscosity`, τ0 = `yield_stress`, m = `regularization`), whatever `[fluid]`
/// said, except that `[fluid] model = "herschel_bulkley"` keeps its `consistency`, `flow_index`
/// and `max_viscosity` (τ = K|γ̇|ⁿ + τ0(1 − e^(−m|γ̇|)), τ0 and m still from `[scene]`, so Gn
/// keeps its meaning). The MRT rates are the case's own.
fn generated_mortar(sc: &crate::case::SceneCase, given: &Fluid, rho: f64) -> Fluid {
    let mut fluid = Fluid {
        density: rho,
        viscosity: Some(sc.plastic_viscosity / rho),
        yield_stress: sc.yield_stress,
        regularization: Some(sc.regularization),
        s_e: given.s_e,
        s_eps: given.s_eps,
        s_q: given.s_q,
        ..Default::default()
    };
    if given.model == Some(RheologyKind::HerschelBulkley) {
        fluid.model = given.model;
        fluid.viscosity = None;
        fluid.consistency = given.consistency;
        fluid.flow_index = given.flow_index;
        fluid.max_viscosity = given.max_viscosity;
    }
    fluid
}

/// Without `grading`, both `rock_d_min` and `rock_d_max` are needed, 0 < min < max.
fn check_rock_sizes(
    sc: &crate::case::SceneCase,
    invalid: &dyn Fn(&str, String, String) -> CaseError,
) -> Result<(), CaseError> {
    let show = |v: Option<f64>| v.map_or("missing".to_string(), |v| v.to_string());
    match (sc.rock_d_min, sc.rock_d_max) {
        (Some(lo), Some(hi)) if lo.is_finite() && lo > 0.0 && hi.is_finite() && hi > lo => Ok(()),
        (Some(lo), Some(_)) if lo.is_finite() && lo > 0.0 => Err(invalid(
            "scene.rock_d_max",
            show(sc.rock_d_max),
            format!("must be finite and > rock_d_min = {lo} (cells)"),
        )),
        (Some(_), Some(_)) => Err(invalid(
            "scene.rock_d_min",
            show(sc.rock_d_min),
            "must be finite and > 0 (cells)".into(),
        )),
        _ => Err(invalid(
            if sc.rock_d_min.is_none() {
                "scene.rock_d_min"
            } else {
                "scene.rock_d_max"
            },
            "missing".into(),
            "a rockfill needs `grading = [[d, passing], …]` or both rock_d_min and rock_d_max (cells)"
                .into(),
        )),
    }
}

/// The rockfill generator's parameters from `[scene]`: `grading`, else a grading uniform by
/// area over [rock_d_min, rock_d_max].
fn rockfill_params(sc: &crate::case::SceneCase, max_ar: f64) -> generate::RockfillParams {
    let grading = sc.grading.clone().unwrap_or_else(|| {
        let lo = sc.rock_d_min.unwrap_or(0.0);
        let hi = sc.rock_d_max.unwrap_or(0.0);
        vec![[lo, 0.0], [hi, 1.0]]
    });
    generate::RockfillParams {
        width: sc.width,
        height: sc.height,
        grading,
        rock_fraction: sc.rock_fraction,
        min_gap: sc.min_gap,
        phi_s: sc.phi_s,
        particle_diameter: sc.particle_diameter,
        seed: sc.seed,
        rocks: sc.rocks,
        shape: match sc.rock_shape {
            crate::case::RockShapeKind::Disc => generate::RockShape::Disc,
            crate::case::RockShapeKind::Polygon => generate::RockShape::Polygon {
                vertices: sc.vertices,
                roughness: sc.roughness,
            },
        },
        max_ar,
    }
}

/// Refuses a scene whose cells or discs would not fit in the available memory before the
/// generator allocates anything (32769 × 32768 cells aborted in the allocator before). The
/// discs are counted as the disc-sized bins of the packing grid, width · height / d², an
/// upper bound on the discs it can place.
fn check_scene_memory(
    sc: &crate::case::SceneCase,
    precision: crate::case::Precision,
    invalid: &dyn Fn(&str, String, String) -> CaseError,
) -> Result<(), CaseError> {
    let cells = sc.width as u128 * sc.height as u128;
    let field = "scene.width × scene.height";
    let value = format!("{} × {}", sc.width, sc.height);
    if cells > crate::case::MAX_CELLS as u128 {
        return Err(invalid(
            field,
            value,
            format!(
                "{cells} cells: at most {} cells (about {:.0} GiB at {} B per cell)",
                crate::case::MAX_CELLS,
                cells as f64 * crate::case::memory::bytes_per_cell(precision) as f64
                    / (1u64 << 30) as f64,
                crate::case::memory::bytes_per_cell(precision)
            ),
        ));
    }
    let d = sc.particle_diameter;
    let discs = if d.is_finite() && d > 0.0 {
        (cells as f64 / (d * d)).min(1e30) as u128
    } else {
        0
    };
    crate::case::memory::check_fits(cells, discs, precision)
        .map_err(|reason| invalid(field, value, reason))
}
