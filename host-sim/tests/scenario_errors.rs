//! A bad scenario file is refused with a message that names the field and its line, whatever
//! stage finds the fault: the TOML parser, the schema, or the parameter validation.

use cbfly_core::reference::Reference;
use cbfly_sim::scenario::{Scenario, ScenarioError};

const GOOD: &str = include_str!("../scenarios/example1-point-mass.toml");

/// The good file with `from` replaced by `to` (which must occur exactly once).
fn edited(from: &str, to: &str) -> String {
    assert_eq!(GOOD.matches(from).count(), 1, "{from:?} must occur once");
    GOOD.replacen(from, to, 1)
}

fn line_containing(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .map(|i| i + 1)
        .unwrap_or_else(|| panic!("{needle:?} not in the text"))
}

fn refused(text: &str) -> ScenarioError {
    let e = Scenario::from_toml(text, "bad.toml").expect_err("the scenario must be refused");
    // The message always starts with file:line: path.
    let shown = e.to_string();
    assert!(shown.starts_with("bad.toml:"), "{shown}");
    e
}

#[test]
fn the_good_file_loads() {
    let s = Scenario::from_toml(GOOD, "good.toml").unwrap();
    assert_eq!(s.obstacles.len(), 5);
    assert_eq!(s.ticks, 40_000);
    assert!(s.warnings.is_empty());
}

#[test]
fn a_syntax_error_names_its_line() {
    let text = edited("kd = 30.0", "kd = = 30.0");
    let e = refused(&text);
    assert_eq!(e.line, Some(line_containing(&text, "kd = = 30.0")));
    assert_eq!(e.path, "tracking.kd");
    // In an array of tables too.
    let text = edited(
        "center_ned_m = [-1.0952, 5.4542, 0.0]\nradius_m = 0.5",
        "center_ned_m = [-1.0952, 5.4542, 0.0]\nradius_m = 0.5.5",
    );
    let e = refused(&text);
    assert_eq!(e.path, "obstacles[1].radius_m");
    assert_eq!(e.line, Some(line_containing(&text, "0.5.5")));
}

#[test]
fn an_unknown_key_is_refused_not_ignored() {
    let text = edited("\nmu = 0.05", "\nmu = 0.05\nmuu = 0.1");
    let e = refused(&text);
    assert_eq!(e.path, "barrier.muu");
    assert_eq!(e.line, Some(line_containing(&text, "muu")));
    assert!(e.message.contains("unknown field"), "{}", e.message);
}

#[test]
fn a_wrong_type_names_the_field_in_an_array_of_tables() {
    let text = edited(
        "center_ned_m = [-7.2822, 1.0766, 0.0]\nradius_m = 0.5",
        "center_ned_m = [-7.2822, 1.0766, 0.0]\nradius_m = \"big\"",
    );
    let e = refused(&text);
    assert_eq!(e.path, "obstacles[2].radius_m");
    assert_eq!(e.line, Some(line_containing(&text, "\"big\"")));
}

#[test]
fn a_missing_section_is_named() {
    let start = GOOD.find("[tracking]").unwrap();
    let end = GOOD.find("[barrier]").unwrap();
    let text = format!("{}{}", &GOOD[..start], &GOOD[end..]);
    let e = refused(&text);
    assert_eq!(e.path, "tracking");
    assert!(e.message.contains("missing field"), "{}", e.message);
}

#[test]
fn a_key_the_airframe_needs_is_required() {
    let text = edited("kd = 30.0\n", "");
    let e = refused(&text);
    assert_eq!(e.path, "tracking.kd");
    assert!(e.message.contains("required"), "{}", e.message);
    // It points at the table that should hold it.
    assert_eq!(e.line, Some(line_containing(&text, "[tracking]")));
}

