//! The closed-form filter equals the CBF-QP (Remark 1): on random states with h ≤ δ₁ the filter's
//! command equals the solution of min ‖u − u*‖² s.t. c(u) ≥ 0 solved by clarabel, with c built
//! independently from ∇h (tests/common), for r = 2, 3, 4 and both obstacle shapes.

mod common;

use std::cell::Cell;

use cbfly_core::barrier::BarrierFilter;
use common::*;
use proptest::test_runner::{Config, TestRunner};

const CASES: u32 = 10_000;
const REL_TOL: f64 = 1e-9;

fn check_order<const R: usize>() {
    let mut runner = TestRunner::new(Config {
        cases: CASES,
        ..Config::default()
    });
    let constrained = Cell::new(0usize);
    let cylinders = Cell::new(0usize);
    let worst = Cell::new(0.0f64);
    let strategy = (scene(R), 0.01..5.0f64, 0.05..0.95f64);
    runner
        .run(&strategy, |((barrier, z, u_star), extra, frac)| {
            // Put the state in the filter's region: δ₁ ≥ h (and 0 < δ < δ₁).
            let delta1 = barrier.h(&z).max(0.0) + extra;
            let (gains, obstacle) = barrier.to_crate::<R>(delta1 * frac, delta1);
            let filter = BarrierFilter::new(gains, 0.5).unwrap();
            let out = filter.apply(&chain_array::<R>(&z), to_vector(&u_star), &[obstacle]);

            let (a0, a_u) = barrier.constraint(&z);
            let u_qp = solve_cbf_qp(&u_star, a0, &a_u);
            let u = to_v3(&out.command);
            let diff = [u[0] - u_qp[0], u[1] - u_qp[1], u[2] - u_qp[2]];
            let scale = 1.0 + dot(&u_star, &u_star).sqrt() + dot(&u_qp, &u_qp).sqrt();
            let rel = dot(&diff, &diff).sqrt() / scale;
            worst.set(worst.get().max(rel));
            if a0 + dot(&a_u, &u_star) < 0.0 {
                constrained.set(constrained.get() + 1);
            }
            if barrier.cylinder {
                cylinders.set(cylinders.get() + 1);
            }
            proptest::prop_assert!(
                rel <= REL_TOL,
                "r = {}: filter {:?} vs QP {:?} (rel {:e})",
                R,
                u,
                u_qp,
                rel
            );
            // The filter's own diagnostics agree with the independent constraint.
            let active = out.diagnostics.active.unwrap();
            let c_ref = a0 + dot(&a_u, &u);
            proptest::prop_assert!((active.c_applied - c_ref).abs() <= 1e-9 * (1.0 + a0.abs()));
            Ok(())
        })
        .unwrap();
    let n = CASES as usize;
    println!(
        "r = {R}: {n} states, {} with c(u*) < 0, {} cylinders, worst relative error {:.2e}",
        constrained.get(),
        cylinders.get(),
        worst.get()
    );
    // The comparison must exercise the constraint, not only the pass-through.
    assert!(constrained.get() > n / 5, "too few constrained states");
    assert!(cylinders.get() > n / 5 && cylinders.get() < n * 4 / 5);
}

#[test]
fn filter_equals_cbf_qp_order2() {
    check_order::<2>();
}

#[test]
fn filter_equals_cbf_qp_order3() {
    check_order::<3>();
}

#[test]
fn filter_equals_cbf_qp_order4() {
    check_order::<4>();
}
