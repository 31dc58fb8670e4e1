//! The speed sweep of docs/safety.md: straight approaches at 0.5–10 m/s past 1–8 obstacles at
//! several lateral offsets, for each airframe and each way of keeping the barrier feasible,
//! flown in process (the f64 reference loop on the 6-DoF plant) and judged on the plant's true
//! state.
//!
//! Each case is a scenario built here as TOML text and loaded like any other, so the same
//! validation and certification apply. The designs ([`Design`]):
//!
//! - `paper`: the paper's barrier, no governor (what cbfly flew before the envelope work);
//! - `governor`: the paper's barrier, with the governor holding approaches to the certified
//!   speed;
//! - `gains`: envelope-derived gains — for the DFL quadrotor the real-root barrier
//!   (1 + τs)³, no braking term, no governor;
//! - `braking`: the paper's barrier with the braking-distance term (and what it brings by
//!   default: the most-constraining active obstacle and the exponential junction), no governor;
//! - `all`: the envelope-derived gains where they apply, the braking term and the governor.
//!
//! What cbfly recommends per airframe is in docs/safety.md ([`Design::recommended`]). The
//! baselines (`paper`, `gains`, `braking`) are loaded with `Certification::Report`, so that
//! what they would do is measured even where cbfly refuses them; `governor` and `all` are
//! loaded as a user's scenario is, and a refusal is an outcome.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::closed_loop;
use crate::scenario::{Airframe, Certification, Scenario};
use crate::summary::summarize;
use crate::svg::{Figure, Panel};

/// One way of keeping the barrier feasible (module header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Design {
    /// The paper's barrier alone.
    Paper,
    /// The paper's barrier with the governor.
    Governor,
    /// Envelope-derived gains alone.
    Gains,
    /// The paper's barrier with the braking term.
    Braking,
    /// Envelope-derived gains (where they apply), braking term and governor.
    All,
}

impl Design {
    /// Every design, in table order.
    pub const ALL: [Design; 5] = [
        Design::Paper,
        Design::Governor,
        Design::Gains,
        Design::Braking,
        Design::All,
    ];

    /// Its name in tables.
    pub fn name(self) -> &'static str {
        match self {
            Design::Paper => "paper",
            Design::Governor => "governor",
            Design::Gains => "gains",
            Design::Braking => "braking",
            Design::All => "all",
        }
    }

    /// What cbfly recommends for the airframe (docs/safety.md): everything for the DFL
    /// quadrotor and the point mass; the governor alone for the hierarchical quadrotor (its
    /// attitude loop lags the braking term's commands) and the unicycle (no acceleration
    /// envelope for a braking term).
    pub fn recommended(airframe: Airframe) -> Design {
        match airframe {
            Airframe::QuadrotorDfl | Airframe::PointMass => Design::All,
            Airframe::QuadrotorHierarchical | Airframe::Unicycle => Design::Governor,
        }
    }

    fn certification(self) -> Certification {
        match self {
            Design::Paper | Design::Gains | Design::Braking => Certification::Report,
            Design::Governor | Design::All => Certification::Refuse,
        }
    }

    /// Whether the design exists for the airframe: the r = 2 airframes have no gains to
    /// derive (Theorem 1 bounds their μ), and the unicycle no envelope for a braking term.
    pub fn applies_to(self, airframe: Airframe) -> bool {
        match self {
            Design::Gains => airframe == Airframe::QuadrotorDfl,
            Design::Braking | Design::All => airframe != Airframe::Unicycle,
            Design::Paper | Design::Governor => true,
        }
    }
}

/// The DFL barrier's time constant τ of the `gains` and `all` designs \[s\]
/// (docs/math.md §18.4).
pub const DFL_TIME_CONSTANT_S: f64 = 0.3;
/// Centre-to-centre spacing of the obstacles along the line \[m\].
pub const SPACING_M: f64 = 8.0;
/// The obstacles' physical radius \[m\].
pub const RADIUS_M: f64 = 0.5;
/// The barrier's clearance δ of every case \[m²\] (√δ ≈ 0.95 m from a centre).
pub const DELTA_M2: f64 = 0.9;

/// One case of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Case {
    /// Airframe name.
    #[serde(serialize_with = "airframe_name")]
    pub airframe: Airframe,
    /// Design.
    pub design: Design,
    /// Cruise speed of the line \[m/s\].
    pub speed_m_s: f64,
    /// Lateral offset of the obstacles from the line (alternating sides) \[m\].
    pub offset_m: f64,
    /// Number of obstacles.
    pub obstacles: usize,
}

fn airframe_name<S: serde::Serializer>(a: &Airframe, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(a.name())
}

/// What a case did, judged on the plant's true state.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    /// The case.
    #[serde(flatten)]
    pub case: Case,
    /// Why cbfly refuses the configuration (the case still flew if the design is a baseline).
    pub refused: Option<String>,
    /// The certified approach speed \[m/s\] (null when nothing limits it below the search
    /// bound, or without obstacles).
    pub certified_speed_m_s: Option<f64>,
    /// What it did (null when it was refused and not flown).
    pub flight: Option<Flight>,
}

/// The measured flight of a case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Flight {
    /// Closest true distance to an obstacle's centre \[m\].
    pub min_distance_m: f64,
    /// Samples inside an obstacle's physical radius.
    pub collisions: usize,
    /// min (h − δ) on the true state \[m²\].
    pub min_true_h_minus_delta_m2: f64,
    /// Largest tilt \[deg\].
    pub max_tilt_deg: f64,
    /// Time the vehicle spent outside its envelope (a guard, the mixer or the actuators
    /// limited it) \[s\].
    pub envelope_left_s: f64,
    /// Time the governor ran the reference slower than planned \[s\].
    pub slowed_s: f64,
    /// How far the vehicle is behind the planned reference at the end, along the line,
    /// divided by the cruise speed \[s\]: the time the obstacles cost, whoever slowed it.
    pub time_lost_s: f64,
    /// Largest tracking error where the path is clear (docs/outputs.md) \[m\] (null when no
    /// sample was clear).
    pub clear_error_max_m: Option<f64>,
    /// Time with the filter acting \[s\].
    pub filter_active_s: f64,
}

impl Outcome {
    /// True when the case is safe: no collision and min (h − δ) ≥ −`tolerance` on the true
    /// state, or a refusal (a design that refuses is not flown).
    pub fn safe(&self, tolerance_m2: f64) -> bool {
        match (&self.refused, &self.flight) {
            (Some(_), _) if self.case.design.certification() == Certification::Refuse => true,
            (_, Some(f)) => f.collisions == 0 && f.min_true_h_minus_delta_m2 >= -tolerance_m2,
            _ => false,
        }
    }
}