#[test]
fn validation_errors_name_the_field_and_its_line() {
    // δ ≥ δ₁ (the barrier default).
    let text = edited("delta_m2 = 0.5 ", "delta_m2 = 3.5 ");
    let e = refused(&text);
    assert_eq!(e.path, "barrier.delta_m2");
    assert_eq!(e.line, Some(line_containing(&text, "delta_m2 = 3.5")));

    // A negative radius in the fourth obstacle.
    let text = edited(
        "center_ned_m = [-3.9221, -4.3579, 0.0]\nradius_m = 0.5",
        "center_ned_m = [-3.9221, -4.3579, 0.0]\nradius_m = -0.5",
    );
    let e = refused(&text);
    assert_eq!(e.path, "obstacles[3].radius_m");
    assert_eq!(e.line, Some(line_containing(&text, "radius_m = -0.5")));

    // A physical radius the clearance √δ does not cover.
    let text = edited(
        "center_ned_m = [-1.0952, 5.4542, 0.0]\nradius_m = 0.5",
        "center_ned_m = [-1.0952, 5.4542, 0.0]\nradius_m = 0.8",
    );
    let e = refused(&text);
    assert_eq!(e.path, "obstacles[1].radius_m");
    assert!(e.message.contains("clearance"), "{}", e.message);
    assert_eq!(e.line, Some(line_containing(&text, "radius_m = 0.8")));

    // Theorem 1: μ = 0.07 is above the bound 0.06 for k_p = 100, k_d = 30.
    let text = edited("\nmu = 0.05", "\nmu = 0.07");
    let e = refused(&text);
    assert_eq!(e.path, "barrier.mu");
    assert!(e.message.contains("Theorem 1"), "{}", e.message);
    assert_eq!(e.line, Some(line_containing(&text, "mu = 0.07")));

    // An unknown airframe and an unknown reference kind.
    let e = refused(&edited("airframe = \"point-mass\"", "airframe = \"blimp\""));
    assert_eq!((e.path.as_str(), e.line), ("airframe", Some(9)));
    let text = edited("kind = \"ellipse\"", "kind = \"spiral\"");
    let e = refused(&text);
    assert_eq!(e.path, "reference.kind");
    assert_eq!(e.line, Some(line_containing(&text, "spiral")));

    // A non-positive rate.
    let text = edited("control_rate_hz = 1000.0", "control_rate_hz = 0.0");
    let e = refused(&text);
    assert_eq!(e.path, "run.control_rate_hz");
    assert_eq!(
        e.line,
        Some(line_containing(&text, "control_rate_hz = 0.0"))
    );
}

#[test]
fn an_unreadable_file_is_an_error_not_a_panic() {
    let e = Scenario::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(e.message.contains("cannot read"), "{e}");
}

const EXAMPLE4: &str = include_str!("../scenarios/example4-quadrotor-dfl.toml");

/// Example 4 with `from` replaced by `to` (which must occur exactly once).
fn example4_edited(from: &str, to: &str) -> String {
    assert_eq!(
        EXAMPLE4.matches(from).count(),
        1,
        "{from:?} must occur once"
    );
    EXAMPLE4.replacen(from, to, 1)
}

#[test]
fn the_safety_keys_are_refused_by_name() {
    // Drag on, and a [disturbance] table at the end of the file.
    let drag = |table: &str| {
        example4_edited("linear_drag_n_s_m = 0.0", "linear_drag_n_s_m = 0.1")
            + "\n[disturbance]\n"
            + table
            + "\n"
    };
    let cases: [(String, &str, &str); 10] = [
        // Wind acts only through the drag.
        (
            example4_edited(
                "wind_ned_m_s = [0.0, 0.0, 0.0]",
                "wind_ned_m_s = [3.0, 0.0, 0.0]",
            ),
            "vehicle.wind_ned_m_s",
            "linear drag",
        ),
        // Drag the controller does not know, with the observer turned off.
        (
            drag("observer_rad_s = 0.0"),
            "disturbance.observer_rad_s",
            "observer",
        ),
        (
            drag("observer_rad_s = 500.0"),
            "disturbance.observer_rad_s",
            "rad/s",
        ),
        (
            drag("max_accel_m_s2 = \"big\""),
            "disturbance.max_accel_m_s2",
            "auto",
        ),
        // More disturbance than the vehicle can reject.
        (
            drag("max_accel_m_s2 = 9.0"),
            "disturbance.max_accel_m_s2",
            "nothing is left to brake with",
        ),
        (
            example4_edited("braking_accel_m_s2 = \"auto\"", "braking_accel_m_s2 = 0.0"),
            "barrier.braking_accel_m_s2",
            "must be > 0",
        ),
        (
            example4_edited(
                "braking_accel_m_s2 = \"auto\"",
                "braking_accel_m_s2 = \"fast\"",
            ),
            "barrier.braking_accel_m_s2",
            "auto",
        ),
        (
            example4_edited(
                "blend_band_m2 = 0.5\n",
                "blend_band_m2 = 0.5\nactive = \"closest\"\n",
            ),
            "barrier.active",
            "most-constraining",
        ),
        (
            example4_edited("enabled = true", "enabled = true\ndecel_m_s2 = -1.0"),
            "governor.decel_m_s2",
            "",
        ),
        (
            example4_edited("enabled = true", "enabled = true\nmin_scale = 2.0"),
            "governor.min_scale",
            "",
        ),
    ];
    for (text, path, words) in cases {
        let e = Scenario::from_toml(&text, "bad.toml").expect_err(path);
        assert_eq!(e.path, path, "{e}");
        assert!(e.message.contains(words), "{e}");
        assert!(e.line.is_some(), "{e}");
    }
    // The observer exists only for the quadrotors.
    let text = format!("{GOOD}\n[disturbance]\nobserver_rad_s = 10.0\n");
    assert_eq!(refused(&text).path, "disturbance");
}

