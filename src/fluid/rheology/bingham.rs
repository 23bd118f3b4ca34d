//! Papanastasiou-regularised Bingham viscosity (paper Eqs 3–5), solved locally and implicitly.
//!
//! The strain rate is read from the non-equilibrium second moments, but those moments were
//! produced by the relaxation rate s_ν that the strain rate is supposed to set. Rather than lag
//! the viscosity by a step (which needs a stored field and oscillates when the viscosity jumps by
//! orders of magnitude at the yield surface), we solve the local consistency condition
//!
//!   |γ̇| = s_ν(|γ̇|) · A,   A = (3/ρ) sqrt(p'xx²/4 + p'xy²),   s_ν = 1 / (3 ν_app + 1/2),
//!
//! where p' are the non-equilibrium moments including the Guo half-force correction. With
//! z = m|γ̇| this reads φ(z) = a z + b (1 − e^{−z}) − c = 0, a = 3ν_p + ½, b = 3τ0 m/ρ, c = mA:
//! φ is increasing and concave, so Newton's method started at the lower bound
//! z₀ = max(c/(a+b), (c−b)/a) climbs monotonically to the unique root. The deviatoric part of
//! the strain rate is used (the trace, relaxed by s_e, is the bulk mode of a nearly incompressible
//! fluid and carries no shear), so simple shear u_x = Γy gives |γ̇| = Γ exactly.
//!
//! Its WGSL twin is `bingham.wgsl` (after the shared `series.wgsl`).

use super::lanes::LANES;
use super::{stress_amplitude, stress_amplitude_with, wgsl_real, ShearLaw};
use crate::real::{Lane, LaneMask, Real};

/// Most Newton iterations of the local yield solve; shared with the WGSL generator. Far from
/// the yield surface 2–4 iterations converge; at the yield surface (c ≈ b) Newton climbs about
/// one unit of z per step up to z ≈ ln(b/a), so the cap covers b/a up to ~1e12.
pub const NEWTON_MAX_ITERATIONS: usize = 40;

/// Relative step size at which the solve stops, in units of the precision's epsilon.
pub const NEWTON_TOLERANCE_EPS: f64 = 8.0;

/// Below this z, (1 − e^{−z})/z is evaluated by its series to avoid cancellation.
pub const SERIES_THRESHOLD: f64 = 1e-2;

/// Constants of the yield solve, precomputed once per run.
#[derive(Clone, Copy, Debug)]
pub struct BinghamCoefficients<T> {
    /// a = 3 ν_p + 1/2.
    pub a: T,
    /// 3 τ0 m (divided by the local density in the solve).
    pub b_times_rho: T,
    /// Regularisation parameter m (lattice time units).
    pub m: T,
    /// Blocks of cells are solved in SIMD lanes; false: the scalar solve per cell. Default:
    /// lanes, in both precisions (see [`LANES_ENV`]).
    pub lanes: bool,
}

impl<T: Real> BinghamCoefficients<T> {
    pub fn new(plastic_viscosity: f64, yield_stress: f64, regularization: f64) -> Self {
        Self {
            a: T::lit(3.0 * plastic_viscosity + 0.5),
            b_times_rho: T::lit(3.0 * yield_stress * regularization),
            m: T::lit(regularization),
            lanes: true,
        }
    }
}

/// (1 − e^{−z}) / z, finite and accurate down to z = 0 (limit 1).
#[inline(always)]
pub fn one_minus_exp_over_z<V: Lane>(z: V) -> V {
    one_minus_exp_over_z_with(z, (-z).exp_lane())
}

/// The cubic series of (1 − e^{−z})/z, used below [`SERIES_THRESHOLD`].
#[inline(always)]
fn series_over_z<V: Lane>(z: V) -> V {
    V::lit(1.0) - z * (V::lit(0.5) - z * (V::lit(1.0 / 6.0) - z * V::lit(1.0 / 24.0)))
}

