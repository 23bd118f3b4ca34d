//! The per-cell operators of the fluid, each written once over a [`Lane`]: the cell moments
//! (ρ, j, u with the Guo half-force, the non-equilibrium stress inputs of the yield solve), the
//! equilibrium, the MRT and BGK collisions (paper Eq 1 with Guo forcing) and the partially
//! saturated collision of a covered cell (paper Eq 7). The scalar solver instantiates them for
//! one cell in f32 or f64 (`collision`, `imb`, `cpu`, `macroscopic`); the AVX2 kernels for 8
//! cells in `avx2::F8` lanes. One function, so the vector kernels are bitwise the scalar path:
//! the same IEEE operations in the same order (no FMA contraction; identity operations such as
//! 0 + x in the moment sums kept, so even the sign of a zero agrees), lane masks where one cell
//! would branch.
//!
//! Populations are stored shifted, f̃_i = f_i − w_i ρ0 (as FluidX3D does): the O(1) rest part
//! is never rounded, so f32 keeps the small deviations that carry the flow. Measured on the
//! shipped Newtonian Poiseuille case: unshifted f32 gave an L2 error of 8.2e-3, f64 3.8e-4.
//! The collision is linear in m − m^eq, so it runs on shifted moments unchanged once m^eq is
//! shifted by the moments of w ρ0, which are ρ0·(1, −2, 1, 0, …, 0).
//!
//! The lattice (Q, D, c_i, w_i, M) comes from `lattice`; only its moment equilibrium and
//! forcing rows (`lattice::equilibrium_moments`, `lattice::forcing_moments`) name moments.
//!
//! No closures here (`array::from_fn`, `map`): these functions are inlined into
//! `#[target_feature(enable = "avx2,fma")]` kernels, and a closure does not inherit the
//! caller's target features, so intrinsics inside it stay out-of-line calls (measured: the
//! covered-cell kernel ran 3× slower than the scalar code so, 40 % of its time in calls to
//! `_mm256_mul_ps`).

use crate::lattice::{
    equilibrium_moments, forcing_moments, moment, C, C_AXES, D, M, M_ROW_NORM2, OPPOSITE, Q, W,
};
use crate::real::Lane;

/// Which collision operator a run uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionKind {
    Mrt,
    Bgk,
}

/// Everything the collision needs, in lattice units and the solver's precision (or its lane
/// type, `avx2::F8`).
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
    pub accel: [T; D],
    /// Reference density ρ0 of the population shift.
    pub rho0: T,
}

/// acc + c·x for an integer table entry c: no multiply for 0 and ±1 (the branches fold away
/// after unrolling, since c is a constant of the table).
#[inline(always)]
fn add_multiple<V: Lane>(acc: V, c: i32, x: V) -> V {
    match c {
        0 => acc,
        1 => acc + x,
        -1 => acc - x,
        c => acc + V::lit(c as f64) * x,
    }
}

/// Σ_i row_i f_i for an integer row, starting from its first non-zero term (no 0 + x), in
/// population order: the momentum and stress sums. The loop unrolls (Q is a constant) and the
/// row is a constant table, so the `Option` and the branches fold away.
#[inline(always)]
fn signed_sum<V: Lane>(row: &[i32; Q], f: &[V; Q]) -> V {
    let mut acc: Option<V> = None;
    for i in 0..Q {
        acc = match (acc, row[i]) {
            (acc, 0) => acc,
            (None, 1) => Some(f[i]),
            (None, -1) => Some(-f[i]),
            (None, c) => Some(V::lit(c as f64) * f[i]),
            (Some(acc), c) => Some(add_multiple(acc, c, f[i])),
        };
    }
    acc.unwrap_or(V::lit(0.0))
}

/// Σ_i f_i, folded from f_0 (as `Sum`, which starts from −0.0, and −0.0 + x = x exactly): the
/// density deviation δρ of shifted populations, the density of plain ones.
#[inline(always)]
pub fn population_sum<V: Lane>(f: &[V; Q]) -> V {
    let mut s = f[0];
    for &fi in &f[1..] {
        s = s + fi;
    }
    s
}

/// The momentum j = Σ_i c_i f_i.
#[inline(always)]
pub fn momentum<V: Lane>(f: &[V; Q]) -> [V; D] {
    let mut j = [V::lit(0.0); D];
    for a in 0..D {
        j[a] = signed_sum(&C_AXES[a], f);
    }
    j
}

/// What every operator reads of a cell's streamed (shifted) populations.
#[derive(Clone, Copy)]
pub struct CellMoments<V> {
    /// δρ = ρ − ρ0.
    pub drho: V,
    pub rho: V,
    pub inv_rho: V,
    /// u = (j + F/2)/ρ, Guo's half-force shift.
    pub u: [V; D],
    /// The body force density F = ρ a.
    pub force: [V; D],
}