#[test]
fn overlapping_basins_are_refused_under_the_nearest_obstacle_rule() {
    // Example 1 (nearest rule) with its second obstacle moved 1 m from the first, whose
    // basins (sqrt(delta1 + b) = 1.87 m each) then overlap.
    let text = edited(
        "center_ned_m = [-1.0952, 5.4542, 0.0]",
        "center_ned_m = [7.0207, 3.3971, 0.0]",
    );
    let e = refused(&text);
    assert_eq!(e.path, "obstacles[1].center_ned_m");
    assert!(e.message.contains("basins overlap"), "{e}");
    assert!(e.message.contains("nearest-obstacle rule"), "{e}");
    assert_eq!(
        e.line,
        Some(line_containing(&text, "[7.0207, 3.3971, 0.0]"))
    );
    // Under the most-constraining rule one overlapping pair is accepted, with its warning.
    assert_eq!(text.matches("\nmu = 0.05\n").count(), 1);
    let two = text.replace(
        "\nmu = 0.05\n",
        "\nmu = 0.05\nactive = \"most-constraining\"\n",
    );
    let s = Scenario::from_toml(&two, "two.toml").unwrap();
    assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
    // A third obstacle overlapping both is refused.
    let three = two.replace(
        "center_ned_m = [-7.2822, 1.0766, 0.0]",
        "center_ned_m = [7.5207, 2.8971, 0.0]",
    );
    let e = refused(&three);
    assert_eq!(e.path, "obstacles[2].center_ned_m");
    assert!(e.message.contains("overlap pairwise"), "{e}");
}

#[test]
fn a_tilted_dfl_start_inside_the_certified_set_is_refused() {
    let dfl = include_str!("../scenarios/example4-quadrotor-dfl.toml");
    // 1.45 m from the first obstacle's centre (sqrt(delta) = 0.95 m): level, it loads.
    let near = dfl.replace(
        "pos_ned_m = [2.5, -0.5, -0.7]",
        "pos_ned_m = [-1.6023, -0.2531, -3.5]",
    );
    assert_ne!(near, dfl);
    Scenario::from_toml(&near, "level.toml").unwrap();
    // Rolled 20 deg towards it (positive roll accelerates east, towards the obstacle): the
    // engagement's sideways acceleration puts h below delta.
    let tilted = near.replace("yaw_rad = 0.0\n", "yaw_rad = 0.0\nroll_rad = 0.35\n");
    assert_ne!(tilted, near);
    let e = refused(&tilted);
    assert_eq!(e.path, "initial.pos_ned_m");
    assert!(e.message.contains("initial tilt"), "{e}");
}

/// Example 3 (the hierarchical quadrotor: no braking term) with the governor on, its stop and
/// slow errors set, and `extra` appended.
fn example3_governed(stop_error_m: f64, extra: &str) -> String {
    let text = include_str!("../scenarios/example3-quadrotor-hierarchical.toml");
    let governed = text.replace(
        "these.\nenabled = false",
        &format!(
            "these.\nenabled = true\nslow_error_m = {}\nstop_error_m = {stop_error_m}",
            0.4 * stop_error_m
        ),
    );
    assert_ne!(governed, text, "Example 3's [governor] table changed");
    format!("{governed}{extra}")
}

#[test]
fn a_catch_up_faster_than_the_certified_speed_is_refused_without_a_braking_term() {
    // Small stop error: accepted, the certified speed is finite.
    let ok = Scenario::from_toml(&example3_governed(0.1, ""), "ok.toml").unwrap();
    let v_c = ok.safety.certificate.unwrap().speed_m_s;
    assert!(v_c.is_finite() && v_c < 10.0, "{v_c}");
    // A stop error the tracking law (kp = 100) closes at 10 x 2.5 = 25 m/s: refused.
    let e = refused(&example3_governed(2.5, ""));
    assert_eq!(e.path, "governor.stop_error_m");
    assert!(e.message.contains("certified approach speed"), "{e}");
    // A third obstacle 1.5 m beyond the first one's basin, within the lag a stall can build.
    let near = "\n[[obstacles]]\ncenter_ned_m = [-1.6023, -2.3, -3.5]\nradius_m = 0.5\n";
    let e = refused(&example3_governed(0.1, near));
    assert_eq!(e.path, "obstacles[2].center_ned_m");
    assert!(e.message.contains("can lag the reference"), "{e}");
}