/// The scenario of a case: a straight line at 5 m altitude along north, started from rest
/// with a ramp whose acceleration is a quarter of the airframe's envelope, the obstacles on
/// it every [`SPACING_M`] from x = 0 at ±offset; the run lasts until 10 s after the reference
/// passed the last one.
pub fn scenario_text(case: &Case) -> String {
    let v = case.speed_m_s;
    // The unicycle lives in the plane z = 0.
    let z = if case.airframe == Airframe::Unicycle {
        0.0
    } else {
        -5.0
    };
    let (airframe_part, envelope) = airframe_text(case);
    let ramp_s = (2.1875 * v / (0.25 * envelope)).max(2.0);
    let x0 = -(v * ramp_s / 2.0 + 10.0 + 2.0 * v + v * v / 2.0);
    let last = (case.obstacles.max(1) - 1) as f64 * SPACING_M;
    let duration = (last - x0) / v + ramp_s + 10.0;
    let mut t = String::new();
    let _ = write!(
        t,
        "name = \"sweep-{}-{}-{v}-{}-{}\"\nairframe = \"{}\"\n\n[run]\nduration_s = {duration:.3}\n\n\
         [reference]\nkind = \"line\"\ncenter_ned_m = [{x0:.3}, 0.0, {z}]\n\
         velocity_ned_m_s = [{v}, 0.0, 0.0]\nramp_s = {ramp_s:.3}\nyaw = \"tangent\"\n\n\
         [initial]\npos_ned_m = [{x0:.3}, 0.0, {z}]\n\n",
        case.airframe.name(),
        case.design.name(),
        case.offset_m,
        case.obstacles,
        case.airframe.name(),
    );
    t.push_str(&airframe_part);
    for i in 0..case.obstacles {
        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
        let _ = write!(
            t,
            "\n[[obstacles]]\ncenter_ned_m = [{:.3}, {:.3}, {z}]\nradius_m = {RADIUS_M}\n",
            i as f64 * SPACING_M,
            side * case.offset_m
        );
    }
    let governor = matches!(case.design, Design::Governor | Design::All);
    // Without a braking term the governor must hold the reference before a lag that the
    // tracking law (k_p = 100) would close faster than the certified approach speed
    // (2.24 m/s here): stop_error_m <= v_c/sqrt(k_p) (`scenario::catch_up`).
    let lag = if governor && case.airframe == Airframe::QuadrotorHierarchical {
        "slow_error_m = 0.08\nstop_error_m = 0.2\n"
    } else {
        ""
    };
    let _ = write!(
        t,
        "\n[governor]\nenabled = {governor}\n{lag}\n[evaluation]\nsettle_s = 4.0\n"
    );
    t
}

/// The airframe's tracking, barrier, vehicle and guard tables, and its envelope radius
/// \[m/s²\] (for the ramp).
fn airframe_text(case: &Case) -> (String, f64) {
    let d = case.design;
    let braking = if matches!(d, Design::Braking | Design::All) {
        "braking_accel_m_s2 = \"auto\"\n"
    } else {
        ""
    };
    let clearance = format!(
        "delta_m2 = {DELTA_M2}\ndelta1_m2 = {}\nblend_band_m2 = 0.5\n",
        2.0 * DELTA_M2
    );
    let quad = "[vehicle]\nmass_kg = 0.6\ninertia_kg_m2 = [0.0008, 0.0008, 0.0014]\n\
                arm_length_m = 0.11\nthrust_coefficient_n_s2 = 2.0e-6\n\
                drag_torque_coefficient_n_m_s2 = 3.2e-8\nmax_rotor_speed_rad_s = 1716.0\n\
                motor_time_constant_s = 0.01\n\n";
    match case.airframe {
        Airframe::QuadrotorDfl => {
            let gains = if matches!(d, Design::Gains | Design::All) {
                format!("time_constant_s = {DFL_TIME_CONSTANT_S}\n")
            } else {
                "mu = 0.05\nq = 8.0\n".to_string()
            };
            (
                format!(
                    "[tracking]\npoles_rad_s = [2.0, 2.0, 2.0, 2.0]\nmax_nominal = 200.0\n\n\
                     [barrier]\n{gains}{braking}{clearance}\n{quad}\
                     [guards]\nmin_thrust_n = 1.18\nmax_tilt_deg = 60.0\n"
                ),
                9.81 - 1.18 / 0.6,
            )
        }
        Airframe::QuadrotorHierarchical => (
            format!(
                "[tracking]\nkp = 100.0\nkd = 30.0\nmax_nominal = 10.0\n\n\
                 [barrier]\nmu = 0.05\n{braking}{clearance}\n{quad}\
                 [guards]\nmin_thrust_n = 0.59\nmax_tilt_deg = 45.0\n\n\
                 [attitude]\nk_r = [1.28, 1.28, 0.0504]\nk_omega = [0.0576, 0.0576, 0.01512]\n\
                 max_rate_deg_s = 1000.0\n"
            ),
            9.81 * 45f64.to_radians().sin(),
        ),
        Airframe::PointMass => (
            format!(
                "[tracking]\nkp = 100.0\nkd = 30.0\nmax_nominal = 10.0\n\n\
                 [barrier]\nmu = 0.05\n{braking}{clearance}\n\
                 [point_mass]\nmax_accel_m_s2 = 8.0\n"
            ),
            8.0,
        ),
        Airframe::Unicycle => (
            format!(
                "[tracking]\nkp = 100.0\nkd = 30.0\nmax_nominal = 30.0\n\n\
                 [barrier]\nmu = 0.05\n{braking}{clearance}\n\
                 [unicycle]\nmin_speed_m_s = 0.1\nmax_speed_m_s = 12.0\nmax_turn_rate_rad_s = 8.0\n"
            ),
            8.0,
        ),
    }
}

/// Loads and flies one case. Every case is loaded with `Certification::Report`, so that a
/// refusal still tells the certified speed; a design that refuses is then not flown.
pub fn run_case(case: &Case) -> Outcome {
    let text = scenario_text(case);
    let name = format!("sweep case {case:?}");
    let scenario = match Scenario::from_toml_with(&text, &name, Certification::Report) {
        Ok(s) => s,
        Err(e) => {
            return Outcome {
                case: *case,
                refused: Some(format!("{}: {}", e.path, e.message)),
                certified_speed_m_s: None,
                flight: None,
            }
        }
    };
    let certified_speed_m_s = scenario.safety.certificate.and_then(|c| {
        (c.limit != cbfly_core::barrier::CertLimit::SearchBound).then_some(c.speed_m_s)
    });
    let refused = scenario.safety.refusal.clone();
    if refused.is_some() && case.design.certification() == Certification::Refuse {
        return Outcome {
            case: *case,
            refused,
            certified_speed_m_s,
            flight: None,
        };
    }
    let records = match closed_loop::run(&scenario, &mut |_| {}) {
        Ok(r) => r,
        Err(e) => {
            return Outcome {
                case: *case,
                refused: Some(format!("{}: {}", e.path, e.message)),
                certified_speed_m_s,
                flight: None,
            }
        }
    };
    let s = summarize(&scenario, &records, 0.0);
    let dt = scenario.dt_s;
    let mut f = Flight {
        min_distance_m: s.min_obstacle_distance_m,
        collisions: s.collisions,
        min_true_h_minus_delta_m2: f64::INFINITY,
        max_tilt_deg: s.max_tilt_deg,
        envelope_left_s: 0.0,
        slowed_s: 0.0,
        time_lost_s: 0.0,
        clear_error_max_m: (s.clear_s > 0.0).then_some(s.tracking_error_clear_max_m),
        filter_active_s: s.filter_active_s,
    };
    for r in &records {
        f.min_true_h_minus_delta_m2 = f.min_true_h_minus_delta_m2.min(r.true_min_h_minus_delta_m2);
        if r.envelope_left {
            f.envelope_left_s += dt;
        }
        if r.governor_scale < 0.999 {
            f.slowed_s += dt;
        }
    }
    if let Some(last) = records.last() {
        use cbfly_core::reference::Reference;
        let planned = scenario.reference.sample(last.t_s).pos_ned_m.x;
        f.time_lost_s = (planned - last.pos_ned_m[0]) / case.speed_m_s;
    }
    Outcome {
        case: *case,
        refused,
        certified_speed_m_s,
        flight: Some(f),
    }
}

/// The sweep's speeds \[m/s\].
pub const SPEEDS_M_S: [f64; 10] = [0.5, 1.0, 2.0, 3.0, 3.5, 4.0, 5.0, 6.0, 8.0, 10.0];
/// The quick sweep's speeds \[m/s\] (among them two that collide with the paper's barrier).
pub const QUICK_SPEEDS_M_S: [f64; 3] = [1.0, 3.5, 8.0];
/// Lateral offsets \[m\].
pub const OFFSETS_M: [f64; 3] = [0.0, 0.5, 1.0];
/// Obstacle counts.
pub const OBSTACLE_COUNTS: [usize; 3] = [1, 3, 8];

