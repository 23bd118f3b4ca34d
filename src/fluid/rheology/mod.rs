//! Rheology: how a cell's shear relaxation rate s_ν follows from its non-equilibrium stress.
//!
//! One law per file, each with its WGSL beside it (`*.wgsl`, read by the shader generator,
//! which puts only the scene's law into the kernel): `newtonian` (constant ν), `bingham`
//! (Papanastasiou–Bingham, paper Eqs 3–5), `herschel_bulkley` (τ = K|γ̇|ⁿ + τ0(1 − e^{−m|γ̇|}),
//! with an optional viscosity cap). Every law solves the same local consistency condition
//!
//!   |γ̇| = s_ν(|γ̇|) · A,   A = (3/ρ) sqrt(p'xx²/4 + p'xy²),   s_ν = 1 / (3 ν_app(|γ̇|) + 1/2),
//!
//! (see `bingham` for its derivation) and hands back (s_ν, |γ̇|). The kernels are generic over
//! [`ShearLaw`], so a Newtonian scene compiles no viscosity code at all.
//!
//! [`Rheology`] is the law in lattice units (f64) as the case defines it; [`RheologyKernel`]
//! holds its precomputed coefficients in the solver's precision.

pub mod bingham;
pub mod herschel_bulkley;
pub mod lanes;
pub mod newtonian;

use crate::real::{Lane, Real};
use bingham::BinghamCoefficients;
use herschel_bulkley::{HerschelBulkley, HerschelBulkleyCoefficients};
use newtonian::NewtonianRate;

/// The `[fluid] model` key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RheologyKind {
    Newtonian,
    Bingham,
    HerschelBulkley,
}

impl RheologyKind {
    /// The name as written in case files.
    pub fn name(self) -> &'static str {
        match self {
            RheologyKind::Newtonian => "newtonian",
            RheologyKind::Bingham => "bingham",
            RheologyKind::HerschelBulkley => "herschel_bulkley",
        }
    }
}

/// A fluid's rheology in lattice units. The plastic (Newtonian) viscosity lives in
/// `FluidModel::plastic_viscosity`, which every law uses for its constant part.
#[derive(Clone, Debug, PartialEq)]
pub enum Rheology {
    /// ν = ν_p.
    Newtonian,
    /// ν_app = ν_p + τ0 (1 − e^{−m γ̇}) / (ρ γ̇) (paper Eq 4 over ρ).
    Bingham {
        yield_stress: f64,
        regularization: f64,
    },
    /// τ = K γ̇ⁿ + τ0 (1 − e^{−m γ̇}), ν_app = min(τ/(ρ γ̇), ν_max).
    HerschelBulkley(HerschelBulkley),
}

impl Rheology {
    pub fn kind(&self) -> RheologyKind {
        match self {
            Rheology::Newtonian => RheologyKind::Newtonian,
            Rheology::Bingham { .. } => RheologyKind::Bingham,
            Rheology::HerschelBulkley(_) => RheologyKind::HerschelBulkley,
        }
    }

    /// Whether ν depends on the shear rate (every law but the Newtonian one).
    pub fn is_shear_dependent(&self) -> bool {
        !matches!(self, Rheology::Newtonian)
    }

    /// τ0 (zero for a Newtonian fluid).
    pub fn yield_stress(&self) -> f64 {
        match self {
            Rheology::Newtonian => 0.0,
            Rheology::Bingham { yield_stress, .. } => *yield_stress,
            Rheology::HerschelBulkley(hb) => hb.yield_stress,
        }
    }

    /// Coefficients in precision T; `plastic_viscosity` is ν_p.
    pub fn kernel<T: Real>(&self, plastic_viscosity: f64) -> RheologyKernel<T> {
        match self {
            Rheology::Newtonian => RheologyKernel::Newtonian(NewtonianRate::new(plastic_viscosity)),
            Rheology::Bingham {
                yield_stress,
                regularization,
            } => RheologyKernel::Bingham(BinghamCoefficients::new(
                plastic_viscosity,
                *yield_stress,
                *regularization,
            )),
            Rheology::HerschelBulkley(hb) => {
                RheologyKernel::HerschelBulkley(HerschelBulkleyCoefficients::new(hb))
            }
        }
    }

    /// Apparent kinematic viscosity at shear rate γ̇ and density ρ, in f64 (outputs).
    pub fn apparent_viscosity(&self, plastic_viscosity: f64, rho: f64, shear_rate: f64) -> f64 {
        match self {
            Rheology::Newtonian => plastic_viscosity,
            Rheology::Bingham {
                yield_stress,
                regularization,
            } => bingham::apparent_viscosity(
                plastic_viscosity,
                *yield_stress,
                *regularization,
                rho,
                shear_rate,
            ),
            Rheology::HerschelBulkley(hb) => hb.apparent_viscosity(rho, shear_rate),
        }
    }
}

