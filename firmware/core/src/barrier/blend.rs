//! The smooth junction between tracking and filtering (the paper's remark after (9)).
//!
//! The switch of (9) at h = δ₁ is discontinuous in the state: just above δ₁ the command is u*,
//! just below it is the filtered one. Here the correction is scaled by a weight σ(h) that is 1 for
//! h ≤ δ₁ (the full filter, so every guarantee of the paper holds there), 0 for h ≥ δ₁ + b, and
//! the C² "smootherstep" 1 − (10s³ − 15s⁴ + 6s⁵), s = (h − δ₁)/b, in between. With b = 0 it is
//! the paper's hard switch.

use crate::real::{lit, Real};

/// σ(h) ∈ \[0, 1\]: 1 for h ≤ δ₁, 0 for h ≥ δ₁ + b, C² in between (b = `band_m2` ≥ 0).
#[inline]
pub fn blend_weight<T: Real>(h_m2: T, delta1_m2: T, band_m2: T) -> T {
    if h_m2 <= delta1_m2 {
        return T::one();
    }
    if h_m2 >= delta1_m2 + band_m2 {
        return T::zero();
    }
    let s = (h_m2 - delta1_m2) / band_m2;
    let rise = s * s * s * (lit::<T>(10.0) + s * (lit::<T>(-15.0) + s * lit::<T>(6.0)));
    T::one() - rise
}
