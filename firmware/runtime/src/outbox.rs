//! Outgoing frames for one link, encoded into a fixed byte buffer as they are produced and
//! sent in one write at the end of the tick (or of a burst of replies). All frames come from
//! the autopilot's system id 1, component 1 (MAV_COMP_ID_AUTOPILOT1), with a sequence number
//! per link.
//!
//! With a signing key ([`Outbox::set_key`]) every frame is signed as it is queued (MAVLink 2
//! signing, [`cbfly_link::signing`]) with the outbox's link id and a timestamp that never goes
//! back: the later of the clock the owner last gave ([`Outbox::set_clock`]) and the previous
//! frame's timestamp + 1. The outbox reads no clock itself.

use cbfly_link::frame::{HEADER_LEN_V2, INCOMPAT_SIGNED, SIGNATURE_LEN};
use cbfly_link::signing::{sign_in_place, SecretKey};
use cbfly_link::{encode, Header, Message, MAX_FRAME_LEN};
use heapless::Vec;

/// The firmware's MAVLink system id.
pub const SYSTEM_ID: u8 = 1;
/// The firmware's component id (MAV_COMP_ID_AUTOPILOT1).
pub const COMPONENT_ID: u8 = 1;

/// Room for one tick's traffic and a burst of replies. On the host 8 KiB, which holds a
/// whole datagram's worth of answers; on a microcontroller (`target_os = "none"`), where RAM
/// is the scarce part and every link has its own outbox, 2 KiB. A parameter list never
/// needs more than half of it: it is sent as room frees up
/// ([`crate::param_protocol`]).
#[cfg(not(target_os = "none"))]
pub const OUTBOX_BYTES: usize = 8192;
/// Room for one tick's traffic and a burst of replies (see the host's value).
#[cfg(target_os = "none")]
pub const OUTBOX_BYTES: usize = 2048;

/// A link's pending frames.
#[derive(Debug, Clone, Default)]
pub struct Outbox {
    buf: Vec<u8, OUTBOX_BYTES>,
    sequence: u8,
    dropped: u32,
    key: Option<SecretKey>,
    link_id: u8,
    /// The clock as a signing timestamp (10 µs since 2015-01-01 UTC).
    clock: u64,
    /// The last signed frame's timestamp.
    last_timestamp: u64,
}

impl Outbox {
    /// Encodes `msg` and queues it; drops it (counted) when the buffer is full.
    pub fn push<M: Message>(&mut self, msg: &M) {
        let mut frame = [0u8; MAX_FRAME_LEN];
        let header = Header {
            system_id: SYSTEM_ID,
            component_id: COMPONENT_ID,
            sequence: self.sequence,
        };
        let mut n = encode(header, msg, &mut frame);
        if let Some(key) = &self.key {
            let timestamp = self.clock.max(self.last_timestamp.saturating_add(1));
            match sign_in_place(&mut frame, n, key, self.link_id, timestamp) {
                Some(signed) => {
                    n = signed;
                    self.last_timestamp = timestamp;
                }
                // Every message this crate encodes is known, so this does not happen; an
                // unsigned frame is never sent in its place.
                None => {
                    self.dropped = self.dropped.saturating_add(1);
                    return;
                }
            }
        }
        if self.buf.extend_from_slice(&frame[..n]).is_ok() {
            self.sequence = self.sequence.wrapping_add(1);
        } else {
            self.dropped = self.dropped.saturating_add(1);
        }
    }

    /// Signs every frame queued from now on with `key` (none: unsigned) on link `link_id`.
    pub fn set_key(&mut self, key: Option<SecretKey>, link_id: u8) {
        self.key = key;
        self.link_id = link_id;
    }

    /// The signing key, if frames are signed.
    pub fn key(&self) -> Option<&SecretKey> {
        self.key.as_ref()
    }

    /// The clock, as a signing timestamp (10 µs units since 2015-01-01 UTC), for the frames
    /// queued from now on; a clock behind the last timestamp used is ignored.
    pub fn set_clock(&mut self, timestamp: u64) {
        self.clock = timestamp;
    }

    /// The timestamp of the last frame signed (0: none yet).
    pub fn last_timestamp(&self) -> u64 {
        self.last_timestamp
    }

    /// The queued bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }

