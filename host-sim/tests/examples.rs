//! The paper's four examples, in process, from the scenario files in `host-sim/scenarios/`:
//! none collides, each stays in its safe set up to its discretisation tolerance, and each
//! tracks its reference where the reference lies away from the obstacles.
//!
//! The sampled-data tolerance of the second-order airframes (docs/math.md §12): in continuous
//! time h ≥ min(h(0), δ₁) forever, because c(u) ≥ 0 wherever h ≤ δ₁. Sampled, h can fall
//! below δ₁ by at most ε = dt·C + dt²·G, where C is the largest rate −c(u) of a step that
//! enters {h ≤ δ₁} from above and G = max ‖u‖(‖e‖ + 1.5μ‖ż‖) + dt‖ż‖‖u‖ bounds the second-order
//! term of h over a step; both are measured along the run. The quadrotors' chains are realised
//! through the attitude loop (Example 3) or the DFL with a motor lag (Example 4), so for them
//! the tests hold the certified level δ and state the measured margin to δ₁.

use cbfly_sim::closed_loop::{self, Record};
use cbfly_sim::scenario::{Certification, Scenario};
use cbfly_sim::summary::{summarize, Summary};

fn scenario_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"))
}

fn run_text(text: &str, name: &str) -> (Scenario, Vec<Record>, Summary) {
    let scenario = Scenario::from_toml(text, name).unwrap_or_else(|e| panic!("{e}"));
    let records = closed_loop::run(&scenario, &mut |_| {}).unwrap();
    let summary = summarize(&scenario, &records, 0.0);
    println!("{name}: {summary:#?}");
    (scenario, records, summary)
}

fn run(name: &str) -> (Scenario, Vec<Record>, Summary) {
    let text = std::fs::read_to_string(scenario_path(name)).unwrap();
    run_text(&text, name)
}

/// ε = dt·C + dt²·G (module header) along a run of a second-order airframe.
fn working_level_tolerance(scenario: &Scenario, records: &[Record]) -> f64 {
    let dt = scenario.dt_s;
    let mu = scenario.file.barrier.mu.unwrap();
    let delta1 = scenario.file.barrier.delta1_m2.unwrap();
    let (mut entry_rate, mut second_order): (f64, f64) = (0.0, 0.0);
    for pair in records.windows(2) {
        let (prev, x) = (&pair[0], &pair[1]);
        if prev.active_h_m2 > delta1 && x.active_h_m2 <= delta1 {
            entry_rate = entry_rate.max(-prev.c_applied);
        }
        let u = nalgebra::Vector3::from(x.command_ned).norm();
        let v = nalgebra::Vector3::from(x.vel_ned_m_s).norm();
        if x.active_distance_m.is_finite() {
            second_order = second_order.max(u * (x.active_distance_m + 1.5 * mu * v) + dt * v * u);
        }
    }
    dt * entry_rate + dt * dt * second_order
}

/// Remark 4, checked at every sample: where h ≥ δ holds for the active obstacle, the vehicle is
/// at least the guaranteed distance from its centre. (How far that guarantee reaches depends on
/// the speed: it is printed, and docs/scenarios.md quotes it.)
fn remark4_checks(scenario: &Scenario, records: &[Record], s: &Summary) {
    for r in records.iter().filter(|r| r.active_distance_m.is_finite()) {
        assert!(
            r.active_distance_m >= r.guaranteed_distance_m - 1e-9,
            "t = {}: {} < {}",
            r.t_s,
            r.active_distance_m,
            r.guaranteed_distance_m
        );
    }
    let largest_radius = scenario
        .obstacles
        .iter()
        .map(|o| o.radius_m)
        .fold(0.0, f64::max);
    println!(
        "{}: Remark 4 guarantees {:.3} m, flown {:.3} m, radius {largest_radius} m",
        s.scenario, s.min_guaranteed_distance_m, s.min_obstacle_distance_m
    );
    assert!(
        s.min_obstacle_distance_m >= s.min_guaranteed_distance_m,
        "{s:#?}"
    );
}

/// What every example must show. Safety is judged on the plant's true state: no sample
/// inside an obstacle's physical radius, none inside its clearance √δ, and h − δ ≥ 0 on the
/// true state; the filter's own h − δ is checked too, as a property of the controller.
fn common_checks(s: &Summary) {
    assert_eq!(s.collisions, 0, "{s:#?}");
    println!(
        "{}: true distance − √δ ≥ {:.4} m, true h − δ ≥ {:.4} m²",
        s.scenario, s.min_clearance_margin_m, s.min_true_barrier_value
    );
    // The true distance to every obstacle stays at least its clearance √δ.
    assert!(s.min_clearance_margin_m >= 0.0, "{s:#?}");
    // The certified level δ holds on the true state.
    assert!(s.min_true_barrier_value >= 0.0, "{s:#?}");
    // And in the filter's own report.
    assert!(s.min_barrier_value >= 0.0, "{s:#?}");
    // The obstacles are in the way: the filter acts for a good part of the run.
    assert!(s.filter_active_s > 1.0, "{s:#?}");
    // Tracking is judged over a real stretch of clear flight.
    assert!(s.clear_s > 3.0, "{s:#?}");
    assert!(s.warnings.is_empty(), "{s:#?}");
}

#[test]
fn example1_point_mass() {
    let (scenario, records, s) = run("example1-point-mass");
    common_checks(&s);
    remark4_checks(&scenario, &records, &s);
    let eps = working_level_tolerance(&scenario, &records);
    println!(
        "example 1: min h − δ₁ = {:.4e}, ε = {eps:.4e}",
        s.min_h_minus_delta1_m2
    );
    assert!(s.min_h_minus_delta1_m2 >= -eps, "{s:#?}");
    // Where the reference is clear the PD law (poles −3.8 and −26 s⁻¹) is back on it.
    assert!(s.tracking_error_clear_max_m < 2e-3, "{s:#?}");
}

