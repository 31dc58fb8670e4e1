//! The autopilot: everything the firmware does between receiving a frame and sending one,
//! with no I/O and no clock (docs/architecture.md §2). The executive hands it each decoded
//! frame with the link it came on and, once per tick, runs the tick; whatever it answers goes
//! into that link's [`Outbox`]. Its clock is the tick's: simulator time in lockstep, the
//! monotonic clock in real time; a frame between two ticks is stamped with the last tick's
//! time.
//!
//! - **Vehicle state** (simulator link only): ODOMETRY (frame LOCAL_NED) is the state the
//!   controller reads; HIL_SENSOR is the lockstep tick; HIL_GPS and HIL_STATE_QUATERNION are
//!   accepted and ignored (too coarse for DFL, docs/architecture.md §3.5). Client links never
//!   carry simulator frames either way.
//! - **Obstacles**: the fence (mission protocol, any link) and OBSTACLE_DISTANCE_3D (simulator
//!   link) ([`crate::obstacles`]).
//! - **Parameters** ([`crate::params`]), **commands** ([`crate::commands`]), **offboard
//!   setpoints** ([`crate::offboard`]), **telemetry** ([`crate::telemetry`],
//!   [`crate::streams`]) and **events** ([`crate::events`]).
//! - **The tick**, in a fixed order: obstacles expire; the commander (failsafes, take-off
//!   done, landing); the reference (the on-board one through the governor in Mission, the
//!   guidance of [`crate::guidance`] in the other modes); the controller (barrier filter, DFL
//!   or attitude loop, mixer); the land detector; diagnostics (DEBUG_FLOAT_ARRAY) and
//!   HIL_ACTUATOR_CONTROLS. The barrier filter acts in every mode.

use cbfly_core::probe::{NoProbe, Stage, StageProbe};
use core::fmt::Write;

use cbfly_core::reference::ReferenceSample;
use cbfly_core::vehicle::heading_rad;
use cbfly_link::consts::mav_severity as severity;
use cbfly_link::diag::TickDiagnostics;
use cbfly_link::geo::LocalFrame;
use cbfly_link::messages::{
    CommandInt, CommandLong, DebugFloatArray, Heartbeat, HilActuatorControls, HilSensor,
    MissionClearAll, MissionCount, MissionItemInt, MissionRequestInt, MissionRequestList,
    ObstacleDistance3d, Odometry, ParamRequestList, ParamRequestRead, ParamSet, Ping, SetMode,
    SetPositionTargetLocalNed, Timesync,
};
use cbfly_link::{Frame, Message};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::commander::{Commander, Event, LossAction, Mode, TickInputs, SETPOINT_FRESH_US};
use crate::events::{Cursor, EventLog};
use crate::flight::CertOutcome;
use crate::flight::{
    onboard_reference, BodyState, ConfigError, Flight, GuidedBounds, OnboardReference,
    ReferenceBounds, TickOutput,
};
use crate::guidance::{Guidance, Limits, Target, YawTarget};
use crate::mission::{FenceServer, Peer};
use crate::obstacles::{Clearance, Obstacles, FRAME_LOCAL_NED};
use crate::outbox::{Outbox, SYSTEM_ID};
use crate::params::{Id, Params};
use crate::sim_time::{state_time, tick_time, SampleTime};
use crate::streams::{LinkKind, StreamTable};
use crate::telemetry::Snapshot;

/// The latest vehicle state and when it came (monotonic clock, for state loss).
#[derive(Debug, Clone, Copy)]
pub(crate) struct StateSample {
    pub(crate) body: BodyState,
    pub(crate) received_mono_us: u64,
    /// The simulator's `time_usec` of the ODOMETRY it came in.
    pub(crate) time_us: u64,
}

/// Counters a test or a summary reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AutopilotStats {
    /// Ticks run.
    pub ticks: u32,
    /// ODOMETRY messages refused (wrong frame, non-finite).
    pub bad_states: u32,
    /// OBSTACLE_DISTANCE_3D reports refused.
    pub bad_obstacles: u32,
    /// State-loss failsafes.
    pub state_losses: u32,
    /// Offboard setpoints refused (bad frame or values).
    pub bad_setpoints: u32,
    /// Simulator frames that came on a client link (dropped).
    pub foreign_frames: u32,
    /// ODOMETRY and HIL_SENSOR frames ignored as stale: a tick time not after the last
    /// tick's, a state older than the one held ([`crate::sim_time`]).
    pub stale_states: u32,
    /// New simulators noticed by their clock going back ([`crate::sim_time`]).
    pub sim_restarts: u32,
    /// Lockstep simulator pauses (silent for `COM_STATE_LOSS`; see
    /// [`Autopilot::check_state_loss`]).
    pub sim_pauses: u32,
    /// Messages addressed to another system or component (`target_system` or
    /// `target_component` neither 0 nor ours): ignored, as MAVLink asks, and counted.
    pub not_for_us: u32,
    /// PARAM_REQUEST_LISTs dropped: within [`PARAM_LIST_INTERVAL_US`] of the last list sent
    /// on the same link.
    pub param_lists_dropped: u32,
}

/// The shortest interval between two whole parameter lists sent on one link \[µs\]: a
/// client asking faster gets one list per interval (each is ~90 PARAM_VALUEs), not a loop
/// spent encoding them.
pub const PARAM_LIST_INTERVAL_US: u64 = 250_000;

impl AutopilotStats {
    /// Whether a message for `target_system`, `target_component` is ours (0 is everyone, for
    /// either); counts it when not.
    pub(crate) fn addressed(&mut self, target_system: u8, target_component: u8) -> bool {
        let ours = for_us(target_system)
            && (target_component == 0 || target_component == crate::outbox::COMPONENT_ID);
        if !ours {
            self.not_for_us = self.not_for_us.saturating_add(1);
        }
        ours
    }
}

/// The shortest interval between two STATUSTEXTs of one in-flight event kind \[µs\].
pub const EVENT_INTERVAL_US: u64 = 1_000_000;

/// Rising-edge detection of the in-flight safety events (docs/safety.md).
#[derive(Debug, Clone, Copy, Default)]
struct FlightEvents {
    governor_flags: u8,
    envelope_left: bool,
    filter_active: bool,
    stalled: bool,
    stall_s: f32,
    last_sent_us: [Option<u64>; 5],
}

impl FlightEvents {
    fn send(&mut self, kind: usize, now_us: u64, log: &mut EventLog, sev: u8, msg: &str) {
        let last = &mut self.last_sent_us[kind];
        if last.is_none_or(|t| now_us.saturating_sub(t) >= EVENT_INTERVAL_US) {
            *last = Some(now_us);
            log.push(sev, msg);
        }
    }