    /// The queued bytes in pieces of at most `max` bytes that end on frame boundaries, so a
    /// transport that limits one write (one datagram, one shared-memory sample) never cuts a
    /// frame in two. (`max` ≥ one frame, [`MAX_FRAME_LEN`].)
    pub fn chunks(&self, max: usize) -> impl Iterator<Item = &[u8]> {
        let max = max.max(MAX_FRAME_LEN);
        let mut rest: &[u8] = &self.buf;
        core::iter::from_fn(move || {
            if rest.is_empty() {
                return None;
            }
            // Every queued frame is a MAVLink 2 frame: 10 header bytes, the payload (its
            // length in byte 1), 2 checksum bytes, and the 13-byte signature when signed.
            let mut end = 0;
            while end < rest.len() {
                let signed = rest[end + 2] & INCOMPAT_SIGNED != 0;
                let len = HEADER_LEN_V2
                    + rest[end + 1] as usize
                    + 2
                    + if signed { SIGNATURE_LEN } else { 0 };
                if end + len > max {
                    break;
                }
                end += len;
            }
            let (chunk, tail) = rest.split_at(end);
            rest = tail;
            Some(chunk)
        })
    }

    /// Empties the queue (after sending).
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Removes the first `n` queued bytes (sent), keeping the rest in order: for a link that
    /// takes only part of the queue at once (a UART's transmit buffer).
    pub fn consume(&mut self, n: usize) {
        let n = n.min(self.buf.len());
        let len = self.buf.len();
        self.buf.copy_within(n..len, 0);
        self.buf.truncate(len - n);
    }

    /// The number of bytes queued.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Frames dropped because the buffer was full.
    pub fn dropped(&self) -> u32 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consuming_part_of_the_queue_keeps_the_rest_in_order() {
        let mut out = Outbox::default();
        for i in 0..3u16 {
            out.push(&ParamValue {
                param_index: i,
                ..ParamValue::default()
            });
        }
        let all = out.bytes().to_vec();
        out.consume(5);
        assert_eq!(out.bytes(), &all[5..]);
        out.consume(all.len());
        assert!(out.is_empty());
    }
    use cbfly_link::messages::ParamValue;
    use cbfly_link::signing::{Accepted, Verifier};
    use cbfly_link::FrameParser;

    #[test]
    fn chunks_end_on_frame_boundaries_and_lose_nothing() {
        let mut out = Outbox::default();
        for i in 0..100u16 {
            out.push(&ParamValue {
                param_value: f32::from(i),
                param_count: 100,
                param_index: i,
                param_id: *b"SOME_PARAMETER_X",
                param_type: 9,
            });
        }
        assert!(out.bytes().len() > 2048);
        let mut parser = FrameParser::new();
        let mut got = 0u16;
        for chunk in out.chunks(2048) {
            assert!(chunk.len() <= 2048);
            parser.push(chunk, |f| {
                assert_eq!(f.decode::<ParamValue>().unwrap().param_index, got);
                got += 1;
            });
            // Each chunk holds whole frames: nothing is left over at its end.
            assert_eq!(parser.pending(), 0);
        }
        assert_eq!(got, 100);
        assert_eq!(parser.stats().errors(), 0);
    }

    fn param(i: u16) -> ParamValue {
        ParamValue {
            param_value: f32::from(i),
            param_count: 100,
            param_index: i,
            param_id: *b"SOME_PARAMETER_X",
            param_type: 9,
        }
    }

    #[test]
    fn signed_frames_verify_chunk_on_boundaries_and_never_go_back_in_time() {
        let key = SecretKey::new([7; 32]);
        let mut out = Outbox::default();
        out.set_key(Some(key), 3);
        out.set_clock(5_000);
        for i in 0..50 {
            out.push(&param(i));
        }
        // The clock goes back: the timestamps go on increasing.
        out.set_clock(10);
        for i in 50..100 {
            out.push(&param(i));
        }
        assert_eq!(out.last_timestamp(), 5_099);
        let mut parser = FrameParser::new();
        let mut verifier = Verifier::new();
        let mut got = 0u16;
        let mut last = 0;
        for chunk in out.chunks(2048) {
            assert!(chunk.len() <= 2048);
            parser.push(chunk, |f| {
                assert_eq!(f.decode::<ParamValue>().unwrap().param_index, got);
                assert_eq!(verifier.check(&key, f), Ok(Accepted::Signed));
                let t = f.trailer().unwrap();
                assert_eq!(t.link_id, 3);
                assert!(t.timestamp > last);
                last = t.timestamp;
                got += 1;
            });
            // Each chunk holds whole frames: nothing is left over at its end.
            assert_eq!(parser.pending(), 0);
        }
        assert_eq!(got, 100);
        assert_eq!(parser.stats().errors(), 0);
        assert_eq!(verifier.stats().accepted_signed, 100);
    }

    #[test]
    fn without_a_key_frames_go_unsigned() {
        let mut out = Outbox::default();
        out.set_key(Some(SecretKey::new([7; 32])), 3);
        out.set_key(None, 3);
        out.push(&param(1));
        let mut parser = FrameParser::new();
        let mut signed = None;
        parser.push(out.bytes(), |f| signed = Some(f.signed));
        assert_eq!(signed, Some(false));
        assert_eq!(out.bytes().len(), 12 + 25);
    }
}
