//! Commands (COMMAND_LONG and COMMAND_INT, one handler for both) with PX4's semantics
//! (docs/interop.md §4). Every command is acknowledged to its sender's ids (MAVSDK drops an
//! ACK addressed elsewhere); a retry of a command already carried out is acknowledged again;
//! an unknown one is answered UNSUPPORTED. A refusal also goes out as a STATUSTEXT with the
//! reason.
//!
//! | command | does |
//! |---|---|
//! | COMPONENT_ARM_DISARM (400) | p1 = 1 arms after the pre-arm check; p1 = 0 disarms, in the air only with p2 = 21196 |
//! | NAV_TAKEOFF (22) | climbs to p7 (AMSL; NaN: `MIS_TAKEOFF_ALT` above the ground; ±Inf, or more than `MIS_TAKEOFF_ALT`'s upper bound above the vehicle: DENIED), then Hold |
//! | NAV_LAND (21) | AUTO.LAND; disarms on touchdown |
//! | DO_SET_MODE (176) | p1 bit 0 set: p2 = PX4 main mode, p3 = sub-mode |
//! | NAV_LOITER_UNLIM (17) | Hold |
//! | SET_MESSAGE_INTERVAL (511) | p1 = message id, p2 = interval µs (−1 off, 0 default), on the link it came on |
//! | REQUEST_MESSAGE (512) | p1 = message id: sent at once (AUTOPILOT_VERSION, HOME_POSITION, any streamed message) |
//! | REQUEST_AUTOPILOT_CAPABILITIES (520) | AUTOPILOT_VERSION |

use cbfly_link::consts::{mav_cmd, mav_protocol_capability as cap, mav_result};
use cbfly_link::messages::{AutopilotVersion, CommandAck, CommandInt, CommandLong, HomePosition};
use cbfly_link::Message;

use crate::autopilot::Autopilot;
use crate::commander::Mode;
use crate::mission::Peer;
use crate::outbox::Outbox;
use crate::streams::{LinkKind, Stream};

/// MAVSDK's `kill` / force-disarm magic number (PX4 and ArduPilot take it in p2).
pub const FORCE_MAGIC: f32 = 21196.0;

/// A command from COMMAND_LONG or COMMAND_INT: params 1–4 and the position params 5–7 (for
/// COMMAND_INT, x/y degE7 as degrees and z as is).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// MAV_CMD.
    pub command: u16,
    /// param1–param7.
    pub params: [f32; 7],
}

impl Command {
    /// From COMMAND_LONG.
    pub fn from_long(m: &CommandLong) -> Self {
        Self {
            command: m.command,
            params: [
                m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7,
            ],
        }
    }

    /// From COMMAND_INT (x, y are degE7; NaN-like INT32_MAX means unset).
    pub fn from_int(m: &CommandInt) -> Self {
        let deg = |v: i32| {
            if v == i32::MAX {
                f32::NAN
            } else {
                v as f32 * 1e-7
            }
        };
        Self {
            command: m.command,
            params: [
                m.param1,
                m.param2,
                m.param3,
                m.param4,
                deg(m.x),
                deg(m.y),
                m.z,
            ],
        }
    }
}

/// What the firmware advertises in AUTOPILOT_VERSION: exactly what it implements.
pub const CAPABILITIES: u64 = cap::MISSION_INT
    | cap::COMMAND_INT
    | cap::SET_POSITION_TARGET_LOCAL_NED
    | cap::MAVLINK2
    | cap::MISSION_FENCE
    | cap::PARAM_ENCODE_C_CAST;

impl Autopilot {
    fn ack(out: &mut Outbox, command: u16, result: u8, to: Peer) {
        out.push(&CommandAck {
            command,
            result,
            target_system: to.system_id,
            target_component: to.component_id,
            ..Default::default()
        });
    }

