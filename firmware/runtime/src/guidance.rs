//! Guidance: the reference of the guided modes (Hold, Takeoff, Land, Offboard) as a smooth
//! curve with exact derivatives up to snap, from whatever target the mode or an offboard
//! client gives (docs/interop.md §4).
//!
//! Two stages:
//!
//! 1. **A carrot**: a point moved towards the target under the speed and acceleration limits
//!    (horizontal ‖v‖ ≤ v_xy, vertical −v_up ≤ v_d ≤ v_dn, and likewise for the acceleration).
//!    For a position target its velocity aims at the target along the braking curve
//!    v = min(v_max, √(2 a_max d)) plus the target's own velocity; for a velocity target it is
//!    that velocity, clipped; an acceleration target is integrated. The carrot's speed limit
//!    is also scaled by the tracking lag: 1 while the vehicle is within `slow_error_m` of the
//!    reference, falling to 0 at `stop_error_m`, so the reference waits for a vehicle the
//!    barrier holds back (as the governor does for the on-board reference, docs/math.md §18.3).
//! 2. **The 4th-order prefilter** of the core ([`SetpointPrefilter`], all poles at −λ), in
//!    position mode on the carrot. Its impulse response λ⁴t³e^{−λt}/6 is positive, so the
//!    reference's velocity and acceleration are weighted averages of the carrot's: they stay
//!    within the same limits, and the reference is smooth up to snap whatever the target does.
//!    The price is a lag of 4/λ seconds behind a moving carrot.
//!
//! Switching target keeps both stages' state, so a change of mode or of setpoint type is
//! seamless. The yaw goes the same way: a carrot heading turned at ≤ the yaw-rate limit,
//! then the prefilter's second-order yaw filter.

use cbfly_core::error::ParamError;
use cbfly_core::reference::prefilter::{Setpoint, SetpointPrefilter};
use cbfly_core::reference::yaw::wrap_pi;
use cbfly_core::reference::ReferenceSample;
use nalgebra::Vector3;

/// The limits the carrot moves under.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Horizontal speed \[m/s\].
    pub speed_xy_m_s: f32,
    /// Climb speed \[m/s\].
    pub speed_up_m_s: f32,
    /// Descent speed \[m/s\].
    pub speed_down_m_s: f32,
    /// Horizontal acceleration \[m/s²\].
    pub accel_xy_m_s2: f32,
    /// Vertical acceleration \[m/s²\].
    pub accel_z_m_s2: f32,
    /// Yaw rate \[rad/s\].
    pub yaw_rate_rad_s: f32,
    /// Tracking error where the carrot starts to slow \[m\].
    pub slow_error_m: f32,
    /// Tracking error where it stops \[m\].
    pub stop_error_m: f32,
}

/// Where the carrot goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// Brake to rest and stay there.
    Brake,
    /// Go to a point (world NED \[m\]) moving with a velocity (\[m/s\], zero for a fixed one).
    Position {
        /// The point at the time it was set.
        pos_ned_m: Vector3<f32>,
        /// Its velocity.
        vel_ned_m_s: Vector3<f32>,
    },
    /// Fly at a velocity \[m/s\], holding the height where the vertical part is `None`.
    Velocity(Vector3<f32>),
    /// Accelerate \[m/s²\].
    Acceleration(Vector3<f32>),
}

/// The heading target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawTarget {
    /// Keep the carrot's heading.
    Keep,
    /// Turn to this heading \[rad\].
    Heading(f32),
    /// Turn at this rate \[rad/s\].
    Rate(f32),
}

/// Guidance state.
#[derive(Debug, Clone)]
pub struct Guidance {
    prefilter: SetpointPrefilter<f32>,
    limits: Limits,
    carrot_pos_ned_m: Vector3<f32>,
    carrot_vel_ned_m_s: Vector3<f32>,
    carrot_yaw_rad: f32,
    target: Target,
    yaw: YawTarget,
    /// Firmware time spent on the current position target \[s\].
    target_age_s: f32,
    dt_s: f32,
}

