//! Helpers shared by the runtime's tests: frames in, frames out.
#![allow(dead_code)]

use cbfly_link::messages::Statustext;
use cbfly_link::{encode, Frame, FrameParser, Header, Message, MAX_FRAME_LEN};
use cbfly_runtime::outbox::Outbox;

/// MAVSDK's ids (system 245, component 190).
pub const GCS: (u8, u8) = (245, 190);

/// `m` as the firmware's parser hands it over, sent from `GCS`.
pub fn frame<M: Message>(m: &M) -> Frame {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(
        Header {
            system_id: GCS.0,
            component_id: GCS.1,
            sequence: 0,
        },
        m,
        &mut buf,
    );
    let mut out = None;
    FrameParser::new().push(&buf[..n], |f| out = Some(*f));
    out.expect("one frame")
}

/// The frames queued in `out`.
pub fn frames(out: &Outbox) -> Vec<Frame> {
    let mut v = Vec::new();
    FrameParser::new().push(out.bytes(), |f| v.push(*f));
    v
}

/// The STATUSTEXTs queued in `out`.
pub fn texts(out: &Outbox) -> Vec<String> {
    frames(out)
        .iter()
        .filter_map(|f| f.decode::<Statustext>())
        .map(|t| {
            let end = t.text.iter().position(|&b| b == 0).unwrap_or(50);
            String::from_utf8_lossy(&t.text[..end]).into_owned()
        })
        .collect()
}
