//! The autopilot's MAVLink behaviour, without processes or sockets: frames in, frames out
//! (docs/interop.md). Commands are acknowledged to their sender; OFFBOARD needs a setpoint
//! stream; a parameter set that would disable the filter is refused and the old value echoed;
//! the parameter list is complete and typed; client links drop simulator frames; stream
//! intervals are per link; REQUEST_MESSAGE answers at once; fence uploads replace and clear
//! the obstacle table.

use cbfly_link::consts::{mav_cmd, mav_result};
use cbfly_link::messages::{
    AutopilotVersion, CommandAck, CommandLong, HomePosition, LocalPositionNed, MissionAck,
    MissionClearAll, MissionCount, MissionItemInt, MissionRequestInt, Odometry, ParamRequestList,
    ParamSet, ParamValue, SetPositionTargetLocalNed,
};
use cbfly_link::Message;
mod common;

use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::commander::Mode;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::params::{self, Id, Params};
use cbfly_runtime::streams::LinkKind;
use common::{frame, frames, texts, GCS};

/// Hands `m` to the autopilot on `link` and returns the replies and the events.
fn send<M: Message>(ap: &mut Autopilot, link: LinkKind, m: &M) -> Outbox {
    let mut out = Outbox::default();
    ap.handle(&frame(m), link, 0, &mut out);
    ap.drain_events(link, &mut out);
    out
}

fn command(ap: &mut Autopilot, command: u16, p: [f32; 3]) -> (CommandAck, Vec<String>) {
    let out = send(
        ap,
        LinkKind::Api,
        &CommandLong {
            target_system: 1,
            target_component: 1,
            command,
            param1: p[0],
            param2: p[1],
            param3: p[2],
            ..Default::default()
        },
    );
    let ack = frames(&out)
        .iter()
        .find_map(|f| f.decode::<CommandAck>())
        .expect("an ACK");
    (ack, texts(&out))
}

fn odometry() -> Odometry {
    Odometry {
        frame_id: 1,
        child_frame_id: 1,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

fn tick(ap: &mut Autopilot, t_us: u64) {
    let mut sim = Outbox::default();
    ap.tick(t_us, true, 0, 0, &|| 0.0, &mut sim);
}

#[test]
fn commands_are_acknowledged_to_their_sender_and_unknown_ones_unsupported() {
    let mut ap = Autopilot::new();
    let (ack, _) = command(&mut ap, 31_000, [0.0; 3]);
    assert_eq!(ack.result, mav_result::UNSUPPORTED);
    assert_eq!((ack.target_system, ack.target_component), GCS);
    assert_eq!(ack.command, 31_000);
    // Arming without a state: refused with the reason.
    let (ack, t) = command(&mut ap, mav_cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]);
    assert_eq!(ack.result, mav_result::DENIED);
    assert!(
        t.contains(&"arming refused: no vehicle state".into()),
        "{t:?}"
    );
}

#[test]
fn offboard_is_accepted_only_while_setpoints_stream() {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Sim, &odometry());
    let (ack, t) = command(&mut ap, mav_cmd::DO_SET_MODE, [1.0, 6.0, 0.0]);
    assert_eq!(ack.result, mav_result::TEMPORARILY_REJECTED);
    assert!(t.iter().any(|m| m.starts_with("Offboard refused")), "{t:?}");
    assert_eq!(ap.commander().mode, Mode::Hold);
    send(
        &mut ap,
        LinkKind::Api,
        &SetPositionTargetLocalNed {
            target_system: 1,
            target_component: 1,
            coordinate_frame: 1,
            type_mask: 2552,
            z: -2.0,
            ..Default::default()
        },
    );
    let (ack, _) = command(&mut ap, mav_cmd::DO_SET_MODE, [129.0, 6.0, 0.0]);
    assert_eq!(ack.result, mav_result::ACCEPTED);
    assert_eq!(ap.commander().mode, Mode::Offboard);
    // Disarmed with no more setpoints: after COM_OF_LOSS_T the failsafe holds.
    tick(&mut ap, 2_000_000);
    assert_eq!(ap.commander().mode, Mode::Hold);
}

