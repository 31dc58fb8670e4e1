//! The control computations of a tick allocate nothing: references, the prefilter, the tracking
//! laws and the barrier filter over a full obstacle table, in f32 (the MCU's type) and f64, over
//! ≥ 10 000 ticks, counted by a per-thread counting allocator. A positive control shows that the
//! counter sees an allocation when there is one.

use cbfly_core::barrier::{BarrierFilter, BarrierGains, Obstacle, ObstacleTable};
use cbfly_core::reference::helix::Helix;
use cbfly_core::reference::prefilter::{Setpoint, SetpointPrefilter};
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::Reference;
use cbfly_core::tracking::{ChainTracking, YawTracking};
use cbfly_core::Vector3;
use cbfly_sim::plant::double_integrator::{DoubleIntegrator, PointMassState};
use cbfly_tests::alloc_counter::{allocations_during, CountingAllocator};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

const TICKS: usize = 20_000;

/// A 4th-order chain (the DFL quadrotor's) in f32 against 32 obstacles, fed by the helix and by
/// the setpoint prefilter in turn; the chain is advanced exactly with the filtered snap.
#[test]
fn order4_tick_in_f32_allocates_nothing() {
    // Start-up: everything the tick touches is built here.
    let helix = Helix::new(
        Vector3::new(0.0f32, 0.0, -2.0),
        2.0,
        0.5,
        0.0,
        -0.5,
        YawMode::Tangent { offset_rad: 0.0 },
    )
    .unwrap();
    let mut prefilter = SetpointPrefilter::new(2.0f32, 3.0, 1e-3).unwrap();
    prefilter
        .reset(Vector3::new(0.0, 0.0, -1.0), Vector3::zeros(), 0.0)
        .unwrap();
    let mut table: ObstacleTable<f32, 32> = ObstacleTable::new();
    for i in 0..32 {
        let a = i as f32 * 0.4;
        let c = Vector3::new(2.0 * a.cos(), 2.0 * a.sin(), -2.0 - 0.2 * i as f32);
        table.push(Obstacle::sphere(c, 0.3, 0.8).unwrap()).unwrap();
    }
    let filter = BarrierFilter::new(BarrierGains::remark4(0.05f32, 8.0).unwrap(), 0.3).unwrap();
    let tracking = ChainTracking::<f32, 4>::critically_damped(2.0).unwrap();
    let yaw = YawTracking::from_double_pole(3.0f32).unwrap();
    let dt = 1e-3f32;
    let mut z = [
        Vector3::new(0.5f32, -0.5, -1.7),
        Vector3::zeros(),
        Vector3::zeros(),
        Vector3::zeros(),
    ];
    let (mut psi, mut psi_rate) = (0.0f32, 0.0f32);
    let mut engaged = 0usize;

    let ((), allocations) = allocations_during(|| {
        for k in 0..TICKS {
            let t = k as f32 * dt;
            let reference = if k < TICKS / 2 {
                helix.sample(t)
            } else {
                if k % 50 == 0 {
                    let target = Vector3::new(1.0, (k as f32 * 1e-3).sin(), -2.0);
                    let _ = prefilter.set_setpoint(&Setpoint::position(target).with_yaw(0.5));
                }
                prefilter.step();
                prefilter.sample()
            };
            let u_star = tracking.command(&reference, &z);
            let out = filter.apply(&z, u_star, table.as_slice());
            if out.diagnostics.filter_active {
                engaged += 1;
            }
            let yaw_acc = yaw.command(&reference, psi, psi_rate);
            // Exact step of the chain with the snap held.
            let w = out.command;
            z[0] += z[1] * dt
                + z[2] * (dt * dt / 2.0)
                + z[3] * (dt * dt * dt / 6.0)
                + w * (dt.powi(4) / 24.0);
            z[1] += z[2] * dt + z[3] * (dt * dt / 2.0) + w * (dt * dt * dt / 6.0);
            z[2] += z[3] * dt + w * (dt * dt / 2.0);
            z[3] += w * dt;
            psi += psi_rate * dt;
            psi_rate += yaw_acc * dt;
        }
    });
    assert_eq!(allocations, 0, "{allocations} allocations in {TICKS} ticks");
    assert!(
        engaged > 0,
        "the filter never engaged: the test would not exercise it"
    );
    assert!(z.iter().all(|v| v.iter().all(|x| x.is_finite())));
}

