//! Telemetry: each streamed message built from what the autopilot knows now (docs/interop.md
//! §3). Positions go through the local frame's home: LOCAL_POSITION_NED is the local NED
//! position, GLOBAL_POSITION_INT / GPS_RAW_INT its latitude, longitude and altitude above the
//! geodetic origin's (MSL), and `relative_alt` the height above the home set at arming.
//!
//! SYS_STATUS says what MAVSDK's health checks read: gyro, accelerometer, magnetometer,
//! barometer and GPS present and enabled always (the simulator provides them), healthy only
//! while a fresh vehicle state is held; MAV_SYS_STATUS_PREARM_CHECK healthy when arming would
//! pass. Without a state nothing position-like is sent at all (MAVSDK would take a
//! LOCAL_POSITION_NED as "local position ok").

use cbfly_core::reference::ReferenceSample;
use cbfly_link::consts::{gps_fix_type, mav_frame, mav_sys_status_sensor as sensor};
use cbfly_link::diag::TickDiagnostics;
use cbfly_link::geo::{deg_to_e7, LocalFrame};
use cbfly_link::messages::{
    Altitude, Attitude, AttitudeQuaternion, ExtendedSysState, GlobalPositionInt, GpsRawInt,
    HomePosition, LocalPositionNed, NamedValueFloat, PositionTargetLocalNed, SysStatus, SystemTime,
    VfrHud,
};
use nalgebra::Vector3;

use crate::commander::Commander;
use crate::flight::BodyState;
use crate::outbox::Outbox;
use crate::streams::Stream;

/// What telemetry is built from.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Firmware time \[µs\].
    pub now_us: u64,
    /// Unix time now \[µs\], when the host knows it.
    pub unix_time_us: Option<u64>,
    /// The vehicle state, when fresh.
    pub state: Option<&'a BodyState>,
    /// The geodetic origin of the local frame.
    pub frame: &'a LocalFrame,
    /// Home, local NED \[m\], once set.
    pub home_ned_m: Option<Vector3<f32>>,
    /// Arming, mode, landed state.
    pub commander: &'a Commander,
    /// The reference tracked on the last tick, when flying.
    pub reference: Option<&'a ReferenceSample<f32>>,
    /// The last tick's diagnostics, when flying.
    pub diag: Option<&'a TickDiagnostics>,
    /// Arming would pass.
    pub prearm_ok: bool,
}

/// The sensors the simulator provides.
const SENSORS: u32 = sensor::SENSOR_3D_GYRO
    | sensor::SENSOR_3D_ACCEL
    | sensor::SENSOR_3D_MAG
    | sensor::SENSOR_ABSOLUTE_PRESSURE
    | sensor::SENSOR_GPS;

fn ms(now_us: u64) -> u32 {
    (now_us / 1000) as u32
}

fn cm_s(v: f32) -> i16 {
    (v * 100.0).clamp(-32767.0, 32767.0) as i16
}

/// A NAMED_VALUE_FLOAT name (≤ 10 bytes).
pub fn name10(s: &str) -> [u8; 10] {
    let mut n = [0u8; 10];
    let b = s.as_bytes();
    let k = b.len().min(10);
    n[..k].copy_from_slice(&b[..k]);
    n
}

