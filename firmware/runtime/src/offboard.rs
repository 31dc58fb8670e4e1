//! Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED as MAVSDK and pymavlink send it, turned
//! into a [`guidance`](crate::guidance) target (docs/interop.md §5).
//!
//! `type_mask` bits (POSITION_TARGET_TYPEMASK) say which fields to IGNORE: 0–2 x, y, z;
//! 3–5 vx, vy, vz; 6–8 afx, afy, afz; 10 yaw; 11 yaw rate (9, force, is not supported and
//! ignored). What is left decides the target:
//!
//! | fields used | target | MAVSDK |
//! |---|---|---|
//! | position (± velocity feed-forward) | go to the point (moving with the velocity) | `set_position_ned` 2552, `set_position_velocity_ned` 2496 |
//! | velocity | fly at the velocity | `set_velocity_ned` 2503, `set_velocity_body` 1479 |
//! | acceleration | accelerate | `set_acceleration_ned` 3135 |
//! | none | brake and hold | |
//!
//! and yaw (bit 10 clear) or yaw rate (bit 11 clear) the heading. Frames: LOCAL_NED (1);
//! LOCAL_OFFSET_NED (7), a position relative to the vehicle; BODY_NED (8) and BODY_OFFSET_NED
//! (9), vectors in the heading frame (x forward, y right, z down) and, for 9, the position
//! relative to the vehicle; BODY_FRD (12) as 9. A field that is used must be finite and within
//! the prefilter's bounds, else the setpoint is refused, naming the field, and nothing
//! changes.

use cbfly_core::reference::prefilter::{MAX_ABS_POS_M, MAX_ABS_VEL_M_S};
use cbfly_link::consts::{mav_frame, position_target_typemask as tm};
use cbfly_link::messages::SetPositionTargetLocalNed;
use nalgebra::Vector3;

use crate::guidance::{Target, YawTarget};

/// Why a setpoint was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointError {
    /// A frame this firmware does not take.
    Frame(u8),
    /// A used field is not finite or out of bounds.
    Field(&'static str),
}

impl core::fmt::Display for SetpointError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Frame(n) => write!(f, "frame {n} not supported"),
            Self::Field(name) => write!(f, "{name} not finite or out of range"),
        }
    }
}

/// Largest accepted |acceleration| component \[m/s²\].
pub const MAX_ABS_ACC_M_S2: f32 = 1.0e3;
/// Largest accepted |yaw| \[rad\] (about 16 turns: any heading, wrapped or not, but not an
/// absurd number whose sine is noise).
pub const MAX_ABS_YAW_RAD: f32 = 100.0;
/// Largest accepted |yaw rate| \[rad/s\].
pub const MAX_ABS_YAW_RATE_RAD_S: f32 = 100.0;

fn used(mask: u16, bits: u16) -> bool {
    mask & bits == 0
}

fn check(name: &'static str, v: Vector3<f32>, bound: f64) -> Result<Vector3<f32>, SetpointError> {
    if v.iter()
        .all(|x| x.is_finite() && f64::from(x.abs()) <= bound)
    {
        Ok(v)
    } else {
        Err(SetpointError::Field(name))
    }
}

