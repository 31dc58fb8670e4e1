//! The stepping core every SITL loop shares (lockstep and real-time `cbfly-sim run`, and
//! `cbfly-sim sitl`): one control period k is
//!
//! 1. the sensor set, at simulator time `T0_US + k·dt`: OBSTACLE_DISTANCE_3D for each sphere
//!    within the sensor's range, HIL_STATE_QUATERNION, ODOMETRY, HIL_GPS (5 Hz) and
//!    **HIL_SENSOR last** (PX4's simulator interface, docs/architecture.md §2);
//!    — batched by the link into one write, handed to the transport before the wait;
//! 2. the firmware's answer ([`Answer`]): in lockstep the HIL_ACTUATOR_CONTROLS stamped with
//!    the same time (and the tick's DEBUG_FLOAT_ARRAY diagnostics just before it), waited for
//!    up to [`FIRMWARE_TIMEOUT`]; in real time whatever arrived last;
//! 3. the tick's [`Record`]: the plant's state with the firmware's diagnostics (the plant's
//!    side, with the true barrier margin and the nearest obstacle, is computed while the
//!    firmware works on the sensors: it does not depend on the answer);
//! 4. the plant stepped by dt with the 16 actuator channels.
//!
//! While the firmware says it is disarmed (HIL_ACTUATOR_CONTROLS `mode` without
//! MAV_MODE_FLAG_SAFETY_ARMED), or (real time) before its first answer, it runs no controller, so the record's controller fields
//! (reference, commands, barrier values, guaranteed distance) are NaN, not measured, rather
//! than the zeros of an empty diagnostics array.

use std::time::{Duration, Instant};

use cbfly_link::diag::TickDiagnostics;
use cbfly_link::geo::LocalFrame;
use cbfly_link::messages::{DebugFloatArray, HilActuatorControls, ObstacleDistance3d};
use nalgebra::Vector3;

use super::faults::{FaultStage, Out, StateFault};
use super::link::{Link, SitlError};
use super::plant::SitlPlant;
use super::process::Running;
use super::sensors;
use crate::closed_loop::{Record, TrueBarrier};
use crate::scenario::{Scenario, ScenarioObstacle};

/// How long the firmware may go without answering before the run fails.
pub const FIRMWARE_TIMEOUT: Duration = Duration::from_secs(5);
/// Simulator time at t = 0 \[µs\].
pub const T0_US: u64 = 1_000_000;
/// MAV_MODE_FLAG_SAFETY_ARMED in HIL_ACTUATOR_CONTROLS `mode`.
const MODE_ARMED: u8 = 128;

/// What the firmware reported.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FirmwareReport {
    /// Frames the firmware dropped on the simulator link.
    pub link_errors: u32,
    /// Frames the simulator dropped from the firmware.
    pub sim_link_errors: u32,
    /// Real-time deadline misses the firmware counted.
    pub deadline_misses: u32,
    /// Ticks the firmware ran.
    pub ticks: u32,
    /// Largest tick compute time the firmware reported \[µs\].
    pub max_compute_us: f64,
    /// Mean tick compute time \[µs\].
    pub mean_compute_us: f64,
    /// Ticks whose compute time the firmware reported as longer than the control period.
    pub compute_overruns: u32,
    /// Steps that started more than one period late (real time, and `cbfly-sim sitl`'s
    /// pacing).
    pub sim_late_steps: u32,
    /// The largest lateness of a step \[µs\].
    pub sim_max_late_us: f64,
}

/// How a step takes the firmware's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Lockstep: wait for the HIL_ACTUATOR_CONTROLS stamped with the step's time.
    Matching,
    /// Real time: whatever arrived last, without waiting.
    Latest,
}

/// The shared stepping core (module header), with the firmware's counters.
pub struct Stepper<'s> {
    s: &'s Scenario,
    home: LocalFrame,
    truth: TrueBarrier,
    dt_us: u64,
    gps_every: u64,
    answer: Answer,
    inject_faults_every: Option<u64>,
    controls: [f32; 16],
    diag: TickDiagnostics,
    armed: Option<bool>,
    last_answer: Option<Instant>,
    compute_total_us: f64,
    compute_n: u64,
    round_trips_ns: Option<Vec<u32>>,
    faults: Option<FaultStage>,
    /// The firmware's counters so far.
    pub report: FirmwareReport,
}

