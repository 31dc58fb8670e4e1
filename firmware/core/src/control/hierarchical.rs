//! The hierarchical quadrotor controller of the paper's Example 3 (docs/scenarios.md): an outer
//! second-order loop with the r = 2 safety filter (9) on the translational double integrator,
//! a thrust vector and attitude setpoint, and the geometric attitude loop of
//! [`attitude`](super::attitude) (Lee, Leok & McClamroch 2010).
//!
//! One step, world NED / body FRD, thrust f ≥ 0 along −z_b, m v̇ = m g e₃ − f R e₃:
//!
//! 1. Nominal acceleration u* = p̈_d + k_d(ṗ_d − v) + k_p(p_d − p) (Sect. II; Example 3:
//!    k_p = 100, k_d = 30), limited to ‖u*‖ ≤ `max_accel_m_s2` by
//!    [`clamp_norm`] *before* the filter (docs/math.md §10:
//!    the paper's gains from rest off the path ask for more than 90° of tilt), so the filter
//!    stays exact for the double integrator (p, v).
//! 2. The filter (9) with μ (Example 3: 0.05) over the obstacles: a_d, the desired
//!    acceleration (the filter may step it by several g; it is not limited further).
//! 3. Thrust vector F = f R_d e₃ = m(g e₃ − a_d + d̂) (NED; F points down when the thrust
//!    pushes up; d̂ the disturbance observer's estimate, 0 without one)
//!    and b₃_d = F/‖F‖. Tilt limit: if the angle between b₃_d and e₃ exceeds `max_tilt_rad`,
//!    the vertical component F_z is kept and the horizontal part scaled to ‖F_h‖ = F_z tan θ_max
//!    (altitude has priority over horizontal acceleration). If F_z ≤ 0 (a_d asks to fall faster
//!    than g) the axis is tilted by θ_max towards F_h (or level if F_h = 0) and F shrinks to
//!    `min_thrust_n` along it.
//! 4. Collective thrust f = F · (R e₃), the projection on the current thrust axis (Lee et al.),
//!    clamped to \[`min_thrust_n`, `max_thrust_n`\].
//! 5. R_d from b₃_d and the reference heading ψ_d
//!    ([`attitude_from_thrust_axis`]); ω_d = R_dᵀ e₃ ψ̇_d and ω̇_d = R_dᵀ e₃ ψ̈_d: the
//!    reference's heading rate about the world vertical. The rate of the thrust axis itself
//!    (which needs the derivative of a_d, discontinuous where the filter switches) is left out:
//!    the attitude loop treats the tilt setpoint as piecewise constant.
//! 6. τ from the attitude law.
//!
//! Degenerate input never panics and always yields a finite command: a non-finite state gives
//! hover thrust (m g clamped to the thrust range) and zero torque; a non-finite reference
//! position/velocity/acceleration gives u* = 0 (the filter still runs) and a non-finite heading
//! keeps the current heading; each is flagged in [`HierarchicalFlags`].

use crate::probe::{NoProbe, Stage, StageProbe};
use nalgebra::{Rotation3, Vector3};

use crate::barrier::{
    validate_theorem1, BarrierFilter, BarrierGains, BarrierOptions, FilterDiagnostics, FilterFlags,
    Obstacle,
};
use crate::control::attitude::{
    attitude_from_thrust_axis, AttitudeController, AttitudeError, AttitudeGains, AttitudeSetpoint,
};
use crate::error::{finite, non_negative, positive, ParamError};
use crate::real::{all_finite, lit, Real};
use crate::reference::ReferenceSample;
use crate::tracking::{clamp_norm, ChainTracking};
use crate::vehicle::{heading_rad, QuadCommand, QuadParams, RigidBodyState};

/// Everything the hierarchical controller is configured with (validated by
/// [`HierarchicalController::new`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HierarchicalConfig<T: Real> {
    /// Mass, inertia, gravity.
    pub quad: QuadParams<T>,
    /// k_p \[1/s²\].
    pub kp: T,
    /// k_d \[1/s\].
    pub kd: T,
    /// The barrier coefficient μ of (2) \[s\]; Theorem 1 needs μ < min{2/k_d, 2k_d/(k_p + k_d²)}.
    pub mu_s: T,
    /// The smooth-junction band b above δ₁ \[m²\] (0: the paper's hard switch).
    pub blend_band_m2: T,
    /// The limit on ‖u*‖ before the filter \[m/s²\].
    pub max_accel_m_s2: T,
    /// The largest tilt of the thrust axis from the vertical, in (0, π/2) \[rad\].
    pub max_tilt_rad: T,
    /// Smallest collective thrust \[N\] (≥ 0, at most m g).
    pub min_thrust_n: T,
    /// Largest collective thrust \[N\] (at least m g).
    pub max_thrust_n: T,
    /// The attitude loop's gains.
    pub attitude: AttitudeGains<T>,
}

