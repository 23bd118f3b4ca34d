//! Herschel–Bulkley fluid with Papanastasiou regularisation and a viscosity cap:
//!
//!   τ = K|γ̇|ⁿ + τ0 (1 − e^{−m|γ̇|}),   ν_app = min(τ / (ρ|γ̇|), ν_max).
//!
//! K is the consistency (a stress times timeⁿ), n the flow index (n < 1 shear-thinning,
//! n > 1 shear-thickening, n = 1 Bingham with μ_p = K). The power-law term enters as the
//! kinematic K/ρ0 (`src/units.rs` converts the case's K), as the plastic viscosity does for
//! Bingham; the yield term is divided by the local ρ, as in `bingham`. For n < 1 the apparent viscosity is unbounded at zero shear, so
//! the cap ν_max (`fluid.max_viscosity`) is required there; the tests' exact solutions use the
//! same capped law.
//!
//! Consistency condition (see `bingham`): with a(γ̇) = 3ν_app + 1/2, find γ̇ with
//! G(γ̇) = a(γ̇)·γ̇ − A = ½γ̇ + 3(K/ρ0)γ̇ⁿ + (3τ0/ρ)(1 − e^{−mγ̇}) − A = 0 under the cap.
//! a·γ̇ is increasing for the capped law too (a minimum of two increasing stresses), so the root
//! is unique and equals max(γ̇_cap, γ̇_HB), γ̇_cap = A / (3ν_max + ½): the cap binds exactly when
//! a_HB(γ̇_cap) ≥ 3ν_max + ½. Otherwise γ̇_HB lies in [γ̇_cap, 2A] (a ≥ ½), and a safeguarded
//! Newton iteration finds it: Newton steps that leave the bracket are replaced by bisection.
//! For n ≤ 1, G is concave and a decreasing, so the start A/a(γ̇_cap) is a lower bound and
//! Newton climbs monotonically, as for Bingham; for n > 1 the bracket keeps it safe.
//!
//! Its WGSL twin is `herschel_bulkley.wgsl` (after the shared `series.wgsl`).

use super::bingham::NEWTON_TOLERANCE_EPS;
use super::bingham::{one_minus_exp_over_z, one_minus_exp_over_z_with, series_wgsl};
use super::{stress_amplitude, ShearLaw};
use crate::real::Real;

/// Most iterations of the safeguarded Newton solve; shared with the WGSL.
pub const HB_MAX_ITERATIONS: usize = 64;

/// Allowed flow index n.
pub const FLOW_INDEX_RANGE: (f64, f64) = (0.2, 2.0);

/// A Herschel–Bulkley law in lattice units.
#[derive(Clone, Debug, PartialEq)]
pub struct HerschelBulkley {
    /// Kinematic consistency K/ρ0 (lattice: cells² × steps^(n−2)).
    pub consistency: f64,
    /// n.
    pub flow_index: f64,
    /// τ0 (lattice stress); zero gives a power-law fluid.
    pub yield_stress: f64,
    /// Papanastasiou m (steps).
    pub regularization: f64,
    /// ν_max (lattice kinematic viscosity); required for n < 1.
    pub max_viscosity: Option<f64>,
}

impl HerschelBulkley {
    /// Apparent kinematic viscosity at density ρ and shear rate γ̇ ≥ 0, capped, in f64.
    /// At γ̇ = 0 the limits: the cap for n < 1, K/ρ0 + τ0 m/ρ for n = 1, τ0 m/ρ for n > 1.
    pub fn apparent_viscosity(&self, rho: f64, shear_rate: f64) -> f64 {
        let g = shear_rate;
        let power = self.consistency * g.powf(self.flow_index - 1.0);
        let yield_part =
            self.yield_stress * self.regularization * one_minus_exp_over_z(self.regularization * g)
                / rho;
        (power + yield_part).min(self.max_viscosity.unwrap_or(f64::INFINITY))
    }

    /// Smallest and largest apparent viscosity at density ρ0 over shear rates [0, gamma_max], sampled
    /// at γ̇ = 0, gamma_max and 2 000 log-spaced rates between 1e-14 and gamma_max (the law is
    /// smooth in log γ̇; for validation and the `check` report).
    pub fn viscosity_range(&self, rho0: f64, gamma_max: f64) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = 0.0f64;
        let mut visit = |g: f64| {
            let nu = self.apparent_viscosity(rho0, g);
            lo = lo.min(nu);
            hi = hi.max(nu);
        };
        visit(0.0);
        let (a, b) = (1e-14f64.ln(), gamma_max.ln());
        let n = 2000;
        for k in 0..=n {
            visit((a + (b - a) * k as f64 / n as f64).exp());
        }
        (lo, hi)
    }
}

