//! One campaign flight: scenario k loaded as a user's file is (validation and certification,
//! [`crate::scenario`]), then flown in lockstep against the firmware's own f32 code path over
//! MAVLink, the firmware run inline by this thread ([`crate::sitl::inline`]), and judged on
//! the plant's true state ([`crate::summary`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::generate::Generated;
use crate::scenario::Scenario;
use crate::sitl::bridge::{self, Firmware, SitlOptions};
use crate::summary::summarize;

/// What became of a scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Flown to its end.
    Flown,
    /// Refused by scenario validation (not flown): the campaign drew a configuration that
    /// cbfly does not certify.
    Refused,
    /// Accepted by scenario validation but refused by the firmware at set-up (a parameter,
    /// the fence, arming): a refusal that should have come earlier.
    FirmwareRefused,
    /// The flight stopped early (the firmware stopped answering).
    Error,
}

/// One flight's record in flights.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightRecord {
    /// The scenario's index.
    pub k: u64,
    /// The airframe's name.
    pub airframe: String,
    /// The reference kind.
    pub reference: String,
    /// The planned cruise speed \[m/s\].
    pub speed_m_s: f64,
    /// How many obstacles.
    pub obstacles: usize,
    /// What became of it.
    pub status: Status,
    /// Why it was refused or stopped (null when flown to its end).
    pub reason: Option<String>,
    /// The measured flight (null when not flown).
    pub flight: Option<FlightMetrics>,
}

/// What a flight did, on the plant's true state. A figure that is not a finite number (no
/// obstacle to be near, a state that diverged) is null.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlightMetrics {
    /// min over time and obstacles of the true distance to the obstacle's surface \[m\]
    /// (negative inside: a collision).
    pub min_clearance_m: Option<f64>,
    /// min over time and obstacles of the true distance to the centre (axis) minus √δ \[m\]
    /// (negative: inside the clearance the scenario claims).
    pub min_margin_over_sqrt_delta_m: Option<f64>,
    /// min over time and obstacles of h − δ on the true state \[m²\].
    pub min_true_h_minus_delta_m2: Option<f64>,
    /// Samples inside an obstacle's physical radius.
    pub collision_samples: usize,
    /// Whether any sample of the true state was not finite.
    pub non_finite: bool,
    /// Largest tracking error where the path is clear \[m\] (null when no sample was clear).
    pub clear_tracking_error_max_m: Option<f64>,
    /// Longest stall (Theorem 1's attractor set) \[s\].
    pub stall_s: Option<f64>,
    /// Time with the filter acting \[s\].
    pub filter_active_s: Option<f64>,
    /// Time the governor ran the reference slower than planned \[s\].
    pub governor_slowed_s: Option<f64>,
    /// Largest tilt \[deg\] (0 for the planar airframes).
    pub max_tilt_deg: Option<f64>,
}

impl FlightRecord {
    /// A collision: a true sample inside an obstacle.
    pub fn collided(&self) -> bool {
        self.flight.is_some_and(|f| f.collision_samples > 0)
    }

    /// The vehicle came inside √δ of an obstacle's centre.
    pub fn below_sqrt_delta(&self) -> bool {
        self.flight
            .is_some_and(|f| f.min_margin_over_sqrt_delta_m.is_some_and(|m| m < 0.0))
    }

    /// A finding: a collision, a non-finite state, a firmware refusal or an early stop.
    pub fn is_finding(&self) -> bool {
        self.collided()
            || self.flight.is_some_and(|f| f.non_finite)
            || matches!(self.status, Status::FirmwareRefused | Status::Error)
    }
}

/// The first words of a refusal: its key (`reference.omega_rad_s`), for counting reasons.
pub fn reason_key(reason: &str) -> String {
    reason.split(": ").next().unwrap_or(reason).to_string()
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Flies `g`.
pub fn fly(g: &Generated) -> FlightRecord {
    let mut record = FlightRecord {
        k: g.k,
        airframe: g.airframe.name().to_string(),
        reference: g.reference.to_string(),
        speed_m_s: g.speed_m_s,
        obstacles: g.obstacles,
        status: Status::Refused,
        reason: None,
        flight: None,
    };
    let name = format!("scenario {}", g.k);
    let scenario = match Scenario::from_toml(&g.text, &name) {
        Ok(s) => s,
        Err(e) => {
            record.reason = Some(format!("{}: {}", e.path, e.message));
            return record;
        }
    };
    let opts = SitlOptions {
        link: None,
        firmware: Firmware::Inline,
        realtime: false,
        verbose: false,
        inject_faults_every: None,
    };
    let run = match bridge::run(&scenario, &opts, Path::new("/dev/null"), &mut |_| {}) {
        Ok(run) => run,
        Err(e) => {
            record.status = Status::FirmwareRefused;
            record.reason = Some(e);
            return record;
        }
    };
    let s = summarize(&scenario, &run.records, 0.0);
    let non_finite = run.records.iter().any(|r| {
        r.pos_ned_m
            .iter()
            .chain(r.vel_ned_m_s.iter())
            .any(|x| !x.is_finite())
    });
    record.flight = Some(FlightMetrics {
        min_clearance_m: finite(s.min_surface_distance_m),
        min_margin_over_sqrt_delta_m: finite(s.min_clearance_margin_m),
        min_true_h_minus_delta_m2: finite(s.min_true_barrier_value),
        collision_samples: s.collisions,
        non_finite,
        clear_tracking_error_max_m: (s.clear_s > 0.0)
            .then_some(s.tracking_error_clear_max_m)
            .and_then(finite),
        stall_s: finite(s.stall_s),
        filter_active_s: finite(s.filter_active_s),
        governor_slowed_s: finite(s.governor_slowed_s),
        max_tilt_deg: finite(s.max_tilt_deg),
    });
    match run.error {
        None => record.status = Status::Flown,
        Some(e) => {
            record.status = Status::Error;
            record.reason = Some(e);
        }
    }
    record
}
