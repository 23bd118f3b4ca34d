//! Case files: the TOML schema (every field documented, with defaults), loading with `--set`
//! overrides, and validation with errors that name the file, the field and the allowed range.
//! The key reference for users is `docs/case-format.md`.

pub mod memory;
pub mod messages;
mod overrides;
mod validate;

pub use overrides::apply_override;
pub use validate::{derived_parameters, DerivedParameters, MAX_CELLS, MAX_FLUX_WINDOWS, MAX_STEPS};

use crate::fluid::rheology::RheologyKind;
use crate::fluid::{BoundaryKind, CollisionKind};
use crate::units::UnitSystem;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A malformed or unusable case. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    #[error("{file}: cannot read")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: `{field}` = {}: {reason}", messages::clip(.value))]
    Invalid {
        file: PathBuf,
        field: String,
        value: String,
        reason: String,
    },
    #[error("{file}: --set {}: {reason}", messages::clip(.arg))]
    Override {
        file: PathBuf,
        arg: String,
        reason: String,
    },
}

/// A whole case.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Case {
    pub domain: Domain,
    pub boundary: Boundary,
    pub fluid: Fluid,
    pub initial: Initial,
    pub run: Run,
    pub obstacles: Vec<Obstacle>,
    pub particles: Vec<ParticleCase>,
    pub dem: DemCase,
    pub coupling: CouplingCase,
    pub scene: SceneCase,
    pub flux: FluxCase,
    /// What the `[scene]` generator reached (set by `regenerated`, never read from a file).
    #[serde(skip)]
    pub scene_report: Option<SceneReport>,
}

/// Which scene generator fills the case (lattice units only).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// The case lists its own geometry and particles.
    #[default]
    None,
    /// Paper §4.1: two rocks against the side walls at mid-height leave a gap of
    /// `ar × particle_diameter`; moving discs packed at `phi_s`; pressure-periodic in y.
    SingleChannel,
    /// Paper §4.2: a rockfill with `narrow_channels` throats of Ar < 2 among wider ones.
    Porous,
    /// A size-graded random rockfill (`grading` or `rock_d_min`/`rock_d_max`,
    /// `rock_fraction`, `min_gap`), moving discs packed at `phi_s` in the voids.
    Rockfill,
}

/// `[scene] rock_shape` of a rockfill.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RockShapeKind {
    /// Fixed discs (immersed-boundary rocks with analytic contacts; channels.csv works).
    #[default]
    Disc,
    /// Irregular star-shaped polygons with `vertices` corners and `roughness`, written as
    /// `[[obstacles]] shape = "polygon"`.
    Polygon,
}

/// What a scene generator reached (not read from the case file; printed by `check` and
/// `run`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneReport {
    /// Rock area / domain area.
    pub rock_fraction: f64,
    /// Moving-disc area / free area.
    pub phi_s: f64,
    pub rocks: usize,
    pub moving_discs: usize,
    /// Ar (width / d) of every throat found.
    pub throat_ar: Vec<f64>,
}

impl SceneReport {
    /// One paragraph: fractions reached and the throat Ar distribution (min, quartiles, max,
    /// and the count below 2, the paper's jamming range).
    pub fn describe(&self) -> String {
        let mut ar = self.throat_ar.clone();
        ar.sort_by(f64::total_cmp);
        let q = |f: f64| ar[((ar.len() - 1) as f64 * f).round() as usize];
        let throats = if ar.is_empty() {
            "no throats".to_string()
        } else {
            format!(
                "{} throats, Ar min {:.2}, quartiles {:.2} / {:.2} / {:.2}, max {:.2}; {} with Ar < 2",
                ar.len(),
                ar[0],
                q(0.25),
                q(0.5),
                q(0.75),
                ar[ar.len() - 1],
                ar.iter().filter(|&&a| a < 2.0).count()
            )
        };
        format!(
            "  rockfill: {} rocks, rock fraction {:.4}; {} moving discs, phi_s {:.4}; {throats}",
            self.rocks, self.rock_fraction, self.moving_discs, self.phi_s
        )
    }
}

