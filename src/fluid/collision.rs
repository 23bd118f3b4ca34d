//! One-cell collision (paper Eq 1) with Guo forcing, in lattice units, in the solver's
//! precision: the parameters, the operator choice and the law's shear rate around the
//! operators of `cell` (written once over a lane type, shared with the AVX2 kernels).
//!
//! The MRT operator works in Lallemand–Luo moment space with the tables of `lattice`; BGK is the
//! single-rate special case written in velocity space because it is cheaper, which is the point
//! of offering it. The GPU shader generator emits exactly this arithmetic.

use super::cell::{self, cell_moments, stress_inputs};
use super::rheology::ShearLaw;
use crate::lattice::Q;
use crate::real::Real;

pub use super::cell::{from_moments, to_moments, CollisionKind, CollisionParams};

/// Unshifted equilibrium f_i^eq(ρ, u), for tests and diagnostics.
pub fn equilibrium<T: Real>(rho: T, ux: T, uy: T) -> [T; Q] {
    cell::equilibrium_shifted(rho, rho, [ux, uy])
}

/// Collides one cell in place; dispatches on the operator. The rheology `R` is a type, so
/// the Newtonian path (`SHEAR_DEPENDENT = false`) carries no viscosity solve at all.
#[inline(always)]
pub fn collide<T: Real, R: ShearLaw<T>>(f: &mut [T; Q], p: &CollisionParams<T>, law: &R) {
    let s_nu = cell_rate(f, p, law);
    collide_with_rate(f, p, s_nu);
}

/// The shear relaxation rate of a cell under law `R` (p.s_nu for a Newtonian fluid).
#[inline(always)]
pub fn cell_rate<T: Real, R: ShearLaw<T>>(f: &[T; Q], p: &CollisionParams<T>, law: &R) -> T {
    if R::SHEAR_DEPENDENT {
        let (rho, pxx, pxy) = shear_inputs(f, p);
        law.relaxation_rate(rho, pxx, pxy).0
    } else {
        p.s_nu
    }
}

/// Collides one cell with a given shear relaxation rate s_ν.
#[inline(always)]
pub fn collide_with_rate<T: Real>(f: &mut [T; Q], p: &CollisionParams<T>, s_nu: T) {
    match p.kind {
        CollisionKind::Mrt => collide_mrt(f, p, s_nu),
        CollisionKind::Bgk => collide_bgk(f, p, s_nu),
    }
}

/// (ρ, p'xx, p'xy): what the yield solve needs (`cell::stress_inputs`), so the rheology's
/// rate can be solved apart from the collision.
#[inline(always)]
pub fn shear_inputs<T: Real>(f: &[T; Q], p: &CollisionParams<T>) -> (T, T, T) {
    let mac = cell_moments(f, p);
    let (pxx, pxy) = stress_inputs(f, mac.rho, mac.u, mac.force);
    (mac.rho, pxx, pxy)
}

/// Lallemand–Luo MRT with Guo forcing (`cell::collide_mrt`).
#[inline(always)]
pub fn collide_mrt<T: Real>(f: &mut [T; Q], p: &CollisionParams<T>, s_nu: T) {
    let mac = cell_moments(f, p);
    cell::collide_mrt(f, &mac, p, s_nu);
}

/// BGK with Guo's forcing term (`cell::collide_bgk`).
#[inline(always)]
pub fn collide_bgk<T: Real>(f: &mut [T; Q], p: &CollisionParams<T>, s: T) {
    let mac = cell_moments(f, p);
    cell::collide_bgk(f, &mac, s);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::rheology::bingham::BinghamCoefficients;
    use crate::fluid::rheology::newtonian::NewtonianRate;
    use crate::lattice::W;

    fn bingham_law() -> BinghamCoefficients<f64> {
        BinghamCoefficients::new(0.1, 1e-4, 1e3)
    }

    fn params(kind: CollisionKind) -> CollisionParams<f64> {
        CollisionParams {
            kind,
            s_e: 1.1,
            s_eps: 1.0,
            s_q: 1.2,
            s_nu: 1.25,
            accel: [1e-4, -2e-4],
            // ρ0 = 0: the populations below are plain (unshifted) ones.
            rho0: 0.0,
        }
    }

    /// Mass is conserved and momentum changes by exactly the body force, for every operator.
    #[test]
    fn collision_conserves_mass_and_adds_force() {
        let f0: [f64; Q] = [0.44, 0.11, 0.12, 0.10, 0.115, 0.028, 0.026, 0.027, 0.029];
        for kind in [CollisionKind::Mrt, CollisionKind::Bgk] {
            for bingham in [false, true] {
                let p = params(kind);
                let mut f = f0;
                if bingham {
                    collide(&mut f, &p, &bingham_law());
                } else {
                    collide(&mut f, &p, &NewtonianRate { s_nu: p.s_nu });
                }
                let m0 = to_moments(&f0);
                let m1 = to_moments(&f);
                assert!((m1[0] - m0[0]).abs() < 1e-15);
                assert!((m1[3] - m0[3] - m0[0] * p.accel[0]).abs() < 1e-15);
                assert!((m1[5] - m0[5] - m0[0] * p.accel[1]).abs() < 1e-15);
            }
        }
    }

    /// MRT with every rate equal to s is BGK.
    #[test]
    fn mrt_with_equal_rates_is_bgk() {
        let f0: [f64; Q] = [0.44, 0.11, 0.12, 0.10, 0.115, 0.028, 0.026, 0.027, 0.029];
        let mut p = params(CollisionKind::Mrt);
        p.s_e = p.s_nu;
        p.s_eps = p.s_nu;
        p.s_q = p.s_nu;
        let mut a = f0;
        collide_mrt(&mut a, &p, p.s_nu);
        let mut b = f0;
        collide_bgk(&mut b, &p, p.s_nu);
        for i in 0..Q {
            assert!((a[i] - b[i]).abs() < 1e-15, "{i}: {} vs {}", a[i], b[i]);
        }
    }

    /// Colliding shifted populations gives the shifted result of colliding plain ones.
    #[test]
    fn shifted_storage_is_the_same_collision() {
        let f0: [f64; Q] = [0.44, 0.11, 0.12, 0.10, 0.115, 0.028, 0.026, 0.027, 0.029];
        for kind in [CollisionKind::Mrt, CollisionKind::Bgk] {
            let plain_p = params(kind);
            let mut plain = f0;
            collide(&mut plain, &plain_p, &bingham_law());
            let shifted_p = CollisionParams {
                rho0: 1.0,
                ..plain_p
            };
            let mut shifted: [f64; Q] = std::array::from_fn(|i| f0[i] - W[i]);
            collide(&mut shifted, &shifted_p, &bingham_law());
            for i in 0..Q {
                assert!((shifted[i] + W[i] - plain[i]).abs() < 1e-15, "{kind:?} {i}");
            }
        }
    }

    #[test]
    fn equilibrium_moments_match_lallemand_luo() {
        let (rho, ux, uy) = (1.02f64, 0.05, -0.03);
        let m = to_moments(&equilibrium(rho, ux, uy));
        let (jx, jy) = (rho * ux, rho * uy);
        // M f^eq summed in velocity space against the moment-space form of the descriptor.
        let expect = crate::lattice::equilibrium_moments(rho, rho, [jx, jy]);
        for k in 0..Q {
            assert!((m[k] - expect[k]).abs() < 1e-15, "moment {k}");
        }
    }
}
