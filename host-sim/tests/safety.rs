//! Safe at speed (docs/safety.md): a handful of points of the speed sweep, among them speeds
//! at which the paper's barrier alone collides, and the helix of the issue that found it.
//! Every safety claim is judged on the plant's true state (position and velocity, and for the
//! DFL quadrotor the true acceleration and jerk of the rotors): no sample inside an obstacle's
//! radius, and min (h − δ) ≥ 0 — the barrier with its braking term, so also the paper's h,
//! which is never smaller. Where cbfly cannot certify a configuration it must refuse it, naming
//! the reference's speed key and the certified speed.

use cbfly_sim::closed_loop;
use cbfly_sim::scenario::{Airframe, Certification, Scenario};
use cbfly_sim::summary::summarize;
use cbfly_sim::sweep::{helix_scenario_text, run_case, scenario_text, Case, Design};

fn case(airframe: Airframe, design: Design, speed_m_s: f64, offset_m: f64, n: usize) -> Case {
    Case {
        airframe,
        design,
        speed_m_s,
        offset_m,
        obstacles: n,
    }
}

/// Flies the case and checks it on the true state.
fn assert_safe(c: Case) {
    let o = run_case(&c);
    assert!(o.refused.is_none(), "{c:?} was refused: {:?}", o.refused);
    let f = o.flight.expect("flown");
    println!(
        "{:?} {} {} m/s, offset {} m, {} obstacles: min distance {:.3} m, min true h - delta \
         {:+.3} m^2, tilt {:.0} deg, outside the envelope {:.2} s, time lost {:.1} s",
        c.airframe,
        c.design.name(),
        c.speed_m_s,
        c.offset_m,
        c.obstacles,
        f.min_distance_m,
        f.min_true_h_minus_delta_m2,
        f.max_tilt_deg,
        f.envelope_left_s,
        f.time_lost_s
    );
    assert_eq!(f.collisions, 0, "{c:?}: {f:?}");
    assert!(f.min_true_h_minus_delta_m2 >= 0.0, "{c:?}: {f:?}");
    assert!(
        f.min_distance_m > cbfly_sim::sweep::DELTA_M2.sqrt(),
        "{c:?}: {f:?}"
    );
}

#[test]
fn dfl_recommended_design_is_safe_where_the_papers_barrier_collides() {
    // The paper's barrier alone collides here (the baseline, flown although cbfly refuses it).
    let baseline = run_case(&case(Airframe::QuadrotorDfl, Design::Paper, 8.0, 0.0, 3));
    let f = baseline.flight.expect("the baseline is flown");
    assert!(f.collisions > 0, "{f:?}");
    assert!(baseline.refused.is_some());
    for (speed, offset, n) in [(3.5, 0.5, 3), (8.0, 0.0, 3), (10.0, 1.0, 8)] {
        assert_safe(case(Airframe::QuadrotorDfl, Design::All, speed, offset, n));
    }
}

#[test]
fn the_other_airframes_recommended_designs_are_safe_at_speed() {
    assert_safe(case(
        Airframe::QuadrotorHierarchical,
        Design::Governor,
        8.0,
        0.0,
        1,
    ));
    assert_safe(case(Airframe::PointMass, Design::All, 10.0, 0.5, 8));
    assert_safe(case(Airframe::Unicycle, Design::Governor, 3.5, 0.5, 3));
}

#[test]
fn an_uncertified_speed_is_refused_naming_the_speed() {
    // The hierarchical quadrotor with the paper's barrier and no governor, at 3.5 m/s (it
    // collides there): loading refuses the scenario, naming both speeds.
    let text = scenario_text(&case(
        Airframe::QuadrotorHierarchical,
        Design::Paper,
        3.5,
        0.5,
        1,
    ));
    let e = Scenario::from_toml(&text, "paper.toml").unwrap_err();
    assert_eq!(e.path, "reference.velocity_ned_m_s");
    assert!(e.message.contains("the reference flies at 3.50 m/s"), "{e}");
    assert!(e.message.contains("certified only up to 2."), "{e}");
    // The DFL quadrotor with the paper's (20) is refused at any speed: not Hurwitz.
    let text = scenario_text(&case(Airframe::QuadrotorDfl, Design::Governor, 1.0, 0.5, 1));
    let e = Scenario::from_toml(&text, "paper.toml").unwrap_err();
    assert_eq!(e.path, "barrier", "{e}");
    assert!(e.message.contains("not Hurwitz"), "{e}");
    // Without the governor a 4th-order vehicle is not certified.
    let text = scenario_text(&case(Airframe::QuadrotorDfl, Design::Gains, 1.0, 0.5, 1));
    let e = Scenario::from_toml(&text, "gains.toml").unwrap_err();
    assert_eq!(e.path, "governor.enabled", "{e}");
    // The braking term behind the hierarchical quadrotor's attitude loop is not certified.
    let text = scenario_text(&case(
        Airframe::QuadrotorHierarchical,
        Design::All,
        1.0,
        0.5,
        1,
    ));
    let e = Scenario::from_toml(&text, "all.toml").unwrap_err();
    assert_eq!(e.path, "barrier.braking_accel_m_s2", "{e}");
}