/// A law's per-cell solve: (s_ν, |γ̇|) from the density and the corrected non-equilibrium
/// moments p'xx, p'xy (`collision::shear_inputs`).
pub trait ShearLaw<T: Real>: Copy + Send + Sync {
    /// False: s_ν is constant and the kernels skip the shear inputs and the solve.
    const SHEAR_DEPENDENT: bool;
    /// The shear relaxation rate and the strain-rate magnitude of a cell.
    fn relaxation_rate(&self, rho: T, pxx_neq: T, pxy_neq: T) -> (T, T);

    /// s_ν of a block of cells given as columns (all of one length): the bulk kernel's path.
    /// A law may solve it in SIMD lanes (Bingham does); the default is the scalar solve.
    #[inline(always)]
    fn relaxation_rates(&self, rho: &[T], pxx_neq: &[T], pxy_neq: &[T], s_nu: &mut [T]) {
        for k in 0..s_nu.len() {
            s_nu[k] = self.relaxation_rate(rho[k], pxx_neq[k], pxy_neq[k]).0;
        }
    }

    /// This law's coefficients in f32 where its bulk spans may take the fused 8-wide kernel
    /// (`fluid::avx2::bingham_mrt_span`): Bingham with the lane solve, in f32. None (the default): the
    /// generic passes of `cpu::collide_span`.
    #[inline(always)]
    fn fused_bingham_f32(&self) -> Option<bingham::BinghamCoefficients<f32>> {
        None
    }
}

/// A rheology's coefficients in the solver's precision; backends dispatch on it once per step
/// and run kernels monomorphised for the law.
#[derive(Clone, Copy, Debug)]
pub enum RheologyKernel<T> {
    Newtonian(NewtonianRate<T>),
    Bingham(BinghamCoefficients<T>),
    HerschelBulkley(HerschelBulkleyCoefficients<T>),
}

/// The magnitude A = (3/ρ) sqrt(p'xx²/4 + p'xy²) of the consistency condition, with 1/ρ.
#[inline(always)]
pub fn stress_amplitude<T: Real>(rho: T, pxx_neq: T, pxy_neq: T) -> (T, T) {
    let inv_rho = T::one() / rho;
    (stress_amplitude_with(inv_rho, pxx_neq, pxy_neq), inv_rho)
}

/// A given 1/ρ, in any lane type (the AVX2 kernel has 1/ρ from the cell moments).
#[inline(always)]
pub fn stress_amplitude_with<V: Lane>(inv_rho: V, pxx_neq: V, pxy_neq: V) -> V {
    V::lit(3.0) * inv_rho * (V::lit(0.25) * pxx_neq * pxx_neq + pxy_neq * pxy_neq).lane_sqrt()
}

/// Formats a constant for WGSL (`{:?}` always prints a point or an exponent, so WGSL reads an
/// abstract float).
pub fn wgsl_real(x: f64) -> String {
    format!("{x:?}")
}

/// The WGSL of a law: its constants and functions. Each defines
/// `fn shear_relaxation(rho, pxx_neq, pxy_neq, k: Rheo) -> vec2<real>` returning (s_ν, |γ̇|)
/// and `const SHEAR_DEPENDENT: bool`; `Rheo` (two vec4 of coefficients, see
/// [`RheologyKernel::gpu_coefficients`]) and `exp_r`/`log_r` come from the generated header.
pub fn wgsl(kind: RheologyKind) -> String {
    match kind {
        RheologyKind::Newtonian => newtonian::wgsl(),
        RheologyKind::Bingham => bingham::wgsl(),
        RheologyKind::HerschelBulkley => herschel_bulkley::wgsl(),
    }
}

impl<T: Real> RheologyKernel<T> {
    pub fn kind(&self) -> RheologyKind {
        match self {
            RheologyKernel::Newtonian(_) => RheologyKind::Newtonian,
            RheologyKernel::Bingham(_) => RheologyKind::Bingham,
            RheologyKernel::HerschelBulkley(_) => RheologyKind::HerschelBulkley,
        }
    }

    /// The eight coefficients the WGSL of the law reads (`Rheo.p0`, `Rheo.p1`).
    pub fn gpu_coefficients(&self) -> [T; 8] {
        match self {
            RheologyKernel::Newtonian(r) => r.gpu_coefficients(),
            RheologyKernel::Bingham(r) => r.gpu_coefficients(),
            RheologyKernel::HerschelBulkley(r) => r.gpu_coefficients(),
        }
    }

    /// The same law with the bulk kernels' solve chosen: SIMD lanes or the scalar per-cell
    /// solve (laws without a lane solve are unchanged).
    pub fn with_lane_solve(mut self, lanes: bool) -> Self {
        if let RheologyKernel::Bingham(k) = &mut self {
            k.lanes = lanes;
        }
        self
    }

    /// (s_ν, |γ̇|) through whichever law this is (scalar; for tests and outputs).
    pub fn relaxation_rate(&self, rho: T, pxx_neq: T, pxy_neq: T) -> (T, T) {
        match self {
            RheologyKernel::Newtonian(r) => r.relaxation_rate(rho, pxx_neq, pxy_neq),
            RheologyKernel::Bingham(r) => r.relaxation_rate(rho, pxx_neq, pxy_neq),
            RheologyKernel::HerschelBulkley(r) => r.relaxation_rate(rho, pxx_neq, pxy_neq),
        }
    }
}