/// The same with e^{−z} already computed (the Newton step needs it anyway).
#[inline(always)]
pub fn one_minus_exp_over_z_with<V: Lane>(z: V, exp_minus_z: V) -> V {
    let below = z.lt_mask(V::lit(SERIES_THRESHOLD));
    V::select(below, series_over_z(z), (V::lit(1.0) - exp_minus_z) / z)
}

/// 1 − e^{−z} given e^{−z}: z times the series of (1 − e^{−z})/z below the series threshold,
/// where the difference cancels (the same series as [`one_minus_exp_over_z_with`]).
#[inline(always)]
pub fn one_minus_exp_with<V: Lane>(z: V, exp_minus_z: V) -> V {
    let below = z.lt_mask(V::lit(SERIES_THRESHOLD));
    V::select(below, z * series_over_z(z), V::lit(1.0) - exp_minus_z)
}

/// One Newton step on φ(z) = a z + b (1 − e^{−z}) − c: (next z, step). One exp, the lanes'
/// branch-free exp (`rheology::lanes`), so the scalar and the lane solve are the same
/// operations on every cell (see `LANES_ENV`).
#[inline(always)]
fn newton_step<V: Lane>(a: V, b: V, c: V, z: V) -> (V, V) {
    let e = (-z).exp_lane();
    let phi = a * z + b * one_minus_exp_with(z, e) - c;
    let step = phi / (a + b * e);
    (z - step, step)
}

/// Whether a Newton step has converged. From the lower bound the iterates climb (φ concave, the
/// step φ/φ' negative), so a step that does not climb by more than the tolerance, one that
/// descends included, is round-off: stop there. (Testing |step| instead kept about 2 % of the
/// lane groups of the 256² bench channel running all NEWTON_MAX_ITERATIONS, their steps
/// bouncing at the noise floor of φ near the yield surface: 29 % of all Newton iterations,
/// measured.)
#[inline(always)]
fn newton_done<V: Lane>(step: V, z_next: V) -> V::Mask {
    (-step).le_mask(V::lit(NEWTON_TOLERANCE_EPS) * V::lane_epsilon() * z_next)
}

/// s_ν = 1/(a + b (1 − e^{−z})/z) at the root z. Measured alternatives that save this exp
/// (f32 Bingham Poiseuille, relative L2 error against the regularised solution; f64 2.13e-4,
/// this form 2.16e-4): s_ν = z/c, exact at the root, 2.26e-4, as it carries z's round-off into
/// the plug's s_ν; (1 − e^{−z})/z at the last iterate 2.20e-4, extrapolated from it to first
/// order 2.07e-4: each moves the f32 error further from the f64 one than the 2.5 % that
/// tests/poiseuille.rs allows.
#[inline(always)]
fn rate_at_root<V: Lane>(a: V, b: V, z: V) -> V {
    V::lit(1.0) / (a + b * one_minus_exp_over_z(z))
}

/// Solves for z = m|γ̇| given c = m A and b = 3τ0 m/ρ, in any lane type: a lane stops where
/// its Newton step converged (the scalar loop breaks there), a vector runs until every lane
/// has.
#[inline(always)]
pub fn solve_z<V: Lane>(a: V, b: V, c: V) -> V {
    let mut z = (c / (a + b)).lane_max((c - b) / a);
    let mut done = V::Mask::none();
    for _ in 0..NEWTON_MAX_ITERATIONS {
        let (next, step) = newton_step(a, b, c, z);
        z = V::select(done, z, next);
        done = done.or(newton_done(step, next));
        if done.all() {
            break;
        }
    }
    z
}

/// (s_ν, |γ̇|) from 1/ρ and the corrected non-equilibrium moments p'xx, p'xy, in any lane
/// type (the AVX2 kernel passes the 1/ρ of its cell moments, the same division).
#[inline(always)]
pub fn yield_rate<V: Lane>(
    inv_rho: V,
    pxx_neq: V,
    pxy_neq: V,
    k: &BinghamCoefficients<V>,
) -> (V, V) {
    let amp = stress_amplitude_with(inv_rho, pxx_neq, pxy_neq);
    let b = k.b_times_rho * inv_rho;
    let c = k.m * amp;
    let z = solve_z(k.a, b, c);
    (rate_at_root(k.a, b, z), z / k.m)
}

