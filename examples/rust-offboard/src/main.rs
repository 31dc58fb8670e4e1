//! `cbfly-rust-offboard`: an offboard client on the `mavlink` crate, the way a user would write
//! one against cbfly (or PX4). Plain std threads, no async:
//!
//! 1. listens on `udpin:0.0.0.0:PORT` (PX4's offboard/API port, 14540 by default) and waits
//!    for the autopilot's HEARTBEAT (system 1, component 1, autopilot PX4);
//! 2. sends its own HEARTBEAT at 1 Hz (a ground station: system 245, component 190);
//! 3. waits for health: SYS_STATUS with GPS and the pre-arm check present, enabled and healthy,
//!    and a HOME_POSITION (asked for with MAV_CMD_REQUEST_MESSAGE);
//! 4. arms (MAV_CMD_COMPONENT_ARM_DISARM), takes off (MAV_CMD_NAV_TAKEOFF, NaN parameters: the
//!    autopilot climbs to MIS_TAKEOFF_ALT) and waits until airborne;
//! 5. uploads a geofence: one exclusion circle across the path (the mission protocol with
//!    mission_type FENCE);
//! 6. streams SET_POSITION_TARGET_LOCAL_NED at 20 Hz, switches to OFFBOARD, flies to a goal
//!    behind the circle, then a velocity setpoint back towards it (the barrier must stop it);
//! 7. lands (MAV_CMD_NAV_LAND) and waits for the disarm.
//!
//! All along it records, from its own LOCAL_POSITION_NED telemetry, how close the vehicle came
//! to the circle's centre. It ends with one JSON line (`{"ok":…,"min_fence_distance_m":…}`) and
//! exits 0 only if every step succeeded and the vehicle stayed out of the circle.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use clap::Parser;
use mavlink::dialects::common::{self as mav, MavMessage};
use mavlink::{MavConnection, MavHeader, MavlinkVersion};

/// Our identity on the link: a ground station.
const OUR_SYSTEM: u8 = 245;
const OUR_COMPONENT: u8 = 190;
/// The autopilot's.
const VEHICLE_SYSTEM: u8 = 1;
const VEHICLE_COMPONENT: u8 = 1;
/// PX4's custom_mode for OFFBOARD (main mode 6 in bits 16..24).
const PX4_OFFBOARD: u32 = 6 << 16;
/// type_mask: position only (velocity, acceleration, yaw rate ignored), and velocity only.
const TYPE_MASK_POSITION: u16 = 2552;
const TYPE_MASK_VELOCITY: u16 = 2503;
/// Where PX4 SITL puts home when the vehicle does not say otherwise.
const DEFAULT_HOME_DEG: (f64, f64) = (47.397742, 8.545594);
const EARTH_RADIUS_M: f64 = 6_371_000.0;

#[derive(Parser, Debug)]
#[command(about = "Fly a geofenced offboard mission over MAVLink with the `mavlink` crate")]
struct Args {
    /// UDP port to listen on (the autopilot's offboard/API link sends here).
    #[arg(long, default_value_t = 14540)]
    port: u16,
    /// Goal, north of home [m].
    #[arg(long, default_value_t = 20.0)]
    north: f32,
    /// Goal, east of home [m].
    #[arg(long, default_value_t = 0.0)]
    east: f32,
    /// Exclusion circle centre, north of home [m].
    #[arg(long, default_value_t = 10.0)]
    fence_north: f32,
    /// Exclusion circle centre, east of home [m] (a little off the line, so the vehicle has
    /// a side to go round).
    #[arg(long, default_value_t = 0.5)]
    fence_east: f32,
    /// Exclusion circle radius [m].
    #[arg(long, default_value_t = 3.0)]
    fence_radius: f32,
    /// Give up after this many seconds (wall clock) [s].
    #[arg(long, default_value_t = 180.0)]
    timeout: f64,
}

