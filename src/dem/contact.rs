//! The contact law of Chen et al. 2019 (Eq 6): a linear spring–dashpot along the normal and a
//! Cundall–Strack spring–dashpot with a Coulomb limit along the tangent. The linear law keeps
//! the contact duration independent of the impact speed, so one DEM step size suits every
//! collision; the tangential spring lets discs stick (and piles stand) instead of only
//! sliding.
//!
//! Geometry and sign conventions are in the parent module's docs: n points from disc i to
//! its partner, the force on i is −F_n n + F_t, and the torque on each disc is
//! R (n × F_t).

use super::{DemDomain, DemParams, Particle};

/// One side of the box.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub enum WallSide {
    /// x = 0.
    Left,
    /// x = lx.
    Right,
    /// y = 0.
    Bottom,
    /// y = ly.
    Top,
}

impl WallSide {
    pub const ALL: [WallSide; 4] = [
        WallSide::Left,
        WallSide::Right,
        WallSide::Bottom,
        WallSide::Top,
    ];

    /// 0 for the x walls, 1 for the y walls.
    pub fn axis(self) -> usize {
        match self {
            WallSide::Left | WallSide::Right => 0,
            WallSide::Bottom | WallSide::Top => 1,
        }
    }

    /// Unit normal pointing out of the box through this wall.
    pub fn outward_normal(self) -> [f64; 2] {
        match self {
            WallSide::Left => [-1.0, 0.0],
            WallSide::Right => [1.0, 0.0],
            WallSide::Bottom => [0.0, -1.0],
            WallSide::Top => [0.0, 1.0],
        }
    }
}

/// The second body of a contact.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub enum Partner {
    /// Disc j (j > i).
    Disc(usize),
    Wall(WallSide),
    /// The fixed geometry of the distance field (polygons, images, rectangles, circles).
    Rock,
}

/// Identifies a contact: disc i and its partner (a disc with a larger index, or a wall).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ContactKey {
    pub i: usize,
    pub partner: Partner,
}

/// Relative position and motion at a closed contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kinematics {
    /// Unit normal from disc i towards its partner.
    pub normal: [f64; 2],
    /// Overlap δ > 0.
    pub overlap: f64,
    /// Velocity of i's surface point at the contact relative to the partner's:
    /// v_i − v_j + ω_i × (R_i n) + ω_j × (R_j n). Its normal part is dδ/dt.
    pub rel_vel: [f64; 2],
    /// m_i m_j / (m_i + m_j), or the moving disc's mass against a wall or a fixed disc.
    pub m_eff: f64,
    pub radius_i: f64,
    /// 0 for a wall.
    pub radius_j: f64,
}

/// The force of one contact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactForce {
    /// Normal force F_n ≥ 0 (repulsive); on i it acts along −n.
    pub normal: f64,
    /// Tangential force F_t on i (⊥ n); the partner gets −F_t.
    pub tangential: [f64; 2],
    /// Whether the Coulomb limit |F_t| = μ F_n was reached.
    pub sliding: bool,
}

/// A contact resolved during a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    pub key: ContactKey,
    pub normal: [f64; 2],
    pub overlap: f64,
    pub force: ContactForce,
}

/// z component of a × b.
pub fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Length (plain square root: lattice-unit values are far from overflow, and `hypot` is slow).
fn norm(a: [f64; 2]) -> f64 {
    dot(a, a).sqrt()
}

/// Velocity of the surface point at offset R n of a disc turning at ω: ω ẑ × (R n).
fn spin_velocity(omega: f64, radius: f64, n: [f64; 2]) -> [f64; 2] {
    [-omega * radius * n[1], omega * radius * n[0]]
}

/// Velocity and spin of a disc as seen by contacts: a fixed disc is at rest.
fn motion(p: &Particle) -> ([f64; 2], f64) {
    if p.fixed {
        ([0.0; 2], 0.0)
    } else {
        (p.vel, p.omega)
    }
}

/// Kinematics of discs `a` (i) and `b` (j) with centre separation `separation` = x_j − x_i
/// (nearest image), or `None` when they do not touch or both are fixed.
pub fn disc_disc(a: &Particle, b: &Particle, separation: [f64; 2]) -> Option<Kinematics> {
    // Most candidate pairs are apart: reject them before any square root.
    let reach = a.radius + b.radius;
    let d2 = dot(separation, separation);
    if d2 >= reach * reach {
        return None;
    }
    let m_eff = match (a.fixed, b.fixed) {
        (true, true) => return None,
        (false, false) => {
            let (ma, mb) = (a.mass(), b.mass());
            ma * mb / (ma + mb)
        }
        (true, false) => b.mass(),
        (false, true) => a.mass(),
    };
    let d = d2.sqrt();
    let overlap = reach - d;
    if overlap <= 0.0 {
        return None;
    }
    // Coincident centres have no direction; any unit normal separates them.
    let normal = if d > 0.0 {
        [separation[0] / d, separation[1] / d]
    } else {
        [1.0, 0.0]
    };
    let (va, wa) = motion(a);
    let (vb, wb) = motion(b);
    let sa = spin_velocity(wa, a.radius, normal);
    let sb = spin_velocity(wb, b.radius, normal);
    Some(Kinematics {
        normal,
        overlap,
        rel_vel: [va[0] - vb[0] + sa[0] + sb[0], va[1] - vb[1] + sa[1] + sb[1]],
        m_eff,
        radius_i: a.radius,
        radius_j: b.radius,
    })
}

