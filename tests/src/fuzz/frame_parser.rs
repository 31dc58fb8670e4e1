//! Fuzz target: `cbfly_link::FrameParser` on arbitrary bytes, fed in chunks whose sizes the
//! input decides, with `end_of_datagram` / `flush_stale` between them.
//!
//! Input format: a sequence of operations. Each starts with one byte `op`: `op & 0x3F` is the
//! chunk length (63: a u16 follows, taken mod 1024), the next bytes are the chunk, and `op >> 6`
//! says what follows the push: 1 `end_of_datagram`, 2 `flush_stale`, otherwise nothing. The
//! chunks concatenated are the byte stream; the boundaries after ops 1 and 2 split it into
//! datagrams.
//!
//! Invariants checked:
//! - no panic; `pending()` never exceeds the buffer, and is 0 after a datagram ends;
//! - the counters add up: `frames` equals the frames delivered, every counter is monotone and
//!   bounded by the bytes fed, the bytes of the delivered frames fit in the stream;
//! - every frame delivered is in the stream with a valid checksum (recomputed here over the
//!   stream's own bytes, with the message's CRC_EXTRA);
//! - every frame delivered re-encodes (`Frame::to_bytes`) to a frame that parses back to itself,
//!   and its message decodes and re-encodes to the same payload (up to MAVLink 2 truncation);
//! - chunking does not change anything: the frames and the counters equal those of a second
//!   parser that got each datagram in one push.

use cbfly_link::codec::PayloadWriter;
use cbfly_link::crc::Crc16;
use cbfly_link::frame::{
    HEADER_LEN_V1, HEADER_LEN_V2, INCOMPAT_SIGNED, PARSER_BUFFER_LEN, SIGNATURE_LEN, STX_V1, STX_V2,
};
use cbfly_link::messages::{crc_extra, KNOWN};
use cbfly_link::{Frame, FrameParser, LinkStats, Message, MAX_FRAME_LEN};

use super::input::{Input, Rng};

/// Longest chunk an operation feeds.
const MAX_CHUNK: usize = 1024;

/// What ends a datagram after a push.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Boundary {
    None,
    EndOfDatagram,
    FlushStale,
}

/// The target body (see the module header for the input format and the invariants).
pub fn frame_parser(data: &[u8]) {
    let _ = checked_frames(data);
}

/// [`frame_parser`], returning the number of frames delivered (all checked).
pub fn checked_frames(data: &[u8]) -> usize {
    let mut input = Input::new(data);
    let mut chunked = FrameParser::new();
    let mut whole = FrameParser::new();
    let mut stream: Vec<u8> = Vec::new();
    let mut datagram_start = 0usize;
    let mut got_chunked: Vec<Frame> = Vec::new();
    let mut got_whole: Vec<Frame> = Vec::new();
    let mut last = LinkStats::default();

    while !input.is_empty() {
        let op = input.u8();
        let mut n = (op & 0x3F) as usize;
        if n == 63 {
            n = input.u16() as usize % MAX_CHUNK;
        }
        let boundary = match op >> 6 {
            1 => Boundary::EndOfDatagram,
            2 => Boundary::FlushStale,
            _ => Boundary::None,
        };
        let chunk = input.bytes(n);
        stream.extend_from_slice(chunk);
        chunked.push(chunk, |f| got_chunked.push(*f));
        assert!(
            chunked.pending() <= PARSER_BUFFER_LEN,
            "pending beyond the buffer"
        );
        match boundary {
            Boundary::None => {}
            Boundary::EndOfDatagram => chunked.end_of_datagram(|f| got_chunked.push(*f)),
            Boundary::FlushStale => chunked.flush_stale(|f| got_chunked.push(*f)),
        }
        if boundary != Boundary::None || input.is_empty() {
            if input.is_empty() && boundary == Boundary::None {
                chunked.end_of_datagram(|f| got_chunked.push(*f));
            }
            assert_eq!(
                chunked.pending(),
                0,
                "bytes pending after the datagram ended"
            );
            whole.push(&stream[datagram_start..], |f| got_whole.push(*f));
            whole.end_of_datagram(|f| got_whole.push(*f));
            datagram_start = stream.len();
            assert_eq!(got_chunked, got_whole, "chunking changed the frames");
            assert_eq!(
                chunked.stats(),
                whole.stats(),
                "chunking changed the counters"
            );
        }
        let s = chunked.stats();
        assert_eq!(
            s.frames as usize,
            got_chunked.len(),
            "frames counter != frames delivered"
        );
        for (now, before) in counters(&s).into_iter().zip(counters(&last)) {
            assert!(now >= before, "a counter went down: {last:?} -> {s:?}");
            assert!(
                now as usize <= stream.len(),
                "a counter exceeds the bytes fed: {s:?}"
            );
        }
        last = s;
    }

    let framed: usize = got_chunked.iter().map(frame_len).sum();
    assert!(
        framed <= stream.len(),
        "delivered more frame bytes than were fed"
    );
    for f in &got_chunked {
        assert!(
            in_stream_with_valid_crc(f, &stream),
            "frame not in the stream with a valid CRC: {f:?}"
        );
        check_reencode(f);
    }
    got_chunked.len()
}

