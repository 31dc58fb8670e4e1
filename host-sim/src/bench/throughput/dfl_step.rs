//! The DFL quadrotor's control step in either precision, for timing its cost against the
//! number of obstacles: the core's `DflController::step` (4th-order tracking, the order-4
//! barrier filter over every obstacle of the slice, dynamic feedback linearisation, the thrust
//! compensator) then the X-quad `Mixer`, the applied thrust fed back to the compensator — what
//! the firmware's tick runs for this airframe between the reference and the actuator message.
//!
//! Built from a DFL scenario's parameters exactly as the reference loop builds its f64
//! controller (`closed_loop::quadrotor`), here generic in the float type so that the same
//! controller runs in f32 (the firmware's) and f64 (the reference loop's). The obstacle set
//! for a count N ([`obstacle_set`]) is the scenario's own obstacles (the first N of them) and
//! then spheres far from the flight (25–60 m away), which the filter evaluates every tick like
//! any other but which never become active.

use cbfly_core::barrier::{BarrierFilter, BarrierGains, BarrierOptions, Braking, Obstacle};
use cbfly_core::control::dfl::{DflController, DflLimits, ThrustCompensator};
use cbfly_core::control::mixer::Mixer;
use cbfly_core::error::ParamError;
use cbfly_core::real::lit;
use cbfly_core::reference::ReferenceSample;
use cbfly_core::tracking::{ChainTracking, YawTracking};
use cbfly_core::vehicle::{QuadParams, RigidBodyState};
use cbfly_core::Real;
use nalgebra::{Matrix3, Vector3};

use crate::closed_loop::quadrotor::{dfl_gains, plant_params};
use crate::scenario::{Airframe, Scenario};

/// One control step's parts (module header).
pub struct DflStep<T: Real> {
    controller: DflController<T>,
    mixer: Mixer<T>,
    dt_s: T,
}

fn cast3<T: Real>(v: &Vector3<f64>) -> Vector3<T> {
    v.map(lit::<T>)
}

/// The scenario's resolved barrier options in `T`.
fn options<T: Real>(o: &BarrierOptions<f64>) -> Result<BarrierOptions<T>, String> {
    let braking = if o.braking.is_on() {
        Braking::new(lit::<T>(o.braking.accel_m_s2()))
            .and_then(|b| b.with_reaction_s(lit::<T>(o.braking.reaction_s())))
            .map_err(|e| format!("braking: {e}"))?
    } else {
        Braking::off()
    };
    Ok(BarrierOptions {
        braking,
        active_rule: o.active_rule,
        approach_rate_per_s: lit::<T>(o.approach_rate_per_s),
    })
}

impl<T: Real> DflStep<T> {
    /// The controller and mixer of a `quadrotor-dfl` scenario.
    pub fn from_scenario(s: &Scenario) -> Result<Self, String> {
        if s.airframe != Airframe::QuadrotorDfl {
            return Err(format!("{}: not a DFL quadrotor", s.file.name));
        }
        let f = &s.file;
        fn err(what: &'static str) -> impl Fn(ParamError) -> String {
            move |e| format!("{what}: {e}")
        }
        let v = f.vehicle.as_ref().ok_or("no [vehicle]")?;
        let g = f.guards.as_ref().ok_or("no [guards]")?;
        let p = plant_params(v);
        let inertia: Matrix3<T> = p.inertia_frd_kg_m2.map(lit::<T>);
        let quad = QuadParams::new(lit(p.mass_kg), inertia, lit(p.gravity_m_s2))
            .map_err(err("vehicle"))?;
        let mixer = Mixer::quad_x(
            lit(p.arm_length_m),
            lit(p.max_rotor_thrust_n()),
            lit(p.yaw_moment_ratio_m()),
        )
        .map_err(err("mixer"))?;
        let poles = f.tracking.poles_rad_s.ok_or("no tracking.poles_rad_s")?;
        let tracking =
            ChainTracking::from_real_poles(poles.map(lit::<T>)).map_err(err("tracking"))?;
        let yaw =
            YawTracking::from_double_pole(lit(f.tracking.yaw_lambda_rad_s)).map_err(err("yaw"))?;
        let gains64 = dfl_gains(&f.barrier, "for the bench").map_err(|e| e.message)?;
        let gains = BarrierGains::new(gains64.as_array().map(lit::<T>)).map_err(err("barrier"))?;
        let opts = options::<T>(&s.safety.options)?;
        let filter = BarrierFilter::new(gains, lit(f.barrier.blend_band_m2))
            .and_then(|b| b.with_options(opts))
            .map_err(err("barrier"))?;
        let mut limits = DflLimits::for_vehicle(&quad);
        limits.max_nominal_snap_m_s4 =
            lit(f.tracking.max_nominal.ok_or("no tracking.max_nominal")?);
        limits.min_thrust_n = lit(g.min_thrust_n);
        limits.max_thrust_n = lit(g.max_thrust_n.unwrap_or(4.0 * p.max_rotor_thrust_n()));
        limits.max_tilt_rad = lit(g.max_tilt_deg.to_radians());
        let controller =
            DflController::new(quad, tracking, yaw, filter, limits).map_err(err("dfl"))?;
        Ok(Self {
            controller,
            mixer,
            dt_s: lit(s.dt_s),
        })
    }