/// Kinematics of moving disc `a` against wall `side` of `domain`, or `None` when apart.
pub fn disc_wall(a: &Particle, side: WallSide, domain: &DemDomain) -> Option<Kinematics> {
    let gap = match side {
        WallSide::Left => a.pos[0],
        WallSide::Right => domain.lx - a.pos[0],
        WallSide::Bottom => a.pos[1],
        WallSide::Top => domain.ly - a.pos[1],
    };
    let overlap = a.radius - gap;
    if overlap <= 0.0 || a.fixed {
        return None;
    }
    let normal = side.outward_normal();
    let s = spin_velocity(a.omega, a.radius, normal);
    Some(Kinematics {
        normal,
        overlap,
        rel_vel: [a.vel[0] + s[0], a.vel[1] + s[1]],
        m_eff: a.mass(),
        radius_i: a.radius,
        radius_j: 0.0,
    })
}

/// Kinematics of moving disc `a` against the fixed geometry of `field` (distance and normal
/// from the field, `wall_sdf`), or `None` when apart. Same law as a disc on a fixed rock.
pub fn disc_field(a: &Particle, field: &super::wall_sdf::DistanceField) -> Option<Kinematics> {
    if a.fixed {
        return None;
    }
    let (d, outward) = field.distance(a.pos)?;
    let overlap = a.radius - d;
    if overlap <= 0.0 {
        return None;
    }
    // n points from the disc into the solid: against the surface's outward normal.
    let normal = [-outward[0], -outward[1]];
    let s = spin_velocity(a.omega, a.radius, normal);
    Some(Kinematics {
        normal,
        overlap,
        rel_vel: [a.vel[0] + s[0], a.vel[1] + s[1]],
        m_eff: a.mass(),
        radius_i: a.radius,
        radius_j: 0.0,
    })
}

/// The force of one contact for one step of length `dt`, updating its tangential spring
/// `xi` (zero for a new contact).
///
/// Normal: F_n = k_n δ + γ_n dδ/dt, γ_n = 2 ζ_n √(k_n m_eff), clamped at ≥ 0 unless
/// `NormalForce::Linear` (the Coulomb limit always uses max(F_n, 0)).
/// Tangential: ξ is turned into the current tangent plane (keeping its length), grows by
/// v_t dt, and F_t = −k_t ξ − γ_t v_t, γ_t = 2 ζ_t √(k_t m_eff). If |F_t| > μ F_n, F_t is
/// scaled down to μ F_n and ξ reset to −F_t / k_t, so the spring never stores more than the
/// limit (no energy pumping on release).
pub fn resolve(params: &DemParams, kin: &Kinematics, xi: &mut [f64; 2], dt: f64) -> ContactForce {
    let n = kin.normal;
    let v_n = dot(kin.rel_vel, n);
    let gamma_n = 2.0 * params.damping_normal * (params.stiffness_normal * kin.m_eff).sqrt();
    let f_linear = params.stiffness_normal * kin.overlap + gamma_n * v_n;
    let f_n = match params.normal_force {
        super::NormalForce::Repulsive => f_linear.max(0.0),
        super::NormalForce::Linear => f_linear,
    };
    let v_t = [kin.rel_vel[0] - v_n * n[0], kin.rel_vel[1] - v_n * n[1]];

    let len = norm(*xi);
    let along = dot(*xi, n);
    let proj = [xi[0] - along * n[0], xi[1] - along * n[1]];
    let plen = norm(proj);
    *xi = if plen > 1e-9 * len {
        [proj[0] * len / plen, proj[1] * len / plen]
    } else {
        [0.0; 2]
    };
    xi[0] += v_t[0] * dt;
    xi[1] += v_t[1] * dt;

    let k_t = params.stiffness_tangential;
    let gamma_t = 2.0 * params.damping_tangential * (k_t * kin.m_eff).sqrt();
    let mut f_t = [
        -k_t * xi[0] - gamma_t * v_t[0],
        -k_t * xi[1] - gamma_t * v_t[1],
    ];
    let limit = params.friction * f_n.max(0.0);
    let mag = norm(f_t);
    let sliding = mag > limit;
    if sliding {
        let s = if mag > 0.0 { limit / mag } else { 0.0 };
        f_t = [f_t[0] * s, f_t[1] * s];
        *xi = if k_t > 0.0 {
            [-f_t[0] / k_t, -f_t[1] / k_t]
        } else {
            [0.0; 2]
        };
    }
    ContactForce {
        normal: f_n,
        tangential: f_t,
        sliding,
    }
}

