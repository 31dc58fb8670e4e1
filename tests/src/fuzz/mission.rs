//! Fuzz target: the fence/mission protocol server (`cbfly_runtime::mission::FenceServer`) on
//! sequences of MISSION_COUNT / MISSION_ITEM_INT / MISSION_REQUEST_LIST / MISSION_REQUEST_INT /
//! MISSION_CLEAR_ALL / MISSION_ACK from two peers, with the vehicle's position and time moving
//! (`poll`).
//!
//! Input format: a sequence of operations, each a selector byte and the fields it needs (read
//! with [`Input`]); fields are biased towards the protocol's edges (the next seq, a count of
//! 0/1/32/33, the fence mission type, finite and non-finite radii, latitudes near ±90°).
//!
//! Invariants checked after every operation:
//! - no panic, and at most two frames answered per message or poll;
//! - the committed fence changes only in a call that returned the new circles, and those are
//!   `circles()` of the new items; an upload's completion answers MISSION_ACK ACCEPTED;
//! - every committed item is valid (a return point, or an exclusion circle in a global frame
//!   with a finite radius > 0 and |lat| < 90°), there are at most 32, item `i` has seq `i`, and
//!   a completed upload commits exactly the items the server took from the uploading peer, one
//!   per request, in order (the next seq is asked for only after the item before it);
//! - a stalled upload is re-requested at most 5 times (the protocol's retries) before it is
//!   cancelled, and only the uploading peer is asked for items, for a seq below its count;
//! - downloads answer the committed count and items, addressed to the asking peer.

use cbfly_link::consts::{mav_frame, mav_mission_result as result, mav_mission_type};
use cbfly_link::geo::{e7_to_deg, LocalFrame};
use cbfly_link::messages::{MissionAck, MissionCount, MissionItemInt, MissionRequestInt};
use cbfly_link::{Frame, FrameParser, Message};
use cbfly_runtime::mission::{
    FenceServer, Peer, CMD_FENCE_CIRCLE_EXCLUSION, CMD_FENCE_RETURN_POINT, MISSION_TYPE_FENCE,
};
use cbfly_runtime::outbox::Outbox;
use nalgebra::Vector3;

use super::input::{Input, Rng};

/// The protocol's retries of a stalled upload item.
const MAX_RETRIES: usize = 5;

const PEERS: [Peer; 2] = [
    Peer {
        system_id: 245,
        component_id: 190,
    },
    Peer {
        system_id: 255,
        component_id: 0,
    },
];

/// What the target remembers of an upload in progress.
#[derive(Debug, Clone)]
struct Shadow {
    peer: Peer,
    count: u16,
    /// The seq last requested.
    next: u16,
    /// The items the server took, in order (it asked for the next seq after each).
    taken: Vec<MissionItemInt>,
    /// Requests sent by `poll` since the last progress.
    retries: usize,
}

