//! Parameter conditions of the paper: Theorem 1's bound on μ and Remark 4's penetration bound.
//!
//! - Theorem 1: for k_p, k_d > 0 and μ < min{2/k_d, 2k_d/(k_p + k_d²)} the switched
//!   second-order system (10) has the common Lyapunov function V = zᵀPz of its proof.
//! - Remark 4: h ≥ L does not imply ‖e‖² ≥ L at order r > 2. From h = ‖e‖² + eᵀw and
//!   |eᵀw| ≤ ‖e‖ζ with ζ = ‖Sw‖, w = Σ_{j≥2} μ_j z_j, it follows that
//!   ‖e‖² ≥ (2L / (ζ + √(ζ² + 4L)))². For (20), w = μ(qz₂ + z₄), and with the paper's
//!   ζ = ‖qz₂ + z₄‖ and L = δ₁ this is its ω(ζ) = (4δ₁ / (2μζ + 2√(4δ₁ + μ²ζ²)))².

use crate::error::{as_f64, finite, positive, ParamError};
use crate::real::{lit, Real};

/// Theorem 1's bound min{2/k_d, 2k_d/(k_p + k_d²)} on μ, for validated gains k_p, k_d > 0.
pub fn theorem1_mu_bound<T: Real>(kp: T, kd: T) -> Result<T, ParamError> {
    positive("kp", kp)?;
    positive("kd", kd)?;
    let two = lit::<T>(2.0);
    Ok((two / kd).min(two * kd / (kp + kd * kd)))
}

/// Refuses μ unless 0 < μ < min{2/k_d, 2k_d/(k_p + k_d²)} (Theorem 1).
pub fn validate_theorem1<T: Real>(mu: T, kp: T, kd: T) -> Result<(), ParamError> {
    positive("mu", mu)?;
    let bound = theorem1_mu_bound(kp, kd)?;
    if mu < bound {
        Ok(())
    } else {
        Err(ParamError::MuAboveTheorem1Bound {
            mu: as_f64(mu),
            bound: as_f64(bound),
            kp: as_f64(kp),
            kd: as_f64(kd),
        })
    }
}

/// The lower bound on ‖e‖² implied by h ≥ L = `level_m2`, for ζ = ‖S Σ_{j≥2} μ_j z_j‖
/// (`zeta_m`, metres: eᵀw has the units of h): (2L / (ζ + √(ζ² + 4L)))². Returns 0 for a
/// non-positive level (nothing is implied) and for non-finite input.
pub fn penetration_bound_m2<T: Real>(level_m2: T, zeta_m: T) -> T {
    if !(level_m2 > T::zero()) || !zeta_m.is_finite() {
        return T::zero();
    }
    let zeta = zeta_m.abs();
    let root =
        (lit::<T>(2.0) * level_m2) / (zeta + (zeta * zeta + lit::<T>(4.0) * level_m2).sqrt());
    root * root
}

/// Remark 4's ω(ζ) = (4δ₁ / (2μζ + 2√(4δ₁ + μ²ζ²)))² for the barrier (20), with
/// ζ = ‖qz₂ + z₄‖ (so that μζ is in metres): a lower bound on ‖e‖² while h ≥ δ₁. Choose δ (or the poles) so that
/// ω(ζ) ≥ δ along the run.
pub fn remark4_omega<T: Real>(mu: T, delta1_m2: T, zeta: T) -> Result<T, ParamError> {
    positive("mu", mu)?;
    positive("delta1_m2", delta1_m2)?;
    finite("zeta", zeta)?;
    let four_d1 = lit::<T>(4.0) * delta1_m2;
    let mz = mu * zeta.abs();
    let root = four_d1 / (lit::<T>(2.0) * mz + lit::<T>(2.0) * (four_d1 + mz * mz).sqrt());
    Ok(root * root)
}