impl<T: Real> HierarchicalConfig<T> {
    /// Example 3's outer loop (k_p = 100, k_d = 30, μ = 0.05) with the limits this crate uses
    /// for it: ‖u*‖ ≤ 10 m/s², tilt ≤ 45°, thrust in \[0.1, 2.5\]·m g, a 0.5 m² junction band,
    /// and attitude gains for a 40 rad/s natural frequency in roll and pitch and 6 rad/s in yaw
    /// (damping 0.9), the proportional action limited to 1000°/s. The attitude loop must be
    /// clearly faster than the outer loop's fast pole (s² + 30s + 100 has roots −3.8 and
    /// −26.2 rad/s): with 20 rad/s the cascade keeps oscillating by about 2 cm, with 30 rad/s and
    /// above it settles. Yaw is slow on purpose: rotor drag gives a quadrotor little yaw
    /// authority, and a 40 rad/s yaw loop only saturates the mixer. Roll and pitch at 40 rad/s
    /// need an agile airframe (docs/scenarios.md: a 1.5 kg, 0.03 kg·m² vehicle limit-cycles;
    /// a 0.6 kg, 8·10⁻⁴ kg·m² one flies it cleanly).
    pub fn example3(quad: QuadParams<T>) -> Result<Self, ParamError> {
        let hover = quad.hover_thrust_n();
        Ok(Self {
            quad,
            kp: lit(100.0),
            kd: lit(30.0),
            mu_s: lit(0.05),
            blend_band_m2: lit(0.5),
            max_accel_m_s2: lit(10.0),
            max_tilt_rad: lit(core::f64::consts::FRAC_PI_4),
            min_thrust_n: hover * lit::<T>(0.1),
            max_thrust_n: hover * lit::<T>(2.5),
            attitude: {
                let j = quad.inertia_frd_kg_m2();
                let (w, w_yaw, zeta) = (lit::<T>(40.0), lit::<T>(6.0), lit::<T>(0.9));
                let two_zeta = lit::<T>(2.0) * zeta;
                AttitudeGains::new(
                    Vector3::new(
                        j[(0, 0)] * w * w,
                        j[(1, 1)] * w * w,
                        j[(2, 2)] * w_yaw * w_yaw,
                    ),
                    Vector3::new(
                        j[(0, 0)] * two_zeta * w,
                        j[(1, 1)] * two_zeta * w,
                        j[(2, 2)] * two_zeta * w_yaw,
                    ),
                )?
                .with_max_rate(lit::<T>(1000.0f64.to_radians()))?
            },
        })
    }
}

/// Conditions the controller met and handled in one step; empty in normal operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HierarchicalFlags(u8);

impl HierarchicalFlags {
    /// ‖u*‖ was limited to `max_accel_m_s2`.
    pub const NOMINAL_LIMITED: Self = Self(1);
    /// The thrust axis was limited to `max_tilt_rad` (or F_z ≤ 0 was met).
    pub const TILT_LIMITED: Self = Self(2);
    /// The collective thrust was clamped to \[`min_thrust_n`, `max_thrust_n`\].
    pub const THRUST_LIMITED: Self = Self(4);
    /// The vehicle state had a NaN or infinite component: hover thrust, zero torque.
    pub const NON_FINITE_STATE: Self = Self(8);
    /// The reference had a NaN or infinite component (or u* overflowed): u* = 0, or the
    /// current heading was kept.
    pub const NON_FINITE_REFERENCE: Self = Self(16);
    /// The attitude loop met non-finite or overflowing input: zero torque.
    pub const ATTITUDE_DEGENERATE: Self = Self(32);
}

crate::flags::impl_flag_set!(HierarchicalFlags);

