//! MAVLink 2 signing against the `mavlink` crate's (0.21, feature `mav2-message-signing`),
//! both ways, frame by frame in process:
//! - frames the crate signs (`SigningData::sign_message`) verify in cbfly's
//!   [`Verifier`], and are refused with another key;
//! - frames cbfly's [`Outbox`] signs verify in the crate (`SigningData::verify_signature`), and
//!   fail there with another key.

use cbfly_link::messages as cb;
use cbfly_link::signing::{Accepted, Refused, SecretKey, Verifier};
use cbfly_link::{Frame, FrameParser};
use cbfly_runtime::outbox::Outbox;
use mavlink::dialects::ardupilotmega as apm;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion};
use mavlink::{SigningConfig, SigningData};

const KEY: [u8; 32] = *b"cbfly signing test key, 32 bytes";
const OTHER_KEY: [u8; 32] = *b"another key of exactly 32 bytes!";

/// The messages both sides sign: a HEARTBEAT, a COMMAND_LONG (payload truncated on the
/// wire), a SETUP_SIGNING.
fn crate_messages() -> Vec<apm::MavMessage> {
    vec![
        apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: apm::MavType::MAV_TYPE_GCS,
            autopilot: apm::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: apm::MavModeFlag::empty(),
            system_status: apm::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
        apm::MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            confirmation: 0,
            param1: 1.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
        }),
        apm::MavMessage::SETUP_SIGNING(apm::SETUP_SIGNING_DATA {
            initial_timestamp: 123,
            target_system: 1,
            target_component: 1,
            secret_key: OTHER_KEY,
        }),
    ]
}

fn parse_all(bytes: &[u8]) -> Vec<Frame> {
    let mut p = FrameParser::new();
    let mut v = Vec::new();
    p.push(bytes, |f| v.push(*f));
    assert_eq!(p.stats().errors(), 0, "cbfly's parser dropped something");
    v
}

#[test]
fn frames_the_crate_signs_verify_in_cbfly() {
    let signer = SigningData::from_config(SigningConfig::new(KEY, 4, true, false));
    let mut verifier = Verifier::new();
    let mut wrong = Verifier::new();
    for (i, m) in crate_messages().iter().enumerate() {
        let mut raw = MAVLinkV2MessageRaw::new();
        let header = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: i as u8,
        };
        raw.serialize_message_for_signing(header, m);
        signer.sign_message(&mut raw);
        let frames = parse_all(raw.raw_bytes());
        assert_eq!(frames.len(), 1);
        let f = &frames[0];
        assert!(f.signed);
        assert_eq!(f.trailer().map(|t| t.link_id), Some(4));
        assert_eq!(
            verifier.check(&SecretKey::new(KEY), f),
            Ok(Accepted::Signed),
            "message {i}"
        );
        assert_eq!(
            wrong.check(&SecretKey::new(OTHER_KEY), f),
            Err(Refused::BadSignature),
            "message {i}"
        );
        // The same frame a second time is a replay.
        assert_eq!(
            verifier.check(&SecretKey::new(KEY), f),
            Err(Refused::Replayed)
        );
    }
    let s = verifier.stats();
    assert_eq!((s.accepted_signed, s.replayed), (3, 3));
}

/// cbfly's frames read as raw MAVLink 2 frames by the crate.
fn crate_raw_frames(bytes: &[u8]) -> Vec<MAVLinkV2MessageRaw> {
    let mut reader = mavlink::MavlinkReader::new(bytes);
    let mut v = Vec::new();
    while let Ok(raw) = reader.read_raw_message::<apm::MavMessage>(MavlinkVersion::V2) {
        match raw {
            MAVLinkMessageRaw::V2(r) => v.push(r),
            MAVLinkMessageRaw::V1(_) => panic!("a MAVLink 1 frame"),
        }
    }
    v
}

#[test]
fn frames_cbfly_signs_verify_in_the_crate() {
    let mut out = Outbox::default();
    out.set_key(Some(SecretKey::new(KEY)), 1);
    // The crate checks a new stream against its system clock: sign with the same clock.
    let unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    out.set_clock(cbfly_link::signing::timestamp_from_unix_us(unix_us));
    out.push(&cb::Heartbeat {
        type_: 2,
        autopilot: 12,
        mavlink_version: 3,
        ..Default::default()
    });
    out.push(&cb::CommandAck {
        command: 400,
        result: 0,
        ..Default::default()
    });
    out.push(&cb::Statustext {
        severity: 6,
        text: cbfly_runtime::events::text("signed by cbfly"),
        ..Default::default()
    });
    let raws = crate_raw_frames(out.bytes());
    assert_eq!(raws.len(), 3);
    let good = SigningData::from_config(SigningConfig::new(KEY, 0, false, false));
    let bad = SigningData::from_config(SigningConfig::new(OTHER_KEY, 0, false, false));
    for (i, raw) in raws.iter().enumerate() {
        assert_eq!(raw.signature_link_id(), 1);
        assert!(
            good.verify_signature(raw),
            "frame {i} fails the crate's check"
        );
        assert!(
            !bad.verify_signature(raw),
            "frame {i} passes with another key"
        );
    }
    // In the crate's replay table too, each frame's timestamp was new: a second pass fails.
    assert!(!good.verify_signature(&raws[2]));
}
