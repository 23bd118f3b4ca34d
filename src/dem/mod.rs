//! Discrete elements: the coarse aggregates (moving discs) and rocks (fixed discs) of
//! rock-filled concrete, following Chen et al. 2019 (soft linear spring–dashpot contacts,
//! Eq 6; Newton–Euler motion, Eq 8). Everything is in lattice units: lengths in cells, time
//! in fluid steps, densities in lattice density, so a disc of unit depth has mass
//! m = ρ_p π R² and moment of inertia I = ½ m R².
//!
//! The DEM is stepped `substeps` times per fluid step because a stiff contact lasts only a
//! few fluid steps; the hydrodynamic force and torque set by the fluid coupling are held
//! constant over those substeps.
//!
//! # Conventions
//! - 2-D vectors are `[x, y]`; rotation ω and torque T are the z components of a
//!   right-handed frame, so ω > 0 is counter-clockwise. A disc rolling to +x on a floor below
//!   it turns clockwise: ω = −v/R.
//! - A contact's unit normal n points from disc i to its partner (disc j, or outwards through
//!   the wall); the overlap is δ = R_i + R_j − |x_j − x_i| (R_i − gap for a wall).
//! - The force on i is F = −F_n n + F_t (F_n ≥ 0 pushes i away); disc j gets −F. The torque
//!   of F_t on i is T_i = R_i (n × F_t) and on j also T_j = R_j (n × F_t), with
//!   a × b = a_x b_y − a_y b_x.
//!
//! # Choosing the stiffness and the substeps
//! Pick k_n so that the largest overlap stays below about 1 % of the radius, both under the
//! static weight a contact carries (F/k_n) and in the fastest expected impact
//! (v √(m_eff/k_n)); then take enough substeps for about 50 DEM steps per contact. The
//! restitution error is O(dt) and grows with the damping: with 50 steps it is within ~2 % of
//! the exact value for ζ_n ≤ 0.3, but 5–7 % low at ζ_n = 0.6, which needs about 400 steps per
//! contact for 1 %. (With the repulsive-only normal force the exact restitution is
//! exp(−ζ θ/√(1−ζ²)), θ = π − atan2(2ζ√(1−ζ²), 1 − 2ζ²), above the textbook
//! exp(−πζ/√(1−ζ²)) of a dashpot that may pull.)
//! ```
//! use rockflow::dem::{contact, Dem, DemDomain, DemParams, Particle};
//! let (radius, density, g, layers) = (5.0, 2.4, 1e-4, 8.0);
//! let m = Particle::new([0.0, 0.0], radius, density).mass();
//! // Weight of the column above the bottom contact, and the speed after falling 10 cells.
//! let k_n = contact::normal_stiffness_for(0.01 * radius, m, layers * m * g, (2.0 * g * 10.0).sqrt());
//! let mut params = DemParams {
//!     gravity: [0.0, -g],
//!     substeps: 1,
//!     stiffness_normal: k_n,
//!     stiffness_tangential: 2.0 / 7.0 * k_n,
//!     damping_normal: 0.3,
//!     damping_tangential: 0.3,
//!     friction: 0.5,
//!     fluid_density: 0.0,
//!     fluid_acceleration: [0.0; 2],
//!     normal_force: Default::default(),
//! };
//! // The lightest contact is between two such discs: m_eff = m/2.
//! params.substeps = params.substeps_for(0.5 * m, 1.0, 50.0);
//! assert!(params.substeps >= 1);
//! let domain = DemDomain { lx: 100.0, ly: 100.0, wall_x: true, wall_y: true };
//! let mut dem = Dem::new(vec![Particle::new([50.0, 20.0], radius, density)], params, domain);
//! dem.advance(1.0);
//! ```

pub mod contact;
pub mod guard;
pub mod integrate;
pub mod neighbours;
pub mod pair_list;
pub mod wall_sdf;

use crate::domain::{Axis, Periodicity};
pub use contact::Partner;
use contact::{Contact, ContactKey, WallSide};
use neighbours::CellList;
use pair_list::PairList;

