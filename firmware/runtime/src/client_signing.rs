//! The client links' MAVLink 2 signing policy (docs/reliability.md §3), no_std and clock-free,
//! so the host executive and a future MCU build share it.
//!
//! One [`ClientSigning`] serves every client link: one key, one replay table
//! ([`cbfly_link::signing::Verifier`]), so a frame captured on one link and replayed on
//! another is refused too. The simulator link never passes through it (it is the local
//! simulator, as in PX4).
//!
//! - Without a key every frame goes on to the autopilot, unsigned or not, as before signing
//!   existed (MAVSDK cannot sign). SETUP_SIGNING is refused: anyone on the network could set a
//!   key and lock the owner out; the key is provisioned by file (`--signing-key`).
//! - With a key, only frames signed with it (new timestamp per stream) and the unsigned
//!   messages PX4 accepts ([`cbfly_link::signing::UNSIGNED_ALLOWED`]) go on; the rest are
//!   dropped and counted. SETUP_SIGNING signed with the current key replaces it, or, with an
//!   all-zero key and `initial_timestamp` 0, turns signing off (as PX4 and ArduPilot do).
//!
//! Every SETUP_SIGNING is answered on its link with a STATUSTEXT that says what was done or
//! why it was refused; it never reaches the autopilot.

use cbfly_link::consts::mav_severity;
use cbfly_link::messages::{SetupSigning, Statustext};
use cbfly_link::signing::{Accepted, SecretKey, SigningStats, Verifier};
use cbfly_link::{Frame, Message};

use crate::events::text;
use crate::outbox::{Outbox, SYSTEM_ID};
use crate::streams::LinkKind;

/// The link id the firmware signs its frames with on a link of `kind`: 1 on the offboard API
/// link, 2 on the ground-station link (0 on the simulator link, which is never signed).
pub fn link_id(kind: LinkKind) -> u8 {
    match kind {
        LinkKind::Sim => 0,
        LinkKind::Api => 1,
        LinkKind::Gcs => 2,
    }
}

/// What became of the SETUP_SIGNING frames received. All counters saturate.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SetupStats {
    /// The key was replaced.
    pub key_replaced: u32,
    /// Signing was turned off.
    pub turned_off: u32,
    /// Refused: no key is set (provisioning is by file).
    pub refused_no_key: u32,
    /// Refused: not signed with the current key (or replayed).
    pub refused_unsigned: u32,
    /// Refused: an all-zero key with a non-zero `initial_timestamp`.
    pub refused_invalid: u32,
    /// Addressed to another system; ignored.
    pub other_target: u32,
}

/// The signing state shared by the client links.
#[derive(Debug, Clone, Default)]
pub struct ClientSigning {
    key: Option<SecretKey>,
    verifier: Verifier,
    setup: SetupStats,
    /// A key was given at start: the counters count something.
    required: bool,
}

fn bump(c: &mut u32) {
    *c = c.saturating_add(1);
}

impl ClientSigning {
    /// Signing with `key` (none: signing off).
    pub fn new(key: Option<SecretKey>) -> Self {
        Self {
            key,
            required: key.is_some(),
            ..Self::default()
        }
    }

    /// Whether signing was required from the start (a key was given), so that the counters
    /// were kept; without, nothing was verified and they mean nothing.
    pub fn was_required(&self) -> bool {
        self.required
    }

    /// The current key (none: signing is off).
    pub fn key(&self) -> Option<SecretKey> {
        self.key
    }

    /// The verifier's counters (signed frames accepted, refused by cause).
    pub fn stats(&self) -> SigningStats {
        self.verifier.stats()
    }

    /// What became of SETUP_SIGNING.
    pub fn setup_stats(&self) -> SetupStats {
        self.setup
    }

    /// Moves the signing timestamp up to the clock's `timestamp` (10 µs units since
    /// 2015-01-01 UTC) and returns it: the latest of every clock reading, accepted frame and
    /// SETUP_SIGNING's `initial_timestamp`. The outboxes sign with at least this.
    pub fn observe_time(&mut self, timestamp: u64) -> u64 {
        self.verifier.observe_time(timestamp);
        self.verifier.timestamp()
    }