/// The moments of one cell (or one lane group) of shifted populations.
#[inline(always)]
pub fn cell_moments<V: Lane>(f: &[V; Q], p: &CollisionParams<V>) -> CellMoments<V> {
    let drho = population_sum(f);
    let rho = p.rho0 + drho;
    let j = momentum(f);
    let half = V::lit(0.5);
    let inv_rho = V::lit(1.0) / rho;
    let mut u = [V::lit(0.0); D];
    let mut force = [V::lit(0.0); D];
    for a in 0..D {
        force[a] = rho * p.accel[a];
        u[a] = (j[a] + half * force[a]) * inv_rho;
    }
    CellMoments {
        drho,
        rho,
        inv_rho,
        u,
        force,
    }
}

/// (p'xx, p'xy): the non-equilibrium second moments with the Guo half-force correction,
/// m − m^eq + ½ M F̄ on the pxx and pxy rows (the same numbers for MRT and BGK), which the
/// yield solve reads (`rheology`).
#[inline(always)]
pub fn stress_inputs<V: Lane>(f: &[V; Q], rho: V, u: [V; D], force: [V; D]) -> (V, V) {
    let ([ux, uy], [fx, fy]) = (u, force);
    let pxx = signed_sum(&M[moment::PXX], f);
    let pxy = signed_sum(&M[moment::PXY], f);
    let pxx_neq = pxx - rho * (ux * ux - uy * uy) + (ux * fx - uy * fy);
    let pxy_neq = pxy - rho * ux * uy + V::lit(0.5) * (ux * fy + uy * fx);
    (pxx_neq, pxy_neq)
}

/// m = M f with the integer table; the branches fold away after unrolling.
#[inline(always)]
pub fn to_moments<V: Lane>(f: &[V; Q]) -> [V; Q] {
    let mut m = [V::lit(0.0); Q];
    for k in 0..Q {
        let mut acc = V::lit(0.0);
        for i in 0..Q {
            acc = add_multiple(acc, M[k][i], f[i]);
        }
        m[k] = acc;
    }
    m
}

/// f = M⁻¹ m = Mᵀ diag(1/|row|²) m.
#[inline(always)]
pub fn from_moments<V: Lane>(m: &[V; Q]) -> [V; Q] {
    let mut scaled = [V::lit(0.0); Q];
    for k in 0..Q {
        scaled[k] = m[k] * V::lit(1.0 / M_ROW_NORM2[k] as f64);
    }
    let mut f = [V::lit(0.0); Q];
    for i in 0..Q {
        let mut acc = V::lit(0.0);
        for k in 0..Q {
            acc = add_multiple(acc, M[k][i], scaled[k]);
        }
        f[i] = acc;
    }
    f
}

/// c_i · v for velocity i.
#[inline(always)]
fn dot_velocity<V: Lane>(i: usize, v: [V; D]) -> V {
    let mut acc = V::lit(C[i][0] as f64) * v[0];
    for a in 1..D {
        acc = acc + V::lit(C[i][a] as f64) * v[a];
    }
    acc
}

/// Shifted second-order equilibrium f_i^eq(ρ, u) − w_i ρ0 = w_i (δρ + ρ(3c·u + 4.5(c·u)² − 1.5u²)).
#[inline(always)]
pub fn equilibrium_shifted<V: Lane>(drho: V, rho: V, u: [V; D]) -> [V; Q] {
    let mut u2 = u[0] * u[0];
    for a in 1..D {
        u2 = u2 + u[a] * u[a];
    }
    let mut feq = [V::lit(0.0); Q];
    for i in 0..Q {
        let cu = dot_velocity(i, u);
        feq[i] = V::lit(W[i])
            * (drho + rho * (V::lit(3.0) * cu + V::lit(4.5) * cu * cu - V::lit(1.5) * u2));
    }
    feq
}

/// Lallemand–Luo MRT with Guo forcing in moment space:
/// m* = m − S(m − m^eq) + (I − S/2) M F̄, for a cell with moments `mac` and shear rate s_ν.
#[inline(always)]
pub fn collide_mrt<V: Lane>(f: &mut [V; Q], mac: &CellMoments<V>, p: &CollisionParams<V>, s_nu: V) {
    let m = to_moments(f);
    let mut j = [V::lit(0.0); D];
    for a in 0..D {
        j[a] = mac.rho * mac.u[a];
    }
    let meq = equilibrium_moments(mac.drho, mac.rho, j);
    let fm = forcing_moments(mac.u, mac.force);
    let (zero, one, half) = (V::lit(0.0), V::lit(1.0), V::lit(0.5));
    // s_j = 1: with the half-force shift in j^eq any value gives j* = j + F.
    let s = [zero, p.s_e, p.s_eps, one, p.s_q, one, p.s_q, s_nu, s_nu];
    let mut post = [zero; Q];
    for k in 0..Q {
        post[k] = m[k] - s[k] * (m[k] - meq[k]) + (one - half * s[k]) * fm[k];
    }
    *f = from_moments(&post);
}

