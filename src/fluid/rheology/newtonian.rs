//! Newtonian fluid: ν = ν_p, so s_ν = 1/(3ν_p + 1/2) everywhere and the kernels skip the
//! shear solve (`SHEAR_DEPENDENT = false`). Its WGSL (`newtonian.wgsl`) exists for the same
//! interface and the twin test.

use super::{stress_amplitude, ShearLaw};
use crate::real::Real;

/// The constant shear relaxation rate.
#[derive(Clone, Copy, Debug)]
pub struct NewtonianRate<T> {
    pub s_nu: T,
}

impl<T: Real> NewtonianRate<T> {
    pub fn new(viscosity: f64) -> Self {
        Self {
            s_nu: T::lit(1.0 / (3.0 * viscosity + 0.5)),
        }
    }

    /// WGSL coefficients: p0 = (s_ν, -, -, -).
    pub fn gpu_coefficients(&self) -> [T; 8] {
        let mut c = [T::zero(); 8];
        c[0] = self.s_nu;
        c
    }
}

impl<T: Real> ShearLaw<T> for NewtonianRate<T> {
    const SHEAR_DEPENDENT: bool = false;

    /// (s_ν, s_ν A): the rate is constant and the strain rate follows from it.
    #[inline(always)]
    fn relaxation_rate(&self, rho: T, pxx_neq: T, pxy_neq: T) -> (T, T) {
        let (amp, _) = stress_amplitude(rho, pxx_neq, pxy_neq);
        (self.s_nu, self.s_nu * amp)
    }
}

/// The law's WGSL.
pub fn wgsl() -> String {
    include_str!("newtonian.wgsl").to_string()
}
