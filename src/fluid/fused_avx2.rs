//! The fused 8-wide f32 kernel of the Bingham MRT bulk span: for 8 cells at a time it loads
//! the streamed populations, computes the moments and the yield inputs, solves s_ν in lanes
//! and collides, all in AVX2 registers, then stores the 8 post-collision cells and their rates.
//! It replaces the three passes per block of `cpu::collide_span` (yield inputs → lane solve →
//! collision, each over a 256-cell stack buffer), which LLVM vectorises only as separate loops:
//! fused in generic code it stayed scalar (README, "tried and not taken").
//!
//! Bitwise the generic path. Every expression below is the one of `collision::shear_inputs`,
//! `rheology::stress_amplitude`, `bingham::relaxation_rates_lanes`, `lanes::exp_f32` and
//! `collision::collide_mrt`, operation for operation and in the same order: the kernels use no
//! FMA contraction (Rust does not contract `a * b + c`), IEEE division and square root are
//! correctly rounded in both, and the f32 exp is evaluated in f64 lanes as `lanes::exp_f32`
//! does. Identity operations the generic code keeps (0 + x in the moment sums, 0·x on the
//! conserved moment) are kept too, so even the sign of a zero is the same. Tested bitwise
//! against the generic span on random cells (`tests` below) and on the shipped Bingham cases
//! (`tests/vector_yield.rs`, the fused kernel against the scalar solve).
//!
//! Only compiled for x86-64 and only called where avx2 and fma were detected at run time
//! (`cpu::wide_simd_available`); everything else takes the generic code.

use super::collision::CollisionParams;
use super::rheology::bingham::{
    BinghamCoefficients, NEWTON_MAX_ITERATIONS, NEWTON_TOLERANCE_EPS, SERIES_THRESHOLD,
};
use crate::lattice::{M, M_ROW_NORM2, Q};
use std::arch::x86_64::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Cells per vector.
pub const WIDTH: usize = 8;

/// 8 × f32 in one AVX register. The operators are plain IEEE operations, one instruction each.
#[derive(Clone, Copy)]
pub(super) struct F8(__m256);

/// 4 × f64, for the exp that the f32 lanes evaluate in f64.
#[derive(Clone, Copy)]
struct D4(__m256d);

// No closures in these kernels (`array::from_fn`, `map`): a closure does not inherit the
// caller's target features, so the intrinsics inside it stay out-of-line calls (measured: the
// covered-cell kernel ran 3× slower than the scalar code so, 40 % of its time in calls to
// `_mm256_mul_ps`).
//
// SAFETY (all the `unsafe` blocks of the operators and helpers below): they are AVX / AVX2
// intrinsics on register values, no memory access. These functions are only inlined into
// `bingham_mrt_span` and `covered_avx2::collide_covered_lanes`, which have `#[target_feature(enable = "avx2,fma")]` and is only called
// after avx2 and fma were detected on this processor.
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