/// The grid: every airframe × design × speed × offset × obstacle count (`quick`: fewer
/// speeds, one offset and count, the quadrotors only).
pub fn grid(quick: bool) -> Vec<Case> {
    let airframes: &[Airframe] = if quick {
        &[Airframe::QuadrotorDfl, Airframe::QuadrotorHierarchical]
    } else {
        &[
            Airframe::QuadrotorDfl,
            Airframe::QuadrotorHierarchical,
            Airframe::PointMass,
            Airframe::Unicycle,
        ]
    };
    let speeds: &[f64] = if quick {
        &QUICK_SPEEDS_M_S
    } else {
        &SPEEDS_M_S
    };
    let offsets: &[f64] = if quick { &[0.5] } else { &OFFSETS_M };
    let counts: &[usize] = if quick { &[3] } else { &OBSTACLE_COUNTS };
    let mut cases = Vec::new();
    for &airframe in airframes {
        for design in Design::ALL {
            if !design.applies_to(airframe) {
                continue;
            }
            for &speed_m_s in speeds {
                for &offset_m in offsets {
                    for &obstacles in counts {
                        cases.push(Case {
                            airframe,
                            design,
                            speed_m_s,
                            offset_m,
                            obstacles,
                        });
                    }
                }
            }
        }
    }
    cases
}

/// Flies `cases` on `jobs` threads; `progress(done, total)` after each.
pub fn run_all(
    cases: &[Case],
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<Outcome> {
    parallel_map(cases, jobs, run_case, progress)
}

/// `f` of every item on `jobs` threads (at least one), in the items' order; `progress(done,
/// total)` after each.
fn parallel_map<I: Sync, O: Send + Clone>(
    items: &[I],
    jobs: usize,
    f: impl Fn(&I) -> O + Sync,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Vec<O> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(vec![None; items.len()]);
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let out = f(item);
                results.lock().expect("no panic holds the lock")[i] = Some(out);
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                progress(n, items.len());
            });
        }
    });
    results
        .into_inner()
        .expect("no panic holds the lock")
        .into_iter()
        .map(|o| o.expect("every item ran"))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The helix: Example 4 with one obstacle on the helix, flown faster.

/// The helix's horizontal speeds \[m/s\] (the table that found the problem).
pub const HELIX_SPEEDS_M_S: [f64; 7] = [1.0, 1.8, 2.2, 2.6, 3.0, 3.5, 4.0];

/// Example 4's scenario (host-sim/scenarios/example4-quadrotor-dfl.toml).
const EXAMPLE4: &str = include_str!("../scenarios/example4-quadrotor-dfl.toml");
/// Its barrier lines, which the helix study replaces by each design's.
const EXAMPLE4_BARRIER: &str =
    "time_constant_s = 0.3            # mu2, mu3, mu4 = 3 tau, 3 tau^2, \
     tau^3 (docs/math.md §18.4)\nbraking_accel_m_s2 = \"auto\"      # half what the envelope \
     leaves (docs/math.md §18.1)\n";

/// Example 4 with its helix flown at `speed_m_s` horizontally (ω = v/2 on the 2 m radius),
/// one obstacle on the helix where it passes after two laps and a half (θ = 2.5 + 4π), and
/// 5 s of flight after it, with `design`'s barrier and governor: `paper` is the paper's (20)
/// without the governor, `governor` with it, `all` the recommended barrier.
pub fn helix_scenario_text(speed_m_s: f64, design: Design) -> String {
    let omega = speed_m_s / 2.0;
    let theta = 2.5 + 4.0 * core::f64::consts::PI;
    let t = theta / omega;
    let (n, e, d) = (2.0 * theta.cos(), 2.0 * theta.sin(), -1.0 - 0.5 * t);
    let obstacles =
        format!("[[obstacles]]\ncenter_ned_m = [{n:.4}, {e:.4}, {d:.4}]\nradius_m = 0.5\n");
    let start = EXAMPLE4
        .find("[[obstacles]]")
        .expect("example 4 has obstacles");
    let end = EXAMPLE4.find("[vehicle]").expect("example 4 has a vehicle");
    let barrier = match design {
        Design::All | Design::Gains => "time_constant_s = 0.3\nbraking_accel_m_s2 = \"auto\"\n",
        _ => "mu = 0.05\nq = 8.0\n",
    };
    let governor = matches!(design, Design::Governor | Design::All);
    format!("{}{obstacles}\n{}", &EXAMPLE4[..start], &EXAMPLE4[end..])
        .replace("omega_rad_s = 0.5", &format!("omega_rad_s = {omega}"))
        .replace("duration_s = 35.0", &format!("duration_s = {:.1}", t + 5.0))
        .replace("enabled = true", &format!("enabled = {governor}"))
        .replace(EXAMPLE4_BARRIER, barrier)
}

/// One flight of the helix study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HelixRow {
    /// Horizontal speed \[m/s\].
    pub speed_m_s: f64,
    /// Design (`paper`, `governor` or `all`).
    pub design: Design,
    /// Why cbfly refuses it (the paper's design is flown anyway).
    pub refused: Option<String>,
    /// Closest true distance to the obstacle's centre \[m\].
    pub min_distance_m: f64,
    /// min (h − δ) on the true state \[m²\].
    pub min_true_h_minus_delta_m2: f64,
    /// Largest tilt \[deg\].
    pub max_tilt_deg: f64,
    /// Samples inside the obstacle.
    pub collisions: usize,
    /// How far the reference's clock fell behind, t − τ at the end \[s\].
    pub time_lost_s: f64,
}

/// Flies the helix study: every speed of [`HELIX_SPEEDS_M_S`] × paper, governor, all.
pub fn run_helix(jobs: usize) -> Vec<HelixRow> {
    let cases: Vec<(f64, Design)> = HELIX_SPEEDS_M_S
        .iter()
        .flat_map(|&v| [Design::Paper, Design::Governor, Design::All].map(|d| (v, d)))
        .collect();
    parallel_map(&cases, jobs, |&(v, d)| helix_row(v, d), &|_, _| {})
}

fn helix_row(speed_m_s: f64, design: Design) -> HelixRow {
    let text = helix_scenario_text(speed_m_s, design);
    let mut row = HelixRow {
        speed_m_s,
        design,
        refused: None,
        min_distance_m: f64::NAN,
        min_true_h_minus_delta_m2: f64::NAN,
        max_tilt_deg: f64::NAN,
        collisions: 0,
        time_lost_s: f64::NAN,
    };
    let scenario = match Scenario::from_toml_with(&text, "helix", Certification::Report) {
        Ok(s) => s,
        Err(e) => {
            row.refused = Some(format!("{}: {}", e.path, e.message));
            return row;
        }
    };
    row.refused = scenario.safety.refusal.clone();
    if let Ok(records) = closed_loop::run(&scenario, &mut |_| {}) {
        let s = summarize(&scenario, &records, 0.0);
        row.min_distance_m = s.min_obstacle_distance_m;
        row.min_true_h_minus_delta_m2 = s.min_true_barrier_value;
        row.max_tilt_deg = s.max_tilt_deg;
        row.collisions = s.collisions;
        row.time_lost_s = s.reference_time_lost_s;
    }
    row
}

