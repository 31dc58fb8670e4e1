//! Example 1 of the paper, closed loop in process: a point mass (the double integrator (1))
//! tracks an ellipse past 5 static obstacles with the PD law and the filter (9); δ = 0.5,
//! δ₁ = 3, μ = 0.05, k_p = 100, k_d = 30, starting at rest 4.5 m off the reference.
//!
//! What is asserted, and the discretisation tolerance (derived in docs/math.md, "Sampled-data
//! tolerance"): the plant is integrated exactly for the input held over each 1 ms step, so the
//! only discretisation effect is the hold. In continuous time h ≥ min(h(0), δ₁) forever, because
//! c(u) ≥ 0 (ḣ ≥ μ‖ṗ‖²) wherever h ≤ δ₁. Sampled, h can fall below δ₁ by at most
//! ε = dt·C + dt²·G, where C is the largest rate −c(u) at which h falls during a step that
//! starts above δ₁ (the filter not yet fully engaged) and G = max ‖u‖(‖e‖ + 1.5μ‖ṗ‖) + dt‖ṗ‖‖u‖
//! bounds the second-order term of the exact quartic h(t) over a step. Both are measured along
//! the run. The dip below δ₁ must also shrink in proportion to dt.

use cbfly_core::barrier::{BarrierFilter, BarrierGains, Obstacle, ObstacleTable};
use cbfly_core::reference::ellipse::Ellipse;
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::Reference;
use cbfly_core::tracking::ChainTracking;
use cbfly_core::Vector3;
use cbfly_sim::plant::double_integrator::{DoubleIntegrator, PointMassState};

const DELTA_M2: f64 = 0.5;
const DELTA1_M2: f64 = 3.0;
const MU: f64 = 0.05;
const DURATION_S: f64 = 40.0;

/// The ellipse: semi-axes 8 m (north) × 5 m (east), 0.25 rad/s (a 25 s lap).
fn reference() -> Ellipse<f64> {
    Ellipse::new(Vector3::zeros(), 8.0, 5.0, 0.25, 0.0, YawMode::Fixed(0.0)).unwrap()
}

/// Five obstacles at angles θ on the ellipse, moved radially by `offset`: two on the path, the
/// others 0.5–0.8 m off it; spaced so that their basins do not overlap.
fn obstacles() -> ObstacleTable<f64, 8> {
    let mut table = ObstacleTable::new();
    for (theta, offset) in [
        (0.5f64, 0.0),
        (1.7, 0.5),
        (2.9, -0.5),
        (4.2, 0.0),
        (5.4, 0.8),
    ] {
        let p = Vector3::new(
            (8.0 + offset) * theta.cos(),
            (5.0 + offset) * theta.sin(),
            0.0,
        );
        table
            .push(Obstacle::sphere(p, DELTA_M2, DELTA1_M2).unwrap())
            .unwrap();
    }
    table
}

#[derive(Debug)]
struct RunStats {
    min_h_minus_delta: f64,
    min_h_minus_delta1: f64,
    tolerance: f64,
    min_distance_m: f64,
    filter_active_s: f64,
    max_deviation_near_m: f64,
    max_error_clear_m: f64,
    clear_samples: usize,
}