impl F8 {
    #[inline(always)]
    pub(super) fn splat(x: f32) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_set1_ps(x) })
    }
    #[inline(always)]
    pub(super) fn sqrt(self) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_sqrt_ps(self.0) })
    }
    /// Lane-wise max of two non-NaN vectors (`f32::max`).
    #[inline(always)]
    pub(super) fn max(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_max_ps(self.0, o.0) })
    }
    /// All-ones lanes where self < o (false for NaN, as `<`).
    #[inline(always)]
    pub(super) fn lt(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_cmp_ps::<_CMP_LT_OQ>(self.0, o.0) })
    }
    /// All-ones lanes where self <= o (false for NaN, as `<=`).
    #[inline(always)]
    pub(super) fn le(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_cmp_ps::<_CMP_LE_OQ>(self.0, o.0) })
    }
    #[inline(always)]
    pub(super) fn or(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_or_ps(self.0, o.0) })
    }
    /// `if mask { yes } else { no }` per lane (mask lanes all ones or all zeros).
    #[inline(always)]
    pub(super) fn select(mask: F8, yes: F8, no: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_blendv_ps(no.0, yes.0, mask.0) })
    }
    /// All-ones lanes where self > o (false for NaN, as `>`).
    #[inline(always)]
    pub(super) fn gt(self, o: F8) -> F8 {
        // SAFETY: see above.
        F8(unsafe { _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, o.0) })
    }
    /// A mask from 8 flags.
    #[inline(always)]
    pub(super) fn mask(flags: &[bool; WIDTH]) -> F8 {
        let mut bits = [0.0f32; WIDTH];
        for l in 0..WIDTH {
            bits[l] = f32::from_bits(if flags[l] { u32::MAX } else { 0 });
        }
        F8::load(&bits)
    }
    /// Whether every lane of a mask is set.
    #[inline(always)]
    fn all(self) -> bool {
        // SAFETY: see above.
        unsafe { _mm256_movemask_ps(self.0) == 0xff }
    }
    /// Loads 8 floats.
    #[inline(always)]
    pub(super) fn load(s: &[f32; WIDTH]) -> F8 {
        // SAFETY: `s` holds 8 readable floats; the load is unaligned.
        F8(unsafe { _mm256_loadu_ps(s.as_ptr()) })
    }
    /// Stores 8 floats.
    #[inline(always)]
    pub(super) fn store(self, d: &mut [f32; WIDTH]) {
        // SAFETY: `d` holds 8 writable floats; the store is unaligned.
        unsafe { _mm256_storeu_ps(d.as_mut_ptr(), self.0) }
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

/// `lanes::exp_f32` on 8 lanes: clamp in f32, evaluate in f64, round once.
#[inline(always)]
fn exp_f8(x: F8) -> F8 {
    let x = x.max(F8::splat(-87.3));
    // SAFETY: see above (conversions between register values).
    unsafe {
        let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(x.0));
        let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(x.0));
        let lo = _mm256_cvtpd_ps(exp_d4(D4(lo)).0);
        let hi = _mm256_cvtpd_ps(exp_d4(D4(hi)).0);
        F8(_mm256_set_m128(hi, lo))
    }
}

/// `bingham::one_minus_exp_with`: 1 − e^{−z} given e^{−z}, by its series below the threshold.
#[inline(always)]
fn one_minus_exp_with(z: F8, e: F8) -> F8 {
    let one = F8::splat(1.0);
    let series = z
        * (one
            - z * (F8::splat(0.5)
                - z * (F8::splat((1.0f64 / 6.0) as f32) - z * F8::splat((1.0f64 / 24.0) as f32))));
    F8::select(z.lt(F8::splat(SERIES_THRESHOLD as f32)), series, one - e)
}

/// `bingham::one_minus_exp_over_z` (its own exp, as `rate_at_root` calls it).
#[inline(always)]
fn one_minus_exp_over_z(z: F8) -> F8 {
    let one = F8::splat(1.0);
    let e = exp_f8(-z);
    let series = one
        - z * (F8::splat(0.5)
            - z * (F8::splat((1.0f64 / 6.0) as f32) - z * F8::splat((1.0f64 / 24.0) as f32)));
    F8::select(
        z.lt(F8::splat(SERIES_THRESHOLD as f32)),
        series,
        (one - e) / z,
    )
}