    /// The compensator engaged at `state` (thrust and thrust rate the state implies).
    pub fn engage(&self, state: &RigidBodyState<T>) -> ThrustCompensator<T> {
        self.controller.engage(state)
    }

    /// One step: the motor commands.
    #[inline]
    pub fn step(
        &self,
        compensator: &mut ThrustCompensator<T>,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
    ) -> [T; 4] {
        let out = self
            .controller
            .step(compensator, state, reference, obstacles, self.dt_s);
        let mix = self.mixer.mix_command(&out.command);
        compensator.accept_applied(mix.applied_thrust_n);
        mix.motor_commands
    }
}

/// `n` obstacles: the scenario's first `n`, then far spheres (module header) with the first
/// obstacle's δ, δ₁.
pub fn obstacle_set<T: Real>(s: &Scenario, n: usize) -> Result<Vec<Obstacle<T>>, String> {
    let first = s.obstacles.first().ok_or("the scenario has no obstacle")?;
    let (d, d1) = (first.obstacle.delta_m2(), first.obstacle.delta1_m2());
    let mut out = Vec::with_capacity(n);
    for o in s.obstacles.iter().take(n) {
        let b = &o.obstacle;
        out.push(
            Obstacle::new(
                b.shape(),
                cast3(&b.center_ned_m()),
                lit(b.delta_m2()),
                lit(b.delta1_m2()),
            )
            .map_err(|e| format!("obstacle: {e}"))?,
        );
    }
    // A golden-angle spiral on rings 25–60 m from the origin, 0–20 m up: far from every
    // example's path, and distinct.
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    for i in 0..n.saturating_sub(out.len()) {
        let k = i as f64;
        let radius_m = 25.0 + 5.0 * (i % 8) as f64;
        let center = Vector3::new(
            radius_m * (golden * k).cos(),
            radius_m * (golden * k).sin(),
            -2.5 * (i % 9) as f64,
        );
        out.push(
            Obstacle::sphere(cast3(&center), lit(d), lit(d1))
                .map_err(|e| format!("obstacle: {e}"))?,
        );
    }
    Ok(out)
}

/// The f32 state and reference sample in `T`.
pub fn cast_inputs<T: Real>(
    state: &RigidBodyState<f32>,
    r: &ReferenceSample<f32>,
) -> (RigidBodyState<T>, ReferenceSample<T>) {
    let v = |v: &Vector3<f32>| v.map(|x| lit::<T>(f64::from(x)));
    let q = state
        .world_from_body
        .into_inner()
        .coords
        .map(|x| lit::<T>(f64::from(x)));
    let state = RigidBodyState {
        pos_ned_m: v(&state.pos_ned_m),
        vel_ned_m_s: v(&state.vel_ned_m_s),
        world_from_body: nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q)),
        rate_frd_rad_s: v(&state.rate_frd_rad_s),
    };
    let s = |x: f32| lit::<T>(f64::from(x));
    let r = ReferenceSample {
        pos_ned_m: v(&r.pos_ned_m),
        vel_ned_m_s: v(&r.vel_ned_m_s),
        acc_ned_m_s2: v(&r.acc_ned_m_s2),
        jerk_ned_m_s3: v(&r.jerk_ned_m_s3),
        snap_ned_m_s4: v(&r.snap_ned_m_s4),
        yaw_rad: s(r.yaw_rad),
        yaw_rate_rad_s: s(r.yaw_rate_rad_s),
        yaw_acc_rad_s2: s(r.yaw_acc_rad_s2),
    };
    (state, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example4() -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios/example4-quadrotor-dfl.toml");
        Scenario::load(&path).unwrap()
    }

    #[test]
    fn obstacle_sets_keep_the_scenarios_and_add_far_distinct_spheres() {
        let s = example4();
        let one: Vec<Obstacle<f64>> = obstacle_set(&s, 1).unwrap();
        assert_eq!(one.len(), 1);
        assert_eq!(
            one[0].center_ned_m(),
            s.obstacles[0].obstacle.center_ned_m()
        );
        let many: Vec<Obstacle<f32>> = obstacle_set(&s, 256).unwrap();
        assert_eq!(many.len(), 256);
        for (i, o) in many.iter().enumerate().skip(s.obstacles.len()) {
            assert!(o.center_ned_m().xy().norm() >= 25.0 - 1e-3, "obstacle {i}");
            for p in &many[..i] {
                assert!(
                    (o.center_ned_m() - p.center_ned_m()).norm() > 0.1,
                    "obstacle {i}"
                );
            }
        }
    }

    #[test]
    fn far_obstacles_do_not_change_the_command() {
        let s = example4();
        let step = DflStep::<f64>::from_scenario(&s).unwrap();
        let state = RigidBodyState::at_rest(Vector3::new(2.5, -0.5, -0.7), 0.0);
        let r = ReferenceSample::at_rest(Vector3::new(2.0, 0.0, -1.0), 0.0);
        let mut c1 = step.engage(&state);
        let mut c2 = c1;
        let few = obstacle_set(&s, s.obstacles.len()).unwrap();
        let many = obstacle_set(&s, 64).unwrap();
        let a = step.step(&mut c1, &state, &r, &few);
        let b = step.step(&mut c2, &state, &r, &many);
        assert_eq!(a, b);
        assert!(a.iter().all(|m| (0.0..=1.0).contains(m)));
    }
}
