//! The firmware's X-quad mixer and the simulator's rotor model agree: motor commands the
//! mixer computes for a (thrust, torque) request produce exactly that wrench on the plant, for
//! the default airframe and for one with a different arm, thrust and drag coefficient. The two
//! are written independently (core vs host-sim); this is the test that their conventions
//! (PX4 quad-X order, spin directions, T = T_max·u²) match.

use cbfly_core::control::mixer::Mixer;
use cbfly_sim::plant::quadrotor::{Quadrotor, QuadrotorParams};
use nalgebra::Vector3;

fn check(params: QuadrotorParams) {
    let plant = Quadrotor::new(params).unwrap();
    let mixer = Mixer::quad_x(
        params.arm_length_m,
        params.max_rotor_thrust_n(),
        params.yaw_moment_ratio_m(),
    )
    .unwrap();
    let hover = params.mass_kg * params.gravity_m_s2;
    let mut worst: f64 = 0.0;
    let mut n = 0;
    // A deterministic sweep of requests around hover; only unsaturated ones are compared.
    for i in 0..2000 {
        let x = |k: u32| ((i as f64 * 0.618_033_988_75 * k as f64).fract() - 0.5) * 2.0;
        let thrust = hover * (1.0 + 0.5 * x(1));
        let torque = Vector3::new(0.8 * x(2), 0.8 * x(3), 0.08 * x(5));
        let out = mixer.mix(thrust, &torque);
        if out.saturated {
            continue;
        }
        n += 1;
        let w = plant.wrench(&plant.rotor_targets_rad_s(&out.motor_commands));
        worst = worst
            .max((w.thrust_n - thrust).abs() / hover)
            .max((w.torque_frd_n_m - torque).norm());
    }
    println!("{n} unsaturated requests, worst mismatch {worst:.3e}");
    assert!(n > 500, "too few unsaturated requests: {n}");
    assert!(worst < 1e-9, "mixer and plant disagree by {worst:e}");
}

#[test]
fn mixer_commands_produce_the_requested_wrench_on_the_plant() {
    check(QuadrotorParams::default());
    check(QuadrotorParams {
        arm_length_m: 0.17,
        thrust_coefficient_n_s2: 2.0e-5,
        drag_torque_coefficient_n_m_s2: 5.0e-7,
        max_rotor_speed_rad_s: 800.0,
        ..QuadrotorParams::default()
    });
}
