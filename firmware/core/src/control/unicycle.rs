//! The unicycle controller of the paper's Example 2: dynamic feedback linearization of a
//! differential-drive robot into a planar double integrator (the paper's (1)), the
//! second-order tracking law and the filter (9) on top.
//!
//! Model (world NED, horizontal): ṅ = v cos ψ, ė = v sin ψ, ψ̇ = ω, with inputs the forward
//! speed v and the turn rate ω. Extending the state by the speed, ξ := v with ξ̇ = a, gives
//!
//!   p̈ = a (cos ψ, sin ψ) + ξ ω (−sin ψ, cos ψ),
//!
//! so a desired acceleration u (the filtered command) is realised by
//!
//!   a = cos ψ u_n + sin ψ u_e,   ω = (−sin ψ u_n + cos ψ u_e) / ξ,
//!
//! and the chain state the filter sees is z₁ = p, z₂ = ξ (cos ψ, sin ψ). The decoupling matrix
//! has determinant ξ: the law is singular at zero speed. This controller keeps it regular by
//! dividing by ξ_eff = sign(ξ)·max(|ξ|, v_min) (sign + at ξ = 0) and by limiting |ω|; both cost
//! exactness and are flagged. The speed is the compensator's state, integrated exactly for a
//! constant a and limited to |ξ| ≤ v_max (the integrator then stops: anti-windup). The speed
//! sent to the robot is the step's mean ξ + a·dt/2, so that a zero-order hold of (v, ω) matches
//! the ramp of ξ to second order in dt.

use crate::probe::{NoProbe, Stage, StageProbe};
use nalgebra::Vector3;

use crate::barrier::{BarrierFilter, FilterDiagnostics, Obstacle};
use crate::error::{positive, ParamError};
use crate::real::{lit, Real};
use crate::reference::ReferenceSample;
use crate::tracking::{clamp_norm, ChainTracking};

/// The robot's pose: position (world NED; the down component is ignored) and heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicyclePose<T: Real> {
    /// Position, world NED \[m\]; only north and east are used.
    pub pos_ned_m: Vector3<T>,
    /// Heading from north towards east \[rad\].
    pub heading_rad: T,
}

/// The dynamic extension's state: the forward speed ξ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedCompensator<T: Real> {
    /// ξ \[m/s\].
    pub speed_m_s: T,
}

impl<T: Real> SpeedCompensator<T> {
    /// Engaged at the robot's current speed (zero from rest).
    pub fn new(speed_m_s: T) -> Self {
        Self { speed_m_s }
    }
}

/// Conditions met in a step; empty when the linearization was exact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UnicycleFlags(u8);

impl UnicycleFlags {
    /// ‖u*‖ was cut to the nominal limit.
    pub const NOMINAL_LIMITED: Self = Self(1);
    /// |ξ| < v_min: the turn rate was computed with v_min (near the singularity).
    pub const LOW_SPEED: Self = Self(2);
    /// |ω| was cut to the turn-rate limit.
    pub const TURN_RATE_LIMITED: Self = Self(4);
    /// |ξ| reached v_max; the speed integrator stopped.
    pub const SPEED_LIMITED: Self = Self(8);
    /// The pose or the compensator was not finite: the robot is told to stop.
    pub const NON_FINITE_STATE: Self = Self(16);
}

crate::flags::impl_flag_set!(UnicycleFlags);

/// One step's command and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleOutput<T: Real> {
    /// Forward speed to hold over the step \[m/s\].
    pub speed_m_s: T,
    /// Turn rate to hold over the step \[rad/s\].
    pub turn_rate_rad_s: T,
    /// The filtered acceleration u the linearization realises, world NED \[m/s²\].
    pub accel_ned_m_s2: Vector3<T>,
    /// The forward acceleration a = ξ̇ \[m/s²\].
    pub forward_accel_m_s2: T,
    /// What the filter saw.
    pub filter: FilterDiagnostics<T>,
    /// What the step had to give up.
    pub flags: UnicycleFlags,
}