/// `bingham::relaxation_rates_lanes` on one vector: s_ν from ρ, 1/ρ, p'xx, p'xy. The 1/ρ of
/// `stress_amplitude` is the same division as the macroscopic one, so it is passed in.
#[inline(always)]
fn yield_rates(rho_inv: F8, pxx_neq: F8, pxy_neq: F8, k: &BinghamCoefficients<f32>) -> F8 {
    let a = F8::splat(k.a);
    let amp =
        F8::splat(3.0) * rho_inv * (F8::splat(0.25) * pxx_neq * pxx_neq + pxy_neq * pxy_neq).sqrt();
    let b = F8::splat(k.b_times_rho) * rho_inv;
    let c = F8::splat(k.m) * amp;
    let mut z = (c / (a + b)).max((c - b) / a);
    let tol = F8::splat(NEWTON_TOLERANCE_EPS as f32) * F8::splat(f32::EPSILON);
    let mut done = F8::splat(0.0);
    for _ in 0..NEWTON_MAX_ITERATIONS {
        // bingham::newton_step and newton_done.
        let e = exp_f8(-z);
        let phi = a * z + b * one_minus_exp_with(z, e) - c;
        let step = phi / (a + b * e);
        let next = z - step;
        z = F8::select(done, z, next);
        done = done.or((-step).le(tol * next));
        if done.all() {
            break;
        }
    }
    F8::splat(1.0) / (a + b * one_minus_exp_over_z(z))
}

/// acc + c·x for an entry c of M (`collision::add_multiple`).
#[inline(always)]
fn add_multiple(acc: F8, c: i32, x: F8) -> F8 {
    match c {
        0 => acc,
        1 => acc + x,
        -1 => acc - x,
        c => acc + F8::splat(c as f32) * x,
    }
}

/// The relaxation rates and forcing of the MRT collision that do not depend on the cell.
pub(super) struct MrtConstants {
    pub(super) s_e: F8,
    pub(super) s_eps: F8,
    pub(super) s_q: F8,
    pub(super) accel: [F8; 2],
    pub(super) rho0: F8,
}

impl MrtConstants {
    #[inline(always)]
    pub(super) fn new(p: &CollisionParams<f32>) -> Self {
        MrtConstants {
            s_e: F8::splat(p.s_e),
            s_eps: F8::splat(p.s_eps),
            s_q: F8::splat(p.s_q),
            accel: [F8::splat(p.accel[0]), F8::splat(p.accel[1])],
            rho0: F8::splat(p.rho0),
        }
    }
}

/// `collision::collide_mrt` of 8 cells with their macroscopic values and rate s_ν.
#[inline(always)]
fn collide_mrt(f: &mut [F8; Q], mac: &Macroscopic, s_nu: F8, p: &MrtConstants) {
    let zero = F8::splat(0.0);
    let one = F8::splat(1.0);
    let mut m = [zero; Q];
    for k in 0..Q {
        let mut acc = zero;
        for i in 0..Q {
            acc = add_multiple(acc, M[k][i], f[i]);
        }
        m[k] = acc;
    }
    let Macroscopic {
        drho,
        rho,
        ux,
        uy,
        fx,
        fy,
        ..
    } = *mac;
    let (jx, jy) = (rho * ux, rho * uy);
    let three = F8::splat(3.0);
    let j2_over_rho = (jx * jx + jy * jy) / rho;
    let meq = [
        drho,
        -F8::splat(2.0) * drho + three * j2_over_rho,
        drho - three * j2_over_rho,
        jx,
        -jx,
        jy,
        -jy,
        (jx * jx - jy * jy) / rho,
        jx * jy / rho,
    ];
    let uf = ux * fx + uy * fy;
    let six = F8::splat(6.0);
    let two = F8::splat(2.0);
    let fm = [
        zero,
        six * uf,
        -six * uf,
        fx,
        -fx,
        fy,
        -fy,
        two * (ux * fx - uy * fy),
        ux * fy + uy * fx,
    ];
    let half = F8::splat(0.5);
    let s = [zero, p.s_e, p.s_eps, one, p.s_q, one, p.s_q, s_nu, s_nu];
    let mut post = [zero; Q];
    for k in 0..Q {
        post[k] = m[k] - s[k] * (m[k] - meq[k]) + (one - half * s[k]) * fm[k];
    }
    // collision::from_moments.
    let mut scaled = [zero; Q];
    for k in 0..Q {
        scaled[k] = post[k] * F8::splat((1.0 / M_ROW_NORM2[k] as f64) as f32);
    }
    for i in 0..Q {
        let mut acc = zero;
        for k in 0..Q {
            acc = add_multiple(acc, M[k][i], scaled[k]);
        }
        f[i] = acc;
    }
}