/// DEM settings (lattice units). Damping values are ratios of critical damping ζ ∈ [0, 1).
#[derive(Clone, Debug, PartialEq)]
pub struct DemParams {
    /// Gravitational acceleration (cells / step²).
    pub gravity: [f64; 2],
    /// DEM steps per fluid step (≥ 1).
    pub substeps: usize,
    /// Normal spring stiffness k_n (force per cell of overlap, per unit depth).
    pub stiffness_normal: f64,
    /// Tangential spring stiffness k_t.
    pub stiffness_tangential: f64,
    /// Normal damping ratio ζ_n: γ_n = 2 ζ_n √(k_n m_eff).
    pub damping_normal: f64,
    /// Tangential damping ratio ζ_t: γ_t = 2 ζ_t √(k_t m_eff).
    pub damping_tangential: f64,
    /// Coulomb friction coefficient μ: |F_t| ≤ μ F_n.
    pub friction: f64,
    /// Density of the surrounding fluid, for buoyancy: gravity acts as (ρ_p − ρ_f) V g.
    pub fluid_density: f64,
    /// The body acceleration the fluid is driven by (cells / step²). A periodic fluid has no
    /// mean pressure gradient, so the body force stands in for one: each moving disc feels
    /// the matching pressure-gradient force ρ_f·a·V. In a closed box the same term cancels
    /// the buoyancy the fluid's own hydrostatic gradient exerts, which `gravity` already
    /// counts.
    pub fluid_acceleration: [f64; 2],
    /// Whether the normal force may turn attractive at the end of a contact.
    pub normal_force: NormalForce,
}

/// The normal law of Eq 6, F_n = k_n δ + γ_n dδ/dt, as written or kept repulsive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormalForce {
    /// max(0, F_n): the dashpot never pulls the discs together (restitution
    /// exp(−ζθ/√(1−ζ²)), θ = π − atan2(2ζ√(1−ζ²), 1 − 2ζ²), Schwager & Pöschel 2007).
    #[default]
    Repulsive,
    /// F_n exactly as written, attractive at the very end of a contact (restitution
    /// exp(−πζ/√(1−ζ²)), the textbook value).
    Linear,
}

impl DemParams {
    /// Duration of a normal contact with effective mass `m_eff`: π / (ω_n √(1 − ζ_n²)),
    /// ω_n = √(k_n / m_eff) (the linear law makes it independent of the impact speed).
    pub fn contact_time(&self, m_eff: f64) -> f64 {
        let omega_n = (self.stiffness_normal / m_eff).sqrt();
        let zeta = self.damping_normal;
        std::f64::consts::PI / (omega_n * (1.0 - zeta * zeta).sqrt())
    }

    /// Substeps per fluid step of length `dt_fluid` so that every DEM step is at most
    /// 1/`steps_per_contact` of the half period of the stiffest contact mode with effective
    /// mass `m_eff_min` (the lightest contact). The stiffest mode is the normal spring or the
    /// tangential one, which for discs (I = ½ m R²) acts on an effective mass m_eff / 3.
    pub fn substeps_for(&self, m_eff_min: f64, dt_fluid: f64, steps_per_contact: f64) -> usize {
        let k = self
            .stiffness_normal
            .max(3.0 * self.stiffness_tangential)
            .max(f64::MIN_POSITIVE);
        let half_period = std::f64::consts::PI * (m_eff_min / k).sqrt();
        let n = (dt_fluid * steps_per_contact / half_period).ceil();
        if n.is_finite() && n >= 1.0 {
            n as usize
        } else {
            1
        }
    }
}

/// One disc. `fixed` = a rock: never moves, infinite mass.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Particle {
    /// Centre (cells).
    pub pos: [f64; 2],
    /// Velocity (cells / step). Ignored (taken as zero) for a fixed disc.
    pub vel: [f64; 2],
    /// Angular velocity, counter-clockwise positive. Ignored for a fixed disc.
    pub omega: f64,
    /// Radius (cells).
    pub radius: f64,
    /// Density (lattice density).
    pub density: f64,
    /// A rock: never moves and acts as infinitely heavy in contacts.
    pub fixed: bool,
    /// hydrodynamic force/torque from the fluid, held constant over the substeps
    pub hydro_force: [f64; 2],
    /// Hydrodynamic torque, held constant over the substeps.
    pub hydro_torque: f64,
    /// total contact force/torque of the last substep (for output). A fixed disc records
    /// the reaction it feels, but it is never moved by it.
    pub contact_force: [f64; 2],
    /// Total contact torque of the last substep (for output).
    pub contact_torque: f64,
    /// (v_x, v_y, ω) the fluid step before the last one forced the covered cells to: the
    /// last fluid step's force holds the inner fluid's reaction −ρ_f V (v − v_seen)/Δt,
    /// which the virtual-mass scheme of a light disc cancels (`integrate`).
    #[serde(default)]
    pub seen_motion: [f64; 3],
    /// The estimate (a_x, a_y, α) of the disc's acceleration over the last fluid step that
    /// the virtual-mass term uses, held constant over the substeps (`integrate`).
    #[serde(default)]
    pub virtual_acceleration: [f64; 3],
}