/// Limits of the unicycle controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleLimits<T: Real> {
    /// v_min > 0: the smallest |ξ| the turn rate is divided by \[m/s\].
    pub min_speed_m_s: T,
    /// v_max > v_min \[m/s\].
    pub max_speed_m_s: T,
    /// Largest |ω| \[rad/s\].
    pub max_turn_rate_rad_s: T,
    /// Largest ‖u*‖ before the filter \[m/s²\] (non-positive or infinite: no limit).
    pub max_nominal_accel_m_s2: T,
}

/// The unicycle controller: tracking, filter and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleController<T: Real> {
    tracking: ChainTracking<T, 2>,
    filter: BarrierFilter<T, 2>,
    limits: UnicycleLimits<T>,
}

impl<T: Real> UnicycleController<T> {
    /// A controller; the limits are validated (errors name the field).
    pub fn new(
        tracking: ChainTracking<T, 2>,
        filter: BarrierFilter<T, 2>,
        limits: UnicycleLimits<T>,
    ) -> Result<Self, ParamError> {
        positive("min_speed_m_s", limits.min_speed_m_s)?;
        positive("max_speed_m_s", limits.max_speed_m_s)?;
        positive("max_turn_rate_rad_s", limits.max_turn_rate_rad_s)?;
        if !(limits.max_speed_m_s > limits.min_speed_m_s) {
            return Err(ParamError::Invalid {
                field: "max_speed_m_s",
                reason: "must be above min_speed_m_s",
            });
        }
        if limits
            .max_nominal_accel_m_s2
            .partial_cmp(&limits.max_nominal_accel_m_s2)
            .is_none()
        {
            return Err(ParamError::NotFinite {
                field: "max_nominal_accel_m_s2",
            });
        }
        Ok(Self {
            tracking,
            filter,
            limits,
        })
    }

    /// The limits.
    pub fn limits(&self) -> &UnicycleLimits<T> {
        &self.limits
    }

    /// The second-order tracking law.
    pub fn tracking(&self) -> &ChainTracking<T, 2> {
        &self.tracking
    }

    /// The r = 2 filter.
    pub fn filter(&self) -> &BarrierFilter<T, 2> {
        &self.filter
    }

    /// The chain state (z₁, z₂) = (p, ξ(cos ψ, sin ψ)) the filter and the tracking law see.
    pub fn chain(pose: &UnicyclePose<T>, compensator: &SpeedCompensator<T>) -> [Vector3<T>; 2] {
        let (s, c) = pose.heading_rad.sin_cos();
        [
            Vector3::new(pose.pos_ned_m.x, pose.pos_ned_m.y, T::zero()),
            Vector3::new(c, s, T::zero()) * compensator.speed_m_s,
        ]
    }

    /// One step of `dt_s` seconds: the command to hold, and the compensator advanced.
    pub fn step(
        &self,
        compensator: &mut SpeedCompensator<T>,
        pose: &UnicyclePose<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        dt_s: T,
    ) -> UnicycleOutput<T> {
        self.step_probed(compensator, pose, reference, obstacles, dt_s, &mut NoProbe)
    }

