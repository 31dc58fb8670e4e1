//! Set-up before t = 0, as a ground station would do it (docs/architecture.md §3):
//!
//! 1. [`handshake`]: wait for the firmware's HEARTBEAT (PX4 speaks first);
//! 2. [`upload_params`]: every parameter the scenario implies (PARAM_SET, each checked
//!    against its PARAM_VALUE echo);
//! 3. [`upload_fence`]: the fence circles (the mission protocol, as MAVSDK uploads them);
//! 4. for `cbfly-sim run` only: [`first_tick`], one sensor set at t = −dt so the firmware has
//!    a state to arm on, then [`arm_and_start_mission`], ARM (400) and DO_SET_MODE
//!    AUTO.MISSION (176), each checked against its ACK. `cbfly-sim sitl` leaves the firmware
//!    disarmed, for a ground station or an offboard API to fly.
//!
//! Every wait fails on a dead firmware or a timeout, and ends with [`SitlError::Stopped`] when
//! the stop flag is set.

use std::time::{Duration, Instant};

use cbfly_link::geo::{deg_to_e7, GeoPoint, LocalFrame};
use cbfly_link::messages::{
    CommandAck, CommandLong, Heartbeat, HilActuatorControls, MissionAck, MissionCount,
    MissionItemInt, MissionRequestInt, ParamSet, ParamValue,
};
use cbfly_link::{Frame, Message};

use super::link::{Link, SitlError};
use super::process::Running;
use super::step::{is_sphere, Stepper};
use crate::scenario::{Scenario, ScenarioObstacle};

/// How long the firmware may take to send its first HEARTBEAT.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(30);

/// Waits for the firmware's first HEARTBEAT.
pub fn handshake(link: &mut Link, running: &mut Running) -> Result<(), SitlError> {
    let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    let mut heard = false;
    while !heard {
        link.check_stop()?;
        if let Some(why) = running.dead() {
            return Err(format!("{why} before its first HEARTBEAT").into());
        }
        if Instant::now() > deadline {
            return Err(format!(
                "no HEARTBEAT from the firmware within {} s",
                HANDSHAKE_TIMEOUT.as_secs()
            )
            .into());
        }
        link.poll(Duration::from_millis(100), &mut |f| {
            heard |= f.message_id == Heartbeat::ID
        })?;
    }
    Ok(())
}

/// Waits until `on` says so, polling the link; fails on a dead firmware or timeout.
pub fn wait_for(
    link: &mut Link,
    running: &mut Running,
    what: &str,
    timeout: Duration,
    on: &mut dyn FnMut(&Frame) -> bool,
) -> Result<(), SitlError> {
    let deadline = Instant::now() + timeout;
    let mut done = false;
    while !done {
        link.check_stop()?;
        if let Some(why) = running.dead() {
            return Err(format!("{why} while waiting for {what}").into());
        }
        if Instant::now() > deadline {
            return Err(format!(
                "the firmware did not answer ({what}) within {:.1} s",
                timeout.as_secs_f64()
            )
            .into());
        }
        link.poll(Duration::from_millis(20), &mut |f| done |= on(f))?;
    }
    Ok(())
}

/// How long a request waits for a late answer after its last retry: a firmware on a
/// microcontroller (QEMU's Cortex-M4F) can take seconds to re-certify its configuration after a
/// PARAM_SET, while a retry only queues behind it.
pub const LATE_ANSWER_WAIT: Duration = Duration::from_secs(20);

/// Sends `msg` and waits 0.5 s for the answer `answer` picks out, up to four times (as MAVSDK
/// retries), then up to [`LATE_ANSWER_WAIT`] more for a late one; `None` when none came. A dead
/// firmware is an error.
fn request<M: Message, T>(
    link: &mut Link,
    running: &mut Running,
    msg: &M,
    what: &str,
    answer: &mut dyn FnMut(&Frame) -> Option<T>,
) -> Result<Option<T>, SitlError> {
    let mut got = None;
    for _ in 0..4 {
        link.send(msg)?;
        let r = wait_for(link, running, what, Duration::from_millis(500), &mut |f| {
            if got.is_none() {
                got = answer(f);
            }
            got.is_some()
        });
        match r {
            Ok(()) => break,
            Err(SitlError::Stopped) => return Err(SitlError::Stopped),
            // Only a timeout is retried; a dead firmware ends the run.
            Err(e) if running.dead().is_some() => return Err(e),
            Err(_) => {}
        }
    }
    if got.is_none() {
        let r = wait_for(link, running, what, LATE_ANSWER_WAIT, &mut |f| {
            if got.is_none() {
                got = answer(f);
            }
            got.is_some()
        });
        match r {
            Err(SitlError::Stopped) => return Err(SitlError::Stopped),
            Err(e) if running.dead().is_some() => return Err(e),
            _ => {}
        }
    }
    Ok(got)
}

fn command(
    link: &mut Link,
    running: &mut Running,
    cmd: u16,
    p: [f32; 3],
    what: &str,
) -> Result<(), SitlError> {
    let msg = CommandLong {
        command: cmd,
        param1: p[0],
        param2: p[1],
        param3: p[2],
        target_system: 1,
        target_component: 1,
        ..Default::default()
    };
    let result = request(link, running, &msg, what, &mut |f| {
        f.decode::<CommandAck>()
            .filter(|a| a.command == cmd)
            .map(|a| a.result)
    })?;
    match result {
        Some(0) => Ok(()),
        Some(r) => Err(format!(
            "the firmware refused {what} (MAV_RESULT {r}); see its STATUSTEXT in flight.tlog"
        )
        .into()),
        None => Err(format!("no COMMAND_ACK for {what}").into()),
    }
}