/// BGK with Guo's forcing term: f* = f − s(f − f^eq) + (1 − s/2) F̄.
#[inline(always)]
pub fn collide_bgk<V: Lane>(f: &mut [V; Q], mac: &CellMoments<V>, s: V) {
    let feq = equilibrium_shifted(mac.drho, mac.rho, mac.u);
    let (u, force) = (mac.u, mac.force);
    let three = V::lit(3.0);
    let keep = V::lit(1.0) - V::lit(0.5) * s;
    for i in 0..Q {
        let nine_cu = V::lit(9.0) * dot_velocity(i, u);
        let mut guo = V::lit(0.0);
        for a in 0..D {
            let c = V::lit(C[i][a] as f64);
            let term = (three * (c - u[a]) + nine_cu * c) * force[a];
            guo = if a == 0 { term } else { guo + term };
        }
        let force_i = V::lit(W[i]) * guo;
        f[i] = f[i] - s * (f[i] - feq[i]) + keep * force_i;
    }
}

/// Discs a covered cell can hold (`imb::CoveredCell`): contacts and narrow gaps put two in one.
pub const SLOTS: usize = 2;

/// A covered cell's inputs to the partially saturated collision (one cell per lane).
#[derive(Clone, Copy)]
pub struct CoveredInputs<V: Lane> {
    /// Streamed populations f_i.
    pub f: [V; Q],
    /// The plain collision of the same cell at rate s_ν (unused where `full`).
    pub fluid: [V; Q],
    pub s_nu: V,
    /// ε of each slot.
    pub eps: [V; SLOTS],
    /// Whether each slot holds a disc.
    pub present: [V::Mask; SLOTS],
    /// Wholly inside the disc of slot 0 (`CoveredCell::fully_covered`): B = 1 whatever τ.
    pub full: V::Mask,
    /// Each slot's disc surface velocity u_s = v + ω × r at the cell centre.
    pub us: [[V; D]; SLOTS],
}

/// ΣB over the slots, folded from slot 0.
#[inline(always)]
fn slot_sum<V: Lane>(b: &[V; SLOTS]) -> V {
    let mut sum = b[0];
    for &bs in &b[1..] {
        sum = sum + bs;
    }
    sum
}

/// Noble–Torczynski partially saturated collision (paper Eq 7):
///   f ← f + (1 − ΣB_k)·Ω_fluid + Σ B_k Ω^s_k,
///   Ω^s_{k,i} = f_{−i} − f_i + f^eq_i(ρ, u_s,k) − f^eq_{−i}(ρ, u),
///   B_k = ε_k (τ − ½) / ((1 − ε_k) + (τ − ½)), renormalised where ΣB > 1,
/// and a cell wholly inside one disc takes f + Ω^s with B = 1. Returns the post-collision
/// populations and the force on each slot's disc, B_k (ρ a − Σ_i Ω^s_{k,i} c_i) (zero for an
/// empty slot): the collision forces the cell's fluid with weight 1 − B only, so the shielded
/// share B·ρ·a of its body force goes to the disc, the fluid a disc carries along costs the
/// disc nothing and a uniformly driven mixture accelerates as one.
#[inline(always)]
pub fn collide_partially_saturated<V: Lane>(
    c: &CoveredInputs<V>,
    p: &CollisionParams<V>,
) -> ([V; Q], [[V; D]; SLOTS]) {
    let (zero, one) = (V::lit(0.0), V::lit(1.0));
    let f_pre = &c.f;
    let mac = cell_moments(f_pre, p);
    let feq_fluid = equilibrium_shifted(mac.drho, mac.rho, mac.u);
    let tau_minus_half = one / c.s_nu - V::lit(0.5);
    let mut b = [zero; SLOTS];
    for s in 0..SLOTS {
        let eps = c.eps[s];
        let bs = eps * tau_minus_half / ((one - eps) + tau_minus_half);
        b[s] = V::select(c.present[s], bs, zero);
    }
    let total = slot_sum(&b);
    let over = total.gt_mask(one);
    for bs in &mut b {
        *bs = V::select(over, *bs / total, *bs);
    }
    let keep = one - slot_sum(&b);
    let mut f = [zero; Q];
    for i in 0..Q {
        let blended = f_pre[i] + keep * (c.fluid[i] - f_pre[i]);
        f[i] = V::select(c.full, f_pre[i], blended);
    }
    b[0] = V::select(c.full, one, b[0]);
    let mut force = [[zero; D]; SLOTS];
    for s in 0..SLOTS {
        let feq_solid = equilibrium_shifted(mac.drho, mac.rho, c.us[s]);
        let mut momentum = [zero; D];
        for i in 0..Q {
            let omega_s = f_pre[OPPOSITE[i]] - f_pre[i] + feq_solid[i] - feq_fluid[OPPOSITE[i]];
            let term = b[s] * omega_s;
            f[i] = V::select(c.present[s], f[i] + term, f[i]);
            for a in 0..D {
                momentum[a] = momentum[a] + term * V::lit(C[i][a] as f64);
            }
        }
        for a in 0..D {
            let on_disc = -momentum[a] + b[s] * mac.rho * p.accel[a];
            force[s][a] = V::select(c.present[s], on_disc, zero);
        }
    }
    (f, force)
}