#[test]
fn a_parameter_set_that_would_disable_the_filter_is_refused_and_the_old_value_echoed() {
    let mut ap = Autopilot::new();
    let set = |ap: &mut Autopilot, id: Id, v: f32| {
        let out = send(
            ap,
            LinkKind::Gcs,
            &ParamSet {
                target_system: 1,
                target_component: 1,
                param_id: params::param_id(id as usize),
                param_value: v,
                param_type: params::param_type(id as usize),
            },
        );
        let echo = frames(&out)
            .iter()
            .find_map(|f| f.decode::<ParamValue>())
            .expect("PARAM_VALUE echo");
        (echo.param_value, texts(&out))
    };
    let delta1 = Params::new().get(Id::CBF_DELTA1);
    let (echo, t) = set(&mut ap, Id::CBF_DELTA, delta1 + 1.0);
    assert_eq!(echo, Params::new().get(Id::CBF_DELTA));
    assert!(
        t.contains(&"param refused: CBF_DELTA must be < CBF_DELTA1".into()),
        "{t:?}"
    );
    // COM_OBL_RC_ACT only takes the actions cbfly has.
    let (echo, t) = set(&mut ap, Id::COM_OBL_RC_ACT, 3.0);
    assert_eq!(echo, 5.0, "{t:?}");
    let (echo, _) = set(&mut ap, Id::COM_OBL_RC_ACT, 4.0);
    assert_eq!(echo, 4.0);
    // A plain accepted set.
    let (echo, t) = set(&mut ap, Id::MIS_TAKEOFF_ALT, 3.0);
    assert_eq!((echo, t.len()), (3.0, 0));
}

#[test]
fn the_parameter_list_is_complete_and_typed() {
    let mut ap = Autopilot::new();
    let out = send(
        &mut ap,
        LinkKind::Gcs,
        &ParamRequestList {
            target_system: 1,
            target_component: 1,
        },
    );
    let values: Vec<ParamValue> = frames(&out)
        .iter()
        .filter_map(|f| f.decode::<ParamValue>())
        .collect();
    assert_eq!(values.len(), params::COUNT);
    for (i, v) in values.iter().enumerate() {
        assert_eq!(v.param_index as usize, i);
        assert_eq!(v.param_count as usize, params::COUNT);
    }
    let obl = &values[Id::COM_OBL_RC_ACT as usize];
    assert_eq!((obl.param_type, obl.param_value), (params::TYPE_INT32, 5.0));
    assert_eq!(
        values[Id::MIS_TAKEOFF_ALT as usize].param_type,
        params::TYPE_REAL32
    );
}

#[test]
fn a_list_larger_than_its_share_of_the_outbox_is_paced_and_complete() {
    use cbfly_link::signing::SecretKey;
    use cbfly_runtime::param_protocol::PARAM_LIST_SHARE_BYTES;
    let mut ap = Autopilot::new();
    let list = ParamRequestList {
        target_system: 1,
        target_component: 1,
    };
    // Signed, the list (86 frames of 50 bytes) is larger than its share.
    let mut out = Outbox::default();
    out.set_key(Some(SecretKey::new([7; 32])), 2);
    ap.handle(&frame(&list), LinkKind::Gcs, 0, &mut out);
    let mut indices = Vec::new();
    let mut passes = 0;
    loop {
        // No pass queues more than the list's share.
        assert!(out.len() <= PARAM_LIST_SHARE_BYTES, "{}", out.len());
        let got: Vec<u16> = frames(&out)
            .iter()
            .filter_map(|f| f.decode::<ParamValue>())
            .map(|v| v.param_index)
            .collect();
        if got.is_empty() {
            break;
        }
        indices.extend(got);
        out.clear();
        passes += 1;
        ap.poll_link(LinkKind::Gcs, 1_000 * passes, &mut out);
    }
    // It took more than one pass, and every index came once, in order.
    assert!(passes > 1, "{passes}");
    assert_eq!(indices, (0..params::COUNT as u16).collect::<Vec<_>>());
    assert_eq!(out.dropped(), 0);
}

#[test]
fn client_links_drop_simulator_frames() {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Api, &odometry());
    assert_eq!(ap.stats().foreign_frames, 1);
    let (ack, _) = command(&mut ap, mav_cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]);
    assert_eq!(ack.result, mav_result::DENIED);
}

#[test]
fn stream_intervals_are_per_link() {
    let mut ap = Autopilot::new();
    send(&mut ap, LinkKind::Sim, &odometry());
    // LOCAL_POSITION_NED at 10 Hz on the API link only.
    let (ack, _) = command(
        &mut ap,
        mav_cmd::SET_MESSAGE_INTERVAL,
        [LocalPositionNed::ID as f32, 100_000.0, 0.0],
    );
    assert_eq!(ack.result, mav_result::ACCEPTED);
    let (mut api, mut gcs) = (Outbox::default(), Outbox::default());
    let mut count = (0, 0);
    for k in 0..1000u64 {
        tick(&mut ap, 1_000_000 + k * 1000);
        ap.stream(LinkKind::Api, &mut api);
        ap.stream(LinkKind::Gcs, &mut gcs);
        let n = |o: &Outbox| {
            frames(o)
                .iter()
                .filter(|f| f.message_id == LocalPositionNed::ID)
                .count()
        };
        count.0 += n(&api);
        count.1 += n(&gcs);
        api.clear();
        gcs.clear();
    }
    assert_eq!(count, (10, 1));
}