#[test]
fn example2_unicycle() {
    let (scenario, records, s) = run("example2-unicycle");
    common_checks(&s);
    remark4_checks(&scenario, &records, &s);
    let eps = working_level_tolerance(&scenario, &records);
    println!(
        "example 2: min h − δ₁ = {:.4e}, ε = {eps:.4e}",
        s.min_h_minus_delta1_m2
    );
    assert!(s.min_h_minus_delta1_m2 >= -eps, "{s:#?}");
    assert!(s.tracking_error_clear_max_m < 1e-2, "{s:#?}");
    // The robot started at rest, on the DFL's singular point, and got going.
    assert!(records.iter().any(|r| r.speed_m_s > 1.0));
}

#[test]
fn example3_quadrotor_hierarchical() {
    let (scenario, records, s) = run("example3-quadrotor-hierarchical");
    common_checks(&s);
    remark4_checks(&scenario, &records, &s);
    // Where clear the hierarchical loop is exactly on the helix (measured 2.6e-10 m).
    assert!(s.tracking_error_clear_max_m < 1e-6, "{s:#?}");
    assert!(records
        .iter()
        .all(|r| r.pos_ned_m.iter().all(|x| x.is_finite())));
}

#[test]
fn example4_quadrotor_dfl() {
    let (scenario, records, s) = run("example4-quadrotor-dfl");
    common_checks(&s);
    remark4_checks(&scenario, &records, &s);
    // Measured 0.53 mm with the 10 ms motors.
    assert!(s.tracking_error_clear_max_m < 1e-3, "{s:#?}");
    assert!(records
        .iter()
        .all(|r| r.pos_ned_m.iter().all(|x| x.is_finite())));
}

/// Example 4 with the paper's own coefficients (20) is refused at load: its engaged dynamics
/// 0.05 s³ + 0.4 s + 1 are not Hurwitz. Flown anyway, it still avoids the obstacles (the paper's
/// behaviour), with h ≥ δ on the true state.
#[test]
fn example4_with_the_papers_coefficients_is_refused_and_flies_as_the_paper_says() {
    let text = std::fs::read_to_string(scenario_path("example4-quadrotor-dfl")).unwrap();
    let paper: String = text
        .lines()
        .map(|l| {
            if l.starts_with("time_constant_s") {
                "mu = 0.05\nq = 8.0".to_string()
            } else if l.starts_with("braking_accel_m_s2") {
                String::new()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let e = Scenario::from_toml(&paper, "paper.toml").unwrap_err();
    assert_eq!(e.path, "barrier", "{e}");
    assert!(e.message.contains("not Hurwitz"), "{e}");
    let scenario = Scenario::from_toml_with(&paper, "paper.toml", Certification::Report).unwrap();
    let records = closed_loop::run(&scenario, &mut |_| {}).unwrap();
    let s = summarize(&scenario, &records, 0.0);
    println!("example 4 with (20), flown anyway: {s:#?}");
    assert_eq!(s.collisions, 0, "{s:#?}");
    assert!(s.min_true_barrier_value >= 0.0, "{s:#?}");
}

/// With ideal motors the DFL quadrotor tracks the helix to better than 1 mm after the
/// transient wherever no obstacle is near (measured 0.45 mm).
#[test]
fn example4_with_ideal_motors_tracks_the_helix_below_one_millimetre() {
    let text = std::fs::read_to_string(scenario_path("example4-quadrotor-dfl")).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("motor_time_constant_s"))
        .unwrap();
    let ideal = text.replace(line, "motor_time_constant_s = 0.0");
    let (_, _, s) = run_text(&ideal, "example4-ideal-motors");
    common_checks(&s);
    println!(
        "ideal motors: max error where clear {:.3e} m over {:.1} s (RMS {:.3e} m)",
        s.tracking_error_clear_max_m, s.clear_s, s.tracking_rmse_clear_m
    );
    assert!(s.tracking_error_clear_max_m < 1e-3, "{s:#?}");
}

/// The paper's hard switch (b = 0) lets h dip below δ₁ for a step as the filter engages; the
/// dip is a sampling effect — it shrinks in proportion to the control period — and the
/// smooth junction removes it.
#[test]
fn the_dip_below_delta1_is_a_sampling_effect() {
    let text = std::fs::read_to_string(scenario_path("example1-point-mass")).unwrap();
    let variant = |rate_hz: &str, band: &str| {
        let t = text
            .replace(
                "control_rate_hz = 1000.0",
                &format!("control_rate_hz = {rate_hz}"),
            )
            .replace("blend_band_m2 = 0.5", &format!("blend_band_m2 = {band}"));
        run_text(&t, &format!("example1 at {rate_hz} Hz, band {band}"))
    };
    let (sc, rc, coarse) = variant("1000.0", "0.0");
    let (sf, rf, fine) = variant("4000.0", "0.0");
    let (_, _, smooth) = variant("1000.0", "0.5");
    let (dip_coarse, dip_fine) = (-coarse.min_h_minus_delta1_m2, -fine.min_h_minus_delta1_m2);
    println!("dip below δ₁: {dip_coarse:.4e} at 1 ms, {dip_fine:.4e} at 0.25 ms");
    assert!(dip_coarse > 0.0);
    assert!(dip_fine < dip_coarse / 2.5);
    assert!(dip_coarse <= working_level_tolerance(&sc, &rc));
    assert!(dip_fine <= working_level_tolerance(&sf, &rf));
    assert!(smooth.min_h_minus_delta1_m2 >= 0.0, "{smooth:#?}");
}
