//! Scenes: a validated case turned into lattice-unit geometry, fluid model and initial flow.

pub mod expand;
pub mod generate;
pub mod image_mask;
pub mod obstacles;
pub mod polygon;
pub mod sdf;

pub use expand::{case_from_toml, load_case, regenerated};

use crate::case::{
    derived_parameters, Case, CaseError, CouplingCase, DerivedParameters, InitialKind,
    ObstacleCoupling,
};
use crate::dem::{DemDomain, DemParams, Particle};
use crate::fluid::{BoundaryKind, Geometry, InitialFlow};
use crate::units::Units;
use std::path::Path;

/// Everything a solver needs, in lattice units.
#[derive(Clone, Debug)]
pub struct Scene {
    pub derived: DerivedParameters,
    pub geometry: Geometry,
    pub initial: InitialFlow,
    /// Discs in lattice units (empty: no immersed boundary, no DEM).
    pub particles: Vec<Particle>,
    pub dem: DemParams,
    pub dem_domain: DemDomain,
    pub coupling: CouplingCase,
    /// Solid fraction ε per cell of the fixed `[[obstacles]]` (empty without obstacles).
    pub obstacle_fraction: Vec<f32>,
    /// With `[coupling] obstacles = "immersed"`: the obstacles' covered cells (x + nx·y, ε),
    /// static entries of the immersed boundary with solid velocity 0, in cell order (empty
    /// otherwise). Their slots name the pseudo-disc index `particles.len()`.
    pub obstacle_cells: Vec<(u32, f32)>,
    /// The `shape = "polygon"` obstacles (lattice cells), in case order: the rocks of a
    /// polygon rockfill, whose throats the channel meter finds when no disc rocks are given.
    pub rock_polygons: Vec<polygon::Polygon>,
    /// The obstacles' distance field the moving discs touch (None without moving discs or
    /// obstacles).
    pub rock_field: Option<std::sync::Arc<crate::dem::wall_sdf::DistanceField>>,
}

impl Scene {
    /// Builds the scene of a validated case; `file` names the case in errors.
    pub fn build(case: &Case, file: &Path) -> Result<Scene, CaseError> {
        let mut derived = derived_parameters(case);
        let u = &derived.units;
        let (nx, ny) = (case.domain.nx, case.domain.ny);
        let periodic = [
            case.boundary.x == BoundaryKind::Periodic,
            case.boundary.y == BoundaryKind::Periodic,
        ];
        let shapes = obstacles::shapes(&case.obstacles, u, file)?;
        let rock_polygons: Vec<polygon::Polygon> = shapes
            .iter()
            .filter_map(|s| match s {
                sdf::Shape::Polygon(p) => Some(p.clone()),
                _ => None,
            })
            .collect();
        let band = contact_band(case, u);
        let fixed =
            sdf::FixedGeometry::build(&shapes, nx, ny, periodic, band, case.coupling.samples);
        let mut solid = fixed.solid.clone();
        if !solid.is_empty() && solid.iter().all(|&e| e >= 1.0) {
            return Err(CaseError::Invalid {
                file: file.to_path_buf(),
                field: "obstacles".into(),
                value: format!("{} shapes", case.obstacles.len()),
                reason: "the obstacles cover every cell: no fluid is left".into(),
            });
        }
        let mut obstacle_cells = Vec::new();
        if case.coupling.obstacles == ObstacleCoupling::Immersed {
            let immersed = fixed.immersed(nx, ny, periodic);
            solid = immersed.solid;
            obstacle_cells = immersed.cells;
        }
        let geometry = Geometry::new(nx, ny, case.boundary.x, case.boundary.y, solid);
        let initial = initial_flow(case, u);
        let particles = lattice_particles(case, u);
        let mut dem = dem_params(case, u, derived.model.density);
        let dem_domain = DemDomain {
            lx: nx as f64,
            ly: ny as f64,
            wall_x: case.boundary.x == BoundaryKind::Wall,
            wall_y: case.boundary.y == BoundaryKind::Wall,
        };
        // Immersed obstacle cells are fluid cells of the lattice shielded by their ε.
        let obstacle_area: f64 = obstacle_cells.iter().map(|&(_, e)| e as f64).sum();
        let carrying_area = carrying_area(&particles, &dem_domain, &geometry, obstacle_area);
        carry_excess_weight(
            &mut derived,
            &particles,
            dem.gravity,
            periodic,
            carrying_area,
        );
        dem.fluid_acceleration = derived.model.body_force;
        let scene = Scene {
            derived,
            geometry,
            initial,
            particles,
            dem,
            dem_domain,
            coupling: case.coupling.clone(),
            obstacle_fraction: fixed.fraction,
            obstacle_cells,
            rock_polygons,
            rock_field: fixed.field.map(std::sync::Arc::new),
        };
        check_fluid_left(&scene, file)?;
        Ok(scene)
    }
}

/// How far the obstacles' distance field reaches: the contacts of the largest moving disc,
/// with 2 cells to spare (None without moving discs).
fn contact_band(case: &Case, u: &Units) -> Option<f64> {
    case.particles
        .iter()
        .filter(|p| !p.fixed)
        .map(|p| u.length(p.radius))
        .fold(None, |m: Option<f64>, r| Some(m.unwrap_or(0.0).max(r)))
        .map(|r| r + 2.0)
}

/// The initial flow of `[initial]`, in lattice units.
fn initial_flow(case: &Case, u: &Units) -> InitialFlow {
    match case.initial.kind {
        InitialKind::Uniform => InitialFlow::Uniform([
            u.velocity(case.initial.velocity[0]),
            u.velocity(case.initial.velocity[1]),
        ]),
        InitialKind::TaylorGreen => InitialFlow::TaylorGreen {
            u0: u.velocity(case.initial.amplitude),
        },
    }
}