/// Where the single channel's two rocks sit (`scene.rock_layout`).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RockLayout {
    /// Whole discs of diameter (width − gap)/2, each touching its side wall.
    #[default]
    TouchingWalls,
    /// Half-discs centred on the side walls, diameter width − gap.
    CentredOnWalls,
}

/// `[scene]`: a generated scene (paper §4). The generator writes `domain`, `boundary`,
/// `fluid` and `particles`; everything else in the case (dem, coupling, run, flux) is kept.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SceneCase {
    pub kind: SceneKind,
    /// Gap width / moving-particle diameter (Eq 13).
    pub ar: f64,
    /// Solid fraction of the moving particles, V_s/(V_s + V_f) over the free area (Eq 12).
    pub phi_s: f64,
    /// Pressure-gradient number Gn = G·d/τ0 (Eq 11); G is applied as a body force.
    pub gn: f64,
    /// Moving-particle diameter d (cells).
    pub particle_diameter: f64,
    /// Domain width and height (cells).
    pub width: usize,
    pub height: usize,
    /// Seed of the particle packing (same seed, same packing).
    pub seed: u64,
    /// false: the same scene with the rocks removed (the passing-factor reference).
    pub rocks: bool,
    /// Single channel: where the rocks sit (see [`RockLayout`]).
    pub rock_layout: RockLayout,
    /// Porous scenes: how many throats are narrow (Ar < 2).
    pub narrow_channels: usize,
    /// Plastic viscosity μ_p (lattice units; ν = μ_p/ρ).
    pub plastic_viscosity: f64,
    /// Yield stress τ0 (lattice units).
    pub yield_stress: f64,
    /// Papanastasiou m (lattice time steps).
    pub regularization: f64,
    /// Density of the moving particles (lattice units; the fluid's is 1).
    pub particle_density: f64,
    /// Rockfill: grading curve [[d, passing fraction by area], …], d in cells.
    pub grading: Option<Vec<[f64; 2]>>,
    /// Rockfill without `grading`: rock diameters uniform by area in [rock_d_min, rock_d_max].
    pub rock_d_min: Option<f64>,
    pub rock_d_max: Option<f64>,
    /// Rockfill: rock area / domain area.
    pub rock_fraction: f64,
    /// Rockfill: gap kept between rocks and from the side walls, in moving-disc diameters.
    pub min_gap: f64,
    pub rock_shape: RockShapeKind,
    /// Polygon rocks: corners per rock.
    pub vertices: usize,
    /// Polygon rocks: corner radii r·(1 − roughness·u), u uniform in [0, 1).
    pub roughness: f64,
}

impl Default for SceneCase {
    fn default() -> Self {
        Self {
            kind: SceneKind::None,
            ar: 3.0,
            phi_s: 0.35,
            gn: 133.0,
            particle_diameter: 8.0,
            width: 80,
            height: 100,
            seed: 1,
            rocks: true,
            rock_layout: RockLayout::TouchingWalls,
            narrow_channels: 4,
            plastic_viscosity: 0.4,
            yield_stress: 2e-6,
            regularization: 1e8,
            particle_density: 1.0,
            grading: None,
            rock_d_min: None,
            rock_d_max: None,
            rock_fraction: 0.4,
            min_gap: 1.0,
            rock_shape: RockShapeKind::Disc,
            vertices: 10,
            roughness: 0.3,
        }
    }
}