/// Local shear relaxation rate s_ν from the corrected non-equilibrium moments p'xx, p'xy.
/// Returns (s_ν, |γ̇|).
#[inline(always)]
pub fn relaxation_rate<T: Real>(
    rho: T,
    pxx_neq: T,
    pxy_neq: T,
    k: &BinghamCoefficients<T>,
) -> (T, T) {
    let (_, inv_rho) = stress_amplitude(rho, pxx_neq, pxy_neq);
    yield_rate(inv_rho, pxx_neq, pxy_neq, k)
}

impl<T: Real> ShearLaw<T> for BinghamCoefficients<T> {
    const SHEAR_DEPENDENT: bool = true;

    #[inline(always)]
    fn relaxation_rate(&self, rho: T, pxx_neq: T, pxy_neq: T) -> (T, T) {
        relaxation_rate(rho, pxx_neq, pxy_neq, self)
    }

    /// Bingham in f32 with the lane solve: the fused kernel computes what the lanes do.
    #[inline(always)]
    fn fused_bingham_f32(&self) -> Option<BinghamCoefficients<f32>> {
        let f32_lanes = self.lanes && std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>();
        // T is f32 here, so the conversions are exact.
        f32_lanes.then(|| BinghamCoefficients {
            a: self.a.to_f64_lossless() as f32,
            b_times_rho: self.b_times_rho.to_f64_lossless() as f32,
            m: self.m.to_f64_lossless() as f32,
            lanes: true,
        })
    }

    /// The vectorised solve, [`LANES`] cells at a time; a short tail is padded.
    #[inline(always)]
    fn relaxation_rates(&self, rho: &[T], pxx_neq: &[T], pxy_neq: &[T], s_nu: &mut [T]) {
        if !self.lanes {
            for k in 0..s_nu.len() {
                s_nu[k] = relaxation_rate(rho[k], pxx_neq[k], pxy_neq[k], self).0;
            }
            return;
        }
        let n = s_nu.len();
        let mut start = 0;
        while start < n {
            let len = LANES.min(n - start);
            let pad = |col: &[T], fill: T| -> [T; LANES] {
                std::array::from_fn(|l| if l < len { col[start + l] } else { fill })
            };
            let out = relaxation_rates_lanes(
                &pad(rho, T::one()),
                &pad(pxx_neq, T::zero()),
                &pad(pxy_neq, T::zero()),
                self,
            );
            s_nu[start..start + len].copy_from_slice(&out[..len]);
            start += len;
        }
    }
}

/// Set this environment variable to make the CPU solver use the scalar yield solve in its
/// bulk kernels (read when a solver is built; for comparisons and benchmarks).
pub const SCALAR_ENV: &str = "ROCKFLOW_SCALAR_YIELD";

/// Set this one to make a CPU solver use the lane solve (the default in both precisions; the
/// variable stays for symmetry with [`SCALAR_ENV`]).
///
/// History, measured (CPU, Bingham Poiseuille, m = 1e4 and 1e5, 60 000 steps): while the scalar
/// solve used libm's `expf` and the lanes the polynomial exp, the bulk cells solved in lanes and
/// the remaining cells (row tails, wall and covered cells) solved per cell with the other exp,
/// and that mix moved the f32 steady state by 4.0–6.3e-5 relative L2 (error against the exact
/// regularised solution 1.58e-4 and 1.79e-4, against 2.08e-4 and 2.11e-4 for the scalar f32 and
/// 2.01e-4 and 2.13e-4 for f64), so f32 kept the scalar solve. With one exp everywhere both
/// solves are bitwise equal on every shipped Bingham case (`tests/vector_yield.rs`) and the f32
/// errors are 2.08e-4 and 2.16e-4, so f32 uses the lanes too.
pub const LANES_ENV: &str = "ROCKFLOW_YIELD_LANES";

