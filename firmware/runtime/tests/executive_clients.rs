//! The executive serves PX4-style client links over real loopback sockets (docs/interop.md
//! §1): streams and HEARTBEATs go to the link's default remote, a request is answered to the
//! client that sent it and to no other, and each link numbers its frames on its own.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use cbfly_link::consts::mav_cmd;
use cbfly_link::messages::{AutopilotVersion, CommandAck, CommandLong, Heartbeat};
use cbfly_link::transport::{ClientSocket, UdpTransport};
use cbfly_link::{encode, Frame, FrameParser, Header, Message, MAX_FRAME_LEN};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::executive::{ClientLink, Executive, Timing};
use cbfly_runtime::streams::LinkKind;

fn loopback() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 0))
}

fn listener() -> UdpSocket {
    let s = UdpSocket::bind(loopback()).unwrap();
    s.set_nonblocking(true).unwrap();
    s
}

/// Every frame that has arrived on `s`.
fn drain(s: &UdpSocket) -> Vec<Frame> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let mut p = FrameParser::new();
    while let Ok(n) = s.recv(&mut buf) {
        p.push(&buf[..n], |f| out.push(*f));
    }
    out
}

fn request_version(s: &UdpSocket, to: SocketAddr) {
    let mut f = [0u8; MAX_FRAME_LEN];
    let n = encode(
        Header {
            system_id: 245,
            component_id: 190,
            sequence: 0,
        },
        &CommandLong {
            target_system: 1,
            target_component: 1,
            command: mav_cmd::REQUEST_MESSAGE,
            param1: AutopilotVersion::ID as f32,
            ..Default::default()
        },
        &mut f,
    );
    s.send_to(&f[..n], to).unwrap();
}

#[test]
fn client_links_stream_to_their_remote_and_answer_only_the_asker() {
    let (mut sim, sim_addr) = UdpTransport::bind_sim(loopback()).unwrap();
    let mut fw = UdpTransport::connect_fw(sim_addr).unwrap();
    let (api_remote, gcs_remote, other) = (listener(), listener(), listener());
    let api = ClientSocket::bind(loopback(), api_remote.local_addr().unwrap()).unwrap();
    let gcs = ClientSocket::bind(loopback(), gcs_remote.local_addr().unwrap()).unwrap();
    let api_addr = api.local_addr().unwrap();
    let mut exec = Executive::new(Autopilot::new(), Timing::Lockstep, true);
    exec.add_client_link(ClientLink::new(LinkKind::Api, api));
    exec.add_client_link(ClientLink::new(LinkKind::Gcs, gcs));

    // The API client asks from its listening socket, another client from elsewhere.
    request_version(&api_remote, api_addr);
    let (mut at_api, mut at_gcs, mut at_other) = (Vec::new(), Vec::new(), Vec::new());
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until
        && !(at_api
            .iter()
            .any(|f: &Frame| f.message_id == CommandAck::ID)
            && at_gcs.iter().any(|f: &Frame| f.message_id == Heartbeat::ID))
    {
        exec.lockstep_once(&mut fw, Duration::from_millis(10))
            .unwrap();
        at_api.extend(drain(&api_remote));
        at_gcs.extend(drain(&gcs_remote));
        at_other.extend(drain(&other));
    }
    let _ = &mut sim;
    // HEARTBEATs on both links, to their default remotes.
    for frames in [&at_api, &at_gcs] {
        assert!(frames.iter().any(|f| f.message_id == Heartbeat::ID));
    }
    // The answer reached the asker on the API link, and only there.
    let ack = at_api
        .iter()
        .find_map(|f| f.decode::<CommandAck>())
        .expect("an ACK to the asker");
    assert_eq!((ack.result, ack.target_system), (0, 245));
    assert!(at_api.iter().any(|f| f.message_id == AutopilotVersion::ID));
    assert!(!at_gcs.iter().any(|f| f.message_id == CommandAck::ID));
    assert!(at_other.is_empty());
    // A second client on the API link gets its own answer.
    request_version(&other, api_addr);
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until
        && !at_other
            .iter()
            .any(|f: &Frame| f.message_id == CommandAck::ID)
    {
        exec.lockstep_once(&mut fw, Duration::from_millis(10))
            .unwrap();
        at_other.extend(drain(&other));
    }
    assert!(at_other.iter().any(|f| f.message_id == CommandAck::ID));
    // Each link numbers its own frames from 0.
    assert_eq!(at_api[0].header.sequence, 0);
    assert_eq!(at_gcs[0].header.sequence, 0);
}
