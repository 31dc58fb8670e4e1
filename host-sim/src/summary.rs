//! The run's summary (summary.json): the keys every run reports (docs/outputs.md), plus the figures the tests
//! and the docs quote. Pure: computed from the records and the scenario.
//!
//! Definitions:
//! - `min_obstacle_distance_m`: min over time of the distance to the nearest obstacle's centre
//!   (axis for a cylinder), the quantity of the paper's Figs. 1–2 (c, d);
//!   `min_surface_distance_m` subtracts each obstacle's physical radius.
//! - `min_barrier_value`: min over time and obstacles of h − δ (≥ 0 in the certified set);
//!   `min_h_minus_delta1_m2` the same against the working level δ₁.
//! - `min_guaranteed_distance_m`: min over time of Remark 4's bound — the distance to the
//!   active obstacle's centre that h ≥ δ implies at the current state. While
//!   `min_barrier_value` ≥ 0 the vehicle is never closer than this, whatever the tolerances.
//! - `collisions`: samples inside an obstacle's physical radius.
//! - `tracking_rmse_m`: RMS of ‖p − p_ref‖ over the whole run, transient included.
//! - "clear" samples: t ≥ `evaluation.settle_s`, the filter idle for the last `settle_s`, and
//!   the reference itself outside every obstacle's working basin √δ₁ (+ the blend band):
//!   where the paper expects plain tracking. `tracking_error_clear_max_m` and
//!   `tracking_rmse_clear_m` are taken over those.
//! - `min_true_barrier_value`: min over time and obstacles of h − δ on the plant's true state
//!   (the filter's barrier, braking term included): what the safety claims are judged by.
//! - `min_clearance_margin_m`: min over time and obstacles of the plant's true distance to the
//!   obstacle's centre (axis for a cylinder) minus its clearance √δ: ≥ 0 when the vehicle
//!   never came inside the clearance the scenario claims, < 0 by how far it did.
//! - `governor_slowed_s`, `reference_time_lost_s`: how long the governor ran the reference
//!   slower than planned, and how far the reference's clock fell behind (t − τ at the end).
//! - `stall_s`: the longest stretch with the filter active, speed below 0.05 m/s and the
//!   reference more than 0.25 m away — Theorem 1's attractor set 𝒜 (docs/math.md §10).

use serde::Serialize;

use crate::closed_loop::Record;
use crate::scenario::Scenario;

/// summary.json.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Airframe.
    pub airframe: String,
    /// How the firmware was reached (`inproc` here).
    pub transport: String,
    /// Simulated duration \[s\].
    pub duration_s: f64,
    /// Control ticks run.
    pub ticks: usize,
    /// Control period \[s\].
    pub dt_s: f64,
    /// See the module documentation.
    pub min_obstacle_distance_m: f64,
    /// See the module documentation.
    pub min_surface_distance_m: f64,
    /// min over time of h − δ \[m²\].
    pub min_barrier_value: f64,
    /// min over time of h − δ₁ \[m²\].
    pub min_h_minus_delta1_m2: f64,
    /// min over time of the distance to the active obstacle's centre that the certificate
    /// h ≥ δ guarantees (Remark 4) \[m\].
    pub min_guaranteed_distance_m: f64,
    /// Samples inside an obstacle's physical radius.
    pub collisions: usize,
    /// RMS tracking error over the run \[m\].
    pub tracking_rmse_m: f64,
    /// RMS tracking error over the clear samples \[m\].
    pub tracking_rmse_clear_m: f64,
    /// Largest tracking error over the clear samples \[m\].
    pub tracking_error_clear_max_m: f64,
    /// Time counted as clear \[s\].
    pub clear_s: f64,
    /// Time with the filter acting \[s\].
    pub filter_active_s: f64,
    /// Time with ‖u*‖ at its limit \[s\].
    pub nominal_limited_s: f64,
    /// Time with the mixer saturated \[s\].
    pub saturated_s: f64,
    /// Longest stall \[s\].
    pub stall_s: f64,
    /// Largest tilt \[deg\] (quadrotors).
    pub max_tilt_deg: f64,
    /// Control deadlines missed (none in process: the loop runs on simulated time).
    pub deadline_misses: u64,
    /// Malformed frames dropped (no link in process).
    pub link_errors: u64,
    /// Wall-clock time of the closed loop \[s\].
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub realtime_factor: f64,
    /// min over time of h − δ evaluated on the plant's true state (position, velocity, and for
    /// the DFL quadrotor the true acceleration and jerk) \[m²\]: the safety claim's figure.
    pub min_true_barrier_value: f64,
    /// See the module documentation \[m\].
    pub min_clearance_margin_m: f64,
    /// The certified approach speed \[m/s\] (docs/math.md §18.2); null when nothing limits it
    /// below the search bound or there are no obstacles.
    pub certified_speed_m_s: Option<f64>,
    /// What limits a faster certified approach (null with `certified_speed_m_s`).
    pub certified_limit: Option<String>,
    /// Time the governor ran the reference slower than planned \[s\].
    pub governor_slowed_s: f64,
    /// How far the reference's own clock fell behind the wall of the run, t − τ at the end \[s\].
    pub reference_time_lost_s: f64,
    /// Time the vehicle spent outside its acceleration envelope (a guard, the mixer or the
    /// actuators limited it) \[s\].
    pub envelope_left_s: f64,
    /// Scenario warnings.
    pub warnings: Vec<String>,
    /// What the firmware reported (SITL transports; absent for the reference loop).
    pub firmware: Option<FirmwareSummary>,
    /// Why the run stopped early (the records up to then are written); absent when it ran to
    /// the end.
    pub error: Option<String>,
}