/// The helix study as a markdown table: a row per speed, a column per design, each cell
/// "min distance / min true h − δ / max tilt / collisions", marked `refused*` where cbfly
/// refuses the configuration (the paper's design is flown anyway to show why).
pub fn helix_markdown(rows: &[HelixRow]) -> String {
    let designs = [Design::Paper, Design::Governor, Design::All];
    let mut t = String::from(
        "## The issue's helix\n\nExample 4 with one obstacle on the helix, flown faster: \
         min distance to the centre [m] / min true h − δ [m²] / max tilt [deg] / collisions / \
         time the reference fell behind [s]. `paper` is the paper's (20) without the governor \
         (what cbfly flew before; cbfly now refuses it where marked `refused:`), `governor` \
         the same barrier with the governor, `all` the recommended barrier.\n\n\
         | speed [m/s] | paper | governor | all |\n|---:|---:|---:|---:|\n",
    );
    for &v in &HELIX_SPEEDS_M_S {
        let _ = write!(t, "| {v:.1} |");
        for d in designs {
            let text = rows
                .iter()
                .find(|r| r.speed_m_s == v && r.design == d)
                .map_or_else(
                    || "–".to_string(),
                    |r| {
                        if r.min_distance_m.is_nan() {
                            return "refused, not flown".to_string();
                        }
                        let mut c = format!(
                            "{:.2} / {:+.2} / {:.0} / {} / {:.1}",
                            r.min_distance_m,
                            r.min_true_h_minus_delta_m2,
                            r.max_tilt_deg,
                            r.collisions,
                            r.time_lost_s
                        );
                        if r.refused.is_some() {
                            c.insert_str(0, "refused: ");
                        }
                        c
                    },
                );
            let _ = write!(t, " {text} |");
        }
        t.push('\n');
    }
    // The refusals that kept a case on the ground, each once.
    let mut reasons: Vec<&str> = rows
        .iter()
        .filter(|r| r.min_distance_m.is_nan())
        .filter_map(|r| r.refused.as_deref())
        .collect();
    reasons.sort_unstable();
    reasons.dedup();
    for r in reasons {
        let _ = write!(t, "\nNot flown: {r}\n");
    }
    t
}

// ---------------------------------------------------------------------------------------------
// Wind: the DFL quadrotor's recommended design in a tailwind through linear drag.

/// The linear drag of the wind study \[N·s/m\] (on the 0.6 kg vehicle: 0.17 m/s² per m/s).
pub const WIND_DRAG_N_S_M: f64 = 0.1;
/// The tailwinds of the wind study \[m/s\], blowing along the line towards the obstacles.
pub const WIND_SPEEDS_M_S: [f64; 7] = [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0];
/// The approach speeds of the wind study \[m/s\].
pub const WIND_APPROACH_M_S: [f64; 3] = [2.0, 5.0, 8.0];

/// A sweep case of the DFL quadrotor's recommended design with drag [`WIND_DRAG_N_S_M`], a
/// tailwind `wind_m_s` and the disturbance observer on (`observer`) or off.
pub fn wind_scenario_text(case: &Case, wind_m_s: f64, observer: bool) -> String {
    let bandwidth = if observer { 10.0 } else { 0.0 };
    scenario_text(case).replace(
        "[vehicle]\n",
        &format!(
            "[vehicle]\nlinear_drag_n_s_m = {WIND_DRAG_N_S_M}\nwind_ned_m_s = [{wind_m_s}, 0.0, 0.0]\n"
        ),
    ) + &format!("\n[disturbance]\nobserver_rad_s = {bandwidth}\n")
}

/// One flight of the wind study: the worst over its offsets (0 and 1 m, three obstacles).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WindRow {
    /// Approach speed \[m/s\].
    pub speed_m_s: f64,
    /// Tailwind \[m/s\].
    pub wind_m_s: f64,
    /// Whether the disturbance observer ran.
    pub observer: bool,
    /// Why cbfly refuses it (the observer-less flights are flown anyway, to show why).
    pub refused: Option<String>,
    /// Whether it was flown (a disturbance beyond the envelope cannot be).
    pub flown: bool,
    /// Closest true distance to an obstacle's centre \[m\].
    pub min_distance_m: f64,
    /// min (h − δ) on the true state \[m²\].
    pub min_true_h_minus_delta_m2: f64,
    /// Samples inside an obstacle.
    pub collisions: usize,
    /// The disturbance bound the plan reserved \[m/s²\].
    pub reserved_m_s2: f64,
}

/// Flies the wind study: every approach speed × tailwind × observer on/off.
pub fn run_wind(jobs: usize) -> Vec<WindRow> {
    let cases: Vec<(f64, f64, bool)> = WIND_APPROACH_M_S
        .iter()
        .flat_map(|&v| {
            WIND_SPEEDS_M_S
                .iter()
                .flat_map(move |&w| [true, false].map(|o| (v, w, o)))
        })
        .collect();
    parallel_map(&cases, jobs, |&(v, w, o)| wind_row(v, w, o), &|_, _| {})
}

fn wind_row(speed_m_s: f64, wind_m_s: f64, observer: bool) -> WindRow {
    let mut row = WindRow {
        speed_m_s,
        wind_m_s,
        observer,
        refused: None,
        flown: false,
        min_distance_m: f64::INFINITY,
        min_true_h_minus_delta_m2: f64::INFINITY,
        collisions: 0,
        reserved_m_s2: f64::NAN,
    };
    for offset_m in [0.0, 1.0] {
        let case = Case {
            airframe: Airframe::QuadrotorDfl,
            design: Design::All,
            speed_m_s,
            offset_m,
            obstacles: 3,
        };
        let text = wind_scenario_text(&case, wind_m_s, observer);
        let scenario = match Scenario::from_toml_with(&text, "wind", Certification::Report) {
            Ok(s) => s,
            Err(e) => {
                row.refused = Some(format!("{}: {}", e.path, e.message));
                continue;
            }
        };
        if scenario.safety.refusal.is_some() {
            row.refused.clone_from(&scenario.safety.refusal);
        }
        row.reserved_m_s2 = scenario.safety.disturbance.max_m_s2;
        if let Ok(records) = closed_loop::run(&scenario, &mut |_| {}) {
            let s = summarize(&scenario, &records, 0.0);
            row.flown = true;
            row.min_distance_m = row.min_distance_m.min(s.min_obstacle_distance_m);
            row.min_true_h_minus_delta_m2 =
                row.min_true_h_minus_delta_m2.min(s.min_true_barrier_value);
            row.collisions += s.collisions;
        }
    }
    row
}

/// The wind study as a markdown table: a row per tailwind, a column per approach speed and
/// observer, each cell "min distance / min true h − δ / collisions", `refused:` where cbfly
/// refuses the configuration (flown anyway), `refused, not flown` where it cannot be flown.
pub fn wind_markdown(rows: &[WindRow]) -> String {
    let mut t = format!(
        "## Wind\n\nThe DFL quadrotor's recommended design (`all`) on the sweep's line, head-on \
         and 1 m beside three obstacles, with linear drag {WIND_DRAG_N_S_M} N·s/m and a \
         tailwind towards the obstacles: min distance to a centre [m] / min true h − δ [m²] / \
         collisions, the worst of both offsets. Without the disturbance observer the barrier \
         sees a braking the vehicle does not get; cbfly refuses that (`refused:`), flown \
         anyway here. With it, the plan reserves c_d (v_ref + |w|)/m of the envelope (the \
         reserve [m/s²] is the last figure) and refuses a wind that leaves nothing to brake \
         with.\n\n| tailwind [m/s] |"
    );
    for &v in &WIND_APPROACH_M_S {
        let _ = write!(t, " {v:.0} m/s, observer | {v:.0} m/s, no observer |");
    }
    t.push_str("\n|---:|");
    for _ in &WIND_APPROACH_M_S {
        t.push_str("---:|---:|");
    }
    t.push('\n');
    for &w in &WIND_SPEEDS_M_S {
        let _ = write!(t, "| {w:.0} |");
        for &v in &WIND_APPROACH_M_S {
            for observer in [true, false] {
                let text = rows
                    .iter()
                    .find(|r| r.speed_m_s == v && r.wind_m_s == w && r.observer == observer)
                    .map_or_else(
                        || "–".to_string(),
                        |r| {
                            if !r.flown {
                                return "refused, not flown".to_string();
                            }
                            let mut c = format!(
                                "{:.2} / {:+.2} / {}",
                                r.min_distance_m, r.min_true_h_minus_delta_m2, r.collisions
                            );
                            if observer {
                                let _ = write!(c, " / {:.1}", r.reserved_m_s2);
                            }
                            if r.refused.is_some() {
                                c.insert_str(0, "refused: ");
                            }
                            c
                        },
                    );
                let _ = write!(t, " {text} |");
            }
        }
        t.push('\n');
    }
    t
}

