//! The scalar type of the core.
//!
//! Every law in the core is generic over [`Real`], so the same code runs in `f32` on the
//! Cortex-M4F (its FPU is single precision) and in `f64` in the reference checks. In `no_std`
//! the transcendental functions come from `libm` through nalgebra's `libm` feature.

use nalgebra::RealField;

/// A real scalar the core computes in: `f32` on the MCU, `f64` in reference checks.
pub trait Real: RealField + Copy {}

impl<T: RealField + Copy> Real for T {}

/// Converts an `f64` literal into `T` (exact for `f64`, rounded for `f32`).
#[inline(always)]
pub fn lit<T: Real>(x: f64) -> T {
    nalgebra::convert(x)
}

/// True when every component of `v` is finite.
#[inline]
pub fn all_finite<T: Real, const N: usize>(v: &nalgebra::SVector<T, N>) -> bool {
    v.iter().all(|x| x.is_finite())
}
