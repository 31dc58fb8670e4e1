//! Example 1 of the paper, closed loop in process (`cbfly_sim::example1`): a point mass tracks
//! an ellipse past 5 static obstacles with the PD law and the filter (9); δ = 0.5, δ₁ = 3,
//! μ = 0.05, k_p = 100, k_d = 30, starting at rest 4.5 m off the reference.
//!
//! The discretisation tolerance (derived in docs/math.md §12): the plant is integrated exactly
//! for the input held over each step, so the only discretisation effect is the hold. In
//! continuous time h ≥ min(h(0), δ₁) forever, because c(u) ≥ 0 (ḣ ≥ μ‖ṗ‖²) wherever h ≤ δ₁.
//! Sampled, h can fall below δ₁ by at most ε = dt·C + dt²·G, where C is the largest rate −c(u)
//! of a step that enters {h ≤ δ₁} from above (the filter not yet fully engaged) and
//! G = max ‖u‖(‖e‖ + 1.5μ‖ṗ‖) + dt‖ṗ‖‖u‖ bounds the second-order term of the exact quartic h(t)
//! over a step. Both are measured along the run. The dip below δ₁ must also shrink with dt.

use cbfly_sim::example1::{self, Config, Sample, DELTA1_M2, DELTA_M2, MU};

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

fn stats(dt: f64, samples: &[Sample]) -> RunStats {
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
    for (k, x) in samples.iter().enumerate() {
        s.min_h_minus_delta = s.min_h_minus_delta.min(x.min_h_m2 - DELTA_M2);
        s.min_h_minus_delta1 = s.min_h_minus_delta1.min(x.min_h_m2 - DELTA1_M2);
        s.min_distance_m = s.min_distance_m.min(x.min_distance_m);
        // The tolerance's ingredients: the rate −c(u) of a step that entered {h ≤ δ₁} from
        // above, and the second-order bound.
        if k > 0 {
            let prev = &samples[k - 1];
            if prev.active_h_m2 > DELTA1_M2 && x.active_h_m2 <= DELTA1_M2 {
                entry_rate = entry_rate.max(-prev.active_c_applied);
            }
        }
        let (u, v) = (x.command_m_s2.norm(), x.vel_ned_m_s.norm());
        second_order = second_order.max(u * (x.active_distance_m + 1.5 * MU * v) + dt * v * u);
        let error = (x.pos_ned_m - x.ref_pos_ned_m).norm();
        if x.filter_active {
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
    }
    s.tolerance = dt * entry_rate + dt * dt * second_order;
    s
}

fn run(dt_s: f64, blend_band_m2: f64) -> RunStats {
    let config = Config {
        dt_s,
        blend_band_m2,
        ..Config::default()
    };
    stats(dt_s, &example1::run(&config).unwrap())
}

#[test]
fn the_scenario_respects_the_spacing_and_theorem1() {
    let table = example1::obstacles().unwrap();
    assert_eq!(table.len(), 5);
    assert_eq!(
        table
            .spacing_violations(Config::default().blend_band_m2)
            .count(),
        0
    );
    let (kp, kd) = example1::GAINS;
    cbfly_core::barrier::validate_theorem1(MU, kp, kd).unwrap();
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

/// What the example writes: the CSV (header, one row per 10 ms, finite values) and the picture.
#[test]
fn outputs_are_written() {
    let config = Config {
        duration_s: 2.0,
        ..Config::default()
    };
    let samples = example1::run(&config).unwrap();
    let dir = std::env::temp_dir().join(format!("cbfly-example1-{}", std::process::id()));
    let (csv, svg) = example1::write_outputs(&samples, &config, &dir).unwrap();
    let csv = std::fs::read_to_string(csv).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header[0], "t_s");
    assert!(header.contains(&"min_distance_m") && header.contains(&"filter_active"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201); // 0 … 2 s every 10 ms
    assert!(rows
        .iter()
        .all(|r| r.len() == header.len() && r.iter().all(|x| x.is_finite())));
    assert!((rows[200][0] - 2.0).abs() < 1e-9);
    let svg = std::fs::read_to_string(svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<circle").count(), 10); // √δ and √δ₁ for 5 obstacles
    assert!(svg.contains(">reference<") && svg.contains(">clearance √δ<"));
    std::fs::remove_dir_all(dir).unwrap();
}
