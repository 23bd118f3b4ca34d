//! The particle guard: the discs' counterpart of the fluid's stability guard
//! (`fluid::macroscopic::find_instability`). A pure function of the disc rows, their radii and
//! the domain, so it runs wherever the fluid guard runs, on either backend. A run stops as
//! unstable on the first disc (by id) with
//! - a NaN or infinite position, velocity, rotation rate, force or torque;
//! - a centre outside the domain (on a walled axis: a disc that crossed its wall by more than
//!   its radius; on a periodic axis positions are wrapped, so only a broken state gets there);
//! - a speed |v| above `mach_limit` · c_s, the limit the fluid is held to, or a rim speed
//!   |ω|·R above it (the covered cells at the rim move at v + ω × r, which the fluid must
//!   follow);
//! - and then, over all contacts, an overlap above half the smaller radius (a disc against a
//!   wall: half its own). The contact laws assume overlaps of ~1 % of R (see the module docs of
//!   `dem`); half a radius means the spring was far too soft or the time step too long.

use super::contact;
use super::neighbours::CellList;
use super::{DemDomain, Particle};

/// Largest overlap accepted, as a fraction of the smaller radius.
pub const MAX_OVERLAP_RATIO: f64 = 0.5;

/// One disc as the guard sees it (lattice units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DiscSample {
    pub pos: [f64; 2],
    pub vel: [f64; 2],
    pub omega: f64,
    /// Hydrodynamic force and torque of the last step.
    pub force: [f64; 2],
    pub torque: f64,
    pub radius: f64,
    pub fixed: bool,
}

/// What is wrong with a disc.
#[derive(Clone, Debug, PartialEq)]
pub enum DiscFault {
    /// `what` (position, velocity, ...) is NaN or infinite.
    NotFinite { what: &'static str },
    /// The centre lies outside [0, lx] × [0, ly].
    OutsideDomain { pos: [f64; 2] },
    /// |v|/c_s above the limit.
    TooFast { mach: f64 },
    /// |ω|·R/c_s above the limit.
    SpinsTooFast { mach: f64 },
    /// Overlap / smaller radius above [`MAX_OVERLAP_RATIO`], with disc `partner` or a wall.
    Overlap { partner: Option<usize>, ratio: f64 },
}

impl std::fmt::Display for DiscFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DiscFault::NotFinite { what } => write!(f, "its {what} is NaN or infinite"),
            DiscFault::OutsideDomain { pos } => write!(
                f,
                "its centre ({}, {}) cells is outside the domain (it crossed a wall)",
                coordinate(pos[0]),
                coordinate(pos[1])
            ),
            DiscFault::TooFast { mach } => {
                write!(
                    f,
                    "its speed is Mach {mach:.3}, above the limit run.max_mach"
                )
            }
            DiscFault::SpinsTooFast { mach } => {
                write!(
                    f,
                    "its rim speed |ω|·R is Mach {mach:.3}, above the limit run.max_mach"
                )
            }
            DiscFault::Overlap { partner, ratio } => {
                let with = partner.map_or("a wall".to_string(), |j| format!("disc {j}"));
                write!(
                    f,
                    "it overlaps {with} by {:.0} % of the smaller radius (more than {:.0} %: the contact is too soft for the impact or the DEM step too long)",
                    100.0 * ratio,
                    100.0 * MAX_OVERLAP_RATIO
                )
            }
        }
    }
}

/// A coordinate for a message: fixed-point when it is of domain size, else in exponent form
/// (a flung disc sits at 1e296).
fn coordinate(x: f64) -> String {
    if x.abs() < 1e6 {
        format!("{x:.3}")
    } else {
        format!("{x:.3e}")
    }
}

/// The disc that failed and why.
#[derive(Clone, Debug, PartialEq)]
pub struct BadDisc {
    pub id: usize,
    pub cause: DiscFault,
}

/// The first failing disc (see the module docs), or None.
pub fn check_discs(discs: &[DiscSample], domain: &DemDomain, mach_limit: f64) -> Option<BadDisc> {
    let cs = (1.0f64 / 3.0).sqrt();
    let bad = |id, cause| Some(BadDisc { id, cause });
    for (id, d) in discs.iter().enumerate() {
        let parts: [(&'static str, &[f64]); 5] = [
            ("position", &d.pos),
            ("velocity", &d.vel),
            ("rotation rate", std::slice::from_ref(&d.omega)),
            ("hydrodynamic force", &d.force),
            ("hydrodynamic torque", std::slice::from_ref(&d.torque)),
        ];
        if let Some((what, _)) = parts.iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())) {
            return bad(id, DiscFault::NotFinite { what });
        }
        if d.fixed {
            continue;
        }
        let inside = |x: f64, l: f64| (0.0..=l).contains(&x);
        if !(inside(d.pos[0], domain.lx) && inside(d.pos[1], domain.ly)) {
            return bad(id, DiscFault::OutsideDomain { pos: d.pos });
        }
        let mach = d.vel[0].hypot(d.vel[1]) / cs;
        if mach > mach_limit {
            return bad(id, DiscFault::TooFast { mach });
        }
        let rim = d.omega.abs() * d.radius / cs;
        if rim > mach_limit {
            return bad(id, DiscFault::SpinsTooFast { mach: rim });
        }
    }
    worst_overlap(discs, domain)
        .filter(|(_, _, ratio)| *ratio > MAX_OVERLAP_RATIO)
        .map(|(id, partner, ratio)| BadDisc {
            id,
            cause: DiscFault::Overlap { partner, ratio },
        })
}