fn counters(s: &LinkStats) -> [u32; 6] {
    [
        s.frames,
        s.garbage_bytes,
        s.crc_errors,
        s.unknown_messages,
        s.bad_headers,
        s.truncated,
    ]
}

fn frame_len(f: &Frame) -> usize {
    let header = if f.version == 1 {
        HEADER_LEN_V1
    } else {
        HEADER_LEN_V2
    };
    header + f.payload().len() + 2 + if f.signed { SIGNATURE_LEN } else { 0 }
}

/// Whether the stream holds `f`'s header and payload at some offset, followed by a checksum
/// that is right for those bytes and the message's CRC_EXTRA.
fn in_stream_with_valid_crc(f: &Frame, stream: &[u8]) -> bool {
    let Some(extra) = crc_extra(f.message_id) else {
        return false;
    };
    let len = f.payload().len();
    let total = frame_len(f);
    (0..stream.len().saturating_sub(total - 1)).any(|p| {
        let b = &stream[p..p + total];
        let (header_len, fields_match) = if f.version == 1 {
            (
                HEADER_LEN_V1,
                b[0] == STX_V1
                    && b[1] as usize == len
                    && b[2] == f.header.sequence
                    && b[3] == f.header.system_id
                    && b[4] == f.header.component_id
                    && b[5] as u32 == f.message_id,
            )
        } else {
            (HEADER_LEN_V2, b[..HEADER_LEN_V2] == f.header_bytes())
        };
        let crc_at = header_len + len;
        fields_match
            && &b[header_len..crc_at] == f.payload()
            && [b[crc_at], b[crc_at + 1]] == f.crc_bytes()
            && Crc16::new().add_all(&b[1..crc_at]).add(extra).value()
                == u16::from_le_bytes([b[crc_at], b[crc_at + 1]])
    })
}

/// `to_bytes` parses back to the same frame (as MAVLink 2, unsigned), and the message decodes
/// and re-encodes to the same payload bytes.
fn check_reencode(f: &Frame) {
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = f.to_bytes(&mut out);
    let mut again = Vec::new();
    let mut p = FrameParser::new();
    p.push(&out[..n], |g| again.push(*g));
    p.end_of_datagram(|g| again.push(*g));
    assert_eq!(
        again.len(),
        1,
        "to_bytes of {f:?} did not parse back to one frame"
    );
    let g = &again[0];
    assert_eq!(
        (
            g.version,
            g.header,
            g.message_id,
            g.signed,
            g.compat_flags,
            g.payload()
        ),
        (
            2,
            f.header,
            f.message_id,
            false,
            f.compat_flags,
            f.payload()
        ),
        "to_bytes changed the frame"
    );

    let mut checked = false;
    macro_rules! roundtrip {
        ($t:ty) => {
            if f.message_id == <$t>::ID {
                let m: $t = f.decode().expect("the id matches");
                let mut buf = [0u8; 255];
                let mut w = PayloadWriter::new(&mut buf);
                m.write_payload(&mut w);
                let n = w.truncated_len();
                let expected = truncated(f.payload(), <$t>::PAYLOAD_LEN);
                assert_eq!(
                    &buf[..n],
                    &expected[..],
                    "{} did not re-encode to its payload",
                    <$t>::NAME
                );
                checked = true;
            }
        };
    }
    cbfly_link::for_each_message!(roundtrip);
    assert!(checked, "no message type for delivered id {}", f.message_id);
}

