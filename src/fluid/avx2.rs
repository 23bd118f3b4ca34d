//! The AVX2 kernels: the operators of `cell` and the Bingham yield solve instantiated over
//! [`F8`], 8 × f32 in one register, one cell per lane.
//!
//! - [`bingham_mrt_span`], the Bingham MRT bulk span: for 8 cells at a time it loads the
//!   streamed populations, computes the moments and the yield inputs, solves s_ν and
//!   collides, all in registers. It replaces the three passes per block of
//!   `cpu::collide_span` (yield inputs → lane solve → collision, each over a 256-cell stack
//!   buffer), which LLVM vectorises only as separate loops: fused in scalar generic code it
//!   stayed scalar.
//! - [`collide_covered_lanes`], the partially saturated collision of 8 covered cells.
//!
//! Bitwise the scalar path, because it is the same generic code (`cell`, `bingham::yield_rate`)
//! over a lane type whose operators are one IEEE instruction each; the f32 exp is evaluated in
//! f64 lanes as `lanes::exp_f32` does. Tested bitwise against the scalar instantiation on random
//! cells (`avx2_tests`) and on the shipped Bingham cases (`tests/vector_yield.rs`).
//!
//! Why a lane type of our own: `wide` picks its backend from compile-time target features, so
//! in a baseline x86-64 binary its f32x8 is two SSE halves even inside a runtime-dispatched
//! AVX2 function; `pulp` dispatches at run time through a closure-taking `WithSimd` interface,
//! and closures inside target-feature code were measured to stay out-of-line calls (see
//! `cell`); `multiversion` clones whole functions per target but leaves the lane type to us.
//! [`F8`] is the trait's ten operations on `__m256`.
//!
//! Only compiled for x86-64 and only called where avx2 and fma were detected at run time
//! (`cpu::wide_simd_available`); everything else takes the scalar instantiation.

use super::cell::{
    cell_moments, collide_mrt, collide_partially_saturated, stress_inputs, CoveredInputs, SLOTS,
};
use super::collision::CollisionParams;
use super::rheology::bingham::{yield_rate, BinghamCoefficients};
use crate::lattice::{D, Q};
use crate::real::{Lane, LaneMask};
use std::arch::x86_64::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Cells per vector.
pub const WIDTH: usize = 8;

/// 8 × f32 in one AVX register.
#[derive(Clone, Copy)]
pub struct F8(__m256);

/// The lane mask of [`F8`]: all-ones or all-zeros lanes.
#[derive(Clone, Copy)]
pub struct M8(__m256);

/// 4 × f64, for the exp that the f32 lanes evaluate in f64.
#[derive(Clone, Copy)]
struct D4(__m256d);

// SAFETY (all the `unsafe` blocks of the operators and helpers below): they are AVX / AVX2
// intrinsics on register values, no memory access. They are only inlined into
// `bingham_mrt_span` and `collide_covered_lanes`, which have
// `#[target_feature(enable = "avx2,fma")]` and are only called after avx2 and fma were
// detected on this processor.
macro_rules! binary_op {
    ($ty:ident, $tr:ident, $method:ident, $intr:ident) => {
        impl $tr for $ty {
            type Output = $ty;
            #[inline(always)]
            fn $method(self, o: $ty) -> $ty {
                // SAFETY: see above.
                $ty(unsafe { $intr(self.0, o.0) })
            }
        }
    };
}
binary_op!(F8, Add, add, _mm256_add_ps);
binary_op!(F8, Sub, sub, _mm256_sub_ps);
binary_op!(F8, Mul, mul, _mm256_mul_ps);
binary_op!(F8, Div, div, _mm256_div_ps);
binary_op!(D4, Add, add, _mm256_add_pd);
binary_op!(D4, Sub, sub, _mm256_sub_pd);
binary_op!(D4, Mul, mul, _mm256_mul_pd);