/// The command and diagnostics of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HierarchicalOutput<T: Real> {
    /// Collective thrust and body torques for the mixer.
    pub command: QuadCommand<T>,
    /// u* after the norm limit, world NED \[m/s²\].
    pub accel_nominal_ned_m_s2: Vector3<T>,
    /// a_d: the desired acceleration after the filter, world NED \[m/s²\].
    pub accel_cmd_ned_m_s2: Vector3<T>,
    /// F = f R_d e₃ after the tilt limit, world NED \[N\].
    pub thrust_vector_ned_n: Vector3<T>,
    /// R_d, ω_d, ω̇_d given to the attitude loop.
    pub attitude_setpoint: AttitudeSetpoint<T>,
    /// The attitude loop's errors against that setpoint.
    pub attitude_error: AttitudeError<T>,
    /// What the barrier filter saw.
    pub filter: FilterDiagnostics<T>,
    /// Limits and degenerate conditions met.
    pub flags: HierarchicalFlags,
}

/// The validated controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HierarchicalController<T: Real> {
    quad: QuadParams<T>,
    tracking: ChainTracking<T, 2>,
    filter: BarrierFilter<T, 2>,
    attitude: AttitudeController<T>,
    max_accel_m_s2: T,
    max_tilt_rad: T,
    cos_max_tilt: T,
    sin_max_tilt: T,
    tan_max_tilt: T,
    min_thrust_n: T,
    max_thrust_n: T,
}

impl<T: Real> HierarchicalController<T> {
    /// Validates `config`; errors name the field (`kp`, `kd`, `mu`, `blend_band_m2`,
    /// `max_accel_m_s2`, `max_tilt_rad`, `min_thrust_n`, `max_thrust_n`).
    pub fn new(config: HierarchicalConfig<T>) -> Result<Self, ParamError> {
        let tracking = ChainTracking::second_order(config.kp, config.kd)?;
        validate_theorem1(config.mu_s, config.kp, config.kd)?;
        let filter = BarrierFilter::new(BarrierGains::order2(config.mu_s)?, config.blend_band_m2)?;
        let max_accel_m_s2 = positive("max_accel_m_s2", config.max_accel_m_s2)?;
        let max_tilt_rad = positive("max_tilt_rad", config.max_tilt_rad)?;
        if max_tilt_rad >= lit::<T>(core::f64::consts::FRAC_PI_2) {
            return Err(ParamError::Invalid {
                field: "max_tilt_rad",
                reason: "must be below pi/2",
            });
        }
        let min_thrust_n = non_negative("min_thrust_n", config.min_thrust_n)?;
        let max_thrust_n = positive("max_thrust_n", config.max_thrust_n)?;
        let hover = config.quad.hover_thrust_n();
        finite("hover_thrust_n", hover)?;
        if min_thrust_n > hover {
            return Err(ParamError::Invalid {
                field: "min_thrust_n",
                reason: "must not exceed the hover thrust m*g",
            });
        }
        if max_thrust_n <= hover {
            return Err(ParamError::Invalid {
                field: "max_thrust_n",
                reason: "must exceed the hover thrust m*g",
            });
        }
        let (sin_max_tilt, cos_max_tilt) = max_tilt_rad.sin_cos();
        Ok(Self {
            quad: config.quad,
            tracking,
            filter,
            attitude: AttitudeController::new(&config.quad, config.attitude),
            max_accel_m_s2,
            max_tilt_rad,
            cos_max_tilt,
            sin_max_tilt,
            tan_max_tilt: sin_max_tilt / cos_max_tilt,
            min_thrust_n,
            max_thrust_n,
        })
    }

    /// The vehicle model.
    pub fn quad(&self) -> &QuadParams<T> {
        &self.quad
    }

    /// The outer tracking law.
    pub fn tracking(&self) -> &ChainTracking<T, 2> {
        &self.tracking
    }

    /// The r = 2 filter.
    pub fn filter(&self) -> &BarrierFilter<T, 2> {
        &self.filter
    }

    /// The same controller with `options` in its filter (validated).
    pub fn with_barrier_options(mut self, options: BarrierOptions<T>) -> Result<Self, ParamError> {
        self.filter = self.filter.with_options(options)?;
        Ok(self)
    }

    /// The attitude loop.
    pub fn attitude(&self) -> &AttitudeController<T> {
        &self.attitude
    }

    /// The limit on ‖u*‖ \[m/s²\].
    pub fn max_accel_m_s2(&self) -> T {
        self.max_accel_m_s2
    }

