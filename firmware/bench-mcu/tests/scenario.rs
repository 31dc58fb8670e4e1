//! The measured runs on the host, one per obstacle count: the set-up arms the DFL quadrotor in
//! AUTO.MISSION, every tick answers with one HIL_ACTUATOR_CONTROLS for its time with every
//! reported sphere in the table, and the barrier filter acts on part of the run (the
//! workload the stack and instruction figures are measured on). The datagrams fit the
//! scenario's buffer, and the 8-obstacle one the sized image's receive buffer.

use cbfly_bench_mcu::firmware::{Firmware, RX_BUFFER_BYTES};
use cbfly_bench_mcu::scenario::{
    obstacle_ned, tick_time_us, Scenario, DATAGRAM_BYTES, OBSTACLE_COUNTS, SETUP_STEPS,
};
use cbfly_link::messages::HilActuatorControls;
use cbfly_link::FrameParser;
use cbfly_runtime::commander::Mode;
use cbfly_runtime::obstacles::MAX_OBSTACLES;
use cbfly_runtime::params::{Id, Params};

/// The actuator messages in `bytes`.
fn actuators(bytes: &[u8]) -> Vec<HilActuatorControls> {
    let mut v = Vec::new();
    FrameParser::new().push(bytes, |f| v.extend(f.decode::<HilActuatorControls>()));
    v
}

/// Ticks with the filter active over the 600-tick run with `n` obstacles; asserts the run
/// flew as the measurement assumes.
fn fly(n: usize) -> u32 {
    let mut fw = Firmware::new();
    let mut sim = Scenario::new(n);
    assert_eq!(sim.obstacles(), n);
    for step in 0..SETUP_STEPS {
        let (d, now) = sim.setup(step);
        assert_eq!(fw.cycle(d, now).ticks, 0);
        fw.clear_sent();
    }
    assert!(fw.autopilot().commander().armed);
    assert_eq!(fw.autopilot().commander().mode, Mode::Mission);

    let ticks = 600;
    let mut active = 0;
    for k in 0..ticks {
        let (d, t_us) = sim.tick(k);
        assert!(d.len() <= DATAGRAM_BYTES);
        let c = fw.cycle(d, t_us);
        assert_eq!(c.ticks, 1, "{n} obstacles, tick {k}");
        let diag = c.diag.expect("a tick ran");
        assert_eq!(diag.obstacles as usize, n, "tick {k}");
        // Armed (0x100) in AUTO (main mode 4).
        assert_eq!(diag.mode, 0x104, "tick {k}");
        active += u32::from(diag.filter_active);
        let a = actuators(fw.sent());
        assert_eq!(a.len(), 1, "tick {k}");
        assert_eq!(a[0].time_usec, t_us);
        assert!(a[0].controls[..4].iter().all(|u| u.is_finite()));
        fw.clear_sent();
    }
    assert_eq!(tick_time_us(ticks - 1), 1_000_000 + 599_000);
    // Free flight first, then the filter holds the vehicle off the first obstacle.
    assert!(
        active > ticks / 4,
        "{n} obstacles: the filter acted on {active} ticks only"
    );
    assert!(
        active < ticks * 3 / 4,
        "{n} obstacles: the filter acted on {active} ticks"
    );
    eprintln!("{n} obstacles: filter active on {active} of {ticks} ticks");
    active
}

#[test]
fn every_count_arms_ticks_and_engages_the_filter_on_the_first_sphere() {
    assert_eq!(OBSTACLE_COUNTS, [1, 8, 32]);
    assert!(OBSTACLE_COUNTS.iter().all(|&n| n <= MAX_OBSTACLES));
    let active: Vec<u32> = OBSTACLE_COUNTS.iter().map(|&n| fly(n)).collect();
    // The first sphere is the one that engages the filter; the others are too far for it
    // to act on them, so the counts differ by a few ticks at most.
    let (lo, hi) = (active.iter().min().unwrap(), active.iter().max().unwrap());
    assert!(hi - lo <= 10, "filter active ticks by count: {active:?}");
}

#[test]
fn the_datagrams_fit_their_buffers() {
    let len = |n: usize| Scenario::new(n).tick(0).0.len();
    assert!(len(8) <= RX_BUFFER_BYTES, "{} B", len(8));
    assert!(len(32) > RX_BUFFER_BYTES, "{} B", len(32));
    assert!(len(32) <= DATAGRAM_BYTES, "{} B", len(32));
    // One OBSTACLE_DISTANCE_3D frame of the same length more per sphere.
    let report = (len(8) - len(1)) / 7;
    assert_eq!(len(8) - len(1), 7 * report);
    assert_eq!(len(32) - len(8), 24 * report);
    eprintln!(
        "datagram: 8 obstacles {} B, 32 obstacles {} B",
        len(8),
        len(32)
    );
}

#[test]
fn the_vehicle_starts_outside_every_working_band_and_the_spheres_are_apart() {
    let p = Params::default();
    let working_m = p.get(Id::CBF_DELTA1).sqrt();
    let (start, _) = cbfly_bench_mcu::scenario::helix_ned(0.0);
    let centres: Vec<_> = (0..MAX_OBSTACLES).map(obstacle_ned).collect();
    for (i, c) in centres.iter().enumerate() {
        assert!(
            (c - start).norm() > working_m,
            "sphere {i} at {:.2} m",
            (c - start).norm()
        );
        for (j, d) in centres.iter().enumerate().skip(i + 1) {
            assert!((c - d).norm() > 0.5, "spheres {i} and {j}");
        }
    }
    // The first layer is the first 8, at the start's height.
    assert_eq!(obstacle_ned(3).z, start.z);
    assert!(obstacle_ned(8).z < start.z - 2.0 * working_m);
}
