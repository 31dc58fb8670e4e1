//! What the hostile-client probes of a running sitl found (docs/reliability.md §2), held at the
//! protocol level, without processes or sockets: each message gets its defined answer and
//! changes nothing.
//!
//! - NAV_TAKEOFF to ±Inf (NaN means "the default") or to an absurd altitude is DENIED with
//!   the reason, even while a take-off is under way;
//! - a setpoint with an absurd yaw is refused, as one with a NaN yaw;
//! - SET_MESSAGE_INTERVAL with an absurd interval is DENIED and the stream keeps its rate;
//! - a command, parameter set or fence upload addressed to another component of our system is
//!   ignored (no answer, nothing done) and counted;
//! - a client faster than the loop is read at most `MAX_DATAGRAMS_PER_SERVE` datagrams a
//!   cycle, so it cannot hold the loop in the client link, and gets at most one whole
//!   parameter list per `PARAM_LIST_INTERVAL_US` per link;
//! - a fence upload left half-way on a client link is re-requested, and cancelled, on that
//!   link (they went to the simulator link before).

use cbfly_link::consts::{mav_cmd, mav_result};
use cbfly_link::messages::{
    CommandAck, CommandInt, CommandLong, MissionCount, Odometry, ParamSet, ParamValue,
    SetPositionTargetLocalNed,
};
use cbfly_link::Message;
mod common;

use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::params::{Id, DEFS};
use cbfly_runtime::streams::LinkKind;
use common::{frame, frames, texts};

fn send<M: Message>(ap: &mut Autopilot, m: &M) -> Outbox {
    let mut out = Outbox::default();
    ap.handle(&frame(m), LinkKind::Api, 0, &mut out);
    ap.drain_events(LinkKind::Api, &mut out);
    out
}

fn long(command: u16, p: [f32; 7]) -> CommandLong {
    CommandLong {
        target_system: 1,
        target_component: 1,
        command,
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        ..Default::default()
    }
}

fn ack(out: &Outbox) -> Option<CommandAck> {
    frames(out).iter().find_map(|f| f.decode::<CommandAck>())
}