    /// The tilt limit \[rad\].
    pub fn max_tilt_rad(&self) -> T {
        self.max_tilt_rad
    }

    /// The thrust range \[N\].
    pub fn thrust_range_n(&self) -> (T, T) {
        (self.min_thrust_n, self.max_thrust_n)
    }

    /// One control step (see the module header). Allocation-free, never panics, finite output
    /// for any input.
    pub fn step(
        &self,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
    ) -> HierarchicalOutput<T> {
        self.step_with_disturbance(state, reference, obstacles, &Vector3::zeros())
    }

    /// [`step`](Self::step) with an estimate d̂ of the acceleration the model does not know
    /// (world NED \[m/s²\], from a
    /// [`DisturbanceObserver`](crate::control::disturbance::DisturbanceObserver)): the thrust
    /// vector asks for a_d − d̂, so that the vehicle's true acceleration is the filtered a_d.
    /// A non-finite d̂ counts as 0.
    pub fn step_with_disturbance(
        &self,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        disturbance_ned_m_s2: &Vector3<T>,
    ) -> HierarchicalOutput<T> {
        self.step_probed(
            state,
            reference,
            obstacles,
            disturbance_ned_m_s2,
            &mut NoProbe,
        )
    }

    /// [`step_with_disturbance`](Self::step_with_disturbance) with stage marks: `probe` hears
    /// [`Stage::Filter`] just before the barrier filter and [`Stage::Law`] right after it.
    /// The same computation, bit for bit.
    pub fn step_probed<P: StageProbe>(
        &self,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        disturbance_ned_m_s2: &Vector3<T>,
        probe: &mut P,
    ) -> HierarchicalOutput<T> {
        let mut flags = HierarchicalFlags::empty();
        if !state.is_finite() {
            flags.insert(HierarchicalFlags::NON_FINITE_STATE);
            return self.fallback(reference, flags);
        }
        let r = state.rotation();
        let z = [state.pos_ned_m, state.vel_ned_m_s];

        // 1. Nominal command, limited before the filter.
        let mut u_raw = self.tracking.command(reference, &z);
        if !all_finite(&u_raw) {
            flags.insert(HierarchicalFlags::NON_FINITE_REFERENCE);
            u_raw = Vector3::zeros();
        }
        let (u_star, limited) = clamp_norm(u_raw, self.max_accel_m_s2);
        let u_star = if all_finite(&u_star) {
            u_star
        } else {
            // clamp_norm of a finite vector whose norm overflows.
            flags.insert(HierarchicalFlags::NON_FINITE_REFERENCE);
            Vector3::zeros()
        };
        if limited {
            flags.insert(HierarchicalFlags::NOMINAL_LIMITED);
        }

        // 2. The r = 2 filter on (p, v).
        probe.enter(Stage::Filter);
        let filtered = self.filter.apply(&z, u_star, obstacles);
        probe.enter(Stage::Law);
        let a_d = filtered.command;

        // 3. Thrust vector and tilt limit.
        let model_accel = if all_finite(disturbance_ned_m_s2) {
            a_d - disturbance_ned_m_s2
        } else {
            a_d
        };
        let (thrust_vector, b3_d, tilt_limited) = self.thrust_vector(&model_accel);
        if tilt_limited {
            flags.insert(HierarchicalFlags::TILT_LIMITED);
        }

        // 4. Collective thrust: projection on the current thrust axis, clamped.
        let projected = thrust_vector.dot(&r.matrix().column(2));
        let thrust_n = self.clamp_thrust(projected, &mut flags);

        // 5. Attitude setpoint.
        let current_heading = heading_rad(r.matrix());
        let setpoint = self.setpoint(&b3_d, reference, current_heading, &mut flags);

        // 6. Attitude loop.
        let att = self.attitude.torque(&r, &state.rate_frd_rad_s, &setpoint);
        if !att.flags.is_empty() {
            flags.insert(HierarchicalFlags::ATTITUDE_DEGENERATE);
        }

        HierarchicalOutput {
            command: QuadCommand {
                thrust_n,
                torque_frd_n_m: att.torque_frd_n_m,
            },
            accel_nominal_ned_m_s2: u_star,
            accel_cmd_ned_m_s2: a_d,
            thrust_vector_ned_n: thrust_vector,
            attitude_setpoint: setpoint,
            attitude_error: att.error,
            filter: filtered.diagnostics,
            flags,
        }
    }