/// The target body (see the module header).
pub fn mission(data: &[u8]) {
    let mut input = Input::new(data);
    let mut server = FenceServer::new(LocalFrame::px4_sitl());
    let mut out = Outbox::default();
    let mut now_us = 0u64;
    let mut upload: Option<Shadow> = None;

    while !input.is_empty() {
        let before: Vec<MissionItemInt> = server.items().to_vec();
        let peer = PEERS[input.below(2)];
        let op = input.u8() % 8;
        let mut changed_by: Option<Vec<(Vector3<f32>, f32)>> = None;
        let mut item_sent: Option<MissionItemInt> = None;
        match op {
            0 => {
                let m = MissionCount {
                    count: count(&mut input),
                    target_system: 1,
                    target_component: 1,
                    mission_type: mission_type(&mut input),
                };
                let r = server.on_count(&m, peer, now_us, &mut out);
                changed_by = r.map(|c| c.to_vec());
                // The server started an upload if it asked this peer for item 0.
                let started = frames_peek(&out).iter().any(|f| {
                    f.decode::<MissionRequestInt>()
                        .is_some_and(|q| q.seq == 0 && q.target_system == peer.system_id)
                });
                if started {
                    assert_eq!(
                        m.mission_type, MISSION_TYPE_FENCE,
                        "an upload of another type"
                    );
                    assert!(
                        (1..=32).contains(&m.count),
                        "an upload of {} items started",
                        m.count
                    );
                    upload = Some(Shadow {
                        peer,
                        count: m.count,
                        next: 0,
                        taken: Vec::new(),
                        retries: 0,
                    });
                } else if changed_by.is_some() {
                    upload = None;
                }
            }
            1 | 2 => {
                let m = item(&mut input, &upload);
                item_sent = Some(m);
                let r = server.on_item(&m, peer, now_us, &mut out);
                changed_by = r.map(|c| c.to_vec());
            }
            3 => {
                let t = mission_type(&mut input);
                server.on_request_list(t, peer, &mut out);
                let f = frames(&mut out);
                assert_eq!(
                    f.len(),
                    1,
                    "MISSION_REQUEST_LIST answered {} frames",
                    f.len()
                );
                let c = f[0].decode::<MissionCount>().expect("a MISSION_COUNT");
                let expected = if t == MISSION_TYPE_FENCE {
                    before.len()
                } else {
                    0
                };
                assert_eq!(c.count as usize, expected, "download count");
                assert_eq!(
                    (c.target_system, c.target_component),
                    (peer.system_id, peer.component_id)
                );
            }
            4 => {
                let m = MissionRequestInt {
                    seq: if input.bool() {
                        input.u16()
                    } else {
                        input.u8() as u16 % 40
                    },
                    target_system: 1,
                    target_component: 1,
                    mission_type: mission_type(&mut input),
                };
                server.on_request_item(&m, peer, &mut out);
                let f = frames(&mut out);
                assert_eq!(
                    f.len(),
                    1,
                    "MISSION_REQUEST_INT answered {} frames",
                    f.len()
                );
                match (
                    before.get(m.seq as usize),
                    m.mission_type == MISSION_TYPE_FENCE,
                ) {
                    (Some(stored), true) => {
                        let it = f[0].decode::<MissionItemInt>().expect("the item");
                        assert_eq!(it.seq, m.seq);
                        assert_eq!(
                            (it.target_system, it.target_component),
                            (peer.system_id, peer.component_id)
                        );
                        assert_eq!(
                            (it.command, it.frame, it.x, it.y, it.param1.to_bits()),
                            (
                                stored.command,
                                stored.frame,
                                stored.x,
                                stored.y,
                                stored.param1.to_bits()
                            ),
                            "downloaded item differs from the stored one"
                        );
                    }
                    _ => {
                        let a = f[0].decode::<MissionAck>().expect("an ACK");
                        assert_eq!(a.type_, result::INVALID_SEQUENCE);
                    }
                }
            }
            5 => {
                let t = mission_type(&mut input);
                let r = server.on_clear(t, peer, &mut out);
                changed_by = r.map(|c| c.to_vec());
                if t == MISSION_TYPE_FENCE || t == mav_mission_type::ALL {
                    assert!(
                        changed_by.as_ref().is_some_and(|c| c.is_empty()),
                        "a fence clear returned no empty fence"
                    );
                    upload = None;
                }
            }
            6 => {
                // MISSION_ACK from a client: the server has no handler for it (the autopilot
                // ignores it); the checks below see that nothing moved.
                let _ = (input.u8(), mission_type(&mut input));
            }
            _ => {
                let dt = match input.u8() % 4 {
                    0 => 500_000,
                    1 => input.u16() as u64 * 100,
                    2 => input.u32() as u64,
                    _ => 0,
                };
                now_us = now_us.saturating_add(dt);
                if input.bool() {
                    let v = Vector3::new(input.f32_near(100.0), input.f32_near(100.0), -1.0);
                    server.set_vehicle(if input.bool() { Some(v) } else { None });
                }
                server.poll(now_us, &mut out);
            }
        }

        let answered = frames(&mut out);
        assert!(
            answered.len() <= 2,
            "{} frames answered to one operation",
            answered.len()
        );
        for f in &answered {
            if let Some(r) = f.decode::<MissionRequestInt>() {
                let up = upload
                    .as_mut()
                    .expect("an item requested with no upload in progress");
                assert_eq!(
                    (r.target_system, r.target_component),
                    (up.peer.system_id, up.peer.component_id),
                    "items requested from the wrong peer"
                );
                assert!(r.seq < up.count, "requested seq {} of {}", r.seq, up.count);
                if op == 7 {
                    assert_eq!(r.seq, up.next, "a retry asked for another seq");
                    up.retries += 1;
                    assert!(up.retries <= MAX_RETRIES, "more than {MAX_RETRIES} retries");
                } else if r.seq == up.next + 1 && op != 0 {
                    // The item just sent was taken.
                    let m = item_sent.expect("only an item advances an upload");
                    assert_eq!(peer, up.peer, "an item taken from the other peer");
                    assert_eq!(m.seq, up.next, "an item taken out of order");
                    up.taken.push(m);
                    up.next += 1;
                    up.retries = 0;
                } else {
                    assert_eq!(r.seq, up.next, "requested seq {} after {}", r.seq, up.next);
                }
            }
            if let Some(a) = f.decode::<MissionAck>() {
                if op == 7 {
                    assert_eq!(a.type_, result::OPERATION_CANCELLED);
                    let up = upload.take().expect("poll cancelled no upload");
                    assert_eq!(
                        up.retries, MAX_RETRIES,
                        "cancelled before the retries ran out"
                    );
                    continue;
                }
                assert_eq!(
                    (a.target_system, a.target_component),
                    (peer.system_id, peer.component_id),
                    "ACK to the wrong peer"
                );
                let from_uploader = upload.as_ref().is_some_and(|u| u.peer == peer);
                if (op == 1 || op == 2) && a.mission_type == MISSION_TYPE_FENCE && from_uploader {
                    // The upload ends with its ACK to the uploading peer, good or bad.
                    let up = upload.take().expect("checked");
                    if changed_by.is_some() {
                        let m = item_sent.expect("an item completed it");
                        assert_eq!(m.seq + 1, up.count, "completed before its last item");
                        let mut taken = up.taken.clone();
                        taken.push(m);
                        assert!(
                            same_items(&taken, server.items()),
                            "committed items are not the ones taken in order"
                        );
                    }
                }
            }
        }

        let after = server.items();
        match &changed_by {
            Some(circles) => {
                assert_eq!(
                    circles,
                    &server.circles().to_vec(),
                    "returned circles are not the stored fence"
                );
                let acked = answered
                    .iter()
                    .filter_map(|f| f.decode::<MissionAck>())
                    .any(|a| a.type_ == result::ACCEPTED);
                assert!(acked, "fence changed without MISSION_ACK ACCEPTED");
            }
            None => assert!(
                same_items(&before, after),
                "the fence changed in a call that reported no change (op {op})"
            ),
        }
        assert!(after.len() <= 32);
        for (i, it) in after.iter().enumerate() {
            assert_eq!(it.seq as usize, i, "item {i} committed out of order");
            assert!(valid(it), "an invalid item was committed: {it:?}");
        }
    }
}

