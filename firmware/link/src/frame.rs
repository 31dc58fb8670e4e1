//! MAVLink frames on the wire: the encoder (MAVLink 2) and a streaming parser (MAVLink 2 and 1)
//! with a fixed buffer.
//!
//! The parser scans for a start byte, waits until the frame the header announces is complete,
//! and checks its CRC with the message's CRC_EXTRA. Whatever it cannot accept it drops and
//! counts in [`LinkStats`]: bytes between frames, frames with a bad checksum, frames of a
//! message this crate does not know (their checksum cannot be checked, so the scan resumes one
//! byte on), headers with unknown
//! incompatibility flags, and frames cut short. After a bad checksum it resumes one byte after
//! the false start byte, so a corrupt frame costs only itself. A datagram transport carries
//! whole frames, so [`FrameParser::end_of_datagram`] drops an incomplete tail at once instead
//! of letting it swallow the next datagram's frames; a byte stream calls
//! [`FrameParser::flush_stale`] when the line has been idle.
//!
//! A [`Frame`] keeps what checking a MAVLink 2 signature needs (the flags, the CRC and the
//! 13-byte trailer); [`crate::signing`] checks it.

use crate::codec::{PayloadReader, PayloadWriter, MAX_PAYLOAD_LEN};
use crate::crc::Crc16;
use crate::messages::crc_extra;
use crate::Message;

/// MAVLink 2 start byte.
pub const STX_V2: u8 = 0xFD;
/// MAVLink 1 start byte.
pub const STX_V1: u8 = 0xFE;
/// MAVLink 2 header length after the start byte... including it: STX, len, incompat, compat,
/// seq, sysid, compid, msgid (3 bytes).
pub const HEADER_LEN_V2: usize = 10;
/// MAVLink 1 header length (STX, len, seq, sysid, compid, msgid).
pub const HEADER_LEN_V1: usize = 6;
/// Signature trailer of a signed MAVLink 2 frame.
pub const SIGNATURE_LEN: usize = 13;
/// The longest frame: header, 255-byte payload, CRC, signature.
pub const MAX_FRAME_LEN: usize = HEADER_LEN_V2 + MAX_PAYLOAD_LEN + 2 + SIGNATURE_LEN;
/// `incompat_flags` bit: the frame is signed.
pub const INCOMPAT_SIGNED: u8 = 0x01;

/// Who sends a frame, and its sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Header {
    /// System id.
    pub system_id: u8,
    /// Component id.
    pub component_id: u8,
    /// Sequence number (wraps).
    pub sequence: u8,
}

/// One received frame whose checksum passed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// 1 or 2.
    pub version: u8,
    /// Sender and sequence.
    pub header: Header,
    /// Message id.
    pub message_id: u32,
    /// Whether it carried a signature (not verified here; see [`crate::signing::Verifier`]).
    pub signed: bool,
    /// The header's `incompat_flags` (0 for MAVLink 1).
    pub incompat_flags: u8,
    /// The header's `compat_flags` (0 for MAVLink 1).
    pub compat_flags: u8,
    len: u8,
    crc: [u8; 2],
    /// The signature trailer as received (zeros when unsigned).
    trailer: [u8; SIGNATURE_LEN],
    payload: [u8; MAX_PAYLOAD_LEN],
}

impl Frame {
    /// The payload as sent (possibly truncated).
    pub fn payload(&self) -> &[u8] {
        &self.payload[..self.len as usize]
    }

    /// The MAVLink 2 header as it arrived (STX through the 3 message-id bytes), which the
    /// signature covers.
    pub fn header_bytes(&self) -> [u8; HEADER_LEN_V2] {
        let id = self.message_id.to_le_bytes();
        [
            STX_V2,
            self.len,
            self.incompat_flags,
            self.compat_flags,
            self.header.sequence,
            self.header.system_id,
            self.header.component_id,
            id[0],
            id[1],
            id[2],
        ]
    }

    /// The CRC as received (little-endian), which the signature covers.
    pub fn crc_bytes(&self) -> [u8; 2] {
        self.crc
    }

    /// The signature trailer of a signed MAVLink 2 frame.
    pub fn trailer(&self) -> Option<crate::signing::Trailer> {
        self.signed
            .then(|| crate::signing::Trailer::from_bytes(&self.trailer))
    }

    /// The frame's bytes as a MAVLink 2 frame (unsigned), e.g. for a telemetry log; returns
    /// the length. A MAVLink 2 frame re-encodes to exactly the bytes it arrived as.
    pub fn to_bytes(&self, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
        let len = self.len as usize;
        let extra = crc_extra(self.message_id).unwrap_or(0);
        out[0] = STX_V2;
        out[1] = self.len;
        out[2] = 0;
        out[3] = self.compat_flags;
        out[4] = self.header.sequence;
        out[5] = self.header.system_id;
        out[6] = self.header.component_id;
        out[7..10].copy_from_slice(&self.message_id.to_le_bytes()[..3]);
        out[HEADER_LEN_V2..HEADER_LEN_V2 + len].copy_from_slice(self.payload());
        let crc = Crc16::new()
            .add_all(&out[1..HEADER_LEN_V2 + len])
            .add(extra)
            .value();
        out[HEADER_LEN_V2 + len..HEADER_LEN_V2 + len + 2].copy_from_slice(&crc.to_le_bytes());
        HEADER_LEN_V2 + len + 2
    }

