//! Scenario k of a campaign, as the text of a scenario file: drawn from the stream of
//! (seed, k) alone ([`super::draw`]), so that it can be rebuilt on its own, written to
//! `worst/` and flown by `cbfly-sim run` as it is.
//!
//! Each airframe flies the design docs/safety.md recommends for it (the DFL quadrotor and the
//! point mass: the braking-distance term and the governor; the hierarchical quadrotor and the
//! unicycle: the governor), on the vehicles of the speed sweep. What is drawn
//! ([`super::spec`] for the ranges):
//!
//! - the reference: a line from rest (ramped at a quarter of the envelope), an ellipse, a
//!   helix (an ellipse for the planar airframes) or a held point, its speed and size;
//! - the obstacles: how many, each a sphere or a vertical cylinder placed beside the planned
//!   path where the reference passes at a drawn fraction of the flight, its radius, and δ, δ₁
//!   from the radius plus a margin (√δ) plus a gap (√δ₁), the margin and gap shared as the
//!   firmware's parameters share them (one δ, δ₁ for every sphere: the largest sphere's);
//! - the initial state: off the reference's start, moving, tilted (quadrotors), turned;
//! - the gains: k_p = ω_n², k_d = 2ζω_n and μ a drawn fraction of Theorem 1's bound
//!   min{2/k_d, 2k_d/(k_p + k_d²)} for the second-order airframes; four real poles and the
//!   real-root barrier's τ for the DFL quadrotor (the paper's (20) itself is refused there,
//!   docs/safety.md); the junction's band;
//! - for the quadrotors, what the controller does not know: wind (through a drawn drag),
//!   motor lag, and the plant's mass and inertia against the model's.

use std::fmt::Write as _;

use cbfly_core::reference::ellipse::Ellipse;
use cbfly_core::reference::helix::Helix;
use cbfly_core::reference::hold::Hold;
use cbfly_core::reference::line::Line;
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::Reference;
use nalgebra::Vector3;

use super::draw::Draw;
use super::spec::Campaign;
use cbfly_core::barrier::CertLimit;

use crate::scenario::{Airframe, Certification, Scenario, ScenarioReference};

/// One generated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Generated {
    /// Its index in the campaign.
    pub k: u64,
    /// The airframe.
    pub airframe: Airframe,
    /// The reference kind flown.
    pub reference: &'static str,
    /// The planned cruise speed \[m/s\].
    pub speed_m_s: f64,
    /// How many obstacles.
    pub obstacles: usize,
    /// The scenario file's text.
    pub text: String,
}

/// The quadrotors fly this high (NED z) \[m\]; the planar airframes at z = 0.
const QUAD_ALTITUDE_NED_M: f64 = -5.0;

/// The radius of the acceleration envelope the reference's ramp is scaled by \[m/s²\] (the
/// sweep's vehicles: what the minimum thrust leaves, the 45° tilt limit, the actuators).
fn envelope_m_s2(a: Airframe) -> f64 {
    match a {
        Airframe::QuadrotorDfl => 9.81 - 1.18 / 0.6,
        Airframe::QuadrotorHierarchical => 9.81 * std::f64::consts::FRAC_1_SQRT_2,
        Airframe::PointMass | Airframe::Unicycle => 8.0,
    }
}

/// Where the governor's lag settings go once the scenario's own certificate is known.
const GOVERNOR_SLOT: &str = "# governor lag settings\n";

/// A number as TOML reads it back exactly (Rust's shortest round-trip form).
fn num(x: f64) -> String {
    format!("{x:?}")
}

fn vec3(v: Vector3<f64>) -> String {
    format!("[{}, {}, {}]", num(v.x), num(v.y), num(v.z))
}

/// k_p as written into a scenario's text.
fn kp_of(text: &str) -> Option<f64> {
    text.lines()
        .find_map(|l| l.strip_prefix("kp = "))
        .and_then(|v| v.parse().ok())
}