/// What the client has seen of the vehicle.
#[derive(Default)]
struct State {
    base_mode: u8,
    custom_mode: u32,
    landed_state: Option<mav::MavLandedState>,
    /// North, east, down [m] and their rates [m/s].
    position: Option<[f32; 3]>,
    velocity: [f32; 3],
    /// Home in the local frame [m], and geodetic [deg].
    home_local: Option<[f32; 3]>,
    home_deg: Option<(f64, f64)>,
    healthy: bool,
    /// The circle's centre in the local frame, once uploaded; the closest approach to it.
    fence_centre: Option<[f32; 2]>,
    min_fence_distance: f32,
    max_altitude: f32,
}

/// The link: a receiving thread feeds `rx`; sends go straight out.
struct Link {
    conn: Arc<dyn MavConnection<MavMessage> + Send + Sync>,
    rx: Receiver<(MavHeader, MavMessage)>,
    state: State,
    deadline: Instant,
}

impl Link {
    fn send(&self, msg: &MavMessage) {
        let header = MavHeader {
            system_id: OUR_SYSTEM.into(),
            component_id: OUR_COMPONENT,
            sequence: 0,
        };
        // Before the autopilot's first packet `udpin` has nobody to send to; that is fine.
        let _ = self.conn.send(&header, msg);
    }

    /// Handles one message from the vehicle, updating the state.
    fn absorb(&mut self, h: &MavHeader, msg: &MavMessage) {
        if h.system_id != u32::from(VEHICLE_SYSTEM) {
            return;
        }
        let s = &mut self.state;
        match msg {
            MavMessage::HEARTBEAT(hb) if h.component_id == VEHICLE_COMPONENT => {
                s.base_mode = hb.base_mode.bits();
                s.custom_mode = hb.custom_mode;
            }
            MavMessage::SYS_STATUS(st) => {
                let need = mav::MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS.bits()
                    | mav::MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK.bits();
                let all = |b: u32| b & need == need;
                s.healthy = all(st.onboard_control_sensors_present.bits())
                    && all(st.onboard_control_sensors_enabled.bits())
                    && all(st.onboard_control_sensors_health.bits());
            }
            MavMessage::EXTENDED_SYS_STATE(e) => s.landed_state = Some(e.landed_state),
            MavMessage::HOME_POSITION(hp) => {
                s.home_local = Some([hp.x, hp.y, hp.z]);
                s.home_deg = Some((
                    f64::from(hp.latitude) * 1e-7,
                    f64::from(hp.longitude) * 1e-7,
                ));
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                s.position = Some([p.x, p.y, p.z]);
                s.velocity = [p.vx, p.vy, p.vz];
                s.max_altitude = s.max_altitude.max(-p.z);
                if let Some([n, e]) = s.fence_centre {
                    s.min_fence_distance = s.min_fence_distance.min((p.x - n).hypot(p.y - e));
                }
            }
            MavMessage::STATUSTEXT(t) => {
                let text: Vec<u8> = t.text.iter().copied().take_while(|&b| b != 0).collect();
                eprintln!("vehicle: {}", String::from_utf8_lossy(&text));
            }
            _ => {}
        }
    }

