//! cbfly's MAVLink endpoint.
//!
//! - [`crc`], [`codec`], [`frame`]: MAVLink 2 framing with fixed buffers (no heap): a
//!   streaming parser that resynchronises after garbage and counts what it drops, and an
//!   encoder.
//! - [`consts`]: the MAVLink enums used (MAV_CMD, MAV_RESULT, frames, …), generated the same way.
//! - [`messages`]: the messages the firmware and the simulator exchange, generated from the
//!   MAVLink definitions (common and ardupilotmega dialects) by
//!   `scripts/gen-mavlink-messages.py`. Only these are decoded, which keeps flash small.
//! - [`signing`]: MAVLink 2 message signing (SHA-256, no heap, no clock): the key, signing a
//!   frame in place, and a verifier with a fixed replay table and counters.
//! - [`transport`] (feature `std`): the byte transports between the simulator and the firmware
//!   (UDP, iceoryx2 shared memory, serial), behind one small trait.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod codec;
pub mod consts;
pub mod crc;
pub mod diag;
pub mod frame;
pub mod geo;
pub mod messages;
pub mod signing;
#[cfg(feature = "std")]
pub mod transport;

pub use frame::{encode, Frame, FrameParser, Header, LinkStats, MAX_FRAME_LEN};

/// A MAVLink message with a fixed wire layout.
pub trait Message: Sized {
    /// Message id.
    const ID: u32;
    /// Name in the MAVLink definitions.
    const NAME: &'static str;
    /// The checksum seed that ties the CRC to the field layout.
    const CRC_EXTRA: u8;
    /// Full payload length, extensions included \[bytes\].
    const PAYLOAD_LEN: usize;
    /// Writes the fields in wire order.
    fn write_payload(&self, w: &mut codec::PayloadWriter<'_>);
    /// Reads the fields in wire order (missing bytes read as zero).
    fn read_payload(r: &mut codec::PayloadReader<'_>) -> Self;
}