/// `[flux]`: flux statistics through the cross-section S (paper §4.1). Enabled when
/// `windows > 0`; the run then lasts `warmup + windows × window` steps.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FluxCase {
    /// y of the section S (case length units); default: a quarter of the height, below the
    /// gap for the downward flow of the generated scenes.
    pub section: Option<f64>,
    /// Steps per averaging window (paper: 1e5).
    pub window: u64,
    /// Number of windows (paper: 30); 0 disables the statistics.
    pub windows: u64,
    /// Steps run before the first window, to let the flow develop.
    pub warmup: u64,
    /// Report a jam when the particle flux was zero over the last this many windows.
    pub jam_windows: u64,
    /// Sample the fluid flux every this many steps (the particle flux counts every crossing).
    pub sample_every: u64,
    /// Also measure the flux through every throat between neighbouring rocks
    /// (`channels.csv`; paper §4.2).
    pub channels: bool,
    /// Sample the throats' fluid flux every this many steps (a whole-field read each time).
    pub channel_every: u64,
    /// Throats wider than this many moving-disc diameters are not channels.
    pub channel_max_ar: f64,
    /// `"steps"`: the run lasts its windows; `"clog"`: it ends at the first clog that holds,
    /// or once `max_passages` discs have passed, or at the end of its windows.
    pub until: FluxUntil,
    /// With `until = "clog"`: end the run once this many discs have passed S.
    pub max_passages: Option<u64>,
    /// A stop of the passages longer than this many mean passage intervals is a clog.
    pub clog_intervals: f64,
}

/// `[flux] until`: what ends a flux run.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum FluxUntil {
    /// The warm-up and the windows.
    #[default]
    Steps,
    /// The first clog that holds, `max_passages` passages, or the end of the windows.
    Clog,
}

impl Default for FluxCase {
    fn default() -> Self {
        Self {
            section: None,
            window: 1000,
            windows: 0,
            warmup: 0,
            jam_windows: 3,
            sample_every: 10,
            channels: false,
            channel_every: 100,
            channel_max_ar: 6.0,
            until: FluxUntil::Steps,
            max_passages: None,
            clog_intervals: 10.0,
        }
    }
}

/// `[[particles]]`: a disc (case units). `fixed = true` makes it a rock: same geometry and
/// coupling, never moves.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParticleCase {
    /// Centre (m in SI), origin at the lower-left corner of the domain.
    pub x: f64,
    pub y: f64,
    /// Radius (m in SI).
    pub radius: f64,
    /// Density (kg/m³ in SI); ignored for fixed rocks.
    #[serde(default = "default_particle_density")]
    pub density: f64,
    /// Initial velocity (m/s in SI).
    #[serde(default)]
    pub vx: f64,
    #[serde(default)]
    pub vy: f64,
    /// Initial angular velocity (1/s in SI), counter-clockwise positive.
    #[serde(default)]
    pub omega: f64,
    #[serde(default)]
    pub fixed: bool,
}

fn default_particle_density() -> f64 {
    2.0
}

/// `[dem]`: gravity on the particles and the linear spring–dashpot contact model (paper Eq 6).
/// Particles are discs; in SI a disc is a slab one cell (dx) thick, so stiffnesses are N/m.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct DemCase {
    /// Gravity [gx, gy] on the particles (m/s² in SI), applied as the buoyancy-reduced weight
    /// (ρ_p − ρ_f)·V·g: the fluid's hydrostatic pressure is not simulated.
    pub gravity: [f64; 2],
    /// DEM steps per fluid step (the paper uses 2).
    pub substeps: usize,
    /// Normal contact stiffness k_n (N/m in SI).
    pub stiffness_normal: f64,
    /// Tangential contact stiffness k_t (N/m in SI).
    pub stiffness_tangential: f64,
    /// Normal damping as a fraction of critical damping, in [0, 1).
    pub damping_normal: f64,
    /// Tangential damping as a fraction of critical damping, in [0, 1).
    pub damping_tangential: f64,
    /// Coulomb friction coefficient μ.
    pub friction: f64,
    /// "repulsive" (default: the normal force is clamped at ≥ 0) or "linear" (Eq 6 as written;
    /// the dashpot may pull at the end of a contact, giving the textbook restitution).
    pub normal_force: crate::dem::NormalForce,
}

