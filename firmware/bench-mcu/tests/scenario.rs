//! The measured run on the host: the set-up arms the DFL quadrotor in AUTO.MISSION, every
//! tick answers with one HIL_ACTUATOR_CONTROLS for its time with the 8 obstacles in the
//! table, and the barrier filter acts on part of the run (the workload the stack and
//! instruction figures are measured on).

use cbfly_bench_mcu::firmware::Firmware;
use cbfly_bench_mcu::scenario::{tick_time_us, Scenario, OBSTACLES, SETUP_STEPS};
use cbfly_link::messages::HilActuatorControls;
use cbfly_link::FrameParser;
use cbfly_runtime::commander::Mode;

/// The actuator messages in `bytes`.
fn actuators(bytes: &[u8]) -> Vec<HilActuatorControls> {
    let mut v = Vec::new();
    FrameParser::new().push(bytes, |f| v.extend(f.decode::<HilActuatorControls>()));
    v
}

#[test]
fn the_run_arms_ticks_and_engages_the_filter() {
    let mut fw = Firmware::new();
    let mut sim = Scenario::new();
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
        let c = fw.cycle(d, t_us);
        assert_eq!(c.ticks, 1, "tick {k}");
        let diag = c.diag.expect("a tick ran");
        assert_eq!(diag.obstacles as usize, OBSTACLES, "tick {k}");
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
        "the filter acted on {active} ticks only"
    );
    assert!(active < ticks * 3 / 4, "the filter acted on {active} ticks");
    eprintln!("filter active on {active} of {ticks} ticks");
}