/// The case's discs in lattice units.
fn lattice_particles(case: &Case, u: &Units) -> Vec<Particle> {
    case.particles
        .iter()
        .map(|p| {
            let mut q = Particle::new(
                [u.length(p.x), u.length(p.y)],
                u.length(p.radius),
                u.density(p.density),
            );
            q.vel = [u.velocity(p.vx), u.velocity(p.vy)];
            q.omega = u.rate(p.omega);
            q.fixed = p.fixed;
            q
        })
        .collect()
}

/// `[dem]` in lattice units; `fluid_acceleration` is set once the body force is known.
fn dem_params(case: &Case, u: &Units, fluid_density: f64) -> DemParams {
    let dc = &case.dem;
    DemParams {
        gravity: [u.acceleration(dc.gravity[0]), u.acceleration(dc.gravity[1])],
        substeps: dc.substeps,
        stiffness_normal: u.stiffness(dc.stiffness_normal),
        stiffness_tangential: u.stiffness(dc.stiffness_tangential),
        damping_normal: dc.damping_normal,
        damping_tangential: dc.damping_tangential,
        friction: dc.friction,
        fluid_density,
        fluid_acceleration: [0.0; 2],
        normal_force: dc.normal_force,
    }
}

/// The area that carries the discs' excess weight: the fluid cells less the fixed rocks
/// (clipped at the walls) and the immersed obstacles' `obstacle_area`, at least 1.
fn carrying_area(
    particles: &[Particle],
    domain: &DemDomain,
    geometry: &Geometry,
    obstacle_area: f64,
) -> f64 {
    let rock_area: f64 = particles
        .iter()
        .filter(|p: &&Particle| p.fixed)
        .map(|p: &Particle| area_inside(p, domain))
        .sum();
    (geometry.fluid_cells() as f64 - rock_area - obstacle_area).max(1.0)
}

/// Along a periodic axis nothing holds up the discs' excess weight: the fluid carries the
/// opposite mean pressure gradient (as in periodic sedimentation), so the mixture as a whole
/// does not accelerate. The fluid is forced with weight (1 − B), so the area inside discs
/// gets no body force; moving discs take ρ_f·a·V directly (DemParams::fluid_acceleration) and
/// fixed rocks hold theirs. Zero net force on the mixture: a·(cells − rock area) =
/// −excess·g/ρ_f.
fn carry_excess_weight(
    derived: &mut DerivedParameters,
    particles: &[Particle],
    gravity: [f64; 2],
    periodic: [bool; 2],
    carrying_area: f64,
) {
    let rho_f = derived.model.density;
    let excess: f64 = particles
        .iter()
        .filter(|p: &&Particle| !p.fixed)
        .map(|p| (p.density - rho_f) * std::f64::consts::PI * p.radius * p.radius)
        .sum();
    for a in 0..2 {
        if periodic[a] && excess != 0.0 {
            derived.model.body_force[a] -= excess * gravity[a] / (rho_f * carrying_area);
        }
    }
}

/// The area of a disc inside the domain: clipped at the walls (a rock centred on a wall is
/// half inside), whole along a periodic axis.
pub fn area_inside(p: &Particle, domain: &DemDomain) -> f64 {
    let inf = f64::INFINITY;
    let (x0, x1) = if domain.wall_x {
        (0.0, domain.lx)
    } else {
        (-inf, inf)
    };
    let (y0, y1) = if domain.wall_y {
        (0.0, domain.ly)
    } else {
        (-inf, inf)
    };
    let [x, y] = p.pos;
    let r = p.radius;
    if x - r >= x0 && x + r <= x1 && y - r >= y0 && y + r <= y1 {
        return std::f64::consts::PI * r * r;
    }
    generate::disc_area_in_rect(
        &generate::Disc {
            x: p.pos[0],
            y: p.pos[1],
            radius: p.radius,
        },
        x0,
        x1,
        y0,
        y1,
    )
}

/// Refuses a scene whose fixed discs, with the obstacles, cover every cell entirely: no fluid
/// would be left to flow (a cell counts as fluid while its solid fraction ε is below 1).
fn check_fluid_left(scene: &Scene, file: &std::path::Path) -> Result<(), CaseError> {
    use crate::fluid::imb::{rasterize, DiscState};
    // The fixed discs at rest, with the immersed boundary's radius (as the coupling covers
    // them).
    let rocks: Vec<DiscState> = scene
        .particles
        .iter()
        .filter(|p| p.fixed)
        .map(|p| DiscState {
            pos: p.pos,
            vel: [0.0; 2],
            omega: 0.0,
            radius: scene.coupling.coverage_radius(p.radius, p.fixed),
        })
        .collect();
    if rocks.is_empty() {
        return Ok(());
    }
    let g = &scene.geometry;
    let c = &scene.coupling;
    let coverage = rasterize(&rocks, g, c.solid_fraction, c.samples);
    let mut eps = crate::fluid::imb::coverage_fraction(&coverage, g.nx, g.ny);
    for &(cell, e) in &scene.obstacle_cells {
        eps[cell as usize] += e;
    }
    let fluid_left =
        (0..g.ny).any(|y| (0..g.nx).any(|x| !g.is_solid(x, y) && eps[x + g.nx * y] < 1.0));
    if fluid_left {
        return Ok(());
    }
    Err(CaseError::Invalid {
        file: file.to_path_buf(),
        field: "particles".into(),
        value: format!("{} fixed discs", rocks.len()),
        reason: "the fixed discs and the obstacles cover every cell: no fluid is left".into(),
    })
}