    /// The message, if this frame carries an `M`.
    pub fn decode<M: Message>(&self) -> Option<M> {
        (self.message_id == M::ID).then(|| M::read_payload(&mut PayloadReader::new(self.payload())))
    }
}

/// Encodes `msg` as a MAVLink 2 frame into `out`; returns the frame's length.
pub fn encode<M: Message>(header: Header, msg: &M, out: &mut [u8; MAX_FRAME_LEN]) -> usize {
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let mut w = PayloadWriter::new(&mut payload);
    msg.write_payload(&mut w);
    let len = w.truncated_len();
    out[0] = STX_V2;
    out[1] = len as u8;
    out[2] = 0;
    out[3] = 0;
    out[4] = header.sequence;
    out[5] = header.system_id;
    out[6] = header.component_id;
    out[7..10].copy_from_slice(&M::ID.to_le_bytes()[..3]);
    out[HEADER_LEN_V2..HEADER_LEN_V2 + len].copy_from_slice(&payload[..len]);
    let crc = Crc16::new()
        .add_all(&out[1..HEADER_LEN_V2 + len])
        .add(M::CRC_EXTRA)
        .value();
    out[HEADER_LEN_V2 + len..HEADER_LEN_V2 + len + 2].copy_from_slice(&crc.to_le_bytes());
    HEADER_LEN_V2 + len + 2
}

/// What the parser dropped, by cause. All counters saturate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Frames accepted.
    pub frames: u32,
    /// Bytes skipped while looking for a start byte.
    pub garbage_bytes: u32,
    /// Frames with a wrong checksum.
    pub crc_errors: u32,
    /// Frames of a message id this crate does not know.
    pub unknown_messages: u32,
    /// Frames with incompatibility flags this crate does not understand.
    pub bad_headers: u32,
    /// Incomplete frames dropped at the end of a datagram or after an idle line.
    pub truncated: u32,
}

impl LinkStats {
    /// Everything dropped as an error: checksum, unknown message, bad header, truncated, and
    /// runs of garbage counted by bytes. This is `link_errors` in the run summary.
    pub fn errors(&self) -> u32 {
        self.crc_errors
            .saturating_add(self.unknown_messages)
            .saturating_add(self.bad_headers)
            .saturating_add(self.truncated)
            .saturating_add(self.garbage_bytes)
    }
}

/// How large the parser's buffer is: two longest frames.
pub const PARSER_BUFFER_LEN: usize = 2 * MAX_FRAME_LEN;

/// A streaming MAVLink parser over a fixed buffer.
#[derive(Debug, Clone)]
pub struct FrameParser {
    buf: [u8; PARSER_BUFFER_LEN],
    /// The pending bytes are `buf[start..end]`.
    start: usize,
    end: usize,
    stats: LinkStats,
}

impl Default for FrameParser {
    fn default() -> Self {
        Self::new()
    }
}

#[allow(clippy::large_enum_variant)] // lives on the stack for one scan step
enum Scan {
    /// A frame at the start of the buffer, this long.
    Frame(Frame, usize),
    /// Drop this many bytes (counted already).
    Skip(usize),
    /// The buffer holds the start of a frame; more bytes are needed.
    NeedMore,
    /// Nothing buffered.
    Empty,
}