    /// Receives until `want` returns a value, or `within` has passed (or the overall timeout).
    fn wait_for<T>(
        &mut self,
        what: &str,
        within: Duration,
        mut want: impl FnMut(&State, &MavHeader, &MavMessage) -> Option<T>,
    ) -> Result<T, String> {
        let until = (Instant::now() + within).min(self.deadline);
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok((h, msg)) => {
                    self.absorb(&h, &msg);
                    if let Some(v) = want(&self.state, &h, &msg) {
                        return Ok(v);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    return Err(format!("timed out waiting for {what}"))
                }
                Err(RecvTimeoutError::Disconnected) => return Err("the link closed".into()),
            }
        }
    }

    /// Waits until the state satisfies `cond`.
    fn wait_until(
        &mut self,
        what: &str,
        within: Duration,
        mut cond: impl FnMut(&State) -> bool,
    ) -> Result<(), String> {
        self.wait_for(what, within, |s, _, _| cond(s).then_some(()))
    }

    /// Sends a COMMAND_LONG and waits for its COMMAND_ACK (addressed to us); retries a few
    /// times when no answer comes, fails on any result but ACCEPTED.
    fn command(&mut self, command: mav::MavCmd, params: [f32; 7]) -> Result<(), String> {
        for confirmation in 0..3u8 {
            self.send(&MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
                target_system: VEHICLE_SYSTEM,
                target_component: VEHICLE_COMPONENT,
                command,
                confirmation,
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
            }));
            let ack = self.wait_for(
                &format!("COMMAND_ACK {command:?}"),
                Duration::from_secs(2),
                |_, _, m| match m {
                    MavMessage::COMMAND_ACK(a)
                        if a.command == command
                            && a.target_system == OUR_SYSTEM
                            && a.target_component == OUR_COMPONENT
                            && a.result != mav::MavResult::MAV_RESULT_IN_PROGRESS =>
                    {
                        Some(a.result)
                    }
                    _ => None,
                },
            );
            match ack {
                Ok(mav::MavResult::MAV_RESULT_ACCEPTED) => return Ok(()),
                Ok(other) => return Err(format!("{command:?} refused: {other:?}")),
                Err(_) if Instant::now() < self.deadline => continue,
                Err(e) => return Err(e),
            }
        }
        Err(format!("{command:?}: no COMMAND_ACK"))
    }
}

/// The setpoint the streaming thread sends at 20 Hz (`None`: nothing).
#[derive(Clone, Copy)]
enum Setpoint {
    Position([f32; 3]),
    Velocity([f32; 3]),
}

fn setpoint_message(sp: Setpoint, time_boot_ms: u32) -> MavMessage {
    let (type_mask, p, v) = match sp {
        Setpoint::Position(p) => (TYPE_MASK_POSITION, p, [0.0; 3]),
        Setpoint::Velocity(v) => (TYPE_MASK_VELOCITY, [0.0; 3], v),
    };
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(mav::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        target_system: VEHICLE_SYSTEM,
        target_component: VEHICLE_COMPONENT,
        coordinate_frame: mav::MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: mav::PositionTargetTypemask::from_bits_retain(type_mask),
        x: p[0],
        y: p[1],
        z: p[2],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
    })
}

/// The latitude and longitude `north`/`east` metres from `home`: PX4's local projection
/// (azimuthal equidistant on a sphere), inverted.
fn offset_deg(home: (f64, f64), north: f64, east: f64) -> (f64, f64) {
    let (lat0, lon0) = (home.0.to_radians(), home.1.to_radians());
    let (x, y) = (north / EARTH_RADIUS_M, east / EARTH_RADIUS_M);
    let c = x.hypot(y);
    if c == 0.0 {
        return home;
    }
    let (sin_c, cos_c) = c.sin_cos();
    let lat = (cos_c * lat0.sin() + x * sin_c * lat0.cos() / c).asin();
    let lon = lon0 + (y * sin_c).atan2(c * lat0.cos() * cos_c - x * lat0.sin() * sin_c);
    (lat.to_degrees(), lon.to_degrees())
}