/// Precomputed coefficients in precision T.
#[derive(Clone, Copy, Debug)]
pub struct HerschelBulkleyCoefficients<T> {
    /// 3K/ρ0 (three times the kinematic consistency).
    pub k3: T,
    /// n and n − 1.
    pub n: T,
    pub n_minus_1: T,
    /// 3τ0 m (divided by the local density in the solve).
    pub b_times_rho: T,
    /// m.
    pub m: T,
    /// a_max = 3ν_max + 1/2; the largest finite value without a cap.
    pub a_max: T,
}

impl<T: Real> HerschelBulkleyCoefficients<T> {
    pub fn new(hb: &HerschelBulkley) -> Self {
        let a_max = hb
            .max_viscosity
            .map_or(T::max_value(), |nu| T::lit(3.0 * nu + 0.5));
        Self {
            k3: T::lit(3.0 * hb.consistency),
            n: T::lit(hb.flow_index),
            n_minus_1: T::lit(hb.flow_index - 1.0),
            b_times_rho: T::lit(3.0 * hb.yield_stress * hb.regularization),
            m: T::lit(hb.regularization),
            a_max,
        }
    }

    /// WGSL coefficients: p0 = (3K/ρ0, n, 3τ0 m, m), p1 = (a_max, Newton tolerance, -, -).
    pub fn gpu_coefficients(&self) -> [T; 8] {
        let tol = T::lit(NEWTON_TOLERANCE_EPS) * T::epsilon();
        let z = T::zero();
        [
            self.k3,
            self.n,
            self.b_times_rho,
            self.m,
            self.a_max,
            tol,
            z,
            z,
        ]
    }

    /// a_HB(γ̇) = ½ + 3(K/ρ0)γ̇^{n−1} + b (1 − e^{−mγ̇})/(mγ̇) (uncapped), with b = 3τ0 m/ρ.
    #[inline(always)]
    fn a_law(&self, g: T, b: T) -> T {
        T::lit(0.5) + self.k3 * g.powf(self.n_minus_1) + b * one_minus_exp_over_z(self.m * g)
    }

    /// Solves the capped consistency condition for |γ̇| given A and b = 3τ0 m/ρ.
    #[inline(always)]
    pub fn solve_shear_rate(&self, amp: T, b: T) -> T {
        if amp <= T::zero() {
            return T::zero();
        }
        let g_cap = amp / self.a_max;
        let a_cap = self.a_law(g_cap, b);
        if a_cap >= self.a_max {
            return g_cap;
        }
        let (mut lo, mut hi) = (g_cap, T::lit(2.0) * amp);
        let mut g = (amp / a_cap).max(lo).min(hi);
        let tol = T::lit(NEWTON_TOLERANCE_EPS) * T::epsilon();
        let half = T::lit(0.5);
        for _ in 0..HB_MAX_ITERATIONS {
            let pow = g.powf(self.n_minus_1);
            let z = self.m * g;
            let e = (-z).exp_lane();
            let a = half + self.k3 * pow + b * one_minus_exp_over_z_with(z, e);
            let resid = a * g - amp;
            if resid < T::zero() {
                lo = g;
            } else {
                hi = g;
            }
            let slope = half + self.n * self.k3 * pow + b * e;
            let mut next = g - resid / slope;
            if !(next > lo && next < hi) {
                next = half * (lo + hi);
            }
            let done = (next - g).abs() <= tol * next;
            g = next;
            if done {
                break;
            }
        }
        g
    }
}

impl<T: Real> ShearLaw<T> for HerschelBulkleyCoefficients<T> {
    const SHEAR_DEPENDENT: bool = true;

    #[inline(always)]
    fn relaxation_rate(&self, rho: T, pxx_neq: T, pxy_neq: T) -> (T, T) {
        let (amp, inv_rho) = stress_amplitude(rho, pxx_neq, pxy_neq);
        let b = self.b_times_rho * inv_rho;
        let g = self.solve_shear_rate(amp, b);
        let a = self.a_law(g, b).min(self.a_max);
        (T::one() / a, g)
    }
}

