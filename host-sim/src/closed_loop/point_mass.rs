//! Example 1's loop: the core's [`PointMassController`] (PD + filter (9)) on the simulator's
//! exact double integrator, whose actuators clip the acceleration to `[point_mass]
//! max_accel_m_s2` when the scenario gives one.

use cbfly_core::barrier::{validate_theorem1, BarrierFilter, BarrierGains, Certificate};
use cbfly_core::control::point_mass::PointMassController;
use cbfly_core::tracking::{clamp_norm, ChainTracking};
use nalgebra::Vector3;

use super::{engage_geometry, true_barrier_margin, ClosedLoop, Record, Steering};
use crate::plant::double_integrator::{DoubleIntegrator, PointMassState};
use crate::scenario::{required, safety, FieldError, Scenario};

/// The point-mass closed loop.
pub struct PointMassLoop<'a> {
    scenario: &'a Scenario,
    controller: PointMassController<f64>,
    limit: f64,
    max_accel_m_s2: f64,
    steering: Steering,
    state: PointMassState,
    envelope_left: bool,
}

/// The second-order tracking law and filter of a scenario (shared with the unicycle and the
/// hierarchical quadrotor), with the scenario's braking term.
pub fn second_order_parts(
    scenario: &Scenario,
) -> Result<(ChainTracking<f64, 2>, BarrierFilter<f64, 2>, f64), FieldError> {
    let f = &scenario.file;
    let context = &format!("for airframe {}", scenario.airframe.name());
    let kp = required(f.tracking.kp, "tracking.kp", context)?;
    let kd = required(f.tracking.kd, "tracking.kd", context)?;
    let mu = required(f.barrier.mu, "barrier.mu", context)?;
    for key in ["q", "mu3", "time_constant_s"] {
        let given = match key {
            "q" => f.barrier.q.is_some(),
            "mu3" => f.barrier.mu3.is_some(),
            _ => f.barrier.time_constant_s.is_some(),
        };
        if given {
            return Err(FieldError::new(
                format!("barrier.{key}"),
                format!("only the quadrotor-dfl airframe's barrier (20) has it ({context})"),
            ));
        }
    }
    let tracking = ChainTracking::second_order(kp, kd)
        .map_err(|e| FieldError::from_param("tracking", e, &[]))?;
    let gains = BarrierGains::order2(mu)
        .map_err(|e| FieldError::from_param("barrier", e, &[("mu[1]", "mu")]))?;
    validate_theorem1(mu, kp, kd).map_err(|e| FieldError::from_param("barrier", e, &[]))?;
    let filter = BarrierFilter::new(gains, f.barrier.blend_band_m2)
        .map_err(|e| FieldError::from_param("barrier", e, &[]))?
        .with_options(scenario.safety.options)
        .map_err(|e| FieldError::from_param("barrier", e, &[]))?;
    let limit = match f.tracking.max_nominal {
        Some(x) => crate::scenario::positive_finite("tracking.max_nominal", x)?,
        None => f64::INFINITY,
    };
    Ok((tracking, filter, limit))
}

impl<'a> PointMassLoop<'a> {
    /// Builds the controller and the plant from the scenario.
    pub fn new(scenario: &'a Scenario) -> Result<Self, FieldError> {
        let (tracking, filter, limit) = second_order_parts(scenario)?;
        let init = &scenario.file.initial;
        let max_accel_m_s2 = scenario
            .file
            .point_mass
            .as_ref()
            .map_or(f64::INFINITY, |p| p.max_accel_m_s2);
        Ok(Self {
            scenario,
            controller: PointMassController::new(tracking, filter, limit),
            limit,
            max_accel_m_s2,
            steering: Steering::new(scenario, engage_geometry(&filter))?,
            state: PointMassState {
                pos_ned_m: Vector3::from(init.pos_ned_m),
                vel_ned_m_s: Vector3::from(init.vel_ned_m_s),
            },
            envelope_left: false,
        })
    }

    /// The certified approach speed (docs/math.md §18.2): the r = 2 model clips the
    /// acceleration to what the envelope leaves, as the actuators do.
    pub fn certify(&self) -> Result<Option<Certificate<f64>>, FieldError> {
        safety::certify(
            &self.scenario.safety,
            &self.scenario.obstacles,
            self.controller.filter(),
            self.controller.tracking(),
            self.limit,
            self.scenario.dt_s,
            &self.state.chain(),
            safety::StartRule::InCertifiedSet,
        )
    }
}

impl ClosedLoop for PointMassLoop<'_> {
    fn tick(&mut self, k: usize) -> Record {
        let s = self.scenario;
        let t_s = k as f64 * s.dt_s;
        let z = self.state.chain();
        let steered = self.steering.step(s, &z[0], self.envelope_left, t_s);
        let r = steered.sample;
        let out = self.controller.step(&z, &r, s.obstacle_slice());
        // The actuators give at most max_accel_m_s2.
        let (applied, clipped) = clamp_norm(out.accel_ned_m_s2, self.max_accel_m_s2);
        self.envelope_left = clipped;
        let mut rec = Record {
            t_s,
            pos_ned_m: z[0].into(),
            vel_ned_m_s: z[1].into(),
            ref_pos_ned_m: r.pos_ned_m.into(),
            yaw_rad: r.yaw_rad,
            ref_yaw_rad: r.yaw_rad,
            command_ned: out.accel_ned_m_s2.into(),
            nominal_ned: out.nominal_ned_m_s2.into(),
            speed_m_s: z[1].norm(),
            nominal_limited: out.nominal_limited,
            envelope_left: clipped,
            true_min_h_minus_delta_m2: true_barrier_margin(
                self.controller.filter(),
                &z,
                &s.obstacles,
            ),
            ..Record::default()
        };
        rec.set_steering(&steered);
        rec.set_safety(&out.filter, &s.obstacles, &z[0]);
        self.state = DoubleIntegrator.step(&self.state, &applied, s.dt_s);
        rec
    }
}