/// Uploads the fence: one exclusion circle (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION) at
/// `centre_deg` with `radius` [m].
fn upload_fence(link: &mut Link, centre_deg: (f64, f64), radius: f32) -> Result<(), String> {
    let fence = mav::MavMissionType::MAV_MISSION_TYPE_FENCE;
    link.send(&MavMessage::MISSION_COUNT(mav::MISSION_COUNT_DATA {
        count: 1,
        target_system: VEHICLE_SYSTEM,
        target_component: VEHICLE_COMPONENT,
        mission_type: fence,
        opaque_id: 0,
    }));
    let item = MavMessage::MISSION_ITEM_INT(mav::MISSION_ITEM_INT_DATA {
        param1: radius,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: (centre_deg.0 * 1e7).round() as i32,
        y: (centre_deg.1 * 1e7).round() as i32,
        z: 0.0,
        seq: 0,
        command: mav::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        target_system: VEHICLE_SYSTEM,
        target_component: VEHICLE_COMPONENT,
        frame: mav::MavFrame::MAV_FRAME_GLOBAL,
        current: 0,
        autocontinue: 0,
        mission_type: fence,
    });
    // Answer every request for item 0 until the vehicle acknowledges the upload.
    let ack = link.wait_for(
        "the fence upload",
        Duration::from_secs(10),
        |_, _, m| match m {
            MavMessage::MISSION_REQUEST_INT(r) if r.mission_type == fence && r.seq == 0 => {
                Some(None)
            }
            MavMessage::MISSION_ACK(a) if a.mission_type == fence => Some(Some(a.mavtype)),
            _ => None,
        },
    );
    let mut ack = ack?;
    while ack.is_none() {
        link.send(&item);
        ack = link.wait_for("MISSION_ACK", Duration::from_secs(5), |_, _, m| match m {
            MavMessage::MISSION_REQUEST_INT(r) if r.mission_type == fence && r.seq == 0 => {
                Some(None)
            }
            MavMessage::MISSION_ACK(a) if a.mission_type == fence => Some(Some(a.mavtype)),
            _ => None,
        })?;
    }
    match ack {
        Some(mav::MavMissionResult::MAV_MISSION_ACCEPTED) => Ok(()),
        other => Err(format!("fence upload refused: {other:?}")),
    }
}

/// How the flight went.
#[derive(Default)]
struct Outcome {
    reached: bool,
    velocity_tracked: bool,
    landed: bool,
    disarmed: bool,
}

