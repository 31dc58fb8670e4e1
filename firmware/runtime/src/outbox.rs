//! Outgoing frames for one link, encoded into a fixed byte buffer as they are produced and
//! sent in one write at the end of the tick (or of a burst of replies). All frames come from
//! the autopilot's system id 1, component 1 (MAV_COMP_ID_AUTOPILOT1), with a sequence number
//! per link.

use cbfly_link::{encode, Header, Message, MAX_FRAME_LEN};
use heapless::Vec;

/// The firmware's MAVLink system id.
pub const SYSTEM_ID: u8 = 1;
/// The firmware's component id (MAV_COMP_ID_AUTOPILOT1).
pub const COMPONENT_ID: u8 = 1;

/// Room for one tick's traffic, or a full parameter list.
pub const OUTBOX_BYTES: usize = 8192;

/// A link's pending frames.
#[derive(Debug, Clone, Default)]
pub struct Outbox {
    buf: Vec<u8, OUTBOX_BYTES>,
    sequence: u8,
    dropped: u32,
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
        let n = encode(header, msg, &mut frame);
        if self.buf.extend_from_slice(&frame[..n]).is_ok() {
            self.sequence = self.sequence.wrapping_add(1);
        } else {
            self.dropped = self.dropped.saturating_add(1);
        }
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
            // Every queued frame is an unsigned MAVLink 2 frame: 10 header bytes, the payload
            // (its length in byte 1), 2 checksum bytes.
            let mut end = 0;
            while end < rest.len() {
                let len = 12 + rest[end + 1] as usize;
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
    use cbfly_link::messages::ParamValue;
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
}