    /// F = m(g e₃ − a_d) with the tilt limit; returns (F, b₃_d, limited). b₃_d is a unit vector
    /// with b₃_d · e₃ ≥ cos θ_max.
    fn thrust_vector(&self, a_d: &Vector3<T>) -> (Vector3<T>, Vector3<T>, bool) {
        let m = self.quad.mass_kg();
        let f = (Vector3::z() * self.quad.gravity_m_s2() - a_d) * m;
        let level = Vector3::z();
        if !all_finite(&f) {
            // Only an a_d near the overflow threshold gets here; a_d itself is finite.
            let hover = level * self.quad.hover_thrust_n();
            return (hover, level, true);
        }
        let horizontal = Vector3::new(f.x, f.y, T::zero());
        let h_norm = horizontal.norm();
        if f.z > T::zero() {
            let h_max = f.z * self.tan_max_tilt;
            if h_norm <= h_max {
                let b3 = attitude_axis(&f).unwrap_or(level);
                return (f, b3, false);
            }
            // Keep F_z, scale the horizontal part to the tilt limit.
            let limited = horizontal * (h_max / h_norm) + level * f.z;
            let b3 = attitude_axis(&limited).unwrap_or(level);
            return (limited, b3, true);
        }
        // F_z ≤ 0: fall with the least thrust, axis tilted towards F_h (level if F_h = 0).
        let b3 = if h_norm > T::zero() {
            horizontal * (self.sin_max_tilt / h_norm) + level * self.cos_max_tilt
        } else {
            level
        };
        (b3 * self.min_thrust_n, b3, true)
    }

    fn clamp_thrust(&self, thrust_n: T, flags: &mut HierarchicalFlags) -> T {
        if !thrust_n.is_finite() {
            flags.insert(HierarchicalFlags::THRUST_LIMITED);
            return self.hover_thrust_n();
        }
        if thrust_n < self.min_thrust_n {
            flags.insert(HierarchicalFlags::THRUST_LIMITED);
            self.min_thrust_n
        } else if thrust_n > self.max_thrust_n {
            flags.insert(HierarchicalFlags::THRUST_LIMITED);
            self.max_thrust_n
        } else {
            thrust_n
        }
    }

    /// m g clamped to the thrust range.
    fn hover_thrust_n(&self) -> T {
        self.quad
            .hover_thrust_n()
            .clamp(self.min_thrust_n, self.max_thrust_n)
    }

    /// R_d from b₃_d and ψ_d; ω_d, ω̇_d from the reference heading rate and acceleration.
    fn setpoint(
        &self,
        b3_d: &Vector3<T>,
        reference: &ReferenceSample<T>,
        current_heading_rad: T,
        flags: &mut HierarchicalFlags,
    ) -> AttitudeSetpoint<T> {
        let heading = if reference.yaw_rad.is_finite() {
            reference.yaw_rad
        } else {
            flags.insert(HierarchicalFlags::NON_FINITE_REFERENCE);
            if current_heading_rad.is_finite() {
                current_heading_rad
            } else {
                T::zero()
            }
        };
        let rd = attitude_from_thrust_axis(b3_d, heading)
            .or_else(|| attitude_from_thrust_axis(&Vector3::z(), heading))
            .unwrap_or_else(Rotation3::identity);
        let (yaw_rate, yaw_acc) =
            if reference.yaw_rate_rad_s.is_finite() && reference.yaw_acc_rad_s2.is_finite() {
                (reference.yaw_rate_rad_s, reference.yaw_acc_rad_s2)
            } else {
                flags.insert(HierarchicalFlags::NON_FINITE_REFERENCE);
                (T::zero(), T::zero())
            };
        // R_dᵀ e₃: the world vertical in the desired body frame.
        let vertical_in_desired = rd.matrix().transpose() * Vector3::z();
        AttitudeSetpoint {
            world_from_body: rd,
            rate_frd_rad_s: vertical_in_desired * yaw_rate,
            rate_dot_frd_rad_s2: vertical_in_desired * yaw_acc,
        }
    }

