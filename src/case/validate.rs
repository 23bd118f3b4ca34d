//! Validation of a parsed case and the derived lattice parameters printed by `check` and `run`.

use super::{Case, CaseError, Fluid, InitialKind, Obstacle};
use crate::dem::integrate::MIN_DENSITY_RATIO;
use crate::domain::Axis;
use crate::fluid::rheology::herschel_bulkley::{HerschelBulkley, FLOW_INDEX_RANGE};
use crate::fluid::rheology::{Rheology, RheologyKind};
use crate::fluid::{BoundaryKind, CollisionKind, FluidModel};
use crate::units::{UnitSystem, Units};
use std::path::Path;

/// Shear relaxation rates at or above this cannot run stably (τ within 0.0025 of 1/2).
pub const MAX_SHEAR_RATE_RELAXATION: f64 = 1.99;
/// Rates above this are accepted with a warning.
pub const WARN_SHEAR_RATE_RELAXATION: f64 = 1.9;
/// Largest grid accepted on any backend (cells); beyond this even the CPU state exceeds memory.
pub const MAX_CELLS: usize = 1 << 30;
/// The paper's Papanastasiou parameter, in lattice time units, used when none is given.
pub const DEFAULT_REGULARIZATION_LATTICE: f64 = 1e8;
/// Longest run (steps), 2^53: beyond it step numbers are no longer exact as f64 (the `time`
/// column of particles.csv). All step arithmetic stays below u64::MAX with it.
pub const MAX_STEPS: u64 = 1 << 53;
/// Most `[flux]` windows (each keeps three f64 accumulators; the paper uses 30).
pub const MAX_FLUX_WINDOWS: u64 = 1_000_000;
/// Lattice reference density ρ0 (`fluid.density` in lattice units) and SI density bounds:
/// far from 1 the populations w·ρ0 overflow or underflow f32 (found by tests/fuzz_cases.rs:
/// ρ0 = 1e308 and 1e-320 wrote NaN fields).
pub const LATTICE_DENSITY_RANGE: (f64, f64) = (1e-3, 1e3);
/// kg/m³: from gases to beyond osmium (2.3e4).
pub const SI_DENSITY_RANGE: (f64, f64) = (1e-3, 1e5);
/// SI cell size (m) and time step (s): nanometre to kilometre cells, picosecond to kilosecond
/// steps, so every case-unit output stays inside f32.
pub const SI_DX_RANGE: (f64, f64) = (1e-9, 1e3);
pub const SI_DT_RANGE: (f64, f64) = (1e-12, 1e3);
/// Largest lattice apparent viscosity (plastic, or zero-shear Bingham ν_p + τ0·m/ρ): τ ≈ 3e8.
/// The paper's m = 1e8 gives about 200. Beyond, s_ν underflows the collision's arithmetic
/// (scene.plastic_viscosity = 1e308 wrote NaN viscosities).
pub const MAX_LATTICE_VISCOSITY: f64 = 1e8;
/// Lattice speed of sound c_s = 1/√3.
const CS: f64 = 0.577_350_269_189_625_8;

/// Lattice parameters derived from a case, with warnings about their safety.
#[derive(Clone, Debug)]
pub struct DerivedParameters {
    pub units: Units,
    pub model: FluidModel,
    /// τ of the plastic viscosity.
    pub tau: f64,
    /// s_ν of the plastic viscosity (the largest s_ν the run sees; Herschel–Bulkley: at the
    /// smallest apparent viscosity up to the shear rate `shear_rate_limit`).
    pub s_nu_max: f64,
    /// s_ν at the largest apparent viscosity (Bingham: at zero shear), else equal to s_nu_max.
    pub s_nu_min: f64,
    /// Largest apparent viscosity (lattice).
    pub max_apparent_viscosity: f64,
    /// Estimated largest lattice speed, when one can be estimated.
    pub max_speed_estimate: Option<f64>,
    /// That speed over c_s.
    pub max_mach_estimate: Option<f64>,
    /// `run.max_mach`, which bounds the shear rates a run can carry.
    pub max_mach_limit: f64,
    /// The estimate ignores the rocks that narrow the channel: an upper bound, not a warning.
    pub speed_is_upper_bound: bool,
    pub warnings: Vec<String>,
}

/// The largest shear rate a run that passes the stability guard can carry (lattice): the
/// largest speed the guard lets through, max_mach·c_s, across one cell. Herschel–Bulkley's
/// apparent viscosity is checked over |γ̇| ≤ this.
pub fn shear_rate_limit(max_mach: f64) -> f64 {
    max_mach * (1.0f64 / 3.0).sqrt()
}

/// The case's rheology in lattice units and the plastic viscosity ν_p (Herschel–Bulkley: the
/// smallest apparent viscosity up to the shear-rate limit). Herschel–Bulkley with n = 1 and
/// no cap is Bingham (μ_p = K), and with τ0 = 0 too Newtonian: the cheaper law is taken, and
/// gives the same results bit for bit when K/ρ reproduces ν_p exactly (it does for ρ = 1).
/// Returns (ν_p, rheology, largest apparent viscosity).
fn rheology_of(f: &Fluid, units: &Units, rho0: f64, gamma_max: f64) -> (f64, Rheology, f64) {
    let regularization = f
        .regularization
        .map(|m| units.time(m))
        .unwrap_or(DEFAULT_REGULARIZATION_LATTICE);
    let yield_stress = units.stress(f.yield_stress);
    let bingham = |nu_p: f64| {
        if yield_stress > 0.0 {
            let rheology = Rheology::Bingham {
                yield_stress,
                regularization,
            };
            (nu_p, rheology, nu_p + yield_stress * regularization / rho0)
        } else {
            (nu_p, Rheology::Newtonian, nu_p)
        }
    };
    match f.rheology_kind() {
        RheologyKind::Newtonian | RheologyKind::Bingham => {
            bingham(units.kinematic_viscosity(f.plastic_viscosity()))
        }
        RheologyKind::HerschelBulkley => {
            // Validation has checked both are present; placeholders keep `check` total.
            let n = f.flow_index.unwrap_or(1.0);
            let k = units.kinematic_consistency(f.consistency.unwrap_or(1.0), n, f.density);
            if n == 1.0 && f.max_viscosity.is_none() {
                return bingham(k);
            }
            let hb = HerschelBulkley {
                consistency: k,
                flow_index: n,
                yield_stress,
                regularization,
                max_viscosity: f.max_viscosity.map(|v| units.kinematic_viscosity(v)),
            };
            let (lo, hi) = hb.viscosity_range(rho0, gamma_max);
            (lo, Rheology::HerschelBulkley(hb), hi)
        }
    }
}

