//! One-cell collision operators (paper Eq 1) with Guo forcing, in lattice units.
//!
//! Populations are stored shifted, f̃_i = f_i − w_i ρ0 (as FluidX3D does): the O(1) rest part
//! is never rounded, so f32 keeps the small deviations that carry the flow. Measured on the
//! shipped Newtonian Poiseuille case: unshifted f32 gave an L2 error of 8.2e-3, f64 3.8e-4.
//! The collision is linear in m − m^eq, so it runs on shifted moments unchanged once m^eq is
//! shifted by the moments of w ρ0, which are ρ0·(1, −2, 1, 0, …, 0).
//!
//! Both operators take the streamed populations of one cell and return them post-collision.
//! The MRT operator works in Lallemand–Luo moment space with the tables of `lattice`; BGK is the
//! single-rate special case written in velocity space because it is cheaper, which is the point
//! of offering it. The GPU shader generator emits exactly this arithmetic.

use super::rheology::ShearLaw;
use crate::lattice::{C, M, M_ROW_NORM2, Q, W};
use crate::real::Real;

/// Which collision operator a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionKind {
    Mrt,
    Bgk,
}

/// Everything the collision needs, in lattice units and the solver's precision.
#[derive(Clone, Copy, Debug)]
pub struct CollisionParams<T> {
    pub kind: CollisionKind,
    /// Relaxation rate of the energy moment e.
    pub s_e: T,
    /// Relaxation rate of the energy-square moment ε.
    pub s_eps: T,
    /// Relaxation rate of the heat-flux moments q.
    pub s_q: T,
    /// Shear relaxation rate of the plastic viscosity, 1/(3ν_p + 1/2): the rate of a Newtonian
    /// fluid (a shear-dependent rheology solves its own per cell).
    pub s_nu: T,
    /// Body acceleration on the fluid; the force density is ρ·a.
    pub accel: [T; 2],
    /// Reference density ρ0 of the population shift.
    pub rho0: T,
}

/// Density deviation, density and velocity (with the Guo half-force shift) of a cell's shifted
/// populations, and the force density.
#[inline(always)]
fn macroscopic<T: Real>(f: &[T; Q], accel: [T; 2], rho0: T) -> (T, T, T, T, T, T) {
    let drho = f.iter().copied().sum::<T>();
    let rho = rho0 + drho;
    let jx = f[1] - f[3] + f[5] - f[6] - f[7] + f[8];
    let jy = f[2] - f[4] + f[5] + f[6] - f[7] - f[8];
    let fx = rho * accel[0];
    let fy = rho * accel[1];
    let half = T::lit(0.5);
    let inv_rho = T::one() / rho;
    (
        drho,
        rho,
        (jx + half * fx) * inv_rho,
        (jy + half * fy) * inv_rho,
        fx,
        fy,
    )
}

/// acc + c·x for an integer entry c of M: no multiply for 0 and ±1 (the branches fold away
/// after unrolling, since c is a constant of the table).
#[inline(always)]
fn add_multiple<T: Real>(acc: T, c: i32, x: T) -> T {
    match c {
        0 => acc,
        1 => acc + x,
        -1 => acc - x,
        c => acc + T::lit(c as f64) * x,
    }
}

/// m = M f with the integer table; the branches fold away after unrolling.
#[inline(always)]
pub fn to_moments<T: Real>(f: &[T; Q]) -> [T; Q] {
    let mut m = [T::zero(); Q];
    for k in 0..Q {
        let mut acc = T::zero();
        for i in 0..Q {
            acc = add_multiple(acc, M[k][i], f[i]);
        }
        m[k] = acc;
    }
    m
}

/// f = M⁻¹ m = Mᵀ diag(1/|row|²) m.
#[inline(always)]
pub fn from_moments<T: Real>(m: &[T; Q]) -> [T; Q] {
    let mut scaled = [T::zero(); Q];
    for k in 0..Q {
        scaled[k] = m[k] * T::lit(1.0 / M_ROW_NORM2[k] as f64);
    }
    let mut f = [T::zero(); Q];
    for i in 0..Q {
        let mut acc = T::zero();
        for k in 0..Q {
            acc = add_multiple(acc, M[k][i], scaled[k]);
        }
        f[i] = acc;
    }
    f
}

/// Shifted second-order equilibrium f_i^eq(ρ, u) − w_i ρ0 = w_i (δρ + ρ(3c·u + 4.5(c·u)² − 1.5u²)).
#[inline(always)]
pub fn equilibrium_shifted<T: Real>(drho: T, rho: T, ux: T, uy: T) -> [T; Q] {
    let u2 = ux * ux + uy * uy;
    let mut feq = [T::zero(); Q];
    for i in 0..Q {
        let cu = T::lit(C[i][0] as f64) * ux + T::lit(C[i][1] as f64) * uy;
        feq[i] = T::lit(W[i])
            * (drho + rho * (T::lit(3.0) * cu + T::lit(4.5) * cu * cu - T::lit(1.5) * u2));
    }
    feq
}

