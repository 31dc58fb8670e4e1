//! MAVLink 2 message signing (the MAVLink specification's "Message signing" chapter), without
//! heap or clock: the caller passes the time in.
//!
//! A signed frame has bit 0x01 of `incompat_flags` set and a 13-byte trailer after the CRC:
//! `link_id` (u8), `timestamp` (u48 little-endian, units of 10 µs since 2015-01-01 00:00:00
//! UTC) and `signature`, the first 6 bytes of SHA-256(secret key ‖ header (10 bytes, STX
//! included) ‖ payload ‖ CRC ‖ link_id ‖ timestamp). SHA-256 is RustCrypto's `sha2`.
//!
//! - [`SecretKey`]: the 32-byte key, parsed from 64 hexadecimal characters.
//! - [`signature`], [`sign_in_place`]: computing a signature and signing an encoded frame.
//! - [`Verifier`]: checks received frames against a key, with replay protection per stream
//!   (link id, system id, component id) in a fixed table of [`MAX_STREAMS`]: a known stream's
//!   timestamp must increase, and a new stream whose timestamp is more than one minute older
//!   than the verifier's own timestamp is refused. Unsigned frames pass only for the message
//!   ids in [`UNSIGNED_ALLOWED`]. Every outcome is counted in [`SigningStats`].

use sha2::{Digest, Sha256};

use crate::crc::Crc16;
use crate::frame::{Frame, HEADER_LEN_V2, INCOMPAT_SIGNED, MAX_FRAME_LEN, SIGNATURE_LEN, STX_V2};
use crate::messages::crc_extra;

/// Length of the secret key \[bytes\].
pub const KEY_LEN: usize = 32;
/// Length of the signature value in the trailer \[bytes\].
pub const SIGNATURE_VALUE_LEN: usize = 6;
/// The signing epoch, 2015-01-01 00:00:00 UTC, as Unix time \[s\].
pub const EPOCH_UNIX_S: u64 = 1_420_070_400;
/// How much older than the verifier's timestamp a new stream may start: one minute, in the
/// timestamp's units of 10 µs.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;
/// Streams (link id, system id, component id) the replay table holds.
pub const MAX_STREAMS: usize = 16;
/// Message ids accepted unsigned while signing is required: RADIO_STATUS (109), ADSB_VEHICLE
/// (246) and COLLISION (247), the list PX4 accepts (ArduPilot accepts RADIO_STATUS): they come
/// from radios and traffic receivers that cannot sign.
pub const UNSIGNED_ALLOWED: [u32; 3] = [109, 246, 247];

/// Whether message `id` is accepted unsigned when signing is required.
pub fn unsigned_allowed(id: u32) -> bool {
    UNSIGNED_ALLOWED.contains(&id)
}

/// A signing timestamp (10 µs units since 2015-01-01 UTC) from Unix time \[µs\]; 0 before the
/// epoch.
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(EPOCH_UNIX_S * 1_000_000) / 10
}

/// The 32-byte secret key. Its `Debug` does not print the key.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct SecretKey([u8; KEY_LEN]);

impl core::fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("SecretKey(..)")
    }
}

/// Why a key text was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyError {
    /// Not 64 characters once surrounding whitespace is trimmed (the count found).
    Length(usize),
    /// The character at this offset (into the trimmed text) is not a hexadecimal digit.
    NotHex {
        /// Offset into the trimmed text.
        at: usize,
        /// The byte found there.
        byte: u8,
    },
}

impl core::fmt::Display for KeyError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::Length(n) => write!(
                f,
                "holds {n} characters, expected 64 hexadecimal characters (a 32-byte key)"
            ),
            Self::NotHex { at, byte } => write!(
                f,
                "character {at} ({:?}) is not a hexadecimal digit",
                char::from(byte)
            ),
        }
    }
}