    /// [`step`](Self::step) with stage marks: `probe` hears [`Stage::Filter`] just before the
    /// barrier filter and [`Stage::Law`] right after it. The same computation, bit for bit.
    pub fn step_probed<P: StageProbe>(
        &self,
        compensator: &mut SpeedCompensator<T>,
        pose: &UnicyclePose<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        dt_s: T,
        probe: &mut P,
    ) -> UnicycleOutput<T> {
        let mut flags = UnicycleFlags::empty();
        let finite = pose.pos_ned_m.x.is_finite()
            && pose.pos_ned_m.y.is_finite()
            && pose.heading_rad.is_finite()
            && compensator.speed_m_s.is_finite();
        let z = Self::chain(pose, compensator);
        // The reference is planar too.
        let mut planar = *reference;
        planar.pos_ned_m.z = T::zero();
        planar.vel_ned_m_s.z = T::zero();
        planar.acc_ned_m_s2.z = T::zero();
        let (mut nominal, limited) = clamp_norm(
            self.tracking.command(&planar, &z),
            self.limits.max_nominal_accel_m_s2,
        );
        nominal.z = T::zero();
        if limited {
            flags.insert(UnicycleFlags::NOMINAL_LIMITED);
        }
        probe.enter(Stage::Filter);
        let out = self.filter.apply(&z, nominal, obstacles);
        probe.enter(Stage::Law);
        if !finite {
            flags.insert(UnicycleFlags::NON_FINITE_STATE);
            compensator.speed_m_s = T::zero();
            return UnicycleOutput {
                speed_m_s: T::zero(),
                turn_rate_rad_s: T::zero(),
                accel_ned_m_s2: Vector3::zeros(),
                forward_accel_m_s2: T::zero(),
                filter: out.diagnostics,
                flags,
            };
        }
        let u = out.command;
        let (s, c) = pose.heading_rad.sin_cos();
        let forward_accel_m_s2 = c * u.x + s * u.y;
        let lateral_m_s2 = -s * u.x + c * u.y;

        let xi = compensator.speed_m_s;
        let v_min = self.limits.min_speed_m_s;
        let xi_eff = if xi.abs() >= v_min {
            xi
        } else {
            flags.insert(UnicycleFlags::LOW_SPEED);
            if xi < T::zero() {
                -v_min
            } else {
                v_min
            }
        };
        let mut turn_rate_rad_s = lateral_m_s2 / xi_eff;
        let w_max = self.limits.max_turn_rate_rad_s;
        if turn_rate_rad_s.abs() > w_max {
            flags.insert(UnicycleFlags::TURN_RATE_LIMITED);
            turn_rate_rad_s = if turn_rate_rad_s > T::zero() {
                w_max
            } else {
                -w_max
            };
        }

        // Exact integration of ξ̇ = a over the step, with the speed limit as anti-windup.
        let dt = if dt_s.is_finite() && dt_s > T::zero() {
            dt_s
        } else {
            T::zero()
        };
        let v_max = self.limits.max_speed_m_s;
        let mut next = xi + forward_accel_m_s2 * dt;
        if next.abs() > v_max {
            flags.insert(UnicycleFlags::SPEED_LIMITED);
            next = if next > T::zero() { v_max } else { -v_max };
        }
        compensator.speed_m_s = next;
        UnicycleOutput {
            speed_m_s: (xi + next) * lit::<T>(0.5),
            turn_rate_rad_s,
            accel_ned_m_s2: u,
            forward_accel_m_s2,
            filter: out.diagnostics,
            flags,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::barrier::BarrierGains;
    use proptest::prelude::*;

    fn controller() -> UnicycleController<f64> {
        UnicycleController::new(
            ChainTracking::second_order(4.0, 4.0).unwrap(),
            BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.0).unwrap(),
            UnicycleLimits {
                min_speed_m_s: 0.05,
                max_speed_m_s: 100.0,
                max_turn_rate_rad_s: 1e6,
                max_nominal_accel_m_s2: f64::INFINITY,
            },
        )
        .unwrap()
    }

    /// p̈ of the extended unicycle under (a, ω): the model, written independently.
    fn acceleration(heading: f64, speed: f64, a: f64, omega: f64) -> (f64, f64) {
        (
            a * heading.cos() - speed * omega * heading.sin(),
            a * heading.sin() + speed * omega * heading.cos(),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]
        /// Away from the singularity and the limits, the realised acceleration is the command.
        #[test]
        fn linearization_realises_the_commanded_acceleration(
            heading in -3.2f64..3.2, speed in prop_oneof![-5.0f64..-0.1, 0.1f64..5.0],
            n in -10.0f64..10.0, e in -10.0f64..10.0,
            rn in -10.0f64..10.0, re in -10.0f64..10.0,
        ) {
            let c = controller();
            let mut comp = SpeedCompensator::new(speed);
            let pose = UnicyclePose { pos_ned_m: Vector3::new(n, e, 0.0), heading_rad: heading };
            let r = ReferenceSample::at_rest(Vector3::new(rn, re, 0.0), 0.0);
            let out = c.step(&mut comp, &pose, &r, &[], 1e-3);
            prop_assert!(out.flags.is_empty());
            let (an, ae) = acceleration(heading, speed, out.forward_accel_m_s2, out.turn_rate_rad_s);
            let u = out.accel_ned_m_s2;
            prop_assert!((an - u.x).abs() <= 1e-9 * (1.0 + u.norm()));
            prop_assert!((ae - u.y).abs() <= 1e-9 * (1.0 + u.norm()));
            // The compensator advanced by a·dt and the sent speed is the mean.
            prop_assert!((comp.speed_m_s - (speed + out.forward_accel_m_s2 * 1e-3)).abs() < 1e-12);
            prop_assert!((out.speed_m_s - 0.5 * (speed + comp.speed_m_s)).abs() < 1e-12);
        }
    }

    #[test]
    fn zero_speed_is_handled_and_flagged() {
        let c = controller();
        let mut comp = SpeedCompensator::new(0.0);
        let pose = UnicyclePose {
            pos_ned_m: Vector3::zeros(),
            heading_rad: 0.0,
        };
        // The reference is to the east: purely lateral demand at zero speed.
        let r = ReferenceSample::at_rest(Vector3::new(0.0, 1.0, 0.0), 0.0);
        let out = c.step(&mut comp, &pose, &r, &[], 1e-3);
        assert!(out.flags.contains(UnicycleFlags::LOW_SPEED));
        assert!(out.turn_rate_rad_s.is_finite() && out.turn_rate_rad_s > 0.0);
        // ω = u_e / v_min = 4 / 0.05.
        assert!((out.turn_rate_rad_s - 4.0 / 0.05).abs() < 1e-9);
    }

    #[test]
    fn limits_cut_turn_rate_and_speed() {
        let c = UnicycleController::new(
            ChainTracking::second_order(4.0, 4.0).unwrap(),
            BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.0).unwrap(),
            UnicycleLimits {
                min_speed_m_s: 0.05,
                max_speed_m_s: 1.0,
                max_turn_rate_rad_s: 2.0,
                max_nominal_accel_m_s2: 10.0,
            },
        )
        .unwrap();
        let mut comp = SpeedCompensator::new(0.999);
        let pose = UnicyclePose {
            pos_ned_m: Vector3::zeros(),
            heading_rad: 0.0,
        };
        let r = ReferenceSample::at_rest(Vector3::new(100.0, 100.0, 0.0), 0.0);
        let out = c.step(&mut comp, &pose, &r, &[], 0.01);
        assert!(out.flags.contains(UnicycleFlags::NOMINAL_LIMITED));
        assert!(out.flags.contains(UnicycleFlags::TURN_RATE_LIMITED));
        assert!(out.flags.contains(UnicycleFlags::SPEED_LIMITED));
        assert_eq!(out.turn_rate_rad_s, 2.0);
        assert_eq!(comp.speed_m_s, 1.0);
    }