/// The firmware's side of a SITL run.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FirmwareSummary {
    /// What flew: `cbfly-fw (host)`, or `cbfly-mcu on QEMU mps2-an386 (Cortex-M4F)`.
    pub runs_on: String,
    /// `lockstep` or `realtime`.
    pub timing: String,
    /// Ticks the firmware ran (its own counter, set-up tick included).
    pub ticks: u64,
    /// Real-time ticks that ended after their next deadline (the firmware's count).
    pub deadline_misses: u64,
    /// Largest tick compute time \[µs\] (from the tick's start to its actuator message).
    pub max_compute_us: f64,
    /// Mean tick compute time \[µs\].
    pub mean_compute_us: f64,
    /// Ticks whose compute time was longer than the control period (the firmware's report).
    pub compute_overruns: u64,
    /// Frames the firmware dropped on the simulator link.
    pub link_errors: u64,
    /// Frames the simulator dropped from the firmware.
    pub sim_link_errors: u64,
    /// Real time: simulator steps that started more than a period late.
    pub sim_late_steps: u64,
    /// Real time: the largest lateness of a simulator step \[µs\].
    pub sim_max_late_us: f64,
}

/// The governor counts as slowing below this rate of the reference's clock.
pub const GOVERNOR_FULL_SPEED: f64 = 0.999;

/// Longest stall condition: speed below this \[m/s\]…
pub const STALL_SPEED_M_S: f64 = 0.05;
/// …with the reference at least this far away \[m\]…
pub const STALL_ERROR_M: f64 = 0.25;

/// Computes the summary of `records` (one per tick) of `scenario`.
pub fn summarize(scenario: &Scenario, records: &[Record], wall_time_s: f64) -> Summary {
    let mut acc = Accumulator::new(scenario);
    for r in records {
        acc.push(r);
    }
    acc.finish(wall_time_s)
}

/// The summary built one record at a time, in constant memory: what [`summarize`] folds over
/// a run's records, and what `cbfly-sim sitl` feeds every tick of an unbounded flight while it
/// keeps only a decimated trajectory.
#[derive(Debug, Clone)]
pub struct Accumulator<'s> {
    scenario: &'s Scenario,
    s: Summary,
    sq: f64,
    tracked: usize,
    sq_clear: f64,
    n_clear: usize,
    idle_s: f64,
    stall_run: f64,
    last: Option<(f64, f64)>,
}

impl<'s> Accumulator<'s> {
    /// Nothing summarized yet.
    pub fn new(scenario: &'s Scenario) -> Self {
        let mut s = Summary {
            scenario: scenario.name().to_string(),
            airframe: scenario.airframe.name().to_string(),
            transport: "inproc".into(),
            duration_s: 0.0,
            ticks: 0,
            dt_s: scenario.dt_s,
            min_obstacle_distance_m: f64::INFINITY,
            min_surface_distance_m: f64::INFINITY,
            min_barrier_value: f64::INFINITY,
            min_h_minus_delta1_m2: f64::INFINITY,
            min_guaranteed_distance_m: f64::INFINITY,
            collisions: 0,
            tracking_rmse_m: 0.0,
            tracking_rmse_clear_m: 0.0,
            tracking_error_clear_max_m: 0.0,
            clear_s: 0.0,
            filter_active_s: 0.0,
            nominal_limited_s: 0.0,
            saturated_s: 0.0,
            stall_s: 0.0,
            max_tilt_deg: 0.0,
            deadline_misses: 0,
            link_errors: 0,
            firmware: None,
            error: None,
            wall_time_s: 0.0,
            realtime_factor: 0.0,
            min_true_barrier_value: f64::INFINITY,
            min_clearance_margin_m: f64::INFINITY,
            certified_speed_m_s: None,
            certified_limit: None,
            governor_slowed_s: 0.0,
            reference_time_lost_s: 0.0,
            envelope_left_s: 0.0,
            warnings: scenario.warnings.clone(),
        };
        if let Some(c) = scenario.safety.certificate {
            if c.limit != cbfly_core::barrier::CertLimit::SearchBound {
                s.certified_speed_m_s = Some(c.speed_m_s);
                s.certified_limit = Some(c.limit.reason().to_string());
            }
        }
        Self {
            scenario,
            s,
            sq: 0.0,
            tracked: 0,
            sq_clear: 0.0,
            n_clear: 0,
            idle_s: 0.0,
            stall_run: 0.0,
            last: None,
        }
    }