impl DerivedParameters {
    /// Human-readable summary, one parameter per line.
    pub fn report(&self) -> String {
        let m = &self.model;
        let mut s = String::new();
        s += &format!(
            "  lattice: ν_p = {:.4e}, τ = {:.4}, s_ν = {:.4}",
            m.plastic_viscosity, self.tau, self.s_nu_max
        );
        match &m.rheology {
            Rheology::Newtonian => {}
            Rheology::Bingham {
                yield_stress,
                regularization,
            } => {
                s += &format!(
                    "\n  Bingham: τ0 = {:.4e}, m = {:.4e}, ν_app ∈ [{:.4e}, {:.4e}], s_ν ∈ [{:.4e}, {:.4}]",
                    yield_stress,
                    regularization,
                    m.plastic_viscosity,
                    self.max_apparent_viscosity,
                    self.s_nu_min,
                    self.s_nu_max
                );
            }
            Rheology::HerschelBulkley(hb) => {
                s += &format!(
                    "\n  Herschel–Bulkley: K/ρ0 = {:.4e}, n = {}, τ0 = {:.4e}, m = {:.4e}, ν_max = {}, \
                     ν_app ∈ [{:.4e}, {:.4e}] for |γ̇| ≤ {:.3}, s_ν ∈ [{:.4e}, {:.4}]",
                    hb.consistency,
                    hb.flow_index,
                    hb.yield_stress,
                    hb.regularization,
                    hb.max_viscosity
                        .map_or("none".to_string(), |v| format!("{v:.4e}")),
                    m.plastic_viscosity,
                    self.max_apparent_viscosity,
                    shear_rate_limit(self.max_mach_limit),
                    self.s_nu_min,
                    self.s_nu_max
                );
            }
        }
        s += &format!(
            "\n  body force (lattice): [{:.4e}, {:.4e}]",
            m.body_force[0], m.body_force[1]
        );
        match (self.max_speed_estimate, self.max_mach_estimate) {
            (Some(u), Some(ma)) if self.speed_is_upper_bound => {
                s += &format!(
                    "\n  max speed upper bound {u:.4e} lu, Mach {ma:.4} (wall-to-wall Poiseuille; the rocks narrow the flow, so the run is slower)"
                )
            }
            (Some(u), Some(ma)) => s += &format!("\n  max speed estimate {u:.4e} lu, Mach {ma:.4}"),
            _ => s += "\n  max speed estimate: n/a (no walls bound the forced flow)",
        }
        s
    }
}

fn invalid(
    file: &Path,
    field: impl Into<String>,
    value: impl ToString,
    reason: impl Into<String>,
) -> CaseError {
    CaseError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        value: value.to_string(),
        reason: reason.into(),
    }
}

/// Lattice units and model of a case (assumes the scalar checks of `validate` passed).
pub fn derived_parameters(case: &Case) -> DerivedParameters {
    let d = &case.domain;
    let f = &case.fluid;
    let units = match d.units {
        UnitSystem::Lattice => Units::lattice(),
        UnitSystem::Si => Units::si(d.dx, d.dt, f.density),
    };
    let (model, max_apparent_viscosity) = fluid_model(case, &units);
    let tau = model.tau_plastic();
    let s_nu_max = 1.0 / tau;
    let s_nu_min = 1.0 / (3.0 * max_apparent_viscosity + 0.5);
    let max_speed_estimate = max_speed_estimate(case, &model, &units);
    let max_mach_estimate = max_speed_estimate.map(|u| u / (1.0f64 / 3.0).sqrt());
    // Rocks (obstacles or fixed discs) narrow the channel the wall-to-wall Poiseuille bound
    // assumes: the bound then only holds as an upper bound (porous_n4: bound Mach 3.6, run
    // Ma ≈ 0.02), so it is reported as one and does not warn. A forced periodic flow past
    // rocks is held by them and does not accelerate without bound.
    let has_rocks = !case.obstacles.is_empty() || case.particles.iter().any(|p| p.fixed);
    let mut warnings = Vec::new();
    if !has_rocks {
        warnings.extend(mach_warning(max_mach_estimate));
    }
    if s_nu_max > WARN_SHEAR_RATE_RELAXATION {
        warnings.push(format!(
            "τ = {tau:.4} is close to 1/2 (s_ν = {s_nu_max:.3}): expect poor stability"
        ));
    }
    if case.run.collision == CollisionKind::Bgk && model.is_non_newtonian() && s_nu_min < 0.2 {
        warnings.push(format!(
            "BGK relaxes every moment at the unyielded τ = {:.1}: its error grows with τ \
             (Bingham Poiseuille: 35× the MRT error at τ = 25); prefer collision = \"mrt\"",
            1.0 / s_nu_min
        ));
    }
    warnings.extend(unused_keys(case));
    warnings.extend(scene_gap_warning(case));
    warnings.extend(unresolved_discs(case, &units));
    DerivedParameters {
        units,
        model,
        tau,
        s_nu_max,
        s_nu_min,
        max_apparent_viscosity,
        max_speed_estimate,
        max_mach_estimate,
        max_mach_limit: case.run.max_mach,
        speed_is_upper_bound: has_rocks,
        warnings,
    }
}

/// The lattice fluid model of a case and its largest apparent viscosity.
fn fluid_model(case: &Case, units: &Units) -> (FluidModel, f64) {
    let f = &case.fluid;
    let density = units.density(f.density);
    let (plastic_viscosity, rheology, max_apparent_viscosity) =
        rheology_of(f, units, density, shear_rate_limit(case.run.max_mach));
    let model = FluidModel {
        collision: case.run.collision,
        density,
        plastic_viscosity,
        rheology,
        body_force: [
            units.acceleration(f.body_force[0]),
            units.acceleration(f.body_force[1]),
        ],
        s_e: f.s_e,
        s_eps: f.s_eps,
        s_q: f.s_q,
    };
    (model, max_apparent_viscosity)
}