fn fly(
    args: &Args,
    link: &mut Link,
    setpoint: &Mutex<Option<Setpoint>>,
    out: &mut Outcome,
) -> Result<(), String> {
    let vehicle = link.wait_for(
        "the autopilot's HEARTBEAT",
        Duration::from_secs(30),
        |_, h, m| match m {
            MavMessage::HEARTBEAT(hb)
                if h.component_id == VEHICLE_COMPONENT
                    && hb.autopilot == mav::MavAutopilot::MAV_AUTOPILOT_PX4 =>
            {
                Some(h.system_id)
            }
            _ => None,
        },
    )?;
    eprintln!("autopilot: system {vehicle}");

    // Health, and home: ask for HOME_POSITION once a second until it comes.
    while !(link.state.healthy && link.state.home_local.is_some()) {
        link.send(&MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            target_system: VEHICLE_SYSTEM,
            target_component: VEHICLE_COMPONENT,
            command: mav::MavCmd::MAV_CMD_REQUEST_MESSAGE,
            confirmation: 0,
            param1: 242.0, // HOME_POSITION
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
        }));
        let _ = link.wait_until("health and home", Duration::from_secs(1), |s| {
            s.healthy && s.home_local.is_some()
        });
        if Instant::now() >= link.deadline {
            return Err(format!(
                "no health (SYS_STATUS GPS and pre-arm healthy: {}) or no HOME_POSITION ({})",
                link.state.healthy,
                link.state.home_local.is_some()
            ));
        }
    }
    let home = link.state.home_local.unwrap_or_default();
    eprintln!("healthy; home at local {home:?}");

    link.command(
        mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )?;
    let nan = f32::NAN;
    link.command(mav::MavCmd::MAV_CMD_NAV_TAKEOFF, [nan; 7])?;
    link.wait_until(
        "the takeoff (z < -2.2 m, in air)",
        Duration::from_secs(30),
        |s| {
            s.position.is_some_and(|p| p[2] < home[2] - 2.2)
                && s.landed_state == Some(mav::MavLandedState::MAV_LANDED_STATE_IN_AIR)
        },
    )?;
    eprintln!("airborne at {:?}", link.state.position);

    // The fence, relative to home.
    let home_deg = link.state.home_deg.unwrap_or(DEFAULT_HOME_DEG);
    let centre = offset_deg(home_deg, args.fence_north.into(), args.fence_east.into());
    upload_fence(link, centre, args.fence_radius)?;
    link.state.fence_centre = Some([home[0] + args.fence_north, home[1] + args.fence_east]);
    link.state.min_fence_distance = f32::INFINITY;
    eprintln!(
        "fence uploaded: circle r = {} m at {centre:?}",
        args.fence_radius
    );

    // Offboard: stream a setpoint (hold here) before asking for the mode, as PX4 requires.
    let here = link.state.position.unwrap_or(home);
    let altitude = here[2];
    *setpoint.lock().unwrap() = Some(Setpoint::Position(here));
    let _ = link.wait_until("", Duration::from_secs(1), |_| false);
    link.command(
        mav::MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )?;
    link.wait_until("OFFBOARD in the HEARTBEAT", Duration::from_secs(5), |s| {
        s.custom_mode == PX4_OFFBOARD
    })?;
    eprintln!("offboard");

    // Position: to the goal, behind the circle.
    let goal = [home[0] + args.north, home[1] + args.east, altitude];
    *setpoint.lock().unwrap() = Some(Setpoint::Position(goal));
    let near_goal = |s: &State| {
        s.position
            .is_some_and(|p| (p[0] - goal[0]).hypot(p[1] - goal[1]) < 0.5)
    };
    link.wait_until("the goal", Duration::from_secs(60), near_goal)?;
    out.reached = true;
    eprintln!("goal reached at {:?}", link.state.position);

    // Velocity: back towards the circle at 1 m/s, until the barrier has stopped the vehicle
    // (4 m flown, slower than 0.2 m/s) or it has gone past the circle (or 25 s). Tracked:
    // within 0.3 m/s once 2 m from the start, wherever the circle is more than 2 m beyond
    // its radius (positions, not times: independent of the simulation speed).
    let v = [-1.0, 0.0, 0.0];
    *setpoint.lock().unwrap() = Some(Setpoint::Velocity(v));
    let (mut worst, mut samples) = (0.0f32, 0);
    let centre = link.state.fence_centre.unwrap_or_default();
    let radius = args.fence_radius;
    let mut start: Option<[f32; 2]> = None;
    let _ = link.wait_for(
        "the end of the velocity phase",
        Duration::from_secs(25),
        |s, _, m| {
            let MavMessage::LOCAL_POSITION_NED(p) = m else {
                return (s.custom_mode != PX4_OFFBOARD).then_some(());
            };
            let [n0, e0] = *start.get_or_insert([p.x, p.y]);
            let flown = (p.x - n0).hypot(p.y - e0);
            let clear = (p.x - centre[0]).hypot(p.y - centre[1]) >= radius + 2.0;
            let speed = (p.vx * p.vx + p.vy * p.vy + p.vz * p.vz).sqrt();
            if flown >= 2.0 && clear {
                let e =
                    ((p.vx - v[0]).powi(2) + (p.vy - v[1]).powi(2) + (p.vz - v[2]).powi(2)).sqrt();
                worst = worst.max(e);
                samples += 1;
            }
            let stopped = flown >= 4.0 && speed < 0.2;
            let past = p.x < centre[0] - radius;
            (stopped || past || s.custom_mode != PX4_OFFBOARD).then_some(())
        },
    );
    if link.state.custom_mode != PX4_OFFBOARD {
        return Err(format!(
            "left OFFBOARD during the velocity setpoint: custom_mode {}",
            link.state.custom_mode
        ));
    }
    out.velocity_tracked = samples >= 5 && worst < 0.3;
    *setpoint.lock().unwrap() = Some(Setpoint::Velocity([0.0; 3]));

    link.command(mav::MavCmd::MAV_CMD_NAV_LAND, [nan; 7])?;
    *setpoint.lock().unwrap() = None;
    link.wait_until("the landing and disarm", Duration::from_secs(60), |s| {
        s.base_mode & mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED.bits() == 0
    })?;
    out.disarmed = true;
    out.landed = link.state.landed_state == Some(mav::MavLandedState::MAV_LANDED_STATE_ON_GROUND);
    eprintln!("landed and disarmed");
    if !out.velocity_tracked {
        return Err(format!(
            "velocity setpoint not tracked away from the circle: error up to {worst} m/s over \
             {samples} samples"
        ));
    }
    Ok(())
}

