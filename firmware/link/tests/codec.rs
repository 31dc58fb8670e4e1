//! The codec against itself: every message's payload round-trips byte for byte, MAVLink 2
//! truncation is undone on decode, and the parser recovers every good frame from a stream
//! salted with garbage, corrupt, truncated and unknown frames, counting each drop.

use cbfly_link::codec::{PayloadReader, PayloadWriter, MAX_PAYLOAD_LEN};
use cbfly_link::frame::{encode, FrameParser, Header, MAX_FRAME_LEN};
use cbfly_link::messages::{self, Heartbeat, HilSensor};
use cbfly_link::{for_each_message, Frame, Message};
use proptest::prelude::*;

/// Decodes `bytes` as an `M`, encodes it into a frame, parses the frame back and re-encodes
/// the payload; returns (the input, what came back).
fn round_trip<M: Message>(bytes: &[u8]) -> (Vec<u8>, Vec<u8>) {
    let msg = M::read_payload(&mut PayloadReader::new(bytes));
    let mut frame = [0u8; MAX_FRAME_LEN];
    let n = encode(
        Header {
            system_id: 1,
            component_id: 1,
            sequence: 7,
        },
        &msg,
        &mut frame,
    );
    let mut parser = FrameParser::new();
    let mut got: Option<Frame> = None;
    parser.push(&frame[..n], |f| got = Some(*f));
    let f = got.unwrap_or_else(|| panic!("{}: frame not parsed back", M::NAME));
    assert_eq!(f.message_id, M::ID);
    let back: M = f.decode().expect("decodes as its own type");
    let mut out = [0u8; MAX_PAYLOAD_LEN];
    let mut w = PayloadWriter::new(&mut out);
    back.write_payload(&mut w);
    assert_eq!(w.len(), M::PAYLOAD_LEN, "{}: payload length", M::NAME);
    (
        bytes[..M::PAYLOAD_LEN].to_vec(),
        out[..M::PAYLOAD_LEN].to_vec(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn every_message_round_trips(bytes in proptest::collection::vec(any::<u8>(), MAX_PAYLOAD_LEN), zero_tail in 0usize..64) {
        macro_rules! check {
            ($t:ty) => {{
                let mut input = bytes.clone();
                // Zero the tail of this message's payload so truncation is exercised.
                let n = <$t>::PAYLOAD_LEN;
                for b in &mut input[n.saturating_sub(zero_tail)..n] { *b = 0; }
                let (sent, back) = round_trip::<$t>(&input);
                prop_assert_eq!(sent, back, "{}", <$t>::NAME);
            }};
        }
        for_each_message!(check);
    }
}

fn frame_of<M: Message>(msg: &M, seq: u8) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(
        Header {
            system_id: 1,
            component_id: 200,
            sequence: seq,
        },
        msg,
        &mut buf,
    );
    buf[..n].to_vec()
}

fn sensor(t: u64) -> HilSensor {
    HilSensor {
        time_usec: t,
        zacc: -9.81,
        fields_updated: 0x1FFF,
        ..Default::default()
    }
}

#[test]
fn truncation_drops_trailing_zeros_and_decode_restores_them() {
    let hb = Heartbeat {
        custom_mode: 0,
        type_: 2,
        autopilot: 12,
        ..Default::default()
    };
    let f = frame_of(&hb, 0);
    // custom_mode (4 zero bytes) then type, autopilot; the rest is zero: 6 payload bytes.
    assert_eq!(f[1], 6);
    let mut p = FrameParser::new();
    let mut got = None;
    p.push(&f, |fr| got = fr.decode::<Heartbeat>());
    assert_eq!(got, Some(hb));
}

#[test]
fn parser_recovers_every_good_frame_and_counts_every_bad_one() {
    let mut stream = Vec::new();
    let mut expect = Vec::new();
    let mut rng = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let (mut n_crc, mut n_unknown, mut n_garbage) = (0, 0, 0);
    for k in 0..2000u64 {
        match next() % 5 {
            0 => {
                // Garbage without start bytes.
                let n = 1 + (next() % 20) as usize;
                for _ in 0..n {
                    let mut b = (next() & 0xFF) as u8;
                    if b == 0xFD || b == 0xFE {
                        b = 0x55;
                    }
                    stream.push(b);
                }
                n_garbage += n;
            }
            1 => {
                // A corrupt checksum.
                let mut f = frame_of(&sensor(k), k as u8);
                let last = f.len() - 1;
                f[last] ^= 0x5A;
                stream.extend_from_slice(&f);
                n_crc += 1;
            }
            2 => {
                // A well-formed frame of an id we do not know (id 0x123456).
                let mut f = frame_of(&sensor(k), k as u8);
                f[7] = 0x56;
                f[8] = 0x34;
                f[9] = 0x12;
                stream.extend_from_slice(&f);
                n_unknown += 1;
            }
            _ => {
                stream.extend_from_slice(&frame_of(&sensor(k), k as u8));
                expect.push(k);
            }
        }
    }
    let mut p = FrameParser::new();
    let mut got = Vec::new();
    // Feed in odd-sized chunks.
    for chunk in stream.chunks(37) {
        p.push(chunk, |f| {
            got.push(
                f.decode::<HilSensor>()
                    .expect("only sensors pass")
                    .time_usec,
            )
        });
    }
    assert_eq!(got, expect);
    let s = p.stats();
    assert_eq!(s.frames as usize, expect.len());
    // False start bytes inside dropped frames may add unknown ids and checksum errors.
    assert!(s.unknown_messages >= n_unknown, "{s:?}");
    // A corrupt frame is rescanned from the byte after its start byte: its own bytes then
    // count as garbage, so garbage_bytes ≥ what was inserted.
    assert!(s.crc_errors >= n_crc, "{s:?}");
    assert!(s.garbage_bytes as usize >= n_garbage, "{s:?}");
    assert_eq!(p.pending(), 0);
}

#[test]
fn a_truncated_frame_at_the_end_of_a_datagram_does_not_swallow_the_next() {
    let good = frame_of(&sensor(1), 1);
    let cut = &good[..good.len() - 5];
    let mut p = FrameParser::new();
    let mut got = Vec::new();
    p.push(cut, |f| got.push(f.message_id));
    assert!(got.is_empty());
    p.end_of_datagram(|f| got.push(f.message_id));
    assert_eq!(p.stats().truncated, 1);
    assert_eq!(p.pending(), 0);
    p.push(&good, |f| got.push(f.message_id));
    p.end_of_datagram(|f| got.push(f.message_id));
    assert_eq!(got, vec![HilSensor::ID]);
}

#[test]
fn unknown_incompat_flags_are_refused() {
    let mut f = frame_of(&sensor(1), 1);
    f[2] = 0x04;
    let mut p = FrameParser::new();
    let mut n = 0;
    p.push(&f, |_| n += 1);
    p.end_of_datagram(|_| n += 1);
    assert_eq!(n, 0);
    assert_eq!(p.stats().bad_headers, 1);
}

#[test]
fn known_ids_have_their_crc_extra() {
    for &(id, name) in messages::KNOWN {
        assert!(messages::crc_extra(id).is_some(), "{name}");
    }
    assert_eq!(messages::crc_extra(HilSensor::ID), Some(108));
    assert_eq!(messages::crc_extra(0x123456), None);
}

/// A stream of good frames salted with garbage, corrupt and cut-off frames, from `seed`.
fn salted_stream(seed: u64, frames: u64) -> Vec<u8> {
    let mut rng = seed | 1;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let mut stream = Vec::new();
    for k in 0..frames {
        let mut f = frame_of(&sensor(k), k as u8);
        match next() % 6 {
            0 => stream.extend((0..next() % 12).map(|_| (next() & 0xFF) as u8)),
            1 => {
                let last = f.len() - 1;
                f[last] ^= 0x5A;
            }
            2 => f.truncate(1 + (next() as usize % (f.len() - 1))),
            _ => {}
        }
        stream.extend_from_slice(&f);
    }
    stream
}

proptest! {
    /// The parser hands out the same frames, and counts the same drops, however the stream
    /// is cut into pushes: whole, or in chunks of arbitrary sizes (including chunks that end
    /// inside a header, a payload or a checksum).
    #[test]
    fn chunking_does_not_change_what_the_parser_finds(
        seed in any::<u64>(),
        cuts in proptest::collection::vec(1usize..300, 1..64),
    ) {
        let stream = salted_stream(seed, 60);
        let run = |pieces: &mut dyn Iterator<Item = &[u8]>| {
            let mut p = FrameParser::new();
            let mut got = Vec::new();
            for piece in pieces {
                p.push(piece, |f| got.push((f.message_id, f.header.sequence, f.payload().to_vec())));
            }
            (got, p.stats(), p.pending())
        };
        let whole = run(&mut std::iter::once(&stream[..]));
        let mut rest = &stream[..];
        let mut pieces = Vec::new();
        for &c in cuts.iter().cycle() {
            if rest.is_empty() {
                break;
            }
            let n = c.min(rest.len());
            pieces.push(&rest[..n]);
            rest = &rest[n..];
        }
        let chunked = run(&mut pieces.into_iter());
        prop_assert_eq!(&whole.0, &chunked.0);
        prop_assert_eq!(whole.1, chunked.1);
        prop_assert_eq!(whole.2, chunked.2);
        prop_assert!(!whole.0.is_empty());
    }
}