// Outputs: sweep.json, sweep.md, sweep.svg and sweep.png (`cbfly-sim sweep`).

/// The worst case of one cell of the tables: the cases of one airframe, design and speed
/// over every offset and obstacle count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cell {
    /// Cases flown.
    pub flown: usize,
    /// Cases refused and not flown.
    pub refused: usize,
    /// The smallest min distance to a centre of the flown cases \[m\] (+∞ when none flew).
    pub min_distance_m: f64,
    /// The smallest min (h − δ) on the true state of the flown cases \[m²\] (+∞ when none
    /// flew).
    pub min_true_h_minus_delta_m2: f64,
    /// The most collisions of a flown case.
    pub collisions: usize,
    /// The most time lost by a flown case \[s\] (None when none flew).
    pub time_lost_s: Option<f64>,
    /// The lowest certified speed among the cell's cases \[m/s\] (None when none is known).
    pub certified_speed_m_s: Option<f64>,
    /// The largest tracking error where the path is clear among the flown cases \[m\] (None
    /// when no sample of any flown case was clear).
    pub clear_error_max_m: Option<f64>,
}

impl Cell {
    /// The worst case of the outcomes of `airframe`, `design` at `speed_m_s` (None when the
    /// sweep has no such case).
    pub fn of(
        outcomes: &[Outcome],
        airframe: Airframe,
        design: Design,
        speed_m_s: f64,
    ) -> Option<Cell> {
        let mut cell = Cell {
            flown: 0,
            refused: 0,
            min_distance_m: f64::INFINITY,
            min_true_h_minus_delta_m2: f64::INFINITY,
            collisions: 0,
            time_lost_s: None,
            certified_speed_m_s: None,
            clear_error_max_m: None,
        };
        let cases = outcomes.iter().filter(|o| {
            o.case.airframe == airframe && o.case.design == design && o.case.speed_m_s == speed_m_s
        });
        for o in cases {
            if let Some(v) = o.certified_speed_m_s {
                cell.certified_speed_m_s = Some(cell.certified_speed_m_s.map_or(v, |c| c.min(v)));
            }
            let Some(f) = &o.flight else {
                cell.refused += 1;
                continue;
            };
            cell.flown += 1;
            cell.min_distance_m = cell.min_distance_m.min(f.min_distance_m);
            cell.min_true_h_minus_delta_m2 = cell
                .min_true_h_minus_delta_m2
                .min(f.min_true_h_minus_delta_m2);
            cell.collisions = cell.collisions.max(f.collisions);
            cell.time_lost_s = Some(
                cell.time_lost_s
                    .map_or(f.time_lost_s, |t| t.max(f.time_lost_s)),
            );
            if let Some(e) = f.clear_error_max_m {
                cell.clear_error_max_m = Some(cell.clear_error_max_m.map_or(e, |c| c.max(e)));
            }
        }
        (cell.flown + cell.refused > 0).then_some(cell)
    }

    /// The cell of the safety table: "min distance m / min true h − δ m² / collisions", e.g.
    /// `1.33 / +0.90 / 0`; `refused (≤ 2.40 m/s)` when no case of the cell flew (the
    /// certified speed, when known; `refused at any speed` when it is 0); the flown worst case
    /// then ` (n refused)` when some did.
    pub fn worst_text(&self) -> String {
        if self.flown == 0 {
            return match self.certified_speed_m_s {
                Some(v) if v > 0.0 => format!("refused (≤ {v:.2} m/s)"),
                Some(_) => "refused at any speed".to_string(),
                None => "refused".to_string(),
            };
        }
        let mut t = format!(
            "{:.2} / {:+.2} / {}",
            self.min_distance_m, self.min_true_h_minus_delta_m2, self.collisions
        );
        if self.refused > 0 {
            let _ = write!(t, " ({} refused)", self.refused);
        }
        t
    }

    /// The cell of the time-lost table: the worst time lost \[s\], `–` when no case flew.
    pub fn time_lost_text(&self) -> String {
        // A reference clock that ran a rounding ahead has lost no time (and + 0.0 turns −0 into 0).
        self.time_lost_s
            .map_or_else(|| "–".to_string(), |t| format!("{:.2}", t.max(0.0) + 0.0))
    }

    /// The cell of the tracking table: the worst error where the path is clear \[mm\], `–`
    /// when no sample was clear.
    pub fn clear_error_text(&self) -> String {
        self.clear_error_max_m
            .map_or_else(|| "–".to_string(), |e| format!("{:.1}", e * 1e3))
    }
}

/// The airframes of `outcomes`, in order of first appearance.
pub fn airframes(outcomes: &[Outcome]) -> Vec<Airframe> {
    let mut out: Vec<Airframe> = Vec::new();
    for o in outcomes {
        if !out.contains(&o.case.airframe) {
            out.push(o.case.airframe);
        }
    }
    out
}

/// The speeds flown by `airframe` \[m/s\], ascending, each once.
pub fn speeds_of(outcomes: &[Outcome], airframe: Airframe) -> Vec<f64> {
    let mut speeds: Vec<f64> = outcomes
        .iter()
        .filter(|o| o.case.airframe == airframe)
        .map(|o| o.case.speed_m_s)
        .collect();
    speeds.sort_by(f64::total_cmp);
    speeds.dedup();
    speeds
}

/// The designs of an airframe's columns, in table order.
pub fn designs_of(airframe: Airframe) -> Vec<Design> {
    Design::ALL
        .into_iter()
        .filter(|d| d.applies_to(airframe))
        .collect()
}

/// A design's column header: its name, with " (recommended)" for the airframe's
/// recommended design.
pub fn column_header(airframe: Airframe, design: Design) -> String {
    if Design::recommended(airframe) == design {
        format!("{} (recommended)", design.name())
    } else {
        design.name().to_string()
    }
}

/// The studies beside the grid: the helix and the wind.
#[derive(Debug, Clone, Default)]
pub struct Studies {
    /// [`run_helix`].
    pub helix: Vec<HelixRow>,
    /// [`run_wind`].
    pub wind: Vec<WindRow>,
}

/// sweep.json: `{"quick": …, "cases": N, "outcomes": [every outcome], "helix": […],
/// "wind": […]}`, pretty-printed.
pub fn json(quick: bool, outcomes: &[Outcome], studies: &Studies) -> serde_json::Result<String> {
    #[derive(Serialize)]
    struct Document<'a> {
        quick: bool,
        cases: usize,
        outcomes: &'a [Outcome],
        helix: &'a [HelixRow],
        wind: &'a [WindRow],
    }
    serde_json::to_string_pretty(&Document {
        quick,
        cases: outcomes.len(),
        outcomes,
        helix: &studies.helix,
        wind: &studies.wind,
    })
    .map(|s| s + "\n")
}