impl Default for DemCase {
    fn default() -> Self {
        Self {
            gravity: [0.0, 0.0],
            substeps: 2,
            stiffness_normal: 1.0,
            stiffness_tangential: 0.5,
            damping_normal: 0.3,
            damping_tangential: 0.3,
            friction: 0.5,
            normal_force: crate::dem::NormalForce::Repulsive,
        }
    }
}

/// How a disc covers a lattice cell (the solid fraction ε of the immersed boundary).
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SolidFractionMethod {
    /// ε ≈ clamp(R − |x − X| + ½, 0, 1): cheap, exact for a straight edge.
    Linear,
    /// Fraction of `samples × samples` sub-cell points inside the disc: accurate.
    Sampled,
}

/// How `[[obstacles]]` reach the fluid (`[coupling] obstacles`).
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleCoupling {
    /// Cells whose centre lies inside a shape are bounce-back solids (the wall sits on the
    /// staircase of those cells).
    #[default]
    BounceBack,
    /// The shapes' solid fraction ε enters the partially saturated collision like a fixed
    /// rock's (solid velocity 0); only cells deep inside (ε = 1 with every neighbour ε = 1)
    /// stay bounce-back solids.
    Immersed,
}

/// `[coupling]`: the fluid–particle coupling (Noble–Torczynski immersed moving boundary).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CouplingCase {
    pub solid_fraction: SolidFractionMethod,
    /// Sub-cell samples per direction for `solid_fraction = "sampled"`.
    pub samples: usize,
    /// The hydraulic radius r_h as a fraction of R: a moving disc covers lattice cells (the
    /// immersed boundary) with radius r_h·R while its contacts keep R, so in 2D an arch of
    /// touching discs leaves gaps for the fluid. Fixed rocks always cover with R. 1 = the
    /// disc itself.
    pub hydraulic_radius: f64,
    /// How the `[[obstacles]]` reach the fluid.
    pub obstacles: ObstacleCoupling,
}

impl Default for CouplingCase {
    fn default() -> Self {
        Self {
            solid_fraction: SolidFractionMethod::Sampled,
            samples: 4,
            hydraulic_radius: 1.0,
            obstacles: ObstacleCoupling::BounceBack,
        }
    }
}

impl CouplingCase {
    /// The radius a disc of radius `radius` covers lattice cells with.
    pub fn coverage_radius(&self, radius: f64, fixed: bool) -> f64 {
        if fixed {
            radius
        } else {
            radius * self.hydraulic_radius
        }
    }
}

/// `[domain]`: grid size and unit system.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Domain {
    /// "lattice" or "si".
    pub units: UnitSystem,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Cell size (m); must be 1 in lattice units.
    pub dx: f64,
    /// Time step (s); must be 1 in lattice units.
    pub dt: f64,
}

impl Default for Domain {
    fn default() -> Self {
        Self {
            units: UnitSystem::Lattice,
            nx: 64,
            ny: 64,
            dx: 1.0,
            dt: 1.0,
        }
    }
}

/// `[boundary]`: treatment of the x and y sides.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Boundary {
    pub x: BoundaryKind,
    pub y: BoundaryKind,
}

impl Default for Boundary {
    fn default() -> Self {
        Self {
            x: BoundaryKind::Periodic,
            y: BoundaryKind::Periodic,
        }
    }
}