/// Example 1's loop in f64 (ellipse-free: a hold point behind the obstacles), plant included.
#[test]
fn order2_closed_loop_in_f64_allocates_nothing() {
    let mut table: ObstacleTable<f64, 8> = ObstacleTable::new();
    for i in 0..5 {
        let c = Vector3::new(2.0 + 4.0 * i as f64, 0.3 * i as f64, 0.0);
        table.push(Obstacle::sphere(c, 0.5, 3.0).unwrap()).unwrap();
    }
    let filter = BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.5).unwrap();
    let tracking = ChainTracking::second_order(100.0, 30.0).unwrap();
    let goal = cbfly_core::reference::hold::Hold::new(Vector3::new(25.0, 1.0, 0.0), 0.0).unwrap();
    let mut state = PointMassState::at_rest(Vector3::zeros());
    let mut engaged = 0usize;
    let ((), allocations) = allocations_during(|| {
        for k in 0..TICKS {
            let r = goal.sample(k as f64 * 1e-3);
            let z = state.chain();
            let out = filter.apply(&z, tracking.command(&r, &z), table.as_slice());
            engaged += usize::from(out.diagnostics.filter_active);
            state = DoubleIntegrator.step(&state, &out.command, 1e-3);
        }
    });
    assert_eq!(allocations, 0);
    assert!(engaged > 0);
}

/// Every example's whole in-process tick — reference, controller (DFL with its compensator,
/// hierarchical with the attitude loop, unicycle, point mass), mixer, plant and the record —
/// over 10,000 ticks after start-up.
#[test]
fn every_example_tick_in_process_allocates_nothing() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../host-sim/scenarios");
    for name in [
        "example1-point-mass",
        "example2-unicycle",
        "example3-quadrotor-hierarchical",
        "example4-quadrotor-dfl",
    ] {
        let scenario =
            cbfly_sim::scenario::Scenario::load(&dir.join(format!("{name}.toml"))).unwrap();
        let mut lp = cbfly_sim::closed_loop::new_loop(&scenario).unwrap();
        let mut active = 0usize;
        let mut last = cbfly_sim::closed_loop::Record::default();
        let ((), allocations) = allocations_during(|| {
            for k in 0..10_000 {
                last = lp.tick(k);
                active += usize::from(last.filter_active);
            }
        });
        assert_eq!(allocations, 0, "{name}");
        // The ticks did real work: the vehicle moved and (within 10 s) met an obstacle.
        assert!(last.pos_ned_m.iter().all(|x| x.is_finite()), "{name}");
        assert!(active > 0, "{name}: the filter never acted");
    }
}

/// The DFL quadrotor and the hierarchical controller with the mixer in f32 (the MCU's type),
/// along the helix with the state taken from the reference through the DFL's inverse map.
#[test]
fn quadrotor_controllers_in_f32_allocate_nothing() {
    use cbfly_core::control::dfl::{state_from_flat, DflController};
    use cbfly_core::control::hierarchical::{HierarchicalConfig, HierarchicalController};
    use cbfly_core::control::mixer::Mixer;
    use cbfly_core::vehicle::QuadParams;

    let quad = QuadParams::diagonal(0.6f32, Vector3::new(8e-4, 8e-4, 1.4e-3), 9.81).unwrap();
    let dfl = DflController::example4(quad).unwrap();
    let hier = HierarchicalController::new(HierarchicalConfig::example3(quad).unwrap()).unwrap();
    let mixer = Mixer::quad_x(0.11f32, 5.9, 0.016).unwrap();
    let helix = Helix::new(
        Vector3::new(0.0f32, 0.0, -1.0),
        2.0,
        0.5,
        0.0,
        -0.5,
        YawMode::Tangent { offset_rad: 0.0 },
    )
    .unwrap();
    let mut table: ObstacleTable<f32, 32> = ObstacleTable::new();
    for i in 0..32 {
        let a = i as f32 * 0.4;
        let c = Vector3::new(2.3 * a.cos(), 2.3 * a.sin(), -1.0 - 0.25 * i as f32);
        table.push(Obstacle::sphere(c, 0.3, 0.8).unwrap()).unwrap();
    }
    let (mut motors, mut active) = (0.0f32, 0usize);
    let ((), allocations) = allocations_during(|| {
        for k in 0..TICKS {
            let r = helix.sample(k as f32 * 1e-3);
            let Some((body, mut compensator)) = state_from_flat(&quad, &r) else {
                continue;
            };
            let d = dfl.step(&mut compensator, &body, &r, table.as_slice(), 1e-3);
            let m = mixer.mix_command(&d.command);
            compensator.accept_applied(m.applied_thrust_n);
            let h = hier.step(&body, &r, table.as_slice());
            let m2 = mixer.mix_command(&h.command);
            motors += m.motor_commands[0] + m2.motor_commands[1];
            active += usize::from(d.filter.filter_active || h.filter.filter_active);
        }
    });
    assert_eq!(allocations, 0);
    assert!(motors.is_finite() && motors > 0.0);
    assert!(active > 0);
}

/// Positive control: the counter sees a heap allocation.
#[test]
fn the_counter_sees_an_allocation() {
    let (v, allocations) = allocations_during(|| std::hint::black_box(vec![1u8, 2, 3]));
    assert_eq!(v.len(), 3);
    assert!(allocations >= 1);
}