/// The largest lattice speed to expect: the initial speed, or the forced flow's plane
/// Poiseuille centreline speed if larger; None when a force along a periodic direction has no
/// walls across it (the flow accelerates without bound).
fn max_speed_estimate(case: &Case, model: &FluidModel, units: &Units) -> Option<f64> {
    let (d, b) = (&case.domain, &case.boundary);
    let initial_speed = match case.initial.kind {
        InitialKind::Uniform => {
            units.velocity(case.initial.velocity[0].hypot(case.initial.velocity[1]))
        }
        InitialKind::TaylorGreen => units.velocity(case.initial.amplitude.abs()),
    };
    // Plane Poiseuille centreline speed of the yield-free law for the force component along
    // each wall pair: a H²/(8ν_p), or for Herschel–Bulkley the power-law fluid's
    // n/(n+1)·(a/K)^(1/n)·(H/2)^((n+1)/n) (K kinematic; the yield stress only slows the flow).
    let poiseuille = |a: f64, h: f64| match &model.rheology {
        Rheology::HerschelBulkley(hb) => {
            let n = hb.flow_index;
            n / (n + 1.0) * (a / hb.consistency).powf(1.0 / n) * (h / 2.0).powf((n + 1.0) / n)
        }
        _ => a * h * h / (8.0 * model.plastic_viscosity),
    };
    let mut forced = Some(0.0f64);
    for (axis, a) in model.body_force.iter().enumerate() {
        if *a == 0.0 {
            continue;
        }
        let (across, across_len, along) = if axis == 0 {
            (b.y, d.ny, b.x)
        } else {
            (b.x, d.nx, b.y)
        };
        forced = match (forced, across, along) {
            (Some(u), BoundaryKind::Wall, _) => Some(u.max(poiseuille(a.abs(), across_len as f64))),
            // Forcing into a wall builds hydrostatic pressure, not flow.
            (Some(u), BoundaryKind::Periodic, BoundaryKind::Wall) => Some(u),
            _ => None,
        };
    }
    forced.map(|u| u.max(initial_speed))
}

/// The compressibility warning of an estimated Mach number (None: unbounded acceleration).
fn mach_warning(max_mach_estimate: Option<f64>) -> Option<String> {
    match max_mach_estimate {
        Some(ma) if ma > 0.3 => Some(format!(
            "estimated Mach {ma:.3} > 0.3: compressibility errors will be large; lower the body force or dt"
        )),
        Some(ma) if ma > 0.1 => Some(format!(
            "estimated Mach {ma:.3} > 0.1: compressibility error ~Ma² = {:.1e}",
            ma * ma
        )),
        Some(_) => None,
        None => Some(
            "the body force acts along a periodic direction with no walls across it: the flow accelerates without bound"
                .into(),
        ),
    }
}

/// Discs below ~2 cells of radius, which the coupling does not resolve.
fn unresolved_discs(case: &Case, units: &Units) -> Vec<String> {
    let mut warnings = Vec::new();
    for (k, p) in case.particles.iter().enumerate() {
        let r = units.length(p.radius);
        if r < 2.0 {
            warnings.push(format!(
                "particles[{k}].radius = {} is {r:.2} cells: below ~2 cells a disc is unresolved",
                p.radius
            ));
        }
    }
    warnings
}

fn positive(file: &Path, field: &str, v: f64) -> Result<(), CaseError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(file, field, v, "must be a finite number > 0"))
    }
}

fn non_negative(file: &Path, field: &str, v: f64) -> Result<(), CaseError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(file, field, v, "must be finite and ≥ 0"))
    }
}

fn in_range(
    file: &Path,
    field: &str,
    v: f64,
    (lo, hi): (f64, f64),
    unit: &str,
) -> Result<(), CaseError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(
            file,
            field,
            v,
            format!("must lie in [{lo:e}, {hi:e}] {unit}"),
        ))
    }
}

fn finite(file: &Path, field: &str, v: f64) -> Result<(), CaseError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(file, field, v, "must be finite"))
    }
}

/// Checks every field against its allowed range; the first violation is returned.
pub fn validate(case: &Case, file: &Path) -> Result<(), CaseError> {
    validate_grid(case, file)?;
    validate_fluid(case, file)?;
    validate_run(&case.run, file)?;
    validate_initial(case, file)?;
    let derived = derived_parameters(case);
    validate_least_viscosity(case, file, &derived)?;
    validate_largest_viscosity(case, file, &derived)?;
    validate_body_force(case, file, &derived)?;
    validate_plastic_relaxation(case, file, &derived)?;
    validate_initial_speed(case, file, &derived)?;
    validate_obstacles(case, file, &derived.units)?;
    validate_coupling(case, file)?;
    validate_particles(case, file, &derived)?;
    validate_flux(case, file)?;
    Ok(())
}

/// `[domain]`: the grid's size (cells, memory) and the cell size and time step.
fn validate_grid(case: &Case, file: &Path) -> Result<(), CaseError> {
    let d = &case.domain;
    if d.nx == 0 {
        return Err(invalid(file, "domain.nx", d.nx, "must be ≥ 1"));
    }
    if d.ny == 0 {
        return Err(invalid(file, "domain.ny", d.ny, "must be ≥ 1"));
    }
    if d.nx.saturating_mul(d.ny) > MAX_CELLS {
        return Err(invalid(
            file,
            "domain.nx × domain.ny",
            d.nx as u128 * d.ny as u128,
            format!("grid too large: at most {MAX_CELLS} cells"),
        ));
    }
    let discs = case.particles.len() as u128;
    if let Err(reason) =
        super::memory::check_fits(d.nx as u128 * d.ny as u128, discs, case.run.precision)
    {
        return Err(invalid(
            file,
            "domain.nx × domain.ny",
            format!("{} × {}", d.nx, d.ny),
            reason,
        ));
    }
    positive(file, "domain.dx", d.dx)?;
    positive(file, "domain.dt", d.dt)?;
    if d.units == UnitSystem::Si {
        in_range(file, "domain.dx", d.dx, SI_DX_RANGE, "m")?;
        in_range(file, "domain.dt", d.dt, SI_DT_RANGE, "s")?;
    }
    if d.units == UnitSystem::Lattice && (d.dx != 1.0 || d.dt != 1.0) {
        return Err(invalid(
            file,
            if d.dx != 1.0 {
                "domain.dx"
            } else {
                "domain.dt"
            },
            if d.dx != 1.0 { d.dx } else { d.dt },
            "must be 1 in lattice units (set domain.units = \"si\" to give physical dx, dt)",
        ));
    }
    Ok(())
}

