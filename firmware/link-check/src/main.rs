//! # cbfly-link-check
//!
//! Building a generic `no_std` library for `thumbv7em-none-eabihf` only type-checks it: nothing
//! is code-generated until something instantiates it, and a missing symbol (a `libm` function,
//! `fmodf`, which compiler-builtins does not provide) shows up only at the final link. This
//! binary instantiates every path of the control core in `f32` — the barrier filter of order 2
//! and 4 over a full obstacle table, the tracking laws, every reference, the setpoint
//! prefilter, the four airframe controllers and the mixer — and links it into a bare-metal image with no runtime and no heap. CI builds it
//! with `cargo build --release --target thumbv7em-none-eabihf -p cbfly-link-check`; the image's
//! size is a flash-footprint figure (docs/benchmarks.md). On the host it is an empty program.
#![cfg_attr(target_os = "none", no_std, no_main)]
// `#[no_mangle]` on the reset vector is the one unsafe-code lint this image needs.
#![allow(unsafe_code)]

#[cfg(target_os = "none")]
mod image {
    use cbfly_core::barrier::{BarrierFilter, BarrierGains, Obstacle, ObstacleTable};
    use cbfly_core::control::attitude::AttitudeGains;
    use cbfly_core::control::dfl::DflController;
    use cbfly_core::control::hierarchical::{HierarchicalConfig, HierarchicalController};
    use cbfly_core::control::mixer::Mixer;
    use cbfly_core::control::point_mass::PointMassController;
    use cbfly_core::control::unicycle::{
        SpeedCompensator, UnicycleController, UnicycleLimits, UnicyclePose,
    };
    use cbfly_core::reference::ellipse::Ellipse;
    use cbfly_core::reference::helix::Helix;
    use cbfly_core::reference::hold::Hold;
    use cbfly_core::reference::prefilter::{Setpoint, SetpointPrefilter};
    use cbfly_core::reference::yaw::{wrap_pi, YawMode};
    use cbfly_core::reference::Reference;
    use cbfly_core::tracking::{clamp_norm, ChainTracking, YawTracking};
    use cbfly_core::vehicle::{QuadParams, RigidBodyState};
    use core::hint::black_box;
    use core::panic::PanicInfo;
    use nalgebra::Vector3;

    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        loop {}
    }

    /// Stops on a construction error (the image is linked, not run).
    fn stop<T, E>(_: E) -> T {
        loop {}
    }

    #[inline(never)]
    fn tick(t: f32, x: f32) -> f32 {
        let yaw = YawMode::Tangent { offset_rad: x };
        let helix =
            Helix::new(Vector3::new(x, 0.0, -1.0), 2.0, 0.5, 0.0, -0.5, yaw).unwrap_or_else(stop);
        let ellipse =
            Ellipse::new(Vector3::new(x, 0.0, 0.0), 8.0, 5.0, 0.25, x, yaw).unwrap_or_else(stop);
        let hold = Hold::new(Vector3::new(x, x, x), x).unwrap_or_else(stop);
        let mut prefilter = SetpointPrefilter::<f32>::new(2.0 + x, 3.0, 1e-3).unwrap_or_else(stop);
        let _ = prefilter.reset(Vector3::new(x, 0.0, 0.0), Vector3::zeros(), x);
        let target =
            Setpoint::position_velocity(Vector3::new(1.0, x, 0.0), Vector3::new(x, 0.0, 0.0));
        let _ = prefilter.set_setpoint(&target.with_yaw(t));
        prefilter.step();

        let mut table: ObstacleTable<f32, 32> = ObstacleTable::new();
        for i in 0..32 {
            let c = Vector3::new(x * i as f32, 1.0, -2.0);
            let o = if i % 2 == 0 {
                Obstacle::sphere(c, 0.5, 3.0)
            } else {
                Obstacle::vertical_cylinder(c, 0.5, 3.0)
            };
            let _ = table.push(o.unwrap_or_else(stop));
        }
        let order4 = BarrierFilter::new(BarrierGains::remark4(0.05, 8.0).unwrap_or_else(stop), 0.5)
            .unwrap_or_else(stop);
        let order2 = BarrierFilter::new(BarrierGains::order2(0.05).unwrap_or_else(stop), 0.5)
            .unwrap_or_else(stop);
        let law4 = ChainTracking::<f32, 4>::critically_damped(2.0).unwrap_or_else(stop);
        let law2 = ChainTracking::second_order(100.0, 30.0).unwrap_or_else(stop);
        let yaw_law = YawTracking::from_double_pole(3.0).unwrap_or_else(stop);

        let r4 = helix.sample(t);
        let z4 = [
            Vector3::new(x, t, -1.0),
            Vector3::new(t, 0.0, 0.0),
            Vector3::zeros(),
            Vector3::zeros(),
        ];
        let (u4, _) = clamp_norm(law4.command(&r4, &z4), 40.0);
        let w = order4.apply(&z4, u4, table.as_slice());
        let r2 = ellipse.sample(t);
        let z2 = [Vector3::new(x, t, 0.0), Vector3::new(0.0, t, 0.0)];
        let a = order2.apply(&z2, law2.command(&r2, &z2), table.as_slice());
        let p = prefilter.sample();

        // The airframe controllers and the mixer.
        let quad =
            QuadParams::diagonal(0.6, Vector3::new(8e-4, 8e-4, 1.4e-3), 9.81).unwrap_or_else(stop);
        let body = RigidBodyState::at_rest(Vector3::new(x, t, -1.0), x);
        let dfl = DflController::example4(quad).unwrap_or_else(stop);
        let mut compensator = dfl.engage(&body);
        let d = dfl.step(&mut compensator, &body, &r4, table.as_slice(), 1e-3);
        let mut config = HierarchicalConfig::example3(quad).unwrap_or_else(stop);
        config.attitude = AttitudeGains::from_bandwidth(quad.inertia_frd_kg_m2(), 40.0, 0.9)
            .and_then(|g| g.with_max_rate(17.0))
            .unwrap_or_else(stop);
        let hier = HierarchicalController::new(config).unwrap_or_else(stop);
        let h = hier.step(&body, &r4, table.as_slice());
        let mixer = Mixer::quad_x(0.11, 5.9, 0.016).unwrap_or_else(stop);
        let m1 = mixer.mix_command(&d.command);
        let m2 = mixer.mix_command(&h.command);
        compensator.accept_applied(m1.applied_thrust_n);
        let pm = PointMassController::new(law2, order2, 20.0).step(&z2, &r2, table.as_slice());
        let unicycle = UnicycleController::new(
            law2,
            order2,
            UnicycleLimits {
                min_speed_m_s: 0.1,
                max_speed_m_s: 4.0,
                max_turn_rate_rad_s: 4.0,
                max_nominal_accel_m_s2: 20.0,
            },
        )
        .unwrap_or_else(stop);
        let mut speed = SpeedCompensator::new(x);
        let pose = UnicyclePose {
            pos_ned_m: Vector3::new(x, t, 0.0),
            heading_rad: t,
        };
        let u = unicycle.step(&mut speed, &pose, &r2, table.as_slice(), 1e-3);

        m1.motor_commands[0]
            + m2.motor_commands[3]
            + pm.accel_ned_m_s2.x
            + u.turn_rate_rad_s
            + compensator.thrust_n()
            + w.command.x
            + a.command.y
            + yaw_law.command(&p, x, t)
            + hold.sample(t).yaw_rad
            + wrap_pi(t * x)
            + p.snap_ned_m_s4.z
    }

    /// The reset vector: runs the tick forever on values the optimiser cannot see through.
    #[unsafe(no_mangle)]
    pub extern "C" fn Reset() -> ! {
        let mut acc = 0.0f32;
        let mut t = 0.0f32;
        loop {
            t += 1e-3;
            acc += tick(t, black_box(0.25));
            black_box(acc);
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {}
