//! Example 1's loop: the core's [`PointMassController`] (PD + filter (9)) on the simulator's
//! exact double integrator.

use cbfly_core::barrier::{validate_theorem1, BarrierFilter, BarrierGains};
use cbfly_core::control::point_mass::PointMassController;
use cbfly_core::reference::Reference;
use cbfly_core::tracking::ChainTracking;
use nalgebra::Vector3;

use super::{ClosedLoop, Record};
use crate::plant::double_integrator::{DoubleIntegrator, PointMassState};
use crate::scenario::{required, FieldError, Scenario};

/// The point-mass closed loop.
pub struct PointMassLoop<'a> {
    scenario: &'a Scenario,
    controller: PointMassController<f64>,
    state: PointMassState,
}

/// The second-order tracking law and filter of a scenario (shared with the unicycle and the
/// hierarchical quadrotor).
pub fn second_order_parts(
    scenario: &Scenario,
) -> Result<(ChainTracking<f64, 2>, BarrierFilter<f64, 2>, f64), FieldError> {
    let f = &scenario.file;
    let context = &format!("for airframe {}", scenario.airframe.name());
    let kp = required(f.tracking.kp, "tracking.kp", context)?;
    let kd = required(f.tracking.kd, "tracking.kd", context)?;
    let tracking = ChainTracking::second_order(kp, kd)
        .map_err(|e| FieldError::from_param("tracking", e, &[]))?;
    let gains = BarrierGains::order2(f.barrier.mu)
        .map_err(|e| FieldError::from_param("barrier", e, &[("mu[1]", "mu")]))?;
    validate_theorem1(f.barrier.mu, kp, kd)
        .map_err(|e| FieldError::from_param("barrier", e, &[]))?;
    let filter = BarrierFilter::new(gains, f.barrier.blend_band_m2)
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
        Ok(Self {
            scenario,
            controller: PointMassController::new(tracking, filter, limit),
            state: PointMassState {
                pos_ned_m: Vector3::from(init.pos_ned_m),
                vel_ned_m_s: Vector3::from(init.vel_ned_m_s),
            },
        })
    }
}

impl ClosedLoop for PointMassLoop<'_> {
    fn tick(&mut self, k: usize) -> Record {
        let s = self.scenario;
        let t_s = k as f64 * s.dt_s;
        let r = s.reference.sample(t_s);
        let z = self.state.chain();
        let out = self.controller.step(&z, &r, s.obstacle_slice());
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
            ..Record::default()
        };
        rec.set_safety(&out.filter, &s.obstacles, &z[0]);
        let dt = s.dt_s;
        self.state = DoubleIntegrator.step(&self.state, &out.accel_ned_m_s2, dt);
        rec
    }
}
