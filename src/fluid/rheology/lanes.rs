//! Lane-wise (SIMD) pieces of the yield solve: a branch-free exp and the width of a lane
//! group. The kernels call them from loops over fixed-size arrays inside the AVX2 + FMA
//! function of `fluid::cpu` (chosen at run time), where LLVM turns each loop into 8×f32 or
//! 2 × 4×f64 vector code; the SSE2 baseline gets the same loops 4×f32 / 2×f64 wide.
//!
//! No crate fitted: `wide` (the kept portable-SIMD crate) picks its backend from compile-time
//! target features, so in a baseline x86-64 binary its f32x8 is two SSE halves even inside a
//! runtime-dispatched AVX2 function; `pulp` dispatches at run time but would replace the
//! kernels' generic `Real` code with its own SIMD types. The polynomial below is 20 lines.
//!
//! exp(x) for x ≤ 0: Cody–Waite reduction x = n ln2 + r, |r| ≤ ln2/2, then a Taylor polynomial
//! of e^r and 2^n from the exponent bits; n is taken from the bits of x·log2(e) + 1.5·2^52
//! (round to nearest without a float-to-int conversion, which AVX2 lacks for 64-bit lanes).
//! f64: degree 12, truncation error r^13/13! = 1.8e-17. f32 lanes evaluate the same reduction in
//! f64 (degree 9, truncation 7e-12 relative) and round once: the correctly rounded e^x. libm's
//! expf differs from it in 0.064 % of arguments, where expf is the one off by an ulp
//! (measured). Rounding matters because (1 − e^{−z})/z cancels up to two digits just above the
//! series threshold z = 1e-2 (a 1.7-ulp f32 polynomial moved the solve by 5e-6 at the paper's
//! m = 1e8, measured). The scalar solve calls this exp too (`Real::exp_lane`), so the two
//! solves are bitwise equal and no result depends on the platform's libm (why: see
//! `bingham::LANES_ENV`). Measured errors against libm: see the test here. Inputs below
//! −87.3 (f32) or −708 (f64) return e^−87.3 or e^−708 instead of underflowing further: the yield
//! solve only adds e^{−z} to terms of order one.

/// Cells per lane group of the vectorised yield solve.
pub const LANES: usize = 8;

const LOG2_E: f64 = std::f64::consts::LOG2_E;

/// e^x for x ≤ 0 (f32), branch-free: evaluated in f64 (degree 9), rounded once.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    exp_f64_degree::<9>((x.max(-87.3)) as f64) as f32
}

/// e^x for x ≤ 0 (f64), branch-free.
#[inline(always)]
pub fn exp_f64(x: f64) -> f64 {
    exp_f64_degree::<12>(x.max(-708.0))
}

/// e^x for −708 ≤ x ≤ 0 with a Taylor polynomial of degree D on the reduced argument.
#[inline(always)]
fn exp_f64_degree<const D: usize>(x: f64) -> f64 {
    const SHIFT: f64 = 6755399441055744.0; // 1.5 · 2^52
    const LN2_HI: f64 = 6.931_457_519_531_25e-1;
    const LN2_LO: f64 = 1.428_606_820_309_417_2e-6;
    let shifted = x * LOG2_E + SHIFT;
    let n = shifted - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    // Horner from 1/D! down; the factorials are exact and fold at compile time.
    let mut fact = (1..=D).map(|k| k as f64).product::<f64>();
    let mut p = 1.0 / fact;
    for k in (0..D).rev() {
        fact /= (k + 1) as f64;
        p = p * r + 1.0 / fact;
    }
    let k = shifted.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(k.wrapping_add(1023) << 52);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative error against the libm exp of f64, densely over the whole domain; the f32
    /// lanes equal libm's expf almost everywhere.
    #[test]
    fn exp_is_accurate_over_the_domain() {
        let mut worst32 = 0.0f64;
        let mut worst64 = 0.0f64;
        let mut differ_from_expf = 0usize;
        let n = 2_000_000;
        for k in 0..=n {
            let x = -87.0 * k as f64 / n as f64;
            let exact = (x as f32 as f64).exp();
            worst32 = worst32.max((exp_f32(x as f32) as f64 - exact).abs() / exact);
            differ_from_expf += usize::from(exp_f32(x as f32) != (x as f32).exp());
            let x = -708.0 * k as f64 / n as f64;
            // f64 reference: libm exp is within 1 ulp.
            let exact = x.exp();
            worst64 = worst64.max((exp_f64(x) - exact).abs() / exact);
        }
        eprintln!(
            "exp_f32 max rel error {worst32:.2e} ({differ_from_expf} of {n} differ from expf), \
             exp_f64 {worst64:.2e}"
        );
        // Correct rounding: half an ulp (ε/2) plus the 2e-10 truncation.
        assert!(
            worst32 <= 0.5 * f32::EPSILON as f64 + 1e-9,
            "f32: {worst32:e}"
        );
        assert!(
            differ_from_expf < n / 1000,
            "{differ_from_expf} differ from expf"
        );
        assert!(worst64 <= 4.0 * f64::EPSILON, "f64: {worst64:e}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert_eq!(exp_f64(0.0), 1.0);
        // Clamped, finite and positive far below the range.
        assert!(exp_f32(-1e4) > 0.0 && exp_f32(-1e4) < 1e-37);
        assert!(exp_f64(-1e5) > 0.0 && exp_f64(-1e5) < 1e-307);
    }
}
