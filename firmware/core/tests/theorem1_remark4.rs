//! Theorem 1 (the switched second-order system has the common Lyapunov function V = zᵀPz of its
//! proof when μ is under the bound) and Remark 4 (the penetration bound ω(ζ)).

#![allow(clippy::needless_range_loop)]

mod common;

use cbfly_core::barrier::{
    penetration_bound_m2, remark4_omega, theorem1_mu_bound, validate_theorem1, BarrierFilter,
    BarrierGains, Obstacle, ParamError,
};
use cbfly_core::Vector3;
use common::*;
use proptest::prelude::*;

/// V̇ = 2 zᵀP ż for the unforced system with the real filter (r = 2) in the loop: u* = −k_p z₁ −
/// k_d z₂, u = filter(u*), P from the proof (λ₃ = 1, λ₂ = μk_p/(2 − μk_d), λ₁ = k_dλ₂ + k_pλ₃).
/// Returns (V̇, the magnitude of its terms).
fn vdot(kp: f64, kd: f64, mu: f64, band: f64, obstacle: Obstacle<f64>, z: &[V3]) -> (f64, f64) {
    let filter = BarrierFilter::new(BarrierGains::order2(mu).unwrap(), band).unwrap();
    let (z1, z2) = (to_vector(&z[0]), to_vector(&z[1]));
    let u_star = -z1 * kp - z2 * kd;
    let u = filter.apply(&[z1, z2], u_star, &[obstacle]).command;
    let l3 = 1.0;
    let l2 = mu * kp / (2.0 - mu * kd) * l3;
    let l1 = kd * l2 + kp * l3;
    // zᵀP ż with ż = (z₂, u): λ₁z₁·z₂ + λ₂(z₂·z₂ + z₁·u) + λ₃z₂·u.
    let terms = [
        l1 * z1.dot(&z2),
        l2 * z2.dot(&z2),
        l2 * z1.dot(&u),
        l3 * z2.dot(&u),
    ];
    (
        2.0 * terms.iter().sum::<f64>(),
        2.0 * terms.iter().map(|t| t.abs()).sum::<f64>(),
    )
}

fn gains_and_mu() -> impl Strategy<Value = (f64, f64, f64)> {
    (0.5..200.0f64, 0.5..60.0f64, 0.01..0.999f64).prop_map(|(kp, kd, frac)| {
        let bound = theorem1_mu_bound(kp, kd).unwrap();
        (kp, kd, bound * frac)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20000))]

    /// V̇ ≤ 0 at random states, with the obstacle anywhere, δ₁ large or small (so that both
    /// modes of (10) and the blend band occur), for random gains and μ under the bound.
    #[test]
    fn lyapunov_function_decreases_under_the_filter(
        (kp, kd, mu) in gains_and_mu(),
        z in chain(2),
        center in v3(5.0),
        delta1 in 0.1..60.0f64,
        band in prop_oneof![Just(0.0), 0.0..20.0f64],
    ) {
        let o = Obstacle::sphere(to_vector(&center), 0.5 * delta1, delta1).unwrap();
        let (vd, scale) = vdot(kp, kd, mu, band, o, &z);
        prop_assert!(vd <= 1e-12 * scale, "V̇ = {} (scale {}) for kp {} kd {} mu {}", vd, scale, kp, kd, mu);
    }
}

/// Negative control: with μ above the bound, V is not a Lyapunov function, so the property
/// above does not hold by construction. With λ₁ = k_dλ₂ + k_pλ₃ the tracking mode gives
/// V̇ = −2k_pλ₂‖z₁‖² + 2(λ₂ − k_dλ₃)‖z₂‖², and above the bound λ₂ > k_dλ₃: at z₁ = 0 (far from
/// the obstacle) any velocity makes V̇ > 0. Under the bound the same state decreases V.
#[test]
fn above_the_bound_the_lyapunov_function_can_increase() {
    let (kp, kd) = (100.0, 30.0);
    let bound = theorem1_mu_bound(kp, kd).unwrap();
    let far = Obstacle::sphere(Vector3::new(50.0, 0.0, 0.0), 1.0, 2.0).unwrap();
    let z = vec![[0.0; 3], [0.3, -1.0, 0.5]];
    let above = 0.5 * (bound + 2.0 / kd); // between 2k_d/(k_p + k_d²) and 2/k_d
    assert!(vdot(kp, kd, above, 0.0, far, &z).0 > 0.0);
    assert!(vdot(kp, kd, 0.9 * bound, 0.0, far, &z).0 < 0.0);
}