    /// The output for a non-finite state: hover thrust, zero torque, a level setpoint at the
    /// reference heading (0 if that is not finite either).
    fn fallback(
        &self,
        reference: &ReferenceSample<T>,
        flags: HierarchicalFlags,
    ) -> HierarchicalOutput<T> {
        let heading = if reference.yaw_rad.is_finite() {
            reference.yaw_rad
        } else {
            T::zero()
        };
        let rd =
            attitude_from_thrust_axis(&Vector3::z(), heading).unwrap_or_else(Rotation3::identity);
        let thrust_n = self.hover_thrust_n();
        HierarchicalOutput {
            command: QuadCommand {
                thrust_n,
                torque_frd_n_m: Vector3::zeros(),
            },
            accel_nominal_ned_m_s2: Vector3::zeros(),
            accel_cmd_ned_m_s2: Vector3::zeros(),
            thrust_vector_ned_n: Vector3::z() * thrust_n,
            attitude_setpoint: AttitudeSetpoint::fixed(rd),
            attitude_error: AttitudeError::zero(),
            filter: FilterDiagnostics {
                active: None,
                min_h_m2: None,
                min_h_minus_delta_m2: None,
                filter_active: false,
                // What the filter itself reports for a non-finite chain state.
                flags: FilterFlags::NON_FINITE_STATE,
            },
            flags,
        }
    }
}