/// `[fluid]`'s scalars: the density in its unit system's range, the rheology, a finite body
/// force and the MRT rates of the non-hydrodynamic moments in (0, 2).
fn validate_fluid(case: &Case, file: &Path) -> Result<(), CaseError> {
    let f = &case.fluid;
    positive(file, "fluid.density", f.density)?;
    match case.domain.units {
        UnitSystem::Lattice => in_range(
            file,
            "fluid.density",
            f.density,
            LATTICE_DENSITY_RANGE,
            "(lattice ρ0)",
        )?,
        UnitSystem::Si => in_range(file, "fluid.density", f.density, SI_DENSITY_RANGE, "kg/m³")?,
    }
    validate_rheology(f, file)?;
    finite(file, "fluid.body_force[0]", f.body_force[0])?;
    finite(file, "fluid.body_force[1]", f.body_force[1])?;
    for (name, s) in [
        ("fluid.s_e", f.s_e),
        ("fluid.s_eps", f.s_eps),
        ("fluid.s_q", f.s_q),
    ] {
        if !(s.is_finite() && s > 0.0 && s < 2.0) {
            return Err(invalid(
                file,
                name,
                s,
                "relaxation rates must lie in (0, 2)",
            ));
        }
    }
    Ok(())
}

/// `[run]`: step counts below 2^53, a guard interval, the Mach limit in (0, 2].
fn validate_run(r: &super::Run, file: &Path) -> Result<(), CaseError> {
    if r.steps > MAX_STEPS {
        return Err(invalid(
            file,
            "run.steps",
            r.steps,
            format!("must lie in [0, {MAX_STEPS}] (2^53)"),
        ));
    }
    if r.check_every == 0 {
        return Err(invalid(file, "run.check_every", 0, "must be ≥ 1"));
    }
    if r.checkpoint_every > MAX_STEPS {
        return Err(invalid(
            file,
            "run.checkpoint_every",
            r.checkpoint_every,
            format!("must lie in [0, {MAX_STEPS}] (2^53; 0 = no checkpoints)"),
        ));
    }
    if !(r.max_mach.is_finite() && r.max_mach > 0.0 && r.max_mach <= 2.0) {
        return Err(invalid(
            file,
            "run.max_mach",
            r.max_mach,
            "must lie in (0, 2]",
        ));
    }
    Ok(())
}

/// `[initial]`: finite values; the Taylor–Green vortex only on a doubly periodic domain.
fn validate_initial(case: &Case, file: &Path) -> Result<(), CaseError> {
    let i = &case.initial;
    finite(file, "initial.velocity[0]", i.velocity[0])?;
    finite(file, "initial.velocity[1]", i.velocity[1])?;
    finite(file, "initial.amplitude", i.amplitude)?;
    if i.kind == InitialKind::TaylorGreen
        && (case.boundary.x != BoundaryKind::Periodic || case.boundary.y != BoundaryKind::Periodic)
    {
        return Err(invalid(
            file,
            "initial.kind",
            "\"taylor_green\"",
            "the Taylor–Green vortex needs boundary.x = boundary.y = \"periodic\"",
        ));
    }
    Ok(())
}

/// Herschel–Bulkley: the least apparent viscosity up to the shear-rate limit must keep s_ν
/// below [`MAX_SHEAR_RATE_RELAXATION`]; blamed on the cap when the cap sets it.
fn validate_least_viscosity(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    let f = &case.fluid;
    if derived.s_nu_max < MAX_SHEAR_RATE_RELAXATION
        || f.rheology_kind() != RheologyKind::HerschelBulkley
    {
        return Ok(());
    }
    // A cap at or below the law's least viscosity sets it everywhere: only the cap helps.
    let capped = f
        .max_viscosity
        .filter(|&v| derived.units.kinematic_viscosity(v) <= derived.model.plastic_viscosity);
    let (field, value, remedy) = match capped {
        Some(v) => (
            "fluid.max_viscosity",
            v,
            "raise fluid.max_viscosity (it caps the law below its least viscosity)",
        ),
        None => (
            "fluid.consistency",
            f.consistency.unwrap_or(0.0),
            "raise the consistency or the yield stress",
        ),
    };
    Err(invalid(
        file,
        field,
        value,
        format!(
            "the apparent viscosity falls to ν = {:.4e} (lattice) for shear rates up to {:.3} \
             per step (run.max_mach · c_s per cell), giving s_ν = {:.4} ≥ {MAX_SHEAR_RATE_RELAXATION}: \
             too close to τ = 1/2 to run stably; {remedy}, or refine dx or enlarge dt",
            derived.model.plastic_viscosity,
            shear_rate_limit(case.run.max_mach),
            derived.s_nu_max
        ),
    ))
}

/// Where a generated scene's fluid keys came from, appended to their messages.
fn generated_note(case: &Case) -> &'static str {
    if case.scene.kind != super::SceneKind::None {
        " (set by the [scene] from its plastic_viscosity, yield_stress, regularization and gn)"
    } else {
        ""
    }
}

/// The largest apparent viscosity (lattice) at most [`MAX_LATTICE_VISCOSITY`], blamed on the
/// key that sets it.
fn validate_largest_viscosity(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    let f = &case.fluid;
    let nu_app = derived.max_apparent_viscosity;
    if !(nu_app.is_nan() || nu_app > MAX_LATTICE_VISCOSITY) {
        return Ok(());
    }
    let (field, value, law) = match f.rheology_kind() {
        RheologyKind::HerschelBulkley => match f.max_viscosity {
            Some(v) => ("fluid.max_viscosity", v, "the capped law's largest"),
            None => (
                "fluid.consistency",
                f.consistency.unwrap_or(0.0),
                "the law's largest",
            ),
        },
        _ if derived.model.plastic_viscosity > MAX_LATTICE_VISCOSITY => {
            ("fluid.viscosity", f.plastic_viscosity(), "ν_p + τ0·m/ρ")
        }
        _ => ("fluid.yield_stress", f.yield_stress, "ν_p + τ0·m/ρ"),
    };
    Err(invalid(
        file,
        field,
        value,
        format!(
            "gives a lattice apparent viscosity of {nu_app:.3e} ({law}): allowed at most {MAX_LATTICE_VISCOSITY:e}{}",
            generated_note(case)
        ),
    ))
}