    /// Records pushed so far.
    pub fn records(&self) -> usize {
        self.s.ticks
    }

    /// Records with a tracking error (a reference to track: a finite ‖p − p_ref‖).
    pub fn tracked_records(&self) -> usize {
        self.tracked
    }

    /// Records counted as clear (module documentation).
    pub fn clear_records(&self) -> usize {
        self.n_clear
    }

    /// Adds the next tick's record.
    pub fn push(&mut self, r: &Record) {
        let scenario = self.scenario;
        let dt = scenario.dt_s;
        let settle = scenario.file.evaluation.settle_s;
        let band = scenario.file.barrier.blend_band_m2.max(0.0);
        let s = &mut self.s;
        s.ticks += 1;
        s.duration_s = r.t_s;
        s.min_obstacle_distance_m = s.min_obstacle_distance_m.min(r.obstacle_distance_m);
        s.min_surface_distance_m = s.min_surface_distance_m.min(r.surface_distance_m);
        s.min_barrier_value = s.min_barrier_value.min(r.min_h_minus_delta_m2);
        s.min_h_minus_delta1_m2 = s.min_h_minus_delta1_m2.min(r.min_h_minus_delta1_m2);
        s.min_guaranteed_distance_m = s.min_guaranteed_distance_m.min(r.guaranteed_distance_m);
        if r.surface_distance_m < 0.0 {
            s.collisions += 1;
        }
        let e = r.tracking_error_m();
        if e.is_finite() {
            self.sq += e * e;
            self.tracked += 1;
        }
        if r.filter_active {
            s.filter_active_s += dt;
            self.idle_s = 0.0;
        } else {
            self.idle_s += dt;
        }
        if r.nominal_limited {
            s.nominal_limited_s += dt;
        }
        if r.saturated {
            s.saturated_s += dt;
        }
        s.min_true_barrier_value = s.min_true_barrier_value.min(r.true_min_h_minus_delta_m2);
        let true_pos_ned_m = r.pos_ned_m.into();
        for o in &scenario.obstacles {
            let margin_m = o.obstacle.offset(&true_pos_ned_m).norm() - o.obstacle.delta_m2().sqrt();
            s.min_clearance_margin_m = s.min_clearance_margin_m.min(margin_m);
        }
        if r.governor_scale < GOVERNOR_FULL_SPEED {
            s.governor_slowed_s += dt;
        }
        if r.envelope_left {
            s.envelope_left_s += dt;
        }
        s.max_tilt_deg = s.max_tilt_deg.max(r.tilt_deg);
        let reference_clear = scenario.obstacles.iter().all(|o| {
            let d = o.obstacle.offset(&r.ref_pos_ned_m.into()).norm();
            d > (o.obstacle.delta1_m2() + band).sqrt()
        });
        if r.t_s >= settle && self.idle_s >= settle && reference_clear && e.is_finite() {
            s.clear_s += dt;
            self.n_clear += 1;
            self.sq_clear += e * e;
            s.tracking_error_clear_max_m = s.tracking_error_clear_max_m.max(e);
        }
        if r.filter_active && r.speed_m_s < STALL_SPEED_M_S && e > STALL_ERROR_M {
            self.stall_run += dt;
            s.stall_s = s.stall_s.max(self.stall_run);
        } else {
            self.stall_run = 0.0;
        }
        self.last = Some((r.t_s, r.reference_time_s));
    }

    /// The summary so far, with the loop's wall-clock time.
    pub fn finish(&self, wall_time_s: f64) -> Summary {
        let mut s = self.s.clone();
        s.wall_time_s = wall_time_s;
        if let Some((t_s, reference_time_s)) = self.last {
            s.tracking_rmse_m = (self.sq / self.tracked.max(1) as f64).sqrt();
            s.reference_time_lost_s = t_s - reference_time_s;
        }
        if self.n_clear > 0 {
            s.tracking_rmse_clear_m = (self.sq_clear / self.n_clear as f64).sqrt();
        }
        if wall_time_s > 0.0 {
            s.realtime_factor = s.duration_s / wall_time_s;
        }
        s
    }
}