impl Particle {
    /// A moving disc at rest.
    pub fn new(pos: [f64; 2], radius: f64, density: f64) -> Self {
        Self {
            pos,
            vel: [0.0; 2],
            omega: 0.0,
            radius,
            density,
            fixed: false,
            hydro_force: [0.0; 2],
            hydro_torque: 0.0,
            contact_force: [0.0; 2],
            contact_torque: 0.0,
            seen_motion: [0.0; 3],
            virtual_acceleration: [0.0; 3],
        }
    }

    /// Mass per unit depth ρ π R² (also for a fixed disc, which nevertheless acts as
    /// infinitely heavy in contacts).
    pub fn mass(&self) -> f64 {
        self.density * std::f64::consts::PI * self.radius * self.radius
    }

    /// Moment of inertia of a uniform disc, ½ m R².
    pub fn inertia(&self) -> f64 {
        0.5 * self.mass() * self.radius * self.radius
    }
}

/// The box the discs live in: [0, lx] × [0, ly]; each axis either has walls at 0 and l, or
/// is periodic with period l.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DemDomain {
    pub lx: f64,
    pub ly: f64,
    pub wall_x: bool,
    pub wall_y: bool,
}

impl DemDomain {
    fn length(&self, axis: usize) -> f64 {
        [self.lx, self.ly][axis]
    }

    /// Whether `axis` (0 = x, 1 = y) is periodic.
    pub fn periodic(&self, axis: usize) -> bool {
        ![self.wall_x, self.wall_y][axis]
    }

    /// The box as a `Periodicity` (walls or periods along x and y).
    pub fn periodicity(&self) -> Periodicity {
        let axis = |a: usize| Axis {
            length: self.length(a),
            periodic: self.periodic(a),
        };
        Periodicity::new(axis(0), axis(1))
    }

    /// `to − from`, using the nearest periodic image on periodic axes.
    pub fn separation(&self, from: [f64; 2], to: [f64; 2]) -> [f64; 2] {
        self.periodicity().separation(from, to)
    }

    /// `p` brought into [0, l) on periodic axes (unchanged on walled axes).
    pub fn wrap(&self, p: [f64; 2]) -> [f64; 2] {
        self.periodicity().wrap(p)
    }

    /// The walls that exist.
    pub fn walls(&self) -> impl Iterator<Item = WallSide> + use<> {
        let domain = *self;
        WallSide::ALL
            .into_iter()
            .filter(move |s| !domain.periodic(s.axis()))
    }
}

/// A set of discs with their contact history.
pub struct Dem {
    pub particles: Vec<Particle>,
    pub params: DemParams,
    pub domain: DemDomain,
    /// Tangential spring ξ of each open contact, listed under its first disc i.
    history: Vec<Vec<(Partner, [f64; 2])>>,
    /// Scratch for the history being built by the current step.
    next_history: Vec<Vec<(Partner, [f64; 2])>>,
    /// The cell list's layout, which orders the contacts (rebuilt with the pair list).
    grid: CellList,
    /// The pairs that may touch, kept across steps.
    pair_list: PairList,
    /// Scratch: this step's touching pairs with their order and kinematics.
    touching: Vec<([usize; 6], usize, usize, contact::Kinematics)>,
    contacts: Vec<Contact>,
    /// Fixed geometry the moving discs touch through its distance field (none: only discs
    /// and the box walls).
    field: Option<std::sync::Arc<wall_sdf::DistanceField>>,
}

/// Everything a DEM step depends on: the discs and the open contacts' tangential springs
/// (what a checkpoint keeps of the DEM).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DemState {
    particles: Vec<Particle>,
    history: Vec<Vec<(Partner, [f64; 2])>>,
}

impl DemState {
    /// Discs in the state.
    pub fn len(&self) -> usize {
        self.particles.len()
    }
    /// The open contacts' tangential springs ξ: (disc i, its partner, ξ).
    pub fn springs(&self) -> impl Iterator<Item = (usize, Partner, [f64; 2])> + '_ {
        self.history
            .iter()
            .enumerate()
            .flat_map(|(i, h)| h.iter().map(move |&(p, xi)| (i, p, xi)))
    }
    /// Whether disc `i` is a fixed rock.
    pub fn fixed(&self, i: usize) -> bool {
        self.particles[i].fixed
    }
    pub fn is_empty(&self) -> bool {
        self.particles.is_empty()
    }
}