/// The target and heading of `m`, for a vehicle at `pos_ned_m` heading `yaw_rad`.
pub fn decode(
    m: &SetPositionTargetLocalNed,
    pos_ned_m: &Vector3<f32>,
    yaw_rad: f32,
) -> Result<(Target, YawTarget), SetpointError> {
    let (offset, body) = match m.coordinate_frame {
        mav_frame::LOCAL_NED => (false, false),
        mav_frame::LOCAL_OFFSET_NED => (true, false),
        mav_frame::BODY_NED => (false, true),
        mav_frame::BODY_OFFSET_NED | mav_frame::BODY_FRD => (true, true),
        other => return Err(SetpointError::Frame(other)),
    };
    let (s, c) = (libm::sinf(yaw_rad), libm::cosf(yaw_rad));
    let rotate = |v: Vector3<f32>| {
        if body {
            Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
        } else {
            v
        }
    };
    let mask = m.type_mask;
    let pos = used(mask, tm::X_IGNORE | tm::Y_IGNORE | tm::Z_IGNORE);
    let vel = used(mask, tm::VX_IGNORE | tm::VY_IGNORE | tm::VZ_IGNORE);
    let acc = used(mask, tm::AX_IGNORE | tm::AY_IGNORE | tm::AZ_IGNORE);
    let yaw = if used(mask, tm::YAW_IGNORE) {
        if !(m.yaw.is_finite() && m.yaw.abs() <= MAX_ABS_YAW_RAD) {
            return Err(SetpointError::Field("yaw"));
        }
        YawTarget::Heading(m.yaw)
    } else if used(mask, tm::YAW_RATE_IGNORE) {
        if !(m.yaw_rate.is_finite() && m.yaw_rate.abs() <= MAX_ABS_YAW_RATE_RAD_S) {
            return Err(SetpointError::Field("yaw_rate"));
        }
        YawTarget::Rate(m.yaw_rate)
    } else {
        YawTarget::Keep
    };
    let v = if vel {
        rotate(check(
            "vx/vy/vz",
            Vector3::new(m.vx, m.vy, m.vz),
            MAX_ABS_VEL_M_S,
        )?)
    } else {
        Vector3::zeros()
    };
    let target = if pos {
        let p = rotate(check("x/y/z", Vector3::new(m.x, m.y, m.z), MAX_ABS_POS_M)?);
        let p = if offset { pos_ned_m + p } else { p };
        check("x/y/z", p, MAX_ABS_POS_M)?;
        Target::Position {
            pos_ned_m: p,
            vel_ned_m_s: v,
        }
    } else if vel {
        Target::Velocity(v)
    } else if acc {
        let a = check(
            "afx/afy/afz",
            Vector3::new(m.afx, m.afy, m.afz),
            f64::from(MAX_ABS_ACC_M_S2),
        )?;
        Target::Acceleration(rotate(a))
    } else {
        Target::Brake
    };
    Ok((target, yaw))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sp(mask: u16, frame: u8) -> SetPositionTargetLocalNed {
        SetPositionTargetLocalNed {
            type_mask: mask,
            coordinate_frame: frame,
            x: 1.0,
            y: 2.0,
            z: -3.0,
            vx: 0.5,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 1.0,
            afz: 0.0,
            yaw: 0.3,
            yaw_rate: 0.1,
            ..Default::default()
        }
    }

    #[test]
    fn mavsdk_type_masks() {
        let here = Vector3::new(10.0, 0.0, -1.0);
        let at = |mask| decode(&sp(mask, 1), &here, 0.0).unwrap();
        // set_position_ned: position and yaw.
        assert_eq!(
            at(2552),
            (
                Target::Position {
                    pos_ned_m: Vector3::new(1.0, 2.0, -3.0),
                    vel_ned_m_s: Vector3::zeros()
                },
                YawTarget::Heading(0.3)
            )
        );
        // set_velocity_ned: velocity and yaw.
        assert_eq!(
            at(2503),
            (
                Target::Velocity(Vector3::new(0.5, 0.0, 0.0)),
                YawTarget::Heading(0.3)
            )
        );
        // set_position_velocity_ned: both, yaw.
        assert!(matches!(
            at(2496),
            (Target::Position { vel_ned_m_s, .. }, YawTarget::Heading(_)) if vel_ned_m_s.x == 0.5
        ));
        // set_acceleration_ned: acceleration, no heading.
        assert_eq!(
            at(3135),
            (
                Target::Acceleration(Vector3::new(0.0, 1.0, 0.0)),
                YawTarget::Keep
            )
        );
        // Yaw rate only.
        assert_eq!(at(0x05FF), (Target::Brake, YawTarget::Rate(0.1)));
    }

    #[test]
    fn body_and_offset_frames() {
        let here = Vector3::new(10.0, 0.0, -1.0);
        let half_pi = core::f32::consts::FRAC_PI_2;
        // set_velocity_body, heading east: forward is east.
        let (t, _) = decode(&sp(1479, 8), &here, half_pi).unwrap();
        let Target::Velocity(v) = t else { panic!() };
        assert!((v - Vector3::new(0.0, 0.5, 0.0)).norm() < 1e-6);
        // A local offset is relative to the vehicle.
        let (t, _) = decode(&sp(2552, 7), &here, 0.0).unwrap();
        assert!(
            matches!(t, Target::Position { pos_ned_m, .. } if pos_ned_m == Vector3::new(11.0, 2.0, -4.0))
        );
    }

    #[test]
    fn bad_values_in_used_fields_are_refused_by_name_and_ignored_ones_are_not_read() {
        let here = Vector3::zeros();
        let mut m = sp(2552, 1);
        m.x = f32::NAN;
        assert_eq!(decode(&m, &here, 0.0), Err(SetpointError::Field("x/y/z")));
        m.x = 1e30;
        assert_eq!(decode(&m, &here, 0.0), Err(SetpointError::Field("x/y/z")));
        // The same NaN in a velocity setpoint is not read.
        m.type_mask = 2503;
        assert!(decode(&m, &here, 0.0).is_ok());
        m.vx = f32::INFINITY;
        assert_eq!(
            decode(&m, &here, 0.0),
            Err(SetpointError::Field("vx/vy/vz"))
        );
        m = sp(2552, 1);
        m.yaw = f32::NAN;
        assert_eq!(decode(&m, &here, 0.0), Err(SetpointError::Field("yaw")));
        assert_eq!(
            decode(&sp(2552, 3), &here, 0.0),
            Err(SetpointError::Frame(3))
        );
    }
}