impl SecretKey {
    /// The key `bytes`.
    pub const fn new(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// The key's bytes.
    pub fn bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// Whether every byte is zero (SETUP_SIGNING's "signing off").
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&b| b == 0)
    }

    /// Parses 64 hexadecimal characters (either case), surrounding whitespace allowed.
    pub fn from_hex(text: &[u8]) -> Result<Self, KeyError> {
        let text = text.trim_ascii();
        if text.len() != 2 * KEY_LEN {
            return Err(KeyError::Length(text.len()));
        }
        let digit = |at: usize| {
            let byte = text[at];
            match byte {
                b'0'..=b'9' => Ok(byte - b'0'),
                b'a'..=b'f' => Ok(byte - b'a' + 10),
                b'A'..=b'F' => Ok(byte - b'A' + 10),
                _ => Err(KeyError::NotHex { at, byte }),
            }
        };
        let mut key = [0u8; KEY_LEN];
        for (i, k) in key.iter_mut().enumerate() {
            *k = (digit(2 * i)? << 4) | digit(2 * i + 1)?;
        }
        Ok(Self(key))
    }
}

/// The signature trailer of a received frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trailer {
    /// The sender's link id.
    pub link_id: u8,
    /// 10 µs units since 2015-01-01 UTC (48 bits).
    pub timestamp: u64,
    /// The first 6 bytes of the SHA-256.
    pub value: [u8; SIGNATURE_VALUE_LEN],
}

impl Trailer {
    /// Reads the 13 trailer bytes.
    pub fn from_bytes(b: &[u8; SIGNATURE_LEN]) -> Self {
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&b[1..7]);
        let mut value = [0u8; SIGNATURE_VALUE_LEN];
        value.copy_from_slice(&b[7..13]);
        Self {
            link_id: b[0],
            timestamp: u64::from_le_bytes(ts),
            value,
        }
    }
}

/// The signature of a frame: the first 6 bytes of SHA-256(key ‖ `header` ‖ `payload` ‖ `crc`
/// ‖ `link_id` ‖ `timestamp` (low 48 bits, little-endian)).
pub fn signature(
    key: &SecretKey,
    header: &[u8; HEADER_LEN_V2],
    payload: &[u8],
    crc: [u8; 2],
    link_id: u8,
    timestamp: u64,
) -> [u8; SIGNATURE_VALUE_LEN] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(header);
    h.update(payload);
    h.update(crc);
    h.update([link_id]);
    h.update(&timestamp.to_le_bytes()[..6]);
    let digest = h.finalize();
    let mut out = [0u8; SIGNATURE_VALUE_LEN];
    out.copy_from_slice(&digest[..SIGNATURE_VALUE_LEN]);
    out
}

/// Signs the unsigned MAVLink 2 frame `frame[..len]` in place: sets the signed flag, recomputes
/// the CRC (it covers the flags), and appends the trailer. Returns the signed length (`len` +
/// 13), or `None` (frame untouched) when it is not an unsigned MAVLink 2 frame of a known
/// message that fits.
pub fn sign_in_place(
    frame: &mut [u8; MAX_FRAME_LEN],
    len: usize,
    key: &SecretKey,
    link_id: u8,
    timestamp: u64,
) -> Option<usize> {
    if len < HEADER_LEN_V2 + 2 || frame[0] != STX_V2 || frame[2] & INCOMPAT_SIGNED != 0 {
        return None;
    }
    let crc_at = HEADER_LEN_V2 + frame[1] as usize;
    if crc_at + 2 != len || len + SIGNATURE_LEN > MAX_FRAME_LEN {
        return None;
    }
    let extra = crc_extra(u32::from_le_bytes([frame[7], frame[8], frame[9], 0]))?;
    frame[2] |= INCOMPAT_SIGNED;
    let crc = Crc16::new()
        .add_all(&frame[1..crc_at])
        .add(extra)
        .value()
        .to_le_bytes();
    frame[crc_at..crc_at + 2].copy_from_slice(&crc);
    let mut header = [0u8; HEADER_LEN_V2];
    header.copy_from_slice(&frame[..HEADER_LEN_V2]);
    let value = signature(
        key,
        &header,
        &frame[HEADER_LEN_V2..crc_at],
        crc,
        link_id,
        timestamp,
    );
    let t = len;
    frame[t] = link_id;
    frame[t + 1..t + 7].copy_from_slice(&timestamp.to_le_bytes()[..6]);
    frame[t + 7..t + 13].copy_from_slice(&value);
    Some(len + SIGNATURE_LEN)
}