    /// Carries out `c` from `from` on `link`; the ACK goes to `out`.
    pub(crate) fn on_command(&mut self, c: &Command, link: LinkKind, from: Peer, out: &mut Outbox) {
        let [p1, p2, p3, _, _, _, p7] = c.params;
        let ok = |r: Result<(), ()>| {
            if r.is_ok() {
                mav_result::ACCEPTED
            } else {
                mav_result::DENIED
            }
        };
        let result = match c.command {
            mav_cmd::COMPONENT_ARM_DISARM => {
                if p1 == 1.0 {
                    if self.commander.armed {
                        mav_result::ACCEPTED
                    } else {
                        ok(self.arm())
                    }
                } else if p1 == 0.0 {
                    ok(self.disarm(p2 == FORCE_MAGIC))
                } else {
                    mav_result::DENIED
                }
            }
            mav_cmd::NAV_TAKEOFF => {
                // NaN is "the default altitude"; any other altitude must be finite (checked
                // before a repeat is acknowledged, so a bad one is never ACCEPTED).
                if !(p7.is_nan() || p7.is_finite()) {
                    self.event(
                        cbfly_link::consts::mav_severity::WARNING,
                        "Takeoff refused: altitude not finite",
                    );
                    mav_result::DENIED
                } else if self.commander.mode == Mode::Takeoff {
                    mav_result::ACCEPTED
                } else {
                    ok(self.takeoff(Some(p7).filter(|a| a.is_finite())))
                }
            }
            mav_cmd::NAV_LAND => {
                if self.commander.mode == Mode::Land {
                    mav_result::ACCEPTED
                } else {
                    match self.commander.land() {
                        Ok(()) => {
                            self.event(cbfly_link::consts::mav_severity::INFO, "mode: Land");
                            mav_result::ACCEPTED
                        }
                        Err(e) => {
                            self.event(
                                cbfly_link::consts::mav_severity::WARNING,
                                "Land refused: already landed",
                            );
                            e.result()
                        }
                    }
                }
            }
            mav_cmd::NAV_LOITER_UNLIM => match self.request_mode(Mode::Hold) {
                Ok(()) => mav_result::ACCEPTED,
                Err(e) => e.result(),
            },
            mav_cmd::DO_SET_MODE => {
                if (p1 as u32) & 1 == 0 {
                    mav_result::UNSUPPORTED
                } else {
                    match Mode::from_px4(p2 as u8, p3 as u8) {
                        Some(mode) => match self.request_mode(mode) {
                            Ok(()) => mav_result::ACCEPTED,
                            Err(e) => e.result(),
                        },
                        None => mav_result::UNSUPPORTED,
                    }
                }
            }
            mav_cmd::SET_MESSAGE_INTERVAL => {
                let k = match link {
                    LinkKind::Sim => 0,
                    LinkKind::Api => 1,
                    LinkKind::Gcs => 2,
                };
                match self.streams[k].set_interval(link, p1 as u32, p2) {
                    Ok(()) => mav_result::ACCEPTED,
                    // PX4 acknowledges intervals of messages it does not stream as well.
                    Err(crate::streams::IntervalError::NotStreamable) => mav_result::ACCEPTED,
                    Err(crate::streams::IntervalError::BadInterval) => mav_result::DENIED,
                }
            }
            mav_cmd::REQUEST_MESSAGE => self.request_message(p1 as u32, out),
            mav_cmd::REQUEST_AUTOPILOT_CAPABILITIES => {
                self.autopilot_version(out);
                mav_result::ACCEPTED
            }
            _ => mav_result::UNSUPPORTED,
        };
        Self::ack(out, c.command, result, from);
    }

    fn request_message(&mut self, id: u32, out: &mut Outbox) -> u8 {
        if id == AutopilotVersion::ID {
            self.autopilot_version(out);
            return mav_result::ACCEPTED;
        }
        if id == HomePosition::ID {
            return match self.home_ned_m {
                Some(h) => {
                    let m = self.snapshot().home_position(h);
                    out.push(&m);
                    mav_result::ACCEPTED
                }
                None => mav_result::TEMPORARILY_REJECTED,
            };
        }
        match Stream::from_message_id(id) {
            Some(s) => {
                if self.snapshot().emit(s, out) {
                    mav_result::ACCEPTED
                } else {
                    mav_result::TEMPORARILY_REJECTED
                }
            }
            None => mav_result::UNSUPPORTED,
        }
    }

    fn autopilot_version(&self, out: &mut Outbox) {
        out.push(&AutopilotVersion {
            capabilities: CAPABILITIES,
            flight_sw_version: 0x0001_00FF,
            uid: 0xCBF1,
            ..Default::default()
        });
    }
}