fn run(dt: f64, blend_band_m2: f64) -> RunStats {
    let reference = reference();
    let table = obstacles();
    assert_eq!(table.spacing_violations(blend_band_m2).count(), 0);
    let filter = BarrierFilter::new(BarrierGains::order2(MU).unwrap(), blend_band_m2).unwrap();
    let tracking = ChainTracking::second_order(100.0, 30.0).unwrap();
    cbfly_core::barrier::validate_theorem1(MU, tracking.kp(), tracking.kd()).unwrap();

    let mut state = PointMassState::at_rest(Vector3::new(4.0, -2.0, 0.0));
    let steps = (DURATION_S / dt).round() as usize;
    let mut s = RunStats {
        min_h_minus_delta: f64::INFINITY,
        min_h_minus_delta1: f64::INFINITY,
        tolerance: 0.0,
        min_distance_m: f64::INFINITY,
        filter_active_s: 0.0,
        max_deviation_near_m: 0.0,
        max_error_clear_m: 0.0,
        clear_samples: 0,
    };
    let (mut entry_rate, mut second_order): (f64, f64) = (0.0, 0.0);
    let mut quiet_s = 0.0;
    let mut previous: Option<(f64, f64)> = None; // (h, c(u)) of the active barrier at step k − 1
    for k in 0..=steps {
        let t = k as f64 * dt;
        let r = reference.sample(t);
        let z = state.chain();
        let u_star = tracking.command(&r, &z);
        let out = filter.apply(&z, u_star, table.as_slice());
        let d = out.diagnostics;
        let active = d.active.unwrap();
        s.min_h_minus_delta = s.min_h_minus_delta.min(d.min_h_minus_delta_m2.unwrap());
        s.min_h_minus_delta1 = s.min_h_minus_delta1.min(d.min_h_m2.unwrap() - DELTA1_M2);
        for o in table.as_slice() {
            s.min_distance_m = s.min_distance_m.min(o.offset(&z[0]).norm());
        }
        // The tolerance's ingredients, along the run: the rate −c(u) of a step that entered
        // {h ≤ δ₁} from above, and the second-order bound.
        if let Some((h_prev, c_prev)) = previous {
            if h_prev > DELTA1_M2 && active.h_m2 <= DELTA1_M2 {
                entry_rate = entry_rate.max(-c_prev);
            }
        }
        previous = Some((active.h_m2, active.c_applied));
        let u = out.command.norm();
        second_order = second_order
            .max(u * (active.distance_m + 1.5 * MU * z[1].norm()) + dt * z[1].norm() * u);
        let error = (z[0] - r.pos_ned_m).norm();
        if d.filter_active {
            s.filter_active_s += dt;
            quiet_s = 0.0;
            s.max_deviation_near_m = s.max_deviation_near_m.max(error);
        } else {
            quiet_s += dt;
        }
        // Where the reference runs clear of the obstacles: the filter has been off for 2 s.
        if quiet_s >= 2.0 {
            s.max_error_clear_m = s.max_error_clear_m.max(error);
            s.clear_samples += 1;
        }
        state = DoubleIntegrator.step(&state, &out.command, dt);
    }
    s.tolerance = dt * entry_rate + dt * dt * second_order;
    s
}

#[test]
fn example1_stays_safe_and_tracks_the_ellipse() {
    for band in [0.0, 0.5] {
        let s = run(1e-3, band);
        println!("band {band} m²: {s:?}");
        // Safe: h − δ ≥ 0 throughout (the certified level) and no sample within √δ.
        assert!(s.min_h_minus_delta >= -s.tolerance, "{s:?}");
        assert!(s.min_distance_m > DELTA_M2.sqrt(), "{s:?}");
        // The working level: h never falls below δ₁ by more than the sampled-data tolerance.
        assert!(s.min_h_minus_delta1 >= -s.tolerance, "{s:?}");
        // The obstacles are in the way: the filter works for a good part of the run and the
        // vehicle leaves the reference by more than half a metre near them.
        assert!(
            s.filter_active_s > 5.0 && s.max_deviation_near_m > 0.5,
            "{s:?}"
        );
        // Where the reference is clear, tracking is restored (the PD poles are −3.8 and −26 s⁻¹).
        assert!(s.clear_samples > 5_000, "{s:?}");
        assert!(s.max_error_clear_m < 5e-3, "{s:?}");
    }
}

/// The hard switch (b = 0) lets h dip below δ₁ for one step as the filter engages; the dip is a
/// sampling effect: it shrinks in proportion to the step. With the smooth junction there is none.
#[test]
fn the_dip_below_delta1_is_a_sampling_effect() {
    let coarse = run(1e-3, 0.0);
    let fine = run(2.5e-4, 0.0);
    println!(
        "dip at 1 ms: {:.4e}, at 0.25 ms: {:.4e}",
        -coarse.min_h_minus_delta1, -fine.min_h_minus_delta1
    );
    assert!(coarse.min_h_minus_delta1 < 0.0);
    assert!(-fine.min_h_minus_delta1 < -coarse.min_h_minus_delta1 / 2.5);
    let smooth = run(1e-3, 0.5);
    assert!(smooth.min_h_minus_delta1 >= 0.0, "{smooth:?}");
}