/// `v` normalised (after scaling by its largest component), or `None` if it is zero.
fn attitude_axis<T: Real>(v: &Vector3<T>) -> Option<Vector3<T>> {
    let s = v.amax();
    if s > T::zero() && s.is_finite() {
        Some((v / s).normalize())
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, UnitQuaternion};
    use proptest::prelude::*;

    fn quad() -> QuadParams<f64> {
        let j = Matrix3::new(
            0.029, 0.0005, -0.0003, 0.0005, 0.031, 0.0002, -0.0003, 0.0002, 0.055,
        );
        QuadParams::new(1.5, j, 9.81).unwrap()
    }

    fn controller() -> HierarchicalController<f64> {
        HierarchicalController::new(HierarchicalConfig::example3(quad()).unwrap()).unwrap()
    }

    #[test]
    fn parameters_are_validated_by_field() {
        let base = HierarchicalConfig::example3(quad()).unwrap();
        let cases: [(HierarchicalConfig<f64>, &str); 9] = [
            (HierarchicalConfig { kp: 0.0, ..base }, "kp"),
            (
                HierarchicalConfig {
                    kd: f64::NAN,
                    ..base
                },
                "kd",
            ),
            (HierarchicalConfig { mu_s: 0.07, ..base }, "mu"),
            (
                HierarchicalConfig {
                    blend_band_m2: -1.0,
                    ..base
                },
                "blend_band_m2",
            ),
            (
                HierarchicalConfig {
                    max_accel_m_s2: 0.0,
                    ..base
                },
                "max_accel_m_s2",
            ),
            (
                HierarchicalConfig {
                    max_tilt_rad: 1.6,
                    ..base
                },
                "max_tilt_rad",
            ),
            (
                HierarchicalConfig {
                    min_thrust_n: -1.0,
                    ..base
                },
                "min_thrust_n",
            ),
            (
                HierarchicalConfig {
                    min_thrust_n: 20.0,
                    ..base
                },
                "min_thrust_n",
            ),
            (
                HierarchicalConfig {
                    max_thrust_n: 14.0,
                    ..base
                },
                "max_thrust_n",
            ),
        ];
        for (cfg, field) in cases {
            assert_eq!(HierarchicalController::new(cfg).unwrap_err().field(), field);
        }
        assert!(HierarchicalController::new(HierarchicalConfig::example3(quad()).unwrap()).is_ok());
    }

    #[test]
    fn hover_at_the_setpoint_is_an_equilibrium() {
        let c = controller();
        let p = Vector3::new(1.0, -2.0, -3.0);
        let state = RigidBodyState::at_rest(p, 0.4);
        let out = c.step(&state, &ReferenceSample::at_rest(p, 0.4), &[]);
        assert!(out.flags.is_empty());
        assert!((out.command.thrust_n - 1.5 * 9.81).abs() < 1e-12);
        assert!(out.command.torque_frd_n_m.norm() < 1e-12);
        assert!(out.attitude_error.angle_rad < 1e-12);
    }

    #[test]
    fn the_thrust_vector_rejects_the_disturbance_estimate() {
        let c = controller();
        let p = Vector3::new(1.0, -2.0, -3.0);
        let state = RigidBodyState::at_rest(p, 0.0);
        let d = Vector3::new(0.8, -0.4, 0.2);
        let out = c.step_with_disturbance(&state, &ReferenceSample::at_rest(p, 0.0), &[], &d);
        // On the setpoint a_d = 0, so F = m (g e₃ − (0 − d̂)): the thrust leans against d̂.
        let expected = (Vector3::new(0.0, 0.0, 9.81) + d) * 1.5;
        assert!((out.thrust_vector_ned_n - expected).norm() < 1e-12);
        assert!(out.accel_cmd_ned_m_s2.norm() < 1e-12);
    }

    #[test]
    fn tilt_is_limited_keeping_the_vertical_component() {
        let c = controller();
        let state = RigidBodyState::at_rest(Vector3::zeros(), 0.0);
        // 10 m north of the vehicle: u* is limited to 10 m/s², more than tan 45° · g.
        let out = c.step(
            &state,
            &ReferenceSample::at_rest(Vector3::new(10.0, 0.0, 0.0), 0.0),
            &[],
        );
        assert!(out.flags.contains(HierarchicalFlags::NOMINAL_LIMITED));
        assert!(out.flags.contains(HierarchicalFlags::TILT_LIMITED));
        assert!((out.accel_nominal_ned_m_s2.norm() - 10.0).abs() < 1e-12);
        let f = out.thrust_vector_ned_n;
        assert!((f.z - 1.5 * 9.81).abs() < 1e-12, "vertical component kept");
        assert!(
            (f.x + f.z).abs() < 1e-12 && f.y.abs() < 1e-12,
            "tilt = 45°: b₃ towards south, so the thrust (along −b₃) pulls north"
        );
        let b3 = out
            .attitude_setpoint
            .world_from_body
            .matrix()
            .column(2)
            .into_owned();
        assert!((b3.z - core::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        // Level now: f = F · e₃ = m g.
        assert!((out.command.thrust_n - 1.5 * 9.81).abs() < 1e-12);
        // Asking to fall faster than g: least thrust, still a finite tilted axis.
        let mut r = ReferenceSample::at_rest(Vector3::zeros(), 0.0);
        r.acc_ned_m_s2 = Vector3::new(3.0, 0.0, 25.0);
        let out = c.step(&state, &r, &[]);
        assert!(out.flags.contains(HierarchicalFlags::TILT_LIMITED));
        // F = min_thrust · b₃ at 45°, projected on the level axis: below min_thrust, clamped.
        assert!(out.flags.contains(HierarchicalFlags::THRUST_LIMITED));
        assert!((out.command.thrust_n - 0.1 * 1.5 * 9.81).abs() < 1e-9);
        let b3 = out
            .attitude_setpoint
            .world_from_body
            .matrix()
            .column(2)
            .into_owned();
        assert!((b3 - Vector3::new(-1.0, 0.0, 1.0).normalize()).norm() < 1e-12);
    }

    #[test]
    fn f32_agrees_with_f64() {
        let c64 = controller();
        let q32 = QuadParams::new(1.5f32, quad().inertia_frd_kg_m2().cast::<f32>(), 9.81).unwrap();
        let c32 = HierarchicalController::new(HierarchicalConfig::example3(q32).unwrap()).unwrap();
        let s64 = RigidBodyState {
            pos_ned_m: Vector3::new(0.3, -0.2, -1.9),
            vel_ned_m_s: Vector3::new(0.8, 0.1, -0.1),
            world_from_body: UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.05, 0.4)),
            rate_frd_rad_s: Vector3::new(0.2, -0.1, 0.05),
        };
        let s32 = RigidBodyState {
            pos_ned_m: s64.pos_ned_m.cast::<f32>(),
            vel_ned_m_s: s64.vel_ned_m_s.cast::<f32>(),
            world_from_body: s64.world_from_body.cast::<f32>(),
            rate_frd_rad_s: s64.rate_frd_rad_s.cast::<f32>(),
        };
        let mut r64 = ReferenceSample::at_rest(Vector3::new(0.5, 0.0, -2.0), 0.3);
        r64.vel_ned_m_s = Vector3::new(1.0, 0.0, 0.0);
        r64.yaw_rate_rad_s = 0.2;
        let mut r32 = ReferenceSample::at_rest(r64.pos_ned_m.cast::<f32>(), 0.3);
        r32.vel_ned_m_s = r64.vel_ned_m_s.cast::<f32>();
        r32.yaw_rate_rad_s = 0.2;
        let o64 = [Obstacle::sphere(Vector3::new(1.6, 0.3, -2.0), 0.9, 1.8).unwrap()];
        let o32 = [Obstacle::sphere(Vector3::new(1.6f32, 0.3, -2.0), 0.9, 1.8).unwrap()];
        let a = c64.step(&s64, &r64, &o64);
        let b = c32.step(&s32, &r32, &o32);
        assert!(a.filter.filter_active && b.filter.filter_active);
        assert!((a.command.thrust_n - f64::from(b.command.thrust_n)).abs() < 1e-3);
        let dt = a.command.torque_frd_n_m - b.command.torque_frd_n_m.cast::<f64>();
        assert!(
            dt.norm() < 1e-3 * (1.0 + a.command.torque_frd_n_m.norm()),
            "{dt:?}"
        );
    }

    #[test]
    fn yaw_rate_feeds_forward_about_the_vertical() {
        let c = controller();
        let mut r = ReferenceSample::at_rest(Vector3::zeros(), 0.3);
        r.yaw_rate_rad_s = 0.5;
        r.yaw_acc_rad_s2 = 0.1;
        let out = c.step(&RigidBodyState::at_rest(Vector3::zeros(), 0.3), &r, &[]);
        assert!(
            (out.attitude_setpoint.rate_frd_rad_s - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-12
        );
        assert!(
            (out.attitude_setpoint.rate_dot_frd_rad_s2 - Vector3::new(0.0, 0.0, 0.1)).norm()
                < 1e-12
        );
    }

    #[test]
    fn nan_state_gives_hover_and_a_flag() {
        let c = controller();
        let mut state = RigidBodyState::at_rest(Vector3::zeros(), 0.0);
        state.vel_ned_m_s.y = f64::NAN;
        let out = c.step(
            &state,
            &ReferenceSample::at_rest(Vector3::zeros(), 0.0),
            &[],
        );
        assert!(out.flags.contains(HierarchicalFlags::NON_FINITE_STATE));
        assert!((out.command.thrust_n - 1.5 * 9.81).abs() < 1e-12);
        assert_eq!(out.command.torque_frd_n_m, Vector3::zeros());
        assert!(out.filter.flags.contains(FilterFlags::NON_FINITE_STATE));
    }

    fn wild() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -100.0..100.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(-f64::INFINITY),
            1 => Just(1e300),
            1 => Just(-1e300),
            1 => Just(0.0),
        ]
    }

    fn wild3() -> impl Strategy<Value = Vector3<f64>> {
        (wild(), wild(), wild()).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    proptest! {
        /// Any state, reference and obstacle: a finite command with thrust in the range.
        #[test]
        fn output_is_finite_for_any_input(
            p in wild3(), v in wild3(), w in wild3(), q in wild3(),
            rp in wild3(), rv in wild3(), ra in wild3(), yaw in wild(), yaw_rate in wild(),
            obstacle_offset in prop::array::uniform3(-3.0..3.0f64),
        ) {
            let c = controller();
            let state = RigidBodyState {
                pos_ned_m: p,
                vel_ned_m_s: v,
                world_from_body: UnitQuaternion::from_scaled_axis(q),
                rate_frd_rad_s: w,
            };
            let mut r = ReferenceSample::at_rest(rp, yaw);
            r.vel_ned_m_s = rv;
            r.acc_ned_m_s2 = ra;
            r.yaw_rate_rad_s = yaw_rate;
            let center = if all_finite(&p) { p } else { Vector3::zeros() }
                + Vector3::from(obstacle_offset);
            let obstacles = match Obstacle::sphere(center, 0.9, 1.8) {
                Ok(o) => [o],
                Err(_) => [Obstacle::sphere(Vector3::zeros(), 0.9, 1.8).unwrap()],
            };
            let out = c.step(&state, &r, &obstacles);
            let (lo, hi) = c.thrust_range_n();
            prop_assert!(out.command.thrust_n >= lo && out.command.thrust_n <= hi);
            prop_assert!(all_finite(&out.command.torque_frd_n_m));
            prop_assert!(all_finite(&out.accel_cmd_ned_m_s2));
            prop_assert!(out.attitude_setpoint.world_from_body.matrix().iter().all(|x| x.is_finite()));
        }
    }
}