/// `collision::macroscopic` of 8 cells, with the yield inputs of `collision::shear_inputs`.
#[derive(Clone, Copy)]
pub(super) struct Macroscopic {
    pub(super) drho: F8,
    pub(super) rho: F8,
    pub(super) inv_rho: F8,
    pub(super) ux: F8,
    pub(super) uy: F8,
    pub(super) fx: F8,
    pub(super) fy: F8,
}

#[inline(always)]
pub(super) fn macroscopic(f: &[F8; Q], p: &MrtConstants) -> Macroscopic {
    // `Sum` folds from −0.0, and −0.0 + x = x exactly.
    let mut drho = f[0];
    for &fi in &f[1..] {
        drho = drho + fi;
    }
    let rho = p.rho0 + drho;
    let jx = f[1] - f[3] + f[5] - f[6] - f[7] + f[8];
    let jy = f[2] - f[4] + f[5] + f[6] - f[7] - f[8];
    let fx = rho * p.accel[0];
    let fy = rho * p.accel[1];
    let half = F8::splat(0.5);
    let inv_rho = F8::splat(1.0) / rho;
    Macroscopic {
        drho,
        rho,
        inv_rho,
        ux: (jx + half * fx) * inv_rho,
        uy: (jy + half * fy) * inv_rho,
        fx,
        fy,
    }
}

