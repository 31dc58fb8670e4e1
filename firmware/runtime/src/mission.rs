//! The mission protocol's geofence part (mission_type FENCE = 1), as MAVSDK and
//! QGroundControl speak it (the MAVLink mission protocol; docs/architecture.md §3.4):
//! upload MISSION_COUNT → (MISSION_REQUEST_INT → MISSION_ITEM_INT) × N → MISSION_ACK; download
//! MISSION_REQUEST_LIST → MISSION_COUNT → (REQUEST_INT → ITEM_INT) × N; MISSION_CLEAR_ALL →
//! MISSION_ACK.
//!
//! Only circle exclusions (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5004: param1 = radius m, x/y =
//! lat/lon degE7, frames 0, 3, 5, 6) become obstacles; a return point (5000) is accepted and
//! ignored; other fence items (polygons, inclusion circles) are refused with
//! MAV_MISSION_UNSUPPORTED, since the barrier has no inside-of-region form yet. A bad item ends
//! the transfer with an error ACK and leaves the fence as it was (the field it names: param1
//! for a radius that is not in (0, [`MAX_FENCE_RADIUS_M`]], x for a latitude, y for a
//! longitude out of range). One upload at a time: another peer's MISSION_COUNT or item
//! meanwhile gets MAV_MISSION_DENIED and the upload goes on; an item out of order or repeated
//! is answered with a request for the one expected; an item with no upload started gets
//! MAV_MISSION_ERROR (unless it repeats the last item of the upload that just ended: its ACK
//! again). An upload that stops half-way is re-requested every 0.5 s up to 5 times, then
//! dropped (MAV_MISSION_OPERATION_CANCELLED). An upload whose circles
//! would hold the vehicle inside one (horizontally closer to its centre than its radius, at
//! the last state the autopilot gave, [`FenceServer::set_vehicle`]) is refused with
//! MAV_MISSION_DENIED and the old fence stays: a keep-out cylinder around the vehicle has no
//! safe side to push it to (docs/reliability.md §4). Plain missions (type 0)
//! and rally points (type 2) are not supported: their uploads get MAV_MISSION_UNSUPPORTED,
//! their downloads a count of 0.

use cbfly_link::consts::{mav_cmd, mav_frame, mav_mission_result as result, mav_mission_type};
use cbfly_link::geo::{e7_to_deg, GeoPoint, LocalFrame};
use cbfly_link::messages::{MissionAck, MissionCount, MissionItemInt, MissionRequestInt};
use heapless::Vec;
use nalgebra::Vector3;

use crate::obstacles::MAX_OBSTACLES;
use crate::outbox::Outbox;

/// MAV_MISSION_TYPE_FENCE.
pub const MISSION_TYPE_FENCE: u8 = mav_mission_type::FENCE;
/// MAV_CMD_NAV_FENCE_RETURN_POINT.
pub const CMD_FENCE_RETURN_POINT: u16 = mav_cmd::NAV_FENCE_RETURN_POINT;
/// MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION.
pub const CMD_FENCE_CIRCLE_EXCLUSION: u16 = mav_cmd::NAV_FENCE_CIRCLE_EXCLUSION;
/// The largest exclusion circle taken \[m\]: the reference's own bound on positions (a
/// larger one is refused with MAV_MISSION_INVALID_PARAM1, as a NaN or non-positive one).
pub const MAX_FENCE_RADIUS_M: f32 = cbfly_core::reference::prefilter::MAX_ABS_POS_M as f32;

/// Who is uploading.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Peer {
    /// System id.
    pub system_id: u8,
    /// Component id.
    pub component_id: u8,
}

#[derive(Debug, Clone)]
struct Upload {
    peer: Peer,
    count: u16,
    next: u16,
    items: Vec<MissionItemInt, MAX_OBSTACLES>,
    last_request_us: u64,
    retries: u8,
}

/// The fence server.
#[derive(Debug, Clone)]
pub struct FenceServer {
    frame: LocalFrame,
    items: Vec<MissionItemInt, MAX_OBSTACLES>,
    upload: Option<Upload>,
    vehicle_ned_m: Option<Vector3<f32>>,
    refused_inside: Option<u16>,
    /// The last upload's end: who, its last item's seq, the MISSION_ACK result.
    last_ack: Option<(Peer, u16, u8)>,
}