impl Dem {
    /// The state to return to with `restore` (a replay then repeats the run exactly).
    pub fn save(&self) -> DemState {
        DemState {
            particles: self.particles.clone(),
            history: self.history.clone(),
        }
    }

    pub fn restore(&mut self, state: &DemState) {
        self.particles.clone_from(&state.particles);
        self.history.clone_from(&state.history);
    }

    /// # Panics
    /// On `substeps == 0`, a damping ratio outside [0, 1), a non-positive radius, a
    /// non-positive density of a moving disc, or a periodic length not above twice the
    /// largest contact distance (the nearest image would then be ambiguous).
    pub fn new(particles: Vec<Particle>, params: DemParams, domain: DemDomain) -> Self {
        assert!(params.substeps >= 1, "DEM substeps must be at least 1");
        for (name, z) in [
            ("damping_normal", params.damping_normal),
            ("damping_tangential", params.damping_tangential),
        ] {
            assert!((0.0..1.0).contains(&z), "DEM {name} = {z} is not in [0, 1)");
        }
        let mut r_max: f64 = 0.0;
        let mut r_max_moving: Option<f64> = None;
        for (i, p) in particles.iter().enumerate() {
            assert!(
                p.radius > 0.0 && p.radius.is_finite(),
                "disc {i} has radius {}",
                p.radius
            );
            r_max = r_max.max(p.radius);
            if !p.fixed {
                assert!(p.density > 0.0, "moving disc {i} has density {}", p.density);
                r_max_moving = Some(r_max_moving.unwrap_or(0.0).max(p.radius));
            }
        }
        if let Some(rm) = r_max_moving {
            for axis in 0..2 {
                let l = domain.length(axis);
                assert!(
                    !domain.periodic(axis) || l > 2.0 * (r_max + rm),
                    "periodic length {l} must exceed twice the largest contact distance {}",
                    r_max + rm
                );
            }
        }
        Self {
            particles,
            params,
            domain,
            history: Vec::new(),
            next_history: Vec::new(),
            grid: CellList::default(),
            pair_list: PairList::default(),
            touching: Vec::new(),
            contacts: Vec::new(),
            field: None,
        }
    }

    /// The same discs, also touching the fixed geometry of `field`.
    pub fn with_field(mut self, field: Option<std::sync::Arc<wall_sdf::DistanceField>>) -> Self {
        self.field = field;
        self
    }

    /// Advances one fluid step of length dt_fluid (lattice: 1.0) in params.substeps equal DEM
    /// steps.
    pub fn advance(&mut self, dt_fluid: f64) {
        let n = self.params.substeps.max(1);
        let dt = dt_fluid / n as f64;
        for _ in 0..n {
            self.step(dt);
        }
    }

    /// One DEM step of length dt: contact forces (+ hydro + buoyancy-reduced gravity
    /// (ρ_p − ρ_f)·V·g) then integration.
    pub fn step(&mut self, dt: f64) {
        self.find_touching_pairs();
        self.step_with_touching(dt);
    }

    /// The step once `touching` lists the disc pairs in contact, in order.
    fn step_with_touching(&mut self, dt: f64) {
        let n = self.particles.len();
        for p in &mut self.particles {
            p.contact_force = [0.0; 2];
            p.contact_torque = 0.0;
        }
        // Index-keyed history: particles must keep their order between steps.
        self.history.resize_with(n, Vec::new);
        self.next_history.resize_with(n, Vec::new);
        for list in &mut self.next_history {
            list.clear();
        }
        self.contacts.clear();

        for k in 0..self.touching.len() {
            let (_, i, j, kin) = self.touching[k];
            let key = ContactKey {
                i,
                partner: Partner::Disc(j),
            };
            self.resolve(key, &kin, dt);
        }
        let walled = self.domain.wall_x || self.domain.wall_y;
        for i in 0..n {
            if !walled {
                break; // Periodic both ways: no walls to touch.
            }
            if self.particles[i].fixed {
                continue;
            }
            for side in self.domain.walls() {
                if let Some(kin) = contact::disc_wall(&self.particles[i], side, &self.domain) {
                    self.resolve(
                        ContactKey {
                            i,
                            partner: Partner::Wall(side),
                        },
                        &kin,
                        dt,
                    );
                }
            }
        }
        if let Some(field) = self.field.clone() {
            for i in 0..n {
                if let Some(kin) = contact::disc_field(&self.particles[i], &field) {
                    let key = ContactKey {
                        i,
                        partner: Partner::Rock,
                    };
                    self.resolve(key, &kin, dt);
                }
            }
        }
        // Contacts that did not occur this step have opened: their history is dropped.
        std::mem::swap(&mut self.history, &mut self.next_history);

        integrate::step(&mut self.particles, &self.params, &self.domain, dt);
    }