    /// Whether `frame`, received on a client link of `kind`, goes on to the autopilot. A
    /// refused frame is counted; SETUP_SIGNING is handled here and answered in `out` (whose
    /// key follows a change at once, so the answer is signed with the new key).
    pub fn admit(&mut self, frame: &Frame, kind: LinkKind, out: &mut Outbox) -> bool {
        if frame.message_id == SetupSigning::ID {
            self.setup_signing(frame, kind, out);
            return false;
        }
        match &self.key {
            None => true,
            Some(key) => self.verifier.check(key, frame).is_ok(),
        }
    }

    fn setup_signing(&mut self, frame: &Frame, kind: LinkKind, out: &mut Outbox) {
        let reply = |out: &mut Outbox, severity: u8, msg: &str| {
            out.push(&Statustext {
                severity,
                text: text(msg),
                ..Default::default()
            })
        };
        let Some(key) = self.key else {
            bump(&mut self.setup.refused_no_key);
            return reply(
                out,
                mav_severity::WARNING,
                "SETUP_SIGNING refused: no key; use --signing-key",
            );
        };
        if self.verifier.check(&key, frame) != Ok(Accepted::Signed) {
            bump(&mut self.setup.refused_unsigned);
            return reply(
                out,
                mav_severity::WARNING,
                "SETUP_SIGNING refused: not signed with the key",
            );
        }
        let Some(m) = frame.decode::<SetupSigning>() else {
            return;
        };
        if m.target_system != 0 && m.target_system != SYSTEM_ID {
            bump(&mut self.setup.other_target);
            return;
        }
        let new = SecretKey::new(m.secret_key);
        if new.is_zero() {
            if m.initial_timestamp != 0 {
                bump(&mut self.setup.refused_invalid);
                return reply(
                    out,
                    mav_severity::WARNING,
                    "SETUP_SIGNING refused: zero key needs timestamp 0",
                );
            }
            self.key = None;
            bump(&mut self.setup.turned_off);
            out.set_key(None, link_id(kind));
            return reply(
                out,
                mav_severity::NOTICE,
                "Signing off: frames accepted unsigned",
            );
        }
        self.key = Some(new);
        self.verifier.observe_time(m.initial_timestamp);
        bump(&mut self.setup.key_replaced);
        out.set_key(self.key, link_id(kind));
        out.set_clock(self.verifier.timestamp());
        reply(out, mav_severity::NOTICE, "Signing key replaced")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbfly_link::frame::encode;
    use cbfly_link::messages::Heartbeat;
    use cbfly_link::signing::sign_in_place;
    use cbfly_link::{FrameParser, Header, MAX_FRAME_LEN};

    const KEY: SecretKey = SecretKey::new([0x5a; 32]);
    const NEW_KEY: SecretKey = SecretKey::new([0xa5; 32]);

    fn frame<M: Message>(msg: &M, key: Option<&SecretKey>, timestamp: u64) -> Frame {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let header = Header {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let mut n = encode(header, msg, &mut buf);
        if let Some(k) = key {
            n = sign_in_place(&mut buf, n, k, 9, timestamp).unwrap();
        }
        let mut got = None;
        FrameParser::new().push(&buf[..n], |f| got = Some(*f));
        got.unwrap()
    }

    fn setup(key: SecretKey, initial_timestamp: u64) -> SetupSigning {
        SetupSigning {
            initial_timestamp,
            target_system: SYSTEM_ID,
            target_component: 1,
            secret_key: *key.bytes(),
        }
    }

    /// The STATUSTEXTs in `out`, and whether each was signed.
    fn replies(out: &Outbox) -> std::vec::Vec<(bool, std::string::String)> {
        let mut v = std::vec::Vec::new();
        FrameParser::new().push(out.bytes(), |f| {
            let t = f.decode::<Statustext>().unwrap();
            let n = t.text.iter().position(|&b| b == 0).unwrap_or(50);
            v.push((
                f.signed,
                std::string::String::from_utf8_lossy(&t.text[..n]).into(),
            ));
        });
        v
    }

    #[test]
    fn without_a_key_everything_passes_but_setup_signing() {
        let mut s = ClientSigning::new(None);
        let mut out = Outbox::default();
        assert!(s.admit(
            &frame(&Heartbeat::default(), None, 0),
            LinkKind::Api,
            &mut out
        ));
        assert!(s.admit(
            &frame(&Heartbeat::default(), Some(&KEY), 1),
            LinkKind::Api,
            &mut out
        ));
        assert!(out.is_empty());
        assert!(!s.admit(&frame(&setup(KEY, 1), None, 0), LinkKind::Api, &mut out));
        assert_eq!(s.key(), None);
        assert_eq!(s.setup_stats().refused_no_key, 1);
        assert_eq!(
            replies(&out),
            [(
                false,
                "SETUP_SIGNING refused: no key; use --signing-key".into()
            )]
        );
    }

    #[test]
    fn with_a_key_only_signed_frames_pass() {
        let mut s = ClientSigning::new(Some(KEY));
        let mut out = Outbox::default();
        assert!(!s.admit(
            &frame(&Heartbeat::default(), None, 0),
            LinkKind::Api,
            &mut out
        ));
        assert!(!s.admit(
            &frame(&Heartbeat::default(), Some(&NEW_KEY), 5),
            LinkKind::Gcs,
            &mut out
        ));
        assert!(s.admit(
            &frame(&Heartbeat::default(), Some(&KEY), 5),
            LinkKind::Gcs,
            &mut out
        ));
        // The same frame on the other link: a replay.
        assert!(!s.admit(
            &frame(&Heartbeat::default(), Some(&KEY), 5),
            LinkKind::Api,
            &mut out
        ));
        let st = s.stats();
        assert_eq!(
            (
                st.unsigned_refused,
                st.bad_signature,
                st.accepted_signed,
                st.replayed
            ),
            (1, 1, 1, 1)
        );
        assert!(out.is_empty());
    }

    #[test]
    fn setup_signing_needs_the_current_key_then_rotates_or_turns_off() {
        let mut s = ClientSigning::new(Some(KEY));
        let mut out = Outbox::default();
        out.set_key(Some(KEY), 1);
        // Unsigned, or signed with another key: refused, key kept.
        assert!(!s.admit(&frame(&setup(NEW_KEY, 0), None, 0), LinkKind::Api, &mut out));
        assert!(!s.admit(
            &frame(&setup(NEW_KEY, 0), Some(&NEW_KEY), 10),
            LinkKind::Api,
            &mut out
        ));
        assert_eq!(s.key(), Some(KEY));
        assert_eq!(s.setup_stats().refused_unsigned, 2);
        // Signed with the key: rotated; the answer is signed with the new key.
        let ts = 1_000_000;
        assert!(!s.admit(
            &frame(&setup(NEW_KEY, ts), Some(&KEY), 10),
            LinkKind::Api,
            &mut out
        ));
        assert_eq!(s.key(), Some(NEW_KEY));
        assert_eq!(out.key(), Some(&NEW_KEY));
        assert_eq!(s.observe_time(0), ts);
        // The old key no longer passes; the new one does.
        assert!(!s.admit(
            &frame(&Heartbeat::default(), Some(&KEY), ts + 1),
            LinkKind::Api,
            &mut out
        ));
        assert!(s.admit(
            &frame(&Heartbeat::default(), Some(&NEW_KEY), ts + 1),
            LinkKind::Api,
            &mut out
        ));
        // An all-zero key needs timestamp 0; with it, signing goes off.
        assert!(!s.admit(
            &frame(&setup(SecretKey::new([0; 32]), 5), Some(&NEW_KEY), ts + 2),
            LinkKind::Api,
            &mut out
        ));
        assert_eq!(s.key(), Some(NEW_KEY));
        assert!(!s.admit(
            &frame(&setup(SecretKey::new([0; 32]), 0), Some(&NEW_KEY), ts + 3),
            LinkKind::Api,
            &mut out
        ));
        assert_eq!(s.key(), None);
        assert_eq!(out.key(), None);
        assert!(s.admit(
            &frame(&Heartbeat::default(), None, 0),
            LinkKind::Api,
            &mut out
        ));
        let st = s.setup_stats();
        assert_eq!(
            (st.key_replaced, st.turned_off, st.refused_invalid),
            (1, 1, 1)
        );
        assert_eq!(
            replies(&out),
            [
                (
                    true,
                    "SETUP_SIGNING refused: not signed with the key".into()
                ),
                (
                    true,
                    "SETUP_SIGNING refused: not signed with the key".into()
                ),
                (true, "Signing key replaced".into()),
                (
                    true,
                    "SETUP_SIGNING refused: zero key needs timestamp 0".into()
                ),
                (false, "Signing off: frames accepted unsigned".into()),
            ]
        );
    }
}