/// What a payload reads as, written back: cut to the message's length, zero-padded, trailing
/// zeros dropped (at least one byte).
fn truncated(payload: &[u8], full_len: usize) -> Vec<u8> {
    let mut v = payload[..payload.len().min(full_len)].to_vec();
    v.resize(full_len, 0);
    while v.len() > 1 && v[v.len() - 1] == 0 {
        v.pop();
    }
    v
}

/// A frame of a known message with a valid checksum: MAVLink 1 or 2, signed or not, its payload
/// random (possibly longer or shorter than the message's).
pub fn random_frame(rng: &mut Rng) -> Vec<u8> {
    let (id, _) = KNOWN[rng.below(KNOWN.len())];
    let extra = crc_extra(id).expect("known");
    let len = rng.below(80);
    let payload = rng.bytes(len);
    let seq_sys_comp = rng.bytes(3);
    let mut b = Vec::new();
    let header_len = if id < 256 && rng.below(4) == 0 {
        b.extend_from_slice(&[STX_V1, len as u8]);
        b.extend_from_slice(&seq_sys_comp);
        b.push(id as u8);
        HEADER_LEN_V1
    } else {
        let signed = rng.below(4) == 0;
        b.extend_from_slice(&[
            STX_V2,
            len as u8,
            if signed { INCOMPAT_SIGNED } else { 0 },
            0,
        ]);
        b.extend_from_slice(&seq_sys_comp);
        b.extend_from_slice(&id.to_le_bytes()[..3]);
        HEADER_LEN_V2
    };
    b.extend_from_slice(&payload);
    let crc = Crc16::new()
        .add_all(&b[1..header_len + len])
        .add(extra)
        .value();
    b.extend_from_slice(&crc.to_le_bytes());
    if b[0] == STX_V2 && b[2] == INCOMPAT_SIGNED {
        b.extend_from_slice(&rng.bytes(SIGNATURE_LEN));
    }
    b
}

/// A structured input for the seeded pass: a stream of valid frames, corrupted frames, cut
/// frames and garbage, wrapped in random chunking operations.
pub fn generate(rng: &mut Rng) -> Vec<u8> {
    let mut stream = Vec::new();
    for _ in 0..rng.below(12) {
        match rng.below(6) {
            0 => {
                let n = rng.below(20);
                stream.extend(rng.bytes(n));
            }
            1 => {
                let mut f = random_frame(rng);
                let i = rng.below(f.len());
                f[i] ^= 1 << rng.below(8);
                stream.extend(f);
            }
            2 => {
                let f = random_frame(rng);
                let cut = rng.below(f.len());
                stream.extend_from_slice(&f[..cut]);
            }
            _ => stream.extend(random_frame(rng)),
        }
    }
    let mut out = Vec::new();
    let mut at = 0;
    while at < stream.len() {
        let n = (1 + rng.below(62)).min(stream.len() - at);
        let kind = match rng.below(8) {
            0 => 1u8,
            1 => 2,
            _ => 0,
        };
        out.push((kind << 6) | n as u8);
        out.extend_from_slice(&stream[at..at + n]);
        at += n;
    }
    out
}