/// Counters of the verifier's outcomes. All saturate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SigningStats {
    /// Signed frames whose signature verified and whose timestamp was new.
    pub accepted_signed: u32,
    /// Unsigned frames accepted because their message is in [`UNSIGNED_ALLOWED`].
    pub accepted_unsigned: u32,
    /// Unsigned frames (MAVLink 1 included) refused.
    pub unsigned_refused: u32,
    /// Signed frames whose signature did not verify with the key (wrong key, altered frame).
    pub bad_signature: u32,
    /// Signed frames of a known stream whose timestamp did not increase (a replay, or a
    /// sender's clock that went back).
    pub replayed: u32,
    /// Signed frames opening a new stream with a timestamp more than a minute older than the
    /// verifier's.
    pub stale_stream: u32,
    /// Signed frames of a new stream refused because the replay table was full.
    pub table_full: u32,
}

impl SigningStats {
    /// Every refused frame.
    pub fn refused(&self) -> u32 {
        self.unsigned_refused
            .saturating_add(self.bad_signature)
            .saturating_add(self.replayed)
            .saturating_add(self.stale_stream)
            .saturating_add(self.table_full)
    }
}

/// How a frame passed the verifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// Signed with the key, with a new timestamp.
    Signed,
    /// Unsigned, of a message in [`UNSIGNED_ALLOWED`].
    UnsignedAllowed,
}

/// Why the verifier refused a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Unsigned, and its message is not accepted unsigned.
    Unsigned,
    /// The signature does not verify with the key.
    BadSignature,
    /// A known stream's timestamp did not increase.
    Replayed,
    /// A new stream more than a minute older than the verifier's timestamp.
    StaleStream,
    /// A new stream, and the replay table is full.
    TableFull,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Stream {
    link_id: u8,
    system_id: u8,
    component_id: u8,
    timestamp: u64,
}

/// Checks received frames against a key (see the module header). One verifier serves every
/// link that shares a key, so a frame captured on one link and replayed on another is refused.
#[derive(Debug, Clone, Default)]
pub struct Verifier {
    streams: heapless::Vec<Stream, MAX_STREAMS>,
    timestamp: u64,
    stats: SigningStats,
}

impl Verifier {
    /// An empty verifier at timestamp 0.
    pub const fn new() -> Self {
        Self {
            streams: heapless::Vec::new(),
            timestamp: 0,
            stats: SigningStats {
                accepted_signed: 0,
                accepted_unsigned: 0,
                unsigned_refused: 0,
                bad_signature: 0,
                replayed: 0,
                stale_stream: 0,
                table_full: 0,
            },
        }
    }

    /// Moves the verifier's timestamp up to `timestamp` (the local clock as a signing
    /// timestamp); it never goes back.
    pub fn observe_time(&mut self, timestamp: u64) {
        self.timestamp = self.timestamp.max(timestamp);
    }

    /// The verifier's timestamp: the latest of the clock it was given and the accepted frames'.
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// The counters so far.
    pub fn stats(&self) -> SigningStats {
        self.stats
    }

    /// Streams in the replay table.
    pub fn streams(&self) -> usize {
        self.streams.len()
    }

    /// Checks `frame` against `key` and counts the outcome. A signed frame that verifies
    /// updates its stream's timestamp (opening the stream if new) and the verifier's.
    pub fn check(&mut self, key: &SecretKey, frame: &Frame) -> Result<Accepted, Refused> {
        let r = self.check_uncounted(key, frame);
        let s = &mut self.stats;
        let c = match r {
            Ok(Accepted::Signed) => &mut s.accepted_signed,
            Ok(Accepted::UnsignedAllowed) => &mut s.accepted_unsigned,
            Err(Refused::Unsigned) => &mut s.unsigned_refused,
            Err(Refused::BadSignature) => &mut s.bad_signature,
            Err(Refused::Replayed) => &mut s.replayed,
            Err(Refused::StaleStream) => &mut s.stale_stream,
            Err(Refused::TableFull) => &mut s.table_full,
        };
        *c = c.saturating_add(1);
        r
    }