/// A fence change to apply: the exclusion circles (centre NED, radius m).
pub type Circles = Vec<(Vector3<f32>, f32), MAX_OBSTACLES>;

const RETRY_US: u64 = 500_000;
const MAX_RETRIES: u8 = 5;

impl FenceServer {
    /// A server projecting lat/lon about `frame`'s home.
    pub fn new(frame: LocalFrame) -> Self {
        Self {
            frame,
            items: Vec::new(),
            upload: None,
            vehicle_ned_m: None,
            refused_inside: None,
            last_ack: None,
        }
    }

    /// Who is uploading, if an upload is in progress.
    pub fn uploading(&self) -> Option<Peer> {
        self.upload.as_ref().map(|u| u.peer)
    }

    /// Whether an upload of another peer's is in progress (one transfer at a time, as PX4
    /// serves it: the other peer is told DENIED and the transfer goes on).
    fn busy_with_other(&self, peer: Peer) -> bool {
        self.upload.as_ref().is_some_and(|u| u.peer != peer)
    }

    /// The vehicle's position (local NED) uploads are checked against; `None`: not known.
    pub fn set_vehicle(&mut self, pos_ned_m: Option<Vector3<f32>>) {
        self.vehicle_ned_m = pos_ned_m;
    }

    /// The item (seq) of the last upload refused because its circle held the vehicle, once.
    pub fn take_refused_inside(&mut self) -> Option<u16> {
        self.refused_inside.take()
    }

    /// The stored fence items.
    pub fn items(&self) -> &[MissionItemInt] {
        &self.items
    }

    fn ack(out: &mut Outbox, peer: Peer, mission_type: u8, result: u8) {
        out.push(&MissionAck {
            target_system: peer.system_id,
            target_component: peer.component_id,
            type_: result,
            mission_type,
        });
    }

    fn request(out: &mut Outbox, peer: Peer, seq: u16) {
        out.push(&MissionRequestInt {
            seq,
            target_system: peer.system_id,
            target_component: peer.component_id,
            mission_type: MISSION_TYPE_FENCE,
        });
    }

    /// MISSION_COUNT: starts an upload. Returns circles when the upload is empty (a clear).
    pub fn on_count(
        &mut self,
        m: &MissionCount,
        peer: Peer,
        now_us: u64,
        out: &mut Outbox,
    ) -> Option<Circles> {
        if m.mission_type != MISSION_TYPE_FENCE {
            Self::ack(out, peer, m.mission_type, result::UNSUPPORTED);
            return None;
        }
        if self.busy_with_other(peer) {
            Self::ack(out, peer, m.mission_type, result::DENIED);
            return None;
        }
        if m.count as usize > MAX_OBSTACLES {
            Self::ack(out, peer, m.mission_type, result::NO_SPACE);
            return None;
        }
        if m.count == 0 {
            self.items.clear();
            self.upload = None;
            Self::ack(out, peer, MISSION_TYPE_FENCE, result::ACCEPTED);
            return Some(Circles::new());
        }
        self.upload = Some(Upload {
            peer,
            count: m.count,
            next: 0,
            items: Vec::new(),
            last_request_us: now_us,
            retries: 0,
        });
        Self::request(out, peer, 0);
        None
    }

    /// MISSION_ITEM_INT: the next item of an upload. Returns the circles when the upload
    /// completes.
    pub fn on_item(
        &mut self,
        m: &MissionItemInt,
        peer: Peer,
        now_us: u64,
        out: &mut Outbox,
    ) -> Option<Circles> {
        if m.mission_type != MISSION_TYPE_FENCE {
            Self::ack(out, peer, m.mission_type, result::UNSUPPORTED);
            return None;
        }
        if self.busy_with_other(peer) {
            Self::ack(out, peer, MISSION_TYPE_FENCE, result::DENIED);
            return None;
        }
        let Some(up) = self.upload.as_mut() else {
            // No upload of this peer's in progress: the repeat of a finished upload's last
            // item (our ACK was lost) gets that ACK again, anything else an error.
            let code = match self.last_ack {
                Some((p, seq, code)) if p == peer && seq == m.seq => code,
                _ => result::ERROR,
            };
            Self::ack(out, peer, MISSION_TYPE_FENCE, code);
            return None;
        };
        if m.seq != up.next {
            // A repeat of an item already taken (our request crossed it), or one out of
            // order: ask for the one expected.
            Self::request(out, peer, up.next);
            return None;
        }
        if let Err(code) = self.check(m) {
            self.upload = None;
            self.last_ack = Some((peer, m.seq, code));
            Self::ack(out, peer, MISSION_TYPE_FENCE, code);
            return None;
        }
        let up = self.upload.as_mut()?;
        let _ = up.items.push(*m);
        up.next += 1;
        up.last_request_us = now_us;
        up.retries = 0;
        if up.next < up.count {
            Self::request(out, peer, up.next);
            return None;
        }
        let up = self.upload.take()?;
        if let Some(seq) = self.holding_vehicle(&up.items) {
            self.refused_inside = Some(seq);
            self.last_ack = Some((peer, m.seq, result::DENIED));
            Self::ack(out, peer, MISSION_TYPE_FENCE, result::DENIED);
            return None;
        }
        self.items = up.items;
        self.last_ack = Some((peer, m.seq, result::ACCEPTED));
        Self::ack(out, peer, MISSION_TYPE_FENCE, result::ACCEPTED);
        Some(self.circles())
    }