/// The yield solve of [`LANES`] cells at once: the scalar [`solve_z`] operation for operation,
/// with [`Real::exp_lane`] for exp and lane masks for the stopping test (a lane stops where the
/// scalar loop would break; the group runs until every lane has). Returns s_ν per lane.
#[inline(always)]
pub fn relaxation_rates_lanes<T: Real>(
    rho: &[T; LANES],
    pxx_neq: &[T; LANES],
    pxy_neq: &[T; LANES],
    k: &BinghamCoefficients<T>,
) -> [T; LANES] {
    let a = k.a;
    let mut b = [T::zero(); LANES];
    let mut c = [T::zero(); LANES];
    let mut z = [T::zero(); LANES];
    for l in 0..LANES {
        let (amp, inv_rho) = stress_amplitude(rho[l], pxx_neq[l], pxy_neq[l]);
        b[l] = k.b_times_rho * inv_rho;
        c[l] = k.m * amp;
        z[l] = (c[l] / (a + b[l])).max((c[l] - b[l]) / a);
    }
    let mut done = [false; LANES];
    for _ in 0..NEWTON_MAX_ITERATIONS {
        for l in 0..LANES {
            let (next, step) = newton_step(a, b[l], c[l], z[l]);
            z[l] = if done[l] { z[l] } else { next };
            done[l] |= newton_done(step, next);
        }
        if done.iter().all(|&d| d) {
            break;
        }
    }
    std::array::from_fn(|l| rate_at_root(a, b[l], z[l]))
}

impl<T: Real> BinghamCoefficients<T> {
    /// WGSL coefficients: p0 = (a, 3τ0 m, m, Newton tolerance), p1 unused.
    pub fn gpu_coefficients(&self) -> [T; 8] {
        let tol = T::lit(NEWTON_TOLERANCE_EPS) * T::epsilon();
        let z = T::zero();
        [self.a, self.b_times_rho, self.m, tol, z, z, z, z]
    }
}

/// The series helper both yield-stress laws use, with its threshold.
pub fn series_wgsl() -> String {
    format!(
        "const SERIES_THRESHOLD: real = {};\n{}",
        wgsl_real(SERIES_THRESHOLD),
        include_str!("series.wgsl")
    )
}

/// The law's WGSL, with the Newton constants of this file.
pub fn wgsl() -> String {
    format!(
        "{}const NEWTON_MAX_ITERATIONS: u32 = {NEWTON_MAX_ITERATIONS}u;\n{}",
        series_wgsl(),
        include_str!("bingham.wgsl")
    )
}