/// The law's WGSL, with its iteration cap.
pub fn wgsl() -> String {
    format!(
        "{}const HB_MAX_ITERATIONS: u32 = {HB_MAX_ITERATIONS}u;\n{}",
        series_wgsl(),
        include_str!("herschel_bulkley.wgsl")
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fluid::rheology::bingham::{self, BinghamCoefficients};

    fn law(n: f64, k: f64, tau0: f64, m: f64, cap: Option<f64>) -> HerschelBulkley {
        HerschelBulkley {
            consistency: k,
            flow_index: n,
            yield_stress: tau0,
            regularization: m,
            max_viscosity: cap,
        }
    }

    /// The solved γ̇ satisfies the capped law (a·γ̇ = A) to round-off, over nine decades of
    /// stress and both sides of n = 1, with and without the cap binding.
    #[test]
    fn safeguarded_newton_converges_over_the_whole_range() {
        for &n in &[0.2, 0.6, 1.0, 1.5, 2.0] {
            for &tau0 in &[0.0, 1e-6, 8e-5] {
                for &m in &[1e3, 1e5, 1e8] {
                    let cap = if n < 1.0 { Some(50.0) } else { None };
                    let hb = law(n, 0.05, tau0, m, cap);
                    let k = HerschelBulkleyCoefficients::<f64>::new(&hb);
                    for p in -12..=0 {
                        let amp = 10f64.powi(p) * 3.0;
                        let b = k.b_times_rho;
                        let g = k.solve_shear_rate(amp, b);
                        let a = k.a_law(g, b).min(k.a_max);
                        let resid = a * g - amp;
                        assert!(
                            resid.abs() <= 1e-12 * amp,
                            "n={n} τ0={tau0} m={m} A={amp}: γ̇={g} residual {resid}"
                        );
                        // The viscosity of the law at that shear rate is the solved one.
                        let nu = hb.apparent_viscosity(1.0, g);
                        assert!(
                            (3.0 * nu + 0.5 - a).abs() <= 1e-9 * a,
                            "n={n}: ν {nu} vs a {a}"
                        );
                    }
                }
            }
        }
    }

    /// n = 1, K = μ_p and no cap is Bingham: the general solve agrees with the Bingham solve.
    #[test]
    fn flow_index_one_is_bingham() {
        let (nu_p, tau0, m) = (0.1, 8e-5, 1e5);
        let hb = HerschelBulkleyCoefficients::<f64>::new(&law(1.0, nu_p, tau0, m, None));
        let bi = BinghamCoefficients::<f64>::new(nu_p, tau0, m);
        for p in -10..=0 {
            for &rho in &[0.98, 1.0, 1.03] {
                let pxy = -(10f64.powi(p));
                let (s_hb, g_hb) = hb.relaxation_rate(rho, 0.3 * pxy, pxy);
                let (s_b, g_b) = bingham::relaxation_rate(rho, 0.3 * pxy, pxy, &bi);
                assert!(
                    (s_hb - s_b).abs() <= 1e-12 * s_b,
                    "{pxy}: s {s_hb} vs {s_b}"
                );
                assert!(
                    (g_hb - g_b).abs() <= 1e-10 * g_b,
                    "{pxy}: γ̇ {g_hb} vs {g_b}"
                );
            }
        }
    }

    /// The cap binds at zero shear for n < 1 and A = 0 gives the capped rate.
    #[test]
    fn cap_bounds_the_zero_shear_viscosity() {
        let hb = law(0.5, 0.01, 0.0, 1e5, Some(20.0));
        assert_eq!(hb.apparent_viscosity(1.0, 0.0), 20.0);
        let k = HerschelBulkleyCoefficients::<f32>::new(&hb);
        let (s, g) = k.relaxation_rate(1.0, 0.0, 0.0);
        assert_eq!(g, 0.0);
        assert!((s as f64 - 1.0 / 60.5).abs() < 1e-7);
        // Tiny stress: still on the cap, γ̇ = A / a_max.
        let (s, g) = k.relaxation_rate(1.0, 0.0, -1e-9);
        assert!((s as f64 - 1.0 / 60.5).abs() < 1e-7);
        assert!((g as f64 - 3e-9 / 60.5).abs() < 1e-6 * 3e-9 / 60.5);
    }
}