impl FrameParser {
    /// An empty parser.
    pub const fn new() -> Self {
        Self {
            buf: [0; PARSER_BUFFER_LEN],
            start: 0,
            end: 0,
            stats: LinkStats {
                frames: 0,
                garbage_bytes: 0,
                crc_errors: 0,
                unknown_messages: 0,
                bad_headers: 0,
                truncated: 0,
            },
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// Bytes waiting for the rest of their frame.
    pub fn pending(&self) -> usize {
        self.end - self.start
    }

    /// Feeds `bytes` and calls `on_frame` for every complete frame, in order.
    ///
    /// Frames are parsed straight from `bytes` while nothing is pending (a datagram, or a
    /// stream between frames): no copy. Only the start of a frame that `bytes` cuts off is
    /// kept in the parser's buffer, to be completed by the next push; consuming from the
    /// buffer moves an offset, so a push costs time linear in its length.
    pub fn push(&mut self, mut bytes: &[u8], mut on_frame: impl FnMut(&Frame)) {
        while !bytes.is_empty() {
            if self.pending() == 0 {
                self.start = 0;
                self.end = 0;
                bytes = self.parse_direct(bytes, &mut on_frame);
                continue;
            }
            if self.start > 0 {
                self.buf.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            let n = (PARSER_BUFFER_LEN - self.end).min(bytes.len());
            self.buf[self.end..self.end + n].copy_from_slice(&bytes[..n]);
            self.end += n;
            bytes = &bytes[n..];
            self.drain(&mut on_frame);
        }
    }

    /// Parses frames from `bytes` itself until they end, or until a frame is cut off, whose
    /// start is then buffered. Returns what is left to push (empty unless the buffer filled).
    fn parse_direct<'a>(
        &mut self,
        mut bytes: &'a [u8],
        on_frame: &mut impl FnMut(&Frame),
    ) -> &'a [u8] {
        loop {
            match scan(bytes, &mut self.stats) {
                Scan::Frame(frame, used) => {
                    self.stats.frames = self.stats.frames.saturating_add(1);
                    bytes = &bytes[used..];
                    on_frame(&frame);
                }
                Scan::Skip(n) => bytes = &bytes[n.min(bytes.len())..],
                Scan::Empty => return bytes,
                Scan::NeedMore => {
                    let n = PARSER_BUFFER_LEN.min(bytes.len());
                    self.buf[..n].copy_from_slice(&bytes[..n]);
                    self.start = 0;
                    self.end = n;
                    return &bytes[n..];
                }
            }
        }
    }

    /// The datagram that the last [`FrameParser::push`] fed has ended: an incomplete frame
    /// left over is dropped (counted as truncated) and the bytes after its start byte are
    /// scanned again.
    pub fn end_of_datagram(&mut self, mut on_frame: impl FnMut(&Frame)) {
        while self.pending() > 0 {
            self.stats.truncated = self.stats.truncated.saturating_add(1);
            self.consume(1);
            self.drain(&mut on_frame);
        }
    }

    /// A byte stream has been idle: treat what is pending as truncated (as
    /// [`FrameParser::end_of_datagram`]).
    pub fn flush_stale(&mut self, on_frame: impl FnMut(&Frame)) {
        self.end_of_datagram(on_frame)
    }

    fn drain(&mut self, on_frame: &mut impl FnMut(&Frame)) {
        loop {
            match scan(&self.buf[self.start..self.end], &mut self.stats) {
                Scan::Frame(frame, used) => {
                    self.stats.frames = self.stats.frames.saturating_add(1);
                    self.consume(used);
                    on_frame(&frame);
                }
                Scan::Skip(n) => self.consume(n),
                Scan::NeedMore | Scan::Empty => return,
            }
        }
    }

    fn consume(&mut self, n: usize) {
        self.start += n.min(self.pending());
    }
}

/// One step over `b`: a whole frame at its start, bytes to skip (counted in `stats`), or a
/// frame that needs more bytes.
fn scan(b: &[u8], stats: &mut LinkStats) -> Scan {
    if b.is_empty() {
        return Scan::Empty;
    }
    if b[0] != STX_V2 && b[0] != STX_V1 {
        let skip = b
            .iter()
            .position(|&x| x == STX_V2 || x == STX_V1)
            .unwrap_or(b.len());
        stats.garbage_bytes = stats.garbage_bytes.saturating_add(skip as u32);
        return Scan::Skip(skip);
    }
    let v2 = b[0] == STX_V2;
    let header_len = if v2 { HEADER_LEN_V2 } else { HEADER_LEN_V1 };
    if b.len() < header_len {
        return Scan::NeedMore;
    }
    let payload_len = b[1] as usize;
    let (incompat, compat, seq, sys, comp, msgid) = if v2 {
        (
            b[2],
            b[3],
            b[4],
            b[5],
            b[6],
            u32::from_le_bytes([b[7], b[8], b[9], 0]),
        )
    } else {
        (0, 0, b[2], b[3], b[4], b[5] as u32)
    };
    if incompat & !INCOMPAT_SIGNED != 0 {
        stats.bad_headers = stats.bad_headers.saturating_add(1);
        return Scan::Skip(1);
    }
    let signed = incompat & INCOMPAT_SIGNED != 0;
    let total = header_len + payload_len + 2 + if signed { SIGNATURE_LEN } else { 0 };
    if b.len() < total {
        return Scan::NeedMore;
    }
    let Some(extra) = crc_extra(msgid) else {
        // Its checksum cannot be checked, so its length cannot be trusted either: resume
        // one byte on rather than skip what may be good frames behind a false start.
        stats.unknown_messages = stats.unknown_messages.saturating_add(1);
        return Scan::Skip(1);
    };
    let crc_at = header_len + payload_len;
    let want = Crc16::new().add_all(&b[1..crc_at]).add(extra).value();
    let got = u16::from_le_bytes([b[crc_at], b[crc_at + 1]]);
    if want != got {
        stats.crc_errors = stats.crc_errors.saturating_add(1);
        return Scan::Skip(1);
    }
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    payload[..payload_len].copy_from_slice(&b[header_len..crc_at]);
    let mut trailer = [0u8; SIGNATURE_LEN];
    if signed {
        trailer.copy_from_slice(&b[crc_at + 2..total]);
    }
    Scan::Frame(
        Frame {
            version: if v2 { 2 } else { 1 },
            header: Header {
                system_id: sys,
                component_id: comp,
                sequence: seq,
            },
            message_id: msgid,
            signed,
            incompat_flags: incompat,
            compat_flags: compat,
            len: payload_len as u8,
            crc: [b[crc_at], b[crc_at + 1]],
            trailer,
            payload,
        },
        total,
    )
}