#[test]
fn theorem1_bound_accepts_example1_and_refuses_above() {
    // Example 1 and 3: k_p = 100, k_d = 30, μ = 0.05; the bound is min(2/30, 60/1000) = 0.06.
    let bound = theorem1_mu_bound(100.0f64, 30.0).unwrap();
    assert!((bound - 0.06).abs() < 1e-15);
    assert_eq!(validate_theorem1(0.05f64, 100.0, 30.0), Ok(()));
    let e = validate_theorem1(0.07f64, 100.0, 30.0).unwrap_err();
    assert!(matches!(e, ParamError::MuAboveTheorem1Bound { .. }));
    assert!(e.to_string().contains("0.06"), "{e}");
    // For k_p > 0, 2k_d/(k_p + k_d²) < 2/k_d: the second term is always the binding one.
    assert!((theorem1_mu_bound(1.0f64, 10.0).unwrap() - 20.0 / 101.0).abs() < 1e-15);
    assert_eq!(
        validate_theorem1(0.05f64, -1.0, 30.0).unwrap_err().field(),
        "kp"
    );
    assert_eq!(
        validate_theorem1(0.05f64, 100.0, 0.0).unwrap_err().field(),
        "kd"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(5000))]

    /// Remark 4: whenever h ≥ L, ‖e‖² ≥ (2L / (ζ + √(ζ² + 4L)))² with ζ = ‖S Σ μ_j z_j‖; for the
    /// barrier (20) this is the paper's ω(ζ) with ζ = ‖qz₂ + z₄‖.
    #[test]
    fn penetration_bound_holds_at_order4(
        (barrier, z, _u) in scene(4),
        level_frac in 0.01..1.0f64,
    ) {
        let h = barrier.h(&z);
        prop_assume!(h > 0.01);
        let level = h * level_frac;
        let e = barrier.e(&z);
        let mut w = [0.0; 3];
        for j in 1..4 {
            for k in 0..3 {
                w[k] += barrier.mu[j] * z[j][k];
            }
        }
        let zeta = dot(&barrier.s(&w), &barrier.s(&w)).sqrt();
        let bound = penetration_bound_m2(level, zeta);
        prop_assert!(dot(&e, &e) >= bound * (1.0 - 1e-12), "|e|² {} < bound {}", dot(&e, &e), bound);
    }

    /// The general bound and the paper's ω(ζ) agree for (20).
    #[test]
    fn omega_is_the_general_bound_for_barrier_20(mu in 0.001..0.5f64, delta1 in 0.01..10.0f64, zeta in 0.0..500.0f64) {
        let omega = remark4_omega(mu, delta1, zeta).unwrap();
        let general = penetration_bound_m2(delta1, mu * zeta);
        prop_assert!((omega - general).abs() <= 1e-12 * omega.max(1e-300));
    }
}

#[test]
fn omega_is_tight_and_decreasing() {
    // At rest the bound is δ₁ itself; it decreases as the velocity term grows.
    assert!((remark4_omega(0.05f64, 3.0, 0.0).unwrap() - 3.0).abs() < 1e-12);
    let a = remark4_omega(0.05f64, 3.0, 10.0).unwrap();
    let b = remark4_omega(0.05f64, 3.0, 40.0).unwrap();
    assert!(a < 3.0 && b < a);
    // Tight: with e parallel to w and ‖e‖ at the bound, h = ‖e‖² + ‖e‖ζ equals L exactly.
    let (level, zeta) = (2.0f64, 3.0);
    let root = penetration_bound_m2(level, zeta).sqrt();
    assert!((root * root + root * zeta - level).abs() < 1e-12);
    assert_eq!(remark4_omega(0.0f64, 3.0, 1.0).unwrap_err().field(), "mu");
}
