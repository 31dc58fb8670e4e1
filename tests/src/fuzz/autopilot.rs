//! Fuzz target: the autopilot's message handling (`Autopilot::handle`) on well-formed frames of
//! every message it handles, their fields chosen by the fuzzer (NaN, ±Inf and huge values
//! included), built with the real encoder (`cbfly_link::encode`) and parsed back by the real
//! parser, on every link kind, interleaved with simulator steps (HIL_SENSOR + ODOMETRY on the
//! simulator link, then `tick`, `poll`, the streams and the events, as the executive runs them).
//!
//! Input format: a sequence of operations, each a selector byte then what it needs (read with
//! [`Input`]): a simulator step (time advance, a plausible or a fuzzed state), or a message
//! (link, sender, message kind, its payload bytes, then fix-ups that steer the fields the
//! handlers branch on: our system id, known commands and modes, parameter names, the fence
//! mission type). At most [`MAX_OPS`] operations run per input.
//!
//! Invariants checked:
//! - no panic, and no stall: each operation is a bounded amount of work (libFuzzer's per-input
//!   timeout catches a hang; the replies of one message fit the link's outbox, none dropped);
//! - a simulator step (handle, tick, poll, streams, events) allocates nothing, counted by the
//!   counting allocator when the binary installs it ([`crate::alloc_counter`]);
//! - a refused message changes nothing: when the reply is a COMMAND_ACK other than ACCEPTED, a
//!   MISSION_ACK other than ACCEPTED, a PARAM_SET not echoed with the value asked for, or when
//!   the message was counted as bad, stale, foreign or not for us in `AutopilotStats`, the
//!   state digest (`Autopilot::refusal_digest`: parameters, commander, fence, obstacles,
//!   offboard setpoint, vehicle state, home) is the same before and after;
//! - a COMMAND_LONG / COMMAND_INT addressed to us gets exactly one COMMAND_ACK, for its command.

use cbfly_link::codec::PayloadReader;
use cbfly_link::consts::{mav_cmd, mav_mission_result, mav_result};
use cbfly_link::messages::{
    CommandAck, CommandInt, CommandLong, HilSensor, MissionAck, MissionClearAll, MissionCount,
    MissionItemInt, MissionRequestInt, MissionRequestList, ObstacleDistance3d, Odometry,
    ParamRequestList, ParamRequestRead, ParamSet, ParamValue, Ping, SetMode,
    SetPositionTargetLocalNed, Timesync,
};
use cbfly_link::{encode, Frame, FrameParser, Header, Message, MAX_FRAME_LEN};
use cbfly_runtime::autopilot::{Autopilot, AutopilotStats};
use cbfly_runtime::mission::{CMD_FENCE_CIRCLE_EXCLUSION, MISSION_TYPE_FENCE};
use cbfly_runtime::outbox::{Outbox, COMPONENT_ID, SYSTEM_ID};
use cbfly_runtime::params::{param_id, DEFS};
use cbfly_runtime::streams::LinkKind;

use super::input::{Input, Rng};
use crate::alloc_counter::allocations_during;

/// Operations run per input at most (bounds the work of one input).
pub const MAX_OPS: usize = 400;

const LINKS: [LinkKind; 3] = [LinkKind::Sim, LinkKind::Api, LinkKind::Gcs];

/// The firmware's tick period at the default COM_RATE_HZ \[µs\].
const TICK_US: u64 = 1000;

/// What the target drives.
struct Rig {
    ap: Autopilot,
    out: Outbox,
    sim_us: u64,
    mono_us: u64,
    buf: [u8; MAX_FRAME_LEN],
    seq: u8,
}