/// (disc, partner disc or None for a wall, overlap / smaller radius) of the deepest contact.
/// Candidate pairs come from the DEM's cell list, so this is O(N).
fn worst_overlap(discs: &[DiscSample], domain: &DemDomain) -> Option<(usize, Option<usize>, f64)> {
    let particles: Vec<Particle> = discs
        .iter()
        .map(|d| {
            let mut p = Particle::new(d.pos, d.radius, 1.0);
            p.fixed = d.fixed;
            p
        })
        .collect();
    let mut grid = CellList::default();
    grid.rebuild(&particles, domain);
    let mut worst: Option<(usize, Option<usize>, f64)> = None;
    let mut offer = |i: usize, j: Option<usize>, ratio: f64| {
        if worst.is_none_or(|w| ratio > w.2) {
            worst = Some((i, j, ratio));
        }
    };
    grid.for_each_pair(&particles, |i, j| {
        let (a, b) = (&particles[i], &particles[j]);
        if let Some(kin) = contact::disc_disc(a, b, domain.separation(a.pos, b.pos)) {
            // The moving disc is the one to name.
            let (i, j) = if a.fixed { (j, i) } else { (i, j) };
            offer(i, Some(j), kin.overlap / a.radius.min(b.radius));
        }
    });
    for (i, p) in particles.iter().enumerate().filter(|(_, p)| !p.fixed) {
        for side in domain.walls() {
            if let Some(kin) = contact::disc_wall(p, side, domain) {
                offer(i, None, kin.overlap / p.radius);
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f64, y: f64, r: f64) -> DiscSample {
        DiscSample {
            pos: [x, y],
            vel: [0.0; 2],
            omega: 0.0,
            force: [0.0; 2],
            torque: 0.0,
            radius: r,
            fixed: false,
        }
    }

    const BOX: DemDomain = DemDomain {
        lx: 100.0,
        ly: 50.0,
        wall_x: true,
        wall_y: false,
    };

    #[test]
    fn healthy_discs_pass() {
        let discs = [
            disc(10.0, 10.0, 4.0),
            disc(18.5, 10.0, 4.0),
            disc(50.0, 0.5, 4.0),
        ];
        assert_eq!(check_discs(&discs, &BOX, 0.5), None);
    }

    #[test]
    fn each_cause_names_its_disc() {
        let mut d = [disc(10.0, 10.0, 4.0), disc(30.0, 10.0, 4.0)];
        d[1].torque = f64::NAN;
        let b = check_discs(&d, &BOX, 0.5).unwrap();
        assert_eq!(b.id, 1);
        assert_eq!(
            b.cause,
            DiscFault::NotFinite {
                what: "hydrodynamic torque"
            }
        );

        let mut d = [disc(10.0, 10.0, 4.0), disc(-0.1, 10.0, 4.0)];
        assert!(matches!(
            check_discs(&d, &BOX, 0.5).unwrap().cause,
            DiscFault::OutsideDomain { .. }
        ));
        d[1].pos[0] = 30.0;
        // 0.3 lattice speed = Mach 0.52 > 0.5.
        d[0].vel = [0.3, 0.0];
        let b = check_discs(&d, &BOX, 0.5).unwrap();
        assert_eq!(b.id, 0);
        assert!(
            matches!(b.cause, DiscFault::TooFast { mach } if (mach - 0.3 * 3f64.sqrt()).abs() < 1e-12)
        );

        // ω = 0.075 at R = 4: rim speed 0.3 = Mach 0.52 > 0.5, while ω = 0.07 (Mach 0.485)
        // passes, at rest as in spin.
        d[0].vel = [0.0; 2];
        d[1].omega = 0.075;
        let b = check_discs(&d, &BOX, 0.5).unwrap();
        assert_eq!(b.id, 1);
        assert!(
            matches!(b.cause, DiscFault::SpinsTooFast { mach } if (mach - 0.3 * 3f64.sqrt()).abs() < 1e-12)
        );
        d[1].omega = -0.07;
        assert_eq!(check_discs(&d, &BOX, 0.5), None);

        // Centres 3 apart with R = 4 and 2: overlap 3 = 1.5 × the smaller radius.
        let d = [disc(10.0, 10.0, 4.0), disc(13.0, 10.0, 2.0)];
        let b = check_discs(&d, &BOX, 0.5).unwrap();
        assert_eq!(b.id, 0);
        assert!(
            matches!(b.cause, DiscFault::Overlap { partner: Some(1), ratio } if (ratio - 1.5).abs() < 1e-12)
        );

        // Across the periodic y boundary (period 50): centres 49 and 3 → 4 apart, R = 4: 4/4.
        let d = [disc(20.0, 49.0, 4.0), disc(20.0, 3.0, 4.0)];
        assert!(
            matches!(check_discs(&d, &BOX, 0.5).unwrap().cause, DiscFault::Overlap { ratio, .. } if (ratio - 1.0).abs() < 1e-12)
        );

        // 2.5 cells into the left wall with R = 4: 0.625 R.
        let d = [disc(1.5, 10.0, 4.0)];
        assert!(
            matches!(check_discs(&d, &BOX, 0.5).unwrap().cause, DiscFault::Overlap { partner: None, ratio } if (ratio - 0.625).abs() < 1e-12)
        );
    }

    #[test]
    fn fixed_rocks_may_touch_and_overlap_each_other() {
        let mut d = [disc(4.0, 10.0, 4.0), disc(9.0, 10.0, 4.0)];
        d[0].fixed = true;
        d[1].fixed = true;
        assert_eq!(check_discs(&d, &BOX, 0.5), None);
    }
}