#[test]
fn a_far_held_point_with_an_obstacle_in_the_way_is_refused_without_a_braking_term() {
    let text = example3_governed(0.1, "");
    // Hold at the first obstacle's far side, 5.5 m from the start: a step of 5.5 m.
    let helix = "kind = \"helix\"\ncenter_ned_m = [0.0, 0.0, -1.0]\nradius_m = 2.0\n\
                 omega_rad_s = 0.5\ndown_rate_m_s = -0.5\nyaw = \"tangent\"";
    assert!(text.contains(helix), "Example 3's reference changed");
    let hold = text.replace(
        helix,
        "kind = \"hold\"\ncenter_ned_m = [-3.0, 2.0, -3.5]\nyaw_rad = 0.0",
    );
    let hold = hold.replace(
        "pos_ned_m = [2.5, -0.5, -0.7]",
        "pos_ned_m = [0.5, 0.5, -3.5]",
    );
    let e = refused(&hold);
    assert_eq!(e.path, "initial.pos_ned_m");
    assert!(e.message.contains("a held point far away is a step"), "{e}");
}

#[test]
fn a_start_inside_the_working_band_is_refused_where_the_input_lags() {
    // At rest 1.2 m from Example 1/2's last obstacle: h = 1.44 m^2, above delta = 0.5 and
    // below delta1 = 3 (inside the working band).
    let from = "pos_ned_m = [4.0, -2.0, 0.0]";
    let to = "pos_ned_m = [5.5853, -3.282, 0.0]";
    // The point mass realises the filter's command exactly: it loads.
    Scenario::from_toml(&edited(from, to), "point.toml").unwrap();
    // The unicycle (turn-rate limited): refused, naming the start.
    let unicycle = include_str!("../scenarios/example2-unicycle.toml");
    assert_eq!(unicycle.matches(from).count(), 1);
    let e = refused(&unicycle.replacen(from, to, 1));
    assert_eq!(e.path, "initial.pos_ned_m");
    assert!(e.message.contains("obstacles[4]'s working band"), "{e}");
    // The DFL quadrotor (rotor lag), 1.2 m from its first obstacle (sqrt(delta) = 0.95 m,
    // sqrt(delta1) = 1.34 m): refused; 1.45 m away (outside the band) it loads.
    let dfl = include_str!("../scenarios/example4-quadrotor-dfl.toml");
    let at = |pos: &str| dfl.replace("pos_ned_m = [2.5, -0.5, -0.7]", pos);
    Scenario::from_toml(&at("pos_ned_m = [-1.6023, -0.2531, -3.5]"), "out.toml").unwrap();
    let e = refused(&at("pos_ned_m = [-1.6023, -0.0031, -3.5]"));
    assert_eq!(e.path, "initial.pos_ned_m");
    assert!(e.message.contains("working band"), "{e}");
}

#[test]
fn a_start_transient_that_reaches_an_obstacle_along_the_moving_reference_is_refused() {
    let ok = Scenario::from_toml(&example3_governed(0.1, ""), "ok.toml").unwrap();
    let v_c = ok.safety.certificate.unwrap().speed_m_s;
    // Start 0.6 m beside the reference's start (kp = 100: closed at up to 6 m/s > v_c).
    let start = ok.reference.sample(0.0).pos_ned_m;
    let text = example3_governed(0.1, "").replace(
        "pos_ned_m = [2.5, -0.5, -0.7]",
        &format!("pos_ned_m = [{}, {}, {}]", start.x + 0.6, start.y, start.z),
    );
    assert!(10.0 * 0.6 > v_c, "{v_c}");
    // Without a third obstacle the transient reaches none: it loads.
    Scenario::from_toml(&text, "clear.toml").unwrap();
    // A small obstacle 2 m outwards of the helix where the reference is 1.2 s later (within
    // the transient's 1.31 s, 5 time constants of the slow pole 3.8 rad/s): within
    // rho + sqrt(delta1 + band) = 2.13 m of the path there, but 2.6 m from the start.
    let later = ok.reference.sample(1.2).pos_ned_m;
    let out = nalgebra::Vector3::new(later.x, later.y, 0.0).normalize() * 2.0;
    let obstacle = later + out;
    assert!(
        (obstacle - start).norm() > 2.5,
        "{}",
        (obstacle - start).norm()
    );
    let e = refused(&format!(
        "{text}\n[[obstacles]]\ncenter_ned_m = [{}, {}, {}]\nradius_m = 0.2\n",
        obstacle.x, obstacle.y, obstacle.z
    ));
    assert_eq!(e.path, "initial.pos_ned_m");
    assert!(e.message.contains("along the reference's path"), "{e}");
}