fn clip_norm(v: Vector3<f32>, max: f32) -> Vector3<f32> {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

impl Guidance {
    /// Guidance at rest at `pos_ned_m`, heading `yaw_rad`, stepping every `dt_s` with the
    /// prefilter pole `lambda_rad_s` (the heading filter's pole is the same).
    pub fn new(
        limits: Limits,
        lambda_rad_s: f32,
        dt_s: f32,
        pos_ned_m: Vector3<f32>,
        yaw_rad: f32,
    ) -> Result<Self, ParamError> {
        let mut prefilter = SetpointPrefilter::new(lambda_rad_s, lambda_rad_s, dt_s)?;
        prefilter.reset(pos_ned_m, Vector3::zeros(), yaw_rad)?;
        Ok(Self {
            prefilter,
            limits,
            carrot_pos_ned_m: pos_ned_m,
            carrot_vel_ned_m_s: Vector3::zeros(),
            carrot_yaw_rad: yaw_rad,
            target: Target::Brake,
            yaw: YawTarget::Keep,
            target_age_s: 0.0,
            dt_s,
        })
    }

    /// Restarts from a reference sample (when a guided mode takes over from the on-board
    /// reference): the carrot at its position and velocity, braking.
    pub fn restart(&mut self, r: &ReferenceSample<f32>) -> Result<(), ParamError> {
        self.prefilter
            .reset(r.pos_ned_m, r.vel_ned_m_s, r.yaw_rad)?;
        self.carrot_pos_ned_m = r.pos_ned_m;
        self.carrot_vel_ned_m_s = r.vel_ned_m_s;
        self.carrot_yaw_rad = r.yaw_rad;
        self.target = Target::Brake;
        self.yaw = YawTarget::Keep;
        Ok(())
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Sets the target; the carrot and the filter keep their state.
    pub fn set_target(&mut self, target: Target, yaw: YawTarget) {
        if target != self.target {
            self.target_age_s = 0.0;
        }
        self.target = target;
        self.yaw = yaw;
    }

    /// The current target.
    pub fn target(&self) -> Target {
        self.target
    }

    /// The velocity the carrot would like to have, before the limits.
    fn wanted_velocity(&self) -> Vector3<f32> {
        let l = &self.limits;
        let dt = self.dt_s;
        match self.target {
            Target::Brake => Vector3::zeros(),
            Target::Position {
                pos_ned_m,
                vel_ned_m_s,
            } => {
                let goal = pos_ned_m + vel_ned_m_s * self.target_age_s;
                let d = goal - self.carrot_pos_ned_m;
                let (dxy, dz) = (Vector3::new(d.x, d.y, 0.0), d.z);
                let nxy = dxy.norm();
                // Approach along the braking curve; never step past the goal.
                let sxy = libm::sqrtf(2.0 * l.accel_xy_m_s2 * nxy).min(nxy / dt);
                let sz = libm::sqrtf(2.0 * l.accel_z_m_s2 * dz.abs()).min(dz.abs() / dt);
                let towards = if nxy > 0.0 { dxy * (sxy / nxy) } else { dxy };
                vel_ned_m_s + towards + Vector3::new(0.0, 0.0, sz.copysign(dz))
            }
            Target::Velocity(vel) => vel,
            Target::Acceleration(acc) => self.carrot_vel_ned_m_s + acc * dt,
        }
    }

    /// The carrot's position \[m\].
    pub fn carrot_pos_ned_m(&self) -> Vector3<f32> {
        self.carrot_pos_ned_m
    }

    /// One step with the vehicle at `vehicle_pos_ned_m` and `tracking_error_m` from the
    /// reference: moves the carrot (its speed limit scaled for the tracking lag while it moves
    /// away from the vehicle; towards it, never, so a carrot left ahead of a vehicle the
    /// barrier stopped can always come back), then the filter; returns the reference sample.
    pub fn step(
        &mut self,
        vehicle_pos_ned_m: &Vector3<f32>,
        tracking_error_m: f32,
    ) -> ReferenceSample<f32> {
        let l = self.limits;
        let dt = self.dt_s;
        let ahead = self.carrot_pos_ned_m - vehicle_pos_ned_m;
        let lag = if tracking_error_m <= l.slow_error_m || ahead.dot(&self.wanted_velocity()) < 0.0
        {
            1.0
        } else {
            ((l.stop_error_m - tracking_error_m) / (l.stop_error_m - l.slow_error_m))
                .clamp(0.0, 1.0)
        };
        let (vxy, vup, vdn) = (
            l.speed_xy_m_s * lag,
            l.speed_up_m_s * lag,
            l.speed_down_m_s * lag,
        );
        let v = self.carrot_vel_ned_m_s;
        let wanted = self.wanted_velocity();
        let xy = clip_norm(Vector3::new(wanted.x, wanted.y, 0.0), vxy);
        let wanted = Vector3::new(xy.x, xy.y, wanted.z.clamp(-vup, vdn));
        // The acceleration limit on the carrot's change of velocity.
        let dv = wanted - v;
        let dxy = clip_norm(Vector3::new(dv.x, dv.y, 0.0), l.accel_xy_m_s2 * dt);
        let dz = dv.z.clamp(-l.accel_z_m_s2 * dt, l.accel_z_m_s2 * dt);
        self.carrot_vel_ned_m_s = v + Vector3::new(dxy.x, dxy.y, dz);
        self.carrot_pos_ned_m += self.carrot_vel_ned_m_s * dt;
        self.target_age_s += dt;
        let turn = l.yaw_rate_rad_s * dt;
        self.carrot_yaw_rad = wrap_pi(match self.yaw {
            YawTarget::Keep => self.carrot_yaw_rad,
            YawTarget::Heading(h) => {
                self.carrot_yaw_rad + wrap_pi(h - self.carrot_yaw_rad).clamp(-turn, turn)
            }
            YawTarget::Rate(r) => {
                self.carrot_yaw_rad + r.clamp(-l.yaw_rate_rad_s, l.yaw_rate_rad_s) * dt
            }
        });
        // Finite by construction (limits finite, inputs validated by the caller).
        let _ = self
            .prefilter
            .set_setpoint(&Setpoint::position(self.carrot_pos_ned_m).with_yaw(self.carrot_yaw_rad));
        self.prefilter.step();
        self.prefilter.sample()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            speed_xy_m_s: 2.0,
            speed_up_m_s: 1.5,
            speed_down_m_s: 1.0,
            accel_xy_m_s2: 3.0,
            accel_z_m_s2: 2.0,
            yaw_rate_rad_s: 1.0,
            slow_error_m: 1.0,
            stop_error_m: 2.5,
        }
    }

    fn guidance() -> Guidance {
        Guidance::new(limits(), 4.0, 0.001, Vector3::zeros(), 0.0).unwrap()
    }

    #[test]
    fn a_far_position_is_reached_within_the_limits_and_held() {
        let mut g = guidance();
        let goal = Vector3::new(10.0, 5.0, -3.0);
        g.set_target(
            Target::Position {
                pos_ned_m: goal,
                vel_ned_m_s: Vector3::zeros(),
            },
            YawTarget::Heading(1.0),
        );
        let (mut vmax_xy, mut vmax_up, mut amax_xy) = (0.0f32, 0.0f32, 0.0f32);
        let mut r = g.step(&Vector3::zeros(), 0.0);
        for _ in 0..20_000 {
            r = g.step(&Vector3::zeros(), 0.0);
            let v = r.vel_ned_m_s;
            vmax_xy = vmax_xy.max(libm::hypotf(v.x, v.y));
            vmax_up = vmax_up.max(-v.z);
            let a = r.acc_ned_m_s2;
            amax_xy = amax_xy.max(libm::hypotf(a.x, a.y));
        }
        // The reference stays within the carrot's limits (a positive impulse response).
        assert!(vmax_xy <= 2.0 + 1e-3, "{vmax_xy}");
        assert!(vmax_up <= 1.5 + 1e-3, "{vmax_up}");
        assert!(amax_xy <= 3.0 + 1e-2, "{amax_xy}");
        // After 20 s it is at the goal, at rest, turned to the heading.
        assert!((r.pos_ned_m - goal).norm() < 1e-2, "{:?}", r.pos_ned_m);
        assert!(r.vel_ned_m_s.norm() < 1e-2);
        assert!((r.yaw_rad - 1.0).abs() < 1e-2);
    }

    #[test]
    fn a_velocity_is_followed_clipped_and_a_brake_stops() {
        let mut g = guidance();
        g.set_target(
            Target::Velocity(Vector3::new(5.0, 0.0, 0.0)),
            YawTarget::Keep,
        );
        let mut r = g.step(&Vector3::zeros(), 0.0);
        for _ in 0..5_000 {
            r = g.step(&Vector3::zeros(), 0.0);
        }
        // Clipped to the horizontal limit, and the height held.
        assert!((r.vel_ned_m_s.x - 2.0).abs() < 1e-3, "{:?}", r.vel_ned_m_s);
        assert!(r.pos_ned_m.z.abs() < 1e-6);
        g.set_target(Target::Brake, YawTarget::Keep);
        let x_brake = r.pos_ned_m.x;
        for _ in 0..5_000 {
            r = g.step(&Vector3::zeros(), 0.0);
        }
        assert!(r.vel_ned_m_s.norm() < 1e-3);
        // Stopped past the braking point by about v²/2a plus the filter's lag 4v/λ.
        let past = r.pos_ned_m.x - x_brake;
        assert!(past > 0.5 && past < 3.0, "{past}");
    }

    #[test]
    fn the_carrot_waits_for_a_vehicle_held_back() {
        let mut g = guidance();
        g.set_target(
            Target::Velocity(Vector3::new(2.0, 0.0, 0.0)),
            YawTarget::Keep,
        );
        for _ in 0..3_000 {
            g.step(&Vector3::zeros(), 0.0);
        }
        let before = g.carrot_pos_ned_m().x;
        // The vehicle 3 m behind: beyond stop_error_m, so the carrot brakes to a stop.
        for _ in 0..3_000 {
            g.step(&Vector3::zeros(), 3.0);
        }
        let mid = g.carrot_pos_ned_m().x;
        for _ in 0..1_000 {
            g.step(&Vector3::zeros(), 3.0);
        }
        assert!(mid > before);
        assert!((g.carrot_pos_ned_m().x - mid).abs() < 1e-4);
        // Sent back towards the vehicle, the carrot moves whatever the lag.
        g.set_target(
            Target::Velocity(Vector3::new(-2.0, 0.0, 0.0)),
            YawTarget::Keep,
        );
        for _ in 0..1_000 {
            g.step(&Vector3::zeros(), 3.0);
        }
        assert!(g.carrot_pos_ned_m().x < mid - 0.5);
    }
}