/// `[fluid]`: the mortar: Newtonian, Papanastasiou–Bingham or Herschel–Bulkley.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Fluid {
    /// "newtonian", "bingham" or "herschel_bulkley". None (the keys before `model` existed):
    /// Bingham when yield_stress > 0, else Newtonian.
    pub model: Option<RheologyKind>,
    /// Density (kg/m³ in SI; the lattice density ρ0 in lattice units).
    pub density: f64,
    /// Plastic kinematic viscosity ν_p (m²/s in SI); default 1/6. Not used by
    /// herschel_bulkley, whose plastic term is `consistency`.
    pub viscosity: Option<f64>,
    /// Yield stress τ0 (Pa in SI); 0 = Newtonian unless a model says otherwise.
    pub yield_stress: f64,
    /// Papanastasiou regularisation m (s in SI); default 1e8 time steps, the paper's value.
    pub regularization: Option<f64>,
    /// Herschel–Bulkley consistency K (Pa·sⁿ in SI): τ = K|γ̇|ⁿ + τ0(1 − e^(−m|γ̇|)).
    pub consistency: Option<f64>,
    /// Herschel–Bulkley flow index n, in [0.2, 2].
    pub flow_index: Option<f64>,
    /// Herschel–Bulkley cap on the apparent kinematic viscosity (m²/s in SI); required for
    /// flow_index < 1, where the law's viscosity is unbounded at zero shear.
    pub max_viscosity: Option<f64>,
    /// Body acceleration on the fluid [ax, ay] (m/s² in SI): gravity or a pressure gradient
    /// G = ρ·a.
    pub body_force: [f64; 2],
    /// MRT rate of the energy moment e.
    pub s_e: f64,
    /// MRT rate of the energy-square moment ε.
    pub s_eps: f64,
    /// MRT rate of the heat-flux moments q.
    pub s_q: f64,
}

impl Default for Fluid {
    fn default() -> Self {
        Self {
            model: None,
            density: 1.0,
            viscosity: None,
            yield_stress: 0.0,
            regularization: None,
            consistency: None,
            flow_index: None,
            max_viscosity: None,
            body_force: [0.0, 0.0],
            s_e: 1.1,
            s_eps: 1.0,
            s_q: 1.2,
        }
    }
}

impl Fluid {
    /// `viscosity` when none is given.
    pub const DEFAULT_VISCOSITY: f64 = 1.0 / 6.0;

    /// ν_p as given or its default (case units).
    pub fn plastic_viscosity(&self) -> f64 {
        self.viscosity.unwrap_or(Self::DEFAULT_VISCOSITY)
    }

    /// The rheology the case asks for: `model`, or from `yield_stress` when it has none.
    pub fn rheology_kind(&self) -> RheologyKind {
        self.model.unwrap_or(if self.yield_stress > 0.0 {
            RheologyKind::Bingham
        } else {
            RheologyKind::Newtonian
        })
    }
}

/// `[initial]`: the starting flow.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// "uniform" or "taylor_green".
    pub kind: InitialKind,
    /// Uniform velocity [ux, uy] (m/s in SI).
    pub velocity: [f64; 2],
    /// Taylor–Green amplitude u0 (m/s in SI).
    pub amplitude: f64,
}

impl Default for Initial {
    fn default() -> Self {
        Self {
            kind: InitialKind::Uniform,
            velocity: [0.0, 0.0],
            amplitude: 0.0,
        }
    }
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum InitialKind {
    Uniform,
    TaylorGreen,
}

/// Which backend runs the case.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum BackendChoice {
    /// A hardware GPU when one exists, else the CPU.
    Auto,
    /// wgpu; software Vulkan (lavapipe) where no GPU exists.
    Gpu,
    /// The rayon CPU path.
    Cpu,
}

/// Floating-point precision of the distributions.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    F32,
    F64,
}

/// `[run]`: how long and how to run, and what to write.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Run {
    /// Time steps.
    pub steps: u64,
    pub backend: BackendChoice,
    pub precision: Precision,
    /// "mrt" (default) or "bgk".
    pub collision: CollisionKind,
    /// Write PNG frames every N steps (0 = only at the end).
    pub frames_every: u64,
    /// Write VTK fields every N steps (0 = only final.vti).
    pub fields_every: u64,
    /// Run the stability guard every N steps.
    pub check_every: u64,
    /// Stop when |u|/c_s exceeds this.
    pub max_mach: f64,
    /// Write particle rows to particles.csv every N steps (0 = only at the start and end).
    pub particles_every: u64,
    /// Write `checkpoint.bin` into the output folder every N steps (0 = off); `rockflow run
    /// --resume` continues from it (`run::checkpoint`).
    pub checkpoint_every: u64,
    /// Keep `checkpoint.bin` when the run completes (it is deleted otherwise).
    pub keep_checkpoints: bool,
    /// Frames at full size (≥ 1 pixel per cell) even for grids longer than 1600 cells, which
    /// are otherwise shrunk to at most 1600 pixels.
    pub frames_full_size: bool,
}