fn count(input: &mut Input) -> u16 {
    match input.u8() % 6 {
        0 => 0,
        1 => 1,
        2 => 32,
        3 => 33,
        4 => input.u16(),
        _ => 1 + input.u8() as u16 % 4,
    }
}

fn mission_type(input: &mut Input) -> u8 {
    match input.u8() % 8 {
        0 => mav_mission_type::MISSION,
        1 => mav_mission_type::ALL,
        2 => input.u8(),
        _ => MISSION_TYPE_FENCE,
    }
}

fn item(input: &mut Input, upload: &Option<Shadow>) -> MissionItemInt {
    let next = upload.as_ref().map(|u| u.count).unwrap_or(1);
    let seq = match input.u8() % 4 {
        0 => input.u16(),
        _ => input.u8() as u16 % next.max(1),
    };
    let command = match input.u8() % 8 {
        0 => CMD_FENCE_RETURN_POINT,
        1 => input.u16(),
        _ => CMD_FENCE_CIRCLE_EXCLUSION,
    };
    let frame = match input.u8() % 8 {
        0 => input.u8(),
        1 => mav_frame::GLOBAL,
        2 => mav_frame::GLOBAL_RELATIVE_ALT,
        3 => mav_frame::GLOBAL_RELATIVE_ALT_INT,
        _ => mav_frame::GLOBAL_INT,
    };
    let x = match input.u8() % 4 {
        0 => input.u32() as i32,
        1 => {
            if input.bool() {
                900_000_000
            } else {
                -899_999_999
            }
        }
        _ => 473_977_418 + (input.u16() as i16 as i32) * 10,
    };
    let y = match input.u8() % 4 {
        0 => input.u32() as i32,
        1 => {
            if input.bool() {
                i32::MIN
            } else {
                1_800_000_000
            }
        }
        _ => 85_455_939 + (input.u16() as i16 as i32) * 10,
    };
    MissionItemInt {
        seq,
        command,
        frame,
        param1: input.f32_near(5.0),
        x,
        y,
        target_system: 1,
        target_component: 1,
        mission_type: mission_type(input),
        ..Default::default()
    }
}