/// One step of the body force must not carry the fluid past the Mach limit: the output
/// velocity u = (j + a/2)/ρ is supersonic from step 0 otherwise (scene.gn = 1e308 wrote a
/// velocity beyond f32).
fn validate_body_force(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    let u = &derived.units;
    let a_max = case.run.max_mach * CS;
    for (k, a) in derived.model.body_force.iter().enumerate() {
        if a.abs() > a_max {
            return Err(invalid(
                file,
                format!("fluid.body_force[{k}]"),
                case.fluid.body_force[k],
                format!(
                    "accelerates the fluid past the Mach limit within one step: allowed |a| ≤ run.max_mach · c_s = {:.4e} {}{}",
                    u.to_case_acceleration(a_max),
                    u.unit_name("acceleration"),
                    generated_note(case)
                ),
            ));
        }
    }
    Ok(())
}

/// The plastic viscosity's τ far enough from 1/2: s_ν below [`MAX_SHEAR_RATE_RELAXATION`].
fn validate_plastic_relaxation(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    if derived.s_nu_max < MAX_SHEAR_RATE_RELAXATION {
        return Ok(());
    }
    let u = &derived.units;
    let nu_min_lattice = (1.0 / MAX_SHEAR_RATE_RELAXATION - 0.5) / 3.0;
    Err(invalid(
        file,
        "fluid.viscosity",
        case.fluid.plastic_viscosity(),
        format!(
            "gives τ = {:.5} (s_ν = {:.4}), too close to 1/2 to run stably; need ν ≥ {:.4e} {} \
             (lattice ν ≥ {nu_min_lattice:.4e}): raise the viscosity, refine dx or enlarge dt",
            derived.tau,
            derived.s_nu_max,
            u.to_case_kinematic_viscosity(nu_min_lattice),
            u.unit_name("viscosity")
        ),
    ))
}

/// `[[obstacles]]`: each inside the domain (case lengths), with positive sizes, a simple
/// polygon, a readable image.
fn validate_obstacles(case: &Case, file: &Path, u: &Units) -> Result<(), CaseError> {
    let d = &case.domain;
    let (lx, ly) = (u.to_case_length(d.nx as f64), u.to_case_length(d.ny as f64));
    for (k, ob) in case.obstacles.iter().enumerate() {
        let field = |name: &str| format!("obstacles[{k}].{name}");
        let range = |len: f64| outside_domain(len, u);
        match *ob {
            Obstacle::Circle { x, y, radius } => {
                positive(file, &field("radius"), radius)?;
                if !inside(x, lx) {
                    return Err(invalid(file, field("x"), x, range(lx)));
                }
                if !inside(y, ly) {
                    return Err(invalid(file, field("y"), y, range(ly)));
                }
            }
            Obstacle::Rectangle { x0, y0, x1, y1 } => {
                for (name, v, len) in [
                    ("x0", x0, lx),
                    ("x1", x1, lx),
                    ("y0", y0, ly),
                    ("y1", y1, ly),
                ] {
                    if !inside(v, len) {
                        return Err(invalid(file, field(name), v, range(len)));
                    }
                }
                for (name, lo, hi, lo_name) in [("x1", x0, x1, "x0"), ("y1", y0, y1, "y0")] {
                    if hi <= lo {
                        return Err(invalid(
                            file,
                            field(name),
                            hi,
                            format!("must be > {lo_name} = {lo}"),
                        ));
                    }
                }
            }
            Obstacle::Polygon { ref points } => {
                validate_polygon_obstacle(file, k, points, u, (lx, ly))?
            }
            Obstacle::Image { .. } => validate_image_obstacle(file, k, ob, u, (lx, ly))?,
        }
    }
    Ok(())
}

/// Whether a case coordinate lies in [0, len].
fn inside(x: f64, len: f64) -> bool {
    x.is_finite() && x >= 0.0 && x <= len
}

fn outside_domain(len: f64, u: &Units) -> String {
    format!(
        "outside the domain: allowed [0, {len}] {}",
        u.unit_name("length")
    )
}

/// A polygon obstacle: every point inside the domain, the points a simple polygon.
fn validate_polygon_obstacle(
    file: &Path,
    k: usize,
    points: &[[f64; 2]],
    u: &Units,
    (lx, ly): (f64, f64),
) -> Result<(), CaseError> {
    for (p, pt) in points.iter().enumerate() {
        if !inside(pt[0], lx) || !inside(pt[1], ly) {
            return Err(invalid(
                file,
                format!("obstacles[{k}].points[{p}]"),
                format!("[{}, {}]", pt[0], pt[1]),
                format!(
                    "outside the domain: allowed [0, {lx}] × [0, {ly}] {}",
                    u.unit_name("length")
                ),
            ));
        }
    }
    polygon_problem(points).map_err(|reason| {
        invalid(
            file,
            format!("obstacles[{k}].points"),
            format!("{} points", points.len()),
            reason,
        )
    })
}

/// An image obstacle: its corner inside the domain, a positive pixel size, a luminance
/// threshold in [0, 1] and a file that loads.
fn validate_image_obstacle(
    file: &Path,
    k: usize,
    ob: &Obstacle,
    u: &Units,
    (lx, ly): (f64, f64),
) -> Result<(), CaseError> {
    let Obstacle::Image {
        file: ref image,
        x0,
        y0,
        pixel_size,
        threshold,
        solid,
    } = *ob
    else {
        return Ok(());
    };
    let field = |name: &str| format!("obstacles[{k}].{name}");
    positive(file, &field("pixel_size"), pixel_size)?;
    if !inside(x0, lx) {
        return Err(invalid(file, field("x0"), x0, outside_domain(lx, u)));
    }
    if !inside(y0, ly) {
        return Err(invalid(file, field("y0"), y0, outside_domain(ly, u)));
    }
    if !(0.0..=1.0).contains(&threshold) {
        return Err(invalid(
            file,
            field("threshold"),
            threshold,
            "a luminance: must lie in [0, 1] (0 black, 1 white)",
        ));
    }
    let path = crate::scene::image_mask::resolve(file, image);
    crate::scene::image_mask::ImageMask::load(&path, solid, threshold, [0.0; 2], 1.0)
        .map(|_| ())
        .map_err(|e| invalid(file, field("file"), format!("{image:?}"), e))
}

