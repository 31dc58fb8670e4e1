//! The firmware's whole tick allocates nothing once running, transport I/O included: the
//! executive (decode, commander, reference, controller, mixer, diagnostics, encode, send) on
//! its own thread, flying Example 4 in lockstep against the real simulator bridge on another
//! thread, over UDP (zero) and over iceoryx2 (one, inside iceoryx2's sample loan). The counting allocator counts per thread, so only the
//! firmware thread's allocations are measured, over ≥ 10 000 ticks after a warm-up.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use cbfly_link::transport::{open, Role, TransportSpec};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::executive::{Executive, Timing};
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
    let scenario_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../host-sim/scenarios/example4-quadrotor-dfl.toml");
    let mut scenario = Scenario::load(&scenario_path).unwrap();
    scenario.ticks = 12_000;
    let done = Arc::new(AtomicBool::new(false));
    let done_fw = done.clone();
    let fw = std::thread::spawn(move || {
        let mut link = open(&spec, Role::Firmware).unwrap();
        let mut exec = Executive::new(Autopilot::new(), Timing::Lockstep, true);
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
        (allocs, measured)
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
    let (allocs, measured) = fw.join().unwrap();
    assert!(run.error.is_none(), "{tag}: {:?}", run.error);
    assert!(measured >= MEASURED_TICKS);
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