impl Neg for F8 {
    type Output = F8;
    /// Flips the sign bit, as Rust's `-x` does.
    #[inline(always)]
    fn neg(self) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_xor_ps(self.0, _mm256_set1_ps(-0.0)) })
    }
}

impl LaneMask for M8 {
    #[inline(always)]
    fn none() -> M8 {
        // SAFETY: see above.
        M8(unsafe { _mm256_setzero_ps() })
    }
    #[inline(always)]
    fn or(self, o: M8) -> M8 {
        // SAFETY: see above.
        M8(unsafe { _mm256_or_ps(self.0, o.0) })
    }
    #[inline(always)]
    fn all(self) -> bool {
        // SAFETY: see above.
        unsafe { _mm256_movemask_ps(self.0) == 0xff }
    }
}

impl Lane for F8 {
    type Mask = M8;
    #[inline(always)]
    fn lit(x: f64) -> F8 {
        F8::splat(x as f32)
    }
    #[inline(always)]
    fn lane_epsilon() -> F8 {
        F8::splat(f32::EPSILON)
    }
    #[inline(always)]
    fn lane_sqrt(self) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_sqrt_ps(self.0) })
    }
    #[inline(always)]
    fn lane_max(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_max_ps(self.0, o.0) })
    }
    #[inline(always)]
    fn lt_mask(self, o: F8) -> M8 {
        // SAFETY: see above.
        M8(unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn le_mask(self, o: F8) -> M8 {
        // SAFETY: see above.
        M8(unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn gt_mask(self, o: F8) -> M8 {
        // SAFETY: see above.
        M8(unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    fn select(mask: M8, yes: F8, no: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_blendv_ps(no.0, yes.0, mask.0) })
    }
    /// `lanes::exp_f32` on 8 lanes: clamp in f32, evaluate in f64, round once.
    #[inline(always)]
    fn exp_lane(self) -> F8 {
        let x = self.lane_max(F8::splat(-87.3));
        // SAFETY: see above (conversions between register values).
        unsafe {
            let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(x.0));
            let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(x.0));
            let lo = _mm256_cvtpd_ps(exp_d4(D4(lo)).0);
            let hi = _mm256_cvtpd_ps(exp_d4(D4(hi)).0);
            F8(_mm256_set_m128(hi, lo))
        }
    }
}

impl F8 {
    #[inline(always)]
    fn splat(x: f32) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_set1_ps(x) })
    }
    /// Loads 8 floats.
    #[inline(always)]
    fn load(s: &[f32; WIDTH]) -> F8 {
        // SAFETY: `s` holds 8 readable floats; the load is unaligned.
        F8(unsafe { _mm256_loadu_ps(s.as_ptr()) })
    }
    /// Stores 8 floats.
    #[inline(always)]
    fn store(self, d: &mut [f32; WIDTH]) {
        // SAFETY: `d` holds 8 writable floats; the store is unaligned.
        unsafe { _mm256_storeu_ps(d.as_mut_ptr(), self.0) }
    }
}

impl M8 {
    /// A mask from 8 flags.
    #[inline(always)]
    fn from_flags(flags: &[bool; WIDTH]) -> M8 {
        let mut bits = [0.0f32; WIDTH];
        for l in 0..WIDTH {
            bits[l] = f32::from_bits(if flags[l] { u32::MAX } else { 0 });
        }
        M8(F8::load(&bits).0)
    }
}

impl D4 {
    #[inline(always)]
    fn splat(x: f64) -> D4 {
        // SAFETY: see above.
        D4(unsafe { _mm256_set1_pd(x) })
    }
}

/// 1/k! for k = 0..=D, computed as `lanes::exp_f64_degree`'s Horner loop computes them (D! as
/// a product, then divided down), so the constants are the same f64 values.
const fn exp_coefficients<const D: usize>() -> [f64; 10] {
    let mut out = [0.0; 10];
    let mut fact = 1.0;
    let mut k = 1;
    while k <= D {
        fact *= k as f64;
        k += 1;
    }
    out[D] = 1.0 / fact;
    let mut k = D;
    while k > 0 {
        k -= 1;
        fact /= (k + 1) as f64;
        out[k] = 1.0 / fact;
    }
    out
}