/// `[fluid]`'s rheology keys: which the model uses, each in its range.
fn validate_rheology(f: &Fluid, file: &Path) -> Result<(), CaseError> {
    let kind = f.rheology_kind();
    let model = format!("model = \"{}\"", kind.name());
    non_negative(file, "fluid.yield_stress", f.yield_stress)?;
    if let Some(m) = f.regularization {
        positive(file, "fluid.regularization", m)?;
    }
    if kind != RheologyKind::HerschelBulkley {
        positive(file, "fluid.viscosity", f.plastic_viscosity())?;
        for (name, v) in [
            ("fluid.consistency", f.consistency),
            ("fluid.flow_index", f.flow_index),
            ("fluid.max_viscosity", f.max_viscosity),
        ] {
            if let Some(v) = v {
                return Err(invalid(
                    file,
                    name,
                    v,
                    format!("only used by model = \"herschel_bulkley\" (this fluid is {model})"),
                ));
            }
        }
    }
    match kind {
        RheologyKind::Newtonian if f.yield_stress != 0.0 => Err(invalid(
            file,
            "fluid.yield_stress",
            f.yield_stress,
            "must be 0 for model = \"newtonian\" (use model = \"bingham\" or \"herschel_bulkley\")",
        )),
        RheologyKind::Bingham if f.yield_stress <= 0.0 => Err(invalid(
            file,
            "fluid.yield_stress",
            f.yield_stress,
            "must be > 0 for model = \"bingham\" (0 is the Newtonian fluid)",
        )),
        RheologyKind::HerschelBulkley => validate_herschel_bulkley(f, file),
        _ => Ok(()),
    }
}

/// Herschel–Bulkley: K and n present and in range, no `viscosity`, the cap where n < 1.
fn validate_herschel_bulkley(f: &Fluid, file: &Path) -> Result<(), CaseError> {
    if let Some(v) = f.viscosity {
        return Err(invalid(
            file,
            "fluid.viscosity",
            v,
            "not used by model = \"herschel_bulkley\", whose plastic term is \
             consistency·|γ̇|^flow_index: remove it (n = 1, K = ρ·viscosity is Bingham)",
        ));
    }
    let missing = |name: &str, what: &str| invalid(file, name, "missing", what.to_string());
    let k = f.consistency.ok_or_else(|| {
        missing(
            "fluid.consistency",
            "required for model = \"herschel_bulkley\": K in τ = K|γ̇|ⁿ + τ0(1 − e^(−m|γ̇|)) (Pa·sⁿ in SI), finite and > 0",
        )
    })?;
    positive(file, "fluid.consistency", k)?;
    let n = f.flow_index.ok_or_else(|| {
        missing(
            "fluid.flow_index",
            "required for model = \"herschel_bulkley\": n, allowed [0.2, 2]",
        )
    })?;
    let (lo, hi) = FLOW_INDEX_RANGE;
    if !(n.is_finite() && (lo..=hi).contains(&n)) {
        return Err(invalid(
            file,
            "fluid.flow_index",
            n,
            format!("allowed [{lo}, {hi}]"),
        ));
    }
    match f.max_viscosity {
        Some(v) => positive(file, "fluid.max_viscosity", v),
        None if n < 1.0 => Err(missing(
            "fluid.max_viscosity",
            "required when fluid.flow_index < 1: the apparent viscosity K|γ̇|^(n−1) is unbounded at zero shear (m²/s in SI, finite and > 0)",
        )),
        None => Ok(()),
    }
}

/// The initial flow and the discs' initial velocities below the Mach limit: a faster start is
/// bad input, not an instability at step 0.
fn validate_initial_speed(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    let u = &derived.units;
    let limit = case.run.max_mach;
    let allowed = || {
        format!(
            "the speed is above the Mach limit run.max_mach = {limit}: allowed at most {:.6e} {} (|u| ≤ max_mach · c_s)",
            u.to_case_velocity(limit * CS),
            u.unit_name("velocity")
        )
    };
    let i = &case.initial;
    let (field, speed, shown) = match i.kind {
        InitialKind::Uniform => (
            "initial.velocity",
            i.velocity[0].hypot(i.velocity[1]),
            format!("[{}, {}]", i.velocity[0], i.velocity[1]),
        ),
        InitialKind::TaylorGreen => (
            "initial.amplitude",
            i.amplitude.abs(),
            i.amplitude.to_string(),
        ),
    };
    if u.velocity(speed) / CS > limit {
        return Err(invalid(file, field, shown, allowed()));
    }
    for (k, p) in case.particles.iter().enumerate() {
        if !p.fixed && u.velocity(p.vx.hypot(p.vy)) / CS > limit {
            return Err(invalid(
                file,
                format!("particles[{k}].vx, particles[{k}].vy"),
                format!("({}, {})", p.vx, p.vy),
                allowed(),
            ));
        }
        // The rim moves at |ω|·R relative to the centre: held to the same limit as v.
        if !p.fixed && u.velocity(p.omega.abs() * p.radius) / CS > limit {
            return Err(invalid(
                file,
                format!("particles[{k}].omega"),
                p.omega,
                format!(
                    "the rim speed |ω|·R is above the Mach limit run.max_mach = {limit}: allowed \
                     |ω| ≤ {:.6e} {} for radius {} (|ω|·R ≤ max_mach · c_s)",
                    u.to_case_velocity(limit * CS) / p.radius,
                    u.unit_name("rate"),
                    p.radius
                ),
            ));
        }
    }
    Ok(())
}