/// Apparent kinematic viscosity ν_app = ν_p + τ0 (1 − e^{−m γ̇}) / (ρ γ̇) (paper Eq 4 divided by
/// ρ), with its exact limit ν_p + τ0 m / ρ at zero shear.
pub fn apparent_viscosity(
    plastic_viscosity: f64,
    yield_stress: f64,
    regularization: f64,
    rho: f64,
    shear_rate: f64,
) -> f64 {
    plastic_viscosity
        + yield_stress * regularization * one_minus_exp_over_z(regularization * shear_rate) / rho
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Newton from the lower bound must reach round-off in NEWTON_ITERATIONS for any shear.
    #[test]
    fn newton_converges_over_the_whole_range() {
        for &a in &[0.5001, 0.8, 1.7, 30.0] {
            for &b in &[1e-3, 1.0, 600.0, 3e5] {
                for p in -8..=8 {
                    let c = b * 10f64.powi(p);
                    let z = solve_z(a, b, c);
                    let resid = a * z + b * z * one_minus_exp_over_z(z) - c;
                    assert!(
                        resid.abs() <= 1e-13 * c,
                        "a={a} b={b} c={c}: z={z} residual {resid}"
                    );
                }
            }
        }
    }

    /// Simple shear check: the solved s_ν reproduces the strain rate that produced the moments.
    #[test]
    fn solve_is_self_consistent() {
        let (nu_p, tau0, m, rho) = (0.1, 1e-4, 1e4, 1.0);
        let k = BinghamCoefficients::<f64>::new(nu_p, tau0, m);
        for &gamma in &[1e-7, 1e-5, 1e-4, 1e-3, 1e-2] {
            let nu = apparent_viscosity(nu_p, tau0, m, rho, gamma);
            let s = 1.0 / (3.0 * nu + 0.5);
            // p'xy = −ρ γ̇ /(3 s) for simple shear (Chapman–Enskog, c_s² = 1/3).
            let pxy = -rho * gamma / (3.0 * s);
            let (s_solved, g_solved) = relaxation_rate(rho, 0.0, pxy, &k);
            assert!(
                (s_solved - s).abs() < 1e-12 * s,
                "{gamma}: {s_solved} vs {s}"
            );
            assert!((g_solved - gamma).abs() < 1e-10 * gamma);
        }
    }

    /// The lane solve agrees with the scalar one within 1e-6 relative over the whole range of
    /// stress (z from 1e-9 to 1e5, through the yield surface), for the parameters of every
    /// shipped Bingham case and the bench; f64 lanes to 3e-14 (3× the measured 9.5e-15). f32
    /// measured: identical to the scalar solve on every sample.
    #[test]
    fn lanes_agree_with_the_scalar_solve() {
        // (ν_p, τ0, m) of poiseuille_bingham, settling_bingham, the scenes, the bench at 1024².
        let sets = [
            (0.1, 8e-5, 1e5),
            (0.1, 7e-6, 1e6),
            (0.4, 2e-6, 1e8),
            (0.1, 8e-6, 1e5),
        ];
        for (nu_p, tau0, m) in sets {
            let k32 = BinghamCoefficients::<f32>::new(nu_p, tau0, m);
            let k64 = BinghamCoefficients::<f64>::new(nu_p, tau0, m);
            let (mut worst32, mut worst64) = (0.0f64, 0.0f64);
            // |p'xy| from far inside the plug to far beyond the yield stress.
            let cells: Vec<(f64, f64, f64)> = (0..=400)
                .map(|i| {
                    let p = tau0 * 10f64.powf(-8.0 + 12.0 * i as f64 / 400.0);
                    (1.0 + 0.03 * ((i % 7) as f64 - 3.0) / 3.0, 0.4 * p, -p)
                })
                .chain(std::iter::once((1.0, 0.0, 0.0)))
                .collect();
            for group in cells.chunks(LANES) {
                let col = |f: &dyn Fn(&(f64, f64, f64)) -> f64| -> [f64; LANES] {
                    std::array::from_fn(|l| group.get(l).map_or(0.0, f))
                };
                let (r, xx, xy) = (col(&|c| c.0), col(&|c| c.1), col(&|c| c.2));
                let r = r.map(|v| if v == 0.0 { 1.0 } else { v });
                let lanes64 = relaxation_rates_lanes(&r, &xx, &xy, &k64);
                let lanes32 = relaxation_rates_lanes(
                    &r.map(|v| v as f32),
                    &xx.map(|v| v as f32),
                    &xy.map(|v| v as f32),
                    &k32,
                );
                for l in 0..group.len() {
                    let s64 = relaxation_rate(r[l], xx[l], xy[l], &k64).0;
                    let s32 =
                        relaxation_rate(r[l] as f32, xx[l] as f32, xy[l] as f32, &k32).0 as f64;
                    worst64 = worst64.max((lanes64[l] - s64).abs() / s64);
                    worst32 = worst32.max((lanes32[l] as f64 - s32).abs() / s32);
                }
            }
            eprintln!("ν_p {nu_p}, τ0 {tau0}, m {m}: lanes vs scalar, f32 {worst32:.2e}, f64 {worst64:.2e}");
            assert!(worst32 < 1e-6, "f32 lanes differ by {worst32:e}");
            assert!(worst64 < 3e-14, "f64 lanes differ by {worst64:e}");
        }
    }

    #[test]
    fn zero_shear_limit_is_finite() {
        let k = BinghamCoefficients::<f32>::new(0.4, 2e-6, 1e8);
        let (s, g) = relaxation_rate(1.0f32, 0.0, 0.0, &k);
        let expect = 1.0 / (3.0 * (0.4 + 2e-6 * 1e8) + 0.5);
        assert!((s as f64 - expect).abs() < 1e-6 * expect);
        assert_eq!(g, 0.0);
    }
}