    fn check_uncounted(&mut self, key: &SecretKey, frame: &Frame) -> Result<Accepted, Refused> {
        let Some(t) = frame.trailer() else {
            return if unsigned_allowed(frame.message_id) {
                Ok(Accepted::UnsignedAllowed)
            } else {
                Err(Refused::Unsigned)
            };
        };
        let h = frame.header;
        let known = self.streams.iter().position(|s| {
            s.link_id == t.link_id && s.system_id == h.system_id && s.component_id == h.component_id
        });
        match known {
            Some(i) if t.timestamp <= self.streams[i].timestamp => return Err(Refused::Replayed),
            None if t.timestamp.saturating_add(NEW_STREAM_WINDOW) < self.timestamp => {
                return Err(Refused::StaleStream)
            }
            _ => {}
        }
        let want = signature(
            key,
            &frame.header_bytes(),
            frame.payload(),
            frame.crc_bytes(),
            t.link_id,
            t.timestamp,
        );
        if want != t.value {
            return Err(Refused::BadSignature);
        }
        match known {
            Some(i) => self.streams[i].timestamp = t.timestamp,
            None => self
                .streams
                .push(Stream {
                    link_id: t.link_id,
                    system_id: h.system_id,
                    component_id: h.component_id,
                    timestamp: t.timestamp,
                })
                .map_err(|_| Refused::TableFull)?,
        }
        self.observe_time(t.timestamp);
        Ok(Accepted::Signed)
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use crate::frame::{encode, FrameParser, Header};
    use crate::messages::{CommandLong, Heartbeat};
    use std::format;
    use std::vec::Vec;

    const KEY: SecretKey = SecretKey::new([
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
        25, 26, 27, 28, 29, 30, 31,
    ]);

    /// A HEARTBEAT signed by pymavlink 2.4.50: `MAVLink(None, srcSystem=42, srcComponent=191)`,
    /// `signing.secret_key = bytes(range(32))`, `sign_outgoing = True`, `link_id = 7`,
    /// `timestamp = 0x123456789A`, `seq = 5`, then
    /// `MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)`.
    const PYMAVLINK_HEARTBEAT: [u8; 34] = [
        0xfd, 0x09, 0x01, 0x00, 0x05, 0x2a, 0xbf, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x06,
        0x08, 0x00, 0x04, 0x03, 0xf2, 0x0e, 0x07, 0x9a, 0x78, 0x56, 0x34, 0x12, 0x00, 0x5d, 0xee,
        0x0b, 0xcf, 0x48, 0x4c,
    ];

    fn heartbeat() -> Heartbeat {
        Heartbeat {
            custom_mode: 0,
            type_: 6,
            autopilot: 8,
            base_mode: 0,
            system_status: 4,
            mavlink_version: 3,
        }
    }

    fn hdr(system_id: u8, sequence: u8) -> Header {
        Header {
            system_id,
            component_id: 191,
            sequence,
        }
    }

    /// A HEARTBEAT from `system_id`, signed with `key` on `link_id` at `timestamp`.
    fn signed(key: &SecretKey, system_id: u8, link_id: u8, timestamp: u64) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(hdr(system_id, 5), &heartbeat(), &mut buf);
        let n = sign_in_place(&mut buf, n, key, link_id, timestamp).expect("signs");
        buf[..n].to_vec()
    }

    fn parse(bytes: &[u8]) -> Frame {
        let mut got = None;
        let mut p = FrameParser::new();
        p.push(bytes, |f| got = Some(*f));
        assert_eq!(p.stats().errors(), 0);
        got.expect("one frame")
    }

    #[test]
    fn signs_byte_for_byte_as_pymavlink() {
        assert_eq!(signed(&KEY, 42, 7, 0x12_3456_789A), PYMAVLINK_HEARTBEAT);
    }

