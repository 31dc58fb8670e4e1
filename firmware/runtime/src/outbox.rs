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