/// `[flux]`: windows, intervals and the section inside the domain (when enabled); the run
/// length warmup + window × windows in checked arithmetic (at most [`MAX_STEPS`]).
fn validate_flux(case: &Case, file: &Path) -> Result<(), CaseError> {
    let f = &case.flux;
    if f.windows == 0 {
        return Ok(());
    }
    if f.windows > MAX_FLUX_WINDOWS {
        return Err(invalid(
            file,
            "flux.windows",
            f.windows,
            format!("must lie in [0, {MAX_FLUX_WINDOWS}]"),
        ));
    }
    let total = f
        .window
        .checked_mul(f.windows)
        .and_then(|w| w.checked_add(f.warmup));
    if total.is_none_or(|t| t > MAX_STEPS) {
        return Err(invalid(
            file,
            "flux.window",
            f.window,
            format!(
                "the run lasts flux.warmup + flux.window × flux.windows = {} + {} × {} steps{}: allowed at most {MAX_STEPS} (2^53)",
                f.warmup,
                f.window,
                f.windows,
                total.map_or(" (beyond 2^64)".to_string(), |t| format!(" = {t}"))
            ),
        ));
    }
    for (name, v) in [
        ("flux.window", f.window),
        ("flux.sample_every", f.sample_every),
        ("flux.channel_every", f.channel_every),
    ] {
        if v == 0 {
            return Err(invalid(file, name, v, "must be ≥ 1 when flux.windows > 0"));
        }
    }
    if !(f.channel_max_ar > 0.0 && f.channel_max_ar.is_finite()) {
        return Err(invalid(
            file,
            "flux.channel_max_ar",
            f.channel_max_ar,
            "must be finite and > 0",
        ));
    }
    if !(f.clog_intervals > 1.0 && f.clog_intervals <= 1e6) {
        return Err(invalid(
            file,
            "flux.clog_intervals",
            f.clog_intervals,
            "allowed (1, 1e6]: a clog is a stop of the passages longer than this many mean passage intervals",
        ));
    }
    if f.max_passages == Some(0) {
        return Err(invalid(
            file,
            "flux.max_passages",
            0,
            "must be ≥ 1 (or left out)",
        ));
    }
    if f.max_passages.is_some() && f.until != super::FluxUntil::Clog {
        return Err(invalid(
            file,
            "flux.max_passages",
            f.max_passages.unwrap_or(0),
            "applies only with flux.until = \"clog\"",
        ));
    }
    if let Some(y) = f.section {
        let height = case.domain.ny as f64 * case.domain.dx;
        if !(y >= 0.0 && y < height) {
            return Err(invalid(
                file,
                "flux.section",
                y,
                format!("must lie inside the domain: allowed [0, {height}) (case length units)"),
            ));
        }
    }
    Ok(())
}

/// A single channel's gap ar·d leaves no room for its rocks at ar·d ≥ width: the generator
/// places none and the case is an open channel (the paper's matrix runs Ar = 10 at width
/// 10 d as such), so this warns rather than refuses.
fn scene_gap_warning(case: &Case) -> Option<String> {
    let sc = &case.scene;
    if sc.kind != super::SceneKind::SingleChannel || !sc.rocks {
        return None;
    }
    let limit = sc.width as f64 / sc.particle_diameter;
    (sc.ar >= limit).then(|| {
        format!(
            "scene.ar = {}: the gap ar·d = {} is not below scene.width = {}, so no rocks fit and \
             the channel is open (rocks need ar < width/d = {limit})",
            sc.ar,
            sc.ar * sc.particle_diameter,
            sc.width
        )
    })
}

/// Keys set in the case that its chosen model does not use (issue 23: they were silently
/// ignored): the Papanastasiou regularization of a Newtonian fluid, the Taylor–Green amplitude
/// of a uniform start, and `[scene]` keys with `scene.kind = "none"`.
fn unused_keys(case: &Case) -> Vec<String> {
    let mut out = Vec::new();
    let f = &case.fluid;
    if let (Some(m), RheologyKind::Newtonian) = (f.regularization, f.rheology_kind()) {
        out.push(format!(
            "fluid.regularization = {m} is unused: the fluid is Newtonian (fluid.yield_stress = 0)"
        ));
    }
    let i = &case.initial;
    if i.kind == InitialKind::Uniform && i.amplitude != super::Initial::default().amplitude {
        out.push(format!(
            "initial.amplitude = {} is unused: initial.kind = \"uniform\" starts from initial.velocity",
            i.amplitude
        ));
    }
    let none = super::SceneCase::default();
    if case.scene.kind == super::SceneKind::None && case.scene != none {
        out.push(
            "the [scene] keys are unused with scene.kind = \"none\" (set scene.kind to generate a scene)"
                .into(),
        );
    }
    out
}

