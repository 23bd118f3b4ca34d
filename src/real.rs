//! The floating-point type a solver runs in (`f32` by default, `f64` on request): one trait so
//! the CPU kernels are written once for both precisions.

/// A float the kernels can compute in and the GPU can store.
pub trait Real:
    num_traits::Float
    + num_traits::FromPrimitive
    + bytemuck::Pod
    + Default
    + Send
    + Sync
    + std::fmt::Debug
    + std::iter::Sum
    + 'static
{
    /// WGSL name of the type.
    const WGSL: &'static str;
    /// Converts a constant (exact for f64, rounded for f32).
    fn lit(x: f64) -> Self;
    /// Widens to f64 for diagnostics and output.
    fn to_f64_lossless(self) -> f64;
    /// e^x for x ≤ 0, branch-free so a loop over lanes vectorises (`rheology::lanes`).
    fn exp_lane(self) -> Self;
}

impl Real for f32 {
    const WGSL: &'static str = "f32";
    fn lit(x: f64) -> Self {
        x as f32
    }
    fn to_f64_lossless(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn exp_lane(self) -> Self {
        crate::fluid::rheology::lanes::exp_f32(self)
    }
}

impl Real for f64 {
    const WGSL: &'static str = "f64";
    fn lit(x: f64) -> Self {
        x
    }
    fn to_f64_lossless(self) -> f64 {
        self
    }
    #[inline(always)]
    fn exp_lane(self) -> Self {
        crate::fluid::rheology::lanes::exp_f64(self)
    }
}
