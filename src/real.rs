//! The value types the kernels compute in. [`Lane`] is what a per-cell operator needs (the
//! arithmetic, a square root, a max, comparisons into a mask, a select, the branch-free exp):
//! every operator in `fluid::cell`, `fluid::rheology::bingham` and `lattice` is written once
//! over it and instantiated for one cell (`f32`, `f64`) or for eight cells in AVX2 lanes
//! (`fluid::avx2::F8`). [`Real`] is a scalar lane a solver can store (`f32` by default, `f64`
//! on request), so the CPU kernels are written once for both precisions too.
//!
//! The method names differ from `num_traits::Float`'s (`lane_sqrt`, not `sqrt`) so that code
//! over a `Real`, which is both, calls neither ambiguously.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Per-lane flags of a [`Lane`]: `bool` for one cell, a bit mask for a vector.
pub trait LaneMask: Copy {
    /// Every lane false.
    fn none() -> Self;
    fn or(self, o: Self) -> Self;
    /// Whether every lane is set.
    fn all(self) -> bool;
}

impl LaneMask for bool {
    #[inline(always)]
    fn none() -> Self {
        false
    }
    #[inline(always)]
    fn or(self, o: Self) -> Self {
        self | o
    }
    #[inline(always)]
    fn all(self) -> bool {
        self
    }
}

/// One cell's value (a scalar) or several cells' values (a vector), with plain IEEE
/// operations: no fused multiply-add, so every instantiation rounds alike and the vector
/// kernels are bitwise the scalar ones.
pub trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    type Mask: LaneMask;
    /// A constant in every lane (exact for f64, rounded once for f32).
    fn lit(x: f64) -> Self;
    /// The machine epsilon of the lane's precision.
    fn lane_epsilon() -> Self;
    fn lane_sqrt(self) -> Self;
    /// Lane-wise max of two non-NaN values (`f32::max`).
    fn lane_max(self, o: Self) -> Self;
    /// self < o per lane (false for NaN).
    fn lt_mask(self, o: Self) -> Self::Mask;
    /// self <= o per lane (false for NaN).
    fn le_mask(self, o: Self) -> Self::Mask;
    /// self > o per lane (false for NaN).
    fn gt_mask(self, o: Self) -> Self::Mask;
    /// `if mask { yes } else { no }` per lane.
    fn select(mask: Self::Mask, yes: Self, no: Self) -> Self;
    /// e^x for x ≤ 0, branch-free (`fluid::rheology::lanes`).
    fn exp_lane(self) -> Self;
}

/// A float the kernels can compute in and the GPU can store.
pub trait Real:
    Lane<Mask = bool>
    + num_traits::Float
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
    /// Widens to f64 for diagnostics and output.
    fn to_f64_lossless(self) -> f64;
}

macro_rules! scalar_lane {
    ($t:ty, $exp:path) => {
        impl Lane for $t {
            type Mask = bool;
            #[inline(always)]
            fn lit(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn lane_epsilon() -> Self {
                <$t>::EPSILON
            }
            #[inline(always)]
            fn lane_sqrt(self) -> Self {
                self.sqrt()
            }
            #[inline(always)]
            fn lane_max(self, o: Self) -> Self {
                self.max(o)
            }
            #[inline(always)]
            fn lt_mask(self, o: Self) -> bool {
                self < o
            }
            #[inline(always)]
            fn le_mask(self, o: Self) -> bool {
                self <= o
            }
            #[inline(always)]
            fn gt_mask(self, o: Self) -> bool {
                self > o
            }
            #[inline(always)]
            fn select(mask: bool, yes: Self, no: Self) -> Self {
                if mask {
                    yes
                } else {
                    no
                }
            }
            #[inline(always)]
            fn exp_lane(self) -> Self {
                $exp(self)
            }
        }
    };
}
scalar_lane!(f32, crate::fluid::rheology::lanes::exp_f32);
scalar_lane!(f64, crate::fluid::rheology::lanes::exp_f64);

impl Real for f32 {
    const WGSL: &'static str = "f32";
    fn to_f64_lossless(self) -> f64 {
        self as f64
    }
}

impl Real for f64 {
    const WGSL: &'static str = "f64";
    fn to_f64_lossless(self) -> f64 {
        self
    }
}
