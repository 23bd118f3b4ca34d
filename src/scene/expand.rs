//! Turns a `[scene]` section into an ordinary case: the generator (`scene::generate`) places
//! the rocks and packs the moving discs, and this module writes them, the domain, the
//! boundaries and the paper's mortar into the case, in lattice units. Everything the scene
//! does not set (dem, coupling, run, flux, obstacles) is the case's own.

use crate::case::{Case, CaseError, ParticleCase, SceneKind};
use crate::fluid::BoundaryKind;
use crate::units::UnitSystem;
use std::path::Path;

use super::generate::{self, GeneratedScene};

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
    check_scene_memory(&sc, case.run.precision, &invalid)?;
    // Name the `[scene]` key the generator refused.
    let scene_error = |e: generate::GenerateError| {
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
    };
    let g: GeneratedScene = match sc.kind {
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
    case.domain.nx = g.width;
    case.domain.ny = g.height;
    case.domain.dx = 1.0;
    case.domain.dt = 1.0;
    case.boundary.x = BoundaryKind::Wall;
    case.boundary.y = BoundaryKind::Periodic;
    let rho = 1.0;
    // The generated fluid is the paper's Bingham mortar, whatever [fluid] said.
    case.fluid = crate::case::Fluid {
        density: rho,
        viscosity: Some(sc.plastic_viscosity / rho),
        yield_stress: sc.yield_stress,
        regularization: Some(sc.regularization),
        s_e: case.fluid.s_e,
        s_eps: case.fluid.s_eps,
        s_q: case.fluid.s_q,
        ..Default::default()
    };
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
    Ok(())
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