/// A normal stiffness that keeps the overlap below `max_overlap` both under a static load
/// `static_load` (δ = F/k_n) and in an undamped impact of effective mass `m_eff` at relative
/// normal speed `impact_speed` (½ m_eff v² = ½ k_n δ²): max(F/δ, m_eff (v/δ)²).
pub fn normal_stiffness_for(
    max_overlap: f64,
    m_eff: f64,
    static_load: f64,
    impact_speed: f64,
) -> f64 {
    let by_load = static_load / max_overlap;
    let by_impact = m_eff * (impact_speed / max_overlap).powi(2);
    by_load.max(by_impact)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(friction: f64) -> DemParams {
        DemParams {
            gravity: [0.0; 2],
            substeps: 1,
            stiffness_normal: 1.0,
            stiffness_tangential: 0.5,
            damping_normal: 0.2,
            damping_tangential: 0.2,
            friction,
            fluid_density: 0.0,
            fluid_acceleration: [0.0; 2],
            normal_force: Default::default(),
        }
    }

    #[test]
    fn friction_of_a_disc_sliding_right_on_a_floor_turns_it_clockwise() {
        let domain = DemDomain {
            lx: 100.0,
            ly: 100.0,
            wall_x: false,
            wall_y: true,
        };
        let mut p = Particle::new([50.0, 0.9], 1.0, 1.0);
        p.vel = [0.1, 0.0];
        let kin = disc_wall(&p, WallSide::Bottom, &domain).unwrap();
        assert_eq!(kin.normal, [0.0, -1.0]);
        let mut xi = [0.0; 2];
        let f = resolve(&params(0.5), &kin, &mut xi, 0.1);
        assert!(f.normal > 0.0);
        assert!(f.tangential[0] < 0.0, "friction opposes the slip");
        let torque = kin.radius_i * cross(kin.normal, f.tangential);
        assert!(torque < 0.0, "clockwise, i.e. towards rolling to +x");
        // Rolling without slip (ω = −v/R) leaves no relative velocity at the contact.
        p.omega = -p.vel[0] / p.radius;
        let kin = disc_wall(&p, WallSide::Bottom, &domain).unwrap();
        assert!(kin.rel_vel[0].abs() < 1e-15);
    }

    #[test]
    fn both_discs_of_a_shearing_pair_get_the_same_torque_sign() {
        // i left of j, i moving up: F_t on i points down, on j up; both turn clockwise.
        let mut a = Particle::new([0.0, 0.0], 1.0, 1.0);
        let b = Particle::new([1.9, 0.0], 1.0, 1.0);
        a.vel = [0.0, 0.1];
        let kin = disc_disc(&a, &b, [1.9, 0.0]).unwrap();
        let mut xi = [0.0; 2];
        let f = resolve(&params(0.5), &kin, &mut xi, 0.1);
        assert!(f.tangential[1] < 0.0);
        assert!(kin.radius_i * cross(kin.normal, f.tangential) < 0.0);
        assert!(kin.radius_j * cross(kin.normal, f.tangential) < 0.0);
    }

    #[test]
    fn coulomb_limit_caps_the_force_and_the_spring() {
        let a = Particle {
            vel: [0.0, 1.0],
            ..Particle::new([0.0, 0.0], 1.0, 1.0)
        };
        let b = Particle::new([1.9, 0.0], 1.0, 1.0);
        let kin = disc_disc(&a, &b, [1.9, 0.0]).unwrap();
        let p = params(0.3);
        let mut xi = [0.0; 2];
        for _ in 0..100 {
            let f = resolve(&p, &kin, &mut xi, 0.1);
            let ft = f.tangential[0].hypot(f.tangential[1]);
            assert!(ft <= p.friction * f.normal * (1.0 + 1e-12));
            assert!(p.stiffness_tangential * xi[0].hypot(xi[1]) <= ft * (1.0 + 1e-12));
        }
    }

    #[test]
    fn separating_fast_gives_no_attraction() {
        let a = Particle {
            vel: [-10.0, 0.0],
            ..Particle::new([0.0, 0.0], 1.0, 1.0)
        };
        let b = Particle::new([1.99, 0.0], 1.0, 1.0);
        let kin = disc_disc(&a, &b, [1.99, 0.0]).unwrap();
        let f = resolve(&params(0.3), &kin, &mut [0.0; 2], 0.1);
        assert_eq!(f.normal, 0.0);
        assert_eq!(f.tangential, [0.0, 0.0]);
    }
}