impl Snapshot<'_> {
    /// Pushes `stream`'s message to `out`; returns false when there is nothing to send (no
    /// state, no home, not flying).
    pub fn emit(&self, stream: Stream, out: &mut Outbox) -> bool {
        let t_ms = ms(self.now_us);
        match stream {
            Stream::SysStatus => {
                let healthy = if self.state.is_some() && !self.commander.state_lost {
                    SENSORS
                } else {
                    0
                };
                let prearm = if self.prearm_ok && healthy != 0 {
                    sensor::PREARM_CHECK
                } else {
                    0
                };
                out.push(&SysStatus {
                    onboard_control_sensors_present: SENSORS | sensor::PREARM_CHECK,
                    onboard_control_sensors_enabled: SENSORS | sensor::PREARM_CHECK,
                    onboard_control_sensors_health: healthy | prearm,
                    voltage_battery: u16::MAX,
                    current_battery: -1,
                    battery_remaining: -1,
                    ..Default::default()
                });
            }
            Stream::ExtendedSysState => out.push(&ExtendedSysState {
                vtol_state: 0,
                landed_state: self.commander.landed_state(),
            }),
            Stream::SystemTime => out.push(&SystemTime {
                time_unix_usec: self.unix_time_us.unwrap_or(0),
                time_boot_ms: t_ms,
            }),
            Stream::HomePosition => {
                let Some(h) = self.home_ned_m else {
                    return false;
                };
                out.push(&self.home_position(h));
            }
            Stream::NamedValueFloat => {
                let Some(d) = self.diag else { return false };
                out.push(&NamedValueFloat {
                    time_boot_ms: t_ms,
                    value: d.min_h_minus_delta_m2,
                    name: name10("CBF_H"),
                });
                out.push(&NamedValueFloat {
                    time_boot_ms: t_ms,
                    value: d.active_obstacle as f32,
                    name: name10("CBF_OBS"),
                });
            }
            Stream::PositionTargetLocalNed => {
                let Some(r) = self.reference else {
                    return false;
                };
                out.push(&PositionTargetLocalNed {
                    time_boot_ms: t_ms,
                    x: r.pos_ned_m.x,
                    y: r.pos_ned_m.y,
                    z: r.pos_ned_m.z,
                    vx: r.vel_ned_m_s.x,
                    vy: r.vel_ned_m_s.y,
                    vz: r.vel_ned_m_s.z,
                    afx: r.acc_ned_m_s2.x,
                    afy: r.acc_ned_m_s2.y,
                    afz: r.acc_ned_m_s2.z,
                    yaw: r.yaw_rad,
                    yaw_rate: r.yaw_rate_rad_s,
                    type_mask: 0,
                    coordinate_frame: mav_frame::LOCAL_NED,
                });
            }
            _ => {
                let Some(s) = self.state.filter(|_| !self.commander.state_lost) else {
                    return false;
                };
                self.emit_state(stream, s, t_ms, out);
            }
        }
        true
    }

    fn emit_state(&self, stream: Stream, s: &BodyState, t_ms: u32, out: &mut Outbox) {
        let p = s.pos_ned_m;
        let v = s.vel_ned_m_s;
        let geo = self
            .frame
            .to_geo([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
        let amsl_m = geo.alt_m as f32;
        let home_z = self.home_ned_m.map_or(0.0, |h| h.z);
        let (roll, pitch, yaw) = s.world_from_body.euler_angles();
        let heading_cdeg = ((yaw.to_degrees() + 360.0) % 360.0 * 100.0) as u16;
        let w = s.rate_frd_rad_s;
        match stream {
            Stream::LocalPositionNed => out.push(&LocalPositionNed {
                time_boot_ms: t_ms,
                x: p.x,
                y: p.y,
                z: p.z,
                vx: v.x,
                vy: v.y,
                vz: v.z,
            }),
            Stream::GlobalPositionInt => out.push(&GlobalPositionInt {
                time_boot_ms: t_ms,
                lat: deg_to_e7(geo.lat_deg),
                lon: deg_to_e7(geo.lon_deg),
                alt: (amsl_m * 1000.0) as i32,
                relative_alt: ((home_z - p.z) * 1000.0) as i32,
                vx: cm_s(v.x),
                vy: cm_s(v.y),
                vz: cm_s(v.z),
                hdg: heading_cdeg,
            }),
            Stream::GpsRawInt => out.push(&GpsRawInt {
                time_usec: self.now_us,
                lat: deg_to_e7(geo.lat_deg),
                lon: deg_to_e7(geo.lon_deg),
                alt: (amsl_m * 1000.0) as i32,
                eph: 30,
                epv: 40,
                vel: (libm::hypotf(v.x, v.y) * 100.0) as u16,
                cog: u16::MAX,
                fix_type: gps_fix_type::GPS_FIX_TYPE_3D_FIX,
                satellites_visible: 10,
                ..Default::default()
            }),
            Stream::Attitude => out.push(&Attitude {
                time_boot_ms: t_ms,
                roll,
                pitch,
                yaw,
                rollspeed: w.x,
                pitchspeed: w.y,
                yawspeed: w.z,
            }),
            Stream::AttitudeQuaternion => {
                let q = s.world_from_body.quaternion();
                out.push(&AttitudeQuaternion {
                    time_boot_ms: t_ms,
                    q1: q.w,
                    q2: q.i,
                    q3: q.j,
                    q4: q.k,
                    rollspeed: w.x,
                    pitchspeed: w.y,
                    yawspeed: w.z,
                    ..Default::default()
                });
            }
            Stream::Altitude => out.push(&Altitude {
                time_usec: self.now_us,
                altitude_monotonic: amsl_m,
                altitude_amsl: amsl_m,
                altitude_local: -p.z,
                altitude_relative: home_z - p.z,
                altitude_terrain: f32::NAN,
                bottom_clearance: f32::NAN,
            }),
            Stream::VfrHud => out.push(&VfrHud {
                airspeed: v.norm(),
                groundspeed: libm::hypotf(v.x, v.y),
                alt: amsl_m,
                climb: -v.z,
                heading: (heading_cdeg / 100) as i16,
                throttle: 0,
            }),
            _ => {}
        }
    }

    /// HOME_POSITION for home `h` (local NED).
    pub fn home_position(&self, h: Vector3<f32>) -> HomePosition {
        let geo = self
            .frame
            .to_geo([f64::from(h.x), f64::from(h.y), f64::from(h.z)]);
        HomePosition {
            latitude: deg_to_e7(geo.lat_deg),
            longitude: deg_to_e7(geo.lon_deg),
            altitude: (geo.alt_m * 1000.0) as i32,
            x: h.x,
            y: h.y,
            z: h.z,
            q: [1.0, 0.0, 0.0, 0.0],
            approach_x: f32::NAN,
            approach_y: f32::NAN,
            approach_z: f32::NAN,
            time_usec: self.now_us,
        }
    }
}