/// An autopilot with a vehicle state at rest at the origin.
fn with_state() -> Autopilot {
    let mut ap = Autopilot::new();
    let mut out = Outbox::default();
    let o = Odometry {
        frame_id: 1,
        child_frame_id: 1,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    ap.handle(&frame(&o), LinkKind::Sim, 0, &mut out);
    ap
}

#[test]
fn a_take_off_to_an_infinite_or_absurd_altitude_is_denied_with_the_reason() {
    let mut ap = with_state();
    let nan = f32::NAN;
    let home_amsl_m = 488.0f32;
    let max = DEFS[Id::MIS_TAKEOFF_ALT as usize].max;
    for (alt, reason) in [
        (f32::INFINITY, "Takeoff refused: altitude not finite"),
        (f32::NEG_INFINITY, "Takeoff refused: altitude not finite"),
        (1e30, "Takeoff refused: altitude out of range"),
        (
            home_amsl_m + max + 10.0,
            "Takeoff refused: altitude out of range",
        ),
    ] {
        let out = send(
            &mut ap,
            &long(mav_cmd::NAV_TAKEOFF, [nan, nan, nan, nan, nan, nan, alt]),
        );
        assert_eq!(
            ack(&out).map(|a| a.result),
            Some(mav_result::DENIED),
            "{alt}"
        );
        let t = texts(&out);
        assert!(t.iter().any(|s| s == reason), "{alt}: {t:?}");
        // COMMAND_INT carries the altitude in z.
        let out = send(
            &mut ap,
            &CommandInt {
                target_system: 1,
                target_component: 1,
                command: mav_cmd::NAV_TAKEOFF,
                param1: nan,
                z: alt,
                ..Default::default()
            },
        );
        assert_eq!(
            ack(&out).map(|a| a.result),
            Some(mav_result::DENIED),
            "{alt}"
        );
    }
}

#[test]
fn a_setpoint_with_an_absurd_yaw_is_refused() {
    let mut ap = with_state();
    for yaw in [1e30f32, -1e30, f32::NAN, 101.0] {
        let before = ap.stats().bad_setpoints;
        let out = send(
            &mut ap,
            &SetPositionTargetLocalNed {
                target_system: 1,
                target_component: 1,
                coordinate_frame: 1,
                type_mask: 2552,
                yaw,
                ..Default::default()
            },
        );
        assert_eq!(ap.stats().bad_setpoints, before + 1, "{yaw}");
        // The reason goes out once a second: with the first refusal.
        if yaw == 1e30 {
            let t = texts(&out);
            assert!(
                t.iter()
                    .any(|s| s == "setpoint refused: yaw not finite or out of range"),
                "{t:?}"
            );
        }
    }
    // Refused setpoints are no stream: OFFBOARD is still refused.
    let out = send(
        &mut ap,
        &long(mav_cmd::DO_SET_MODE, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    );
    assert_ne!(ack(&out).map(|a| a.result), Some(mav_result::ACCEPTED));
}

#[test]
fn an_absurd_message_interval_is_denied() {
    let mut ap = with_state();
    // 32: LOCAL_POSITION_NED, a streamed message.
    for interval in [1e30f32, f32::INFINITY, f32::NAN, -5.0] {
        let out = send(
            &mut ap,
            &long(
                mav_cmd::SET_MESSAGE_INTERVAL,
                [32.0, interval, 0.0, 0.0, 0.0, 0.0, 0.0],
            ),
        );
        assert_eq!(
            ack(&out).map(|a| a.result),
            Some(mav_result::DENIED),
            "{interval}"
        );
    }
}

#[test]
fn messages_for_another_component_are_ignored_and_counted() {
    let mut ap = with_state();
    let before = ap.params().get(Id::MIS_TAKEOFF_ALT);
    let mut arm = long(
        mav_cmd::COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    arm.target_component = 100;
    let mut set = ParamSet {
        target_system: 1,
        target_component: 100,
        param_value: 7.0,
        param_type: 9,
        ..Default::default()
    };
    set.param_id[..15].copy_from_slice(b"MIS_TAKEOFF_ALT");
    let count = MissionCount {
        target_system: 1,
        target_component: 100,
        count: 1,
        mission_type: 1,
    };
    let mut answers = frames(&send(&mut ap, &arm));
    answers.extend(frames(&send(&mut ap, &set)));
    answers.extend(frames(&send(&mut ap, &count)));
    assert!(answers.is_empty(), "{} answers", answers.len());
    assert!(!ap.commander().armed);
    assert_eq!(ap.params().get(Id::MIS_TAKEOFF_ALT), before);
    assert_eq!(ap.stats().not_for_us, 3);
    // Component 0 (everyone) and 1 (us) are ours: the set is echoed.
    set.target_component = 0;
    let out = send(&mut ap, &set);
    assert!(frames(&out)
        .iter()
        .any(|f| f.decode::<ParamValue>().is_some()));
}

#[test]
fn a_client_faster_than_the_loop_is_served_a_bounded_number_of_datagrams_a_cycle() {
    use cbfly_link::messages::ParamRequestRead;
    use cbfly_link::transport::{ClientSocket, UdpTransport};
    use cbfly_runtime::executive::{ClientLink, Executive, Timing, MAX_DATAGRAMS_PER_SERVE};
    use std::net::{SocketAddr, UdpSocket};
    use std::time::Duration;

    let lo = SocketAddr::from(([127, 0, 0, 1], 0));
    let client = UdpSocket::bind(lo).unwrap();
    client
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let socket = ClientSocket::bind(lo, client.local_addr().unwrap()).unwrap();
    let to = socket.local_addr().unwrap();
    let mut exec = Executive::new(Autopilot::new(), Timing::Lockstep, true);
    // (Until its first frame the sender is not a peer; the replies go to it all the same.)
    exec.add_client_link(ClientLink::new(LinkKind::Gcs, socket));
    // The simulator link: nobody on it.
    let (mut sim, _) = UdpTransport::bind_sim(lo).unwrap();
    let mut read = ParamRequestRead {
        target_system: 1,
        target_component: 1,
        param_index: 0,
        ..Default::default()
    };
    let sent = 3 * MAX_DATAGRAMS_PER_SERVE;
    for _ in 0..sent {
        let mut buf = [0u8; cbfly_link::MAX_FRAME_LEN];
        let n = cbfly_link::encode(
            cbfly_link::Header {
                system_id: 245,
                component_id: 190,
                sequence: 0,
            },
            &read,
            &mut buf,
        );
        client.send_to(&buf[..n], to).unwrap();
        read.param_index = (read.param_index + 1) % 32;
    }
    std::thread::sleep(Duration::from_millis(50));
    let mut answered = 0;
    let mut per_cycle = Vec::new();
    for _ in 0..3 {
        exec.lockstep_once(&mut sim, Duration::ZERO).unwrap();
        let before = answered;
        let mut got = [0u8; 2048];
        while let Ok(n) = client.recv(&mut got) {
            // Each reply datagram holds one PARAM_VALUE (the HEARTBEAT goes out once a
            // second, in a datagram of its own).
            if frames_in(&got[..n])
                .iter()
                .any(|f| f.decode::<ParamValue>().is_some())
            {
                answered += 1;
            }
        }
        per_cycle.push(answered - before);
    }
    // One cycle takes at most MAX_DATAGRAMS_PER_SERVE; the rest waits for the next ones.
    assert_eq!(per_cycle, vec![MAX_DATAGRAMS_PER_SERVE; 3], "{per_cycle:?}");
}

fn frames_in(bytes: &[u8]) -> Vec<cbfly_link::Frame> {
    let mut v = Vec::new();
    cbfly_link::FrameParser::new().push(bytes, |f| v.push(*f));
    v
}

fn send_at<M: Message>(ap: &mut Autopilot, link: LinkKind, mono_us: u64, m: &M) -> Outbox {
    let mut out = Outbox::default();
    ap.handle(&frame(m), link, mono_us, &mut out);
    out
}

#[test]
fn whole_parameter_lists_go_out_at_most_once_per_interval_per_link() {
    use cbfly_link::messages::ParamRequestList;
    use cbfly_runtime::autopilot::PARAM_LIST_INTERVAL_US;
    let mut ap = with_state();
    let list = ParamRequestList {
        target_system: 1,
        target_component: 1,
    };
    let values = |out: &Outbox| {
        frames(out)
            .iter()
            .filter(|f| f.decode::<ParamValue>().is_some())
            .count()
    };
    let full = values(&send_at(&mut ap, LinkKind::Gcs, 1_000, &list));
    assert!(full > 50, "{full}");
    // Again within the interval: dropped and counted; on another link: sent.
    let t = 1_000 + PARAM_LIST_INTERVAL_US - 1;
    assert_eq!(values(&send_at(&mut ap, LinkKind::Gcs, t, &list)), 0);
    assert_eq!(ap.stats().param_lists_dropped, 1);
    assert_eq!(values(&send_at(&mut ap, LinkKind::Api, t, &list)), full);
    // After it: sent again.
    let t = 1_000 + PARAM_LIST_INTERVAL_US;
    assert_eq!(values(&send_at(&mut ap, LinkKind::Gcs, t, &list)), full);
}

#[test]
fn a_stalled_fence_upload_is_re_requested_and_cancelled_on_the_link_it_came_on() {
    use cbfly_link::messages::{MissionAck, MissionRequestInt};
    let mut ap = with_state();
    let count = MissionCount {
        target_system: 1,
        target_component: 1,
        count: 2,
        mission_type: 1,
    };
    send_at(&mut ap, LinkKind::Api, 0, &count);
    let (mut requests, mut acks, mut on_sim) = (0, Vec::new(), 0);
    for k in 1..=8u64 {
        let t = k * 600_000;
        let mut sim = Outbox::default();
        ap.poll(t, &mut sim);
        on_sim += frames(&sim).len();
        for link in [LinkKind::Gcs, LinkKind::Api] {
            let mut out = Outbox::default();
            ap.poll_link(link, t, &mut out);
            for f in frames(&out) {
                assert_eq!(link, LinkKind::Api, "a retry on {link:?}");
                requests += usize::from(f.decode::<MissionRequestInt>().is_some());
                if let Some(a) = f.decode::<MissionAck>() {
                    acks.push(a.type_);
                }
            }
        }
    }
    let cancelled = cbfly_link::consts::mav_mission_result::OPERATION_CANCELLED;
    assert_eq!((requests, acks, on_sim), (5, vec![cancelled], 0));
}