impl Default for Run {
    fn default() -> Self {
        Self {
            steps: 1000,
            backend: BackendChoice::Auto,
            precision: Precision::F32,
            collision: CollisionKind::Mrt,
            frames_every: 0,
            fields_every: 0,
            check_every: 100,
            max_mach: 0.5,
            particles_every: 100,
            checkpoint_every: 0,
            keep_checkpoints: false,
            frames_full_size: false,
        }
    }
}

/// `[[obstacles]]`: fixed solid shapes (case length units, origin at the lower-left corner of
/// the domain). A cell whose centre lies inside a shape is solid; the shapes also give each
/// cell's solid fraction and the distance field moving discs touch (src/scene/sdf.rs).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
pub enum Obstacle {
    Circle {
        x: f64,
        y: f64,
        radius: f64,
    },
    Rectangle {
        x0: f64,
        y0: f64,
        x1: f64,
        y1: f64,
    },
    /// A simple polygon, vertices [x, y] in order (either orientation), at least 3.
    Polygon {
        points: Vec<[f64; 2]>,
    },
    /// Rock pixels of a PNG: `file` relative to the case file, lower-left corner (x0, y0),
    /// square pixels of side `pixel_size`; `solid` pixels are those darker ("dark") or
    /// lighter ("light") than `threshold` (luminance, 0 black … 1 white).
    Image {
        file: String,
        x0: f64,
        y0: f64,
        pixel_size: f64,
        #[serde(default)]
        solid: SolidPixels,
        #[serde(default = "default_threshold")]
        threshold: f64,
    },
}

/// Which pixels are solid.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolidPixels {
    /// Luminance below `threshold`.
    #[default]
    Dark,
    /// Luminance above `threshold`.
    Light,
}

fn default_threshold() -> f64 {
    0.5
}

impl Case {
    /// Reads a case file and applies `--set key=value` overrides: the case as written, its
    /// `[scene]` not generated and nothing validated. `scene::load_case` does both.
    pub fn read(path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
        let text = std::fs::read_to_string(path).map_err(|source| CaseError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path, overrides)
    }

    /// Parses case text and applies the overrides, as [`Case::read`]; `path` is only used in
    /// messages.
    pub fn parse(text: &str, path: &Path, overrides: &[String]) -> Result<Case, CaseError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| CaseError::Parse {
            file: path.to_path_buf(),
            message: messages::toml_syntax(text, &e),
        })?;
        for arg in overrides {
            apply_override(&mut table, arg).map_err(|reason| CaseError::Override {
                file: path.to_path_buf(),
                arg: arg.clone(),
                reason,
            })?;
        }
        serde_path_to_error::deserialize(table.clone()).map_err(
            |e: serde_path_to_error::Error<toml::de::Error>| CaseError::Parse {
                file: path.to_path_buf(),
                message: messages::deserialize_error(
                    &table,
                    &e.path().to_string(),
                    e.inner().message().trim_end(),
                ),
            },
        )
    }

    /// Steps the run lasts: `flux.warmup + flux.window × flux.windows` with `[flux]` windows
    /// (`run.steps` is then unused), else `run.steps`. Saturates; validation keeps it at most
    /// [`MAX_STEPS`].
    pub fn total_steps(&self) -> u64 {
        let f = &self.flux;
        if f.windows > 0 {
            f.window
                .checked_mul(f.windows)
                .and_then(|w| w.checked_add(f.warmup))
                .unwrap_or(u64::MAX)
        } else {
            self.run.steps
        }
    }

    /// Checks every field of a case whose `[scene]` is generated (`scene::regenerated`); `file`
    /// names the case in errors.
    pub fn validate(&self, file: &Path) -> Result<(), CaseError> {
        validate::validate(self, file)
    }
}