    /// Notes the tick's diagnostics at `now_us`; `approach_m_s` is the certified approach
    /// speed, `tracking_error_m` and `speed_m_s` the vehicle's, `dt_s` the tick.
    #[allow(clippy::too_many_arguments)]
    fn note(
        &mut self,
        now_us: u64,
        d: &TickDiagnostics,
        approach_m_s: f32,
        tracking_error_m: f32,
        speed_m_s: f32,
        dt_s: f32,
        log: &mut EventLog,
    ) {
        use cbfly_core::reference::governor::GovernorFlags as G;
        let flags = G::from_bits(d.governor_flags);
        let before = G::from_bits(self.governor_flags);
        let mut s: heapless::String<50> = heapless::String::new();
        if d.envelope_left && !self.envelope_left {
            self.send(
                0,
                now_us,
                log,
                severity::WARNING,
                "envelope left: reference held",
            );
        }
        if flags.contains(G::APPROACH_LIMITED) && !before.contains(G::APPROACH_LIMITED) {
            let _ = write!(s, "governor: approach limited to {approach_m_s:.2} m/s");
            self.send(1, now_us, log, severity::INFO, &s);
        }
        if flags.contains(G::TRACKING_LAG) && !before.contains(G::TRACKING_LAG) {
            self.send(
                2,
                now_us,
                log,
                severity::INFO,
                "governor: reference waits for the vehicle",
            );
        }
        if d.filter_active != self.filter_active {
            s.clear();
            if d.filter_active {
                let _ = write!(s, "barrier engaged: obstacle {}", d.active_obstacle);
            } else {
                let _ = write!(s, "barrier released");
            }
            self.send(3, now_us, log, severity::INFO, &s);
        }
        // A stall (Theorem 1's attractor set): held by the filter, not moving, away from the
        // reference, for 2 s.
        if d.filter_active && speed_m_s < 0.1 && tracking_error_m > 0.5 {
            self.stall_s += dt_s;
        } else {
            self.stall_s = 0.0;
            self.stalled = false;
        }
        if self.stall_s >= 2.0 && !self.stalled {
            self.stalled = true;
            s.clear();
            let _ = write!(
                s,
                "stall at obstacle {}: {:.1} m from setpoint",
                d.active_obstacle, tracking_error_m
            );
            self.send(4, now_us, log, severity::WARNING, &s);
        }
        self.governor_flags = d.governor_flags;
        self.envelope_left = d.envelope_left;
        self.filter_active = d.filter_active;
    }
}

/// The land detector: the vehicle is down once it has been slow for [`LAND_TIME_S`] with
/// little thrust (below 70 % of hover) or unable to follow a reference more than
/// [`GROUND_LAG_M`] below it (the ground holds it); it has left the ground once it is
/// [`LIFTOFF_M`] above where it stood or moving.
#[derive(Debug, Clone, Copy, Default)]
struct LandDetector {
    ground_z_m: f32,
    slow_s: f32,
}

/// How long the vehicle must be slow with low thrust to count as landed \[s\].
pub const LAND_TIME_S: f32 = 0.5;
/// The height above its ground at which a vehicle counts as airborne \[m\].
pub const LIFTOFF_M: f32 = 0.3;
/// How far the reference may be below a vehicle that does not descend before the ground is
/// taken to hold it \[m\].
pub const GROUND_LAG_M: f32 = 1.0;
/// The speed above which the first state after boot is taken as a vehicle in the air \[m/s\].
pub const AIRBORNE_SPEED_M_S: f32 = 0.5;

impl LandDetector {
    fn on_ground(
        &mut self,
        landed: bool,
        s: &BodyState,
        thrust_ratio: f32,
        ref_below_m: f32,
        dt_s: f32,
    ) -> bool {
        let speed = s.vel_ned_m_s.norm();
        if landed {
            self.slow_s = 0.0;
            return self.ground_z_m - s.pos_ned_m.z < LIFTOFF_M && speed < 0.5;
        }
        let low_thrust = !thrust_ratio.is_finite() || thrust_ratio < 0.7;
        if speed < 0.25 && (low_thrust || ref_below_m > GROUND_LAG_M) {
            self.slow_s += dt_s;
        } else {
            self.slow_s = 0.0;
        }
        if self.slow_s >= LAND_TIME_S {
            self.ground_z_m = s.pos_ned_m.z;
            true
        } else {
            false
        }
    }
}

/// The autopilot.
pub struct Autopilot {
    pub(crate) params: Params,
    pub(crate) commander: Commander,
    flight: Option<Flight>,
    reference: Option<OnboardReference>,
    guidance: Option<Guidance>,
    /// The offboard target last received, and when (firmware time).
    pub(crate) offboard: Option<(Target, YawTarget)>,
    pub(crate) last_setpoint_us: Option<u64>,
    applied_mode: Option<Mode>,
    takeoff_z_m: f32,
    takeoff_reached: bool,
    on_ground: bool,
    land: LandDetector,
    engaged_at_us: u64,
    pub(crate) last_tick_us: Option<u64>,
    pub(crate) state: Option<StateSample>,
    pub(crate) obstacles: Obstacles,
    pub(crate) fence: FenceServer,
    pub(crate) frame: LocalFrame,
    pub(crate) home_ned_m: Option<Vector3<f32>>,
    pub(crate) stats: AutopilotStats,
    /// The link the fence upload in progress came on (where its retries go).
    fence_link: LinkKind,
    /// When each link (sim, API, GCS) last started the whole parameter list (monotonic µs).
    param_list_at_us: [Option<u64>; 3],
    /// Each link's parameter list under way: the next index to send.
    pub(crate) param_list_next: [Option<usize>; 3],
    tick_due: Option<u64>,
    /// The last tick ran in lockstep (its clock is the simulator's).
    lockstep: bool,
    /// Lockstep: the simulator has been silent for COM_STATE_LOSS (a pause, said once).
    sim_paused: bool,
    flight_events: FlightEvents,
    pub(crate) log: EventLog,
    pub(crate) streams: [StreamTable; 3],
    cursors: [Cursor; 3],
    last_reference: Option<ReferenceSample<f32>>,
    last_diag: Option<TickDiagnostics>,
    pub(crate) prearm_ok: bool,
    pub(crate) prearm_dirty: bool,
    /// The last certification of each reference.
    pub(crate) cert_cache: CertCache,
    /// Unix time minus the monotonic clock \[µs\], when the host knows it.
    pub unix_offset_us: Option<u64>,
}

impl Default for Autopilot {
    fn default() -> Self {
        Self::new()
    }
}

pub(crate) fn peer(frame: &Frame) -> Peer {
    Peer {
        system_id: frame.header.system_id,
        component_id: frame.header.component_id,
    }
}

pub(crate) fn for_us(target_system: u8) -> bool {
    target_system == 0 || target_system == SYSTEM_ID
}

/// The body state from an ODOMETRY (pose and velocity in LOCAL_NED, rates in body FRD).
pub fn body_from_odometry(o: &Odometry) -> Option<BodyState> {
    if o.frame_id != FRAME_LOCAL_NED || o.child_frame_id != FRAME_LOCAL_NED {
        return None;
    }
    let all = [
        o.x,
        o.y,
        o.z,
        o.q[0],
        o.q[1],
        o.q[2],
        o.q[3],
        o.vx,
        o.vy,
        o.vz,
        o.rollspeed,
        o.pitchspeed,
        o.yawspeed,
    ];
    if !all.iter().all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(o.q[0], o.q[1], o.q[2], o.q[3]);
    if q.norm() < 0.5 {
        return None;
    }
    Some(BodyState {
        pos_ned_m: Vector3::new(o.x, o.y, o.z),
        vel_ned_m_s: Vector3::new(o.vx, o.vy, o.vz),
        world_from_body: UnitQuaternion::from_quaternion(q),
        rate_frd_rad_s: Vector3::new(o.rollspeed, o.pitchspeed, o.yawspeed),
    })
}