/// REQUEST_MESSAGE for `id` on the API link: the replies.
fn request_message(ap: &mut Autopilot, id: u32) -> Outbox {
    send(
        ap,
        LinkKind::Api,
        &CommandLong {
            target_system: 1,
            target_component: 1,
            command: mav_cmd::REQUEST_MESSAGE,
            param1: id as f32,
            ..Default::default()
        },
    )
}

#[test]
fn request_message_answers_at_once() {
    let mut ap = Autopilot::new();
    let out = request_message(&mut ap, AutopilotVersion::ID);
    let v = frames(&out)
        .iter()
        .find_map(|f| f.decode::<AutopilotVersion>())
        .expect("AUTOPILOT_VERSION");
    assert_eq!(v.capabilities, cbfly_runtime::commands::CAPABILITIES);
    // No home before the first state; with one, HOME_POSITION comes at once.
    let out = request_message(&mut ap, HomePosition::ID);
    let ack = frames(&out)
        .iter()
        .find_map(|f| f.decode::<CommandAck>())
        .expect("an ACK");
    assert_eq!(ack.result, mav_result::TEMPORARILY_REJECTED);
    send(&mut ap, LinkKind::Sim, &odometry());
    let out = request_message(&mut ap, HomePosition::ID);
    let h = frames(&out)
        .iter()
        .find_map(|f| f.decode::<HomePosition>())
        .expect("HOME_POSITION");
    assert_eq!(h.latitude, 473_977_420);
}

fn upload(ap: &mut Autopilot, circles: &[(f64, f64, f32)]) -> u8 {
    let mut out = send(
        ap,
        LinkKind::Gcs,
        &MissionCount {
            target_system: 1,
            target_component: 1,
            count: circles.len() as u16,
            mission_type: 1,
        },
    );
    loop {
        let fs = frames(&out);
        if let Some(a) = fs.iter().find_map(|f| f.decode::<MissionAck>()) {
            return a.type_;
        }
        let r = fs
            .iter()
            .find_map(|f| f.decode::<MissionRequestInt>())
            .expect("a request");
        let (lat, lon, radius) = circles[r.seq as usize];
        out = send(
            ap,
            LinkKind::Gcs,
            &MissionItemInt {
                target_system: 1,
                target_component: 1,
                seq: r.seq,
                frame: 0,
                command: 5004,
                param1: radius,
                x: (lat * 1e7) as i32,
                y: (lon * 1e7) as i32,
                mission_type: 1,
                ..Default::default()
            },
        );
    }
}

#[test]
fn fence_uploads_replace_and_clear_the_obstacle_table() {
    let mut ap = Autopilot::new();
    assert_eq!(upload(&mut ap, &[(47.39779, 8.5456, 1.0)]), 0);
    assert_eq!(ap.obstacle_count(), 1);
    assert_eq!(
        upload(&mut ap, &[(47.3978, 8.5456, 1.0), (47.3977, 8.5457, 2.0)]),
        0
    );
    assert_eq!(ap.obstacle_count(), 2);
    send(
        &mut ap,
        LinkKind::Gcs,
        &MissionClearAll {
            target_system: 1,
            target_component: 1,
            mission_type: 1,
        },
    );
    assert_eq!(ap.obstacle_count(), 0);
}

#[test]
fn a_parameter_set_may_not_make_the_basins_of_the_fence_circles_overlap() {
    let mut ap = Autopilot::new();
    // Two 1 m circles 5.6 m apart: basins of radius √(δ₁ + b) ≈ 1.97 m are apart.
    assert_eq!(
        upload(&mut ap, &[(47.39780, 8.5456, 1.0), (47.39785, 8.5456, 1.0)]),
        0
    );
    let out = send(
        &mut ap,
        LinkKind::Gcs,
        &ParamSet {
            target_system: 1,
            target_component: 1,
            param_id: params::param_id(Id::CBF_FENCE_MRG1 as usize),
            param_value: 2.0,
            param_type: params::TYPE_REAL32,
        },
    );
    let echo = frames(&out)
        .iter()
        .find_map(|f| f.decode::<ParamValue>())
        .expect("echo");
    // (1 + 2)² + b: basins of 3.08 m radius would overlap; the old margin stays.
    assert_eq!(echo.param_value, Params::new().get(Id::CBF_FENCE_MRG1));
    assert!(
        texts(&out).contains(&"param refused: CBF_FENCE_MRG1 basins overlap".into()),
        "{:?}",
        texts(&out)
    );
}