/// The committed-item rules, restated from the protocol's description.
fn valid(m: &MissionItemInt) -> bool {
    m.mission_type == MISSION_TYPE_FENCE
        && match m.command {
            CMD_FENCE_RETURN_POINT => true,
            CMD_FENCE_CIRCLE_EXCLUSION => {
                matches!(
                    m.frame,
                    mav_frame::GLOBAL
                        | mav_frame::GLOBAL_RELATIVE_ALT
                        | mav_frame::GLOBAL_INT
                        | mav_frame::GLOBAL_RELATIVE_ALT_INT
                ) && m.param1.is_finite()
                    && m.param1 > 0.0
                    && e7_to_deg(m.x).abs() < 90.0
                    && m.y.unsigned_abs() <= 1_800_000_000
            }
            _ => false,
        }
}

fn same_item(a: &MissionItemInt, b: &MissionItemInt) -> bool {
    let mut wa = [0u8; 255];
    let mut wb = [0u8; 255];
    let mut pa = cbfly_link::codec::PayloadWriter::new(&mut wa);
    a.write_payload(&mut pa);
    let mut pb = cbfly_link::codec::PayloadWriter::new(&mut wb);
    b.write_payload(&mut pb);
    wa == wb
}

fn same_items(a: &[MissionItemInt], b: &[MissionItemInt]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| same_item(x, y))
}

fn frames_peek(out: &Outbox) -> Vec<Frame> {
    let mut v = Vec::new();
    let mut p = FrameParser::new();
    p.push(out.bytes(), |f| v.push(*f));
    v
}

fn frames(out: &mut Outbox) -> Vec<Frame> {
    let v = frames_peek(out);
    out.clear();
    v
}

/// A structured input for the seeded pass: random operations that mostly follow the protocol
/// (counts then items in order, polls), from either peer.
pub fn generate(rng: &mut Rng) -> Vec<u8> {
    let n = 8 + rng.below(120);
    let mut v = rng.bytes(n * 8);
    // Bias op selectors (every eighth byte is not an op, but most reads land on small values
    // when many bytes are small).
    for b in v.iter_mut().step_by(3) {
        *b %= 8;
    }
    v
}