fn main() {
    let args = Args::parse();
    let address = format!("udpin:0.0.0.0:{}", args.port);
    let mut conn = match mavlink::connect::<MavMessage>(&address) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("cannot listen on {address}: {e}");
            std::process::exit(2);
        }
    };
    conn.set_protocol_version(MavlinkVersion::V2);
    let conn: Arc<dyn MavConnection<MavMessage> + Send + Sync> = Arc::new(conn);

    // Receiving thread.
    let (tx, rx) = mpsc::channel();
    let c = Arc::clone(&conn);
    thread::spawn(move || loop {
        // Messages outside the dialect or with bad CRCs come back as errors: skip them.
        if let Ok(m) = c.recv() {
            if tx.send(m).is_err() {
                return;
            }
        }
    });

    let mut link = Link {
        conn: Arc::clone(&conn),
        rx,
        state: State {
            min_fence_distance: f32::INFINITY,
            ..State::default()
        },
        deadline: Instant::now() + Duration::from_secs_f64(args.timeout),
    };

    // HEARTBEAT at 1 Hz and the setpoint at 20 Hz, from one thread.
    let setpoint: Arc<Mutex<Option<Setpoint>>> = Arc::new(Mutex::new(None));
    let (c, sp) = (Arc::clone(&conn), Arc::clone(&setpoint));
    let t0 = Instant::now();
    thread::spawn(move || {
        let header = MavHeader {
            system_id: OUR_SYSTEM.into(),
            component_id: OUR_COMPONENT,
            sequence: 0,
        };
        let heartbeat = MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: mav::MavType::MAV_TYPE_GCS,
            autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: mav::MavModeFlag::empty(),
            system_status: mav::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        for tick in 0u64.. {
            if tick % 20 == 0 {
                let _ = c.send(&header, &heartbeat);
            }
            let current = *sp.lock().unwrap();
            if let Some(s) = current {
                let _ = c.send(
                    &header,
                    &setpoint_message(s, t0.elapsed().as_millis() as u32),
                );
            }
            thread::sleep(Duration::from_millis(50));
        }
    });

    let mut out = Outcome::default();
    let result = fly(&args, &mut link, &setpoint, &mut out);
    let s = &link.state;
    let min = s.min_fence_distance;
    let outside = min.is_finite() && min >= args.fence_radius;
    let ok = result.is_ok() && outside;
    let error = match (&result, outside) {
        (Err(e), _) => Some(e.clone()),
        (Ok(()), false) => Some(format!(
            "entered the exclusion circle: {min} m from its centre, radius {} m",
            args.fence_radius
        )),
        _ => None,
    };
    let summary = serde_json::json!({
        "client": "rust-mavlink",
        "ok": ok,
        "min_fence_distance_m": if min.is_finite() { Some(min) } else { None },
        "fence_radius_m": args.fence_radius,
        "fence_centre_ne_m": s.fence_centre,
        "reached": out.reached,
        "velocity_tracked": out.velocity_tracked,
        "landed": out.landed,
        "disarmed": out.disarmed,
        "max_altitude_m": s.max_altitude,
        "error": error,
    });
    println!("{summary}");
    std::process::exit(if ok { 0 } else { 1 });
}