/// Why `points` is no simple polygon, in the case file's terms: a repeated point (the ring is
/// closed implicitly, so a last point equal to the first is one), collinear points, an edge
/// crossing another (the closing edge is points n−1–0).
fn polygon_problem(points: &[[f64; 2]]) -> Result<(), String> {
    use crate::scene::polygon::{Polygon, PolygonError};
    match Polygon::new(points.to_vec()) {
        Ok(_) => Ok(()),
        // The value already says how many points there are.
        Err(PolygonError::TooFew(_)) => Err("a polygon needs at least 3 points".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A moving disc's density against the fluid's: below [`MIN_DENSITY_RATIO`] the light-disc
/// coupling (the virtual mass of `dem::integrate`) is not verified.
fn light_disc_supported(
    file: &Path,
    field: &str,
    density: f64,
    fluid_density: f64,
) -> Result<(), CaseError> {
    let ratio = density / fluid_density;
    if ratio < MIN_DENSITY_RATIO {
        return Err(invalid(
            file,
            field,
            density,
            format!(
                "is {ratio:.3} times fluid.density = {fluid_density}: discs lighter than \
                 {MIN_DENSITY_RATIO} times the fluid are not supported (allowed ρ_p/ρ_f ≥ {MIN_DENSITY_RATIO})"
            ),
        ));
    }
    Ok(())
}

/// Particles: geometry inside the domain and clear of walls and of each other; DEM and
/// coupling settings in range.
fn validate_particles(
    case: &Case,
    file: &Path,
    derived: &DerivedParameters,
) -> Result<(), CaseError> {
    let u = &derived.units;
    if case.scene.kind != super::SceneKind::None {
        // The generated aggregates: blamed on the key that set them.
        let density = case.scene.particle_density;
        light_disc_supported(file, "scene.particle_density", density, case.fluid.density)?;
    }
    let discs = case
        .particles
        .iter()
        .enumerate()
        .map(|(k, p)| validate_disc(case, file, u, k, p))
        .collect::<Result<Vec<_>, _>>()?;
    check_overlaps(case, file, u, &discs)?;
    if case.particles.is_empty() {
        return Ok(());
    }
    check_periodic_sides(case, file, &discs)?;
    validate_dem(&case.dem, file)
}

/// One disc: a positive radius, a supported density (moving discs), finite velocities, its
/// centre inside the domain and a moving disc clear of the walls. Returns its centre and
/// radius in cells.
fn validate_disc(
    case: &Case,
    file: &Path,
    u: &Units,
    k: usize,
    p: &super::ParticleCase,
) -> Result<(f64, f64, f64), CaseError> {
    let (d, b) = (&case.domain, &case.boundary);
    let (lx, ly) = (d.nx as f64, d.ny as f64);
    let len = u.unit_name("length");
    let field = |name: &str| format!("particles[{k}].{name}");
    positive(file, &field("radius"), p.radius)?;
    if !p.fixed {
        positive(file, &field("density"), p.density)?;
        light_disc_supported(file, &field("density"), p.density, case.fluid.density)?;
    }
    for (name, v) in [("vx", p.vx), ("vy", p.vy), ("omega", p.omega)] {
        finite(file, &field(name), v)?;
    }
    let (x, y, r) = (u.length(p.x), u.length(p.y), u.length(p.radius));
    for (name, c, l, wall, value) in [
        ("x", x, lx, b.x == BoundaryKind::Wall, p.x),
        ("y", y, ly, b.y == BoundaryKind::Wall, p.y),
    ] {
        if !(c.is_finite() && (0.0..=l).contains(&c)) {
            return Err(invalid(
                file,
                field(name),
                value,
                format!(
                    "outside the domain: allowed [0, {}] {len}",
                    u.to_case_length(l)
                ),
            ));
        }
        // A moving disc may touch its wall exactly (round-off allowed); a fixed rock may
        // reach into it (a rock embedded in the wall, e.g. scene.rock_layout =
        // "centred_on_walls"), its centre inside the domain.
        let slack = 1e-9 * l;
        if wall && !p.fixed && 2.0 * r > l + slack {
            return Err(invalid(
                file,
                field("radius"),
                p.radius,
                format!(
                    "the disc is wider than the domain between its walls ({} {len}): allowed at most {} {len}",
                    u.to_case_length(l),
                    u.to_case_length(0.5 * l)
                ),
            ));
        }
        if wall && !p.fixed && (c - r < -slack || c + r > l + slack) {
            return Err(invalid(
                file,
                field(name),
                value,
                format!(
                    "the disc (radius {}) crosses a wall: allowed [{}, {}] {len}",
                    p.radius,
                    p.radius,
                    u.to_case_length(l - r)
                ),
            ));
        }
    }
    Ok((x, y, r))
}

/// Overlaps at start, with the minimum image on periodic axes (a cell list would be faster;
/// this runs once); two fixed rocks may overlap.
fn check_overlaps(
    case: &Case,
    file: &Path,
    u: &Units,
    discs: &[(f64, f64, f64)],
) -> Result<(), CaseError> {
    let (d, b) = (&case.domain, &case.boundary);
    let (x_axis, y_axis) = (Axis::new(d.nx as f64, b.x), Axis::new(d.ny as f64, b.y));
    for i in 0..discs.len() {
        for j in i + 1..discs.len() {
            let dx = x_axis.min_image(discs[j].0 - discs[i].0);
            let dy = y_axis.min_image(discs[j].1 - discs[i].1);
            let gap = (dx * dx + dy * dy).sqrt() - discs[i].2 - discs[j].2;
            if gap < 0.0 && !(case.particles[i].fixed && case.particles[j].fixed) {
                return Err(invalid(
                    file,
                    format!("particles[{j}]"),
                    format!("({}, {})", case.particles[j].x, case.particles[j].y),
                    format!(
                        "overlaps particles[{i}] by {:.3} {} at start",
                        u.to_case_length(-gap),
                        u.unit_name("length")
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The minimum image must be unique: a periodic side longer than twice the largest contact
/// distance (2 R_max).
fn check_periodic_sides(
    case: &Case,
    file: &Path,
    discs: &[(f64, f64, f64)],
) -> Result<(), CaseError> {
    let (d, b) = (&case.domain, &case.boundary);
    let (k_max, r_max) =
        discs.iter().enumerate().fold(
            (0, 0.0f64),
            |acc, (k, d)| if d.2 > acc.1 { (k, d.2) } else { acc },
        );
    for (axis, l, periodic) in [
        ("domain.nx", d.nx as f64, b.x == BoundaryKind::Periodic),
        ("domain.ny", d.ny as f64, b.y == BoundaryKind::Periodic),
    ] {
        if periodic && l <= 4.0 * r_max {
            return Err(invalid(
                file,
                axis,
                l,
                format!(
                    "a periodic side must be longer than 4 × the largest radius (particles[{k_max}].radius = {} = {r_max} cells)",
                    case.particles[k_max].radius
                ),
            ));
        }
    }
    Ok(())
}

/// `[dem]`: substeps in [1, 1000], stiffnesses ≥ 0 (normal > 0), damping ratios in [0, 1),
/// friction ≥ 0, a finite gravity.
fn validate_dem(dem: &super::DemCase, file: &Path) -> Result<(), CaseError> {
    if dem.substeps == 0 || dem.substeps > 1000 {
        return Err(invalid(
            file,
            "dem.substeps",
            dem.substeps,
            "must lie in [1, 1000]",
        ));
    }
    positive(file, "dem.stiffness_normal", dem.stiffness_normal)?;
    non_negative(file, "dem.stiffness_tangential", dem.stiffness_tangential)?;
    for (name, z) in [
        ("dem.damping_normal", dem.damping_normal),
        ("dem.damping_tangential", dem.damping_tangential),
    ] {
        if !(z.is_finite() && (0.0..1.0).contains(&z)) {
            return Err(invalid(
                file,
                name,
                z,
                "a fraction of critical damping: must lie in [0, 1)",
            ));
        }
    }
    non_negative(file, "dem.friction", dem.friction)?;
    finite(file, "dem.gravity[0]", dem.gravity[0])?;
    finite(file, "dem.gravity[1]", dem.gravity[1])?;
    Ok(())
}

/// `[coupling]`, checked with or without particles: the obstacles' sub-sampled ε uses
/// `samples` too (unchecked, a huge value hung the scene build: samples² points per cell).
fn validate_coupling(case: &Case, file: &Path) -> Result<(), CaseError> {
    let c = &case.coupling;
    if !(1..=16).contains(&c.samples) {
        return Err(invalid(
            file,
            "coupling.samples",
            c.samples,
            "must lie in [1, 16]",
        ));
    }
    let rh = c.hydraulic_radius;
    if !(rh > 0.5 && rh <= 1.0) {
        return Err(invalid(
            file,
            "coupling.hydraulic_radius",
            rh,
            "must lie in (0.5, 1]: the fraction of a moving disc's radius that covers lattice cells (contacts keep the full radius)",
        ));
    }
    Ok(())
}