/// The issue's case: Example 4's helix with an obstacle on it, flown faster (3.5 m/s: 158
/// samples inside the obstacle before the envelope work). The paper's barrier is refused, with
/// and without the governor; the recommended barrier flies without a collision, with h ≥ δ on
/// the true state and below the tilt guard.
#[test]
fn the_issues_helix_at_3_5_m_s() {
    for design in [Design::Paper, Design::Governor] {
        let text = helix_scenario_text(3.5, design);
        let e = Scenario::from_toml(&text, "helix.toml").unwrap_err();
        assert_eq!(e.path, "barrier", "{e}");
        assert!(e.message.contains("not Hurwitz"), "{e}");
    }
    // Flown anyway, the paper's barrier alone enters the obstacle (what cbfly flew before).
    let text = helix_scenario_text(3.5, Design::Paper);
    let s = Scenario::from_toml_with(&text, "helix.toml", Certification::Report).unwrap();
    let before = summarize(&s, &closed_loop::run(&s, &mut |_| {}).unwrap(), 0.0);
    assert!(before.collisions > 0, "{before:#?}");
    {
        let name = "recommended";
        let text = helix_scenario_text(3.5, Design::All);
        let s = Scenario::from_toml(&text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
        let records = closed_loop::run(&s, &mut |_| {}).unwrap();
        let sum = summarize(&s, &records, 0.0);
        println!(
            "helix at 3.5 m/s, {name}: min distance {:.3} m, min true h - delta {:+.3} m^2, \
             max tilt {:.0} deg, governor slowed {:.1} s, reference {:.1} s behind",
            sum.min_obstacle_distance_m,
            sum.min_true_barrier_value,
            sum.max_tilt_deg,
            sum.governor_slowed_s,
            sum.reference_time_lost_s
        );
        assert_eq!(sum.collisions, 0, "{name}: {sum:#?}");
        assert!(sum.min_true_barrier_value >= 0.0, "{name}: {sum:#?}");
        // The true distance never falls below the clearance √δ.
        assert!(sum.min_clearance_margin_m >= 0.0, "{name}: {sum:#?}");
        assert!(
            sum.max_tilt_deg < 60.0,
            "{name}: the tilt guard never acts: {sum:#?}"
        );
    }
}

/// A sweep case with linear drag `drag_n_s_m` and a wind blowing along the line towards the
/// obstacles, and the disturbance observer at `observer_rad_s` (0: off).
fn windy(c: &Case, drag_n_s_m: f64, wind_m_s: f64, observer_rad_s: f64) -> String {
    scenario_text(c).replace(
        "[vehicle]\n",
        &format!(
            "[vehicle]\nlinear_drag_n_s_m = {drag_n_s_m}\nwind_ned_m_s = [{wind_m_s}, 0.0, 0.0]\n"
        ),
    ) + &format!("\n[disturbance]\nobserver_rad_s = {observer_rad_s}\n")
}

/// Wind through drag (0.1 N·s/m on the 0.6 kg vehicle): without the disturbance observer the
/// barrier believes in a braking the vehicle does not get and the vehicle creeps into the
/// first obstacle (cbfly refuses that configuration; flown anyway here); with it the vehicle
/// stays outside the certified set, judged on the true state.
#[test]
fn wind_is_absorbed_by_the_observer_and_the_reserved_budget() {
    let c = case(Airframe::QuadrotorDfl, Design::All, 8.0, 0.0, 3);
    let text = windy(&c, 0.1, 5.0, 0.0);
    let e = Scenario::from_toml(&text, "windy.toml").unwrap_err();
    assert_eq!(e.path, "disturbance.observer_rad_s", "{e}");
    let s = Scenario::from_toml_with(&text, "windy.toml", Certification::Report).unwrap();
    let blind = summarize(&s, &closed_loop::run(&s, &mut |_| {}).unwrap(), 0.0);
    assert!(blind.collisions > 0, "{blind:#?}");
    for (speed, wind) in [(8.0, 5.0), (8.0, 15.0), (2.0, 25.0)] {
        let c = case(Airframe::QuadrotorDfl, Design::All, speed, 0.0, 3);
        let text = windy(&c, 0.1, wind, 10.0);
        let s = Scenario::from_toml(&text, "windy.toml").unwrap_or_else(|e| panic!("{e}"));
        let sum = summarize(&s, &closed_loop::run(&s, &mut |_| {}).unwrap(), 0.0);
        println!(
            "{speed} m/s, wind {wind} m/s: min distance {:.3} m, min true h - delta {:+.3} m^2, \
             reserved {:.2} m/s^2, certified {:?} m/s",
            sum.min_obstacle_distance_m,
            sum.min_true_barrier_value,
            s.safety.disturbance.max_m_s2,
            sum.certified_speed_m_s
        );
        assert_eq!(sum.collisions, 0, "{speed} m/s, wind {wind}: {sum:#?}");
        assert!(sum.min_true_barrier_value >= 0.0, "{sum:#?}");
        assert!(sum.min_clearance_margin_m >= 0.0, "{sum:#?}");
    }
    // A wind whose push with the drag of the flight exceeds what the envelope leaves is refused.
    let e = Scenario::from_toml(&windy(&c, 0.1, 40.0, 10.0), "windy.toml").unwrap_err();
    assert_eq!(e.path, "vehicle.wind_ned_m_s", "{e}");
    assert!(e.message.contains("nothing is left to brake with"), "{e}");
}