    #[test]
    fn verifies_pymavlink_frame_and_reads_its_trailer() {
        let f = parse(&PYMAVLINK_HEARTBEAT);
        assert_eq!(
            f.trailer(),
            Some(Trailer {
                link_id: 7,
                timestamp: 0x12_3456_789A,
                value: [0x5d, 0xee, 0x0b, 0xcf, 0x48, 0x4c],
            })
        );
        let mut v = Verifier::new();
        assert_eq!(v.check(&KEY, &f), Ok(Accepted::Signed));
        assert_eq!(v.stats().accepted_signed, 1);
        assert_eq!(v.timestamp(), 0x12_3456_789A);
    }

    /// A COMMAND_LONG signed by pymavlink 2.4.50 (as [`PYMAVLINK_HEARTBEAT`], then
    /// `timestamp = 0x123456789A + 100`, `seq = 6`,
    /// `MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)`); its
    /// payload is truncated to 32 bytes.
    const PYMAVLINK_COMMAND_LONG: [u8; 57] = [
        0xfd, 0x20, 0x01, 0x00, 0x06, 0x2a, 0xbf, 0x4c, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x90, 0x01, 0x01, 0x01, 0x3f, 0x00, 0x07,
        0xfe, 0x78, 0x56, 0x34, 0x12, 0x00, 0xca, 0x15, 0x99, 0xd9, 0x45, 0xb2,
    ];

