//! The firmware's whole tick allocates nothing once running, transport I/O included: the
//! executive (decode, commander, reference, controller, mixer, diagnostics, encode, send) on
//! its own thread, flying Example 4 in lockstep against the real simulator bridge on another
//! thread, over UDP (zero), over UDP while the client links stream to their remotes and
//! answer a client that sends setpoints and requests all along (zero), the same with MAVLink 2
//! signing required and the client signing every frame (zero), and over iceoryx2
//! (one, inside iceoryx2's sample loan). The counting allocator counts per thread, so only the
//! firmware thread's allocations are measured, over ≥ 10 000 ticks after a warm-up.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use cbfly_link::signing::SecretKey;
use cbfly_link::transport::ClientSocket;
use cbfly_link::transport::{open, Role, TransportSpec};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::executive::{ClientLink, Executive, Timing};
use cbfly_runtime::streams::LinkKind;
use cbfly_sim::scenario::Scenario;
use cbfly_sim::sitl::bridge::{self, Firmware, SitlOptions};
use cbfly_tests::alloc_counter::{allocations_during, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const WARM_UP_TICKS: u32 = 500;
const MEASURED_TICKS: u32 = 10_000;

/// `per_tick`: allocations allowed per tick inside the transport (iceoryx2 0.10's
/// `Publisher::loan_uninit` allocates one `Arc` per sample it loans; the firmware sends one
/// burst per tick).
fn fly(spec: TransportSpec, sim_spec: TransportSpec, tag: &str, per_tick: usize) {
    fly_with(spec, sim_spec, tag, per_tick, false, None)
}

/// The key of the signed variant.
const KEY: SecretKey = SecretKey::new([0x3c; 32]);

/// A client on the firmware's API link: every 5 ms a setpoint and a REQUEST_MESSAGE, and
/// whatever the firmware streams read and dropped, until `done`; each frame signed with `key`
/// (link id 7) when there is one.
fn client(
    api: std::net::SocketAddr,
    listener: std::net::UdpSocket,
    done: Arc<AtomicBool>,
    key: Option<SecretKey>,
) {
    use cbfly_link::messages::{CommandLong, SetPositionTargetLocalNed};
    use cbfly_link::signing::{sign_in_place, timestamp_from_unix_us};
    use cbfly_link::{encode, Header, MAX_FRAME_LEN};
    let unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    let mut timestamp = timestamp_from_unix_us(unix_us);
    let mut sign = |f: &mut [u8; MAX_FRAME_LEN], n: usize| match &key {
        Some(k) => {
            timestamp += 1;
            sign_in_place(f, n, k, 7, timestamp).unwrap()
        }
        None => n,
    };
    listener.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 65536];
    let mut f = [0u8; MAX_FRAME_LEN];
    let h = Header {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    while !done.load(Ordering::Relaxed) {
        let n = encode(
            h,
            &SetPositionTargetLocalNed {
                target_system: 1,
                target_component: 1,
                coordinate_frame: 1,
                type_mask: 2552,
                z: -2.0,
                ..Default::default()
            },
            &mut f,
        );
        let n = sign(&mut f, n);
        let _ = listener.send_to(&f[..n], api);
        let n = encode(
            h,
            &CommandLong {
                target_system: 1,
                target_component: 1,
                command: 512,
                param1: 32.0,
                ..Default::default()
            },
            &mut f,
        );
        let n = sign(&mut f, n);
        let _ = listener.send_to(&f[..n], api);
        while listener.recv(&mut buf).is_ok() {}
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn fly_with(
    spec: TransportSpec,
    sim_spec: TransportSpec,
    tag: &str,
    per_tick: usize,
    clients: bool,
    key: Option<SecretKey>,
) {
    let scenario_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../host-sim/scenarios/example4-quadrotor-dfl.toml");
    let mut scenario = Scenario::load(&scenario_path).unwrap();
    scenario.ticks = 12_000;
    let done = Arc::new(AtomicBool::new(false));
    let done_fw = done.clone();
    // With `clients`: the API and ground-station links, each streaming to a listener, and a
    // client thread talking to the API link all along.
    let mut client_thread = None;
    let client_sockets = clients.then(|| {
        let loopback = std::net::SocketAddr::from(([127, 0, 0, 1], 0));
        let api_listener = std::net::UdpSocket::bind(loopback).unwrap();
        let gcs_listener = std::net::UdpSocket::bind(loopback).unwrap();
        let api = ClientSocket::bind(loopback, api_listener.local_addr().unwrap()).unwrap();
        let gcs = ClientSocket::bind(loopback, gcs_listener.local_addr().unwrap()).unwrap();
        let api_addr = api.local_addr().unwrap();
        let d = done.clone();
        client_thread = Some(std::thread::spawn(move || {
            client(api_addr, api_listener, d, key);
            drop(gcs_listener);
        }));
        (api, gcs)
    });
    let fw = std::thread::spawn(move || {
        let mut link = open(&spec, Role::Firmware).unwrap();
        let mut exec = Executive::new(Autopilot::new(), Timing::Lockstep, true);
        if let Some((api, gcs)) = client_sockets {
            exec.add_client_link(ClientLink::new(LinkKind::Api, api));
            exec.add_client_link(ClientLink::new(LinkKind::Gcs, gcs));
        }
        exec.set_signing_key(key);
        let mut ticks = 0u32;
        while ticks < WARM_UP_TICKS {
            ticks += exec
                .lockstep_once(link.as_mut(), Duration::from_millis(20))
                .unwrap();
        }
        let mut measured = 0u32;
        let ((), allocs) = allocations_during(|| {
            while measured < MEASURED_TICKS {
                measured += exec
                    .lockstep_once(link.as_mut(), Duration::from_millis(20))
                    .unwrap();
            }
        });
        // Keep answering until the simulator is done.
        while !done_fw.load(Ordering::Relaxed) {
            exec.lockstep_once(link.as_mut(), Duration::from_millis(5))
                .unwrap();
        }
        (allocs, measured, exec.signing().stats())
    });
    let tlog = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("alloc-{tag}.tlog"));
    let opts = SitlOptions {
        link: Some(sim_spec),
        firmware: Firmware::External,
        realtime: false,
        verbose: false,
        inject_faults_every: None,
    };
    let run = bridge::run(&scenario, &opts, &tlog, &mut |_| {}).unwrap();
    done.store(true, Ordering::Relaxed);
    let (allocs, measured, signing) = fw.join().unwrap();
    if let Some(t) = client_thread {
        t.join().unwrap();
    }
    assert!(run.error.is_none(), "{tag}: {:?}", run.error);
    assert!(measured >= MEASURED_TICKS);
    if key.is_some() {
        // The signed client's frames were verified and accepted, none refused (it sends two
        // frames every 5 ms for as long as the run lasts; 100 is a floor).
        assert!(signing.accepted_signed >= 100, "{tag}: {signing:?}");
        assert_eq!(signing.refused(), 0, "{tag}: {signing:?}");
    }
    // One send per tick, plus the 1 Hz heartbeat's own sends (at most one per 500 ticks here).
    let budget = per_tick * (measured as usize + measured as usize / 500 + 2);
    assert!(
        allocs <= budget,
        "{tag}: the firmware thread allocated {allocs} times in {measured} ticks (budget {budget})"
    );
}

#[test]
fn firmware_tick_over_udp_allocates_nothing() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let spec: TransportSpec = format!("udp:127.0.0.1:{port}").parse().unwrap();
    fly(spec.clone(), spec, "udp", 0);
}

#[test]
fn firmware_tick_with_client_links_serving_a_client_allocates_nothing() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let spec: TransportSpec = format!("udp:127.0.0.1:{port}").parse().unwrap();
    fly_with(spec.clone(), spec, "udp+clients", 0, true, None);
}

#[test]
fn firmware_tick_with_signed_client_links_allocates_nothing() {
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let spec: TransportSpec = format!("udp:127.0.0.1:{port}").parse().unwrap();
    fly_with(spec.clone(), spec, "udp+signed clients", 0, true, Some(KEY));
}

#[test]
fn firmware_tick_over_iceoryx2_allocates_only_iceoryx2s_sample_loan() {
    // Not zero: iceoryx2 0.10 allocates once per published sample (see docs/architecture.md).
    // The test pins it at exactly that, so any allocation of ours would still fail it.
    let spec = TransportSpec::Iceoryx2(format!("cbfly-alloc-{}", std::process::id()));
    fly(
        spec.clone(),
        spec,
        "iceoryx2",
        cbfly_link::transport::shm::ALLOCS_PER_SEND,
    );
}