impl Rig {
    /// Encodes `m` from `sender`, parses it back, and hands the frame to the autopilot.
    fn send<M: Message>(&mut self, m: &M, sender: (u8, u8), link: LinkKind) {
        let h = Header {
            system_id: sender.0,
            component_id: sender.1,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let n = encode(h, m, &mut self.buf);
        let mut p = FrameParser::new();
        let (ap, out, mono) = (&mut self.ap, &mut self.out, self.mono_us);
        let mut frames = 0;
        p.push(&self.buf[..n], |f| {
            frames += 1;
            ap.handle(f, link, mono, out)
        });
        p.end_of_datagram(|f| ap.handle(f, link, mono, out));
        assert_eq!(frames, 1, "an encoded {} did not parse back", M::NAME);
    }

    /// One simulator step at `sim_us`: HIL_SENSOR and ODOMETRY on the simulator link, the tick
    /// they ask for, then poll, every link's streams and events; returns the allocations.
    fn sim_step(&mut self, odometry: &Odometry) -> usize {
        let sensor = HilSensor {
            time_usec: self.sim_us,
            id: 0,
            ..Default::default()
        };
        let mut sensor_frame = [0u8; MAX_FRAME_LEN];
        let n1 = encode(Header::default(), &sensor, &mut sensor_frame);
        let mut odo_frame = [0u8; MAX_FRAME_LEN];
        let n2 = encode(Header::default(), odometry, &mut odo_frame);
        let (ap, out, mono) = (&mut self.ap, &mut self.out, self.mono_us);
        let ((), allocations) = allocations_during(|| {
            let mut p = FrameParser::new();
            for bytes in [&odo_frame[..n2], &sensor_frame[..n1]] {
                p.push(bytes, |f| {
                    ap.handle(f, LinkKind::Sim, mono, out);
                    if let Some(t) = ap.take_tick_due() {
                        ap.tick(t, true, 0, 0, &|| 0.0, out);
                    }
                });
            }
            ap.poll(mono, out);
            for link in LINKS {
                ap.stream(link, out);
                ap.drain_events(link, out);
                out.clear();
            }
        });
        allocations
    }
}

/// A state the simulator could send: near hover at 1 m, the given perturbation.
fn plausible_odometry(time_usec: u64, input: &mut Input) -> Odometry {
    let small = |input: &mut Input| (input.u8() as i8 as f32) / 64.0;
    Odometry {
        time_usec,
        x: small(input),
        y: small(input),
        z: -1.0 + small(input),
        q: [1.0, 0.0, 0.0, 0.0],
        vx: small(input),
        vy: small(input),
        vz: small(input),
        frame_id: 1,
        child_frame_id: 1,
        ..Default::default()
    }
}

/// A message of type `M` read from the input's next bytes (missing bytes read as zero).
fn raw<M: Message>(input: &mut Input) -> M {
    M::read_payload(&mut PayloadReader::new(input.bytes(M::PAYLOAD_LEN)))
}

/// A target (system, component): mostly ours or broadcast, sometimes anything.
fn target(input: &mut Input) -> (u8, u8) {
    match input.u8() % 8 {
        0 => (0, 0),
        1 => (input.u8(), input.u8()),
        2 => (SYSTEM_ID, 0),
        _ => (SYSTEM_ID, COMPONENT_ID),
    }
}

fn command_id(input: &mut Input) -> u16 {
    const KNOWN: [u16; 8] = [
        mav_cmd::COMPONENT_ARM_DISARM,
        mav_cmd::NAV_TAKEOFF,
        mav_cmd::NAV_LAND,
        mav_cmd::NAV_LOITER_UNLIM,
        mav_cmd::DO_SET_MODE,
        mav_cmd::SET_MESSAGE_INTERVAL,
        mav_cmd::REQUEST_MESSAGE,
        mav_cmd::REQUEST_AUTOPILOT_CAPABILITIES,
    ];
    match input.u8() % 10 {
        8 => input.u16(),
        9 => 0,
        k => KNOWN[k as usize],
    }
}

/// PX4's custom_mode words of the modes cbfly has, or anything.
fn custom_mode(input: &mut Input) -> u32 {
    let (main, sub) = match input.u8() % 6 {
        0 => (4u32, 3u32),
        1 => (4, 2),
        2 => (4, 6),
        3 => (4, 4),
        4 => (6, 0),
        _ => return input.u32(),
    };
    (main << 16) | (sub << 24)
}

/// A float field: the input's raw bits, or a steered value.
fn steer(input: &mut Input, raw: f32, typical: f32) -> f32 {
    if input.bool() {
        raw
    } else {
        input.f32_near(typical)
    }
}

/// The refusals a handler's answer and counters show.
fn refused(before: &AutopilotStats, after: &AutopilotStats, answered: &[Frame]) -> bool {
    let counted = after.bad_states > before.bad_states
        || after.bad_obstacles > before.bad_obstacles
        || after.bad_setpoints > before.bad_setpoints
        || after.foreign_frames > before.foreign_frames
        || after.stale_states > before.stale_states
        || after.not_for_us > before.not_for_us;
    let nacked = answered.iter().any(|f| {
        f.decode::<CommandAck>()
            .is_some_and(|a| a.result != mav_result::ACCEPTED)
            || f.decode::<MissionAck>()
                .is_some_and(|a| a.type_ != mav_mission_result::ACCEPTED)
    });
    counted || nacked
}

fn frames_of(out: &Outbox) -> Vec<Frame> {
    let mut v = Vec::new();
    let mut p = FrameParser::new();
    p.push(out.bytes(), |f| v.push(*f));
    p.end_of_datagram(|f| v.push(*f));
    v
}

/// The target body (see the module header).
pub fn autopilot(data: &[u8]) {
    let mut input = Input::new(data);
    let mut rig = Rig {
        ap: Autopilot::new(),
        out: Outbox::default(),
        sim_us: 10_000_000,
        mono_us: 1_000_000,
        buf: [0; MAX_FRAME_LEN],
        seq: 0,
    };
    // A simulator is there from the start: a state to fly from.
    let mut quiet = Input::new(&[]);
    let first = plausible_odometry(rig.sim_us, &mut quiet);
    let _ = rig.sim_step(&first);

    for _ in 0..MAX_OPS {
        if input.is_empty() {
            break;
        }
        let op = input.u8();
        if op.is_multiple_of(4) {
            let dt = match input.u8() % 8 {
                0 => input.u16() as u64,
                1 => 0,
                2 => input.u64(),
                3 => 20 * TICK_US,
                _ => TICK_US,
            };
            let back = input.u8() == 0xFF;
            rig.sim_us = if back {
                rig.sim_us.saturating_sub(dt)
            } else {
                rig.sim_us.saturating_add(dt)
            };
            rig.mono_us = rig.mono_us.saturating_add(dt.min(10_000_000));
            let odometry = if input.u8().is_multiple_of(4) {
                let mut o: Odometry = raw(&mut input);
                o.time_usec = rig.sim_us;
                if input.bool() {
                    o.frame_id = 1;
                    o.child_frame_id = 1;
                }
                o
            } else {
                plausible_odometry(rig.sim_us, &mut input)
            };
            let allocations = rig.sim_step(&odometry);
            assert_eq!(allocations, 0, "a simulator step allocated");
            continue;
        }
        message(&mut rig, &mut input);
    }
}

/// One fuzzer-built message, its answer checked.
fn message(rig: &mut Rig, input: &mut Input) {
    let link = LINKS[input.below(3)];
    let sender = match input.u8() % 4 {
        0 => (255, 0),
        1 => (input.u8(), input.u8()),
        _ => (245, 190),
    };
    let before_digest = format!("{:?}", rig.ap.refusal_digest());
    let before_stats = rig.ap.stats();
    let kind = input.u8() % 19;
    let mut command: Option<u16> = None;
    let mut param_set: Option<(usize, f32)> = None;
    match kind {
        0 => {
            let mut m: CommandLong = raw(input);
            (m.target_system, m.target_component) = target(input);
            m.command = command_id(input);
            m.param1 = steer(input, m.param1, 1.0);
            m.param2 = match input.u8() % 4 {
                0 => 21196.0,
                1 => (custom_mode(input) >> 16) as u8 as f32,
                _ => m.param2,
            };
            m.param7 = steer(input, m.param7, 2.0);
            command = Some(m.command);
            rig.send(&m, sender, link);
        }
        1 => {
            let mut m: CommandInt = raw(input);
            (m.target_system, m.target_component) = target(input);
            m.command = command_id(input);
            m.param1 = steer(input, m.param1, 1.0);
            m.z = steer(input, m.z, 2.0);
            command = Some(m.command);
            rig.send(&m, sender, link);
        }
        2 => {
            let mut m: SetMode = raw(input);
            m.target_system = target(input).0;
            m.custom_mode = custom_mode(input);
            rig.send(&m, sender, link);
        }
        3 | 4 => {
            let mut m: SetPositionTargetLocalNed = raw(input);
            (m.target_system, m.target_component) = target(input);
            if input.bool() {
                m.coordinate_frame = [1, 7, 8, 9][input.below(4)];
                m.type_mask = [0x0DF8, 0x0DC7, 0x0C00, 0x09F8, 0x05F8, 0][input.below(6)];
                m.x = steer(input, m.x, 3.0);
                m.y = steer(input, m.y, 3.0);
                m.z = steer(input, m.z, 2.0);
                m.vx = steer(input, m.vx, 1.0);
                m.yaw = steer(input, m.yaw, 1.0);
            }
            rig.send(&m, sender, link);
        }
        5 | 6 => {
            let mut m: ParamSet = raw(input);
            (m.target_system, m.target_component) = target(input);
            let index = input.below(DEFS.len() + 1);
            if index < DEFS.len() {
                m.param_id = param_id(index);
                let d = &DEFS[index];
                m.param_value = match input.u8() % 4 {
                    0 => d.min,
                    1 => d.max,
                    2 => m.param_value,
                    _ => input.f32_near(d.default),
                };
                param_set = Some((index, m.param_value));
            }
            rig.send(&m, sender, link);
        }
        7 => {
            let mut m: ParamRequestRead = raw(input);
            (m.target_system, m.target_component) = target(input);
            if input.bool() {
                m.param_index = -1;
                m.param_id = param_id(input.below(DEFS.len()));
            }
            rig.send(&m, sender, link);
        }
        8 => {
            let mut m: ParamRequestList = raw(input);
            (m.target_system, m.target_component) = target(input);
            rig.send(&m, sender, link);
        }
        9 => {
            let mut m: MissionCount = raw(input);
            (m.target_system, m.target_component) = target(input);
            m.mission_type = if input.u8().is_multiple_of(4) {
                m.mission_type
            } else {
                MISSION_TYPE_FENCE
            };
            m.count = if input.bool() {
                m.count
            } else {
                input.u8() as u16 % 5
            };
            rig.send(&m, sender, link);
        }
        10 | 11 => {
            let mut m: MissionItemInt = raw(input);
            (m.target_system, m.target_component) = target(input);
            if !input.u8().is_multiple_of(4) {
                m.mission_type = MISSION_TYPE_FENCE;
                m.command = CMD_FENCE_CIRCLE_EXCLUSION;
                m.frame = 6;
                m.seq = input.u8() as u16 % 5;
                m.param1 = steer(input, m.param1, 3.0);
                m.x = 473_977_418 + (input.u16() as i16 as i32) * 20;
                m.y = 85_455_939 + (input.u16() as i16 as i32) * 20;
            }
            rig.send(&m, sender, link);
        }
        12 => {
            let mut m: MissionClearAll = raw(input);
            (m.target_system, m.target_component) = target(input);
            rig.send(&m, sender, link);
        }
        13 => {
            let mut m: MissionRequestList = raw(input);
            (m.target_system, m.target_component) = target(input);
            rig.send(&m, sender, link);
        }
        14 => {
            let mut m: MissionRequestInt = raw(input);
            (m.target_system, m.target_component) = target(input);
            rig.send(&m, sender, link);
        }
        15 => {
            let mut m: MissionAck = raw(input);
            (m.target_system, m.target_component) = target(input);
            rig.send(&m, sender, link);
        }
        16 => {
            let mut m: ObstacleDistance3d = raw(input);
            if input.bool() {
                m.frame = 1;
                m.obstacle_id = input.u8() as u16 % 40;
                m.x = steer(input, m.x, 4.0);
                m.y = steer(input, m.y, 4.0);
                m.z = steer(input, m.z, 2.0);
            }
            rig.send(&m, sender, link);
        }
        17 => {
            let mut m: Odometry = raw(input);
            if input.bool() {
                m.frame_id = 1;
                m.child_frame_id = 1;
            }
            rig.send(&m, sender, link);
        }
        _ => match input.u8() % 3 {
            0 => {
                let mut m: HilSensor = raw(input);
                m.id = input.u8() % 2;
                rig.send(&m, sender, link);
            }
            1 => {
                let m: Timesync = raw(input);
                rig.send(&m, sender, link);
            }
            _ => {
                let m: Ping = raw(input);
                rig.send(&m, sender, link);
            }
        },
    }
    rig.ap.drain_events(link, &mut rig.out);
    assert_eq!(
        rig.out.dropped(),
        0,
        "replies to one message overflowed the outbox"
    );
    let answered = frames_of(&rig.out);
    rig.out.clear();
    let after_stats = rig.ap.stats();

    // Addressed to another system or component: ignored and counted, nothing expected.
    let for_us = after_stats.not_for_us == before_stats.not_for_us;
    if let Some(cmd) = command.filter(|_| for_us) {
        let acks: Vec<CommandAck> = answered.iter().filter_map(|f| f.decode()).collect();
        assert_eq!(
            acks.len(),
            1,
            "command {cmd} got {} COMMAND_ACKs",
            acks.len()
        );
        assert_eq!(
            acks[0].command, cmd,
            "the COMMAND_ACK is for another command"
        );
    }
    let mut refusal = refused(&before_stats, &after_stats, &answered);
    if let Some((index, value)) = param_set.filter(|_| for_us) {
        let echo: Option<ParamValue> = answered.iter().find_map(|f| f.decode());
        let echo = echo.expect("a PARAM_SET of a known parameter is echoed");
        assert_eq!(
            echo.param_index as usize, index,
            "the echo is another parameter"
        );
        let took = echo.param_value.to_bits() == value.to_bits()
            || (echo.param_value == value && value == 0.0);
        refusal |= !took;
    }
    if refusal {
        let after_digest = format!("{:?}", rig.ap.refusal_digest());
        assert_eq!(
            before_digest, after_digest,
            "a refused message (kind {kind}) changed the state"
        );
    }
}

/// A structured input for the seeded pass: random operations, a third of them simulator steps.
pub fn generate(rng: &mut Rng) -> Vec<u8> {
    let n = 4 + rng.below(60);
    let mut v = Vec::new();
    for _ in 0..n {
        if rng.below(3) == 0 {
            v.push(0);
            v.extend([4u8, 0, 1]);
            v.extend(rng.bytes(8));
        } else {
            v.push(1);
            v.extend(rng.bytes(3));
            let payload = rng.below(80);
            v.extend(rng.bytes(8 + payload));
        }
    }
    v
}
