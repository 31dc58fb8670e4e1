//! Ground contact for the quadrotor: a flat, rigid, sticky ground plane, as jMAVSim models
//! it. It is an option of the plant ([`super::quadrotor::Quadrotor::with_ground`]), off by
//! default: the scenario runs (`cbfly-sim run`, the reference loops, the sweep) fly without
//! it, and only `cbfly-sim sitl`, whose vehicle starts landed at home, turns it on.
//!
//! The ground is the plane z_ned = z_g (0 in SITL: the home altitude). It acts after each
//! integration step (each RK4 substep), on the state the free-flight step produced:
//!
//! - **above the ground** (z < z_g): nothing; free flight.
//! - **at or below the ground, thrust not exceeding the weight**: the net vertical
//!   acceleration the vehicle would have resting level on the ground, a_z = g − T/m + c_d w_z/m
//!   (NED, down positive; T the rotors' thrust at their current speeds), is ≥ 0, so the normal
//!   force holds it: z = z_g, the velocity is removed (the vertical part by the normal force,
//!   the horizontal part by friction: the ground is sticky, nothing slides), the body rate is
//!   removed and the attitude is levelled, keeping its heading (the yaw is free: whatever
//!   heading it landed with). The motors keep following their commands.
//! - **at or below the ground, thrust exceeding the weight** (a_z < 0): lift-off. z is clamped
//!   to z_g and a downward velocity is removed (v_z = min(v_z, 0)); the rest is free flight.
//!
//! A held state does not accelerate: its derivative has zero velocity, acceleration and body
//! rates, and its accelerometer reads the normal force, −g e₃ in NED
//! ([`super::quadrotor::Quadrotor::specific_force_ned_m_s2`]).
//!
//! What it leaves out: bouncing (the impact is perfectly inelastic), tipping over on a leg,
//! ground effect, and any contact torque: a vehicle that lands tilted is set level at once.

use nalgebra::{UnitQuaternion, Vector3};

/// A horizontal ground plane (see the module header).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPlane {
    /// Its height as a NED down coordinate \[m\] (the vehicle is on it at z = `z_ned_m`).
    pub z_ned_m: f64,
}

impl GroundPlane {
    /// The ground at the local origin's altitude (PX4 SITL's home, z = 0).
    pub const HOME: Self = Self { z_ned_m: 0.0 };

    /// Whether a body at `z` moving down at `v_z`, whose net vertical acceleration would be
    /// `a_z` (NED, down positive), rests on the ground.
    pub fn holds(&self, z_ned_m: f64, v_z_m_s: f64, a_z_m_s2: f64) -> bool {
        z_ned_m >= self.z_ned_m && v_z_m_s >= 0.0 && a_z_m_s2 >= 0.0
    }

    /// Whether a body at `z` touches (or is below) the ground.
    pub fn touches(&self, z_ned_m: f64) -> bool {
        z_ned_m >= self.z_ned_m
    }
}

/// `q` levelled: the rotation about world down by `q`'s heading (the heading of its body x
/// axis projected on the horizontal; north when the nose points straight up or down).
pub fn level_keeping_heading(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let nose = q.transform_vector(&Vector3::x());
    let heading = if nose.x.hypot(nose.y) > 1e-9 {
        nose.y.atan2(nose.x)
    } else {
        0.0
    };
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_only_at_the_ground_moving_down_and_pressed_down() {
        let g = GroundPlane::HOME;
        assert!(g.holds(0.0, 0.0, 0.0));
        assert!(g.holds(1e-3, 2.0, 9.8));
        assert!(!g.holds(-1e-3, 0.0, 9.8), "above the ground");
        assert!(!g.holds(0.0, -0.1, 9.8), "rising");
        assert!(!g.holds(0.0, 0.0, -0.1), "thrust above weight");
        assert!(g.touches(0.0) && !g.touches(-1e-9));
    }

    #[test]
    fn levelling_keeps_the_heading() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let l = level_keeping_heading(&q);
        let (roll, pitch, yaw) = l.euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
        let nose = q.transform_vector(&Vector3::x());
        assert!((yaw - nose.y.atan2(nose.x)).abs() < 1e-12);
        // A level attitude is unchanged.
        let level = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -2.0);
        assert!(level_keeping_heading(&level).angle_to(&level) < 1e-12);
    }
}