    #[test]
    fn non_finite_pose_stops_the_robot() {
        let c = controller();
        let mut comp = SpeedCompensator::new(1.0);
        let pose = UnicyclePose {
            pos_ned_m: Vector3::new(f64::NAN, 0.0, 0.0),
            heading_rad: 0.0,
        };
        let r = ReferenceSample::at_rest(Vector3::zeros(), 0.0);
        let out = c.step(&mut comp, &pose, &r, &[], 1e-3);
        assert!(out.flags.contains(UnicycleFlags::NON_FINITE_STATE));
        assert_eq!((out.speed_m_s, out.turn_rate_rad_s), (0.0, 0.0));
    }

    #[test]
    fn limits_are_validated_by_field() {
        let mk = |min: f64, max: f64, w: f64| {
            UnicycleController::new(
                ChainTracking::second_order(4.0, 4.0).unwrap(),
                BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.0).unwrap(),
                UnicycleLimits {
                    min_speed_m_s: min,
                    max_speed_m_s: max,
                    max_turn_rate_rad_s: w,
                    max_nominal_accel_m_s2: 1.0,
                },
            )
        };
        assert_eq!(mk(0.0, 1.0, 1.0).unwrap_err().field(), "min_speed_m_s");
        assert_eq!(mk(0.5, 0.4, 1.0).unwrap_err().field(), "max_speed_m_s");
        assert_eq!(
            mk(0.1, 1.0, -1.0).unwrap_err().field(),
            "max_turn_rate_rad_s"
        );
    }
}