    /// The disc pairs in contact now, in the order a cell list rebuilt at these positions
    /// yields them (so the contact forces sum in that order), with their kinematics.
    fn find_touching_pairs(&mut self) {
        if self.pair_list.refresh(&self.particles, &self.domain) {
            // The order's layout depends on the radii, the flags and the box only.
            self.grid.rebuild(&self.particles, &self.domain);
        }
        self.touching.clear();
        for &(i, j) in self.pair_list.pairs() {
            let (a, b) = (&self.particles[i], &self.particles[j]);
            let sep = self.domain.separation(a.pos, b.pos);
            if let Some(kin) = contact::disc_disc(a, b, sep) {
                if let Some(order) = self.grid.pair_order(&self.particles, i, j) {
                    self.touching.push((order, i, j, kin));
                }
            }
        }
        self.touching.sort_unstable_by_key(|t| t.0);
    }

    /// How many times the candidate pairs were listed again (a disc moved by half the skin).
    pub fn pair_list_builds(&self) -> u64 {
        self.pair_list.builds()
    }

    /// Resolves one contact, applies its force and torque, and records it.
    fn resolve(&mut self, key: ContactKey, kin: &contact::Kinematics, dt: f64) {
        let mut xi = self.history[key.i]
            .iter()
            .find(|(p, _)| *p == key.partner)
            .map_or([0.0; 2], |(_, xi)| *xi);
        let f = contact::resolve(&self.params, kin, &mut xi, dt);
        self.next_history[key.i].push((key.partner, xi));

        let n = kin.normal;
        let force = [
            -f.normal * n[0] + f.tangential[0],
            -f.normal * n[1] + f.tangential[1],
        ];
        let twist = contact::cross(n, f.tangential);
        let pi = &mut self.particles[key.i];
        pi.contact_force[0] += force[0];
        pi.contact_force[1] += force[1];
        pi.contact_torque += kin.radius_i * twist;
        if let Partner::Disc(j) = key.partner {
            let pj = &mut self.particles[j];
            pj.contact_force[0] -= force[0];
            pj.contact_force[1] -= force[1];
            pj.contact_torque += kin.radius_j * twist;
        }
        self.contacts.push(Contact {
            key,
            normal: n,
            overlap: kin.overlap,
            force: f,
        });
    }

    /// The contacts resolved by the last step, with their forces (for output and checks).
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// Largest overlap / radius over all current contacts (0 when none). The radius is the
    /// smaller of the two discs' (the disc's own for a wall).
    pub fn max_overlap_ratio(&self) -> f64 {
        let mut grid = CellList::default();
        grid.rebuild(&self.particles, &self.domain);
        let mut worst: f64 = 0.0;
        grid.for_each_pair(&self.particles, |i, j| {
            let (a, b) = (&self.particles[i], &self.particles[j]);
            let sep = self.domain.separation(a.pos, b.pos);
            if let Some(kin) = contact::disc_disc(a, b, sep) {
                worst = worst.max(kin.overlap / a.radius.min(b.radius));
            }
        });
        for p in self.particles.iter().filter(|p| !p.fixed) {
            for side in self.domain.walls() {
                if let Some(kin) = contact::disc_wall(p, side, &self.domain) {
                    worst = worst.max(kin.overlap / p.radius);
                }
            }
            if let Some(kin) = self.field.as_ref().and_then(|f| contact::disc_field(p, f)) {
                worst = worst.max(kin.overlap / p.radius);
            }
        }
        worst
    }

    /// Translational plus rotational kinetic energy of the moving discs.
    pub fn kinetic_energy(&self) -> f64 {
        self.particles
            .iter()
            .filter(|p| !p.fixed)
            .map(|p| {
                0.5 * p.mass() * (p.vel[0] * p.vel[0] + p.vel[1] * p.vel[1])
                    + 0.5 * p.inertia() * p.omega * p.omega
            })
            .sum()
    }
}