/// One markdown table of `airframe`: a row per speed, a column per design, each cell
/// `cell_text` of the cell's worst case (`–` where the sweep has no case).
fn table(outcomes: &[Outcome], airframe: Airframe, cell_text: impl Fn(&Cell) -> String) -> String {
    let designs = designs_of(airframe);
    let mut t = String::from("| speed [m/s] |");
    for &d in &designs {
        let _ = write!(t, " {} |", column_header(airframe, d));
    }
    t.push_str("\n|---:|");
    for _ in &designs {
        t.push_str("---:|");
    }
    t.push('\n');
    for v in speeds_of(outcomes, airframe) {
        let _ = write!(t, "| {v:.1} |");
        for &d in &designs {
            let text = Cell::of(outcomes, airframe, d, v)
                .map_or_else(|| "–".to_string(), |c| cell_text(&c));
            let _ = write!(t, " {text} |");
        }
        t.push('\n');
    }
    t
}

/// sweep.md: per airframe the worst case per speed and design, and the time lost.
pub fn markdown(quick: bool, outcomes: &[Outcome]) -> String {
    let mut t = String::from("# cbfly speed sweep\n\n");
    let _ = writeln!(
        t,
        "{} sweep, {} cases: straight approaches past obstacles every {SPACING_M:.0} m at \
         alternating lateral offsets, flown in process and judged on the plant's true state \
         (docs/safety.md).\n",
        if quick { "Quick" } else { "Full" },
        outcomes.len()
    );
    let _ = writeln!(
        t,
        "Obstacle radius {RADIUS_M:.2} m (`sweep::RADIUS_M`), clearance √δ = √{DELTA_M2} = {:.3} m. \
         A case is safe when it has no collision (no sample inside the radius) and min true \
         h − δ ≥ 0.\n",
        DELTA_M2.sqrt()
    );
    t.push_str(
        "Each cell is the worst case over the offsets and obstacle counts of its airframe, \
         design and speed: min distance to a centre [m] / min true h − δ [m²] / collisions \
         (each the worst of the cell's flown cases). `refused (≤ X m/s)`: cbfly refuses every \
         case of the cell (the barrier is certified up to X m/s; `at any speed`: the \
         configuration itself is refused, docs/math.md §18.2); `(n refused)`: n cases of \
         the cell were refused, the others flown. The baselines (paper, gains, braking) are \
         flown even where cbfly would refuse them.\n",
    );
    // The head-on cases stall in front of the first obstacle (Theorem 1's attractor): their
    // time lost says how long the vehicle waited, not what passing costs.
    let off_path: Vec<Outcome> = outcomes
        .iter()
        .filter(|o| o.case.offset_m > 0.0)
        .cloned()
        .collect();
    for airframe in airframes(outcomes) {
        let _ = write!(
            t,
            "\n## {}\n\n{}\ntime lost [s] (the worst of the cell's flown cases)\n\n{}\n\
             time lost [s] with the obstacles beside the line (offset ≥ 0.5 m; head-on, the \
             vehicle stalls in front of the first obstacle)\n\n{}\ntracking error where the \
             path is clear [mm] (the worst of the cell's flown cases)\n\n{}",
            airframe.name(),
            table(outcomes, airframe, Cell::worst_text),
            table(outcomes, airframe, Cell::time_lost_text),
            table(&off_path, airframe, Cell::time_lost_text),
            table(outcomes, airframe, Cell::clear_error_text),
        );
    }
    t
}

/// The colour of a design's line in the picture.
fn design_color(design: Design) -> &'static str {
    match design {
        Design::Paper => "#d62728",
        Design::Governor => "#1f77b4",
        Design::Gains => "#9467bd",
        Design::Braking => "#ff7f0e",
        Design::All => "#2ca02c",
    }
}

/// The h − δ panel's vertical range \[m²\]: the values are clipped to it.
pub const H_MINUS_DELTA_RANGE_M2: (f64, f64) = (-1.0, 2.0);
/// The distance panel's vertical range \[m\]: the values are clipped to it.
pub const DISTANCE_RANGE_M: (f64, f64) = (0.0, 2.5);