/// Sets every parameter in `params`, checking each echo. The firmware checks the whole
/// configuration at every set and keeps its old value when a set would leave it invalid (for
/// example the hierarchical airframe before its attitude gains); so what it refused is set
/// again after the others, pass after pass while a pass gets something accepted. What it
/// still refuses then is the error. A set that every firmware accepts in order is sent once.
pub fn upload_params(
    link: &mut Link,
    running: &mut Running,
    params: &[(&'static str, f32)],
) -> Result<(), SitlError> {
    let mut pending: Vec<(&'static str, f32)> = params.to_vec();
    loop {
        let mut refused = Vec::new();
        let mut last_refusal = None;
        for &(name, value) in &pending {
            match set_param(link, running, name, value)? {
                None => {}
                Some(held) => {
                    refused.push((name, value));
                    last_refusal = Some(format!(
                        "the firmware refused {name} = {value} (it holds {held}); see its \
                         STATUSTEXT in flight.tlog"
                    ));
                }
            }
        }
        if refused.is_empty() {
            return Ok(());
        }
        if refused.len() == pending.len() {
            return Err(last_refusal.unwrap_or_default().into());
        }
        pending = refused;
    }
}

/// One PARAM_SET and its echo: `None` when accepted, else the value the firmware holds.
fn set_param(
    link: &mut Link,
    running: &mut Running,
    name: &str,
    value: f32,
) -> Result<Option<f32>, SitlError> {
    let mut id = [0u8; 16];
    id[..name.len()].copy_from_slice(name.as_bytes());
    let set = ParamSet {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: id,
        param_type: 9,
    };
    let echo = request(
        link,
        running,
        &set,
        &format!("PARAM_VALUE {name}"),
        &mut |f| {
            f.decode::<ParamValue>()
                .filter(|v| v.param_id == id)
                .map(|v| v.param_value)
        },
    )?;
    match echo {
        Some(v) if v == value || (v.is_nan() && value.is_nan()) => Ok(None),
        Some(v) => Ok(Some(v)),
        None => Err(format!("no PARAM_VALUE echo for {name}").into()),
    }
}

/// Uploads the scenario's fence circles (its obstacles that are not spheres), if any, with
/// their centres as latitude and longitude about `home`.
pub fn upload_fence(
    s: &Scenario,
    link: &mut Link,
    running: &mut Running,
    home: &LocalFrame,
) -> Result<(), SitlError> {
    let circles: Vec<&ScenarioObstacle> = s.obstacles.iter().filter(|o| !is_sphere(o)).collect();
    if circles.is_empty() {
        return Ok(());
    }
    link.send(&MissionCount {
        count: circles.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: 1,
    })?;
    // Serve MISSION_REQUEST_INTs until the MISSION_ACK (the firmware re-requests on its own
    // timeout, so a lost item is asked for again).
    let mut acked = None;
    while acked.is_none() {
        let mut request = None;
        wait_for(
            link,
            running,
            "the fence upload",
            Duration::from_secs(5),
            &mut |f| {
                if let Some(a) = f.decode::<MissionAck>() {
                    acked = Some(a.type_);
                } else if let Some(r) = f.decode::<MissionRequestInt>() {
                    request = Some(r.seq);
                }
                acked.is_some() || request.is_some()
            },
        )?;
        let Some(seq) = request.filter(|_| acked.is_none()) else {
            continue;
        };
        let o = circles
            .get(seq as usize)
            .ok_or("the firmware asked for a fence item that does not exist")?;
        let c = o.obstacle.center_ned_m();
        let g: GeoPoint = home.to_geo([c.x, c.y, 0.0]);
        link.send(&MissionItemInt {
            param1: o.radius_m as f32,
            x: deg_to_e7(g.lat_deg),
            y: deg_to_e7(g.lon_deg),
            seq,
            command: 5004,
            target_system: 1,
            target_component: 1,
            frame: 5,
            current: u8::from(seq == 0),
            mission_type: 1,
            ..Default::default()
        })?;
    }
    if acked != Some(0) {
        return Err(
            format!("the firmware refused the fence (MAV_MISSION_RESULT {acked:?})").into(),
        );
    }
    Ok(())
}

/// One sensor set at t = −dt (so the firmware has a state to arm on), and its answer: in
/// lockstep the one stamped with the sensors' time, in real time any.
pub fn first_tick(
    link: &mut Link,
    running: &mut Running,
    stepper: &mut Stepper<'_>,
    plant: &super::plant::SitlPlant,
    realtime: bool,
) -> Result<(), SitlError> {
    let t_us = stepper.time_us(-1);
    stepper.send_sensors(link, plant, t_us, 0)?;
    wait_for(
        link,
        running,
        "the first actuator message",
        super::step::FIRMWARE_TIMEOUT,
        &mut |f| {
            f.decode::<HilActuatorControls>()
                .is_some_and(|a| realtime || a.time_usec == t_us)
        },
    )
}

/// ARM, then AUTO.MISSION, each checked against its COMMAND_ACK.
pub fn arm_and_start_mission(link: &mut Link, running: &mut Running) -> Result<(), SitlError> {
    command(link, running, 400, [1.0, 0.0, 0.0], "arming")?;
    command(link, running, 176, [1.0, 4.0, 4.0], "AUTO.MISSION")
}