impl<'s> Stepper<'s> {
    /// A core for `s`, sensing about `home`; `inject_faults_every`: see
    /// [`super::bridge::SitlOptions::inject_faults_every`].
    pub fn new(
        s: &'s Scenario,
        home: LocalFrame,
        answer: Answer,
        inject_faults_every: Option<u64>,
    ) -> Result<Self, String> {
        let truth =
            TrueBarrier::for_scenario(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
        Ok(Self {
            s,
            home,
            truth,
            dt_us: (s.dt_s * 1e6).round() as u64,
            gps_every: ((1.0 / s.dt_s) / 5.0).round().max(1.0) as u64,
            answer,
            inject_faults_every: inject_faults_every.filter(|&n| n > 0),
            controls: [0.0; 16],
            diag: TickDiagnostics::default(),
            armed: None,
            last_answer: None,
            compute_total_us: 0.0,
            compute_n: 0,
            round_trips_ns: None,
            faults: None,
            report: FirmwareReport::default(),
        })
    }

    /// Simulator time of period `k` (−1: the set-up tick before t = 0) \[µs\].
    pub fn time_us(&self, k: i64) -> u64 {
        (T0_US as i64 + k * self.dt_us as i64) as u64
    }

    /// From now on, times every step's round trip: from handing the sensor set to the
    /// transport to having the firmware's answer (lockstep; in real time, the poll). Room for
    /// `capacity` steps is made at once.
    pub fn record_round_trips(&mut self, capacity: usize) {
        self.round_trips_ns = Some(Vec::with_capacity(capacity));
    }

    /// The round trips recorded so far \[ns\] (empty when not asked for), and stops recording.
    pub fn take_round_trips_ns(&mut self) -> Vec<u32> {
        self.round_trips_ns.take().unwrap_or_default()
    }

    /// From now on, passes the state messages through a fault-injecting stage
    /// ([`super::faults`]).
    pub fn inject_state_fault(&mut self, fault: StateFault) {
        self.faults = Some(FaultStage::new(fault));
    }

    /// The periods the state-fault stage touched (`None` without one).
    pub fn state_faults_injected(&self) -> Option<u64> {
        self.faults.as_ref().map(|f| f.injected)
    }

    /// Whether the firmware's last answer said it is armed (`None` before any).
    pub fn armed(&self) -> Option<bool> {
        self.armed
    }

    /// Sends the sensor set of period `k` at `t_us`, HIL_SENSOR last (through the
    /// state-fault stage, when there is one).
    pub fn send_sensors(
        &mut self,
        link: &mut Link,
        plant: &SitlPlant,
        t_us: u64,
        k: u64,
    ) -> Result<(), String> {
        let (s, home) = (self.s, &self.home);
        let st = plant.true_state(t_us);
        let range = s.sensor_range_m();
        let p = Vector3::from(st.pos_ned_m);
        for (i, o) in s.obstacles.iter().enumerate() {
            if is_sphere(o) && o.obstacle.offset(&p).norm() <= range {
                let c = o.obstacle.center_ned_m();
                link.send(&ObstacleDistance3d {
                    time_boot_ms: (t_us / 1000) as u32,
                    x: c.x as f32,
                    y: c.y as f32,
                    z: c.z as f32,
                    min_distance: 0.0,
                    max_distance: if range.is_finite() {
                        range as f32
                    } else {
                        f32::MAX
                    },
                    obstacle_id: i as u16,
                    sensor_type: 4, // MAV_DISTANCE_SENSOR_UNKNOWN: a simulated sensor
                    frame: 1,
                })?;
            }
        }
        link.send(&sensors::hil_state_quaternion(&st, home))?;
        let odometry = sensors::odometry(&st);
        let sensor = sensors::hil_sensor(&st, home);
        let Some(stage) = self.faults.as_mut() else {
            link.send(&odometry)?;
            if k.is_multiple_of(self.gps_every) {
                link.send(&sensors::hil_gps(&st, home))?;
            }
            return link.send(&sensor);
        };
        let mut out = Vec::new();
        stage.odometry(k, odometry, &mut out);
        if k.is_multiple_of(self.gps_every) {
            link.send_out(&out)?;
            out.clear();
            link.send(&sensors::hil_gps(&st, home))?;
        }
        out.push(Out::Sensor(sensor));
        stage.after_sensor(k, &odometry, &sensor, &mut out);
        link.send_out(&out)
    }

    /// Control period `k` (module header): sensors, answer, record, plant step.
    pub fn step(
        &mut self,
        k: u64,
        link: &mut Link,
        running: &mut Running,
        plant: &mut SitlPlant,
    ) -> Result<Record, SitlError> {
        if let Some(every) = self.inject_faults_every {
            if (k + 1).is_multiple_of(every) {
                link.send_faults()?;
            }
        }
        let t_us = self.time_us(k as i64);
        self.send_sensors(link, plant, t_us, k)?;
        let t_s = k as f64 * self.s.dt_s;
        let sent = self.round_trips_ns.is_some().then(Instant::now);
        link.flush()?;
        // The record's plant side needs no answer: computed while the firmware works.
        let plant_side = plant_record(plant, t_s, self.s, &self.truth);
        match self.answer {
            Answer::Matching => self.await_answer(link, running, t_us, t_s)?,
            Answer::Latest => self.take_latest(link, running, t_s)?,
        }
        if let (Some(sent), Some(v)) = (sent, self.round_trips_ns.as_mut()) {
            v.push(u32::try_from(sent.elapsed().as_nanos()).unwrap_or(u32::MAX));
        }
        let d = &self.diag;
        let r = &mut self.report;
        r.link_errors = d.link_errors;
        r.deadline_misses = d.deadline_misses;
        r.ticks = d.ticks;
        r.max_compute_us = r.max_compute_us.max(f64::from(d.compute_us));
        r.mean_compute_us = if self.compute_n > 0 {
            self.compute_total_us / self.compute_n as f64
        } else {
            0.0
        };
        let mut rec = with_diagnostics(plant_side, plant, d, &self.controls);
        // Disarmed, or (real time) no answer yet: nothing was flown or measured.
        if self.armed != Some(true) {
            mark_unflown(&mut rec);
        }
        plant.step(&self.controls, self.s.dt_s);
        Ok(rec)
    }

    /// Lockstep: polls until the HIL_ACTUATOR_CONTROLS stamped `t_us` arrives.
    fn await_answer(
        &mut self,
        link: &mut Link,
        running: &mut Running,
        t_us: u64,
        t_s: f64,
    ) -> Result<(), SitlError> {
        let mut diag = None;
        let mut answer = None;
        let deadline = Instant::now() + FIRMWARE_TIMEOUT;
        while answer.is_none() {
            link.poll_until(Duration::from_millis(100), &mut |f| {
                if let Some(d) = f
                    .decode::<DebugFloatArray>()
                    .as_ref()
                    .and_then(TickDiagnostics::from_message)
                {
                    diag = Some(d);
                }
                if let Some(a) = f
                    .decode::<HilActuatorControls>()
                    .filter(|a| a.time_usec == t_us)
                {
                    answer = Some((a.controls, a.mode));
                }
                answer.is_some()
            })?;
            if answer.is_none() {
                link.check_stop()?;
                if let Some(why) = running.dead() {
                    return Err(format!("{why} at t = {t_s:.3} s").into());
                }
                if Instant::now() >= deadline {
                    return Err(format!(
                        "the firmware stopped answering at t = {t_s:.3} s (no \
                         HIL_ACTUATOR_CONTROLS for {} s)",
                        FIRMWARE_TIMEOUT.as_secs()
                    )
                    .into());
                }
            }
        }
        let (controls, mode) = answer.unwrap_or(([0.0; 16], 0));
        self.controls = controls;
        self.armed = Some(mode & MODE_ARMED != 0);
        self.diag = diag.unwrap_or_default();
        self.compute_total_us += f64::from(self.diag.compute_us);
        self.compute_n += 1;
        if f64::from(self.diag.compute_us) > self.dt_us as f64 {
            self.report.compute_overruns = self.report.compute_overruns.saturating_add(1);
        }
        Ok(())
    }

    /// Real time: takes whatever arrived; fails when nothing did for [`FIRMWARE_TIMEOUT`].
    fn take_latest(
        &mut self,
        link: &mut Link,
        running: &mut Running,
        t_s: f64,
    ) -> Result<(), SitlError> {
        let last_answer = self.last_answer.get_or_insert_with(Instant::now);
        let Self {
            diag,
            controls,
            armed,
            compute_total_us,
            compute_n,
            report,
            dt_us,
            ..
        } = self;
        link.poll(Duration::ZERO, &mut |f| {
            if let Some(d) = f
                .decode::<DebugFloatArray>()
                .as_ref()
                .and_then(TickDiagnostics::from_message)
            {
                *diag = d;
                *compute_total_us += f64::from(d.compute_us);
                *compute_n += 1;
                if f64::from(d.compute_us) > *dt_us as f64 {
                    report.compute_overruns = report.compute_overruns.saturating_add(1);
                }
            }
            if let Some(a) = f.decode::<HilActuatorControls>() {
                *controls = a.controls;
                *armed = Some(a.mode & MODE_ARMED != 0);
                *last_answer = Instant::now();
            }
        })?;
        if last_answer.elapsed() > FIRMWARE_TIMEOUT {
            return Err(format!("the firmware stopped answering at t = {t_s:.3} s").into());
        }
        if let Some(why) = running.dead() {
            return Err(format!("{why} at t = {t_s:.3} s").into());
        }
        Ok(())
    }
}

/// Whether `o` is a sphere (reported by the obstacle sensor), not a fence cylinder.
pub fn is_sphere(o: &ScenarioObstacle) -> bool {
    matches!(o.obstacle.shape(), cbfly_core::barrier::Shape::Sphere)
}

/// The record's controller fields as not measured (the firmware flew nothing this tick).
fn mark_unflown(rec: &mut Record) {
    let nan = f64::NAN;
    rec.ref_pos_ned_m = [nan; 3];
    rec.ref_yaw_rad = nan;
    rec.command_ned = [nan; 3];
    rec.nominal_ned = [nan; 3];
    rec.blend_weight = nan;
    rec.c_applied = nan;
    rec.active_h_m2 = nan;
    rec.active_distance_m = nan;
    rec.guaranteed_distance_m = nan;
    rec.min_h_minus_delta_m2 = nan;
    rec.min_h_minus_delta1_m2 = nan;
    rec.governor_scale = nan;
    rec.reference_time_s = nan;
}

/// The record's side that the firmware's answer does not change: the plant's state, its true
/// barrier margin and nearest obstacle (and the offset from h − δ to h − δ₁ there).
struct PlantSide {
    rec: Record,
    delta1_offset_m2: f64,
}

/// The plant side of the tick's record (see [`PlantSide`]).
fn plant_record(plant: &SitlPlant, t_s: f64, s: &Scenario, truth: &TrueBarrier) -> PlantSide {
    let mut rec = plant.record(t_s);
    rec.true_min_h_minus_delta_m2 = truth.margin(&plant.true_chain(), &s.obstacles);
    let p = Vector3::from(rec.pos_ned_m);
    let (nearest, dist, surf, off) = crate::closed_loop::nearest_obstacle(&s.obstacles, &p);
    rec.nearest_obstacle = nearest;
    rec.obstacle_distance_m = dist;
    rec.surface_distance_m = surf;
    PlantSide {
        rec,
        delta1_offset_m2: off,
    }
}

/// The tick's record: the plant side with the firmware's diagnostics and the motors it
/// commanded.
fn with_diagnostics(
    side: PlantSide,
    plant: &SitlPlant,
    d: &TickDiagnostics,
    controls: &[f32; 16],
) -> Record {
    let mut rec = side.rec;
    rec.governor_scale = f64::from(d.governor_scale);
    rec.governor_flags = d.governor_flags;
    rec.reference_time_s = f64::from(d.reference_time_s);
    rec.envelope_left = d.envelope_left;
    if let SitlPlant::Quadrotor { .. } = plant {
        rec.motors = core::array::from_fn(|i| f64::from(controls[i]));
    }
    rec.ref_pos_ned_m = d.ref_pos_ned_m.map(f64::from);
    rec.ref_yaw_rad = f64::from(d.ref_yaw_rad);
    rec.command_ned = d.command_ned.map(f64::from);
    rec.nominal_ned = d.nominal_ned.map(f64::from);
    rec.filter_active = d.filter_active;
    rec.filter_flags = d.filter_flags;
    rec.blend_weight = f64::from(d.blend_weight);
    rec.c_applied = f64::from(d.c_applied);
    rec.active_h_m2 = f64::from(d.active_h_m2);
    rec.active_distance_m = f64::from(d.active_distance_m);
    rec.guaranteed_distance_m = f64::from(d.guaranteed_distance_m);
    rec.thrust_n = if d.thrust_n.is_nan() {
        0.0
    } else {
        f64::from(d.thrust_n)
    };
    rec.controller_flags = d.controller_flags;
    rec.nominal_limited = d.nominal_limited;
    rec.saturated = d.saturated;
    if !d.speed_cmd_m_s.is_nan() {
        rec.speed_m_s = f64::from(d.speed_cmd_m_s);
        rec.turn_rate_rad_s = f64::from(d.turn_rate_cmd_rad_s);
    }
    rec.min_h_minus_delta_m2 = f64::from(d.min_h_minus_delta_m2);
    rec.min_h_minus_delta1_m2 = rec.min_h_minus_delta_m2 + side.delta1_offset_m2;
    rec
}