/// Unshifted equilibrium f_i^eq(ρ, u), for tests and diagnostics.
pub fn equilibrium<T: Real>(rho: T, ux: T, uy: T) -> [T; Q] {
    equilibrium_shifted(rho, rho, ux, uy)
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

/// (δρ, ρ, ux, uy) of a cell's shifted populations, u with the Guo half-force shift.
#[inline(always)]
pub fn cell_velocity<T: Real>(f: &[T; Q], p: &CollisionParams<T>) -> (T, T, T, T) {
    let (drho, rho, ux, uy, _, _) = macroscopic(f, p.accel, p.rho0);
    (drho, rho, ux, uy)
}

/// (ρ, p'xx, p'xy): what the yield solve needs. The non-equilibrium second moments with the
/// Guo half-force correction, m − m^eq + ½ M F̄ on the pxx and pxy rows (the same numbers
/// for MRT and BGK), so the rheology's rate can be solved apart from the collision.
#[inline(always)]
pub fn shear_inputs<T: Real>(f: &[T; Q], p: &CollisionParams<T>) -> (T, T, T) {
    let (_, rho, ux, uy, fx, fy) = macroscopic(f, p.accel, p.rho0);
    let pxx = f[1] - f[2] + f[3] - f[4];
    let pxy = f[5] - f[6] + f[7] - f[8];
    let pxx_neq = pxx - rho * (ux * ux - uy * uy) + (ux * fx - uy * fy);
    let pxy_neq = pxy - rho * ux * uy + T::lit(0.5) * (ux * fy + uy * fx);
    (rho, pxx_neq, pxy_neq)
}

/// Lallemand–Luo MRT with Guo forcing in moment space:
/// m* = m − S(m − m^eq) + (I − S/2) M F̄.
#[inline(always)]
pub fn collide_mrt<T: Real>(f: &mut [T; Q], p: &CollisionParams<T>, s_nu: T) {
    let (drho, rho, ux, uy, fx, fy) = macroscopic(f, p.accel, p.rho0);
    let m = to_moments(f);
    let (jx, jy) = (rho * ux, rho * uy);
    let three = T::lit(3.0);
    let j2_over_rho = (jx * jx + jy * jy) / rho;
    let meq = [
        drho,
        -T::lit(2.0) * drho + three * j2_over_rho,
        drho - three * j2_over_rho,
        jx,
        -jx,
        jy,
        -jy,
        (jx * jx - jy * jy) / rho,
        jx * jy / rho,
    ];
    let uf = ux * fx + uy * fy;
    let six = T::lit(6.0);
    let two = T::lit(2.0);
    let fm = [
        T::zero(),
        six * uf,
        -six * uf,
        fx,
        -fx,
        fy,
        -fy,
        two * (ux * fx - uy * fy),
        ux * fy + uy * fx,
    ];
    let half = T::lit(0.5);
    // s_j = 1: with the half-force shift in j^eq any value gives j* = j + F.
    let s = [
        T::zero(),
        p.s_e,
        p.s_eps,
        T::one(),
        p.s_q,
        T::one(),
        p.s_q,
        s_nu,
        s_nu,
    ];
    let mut post = [T::zero(); Q];
    for k in 0..Q {
        post[k] = m[k] - s[k] * (m[k] - meq[k]) + (T::one() - half * s[k]) * fm[k];
    }
    *f = from_moments(&post);
}

/// BGK with Guo's forcing term: f* = f − s(f − f^eq) + (1 − s/2) F̄.
#[inline(always)]
pub fn collide_bgk<T: Real>(f: &mut [T; Q], p: &CollisionParams<T>, s: T) {
    let (drho, rho, ux, uy, fx, fy) = macroscopic(f, p.accel, p.rho0);
    let feq = equilibrium_shifted(drho, rho, ux, uy);
    let three = T::lit(3.0);
    let keep = T::one() - T::lit(0.5) * s;
    for i in 0..Q {
        let (cx, cy) = (T::lit(C[i][0] as f64), T::lit(C[i][1] as f64));
        let cu = cx * ux + cy * uy;
        let nine_cu = T::lit(9.0) * cu;
        let force = T::lit(W[i])
            * ((three * (cx - ux) + nine_cu * cx) * fx + (three * (cy - uy) + nine_cu * cy) * fy);
        f[i] = f[i] - s * (f[i] - feq[i]) + keep * force;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::rheology::bingham::BinghamCoefficients;
    use crate::fluid::rheology::newtonian::NewtonianRate;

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
        let j2 = (jx * jx + jy * jy) / rho;
        let expect = [
            rho,
            -2.0 * rho + 3.0 * j2,
            rho - 3.0 * j2,
            jx,
            -jx,
            jy,
            -jy,
            (jx * jx - jy * jy) / rho,
            jx * jy / rho,
        ];
        for k in 0..Q {
            assert!((m[k] - expect[k]).abs() < 1e-15, "moment {k}");
        }
    }
}