/// The guided modes' reference bounds from the parameters.
pub fn guided_bounds(p: &Params) -> GuidedBounds {
    let speed = p
        .get(Id::MPC_XY_VEL_MAX)
        .max(p.get(Id::MPC_Z_VEL_MAX_UP))
        .max(p.get(Id::MPC_Z_VEL_MAX_DN));
    GuidedBounds {
        max_speed_m_s: speed,
        max_accel_m_s2: p.get(Id::MPC_ACC_HOR).max(p.get(Id::MPC_ACC_Z)),
    }
}

/// The last certification of each reference (Mission's on-board one, and the guided modes'),
/// with the configuration it was made for: the parameters and the obstacle classes.
/// Certification (docs/math.md §18.2) is a search costing milliseconds; a configuration is
/// checked at each parameter change, again by the pre-arm check, at arming and at engaging,
/// so without this the same search would run four times, the last two inside the tick. A hit
/// needs the very same parameters and classes, so what is certified is unchanged.
#[derive(Debug, Clone, Default)]
pub(crate) struct CertCache {
    /// Index 0: the guided reference; 1: Mission's.
    entries: [Option<(Params, ObstacleClasses, CertOutcome)>; 2],
}

/// The obstacle classes a filter is certified over.
type ObstacleClasses = heapless::Vec<(f32, f32), { crate::obstacles::MAX_OBSTACLES + 1 }>;

impl CertCache {
    fn get(&self, p: &Params, classes: &[(f32, f32)], mission: bool) -> Option<CertOutcome> {
        match &self.entries[usize::from(mission)] {
            Some((kp, kc, outcome)) if kp == p && kc.as_slice() == classes => Some(*outcome),
            _ => None,
        }
    }

    fn put(&mut self, p: &Params, classes: &[(f32, f32)], mission: bool, outcome: CertOutcome) {
        let mut c = ObstacleClasses::new();
        for &x in classes {
            if c.push(x).is_err() {
                // More classes than a table can make: do not keep it.
                return;
            }
        }
        self.entries[usize::from(mission)] = Some((p.clone(), c, outcome));
    }
}

/// The flight controller, and the on-board reference for Mission, built from the parameters
/// and engaged at `body`, with its filter certified over the obstacle classes `classes`
/// (docs/math.md §18) for the mode's reference: what the pre-arm check builds and drops. The
/// certification comes from `cache` when the same configuration was certified before.
pub(crate) fn build_flight(
    p: &Params,
    body: &BodyState,
    classes: &[(f32, f32)],
    mission: bool,
    cache: &mut CertCache,
) -> Result<(Flight, OnboardReference), ConfigError> {
    let reference = onboard_reference(p)?;
    let guided = guided_bounds(p);
    let bounds: &dyn ReferenceBounds = if mission { &reference } else { &guided };
    let mut flight = Flight::new(p, body, bounds)?;
    let outcome = match cache.get(p, classes, mission) {
        Some(o) => o,
        None => {
            let o = flight.certificate_for(classes, bounds, 1.0 / p.get(Id::COM_RATE_HZ));
            cache.put(p, classes, mission, o);
            o
        }
    };
    flight.apply_certificate(outcome, bounds)?;
    Ok((flight, reference))
}

pub(crate) fn link_index(link: LinkKind) -> usize {
    match link {
        LinkKind::Sim => 0,
        LinkKind::Api => 1,
        LinkKind::Gcs => 2,
    }
}

impl Autopilot {
    /// At boot: default parameters, disarmed, Hold, on the ground; home at PX4 SITL's.
    pub fn new() -> Self {
        let frame = LocalFrame::new(LocalFrame::PX4_SITL_HOME).expect("the default home is valid");
        let mut ap = Self {
            params: Params::new(),
            commander: Commander::default(),
            flight: None,
            reference: None,
            guidance: None,
            offboard: None,
            last_setpoint_us: None,
            applied_mode: None,
            takeoff_z_m: 0.0,
            takeoff_reached: false,
            on_ground: true,
            land: LandDetector::default(),
            engaged_at_us: 0,
            last_tick_us: None,
            state: None,
            obstacles: Obstacles::default(),
            fence: FenceServer::new(frame),
            frame,
            home_ned_m: None,
            stats: AutopilotStats::default(),
            fence_link: LinkKind::Sim,
            param_list_at_us: [None; 3],
            param_list_next: [None; 3],
            tick_due: None,
            lockstep: false,
            sim_paused: false,
            flight_events: FlightEvents::default(),
            log: EventLog::default(),
            streams: [
                StreamTable::new(LinkKind::Sim),
                StreamTable::new(LinkKind::Api),
                StreamTable::new(LinkKind::Gcs),
            ],
            cursors: [Cursor::default(); 3],
            last_reference: None,
            last_diag: None,
            prearm_ok: false,
            prearm_dirty: true,
            cert_cache: CertCache::default(),
            unix_offset_us: None,
        };
        ap.apply_clearance();
        ap
    }

    /// The parameters.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// The commander's state.
    pub fn commander(&self) -> &Commander {
        &self.commander
    }

    /// Counters.
    pub fn stats(&self) -> AutopilotStats {
        self.stats
    }

    /// Obstacles in the filter's table.
    pub fn obstacle_count(&mut self) -> usize {
        self.obstacles.table().0.len()
    }