    #[test]
    fn a_command_long_signs_as_pymavlink_and_verifies() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let cmd = CommandLong {
            command: 400,
            target_system: 1,
            target_component: 1,
            param1: 1.0,
            ..Default::default()
        };
        let n = encode(hdr(42, 6), &cmd, &mut buf);
        let n = sign_in_place(&mut buf, n, &KEY, 7, 0x12_3456_789A + 100).unwrap();
        assert_eq!(buf[..n], PYMAVLINK_COMMAND_LONG);
        let f = parse(&PYMAVLINK_COMMAND_LONG);
        assert_eq!(f.decode::<CommandLong>(), Some(cmd));
        let mut v = Verifier::new();
        assert_eq!(
            v.check(&KEY, &parse(&PYMAVLINK_HEARTBEAT)),
            Ok(Accepted::Signed)
        );
        // The same stream (link 7, 42/191), a later timestamp.
        assert_eq!(v.check(&KEY, &f), Ok(Accepted::Signed));
        assert_eq!(v.streams(), 1);
    }

    #[test]
    fn wrong_key_is_refused_and_counted() {
        let mut other = *KEY.bytes();
        other[31] ^= 1;
        let f = parse(&signed(&SecretKey::new(other), 42, 7, 1000));
        let mut v = Verifier::new();
        assert_eq!(v.check(&KEY, &f), Err(Refused::BadSignature));
        assert_eq!(v.stats().bad_signature, 1);
        assert_eq!(v.stats().accepted_signed, 0);
        // A refused frame opens no stream and moves no timestamp.
        assert_eq!(v.streams(), 0);
        assert_eq!(v.timestamp(), 0);
    }

    #[test]
    fn a_replay_is_refused_on_any_link() {
        let bytes = signed(&KEY, 42, 1, 1000);
        let mut v = Verifier::new();
        assert_eq!(v.check(&KEY, &parse(&bytes)), Ok(Accepted::Signed));
        // The same bytes again (captured on one link, replayed on it or another).
        assert_eq!(v.check(&KEY, &parse(&bytes)), Err(Refused::Replayed));
        // The capture with its link id rewritten to open a new stream: the link id is signed.
        let mut relinked = bytes.clone();
        let t = relinked.len() - SIGNATURE_LEN;
        relinked[t] = 2;
        assert_eq!(v.check(&KEY, &parse(&relinked)), Err(Refused::BadSignature));
        assert_eq!(v.stats().replayed, 1);
        assert_eq!(v.stats().bad_signature, 1);
        assert_eq!(v.stats().refused(), 2);
    }

    #[test]
    fn a_stream_timestamp_must_increase() {
        let mut v = Verifier::new();
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 1, 1000))),
            Ok(Accepted::Signed)
        );
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 1, 999))),
            Err(Refused::Replayed)
        );
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 1, 1001))),
            Ok(Accepted::Signed)
        );
        // Another link id, or another system, is its own stream (within the minute).
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 2, 900))),
            Ok(Accepted::Signed)
        );
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 43, 1, 900))),
            Ok(Accepted::Signed)
        );
        assert_eq!(v.streams(), 3);
        assert_eq!(v.stats().accepted_signed, 4);
        assert_eq!(v.stats().replayed, 1);
    }

    #[test]
    fn a_new_stream_older_than_a_minute_is_refused() {
        let mut v = Verifier::new();
        let now = 100 * NEW_STREAM_WINDOW;
        v.observe_time(now);
        v.observe_time(now - 5); // the timestamp never goes back
        assert_eq!(v.timestamp(), now);
        let stale = now - NEW_STREAM_WINDOW - 1;
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 1, stale))),
            Err(Refused::StaleStream)
        );
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 1, now - NEW_STREAM_WINDOW))),
            Ok(Accepted::Signed)
        );
        assert_eq!(v.stats().stale_stream, 1);
    }

    #[test]
    fn unsigned_frames_pass_only_for_the_allowed_ids() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(hdr(42, 0), &heartbeat(), &mut buf);
        let mut v = Verifier::new();
        assert_eq!(v.check(&KEY, &parse(&buf[..n])), Err(Refused::Unsigned));
        assert_eq!(v.stats().unsigned_refused, 1);
        assert!(unsigned_allowed(109) && unsigned_allowed(246) && unsigned_allowed(247));
        assert!(!unsigned_allowed(0) && !unsigned_allowed(256) && !unsigned_allowed(76));
    }

    #[test]
    fn a_full_replay_table_refuses_new_streams() {
        let mut v = Verifier::new();
        for link in 0..MAX_STREAMS as u8 {
            assert_eq!(
                v.check(&KEY, &parse(&signed(&KEY, 42, link, 1000))),
                Ok(Accepted::Signed)
            );
        }
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 200, 1000))),
            Err(Refused::TableFull)
        );
        // Known streams go on.
        assert_eq!(
            v.check(&KEY, &parse(&signed(&KEY, 42, 0, 1001))),
            Ok(Accepted::Signed)
        );
        assert_eq!(v.stats().table_full, 1);
    }

    #[test]
    fn sign_in_place_refuses_what_it_cannot_sign() {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(hdr(42, 0), &heartbeat(), &mut buf);
        let m = sign_in_place(&mut buf, n, &KEY, 1, 5).unwrap();
        let before = buf;
        assert_eq!(
            sign_in_place(&mut buf, m, &KEY, 1, 6),
            None,
            "already signed"
        );
        assert_eq!(buf, before);
        let n = encode(hdr(42, 0), &heartbeat(), &mut buf);
        assert_eq!(sign_in_place(&mut buf, n - 1, &KEY, 1, 5), None, "length");
    }

    #[test]
    fn keys_parse_from_hex() {
        let text = b"  000102030405060708090a0b0c0d0e0f101112131415161718191A1B1C1D1E1F\n";
        assert_eq!(SecretKey::from_hex(text), Ok(KEY));
        assert_eq!(SecretKey::from_hex(b"0011\n"), Err(KeyError::Length(4)));
        let mut bad = *b"000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f";
        bad[10] = b'g';
        assert_eq!(
            SecretKey::from_hex(&bad),
            Err(KeyError::NotHex { at: 10, byte: b'g' })
        );
        assert!(SecretKey::new([0; 32]).is_zero() && !KEY.is_zero());
        assert_eq!(format!("{KEY:?}"), "SecretKey(..)");
    }

    #[test]
    fn timestamps_count_10_us_from_2015() {
        assert_eq!(timestamp_from_unix_us(EPOCH_UNIX_S * 1_000_000 + 25), 2);
        assert_eq!(timestamp_from_unix_us(5), 0);
    }
}