/// Scenario `k` of `campaign`.
pub fn scenario(campaign: &Campaign, k: u64) -> Generated {
    let c = &campaign.file;
    let airframe = campaign.airframe(k);
    let mut d = Draw::for_scenario(c.seed, k);
    let planar = !airframe.is_quadrotor();
    let z0 = if planar { 0.0 } else { QUAD_ALTITUDE_NED_M };
    let duration_s = c.duration_s;

    // The reference.
    let r = &c.reference;
    let mut kind = r.kinds[d.index(r.kinds.len())].as_str();
    if kind == "helix" && planar {
        kind = "ellipse";
    }
    let speed_m_s = d.range(r.speed_m_s);
    let heading_rad = d.angle();
    let yaw_text = if airframe.is_quadrotor() {
        "yaw = \"tangent\"\n".to_string()
    } else {
        "yaw = \"fixed\"\nyaw_rad = 0.0\n".to_string()
    };
    let yaw_mode = if airframe.is_quadrotor() {
        YawMode::Tangent { offset_rad: 0.0 }
    } else {
        YawMode::Fixed(0.0)
    };
    let origin = Vector3::new(0.0, 0.0, z0);
    let mut text = String::new();
    let (reference, reference_text) = match kind {
        "line" => {
            let v = Vector3::new(heading_rad.cos(), heading_rad.sin(), 0.0) * speed_m_s;
            let ramp_s = (2.1875 * speed_m_s / (0.25 * envelope_m_s2(airframe))).max(2.0);
            let line = Line::new(origin, v, ramp_s, yaw_mode).expect("a drawn line is valid");
            (
                ScenarioReference::Line(line),
                format!(
                    "kind = \"line\"\ncenter_ned_m = {}\nvelocity_ned_m_s = {}\nramp_s = {}\n",
                    vec3(origin),
                    vec3(v),
                    num(ramp_s)
                ),
            )
        }
        "ellipse" => {
            let (a, b) = (d.range(r.radius_m), d.range(r.radius_m));
            let omega = speed_m_s / a.max(b);
            let phase = d.angle();
            let e = Ellipse::new(origin, a, b, omega, phase, yaw_mode).expect("a drawn ellipse");
            (
                ScenarioReference::Ellipse(e),
                format!(
                    "kind = \"ellipse\"\ncenter_ned_m = {}\nsemi_axis_north_m = {}\n\
                     semi_axis_east_m = {}\nomega_rad_s = {}\nphase_rad = {}\n",
                    vec3(origin),
                    num(a),
                    num(b),
                    num(omega),
                    num(phase)
                ),
            )
        }
        "helix" => {
            let radius = d.range(r.radius_m);
            let omega = speed_m_s / radius;
            let phase = d.angle();
            let down = d.range(r.down_rate_m_s);
            let h =
                Helix::new(origin, radius, omega, phase, down, yaw_mode).expect("a drawn helix");
            (
                ScenarioReference::Helix(h),
                format!(
                    "kind = \"helix\"\ncenter_ned_m = {}\nradius_m = {}\nomega_rad_s = {}\n\
                     phase_rad = {}\ndown_rate_m_s = {}\n",
                    vec3(origin),
                    num(radius),
                    num(omega),
                    num(phase),
                    num(down)
                ),
            )
        }
        _ => {
            let dist = d.range(r.hold_distance_m);
            let p = origin + Vector3::new(heading_rad.cos(), heading_rad.sin(), 0.0) * dist;
            let yaw = if airframe.is_quadrotor() {
                heading_rad
            } else {
                0.0
            };
            let hold = Hold::new(p, yaw).expect("a drawn hold point");
            (
                ScenarioReference::Hold(hold),
                format!(
                    "kind = \"hold\"\ncenter_ned_m = {}\nyaw = \"fixed\"\nyaw_rad = {}\n",
                    vec3(p),
                    num(yaw)
                ),
            )
        }
    };
    let start = reference.sample(0.0);

    // The initial state.
    let i = &c.initial;
    let offset = d.range(i.offset_m);
    let offset_dir = d.angle();
    let mut pos = start.pos_ned_m + Vector3::new(offset_dir.cos(), offset_dir.sin(), 0.0) * offset;
    if kind == "hold" {
        // A held point is reached from the path's start, not from the point itself.
        pos = origin + Vector3::new(offset_dir.cos(), offset_dir.sin(), 0.0) * offset;
    }
    let speed0 = d.range(i.speed_m_s);
    let vel_dir = d.angle();
    let vel = Vector3::new(vel_dir.cos(), vel_dir.sin(), 0.0) * speed0;
    let yaw0 = start.yaw_rad + d.range(i.yaw_offset_rad);
    let (roll, pitch) = (
        d.sign() * d.range(i.tilt_deg).to_radians(),
        d.sign() * d.range(i.tilt_deg).to_radians(),
    );

    // The obstacles, beside the planned path. Over MAVLink every sphere shares one δ, δ₁
    // and every fence cylinder one margin outside its radius (docs/architecture.md), so the
    // margin and the gap are drawn once per scenario: a cylinder's √δ is its radius plus the
    // margin; the spheres' √δ is the largest sphere's radius plus the margin.
    let o = &c.obstacles;
    let n = d.whole(o.count) as usize;
    let margin_m = d.range(o.margin_m);
    let gap_m = d.range(o.working_gap_m);
    let blend = d.range(c.barrier.blend_band_m2);
    let shapes: Vec<(f64, bool)> = (0..n)
        .map(|_| (d.range(o.radius_m), d.chance(o.cylinder_probability)))
        .collect();
    let sphere_radius_m = shapes
        .iter()
        .filter(|s| !s.1)
        .map(|s| s.0)
        .fold(0.0, f64::max);
    // The reach of an obstacle's basin, √(δ₁ + b) (spacing (16) in its disjoint form).
    let reach_m = |radius: f64, cylinder: bool| {
        let clearance = if cylinder {
            radius + margin_m
        } else {
            sphere_radius_m + margin_m
        };
        ((clearance + gap_m).powi(2) + blend).sqrt()
    };
    // Up to this many places are drawn for an obstacle until its basin keeps the spacing the
    // airframe's active rule needs (disjoint from every other basin under the nearest rule; in
    // no three pairwise overlapping under the most-constraining one); the last is kept
    // otherwise, and scenario validation refuses it.
    const PLACEMENT_TRIES: usize = 16;
    let most_constraining = matches!(airframe, Airframe::QuadrotorDfl | Airframe::PointMass);
    let mut drawn: Vec<(Vector3<f64>, f64, bool)> = Vec::with_capacity(n);
    for &(radius, cylinder) in &shapes {
        let mut center = Vector3::zeros();
        for _ in 0..PLACEMENT_TRIES {
            let f = d.range(o.along_fraction);
            let (on_path, along) = if kind == "hold" {
                let target = reference.sample(0.0).pos_ned_m;
                (pos + (target - pos) * f, target - pos)
            } else {
                let s = reference.sample(f * duration_s);
                (s.pos_ned_m, s.vel_ned_m_s)
            };
            let along_h = Vector3::new(along.x, along.y, 0.0);
            let side = if along_h.norm() > 1e-9 {
                Vector3::new(-along_h.y, along_h.x, 0.0) / along_h.norm()
            } else {
                Vector3::new(1.0, 0.0, 0.0)
            };
            center = on_path + side * (d.sign() * d.range(o.lateral_offset_m));
            let overlaps: Vec<usize> = drawn
                .iter()
                .enumerate()
                .filter(|(_, (c, r, cyl))| {
                    let mut gap = center - c;
                    if cylinder || *cyl {
                        gap.z = 0.0;
                    }
                    gap.norm() <= reach_m(radius, cylinder) + reach_m(*r, *cyl)
                })
                .map(|(i, _)| i)
                .collect();
            let fine = if most_constraining {
                // No two of the overlapped may overlap each other.
                overlaps.iter().all(|&i| {
                    overlaps.iter().all(|&j| {
                        let (ci, ri, yi) = drawn[i];
                        let (cj, rj, yj) = drawn[j];
                        let mut gap = ci - cj;
                        if yi || yj {
                            gap.z = 0.0;
                        }
                        i == j || gap.norm() > reach_m(ri, yi) + reach_m(rj, yj)
                    })
                })
            } else {
                overlaps.is_empty()
            };
            if fine {
                break;
            }
        }
        drawn.push((center, radius, cylinder));
    }
    let sphere_clearance_m = drawn
        .iter()
        .filter(|o| !o.2)
        .map(|o| o.1)
        .fold(0.0, f64::max)
        + margin_m;
    let mut obstacles_text = String::new();
    for (center, radius, cylinder) in drawn {
        let clearance = if cylinder {
            radius + margin_m
        } else {
            sphere_clearance_m
        };
        let working = clearance + gap_m;
        let _ = write!(
            obstacles_text,
            "\n[[obstacles]]\nkind = \"{}\"\ncenter_ned_m = {}\nradius_m = {}\ndelta_m2 = {}\n\
             delta1_m2 = {}\n",
            if cylinder { "cylinder" } else { "sphere" },
            vec3(center),
            num(radius),
            num(clearance * clearance),
            num(working * working)
        );
    }

    // Gains.
    let t = &c.tracking;
    let b = &c.barrier;
    let (tracking_text, barrier_gains) = match airframe {
        Airframe::QuadrotorDfl => {
            let poles: Vec<String> = (0..4).map(|_| num(d.range(t.poles_rad_s))).collect();
            let tau = d.range(b.time_constant_s);
            (
                format!(
                    "poles_rad_s = [{}]\nmax_nominal = 200.0\n",
                    poles.join(", ")
                ),
                format!(
                    "time_constant_s = {}\nbraking_accel_m_s2 = \"auto\"\n",
                    num(tau)
                ),
            )
        }
        _ => {
            let wn = d.range(t.natural_frequency_rad_s);
            let zeta = d.range(t.damping_ratio);
            let (kp, kd) = (wn * wn, 2.0 * zeta * wn);
            let bound = (2.0 / kd).min(2.0 * kd / (kp + kd * kd));
            let mu = d.range(b.mu_fraction) * bound;
            let max_nominal = match airframe {
                Airframe::Unicycle => 30.0,
                _ => 10.0,
            };
            let braking = if airframe == Airframe::PointMass {
                "braking_accel_m_s2 = \"auto\"\n"
            } else {
                ""
            };
            (
                format!(
                    "kp = {}\nkd = {}\nmax_nominal = {}\n",
                    num(kp),
                    num(kd),
                    num(max_nominal)
                ),
                format!("mu = {}\n{braking}", num(mu)),
            )
        }
    };

    // The plant (quadrotors).
    let p = &c.plant;
    let plant_text = if airframe.is_quadrotor() {
        let wind = d.range(p.wind_m_s);
        let wind_dir = d.angle();
        let w = Vector3::new(wind_dir.cos(), wind_dir.sin(), 0.0) * wind;
        format!(
            "\n[vehicle]\nmass_kg = 0.6\ninertia_kg_m2 = [0.0008, 0.0008, 0.0014]\n\
             arm_length_m = 0.11\nthrust_coefficient_n_s2 = 2.0e-6\n\
             drag_torque_coefficient_n_m_s2 = 3.2e-8\nmax_rotor_speed_rad_s = 1716.0\n\
             motor_time_constant_s = {}\nlinear_drag_n_s_m = {}\nwind_ned_m_s = {}\n\
             plant_mass_scale = {}\nplant_inertia_scale = {}\n",
            num(d.range(p.motor_time_constant_s)),
            num(d.range(p.linear_drag_n_s_m)),
            vec3(w),
            num(d.range(p.mass_scale)),
            num(d.range(p.inertia_scale)),
        )
    } else {
        String::new()
    };
    let airframe_text = match airframe {
        Airframe::QuadrotorDfl => "\n[guards]\nmin_thrust_n = 1.18\nmax_tilt_deg = 60.0\n",
        Airframe::QuadrotorHierarchical => {
            "\n[guards]\nmin_thrust_n = 0.59\nmax_tilt_deg = 45.0\n\n[attitude]\n\
             k_r = [1.28, 1.28, 0.0504]\nk_omega = [0.0576, 0.0576, 0.01512]\n\
             max_rate_deg_s = 1000.0\n"
        }
        Airframe::PointMass => "\n[point_mass]\nmax_accel_m_s2 = 8.0\n",
        Airframe::Unicycle => {
            "\n[unicycle]\nmin_speed_m_s = 0.1\nmax_speed_m_s = 12.0\nmax_turn_rate_rad_s = 8.0\n"
        }
    };

    let attitude = if airframe.is_quadrotor() {
        format!("roll_rad = {}\npitch_rad = {}\n", num(roll), num(pitch))
    } else {
        String::new()
    };
    let _ =
        write!(
        text,
        "name = \"{name}-{k}\"\ndescription = \"campaign {name}, scenario {k} of seed {seed}\"\n\
         airframe = \"{airframe}\"\n\n[run]\nduration_s = {duration}\n\n[reference]\n\
         {reference_text}{yaw}\n[initial]\npos_ned_m = {pos}\nvel_ned_m_s = {vel}\n\
         yaw_rad = {yaw0}\n{attitude}\n[tracking]\n{tracking_text}\n[barrier]\n{barrier_gains}\
         blend_band_m2 = {blend}\n{obstacles_text}{plant_text}{airframe_text}\n[governor]\n\
         enabled = true\n{governor_text}\n[evaluation]\nsettle_s = 2.0\n",
        name = c.name,
        seed = c.seed,
        airframe = airframe.name(),
        duration = num(duration_s),
        yaw = if kind == "hold" { "" } else { yaw_text.as_str() },
        pos = vec3(pos),
        vel = vec3(vel),
        yaw0 = num(yaw0),
        blend = num(blend),
        governor_text = GOVERNOR_SLOT,
    );
    // The hierarchical quadrotor has no braking term: the governor must hold the reference
    // before a lag the tracking law would close faster than the certified approach speed v_c
    // (`scenario::catch_up`), so its stop error is 0.9 v_c/√k_p (and its slow error 0.4 of
    // that), from the scenario's own certificate.
    let governor = match (airframe, kp_of(&text)) {
        (Airframe::QuadrotorHierarchical, Some(kp)) => {
            match Scenario::from_toml_with(
                &text.replace(GOVERNOR_SLOT, ""),
                "generated",
                Certification::Report,
            ) {
                Ok(sc) => match sc.safety.certificate {
                    Some(cert) if cert.limit != CertLimit::SearchBound => {
                        let stop = 0.9 * cert.speed_m_s / kp.sqrt();
                        format!(
                            "slow_error_m = {}\nstop_error_m = {}\n",
                            num(0.4 * stop),
                            num(stop)
                        )
                    }
                    _ => String::new(),
                },
                Err(_) => String::new(),
            }
        }
        _ => String::new(),
    };
    let text = text.replace(GOVERNOR_SLOT, &governor);
    Generated {
        k,
        airframe,
        reference: match kind {
            "line" => "line",
            "ellipse" => "ellipse",
            "helix" => "helix",
            _ => "hold",
        },
        speed_m_s,
        obstacles: n,
        text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smoke() -> Campaign {
        Campaign::from_toml(include_str!("../../campaigns/smoke.toml"), "smoke.toml").unwrap()
    }

    #[test]
    fn scenario_k_is_the_same_whenever_it_is_built() {
        let c = smoke();
        let a = scenario(&c, 17);
        // Build others in between: nothing is shared between scenarios.
        let _ = scenario(&c, 3);
        assert_eq!(scenario(&c, 17), a);
        assert_ne!(scenario(&c, 18).text, a.text);
    }

    #[test]
    fn every_generated_scenario_is_a_scenario_file_that_parses() {
        let c = smoke();
        for k in 0..c.file.count {
            let g = scenario(&c, k);
            assert_eq!(g.airframe, c.airframe(k));
            // It parses and passes the schema; certification may still refuse it (counted by
            // the campaign), but never on an unknown or missing key.
            if let Err(e) = Scenario::from_toml(&g.text, "generated") {
                assert!(
                    !e.message.contains("unknown field") && !e.message.contains("missing"),
                    "scenario {k}: {e}\n{}",
                    g.text
                );
            }
        }
    }
}