/// The worst case per speed of one design as runs of consecutive flown speeds (a speed
/// where nothing flew breaks the line): (speed, `value` of the cell) clipped to `range`.
fn design_runs(
    outcomes: &[Outcome],
    airframe: Airframe,
    design: Design,
    value: impl Fn(&Cell) -> f64,
    range: (f64, f64),
) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for v in speeds_of(outcomes, airframe) {
        match Cell::of(outcomes, airframe, design, v).filter(|c| c.flown > 0) {
            Some(c) => {
                let y = value(&c).clamp(range.0, range.1);
                runs.last_mut().expect("never empty").push((v, y));
            }
            None if runs.last().is_some_and(|r| !r.is_empty()) => runs.push(Vec::new()),
            None => {}
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// One panel of the picture: a line (and a dot per speed) per design of `airframe`, and
/// the dashed reference `levels` (value, colour, label).
fn sweep_panel(
    outcomes: &[Outcome],
    airframe: Airframe,
    title: &str,
    y_label: &str,
    value: impl Fn(&Cell) -> f64 + Copy,
    range: (f64, f64),
    levels: &[(f64, &'static str, &str)],
) -> Panel {
    let mut panel = Panel::new(
        &format!("{}: {title}", airframe.name()),
        "speed [m/s]",
        y_label,
        false,
    );
    panel.y_range = Some(range);
    panel.legend_outside = true;
    let speeds = speeds_of(outcomes, airframe);
    let (x0, x1) = (
        speeds.first().copied().unwrap_or(0.0),
        speeds.last().copied().unwrap_or(1.0),
    );
    for &(y, color, label) in levels {
        panel.line(&[(x0, y), (x1, y)], color, true, Some(label));
    }
    let dot_r = 0.012 * (x1 - x0).max(1.0);
    for design in designs_of(airframe) {
        let color = design_color(design);
        let label = column_header(airframe, design);
        let runs = design_runs(outcomes, airframe, design, value, range);
        if runs.is_empty() {
            // Still in the legend: nothing of it flew.
            panel.line(&[], color, false, Some(&label));
        }
        for (k, run) in runs.iter().enumerate() {
            panel.line(run, color, false, (k == 0).then_some(label.as_str()));
            for &p in run {
                panel.circle(p, dot_r, color, color, false);
            }
        }
    }
    panel
}

/// `x` with its sign, and a true minus sign (−1, +2).
fn signed(x: f64) -> String {
    format!("{x:+}").replace('-', "−")
}

/// The picture: a row per airframe, min distance to a centre and min true h − δ against
/// speed, the worst case per speed for each design (a gap where every case was refused).
pub fn figure(outcomes: &[Outcome]) -> Vec<Figure> {
    let (h0, h1) = H_MINUS_DELTA_RANGE_M2;
    let (d0, d1) = DISTANCE_RANGE_M;
    airframes(outcomes)
        .into_iter()
        .map(|airframe| {
            let distance = sweep_panel(
                outcomes,
                airframe,
                "min distance to a centre [m]",
                &format!("min distance [m] (clipped to {d0}…{d1})"),
                |c| c.min_distance_m,
                DISTANCE_RANGE_M,
                &[
                    (RADIUS_M, "#000000", "radius"),
                    (DELTA_M2.sqrt(), "#7f7f7f", "clearance √δ"),
                ],
            );
            let h = sweep_panel(
                outcomes,
                airframe,
                "min h − δ (true state) [m²]",
                &format!("min h − δ [m²] (clipped to {}…{})", signed(h0), signed(h1)),
                |c| c.min_true_h_minus_delta_m2,
                H_MINUS_DELTA_RANGE_M2,
                &[(0.0, "#000000", "h − δ = 0")],
            );
            Figure {
                panels: vec![distance, h],
                height: 380.0,
                panel_width: 660.0,
            }
        })
        .collect()
}

/// The line printed per airframe at the end of a sweep: its cases and how many of the
/// recommended design's are safe (no collision, min true h − δ ≥ 0, or refused).
pub fn airframe_lines(outcomes: &[Outcome]) -> Vec<String> {
    airframes(outcomes)
        .into_iter()
        .map(|airframe| {
            let cases: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.case.airframe == airframe)
                .collect();
            let recommended = Design::recommended(airframe);
            let ours: Vec<&&Outcome> = cases
                .iter()
                .filter(|o| o.case.design == recommended)
                .collect();
            let safe = ours.iter().filter(|o| o.safe(0.0)).count();
            format!(
                "{}: {} cases; recommended design {}: {safe}/{} safe",
                airframe.name(),
                cases.len(),
                recommended.name(),
                ours.len()
            )
        })
        .collect()
}

/// The files a sweep writes.
#[derive(Debug, Clone)]
pub struct SweepFiles {
    /// sweep.json.
    pub json: PathBuf,
    /// sweep.md.
    pub markdown: PathBuf,
    /// sweep.svg.
    pub picture_svg: PathBuf,
    /// sweep.png.
    pub picture_png: PathBuf,
}

/// Writes sweep.json, sweep.md, sweep.svg and sweep.png into `dir` (created if needed).
pub fn write_outputs(
    dir: &Path,
    quick: bool,
    outcomes: &[Outcome],
    studies: &Studies,
) -> io::Result<SweepFiles> {
    std::fs::create_dir_all(dir)?;
    let files = SweepFiles {
        json: dir.join("sweep.json"),
        markdown: dir.join("sweep.md"),
        picture_svg: dir.join("sweep.svg"),
        picture_png: dir.join("sweep.png"),
    };
    std::fs::write(
        &files.json,
        json(quick, outcomes, studies).map_err(io::Error::other)?,
    )?;
    let mut md = markdown(quick, outcomes);
    if !studies.helix.is_empty() {
        md.push('\n');
        md.push_str(&helix_markdown(&studies.helix));
    }
    if !studies.wind.is_empty() {
        md.push('\n');
        md.push_str(&wind_markdown(&studies.wind));
    }
    std::fs::write(&files.markdown, md)?;
    let svg = Figure::stack_to_svg(&figure(outcomes));
    std::fs::write(&files.picture_svg, &svg)?;
    let png = crate::png::svg_to_png(&svg, 1.5).map_err(io::Error::other)?;
    std::fs::write(&files.picture_png, png)?;
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DFL: Airframe = Airframe::QuadrotorDfl;
    const HIER: Airframe = Airframe::QuadrotorHierarchical;

    fn flight(distance_m: f64, h_m2: f64, collisions: usize, lost_s: f64) -> Option<Flight> {
        Some(Flight {
            min_distance_m: distance_m,
            collisions,
            min_true_h_minus_delta_m2: h_m2,
            max_tilt_deg: 10.0,
            envelope_left_s: 0.0,
            slowed_s: 0.0,
            time_lost_s: lost_s,
            clear_error_max_m: None,
            filter_active_s: 1.0,
        })
    }

    fn outcome(
        airframe: Airframe,
        design: Design,
        speed_m_s: f64,
        offset_m: f64,
        flight: Option<Flight>,
        certified_speed_m_s: Option<f64>,
    ) -> Outcome {
        Outcome {
            case: Case {
                airframe,
                design,
                speed_m_s,
                offset_m,
                obstacles: 3,
            },
            refused: flight.is_none().then(|| "refused".to_string()),
            certified_speed_m_s,
            flight,
        }
    }

    /// Two speeds of the DFL quadrotor and one of the hierarchical one, with worst cases,
    /// refusals and a mixed cell.
    fn sample() -> Vec<Outcome> {
        vec![
            // paper at 1 m/s: the worst of each figure comes from different cases.
            outcome(DFL, Design::Paper, 1.0, 0.0, flight(1.5, 0.9, 0, 0.1), None),
            outcome(
                DFL,
                Design::Paper,
                1.0,
                0.5,
                flight(1.333, 1.2, 2, 0.3),
                None,
            ),
            // paper at 3.5 m/s: h − δ below zero.
            outcome(
                DFL,
                Design::Paper,
                3.5,
                0.0,
                flight(0.7, -3.384, 1, 0.0),
                None,
            ),
            // all at 1 m/s flies; at 3.5 m/s every case is refused.
            outcome(
                DFL,
                Design::All,
                1.0,
                0.0,
                flight(1.2, 0.5, 0, 2.0),
                Some(4.0),
            ),
            outcome(DFL, Design::All, 3.5, 0.0, None, Some(2.4)),
            outcome(DFL, Design::All, 3.5, 0.5, None, Some(3.1)),
            // governor on the hierarchical quadrotor: one refused, one flown; paper refused
            // without a certified speed.
            outcome(HIER, Design::Governor, 1.0, 0.0, None, Some(0.8)),
            outcome(
                HIER,
                Design::Governor,
                1.0,
                0.5,
                flight(1.1, 0.25, 0, 0.5),
                None,
            ),
            outcome(HIER, Design::Paper, 1.0, 0.0, None, None),
        ]
    }

    fn cell(o: &[Outcome], a: Airframe, d: Design, v: f64) -> Cell {
        Cell::of(o, a, d, v).expect("the sample has the cell")
    }

    #[test]
    fn a_cell_is_the_worst_of_each_figure_over_its_cases() {
        let o = sample();
        let c = cell(&o, DFL, Design::Paper, 1.0);
        assert_eq!((c.flown, c.refused), (2, 0));
        assert_eq!(c.worst_text(), "1.33 / +0.90 / 2");
        assert_eq!(c.time_lost_text(), "0.30");
        assert_eq!(
            cell(&o, DFL, Design::Paper, 3.5).worst_text(),
            "0.70 / -3.38 / 1"
        );
        assert_eq!(Cell::of(&o, DFL, Design::Gains, 1.0), None);
    }

    #[test]
    fn refused_cells_name_the_lowest_certified_speed_or_just_refused() {
        let o = sample();
        let all = cell(&o, DFL, Design::All, 3.5);
        assert_eq!(all.worst_text(), "refused (≤ 2.40 m/s)");
        assert_eq!(all.time_lost_text(), "–");
        assert_eq!(cell(&o, HIER, Design::Paper, 1.0).worst_text(), "refused");
        let none = vec![outcome(DFL, Design::Governor, 1.0, 0.0, None, Some(0.0))];
        assert_eq!(
            cell(&none, DFL, Design::Governor, 1.0).worst_text(),
            "refused at any speed"
        );
        let mixed = cell(&o, HIER, Design::Governor, 1.0);
        assert_eq!(mixed.worst_text(), "1.10 / +0.25 / 0 (1 refused)");
        assert_eq!(mixed.time_lost_text(), "0.50");
    }

    #[test]
    fn the_markdown_has_a_table_per_airframe_with_the_recommended_column_marked() {
        let md = markdown(false, &sample());
        assert!(md.contains("Full sweep, 9 cases"), "{md}");
        assert!(
            md.contains("radius 0.50 m") && md.contains("√0.9 = 0.949 m"),
            "{md}"
        );
        assert!(
            md.contains("no collision") && md.contains("h − δ ≥ 0"),
            "{md}"
        );
        let dfl_header = "| speed [m/s] | paper | governor | gains | braking | all (recommended) |";
        let hier_header = "| speed [m/s] | paper | governor (recommended) | braking | all |";
        // Each header four times: safety, time lost, time lost off the path, clear error.
        assert_eq!(md.matches(dfl_header).count(), 4, "{md}");
        assert_eq!(md.matches(hier_header).count(), 4, "{md}");
        assert_eq!(md.matches("time lost [s]").count(), 4, "{md}");
        assert_eq!(
            md.matches("tracking error where the path is clear").count(),
            2
        );
        // Time lost at 1 m/s: every case (the head-on `all` case lost 2 s), then only the
        // cases beside the line (the head-on cases are left out).
        assert!(md.contains("| 1.0 | 0.30 | – | – | – | 2.00 |"), "{md}");
        assert!(md.contains("| 1.0 | 0.30 | – | – | – | – |"), "{md}");
        assert!(md.find("## quadrotor-dfl") < md.find("## quadrotor-hierarchical"));
        assert!(
            md.contains("| 1.0 | 1.33 / +0.90 / 2 | – | – | – | 1.20 / +0.50 / 0 |"),
            "{md}"
        );
        assert!(
            md.contains("| 3.5 | 0.70 / -3.38 / 1 | – | – | – | refused (≤ 2.40 m/s) |"),
            "{md}"
        );
        assert!(md.contains("| 3.5 | 0.00 | – | – | – | – |"), "{md}");
        assert!(
            md.contains("| 1.0 | refused | 1.10 / +0.25 / 0 (1 refused) | – | – |"),
            "{md}"
        );
        // Deterministic: the same outcomes give the same text.
        assert_eq!(md, markdown(false, &sample()));
    }

    #[test]
    fn the_helix_table_marks_refusals_and_names_what_kept_a_case_on_the_ground() {
        let flown = HelixRow {
            speed_m_s: 1.0,
            design: Design::Paper,
            refused: Some("certified only up to 0.57 m/s".to_string()),
            min_distance_m: 1.143,
            min_true_h_minus_delta_m2: 0.97,
            max_tilt_deg: 34.2,
            collisions: 0,
            time_lost_s: 0.0,
        };
        let grounded = HelixRow {
            speed_m_s: 4.0,
            design: Design::All,
            refused: Some("the reference accelerates by up to 8.00 m/s^2".to_string()),
            min_distance_m: f64::NAN,
            min_true_h_minus_delta_m2: f64::NAN,
            max_tilt_deg: f64::NAN,
            collisions: 0,
            time_lost_s: f64::NAN,
        };
        let md = helix_markdown(&[flown, grounded]);
        assert!(
            md.contains("| 1.0 | refused: 1.14 / +0.97 / 34 / 0 / 0.0 | – | – |"),
            "{md}"
        );
        assert!(md.contains("| 4.0 | – | – | refused, not flown |"), "{md}");
        assert!(md.contains("Not flown: the reference accelerates by up to 8.00 m/s^2"));
        assert!(!md.contains("NaN"), "{md}");
    }

    #[test]
    fn the_helix_study_replaces_example_4s_barrier() {
        let paper = helix_scenario_text(3.5, Design::Paper);
        assert!(paper.contains("mu = 0.05\nq = 8.0\n") && !paper.contains("\ntime_constant_s"));
        assert!(paper.contains("enabled = false") && paper.contains("omega_rad_s = 1.75"));
        let all = helix_scenario_text(3.5, Design::All);
        assert!(all.contains("time_constant_s = 0.3\n") && all.contains("enabled = true"));
    }

    #[test]
    fn the_wind_table_marks_refusals_and_the_reserve() {
        let row = |wind_m_s, observer, flown, refused: bool| WindRow {
            speed_m_s: 2.0,
            wind_m_s,
            observer,
            refused: refused.then(|| "refused".to_string()),
            flown,
            min_distance_m: 1.334,
            min_true_h_minus_delta_m2: 0.88,
            collisions: 0,
            reserved_m_s2: 1.25,
        };
        let md = wind_markdown(&[
            row(5.0, true, true, false),
            row(5.0, false, true, true),
            row(30.0, true, false, true),
        ]);
        assert!(
            md.contains("| 5 | 1.33 / +0.88 / 0 / 1.2 | refused: 1.33 / +0.88 / 0 | – |"),
            "{md}"
        );
        assert!(md.contains("| 30 | refused, not flown | – |"), "{md}");
    }

    #[test]
    fn the_json_holds_every_outcome() {
        let o = sample();
        let v: serde_json::Value =
            serde_json::from_str(&json(true, &o, &Studies::default()).unwrap()).unwrap();
        assert_eq!(v["quick"], true);
        assert_eq!(v["cases"], 9);
        let outcomes = v["outcomes"].as_array().unwrap();
        assert_eq!(outcomes.len(), 9);
        assert_eq!(outcomes[0]["airframe"], "quadrotor-dfl");
        assert_eq!(outcomes[0]["design"], "paper");
        assert_eq!(outcomes[1]["flight"]["collisions"], 2);
        assert!(outcomes[4]["flight"].is_null());
        assert_eq!(outcomes[4]["certified_speed_m_s"], 2.4);
    }

    #[test]
    fn a_speed_where_nothing_flew_breaks_the_line_and_values_are_clipped() {
        let o = vec![
            outcome(DFL, Design::Gains, 1.0, 0.0, flight(1.0, 0.5, 0, 0.0), None),
            outcome(
                DFL,
                Design::Gains,
                2.0,
                0.0,
                flight(1.0, -30.0, 0, 0.0),
                None,
            ),
            outcome(DFL, Design::Gains, 3.0, 0.0, None, None),
            outcome(DFL, Design::Gains, 4.0, 0.0, flight(1.0, 5.0, 0, 0.0), None),
        ];
        let runs = design_runs(
            &o,
            DFL,
            Design::Gains,
            |c| c.min_true_h_minus_delta_m2,
            H_MINUS_DELTA_RANGE_M2,
        );
        assert_eq!(runs, vec![vec![(1.0, 0.5), (2.0, -1.0)], vec![(4.0, 2.0)]]);
    }

    #[test]
    fn the_picture_has_a_row_per_airframe_and_every_design_in_the_legend() {
        let o = sample();
        let rows = figure(&o);
        assert_eq!(rows.len(), 2);
        assert!(rows.iter().all(|r| r.panels.len() == 2));
        assert!(rows[0].panels[0].title.starts_with("quadrotor-dfl"));
        let svg = Figure::stack_to_svg(&rows);
        for label in [
            ">all (recommended)<",
            ">governor (recommended)<",
            ">gains<",
            ">radius<",
            ">clearance √δ<",
            ">h − δ = 0<",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
        assert!(svg.contains("clipped to −1…+2"));
    }

    #[test]
    fn the_summary_counts_the_recommended_design_s_safe_cases() {
        let mut o = sample();
        // A colliding case of the DFL quadrotor's recommended design.
        o.push(outcome(
            DFL,
            Design::All,
            1.0,
            0.5,
            flight(0.4, 0.1, 3, 0.0),
            None,
        ));
        let lines = airframe_lines(&o);
        // all: one safe flight, one collision, two refusals (safe: not flown).
        assert_eq!(
            lines[0],
            "quadrotor-dfl: 7 cases; recommended design all: 3/4 safe"
        );
        assert_eq!(
            lines[1],
            "quadrotor-hierarchical: 3 cases; recommended design governor: 2/2 safe"
        );
    }

    #[test]
    fn every_case_keeps_the_clearance_of_the_tables() {
        for case in grid(true) {
            let t = scenario_text(&case);
            assert!(t.contains("delta_m2 = 0.9\ndelta1_m2 = 1.8\n"), "{t}");
            assert!(t.contains(&format!("radius_m = {RADIUS_M}\n")), "{t}");
        }
    }
}