    /// The seq of the first exclusion circle of `items` the vehicle is inside, if any.
    fn holding_vehicle(&self, items: &[MissionItemInt]) -> Option<u16> {
        let p = self.vehicle_ned_m?;
        items.iter().find_map(|m| {
            let (c, r) = self.circle(m)?;
            let (dx, dy) = (p.x - c.x, p.y - c.y);
            (dx * dx + dy * dy < r * r).then_some(m.seq)
        })
    }

    /// An exclusion circle item's centre (local NED, z = 0) and radius.
    fn circle(&self, m: &MissionItemInt) -> Option<(Vector3<f32>, f32)> {
        if m.command != CMD_FENCE_CIRCLE_EXCLUSION {
            return None;
        }
        let ned = self.frame.to_ned(&GeoPoint {
            lat_deg: e7_to_deg(m.x),
            lon_deg: e7_to_deg(m.y),
            alt_m: 0.0,
        });
        Some((Vector3::new(ned[0] as f32, ned[1] as f32, 0.0), m.param1))
    }

    fn check(&self, m: &MissionItemInt) -> Result<(), u8> {
        match m.command {
            CMD_FENCE_RETURN_POINT => Ok(()),
            CMD_FENCE_CIRCLE_EXCLUSION => {
                if !matches!(
                    m.frame,
                    mav_frame::GLOBAL
                        | mav_frame::GLOBAL_RELATIVE_ALT
                        | mav_frame::GLOBAL_INT
                        | mav_frame::GLOBAL_RELATIVE_ALT_INT
                ) {
                    return Err(result::UNSUPPORTED_FRAME);
                }
                if !(m.param1 > 0.0 && m.param1 <= MAX_FENCE_RADIUS_M) {
                    return Err(result::INVALID_PARAM1);
                }
                if !(e7_to_deg(m.x).abs() < 90.0) {
                    return Err(result::INVALID_PARAM5_X);
                }
                if m.y.unsigned_abs() > 1_800_000_000 {
                    return Err(result::INVALID_PARAM6_Y);
                }
                Ok(())
            }
            _ => Err(result::UNSUPPORTED),
        }
    }

    /// The stored exclusion circles in local NED.
    pub fn circles(&self) -> Circles {
        let mut out = Circles::new();
        for c in self.items.iter().filter_map(|m| self.circle(m)) {
            let _ = out.push(c);
        }
        out
    }

    /// MISSION_CLEAR_ALL. Returns the (empty) circles when the fence was cleared.
    pub fn on_clear(&mut self, mission_type: u8, peer: Peer, out: &mut Outbox) -> Option<Circles> {
        Self::ack(out, peer, mission_type, result::ACCEPTED);
        if mission_type == MISSION_TYPE_FENCE || mission_type == mav_mission_type::ALL {
            self.items.clear();
            self.upload = None;
            return Some(Circles::new());
        }
        None
    }

    /// MISSION_REQUEST_LIST: the count of a download.
    pub fn on_request_list(&self, mission_type: u8, peer: Peer, out: &mut Outbox) {
        let count = if mission_type == MISSION_TYPE_FENCE {
            self.items.len() as u16
        } else {
            0
        };
        out.push(&MissionCount {
            count,
            target_system: peer.system_id,
            target_component: peer.component_id,
            mission_type,
        });
    }