/// The degree-9 coefficients of the f32 lanes' exp.
const EXP9: [f64; 10] = exp_coefficients::<9>();

/// `lanes::exp_f64_degree::<9>` on 4 f64 lanes (−708 ≤ x ≤ 0).
#[inline(always)]
fn exp_d4(x: D4) -> D4 {
    const SHIFT: f64 = 6755399441055744.0; // 1.5 · 2^52
    const LN2_HI: f64 = 6.931_457_519_531_25e-1;
    const LN2_LO: f64 = 1.428_606_820_309_417_2e-6;
    let shifted = x * D4::splat(std::f64::consts::LOG2_E) + D4::splat(SHIFT);
    let n = shifted - D4::splat(SHIFT);
    let r = (x - n * D4::splat(LN2_HI)) - n * D4::splat(LN2_LO);
    let mut p = D4::splat(EXP9[9]);
    for k in (0..9).rev() {
        p = p * r + D4::splat(EXP9[k]);
    }
    // SAFETY: see above (integer AVX2 operations on the bits of `shifted`).
    let scale = unsafe {
        let k = _mm256_sub_epi64(
            _mm256_castpd_si256(shifted.0),
            _mm256_set1_epi64x(SHIFT.to_bits() as i64),
        );
        let biased = _mm256_add_epi64(k, _mm256_set1_epi64x(1023));
        D4(_mm256_castsi256_pd(_mm256_slli_epi64::<52>(biased)))
    };
    p * scale
}

/// A vector of D components in every lane.
#[inline(always)]
fn splat_axes(v: &[f32; D]) -> [F8; D] {
    let mut out = [F8::splat(0.0); D];
    for a in 0..D {
        out[a] = F8::splat(v[a]);
    }
    out
}

/// The collision parameters in every lane.
#[inline(always)]
fn splat_params(p: &CollisionParams<f32>) -> CollisionParams<F8> {
    CollisionParams {
        kind: p.kind,
        s_e: F8::splat(p.s_e),
        s_eps: F8::splat(p.s_eps),
        s_q: F8::splat(p.s_q),
        s_nu: F8::splat(p.s_nu),
        accel: splat_axes(&p.accel),
        rho0: F8::splat(p.rho0),
    }
}

/// Collides a Bingham MRT span of at least 8 cells: streamed populations `input[i][k]`,
/// post-collision into `out[i][k]` (not the same memory), each cell's s_ν into `rates[k]`.
/// Returns how many cells it did: all of them, or none for a span shorter than 8 (the
/// caller's, on the generic path).
///
/// # Safety
/// The processor must have AVX2 and FMA (`is_x86_feature_detected!`).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn bingham_mrt_span(
    input: &[&[f32]; Q],
    out: &mut [&mut [f32]; Q],
    rates: &mut [f32],
    p: &CollisionParams<f32>,
    law: &BinghamCoefficients<f32>,
) -> usize {
    let len = rates.len();
    if len < WIDTH {
        return 0;
    }
    let lanes = splat_params(p);
    let law = BinghamCoefficients {
        a: F8::splat(law.a),
        b_times_rho: F8::splat(law.b_times_rho),
        m: F8::splat(law.m),
        lanes: true,
    };
    // The last vector ends at `len` and overlaps the one before: its overlapped cells are
    // computed again from the same inputs into the same outputs (`input` and `out` are
    // different buffers), so nothing is left to the generic tail, which solves a padded lane
    // group and collides per cell (on the single channel's 78-cell rows, 6 cells a row).
    let starts = (0..len - WIDTH)
        .step_by(WIDTH)
        .chain(std::iter::once(len - WIDTH));
    for start in starts {
        let cells = start..start + WIDTH;
        let mut f = [F8::splat(0.0); Q];
        for i in 0..Q {
            f[i] = F8::load(input[i][cells.clone()].try_into().expect("8"));
        }
        let mac = cell_moments(&f, &lanes);
        let (pxx_neq, pxy_neq) = stress_inputs(&f, mac.rho, mac.u, mac.force);
        let (s_nu, _) = yield_rate(mac.inv_rho, pxx_neq, pxy_neq, &law);
        s_nu.store((&mut rates[cells.clone()]).try_into().expect("8"));
        collide_mrt(&mut f, &mac, &lanes, s_nu);
        for i in 0..Q {
            f[i].store((&mut out[i][cells.clone()]).try_into().expect("8"));
        }
    }
    len
}