/// (p'xx, p'xy) of `collision::shear_inputs`.
#[inline(always)]
fn shear_moments(f: &[F8; Q], mac: &Macroscopic) -> (F8, F8) {
    let Macroscopic {
        rho,
        ux,
        uy,
        fx,
        fy,
        ..
    } = *mac;
    let pxx = f[1] - f[2] + f[3] - f[4];
    let pxy = f[5] - f[6] + f[7] - f[8];
    let pxx_neq = pxx - rho * (ux * ux - uy * uy) + (ux * fx - uy * fy);
    let pxy_neq = pxy - rho * ux * uy + F8::splat(0.5) * (ux * fy + uy * fx);
    (pxx_neq, pxy_neq)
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
    let consts = MrtConstants::new(p);
    if len < WIDTH {
        return 0;
    }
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
        let mac = macroscopic(&f, &consts);
        let (pxx_neq, pxy_neq) = shear_moments(&f, &mac);
        let s_nu = yield_rates(mac.inv_rho, pxx_neq, pxy_neq, law);
        s_nu.store((&mut rates[cells.clone()]).try_into().expect("8"));
        collide_mrt(&mut f, &mac, s_nu, &consts);
        for i in 0..Q {
            f[i].store((&mut out[i][cells.clone()]).try_into().expect("8"));
        }
    }
    len
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::avx2_tests::{avx2_fma_available, xorshift};
    use crate::fluid::collision::{collide_with_rate, shear_inputs, CollisionKind};
    use crate::fluid::rheology::ShearLaw;

    /// The fused kernel equals the generic per-cell path (shear inputs → scalar yield solve →
    /// MRT collision) bit for bit, populations and rates, on random cells from the plug to far
    /// beyond the yield stress, for the shipped cases' Bingham parameters.
    #[test]
    fn fused_kernel_is_bitwise_the_generic_path() {
        if !avx2_fma_available() {
            return;
        }
        let mut uniform = xorshift(0x9e37_79b9_7f4a_7c15u64);
        let mut cells_checked = 0;
        for (nu_p, tau0, m) in [(0.1, 8e-5, 1e5), (0.4, 2e-6, 1e8), (0.1, 8e-6, 1e5)] {
            let law = BinghamCoefficients::<f32>::new(nu_p, tau0, m);
            let p = CollisionParams::<f32> {
                kind: CollisionKind::Mrt,
                s_e: 1.19,
                s_eps: 1.4,
                s_q: 1.2,
                s_nu: 1.0 / (3.0 * nu_p as f32 + 0.5),
                accel: [3e-6, -1e-6],
                rho0: 1.0,
            };
            // 203 cells: 25 vectors and one overlapping the last 5 of them.
            let len = 203;
            let input: Vec<Vec<f32>> = (0..Q)
                .map(|i| {
                    (0..len)
                        .map(|k| {
                            // Shifted populations: δρ-sized deviations, the shear spanning
                            // 1e-9 to 1e-2 (a few cells exactly zero).
                            let scale = 10f64.powf(-9.0 + 7.0 * (k % 29) as f64 / 28.0);
                            if k % 31 == 0 {
                                0.0
                            } else {
                                (scale * (uniform() - 0.5) + 1e-3 * (i as f64 - 4.0) * scale) as f32
                            }
                        })
                        .collect()
                })
                .collect();
            let input_ref: [&[f32]; Q] = std::array::from_fn(|i| input[i].as_slice());
            let mut out = vec![vec![f32::NAN; len]; Q];
            let mut rates = vec![f32::NAN; len];
            let done = {
                let mut out_ref: [&mut [f32]; Q] = {
                    let mut it = out.iter_mut();
                    std::array::from_fn(|_| it.next().unwrap().as_mut_slice())
                };
                // SAFETY: avx2 and fma were detected above.
                unsafe { bingham_mrt_span(&input_ref, &mut out_ref, &mut rates, &p, &law) }
            };
            assert_eq!(done, len);
            // The sample spans the plug (s_ν below half the plastic rate; at zero shear 0.3 % to
            // 25 % of it for these sets) and the yielded fluid (s_ν above 80 % of it), so both
            // branches of the series and several Newton steps ran.
            let plug = rates[..done].iter().filter(|&&s| s < 0.5 * p.s_nu).count();
            let yielded = rates[..done].iter().filter(|&&s| s > 0.8 * p.s_nu).count();
            assert!(
                plug >= 20 && yielded >= 20,
                "plug {plug}, yielded {yielded} of {done}"
            );
            for k in 0..done {
                let mut f: [f32; Q] = std::array::from_fn(|i| input[i][k]);
                let (rho, pxx, pxy) = shear_inputs(&f, &p);
                let s_nu = law.relaxation_rate(rho, pxx, pxy).0;
                collide_with_rate(&mut f, &p, s_nu);
                assert_eq!(rates[k].to_bits(), s_nu.to_bits(), "cell {k}: rate");
                for i in 0..Q {
                    assert_eq!(out[i][k].to_bits(), f[i].to_bits(), "cell {k}, f_{i}");
                }
                cells_checked += 1;
            }
        }
        assert_eq!(cells_checked, 3 * 203);
        // A span shorter than a vector is left to the generic path.
        let law = BinghamCoefficients::<f32>::new(0.1, 8e-5, 1e5);
        let p = CollisionParams::<f32> {
            kind: CollisionKind::Mrt,
            s_e: 1.19,
            s_eps: 1.4,
            s_q: 1.2,
            s_nu: 1.25,
            accel: [0.0; 2],
            rho0: 1.0,
        };
        let input = [[0.0f32; 7]; Q];
        let mut out = [[0.0f32; 7]; Q];
        let mut rates = [0.0f32; 7];
        let input_ref: [&[f32]; Q] = std::array::from_fn(|i| &input[i][..]);
        let mut out_ref: [&mut [f32]; Q] = {
            let mut it = out.iter_mut();
            std::array::from_fn(|_| &mut it.next().unwrap()[..])
        };
        // SAFETY: avx2 and fma were detected above.
        let done = unsafe { bingham_mrt_span(&input_ref, &mut out_ref, &mut rates, &p, &law) };
        assert_eq!(done, 0);
    }
}