    /// MISSION_REQUEST_INT during a download: the item.
    pub fn on_request_item(&self, m: &MissionRequestInt, peer: Peer, out: &mut Outbox) {
        match self.items.get(m.seq as usize) {
            Some(item) if m.mission_type == MISSION_TYPE_FENCE => {
                let mut it = *item;
                it.target_system = peer.system_id;
                it.target_component = peer.component_id;
                it.seq = m.seq;
                out.push(&it);
            }
            _ => Self::ack(out, peer, m.mission_type, result::INVALID_SEQUENCE),
        }
    }

    /// Re-requests a stalled upload item, or gives the upload up.
    pub fn poll(&mut self, now_us: u64, out: &mut Outbox) {
        let Some(up) = self.upload.as_mut() else {
            return;
        };
        if now_us.saturating_sub(up.last_request_us) < RETRY_US {
            return;
        }
        if up.retries >= MAX_RETRIES {
            let peer = up.peer;
            self.upload = None;
            Self::ack(out, peer, MISSION_TYPE_FENCE, result::OPERATION_CANCELLED);
            return;
        }
        up.retries += 1;
        up.last_request_us = now_us;
        let (peer, seq) = (up.peer, up.next);
        Self::request(out, peer, seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbfly_link::{Frame, FrameParser};

    const A: Peer = Peer {
        system_id: 245,
        component_id: 190,
    };
    const B: Peer = Peer {
        system_id: 255,
        component_id: 0,
    };

    fn frames(out: &mut Outbox) -> std::vec::Vec<Frame> {
        let mut v = std::vec::Vec::new();
        FrameParser::new().push(out.bytes(), |f| v.push(*f));
        out.clear();
        v
    }

    fn count(n: u16) -> MissionCount {
        MissionCount {
            count: n,
            target_system: 1,
            target_component: 1,
            mission_type: MISSION_TYPE_FENCE,
        }
    }

    fn circle(seq: u16, radius: f32) -> MissionItemInt {
        MissionItemInt {
            seq,
            command: CMD_FENCE_CIRCLE_EXCLUSION,
            frame: mav_frame::GLOBAL_INT,
            param1: radius,
            x: 473_978_000,
            y: 85_456_000,
            mission_type: MISSION_TYPE_FENCE,
            ..Default::default()
        }
    }

    fn server() -> FenceServer {
        FenceServer::new(LocalFrame::px4_sitl())
    }

    #[test]
    fn an_upload_requests_each_item_then_acks_and_other_peers_cannot_interleave() {
        let mut f = server();
        let mut out = Outbox::default();
        assert!(f.on_count(&count(2), A, 0, &mut out).is_none());
        let r = frames(&mut out)[0].decode::<MissionRequestInt>().unwrap();
        assert_eq!((r.seq, r.target_system), (0, 245));
        // Another client's item is refused (to it), and A's upload goes on.
        assert!(f.on_item(&circle(0, 9.0), B, 0, &mut out).is_none());
        let ack = frames(&mut out)[0].decode::<MissionAck>().unwrap();
        assert_eq!((ack.type_, ack.target_system), (result::DENIED, 255));
        assert!(f.on_item(&circle(0, 1.0), A, 0, &mut out).is_none());
        assert_eq!(
            frames(&mut out)[0]
                .decode::<MissionRequestInt>()
                .unwrap()
                .seq,
            1
        );
        let c = f
            .on_item(&circle(1, 2.0), A, 0, &mut out)
            .expect("complete");
        assert_eq!(c.len(), 2);
        assert_eq!((c[0].1, c[1].1), (1.0, 2.0));
        let ack = frames(&mut out)[0].decode::<MissionAck>().unwrap();
        assert_eq!(ack.type_, result::ACCEPTED);
        assert_eq!(f.items().len(), 2);
    }

    fn acks(out: &mut Outbox) -> std::vec::Vec<(u8, u8)> {
        frames(out)
            .iter()
            .filter_map(|f| f.decode::<MissionAck>())
            .map(|a| (a.type_, a.target_system))
            .collect()
    }

    #[test]
    fn misuse_of_the_upload_gets_an_answer_and_leaves_the_fence_alone() {
        let mut f = server();
        let mut out = Outbox::default();
        // No upload started: an item is an error.
        assert!(f.on_item(&circle(0, 1.0), A, 0, &mut out).is_none());
        assert_eq!(acks(&mut out), [(result::ERROR, 245)]);
        // A's upload; B's MISSION_COUNT meanwhile is refused, A's goes on.
        f.on_count(&count(2), A, 0, &mut out);
        frames(&mut out);
        assert!(f.on_count(&count(1), B, 0, &mut out).is_none());
        assert_eq!(acks(&mut out), [(result::DENIED, 255)]);
        // Out of order, then a repeat: each answered with a request for the one expected.
        for (seq, want) in [(1, 0), (0, 1), (0, 1)] {
            f.on_item(&circle(seq, 1.0), A, 0, &mut out);
            let r = frames(&mut out)[0].decode::<MissionRequestInt>().unwrap();
            assert_eq!(r.seq, want, "after item {seq}");
        }
        // A radius past the bound names param1; the fence stays empty.
        assert!(f.on_item(&circle(1, 1e30), A, 0, &mut out).is_none());
        assert_eq!(acks(&mut out), [(result::INVALID_PARAM1, 245)]);
        assert!(f.items().is_empty());
        // The refused item again: the same answer (its ACK was lost), not an error.
        f.on_item(&circle(1, 1e30), A, 0, &mut out);
        assert_eq!(acks(&mut out), [(result::INVALID_PARAM1, 245)]);
        // A longitude out of range names y (x is the latitude).
        f.on_count(&count(1), A, 0, &mut out);
        frames(&mut out);
        let mut bad = circle(0, 1.0);
        bad.y = i32::MIN;
        f.on_item(&bad, A, 0, &mut out);
        assert_eq!(acks(&mut out), [(result::INVALID_PARAM6_Y, 245)]);
        assert!(f.items().is_empty());
    }

    #[test]
    fn a_bad_item_ends_the_upload_with_an_error_and_keeps_the_old_fence() {
        let mut f = server();
        let mut out = Outbox::default();
        f.on_count(&count(1), A, 0, &mut out);
        f.on_item(&circle(0, 1.0), A, 0, &mut out);
        frames(&mut out);
        f.on_count(&count(1), A, 0, &mut out);
        frames(&mut out);
        assert!(f.on_item(&circle(0, f32::NAN), A, 0, &mut out).is_none());
        let ack = frames(&mut out)[0].decode::<MissionAck>().unwrap();
        assert_eq!(ack.type_, result::INVALID_PARAM1);
        assert_eq!(f.items().len(), 1);
        assert_eq!(f.items()[0].param1, 1.0);
    }

    #[test]
    fn a_stalled_upload_is_re_requested_then_cancelled() {
        let mut f = server();
        let mut out = Outbox::default();
        f.on_count(&count(1), A, 0, &mut out);
        frames(&mut out);
        let mut requests = 0;
        let mut cancelled = false;
        for k in 1..=10u64 {
            f.poll(k * RETRY_US, &mut out);
            for fr in frames(&mut out) {
                requests += usize::from(fr.decode::<MissionRequestInt>().is_some());
                cancelled |= fr
                    .decode::<MissionAck>()
                    .is_some_and(|a| a.type_ == result::OPERATION_CANCELLED);
            }
        }
        assert_eq!(requests, MAX_RETRIES as usize);
        assert!(cancelled);
    }

    #[test]
    fn a_download_returns_the_items_and_other_mission_types_are_empty() {
        let mut f = server();
        let mut out = Outbox::default();
        f.on_count(&count(1), A, 0, &mut out);
        f.on_item(&circle(0, 1.5), A, 0, &mut out);
        frames(&mut out);
        f.on_request_list(MISSION_TYPE_FENCE, B, &mut out);
        assert_eq!(
            frames(&mut out)[0].decode::<MissionCount>().unwrap().count,
            1
        );
        f.on_request_item(
            &MissionRequestInt {
                seq: 0,
                target_system: 1,
                target_component: 1,
                mission_type: MISSION_TYPE_FENCE,
            },
            B,
            &mut out,
        );
        let item = frames(&mut out)[0].decode::<MissionItemInt>().unwrap();
        assert_eq!((item.param1, item.target_system), (1.5, 255));
        f.on_request_list(mav_mission_type::MISSION, B, &mut out);
        assert_eq!(
            frames(&mut out)[0].decode::<MissionCount>().unwrap().count,
            0
        );
    }
}