    /// The state a refused message must leave as it was, for the fuzz tests' check (its
    /// `Debug` form is compared): the parameters, the commander, the stored fence, the
    /// obstacles, the offboard setpoint and its time, the vehicle state and home.
    /// (Takes `&mut self` to bring the obstacle table, a cache, up to date first.)
    #[doc(hidden)]
    pub fn refusal_digest(&mut self) -> impl core::fmt::Debug + '_ {
        let _ = self.obstacles.table();
        (
            (&self.params, &self.commander, self.fence.items()),
            (&self.obstacles, &self.offboard, &self.last_setpoint_us),
            (&self.state, &self.home_ned_m),
        )
    }

    /// The tick a HIL_SENSOR asked for (lockstep), taken once.
    pub fn take_tick_due(&mut self) -> Option<u64> {
        self.tick_due.take()
    }

    /// The firmware's clock: the last tick's time \[µs\].
    pub fn now_us(&self) -> u64 {
        self.last_tick_us.unwrap_or(0)
    }

    /// Logs an event for every link.
    pub(crate) fn event(&mut self, sev: u8, msg: &str) {
        self.log.push(sev, msg);
    }

    pub(crate) fn apply_clearance(&mut self) {
        let p = &self.params;
        self.obstacles.set_clearance(Clearance {
            delta_m2: p.get(Id::CBF_DELTA),
            delta1_m2: p.get(Id::CBF_DELTA1),
            fence_margin_m: p.get(Id::CBF_FENCE_MRG),
            fence_margin1_m: p.get(Id::CBF_FENCE_MRG1),
        });
        self.prearm_dirty = true;
    }

    /// The state-loss timeout \[µs\].
    pub fn state_loss_us(&self) -> u64 {
        (self.params.get(Id::COM_STATE_LOSS) * 1e6) as u64
    }

    /// Checks state freshness at monotonic time `now_us`; triggers the failsafe once when the
    /// state is older than `COM_STATE_LOSS`. Returns whether it triggered now. In lockstep the
    /// firmware's clock is the simulator's, and a silent simulator is a paused world (PX4's
    /// lockstep): nothing moves until it sends again, so the firmware only says so once and
    /// holds everything; a simulator that comes back with its clock gone back is a new one
    /// ([`crate::sim_time`]).
    pub fn check_state_loss(&mut self, now_us: u64) -> bool {
        let Some(s) = self.state else { return false };
        if self.commander.state_lost
            || self.sim_paused
            || now_us.saturating_sub(s.received_mono_us) <= self.state_loss_us()
        {
            return false;
        }
        if self.lockstep {
            self.sim_paused = true;
            self.stats.sim_pauses = self.stats.sim_pauses.saturating_add(1);
            self.event(
                severity::WARNING,
                "simulator paused: holding until it resumes",
            );
            return false;
        }
        self.forget_simulator();
        self.stats.state_losses += 1;
        self.event(
            severity::ERROR,
            "state lost: motors stopped, waiting for a simulator",
        );
        true
    }

    /// What the state-loss failsafe and a new simulator share: disarmed in Hold, the
    /// controller, the state, the tick clock and the sensed spheres dropped (the fence stays).
    fn forget_simulator(&mut self) {
        self.commander.state_loss();
        self.flight = None;
        self.guidance = None;
        self.state = None;
        self.last_tick_us = None;
        self.tick_due = None;
        self.sim_paused = false;
        self.last_diag = None;
        self.last_reference = None;
        self.obstacles.clear_sensed();
    }

    /// Checks a simulator frame's `time_usec` verdict ([`crate::sim_time`]): counts a stale
    /// one, and on a new simulator forgets the old one and says so. Whether to use the frame.
    fn sim_time_ok(&mut self, verdict: SampleTime) -> bool {
        match verdict {
            SampleTime::Fresh => true,
            SampleTime::Stale => {
                self.stats.stale_states = self.stats.stale_states.saturating_add(1);
                false
            }
            SampleTime::Restarted => {
                self.forget_simulator();
                self.stats.sim_restarts = self.stats.sim_restarts.saturating_add(1);
                self.event(
                    severity::CRITICAL,
                    "simulator restarted (time went back): disarmed",
                );
                true
            }
        }
    }

    /// HEARTBEAT.
    pub fn heartbeat(&self, out: &mut Outbox) {
        use cbfly_link::consts::{mav_autopilot, mav_type};
        out.push(&Heartbeat {
            custom_mode: self.commander.mode.custom_mode(),
            type_: mav_type::QUADROTOR,
            autopilot: mav_autopilot::PX4,
            base_mode: self.commander.base_mode(),
            system_status: self.commander.system_status(),
            mavlink_version: 3,
        });
    }

    /// The telemetry snapshot now.
    pub(crate) fn snapshot(&self) -> Snapshot<'_> {
        let now_us = self.now_us();
        Snapshot {
            now_us,
            unix_time_us: self.unix_offset_us.map(|o| o + now_us),
            state: self.state.as_ref().map(|s| &s.body),
            frame: &self.frame,
            home_ned_m: self.home_ned_m,
            commander: &self.commander,
            reference: self
                .last_reference
                .as_ref()
                .filter(|_| self.flight.is_some()),
            diag: self.last_diag.as_ref().filter(|_| self.flight.is_some()),
            prearm_ok: self.prearm_ok,
        }
    }

    /// Sends `link`'s due streams (on the firmware's clock) to `out`.
    pub fn stream(&mut self, link: LinkKind, out: &mut Outbox) {
        let now = self.now_us();
        let mut table = self.streams[link_index(link)].clone();
        let snap = self.snapshot();
        table.due(now, |s| {
            snap.emit(s, out);
        });
        self.streams[link_index(link)] = table;
    }

    /// Sends the events `link` has not sent yet.
    pub fn drain_events(&mut self, link: LinkKind, out: &mut Outbox) {
        let cursor = &mut self.cursors[link_index(link)];
        self.log.drain(cursor, |m| out.push(m));
    }

    /// Handles one frame that came on `link` at monotonic time `mono_us`; replies go to `out`.
    pub fn handle(&mut self, frame: &Frame, link: LinkKind, mono_us: u64, out: &mut Outbox) {
        let sim_only = matches!(
            frame.message_id,
            Odometry::ID | HilSensor::ID | ObstacleDistance3d::ID
        ) || frame.message_id == cbfly_link::messages::HilGps::ID
            || frame.message_id == cbfly_link::messages::HilStateQuaternion::ID;
        if sim_only && link.is_client() {
            self.stats.foreign_frames += 1;
            return;
        }
        let now_us = self.now_us();
        match frame.message_id {
            Odometry::ID => self.on_odometry(frame, mono_us),
            HilSensor::ID => {
                if let Some(m) = frame.decode::<HilSensor>().filter(|m| m.id == 0) {
                    let last = self.tick_due.or(self.last_tick_us);
                    let verdict = tick_time(m.time_usec, last, self.state_loss_us());
                    if self.sim_time_ok(verdict) {
                        self.tick_due = Some(m.time_usec);
                    }
                }
            }
            ObstacleDistance3d::ID => {
                // Stamped on the tick clock, the clock the tick expires reports against.
                if let Some(m) = frame.decode::<ObstacleDistance3d>() {
                    let c = Vector3::new(m.x, m.y, m.z);
                    // (A sphere's class never changes the certification: no pre-arm re-check.)
                    match self.obstacles.report(m.obstacle_id, m.frame, c, now_us) {
                        Ok(()) => {}
                        Err(e) => {
                            self.stats.bad_obstacles += 1;
                            if e == crate::obstacles::ObstacleError::Full {
                                self.event(severity::ERROR, "obstacle refused: table full");
                            }
                        }
                    }
                }
            }
            SetPositionTargetLocalNed::ID => {
                if let Some(m) = frame
                    .decode::<SetPositionTargetLocalNed>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    self.on_setpoint(&m, now_us);
                }
            }
            ParamSet::ID => self.on_param_set(frame, out),
            ParamRequestRead::ID => {
                if let Some(m) = frame.decode::<ParamRequestRead>() {
                    self.on_param_read(&m, out);
                }
            }
            ParamRequestList::ID => {
                if let Some(m) = frame.decode::<ParamRequestList>() {
                    if self.stats.addressed(m.target_system, m.target_component) {
                        // One whole list per link per PARAM_LIST_INTERVAL_US: more is a
                        // client faster than the loop, dropped and counted.
                        let last = &mut self.param_list_at_us[link_index(link)];
                        if last.is_some_and(|t| mono_us.saturating_sub(t) < PARAM_LIST_INTERVAL_US)
                        {
                            self.stats.param_lists_dropped =
                                self.stats.param_lists_dropped.saturating_add(1);
                        } else {
                            *last = Some(mono_us);
                            self.start_param_list(link, out);
                        }
                    }
                }
            }
            CommandLong::ID => {
                if let Some(m) = frame.decode::<CommandLong>() {
                    if self.stats.addressed(m.target_system, m.target_component) {
                        let c = crate::commands::Command::from_long(&m);
                        self.on_command(&c, link, peer(frame), out);
                    }
                }
            }
            CommandInt::ID => {
                if let Some(m) = frame.decode::<CommandInt>() {
                    if self.stats.addressed(m.target_system, m.target_component) {
                        let c = crate::commands::Command::from_int(&m);
                        self.on_command(&c, link, peer(frame), out);
                    }
                }
            }
            SetMode::ID => {
                if let Some(m) = frame.decode::<SetMode>() {
                    if self.stats.addressed(m.target_system, 0) {
                        self.on_set_mode(&m);
                    }
                }
            }
            Timesync::ID => {
                if let Some(m) = frame.decode::<Timesync>() {
                    if m.tc1 == 0 {
                        out.push(&Timesync {
                            tc1: (now_us as i64) * 1000,
                            ts1: m.ts1,
                        });
                    }
                }
            }
            Ping::ID => {
                if let Some(m) = frame.decode::<Ping>() {
                    if m.target_system == 0 {
                        out.push(&Ping {
                            time_usec: m.time_usec,
                            seq: m.seq,
                            target_system: frame.header.system_id,
                            target_component: frame.header.component_id,
                        });
                    }
                }
            }
            MissionCount::ID => {
                if let Some(m) = frame
                    .decode::<MissionCount>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    if let Some(c) = self.fence.on_count(&m, peer(frame), mono_us, out) {
                        self.set_fence(&c);
                    }
                    if self.fence.uploading() == Some(peer(frame)) {
                        self.fence_link = link;
                    }
                }
            }
            MissionItemInt::ID => {
                if let Some(m) = frame
                    .decode::<MissionItemInt>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    self.fence.set_vehicle(self.state.map(|s| s.body.pos_ned_m));
                    if let Some(c) = self.fence.on_item(&m, peer(frame), mono_us, out) {
                        self.set_fence(&c);
                    }
                    if let Some(seq) = self.fence.take_refused_inside() {
                        let mut s: heapless::String<50> = heapless::String::new();
                        let _ = write!(s, "fence refused: vehicle inside item {seq}");
                        self.event(severity::ERROR, &s);
                    }
                }
            }
            MissionClearAll::ID => {
                if let Some(m) = frame
                    .decode::<MissionClearAll>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    if let Some(c) = self.fence.on_clear(m.mission_type, peer(frame), out) {
                        self.set_fence(&c);
                    }
                }
            }
            MissionRequestList::ID => {
                if let Some(m) = frame
                    .decode::<MissionRequestList>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    self.fence.on_request_list(m.mission_type, peer(frame), out);
                }
            }
            MissionRequestInt::ID => {
                if let Some(m) = frame
                    .decode::<MissionRequestInt>()
                    .filter(|m| self.stats.addressed(m.target_system, m.target_component))
                {
                    self.fence.on_request_item(&m, peer(frame), out);
                }
            }
            _ => {}
        }
    }

    /// Time-driven protocol work at monotonic `now_us`: mission retries, the rest of a
    /// parameter list, state loss, and the pre-arm check when the configuration changed.
    /// (The retries of a fence upload that came on a client link go to that link:
    /// [`Self::poll_link`].)
    pub fn poll(&mut self, now_us: u64, out: &mut Outbox) {
        if self.fence_link == LinkKind::Sim {
            self.fence.poll(now_us, out);
        }
        self.continue_param_list(LinkKind::Sim, out);
        self.check_state_loss(now_us);
        if self.prearm_dirty {
            self.prearm_dirty = false;
            self.prearm_ok = self.state.is_some() && self.check_configuration().is_ok();
        }
    }

    /// The time-driven protocol work of client link `link` at monotonic `now_us`: the
    /// retries (and the cancellation) of a fence upload that came on it, and the rest of its
    /// parameter list.
    pub fn poll_link(&mut self, link: LinkKind, now_us: u64, out: &mut Outbox) {
        if link.is_client() && self.fence_link == link {
            self.fence.poll(now_us, out);
        }
        if link.is_client() {
            self.continue_param_list(link, out);
        }
    }

    fn set_fence(&mut self, circles: &[(Vector3<f32>, f32)]) {
        if self.obstacles.set_fence(circles).is_err() {
            self.event(severity::ERROR, "fence refused: obstacle table full");
        } else {
            let mut s: heapless::String<50> = heapless::String::new();
            let _ = write!(s, "fence: {} circle(s) active", circles.len());
            self.event(severity::INFO, &s);
        }
        self.prearm_dirty = true;
    }

    fn on_odometry(&mut self, frame: &Frame, mono_us: u64) {
        let Some(m) = frame.decode::<Odometry>() else {
            return;
        };
        match body_from_odometry(&m) {
            Some(body) => {
                let held = self.state.map(|s| s.time_us);
                if !self.sim_time_ok(state_time(m.time_usec, held, self.state_loss_us())) {
                    return;
                }
                if self.state.is_none() {
                    self.prearm_dirty = true;
                    if self.home_ned_m.is_none() {
                        self.first_state(&body);
                    }
                }
                self.state = Some(StateSample {
                    body,
                    received_mono_us: mono_us,
                    time_us: m.time_usec,
                });
                if self.sim_paused {
                    self.sim_paused = false;
                    self.event(severity::INFO, "simulator resumed");
                }
                self.commander.state_lost = false;
            }
            None => self.stats.bad_states += 1,
        }
    }

    /// The first state since boot: home, and the ground the land detector measures from. A
    /// vehicle that is already in the air (a restarted firmware: more than [`LIFTOFF_M`]
    /// above the boot home, the local origin, or moving faster than [`AIRBORNE_SPEED_M_S`])
    /// stays disarmed, counts as in the air until the land detector finds it down, and says
    /// so; its ground is the local origin's. It may be armed there (a client catching it;
    /// `cbfly-sim run` arms its scenario's hovering vehicle so), and then flies at once.
    fn first_state(&mut self, body: &BodyState) {
        let height_m = -body.pos_ned_m.z;
        let speed_m_s = body.vel_ned_m_s.norm();
        if height_m > LIFTOFF_M || speed_m_s > AIRBORNE_SPEED_M_S {
            self.commander.landed = false;
            self.on_ground = false;
            self.land.ground_z_m = 0.0;
            let mut s: heapless::String<50> = heapless::String::new();
            let _ = write!(s, "booted in the air ({height_m:.1} m): disarmed");
            self.event(severity::CRITICAL, &s);
        } else {
            self.home_ned_m = Some(body.pos_ned_m);
            self.land.ground_z_m = body.pos_ned_m.z;
        }
    }

    fn on_setpoint(&mut self, m: &SetPositionTargetLocalNed, now_us: u64) {
        let (pos, yaw) = self.state.map_or((Vector3::zeros(), 0.0), |s| {
            (
                s.body.pos_ned_m,
                heading_rad(&s.body.rotation().into_inner()),
            )
        });
        match crate::offboard::decode(m, &pos, yaw) {
            Ok(t) => {
                self.offboard = Some(t);
                self.last_setpoint_us = Some(now_us);
                if self.commander.mode == Mode::Offboard {
                    if let Some(g) = self.guidance.as_mut() {
                        g.set_target(t.0, t.1);
                    }
                }
            }
            Err(e) => {
                self.stats.bad_setpoints += 1;
                let mut s: heapless::String<50> = heapless::String::new();
                let _ = write!(s, "setpoint refused: {e}");
                // At most one a second: a client streams its setpoints at 20 Hz.
                self.flight_events
                    .send(4, now_us, &mut self.log, severity::WARNING, &s);
            }
        }
    }

    fn on_set_mode(&mut self, m: &SetMode) {
        let main = ((m.custom_mode >> 16) & 0xFF) as u8;
        let sub = ((m.custom_mode >> 24) & 0xFF) as u8;
        if let Some(mode) = Mode::from_px4(main, sub) {
            let _ = self.request_mode(mode);
        }
    }

    /// Whether the offboard stream is live now.
    pub(crate) fn setpoints_live(&self) -> bool {
        self.last_setpoint_us
            .is_some_and(|t| self.now_us().saturating_sub(t) <= SETPOINT_FRESH_US)
    }

    /// Changes mode, reporting the change or the refusal as an event.
    pub(crate) fn request_mode(
        &mut self,
        mode: Mode,
    ) -> Result<(), crate::commander::CommandError> {
        let before = self.commander.mode;
        let live = self.setpoints_live();
        let r = self.commander.set_mode(mode, live);
        let mut s: heapless::String<50> = heapless::String::new();
        match r {
            Ok(()) if self.commander.mode != before => {
                let _ = write!(s, "mode: {}", self.commander.mode.name());
                self.event(severity::INFO, &s);
            }
            Ok(()) => {}
            Err(e) => {
                let _ = write!(s, "{} refused: {e}", mode.name());
                self.event(severity::WARNING, &s);
            }
        }
        r
    }

    fn config_error(&mut self, what: &str, e: &ConfigError) {
        let mut s: heapless::String<50> = heapless::String::new();
        let _ = write!(s, "{what}: {e}");
        self.event(severity::ERROR, &s);
    }

    /// Builds and certifies the flight controller from the parameters as they are now, at the
    /// vehicle's state (at rest at the origin before the first state): what arming would do.
    pub(crate) fn check_configuration(&mut self) -> Result<(), ConfigError> {
        self.check_clearances()?;
        let body = self
            .state
            .map_or(BodyState::at_rest(Vector3::zeros(), 0.0), |s| s.body);
        // Both references: the on-board one (Mission) and the guided modes'.
        let classes = self.obstacles.classes();
        build_flight(&self.params, &body, &classes, true, &mut self.cert_cache)?;
        build_flight(&self.params, &body, &classes, false, &mut self.cert_cache).map(|_| ())
    }

    /// The clearance parameters are consistent: 0 < δ < δ₁ and the fence margins
    /// 0 ≤ m < m₁ (else the obstacle table could not take an obstacle).
    pub(crate) fn check_clearances(&self) -> Result<(), ConfigError> {
        let p = &self.params;
        if !(p.get(Id::CBF_DELTA) > 0.0) {
            return Err(ConfigError::reason("CBF_DELTA", "must be > 0"));
        }
        if !(p.get(Id::CBF_DELTA) < p.get(Id::CBF_DELTA1)) {
            return Err(ConfigError::reason("CBF_DELTA", "must be < CBF_DELTA1"));
        }
        if !(p.get(Id::CBF_FENCE_MRG) < p.get(Id::CBF_FENCE_MRG1)) {
            return Err(ConfigError::reason(
                "CBF_FENCE_MRG",
                "must be < CBF_FENCE_MRG1",
            ));
        }
        if LossAction::from_param(p.get(Id::COM_OBL_RC_ACT) as i32).is_none() {
            return Err(ConfigError::reason(
                "COM_OBL_RC_ACT",
                "only 4 (land) or 5 (hold)",
            ));
        }
        Ok(())
    }

    /// Arms, after the pre-arm check.
    pub(crate) fn arm(&mut self) -> Result<(), ()> {
        let Some(s) = self.state else {
            self.event(severity::ERROR, "arming refused: no vehicle state");
            return Err(());
        };
        let mission = self.commander.mode == Mode::Mission;
        if let Err(e) = self.check_clearances().and_then(|_| {
            let classes = self.obstacles.classes();
            build_flight(
                &self.params,
                &s.body,
                &classes,
                mission,
                &mut self.cert_cache,
            )
            .map(|_| ())
        }) {
            self.config_error("arming refused", &e);
            return Err(());
        }
        if self.commander.arm(true).is_err() {
            self.event(severity::ERROR, "arming refused: state lost");
            return Err(());
        }
        if self.commander.landed {
            self.land.ground_z_m = s.body.pos_ned_m.z;
        }
        self.home_ned_m = Some(s.body.pos_ned_m);
        self.event(severity::INFO, "armed");
        Ok(())
    }

    /// Disarms (in the air only when `force`d).
    pub(crate) fn disarm(&mut self, force: bool) -> Result<(), ()> {
        let was = self.commander.armed;
        match self.commander.disarm(force) {
            Ok(()) => {
                self.flight = None;
                self.guidance = None;
                if was {
                    self.event(severity::INFO, "disarmed");
                }
                Ok(())
            }
            Err(e) => {
                let mut s: heapless::String<50> = heapless::String::new();
                let _ = write!(s, "disarm refused: {e}");
                self.event(severity::WARNING, &s);
                Err(())
            }
        }
    }

    /// NAV_TAKEOFF to `alt_amsl_m` (None: `MIS_TAKEOFF_ALT` above the ground).
    pub(crate) fn takeoff(&mut self, alt_amsl_m: Option<f32>) -> Result<(), ()> {
        let Some(s) = self.state else {
            self.event(severity::WARNING, "Takeoff refused: no vehicle state");
            return Err(());
        };
        let z = match alt_amsl_m {
            Some(a) => self.frame.home().alt_m as f32 - a,
            None => s.body.pos_ned_m.z - self.params.get(Id::MIS_TAKEOFF_ALT),
        };
        if !(z < s.body.pos_ned_m.z) {
            self.event(severity::WARNING, "Takeoff refused: altitude below vehicle");
            return Err(());
        }
        // No climb higher than the largest take-off height a parameter may ask for.
        let max_climb_m = crate::params::DEFS[Id::MIS_TAKEOFF_ALT as usize].max;
        if s.body.pos_ned_m.z - z > max_climb_m {
            self.event(severity::WARNING, "Takeoff refused: altitude out of range");
            return Err(());
        }
        self.request_mode(Mode::Takeoff).map_err(|_| ())?;
        self.takeoff_z_m = z;
        self.takeoff_reached = false;
        self.applied_mode = None;
        Ok(())
    }

    /// The mode's guidance target.
    fn apply_mode_target(&mut self, s: &BodyState) {
        let Some(g) = self.guidance.as_mut() else {
            return;
        };
        // A new mode starts from where the vehicle is, not from where the reference was: a
        // reference the barrier held the vehicle away from (inside a fence circle, say) would
        // otherwise be held or landed on.
        if self.applied_mode.is_some() {
            let mut here =
                ReferenceSample::at_rest(s.pos_ned_m, heading_rad(&s.rotation().into_inner()));
            here.vel_ned_m_s = s.vel_ned_m_s;
            let _ = g.restart(&here);
        }
        let p = &self.params;
        match self.commander.mode {
            Mode::Hold => g.set_target(Target::Brake, YawTarget::Keep),
            Mode::Takeoff => {
                let c = g.carrot_pos_ned_m();
                g.set_target(
                    Target::Position {
                        pos_ned_m: Vector3::new(c.x, c.y, self.takeoff_z_m),
                        vel_ned_m_s: Vector3::zeros(),
                    },
                    YawTarget::Keep,
                );
            }
            Mode::Land => g.set_target(
                Target::Velocity(Vector3::new(0.0, 0.0, p.get(Id::MPC_LAND_SPEED))),
                YawTarget::Keep,
            ),
            Mode::Offboard => {
                let (t, y) = self.offboard.unwrap_or((Target::Brake, YawTarget::Keep));
                g.set_target(t, y);
            }
            Mode::Mission => {}
        }
        self.applied_mode = Some(self.commander.mode);
    }

    fn guidance_limits(&self, flight: &Flight) -> Limits {
        let p = &self.params;
        // The guided reference is never faster than the certified approach speed.
        let certified = flight
            .certificate()
            .filter(|c| c.limit != cbfly_core::barrier::CertLimit::SearchBound)
            .map_or(f32::INFINITY, |c| c.speed_m_s);
        Limits {
            speed_xy_m_s: p.get(Id::MPC_XY_VEL_MAX).min(certified),
            speed_up_m_s: p.get(Id::MPC_Z_VEL_MAX_UP).min(certified),
            speed_down_m_s: p.get(Id::MPC_Z_VEL_MAX_DN).min(certified),
            accel_xy_m_s2: p.get(Id::MPC_ACC_HOR),
            accel_z_m_s2: p.get(Id::MPC_ACC_Z),
            yaw_rate_rad_s: p.get(Id::MPC_YAWRAUTO_MAX).to_radians(),
            slow_error_m: p.get(Id::GOV_ERR_SLOW),
            stop_error_m: p.get(Id::GOV_ERR_STOP),
        }
    }

    /// Builds (or rebuilds) the flight controller at the vehicle's state `s`.
    fn engage(&mut self, s: &BodyState, time_us: u64) {
        let mission = self.commander.mode == Mode::Mission;
        let classes = self.obstacles.classes();
        match build_flight(&self.params, s, &classes, mission, &mut self.cert_cache) {
            Ok((f, r)) => {
                let dt = 1.0 / self.params.get(Id::COM_RATE_HZ);
                if !mission {
                    let limits = self.guidance_limits(&f);
                    let mut m: heapless::String<50> = heapless::String::new();
                    let _ = write!(m, "guided speed limit {:.2} m/s", limits.speed_xy_m_s);
                    self.event(severity::INFO, &m);
                    let yaw = heading_rad(&s.rotation().into_inner());
                    let restart = self
                        .last_reference
                        .filter(|_| self.guidance.is_none() && self.flight.is_some());
                    let g = Guidance::new(
                        limits,
                        self.params.get(Id::MPC_SP_LAMBDA),
                        dt,
                        s.pos_ned_m,
                        yaw,
                    );
                    match g {
                        Ok(mut g) => {
                            if let Some(r) = restart {
                                let _ = g.restart(&r);
                            }
                            self.guidance = Some(g);
                            self.applied_mode = None;
                        }
                        Err(e) => {
                            self.config_error("disarmed", &ConfigError::param("MPC_SP_LAMBDA", e));
                            let _ = self.commander.disarm(true);
                            return;
                        }
                    }
                } else {
                    self.guidance = None;
                }
                self.flight = Some(f);
                self.reference = Some(r);
                self.engaged_at_us = time_us;
            }
            Err(e) => {
                self.config_error("disarmed", &e);
                let _ = self.commander.disarm(true);
            }
        }
        self.commander.engage_pending = false;
    }

    /// Runs the tick stamped `time_us` (lockstep: the HIL_SENSOR's simulator time; real time:
    /// the monotonic clock), sending the diagnostics and the actuator message. The controller's
    /// dt is the time since the last tick (clamped to [½, 4]× the nominal period), as PX4
    /// computes it. `link_errors` goes into the diagnostics; `compute_us` is called right
    /// before they are encoded, to stamp how long the tick took.
    #[allow(clippy::too_many_arguments)]
    pub fn tick(
        &mut self,
        time_us: u64,
        lockstep: bool,
        link_errors: u32,
        deadline_misses: u32,
        compute_us: &dyn Fn() -> f32,
        out: &mut Outbox,
    ) -> TickOutput {
        self.tick_probed(
            time_us,
            lockstep,
            link_errors,
            deadline_misses,
            compute_us,
            out,
            &mut NoProbe,
        )
    }

    /// [`tick`](Self::tick) with stage marks for a timing probe ([`Stage`]: commander,
    /// reference, law, filter, mixer, monitor, encode, in that order; the caller marks the
    /// decode before it and the end after it). The same computation, bit for bit.
    #[allow(clippy::too_many_arguments)]
    pub fn tick_probed<P: StageProbe>(
        &mut self,
        time_us: u64,
        lockstep: bool,
        link_errors: u32,
        deadline_misses: u32,
        compute_us: &dyn Fn() -> f32,
        out: &mut Outbox,
        probe: &mut P,
    ) -> TickOutput {
        probe.enter(Stage::Commander);
        let nominal_dt = 1.0 / self.params.get(Id::COM_RATE_HZ);
        let dt_s = match self.last_tick_us {
            Some(last) if time_us > last => {
                ((time_us - last) as f32 * 1e-6).clamp(0.5 * nominal_dt, 4.0 * nominal_dt)
            }
            _ => nominal_dt,
        };
        self.last_tick_us = Some(time_us);
        self.lockstep = lockstep;
        self.stats.ticks = self.stats.ticks.wrapping_add(1);
        let timeout_us = (self.params.get(Id::COM_OBS_TIMEOUT) * 1e6) as u64;
        self.obstacles.expire(time_us, timeout_us);

        // 1. Commander.
        let inputs = TickInputs {
            now_us: time_us,
            last_setpoint_us: self.last_setpoint_us,
            offboard_loss_us: (self.params.get(Id::COM_OF_LOSS_T) * 1e6) as u64,
            loss_action: LossAction::from_param(self.params.get(Id::COM_OBL_RC_ACT) as i32)
                .unwrap_or(LossAction::Hold),
            takeoff_reached: self.takeoff_reached,
            on_ground: self.on_ground,
        };
        if let Some(e) = self.commander.on_tick(&inputs) {
            self.on_commander_event(e);
        }

        let mut output = TickOutput {
            controls: [0.0; 16],
            diag: TickDiagnostics::default(),
        };
        let mut ran = false;
        let state = self.state;
        if let Some(s) = state.filter(|_| self.commander.flying()) {
            if self.commander.engage_pending || self.flight.is_none() {
                self.engage(&s.body, time_us);
            }
            if self.applied_mode != Some(self.commander.mode) {
                self.apply_mode_target(&s.body);
            }
            ran = self.control(&s.body, time_us, dt_s, &mut output, probe);
        } else if self.flight.is_some() {
            // Idle on the ground (or disarmed): the controller is dropped.
            self.flight = None;
            self.guidance = None;
        }
        probe.enter(Stage::Monitor);
        // The land detector and the take-off check, for the next tick's commander.
        if let Some(s) = state {
            let p = &self.params;
            let hover = p.get(Id::VEH_MASS) * p.get(Id::VEH_GRAVITY);
            let thrust_ratio = if ran {
                output.diag.thrust_n / hover
            } else {
                0.0
            };
            let ref_below_m = match (&self.last_reference, ran) {
                (Some(r), true) => r.pos_ned_m.z - s.body.pos_ned_m.z,
                _ => 0.0,
            };
            self.on_ground = self.land.on_ground(
                self.commander.landed,
                &s.body,
                thrust_ratio,
                ref_below_m,
                dt_s,
            );
            self.takeoff_reached = (s.body.pos_ned_m.z - self.takeoff_z_m).abs() < 0.2;
        }
        if !ran {
            output.diag.governor_scale = 1.0;
            output.diag.active_obstacle = -1;
            output.diag.obstacles = self.obstacles.table().0.len() as u32;
            self.last_diag = None;
        } else {
            self.last_diag = Some(output.diag);
        }
        let d = &mut output.diag;
        d.ticks = self.stats.ticks;
        d.mode = self.commander.mode_word();
        d.link_errors = link_errors;
        d.deadline_misses = deadline_misses;
        probe.enter(Stage::Encode);
        d.compute_us = compute_us();
        out.push::<DebugFloatArray>(&d.to_message(time_us));
        out.push(&HilActuatorControls {
            time_usec: time_us,
            flags: u64::from(lockstep),
            controls: output.controls,
            mode: self.commander.base_mode(),
        });
        output
    }

    /// The reference and the controller; false when no controller is engaged.
    fn control<P: StageProbe>(
        &mut self,
        body: &BodyState,
        time_us: u64,
        dt_s: f32,
        output: &mut TickOutput,
        probe: &mut P,
    ) -> bool {
        let Some(flight) = self.flight.as_mut() else {
            return false;
        };
        probe.enter(Stage::Reference);
        let t_s = (time_us.saturating_sub(self.engaged_at_us)) as f32 * 1e-6;
        let (table, _) = self.obstacles.table();
        let mut steered = None;
        let r: ReferenceSample<f32> = match (self.commander.mode, &self.reference) {
            (Mode::Mission, Some(r)) => {
                let st = flight.steer(r, &body.pos_ned_m, table, t_s, dt_s);
                steered = Some(st);
                st.sample
            }
            _ => match self.guidance.as_mut() {
                Some(g) => {
                    let err = self
                        .last_reference
                        .map_or(0.0, |r| (r.pos_ned_m - body.pos_ned_m).norm());
                    g.step(&body.pos_ned_m, err)
                }
                None => ReferenceSample::at_rest(body.pos_ned_m, 0.0),
            },
        };
        *output = flight.step_probed(body, &r, table, dt_s, probe);
        let d = &mut output.diag;
        match &steered {
            Some(st) => {
                d.governor_scale = st.scale;
                d.governor_flags = st.flags.bits();
                d.reference_time_s = st.reference_time_s;
            }
            None => {
                d.governor_scale = 1.0;
                d.reference_time_s = t_s;
            }
        }
        let approach = flight
            .plan()
            .governor
            .map_or(f32::INFINITY, |g| g.approach_speed_m_s);
        let err = (r.pos_ned_m - body.pos_ned_m).norm();
        self.flight_events.note(
            time_us,
            d,
            approach,
            err,
            body.vel_ned_m_s.norm(),
            dt_s,
            &mut self.log,
        );
        self.last_reference = Some(r);
        true
    }

    fn on_commander_event(&mut self, e: Event) {
        let mut s: heapless::String<50> = heapless::String::new();
        match e {
            Event::OffboardLost(mode) => {
                let _ = write!(s, "failsafe: offboard lost, {}", mode.name());
                self.event(severity::WARNING, &s);
            }
            Event::TakeoffDone => self.event(severity::INFO, "takeoff done: Hold"),
            Event::Landed => {
                self.flight = None;
                self.guidance = None;
                self.event(severity::INFO, "landed: disarmed");
            }
            Event::LiftedOff => self.event(severity::INFO, "in the air"),
        }
    }
}