/// Up to 8 covered cells, one per lane (`cell::CoveredInputs` as plain arrays); lanes beyond
/// the cells are padding (finite values, no slot), whose results the caller drops.
#[derive(Clone, Copy)]
pub struct CoveredGroup {
    pub f: [[f32; WIDTH]; Q],
    pub fluid: [[f32; WIDTH]; Q],
    pub s_nu: [f32; WIDTH],
    pub eps: [[f32; WIDTH]; SLOTS],
    pub present: [[bool; WIDTH]; SLOTS],
    pub full: [bool; WIDTH],
    /// The surface velocity (x, y) of each slot's disc at the cell centre.
    pub us: [[[f32; WIDTH]; D]; SLOTS],
}

impl Default for CoveredGroup {
    fn default() -> Self {
        CoveredGroup {
            f: [[0.0; WIDTH]; Q],
            fluid: [[0.0; WIDTH]; Q],
            s_nu: [1.0; WIDTH],
            eps: [[0.0; WIDTH]; SLOTS],
            present: [[false; WIDTH]; SLOTS],
            full: [false; WIDTH],
            us: [[[0.0; WIDTH]; D]; SLOTS],
        }
    }
}

/// The post-collision populations and the (fx, fy) each slot's disc receives, in f32 as the
/// scalar code computes them before widening (zero for an empty slot).
pub struct CoveredResult {
    pub f: [[f32; WIDTH]; Q],
    pub force: [[[f32; WIDTH]; D]; SLOTS],
}

/// The partially saturated collision of a group of covered cells
/// (`cell::collide_partially_saturated` in lanes).
///
/// # Safety
/// The processor must have AVX2 and FMA (`is_x86_feature_detected!`).
#[target_feature(enable = "avx2,fma")]
pub unsafe fn collide_covered_lanes(g: &CoveredGroup, p: &CollisionParams<f32>) -> CoveredResult {
    let zero = F8::splat(0.0);
    let mut c = CoveredInputs {
        f: [zero; Q],
        fluid: [zero; Q],
        s_nu: F8::load(&g.s_nu),
        eps: [F8::load(&g.eps[0]), F8::load(&g.eps[1])],
        present: [M8::from_flags(&g.present[0]), M8::from_flags(&g.present[1])],
        full: M8::from_flags(&g.full),
        us: [[zero; D]; SLOTS],
    };
    for i in 0..Q {
        c.f[i] = F8::load(&g.f[i]);
        c.fluid[i] = F8::load(&g.fluid[i]);
    }
    for s in 0..SLOTS {
        for a in 0..D {
            c.us[s][a] = F8::load(&g.us[s][a]);
        }
    }
    let (f, force) = collide_partially_saturated(&c, &splat_params(p));
    let mut out = CoveredResult {
        f: [[0.0; WIDTH]; Q],
        force: [[[0.0; WIDTH]; D]; SLOTS],
    };
    for i in 0..Q {
        f[i].store(&mut out.f[i]);
    }
    for s in 0..SLOTS {
        for a in 0..D {
            force[s][a].store(&mut out.force[s][a]);
        }
    }
    out
}