#[cfg(test)]
mod cert_cache_tests {
    use super::*;

    #[test]
    fn a_certification_is_reused_only_for_the_same_parameters_classes_and_reference() {
        let p = Params::new();
        let body = BodyState::at_rest(Vector3::zeros(), 0.0);
        let classes = [(0.9f32, 1.8f32)];
        let mut cache = CertCache::default();
        let (first, _) = build_flight(&p, &body, &classes, true, &mut cache).unwrap();
        // Kept for this configuration, and only for it.
        assert!(cache.get(&p, &classes, true).is_some());
        assert!(cache.get(&p, &classes, false).is_none());
        assert!(cache.get(&p, &[(0.5, 3.0)], true).is_none());
        let mut other = p.clone();
        other.set_id(Id::TRK_POLE1, 2.5).unwrap();
        assert!(cache.get(&other, &classes, true).is_none());
        // A flight built from the kept certification is certified as one built afresh.
        let (again, _) = build_flight(&p, &body, &classes, true, &mut cache).unwrap();
        let reference = onboard_reference(&p).unwrap();
        let mut fresh = Flight::new(&p, &body, &reference).unwrap();
        let direct = fresh
            .certify(&classes, &reference, 1.0 / p.get(Id::COM_RATE_HZ))
            .unwrap();
        assert!(direct.is_some());
        assert_eq!(first.certificate(), direct);
        assert_eq!(again.certificate(), direct);
        assert_eq!(again.plan().governor, fresh.plan().governor);
    }
}
