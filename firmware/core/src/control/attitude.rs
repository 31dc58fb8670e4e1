//! Geometric attitude control on SO(3) and the attitude setpoint from a thrust axis.
//!
//! The law is the attitude part of T. Lee, M. Leok, N. H. McClamroch, "Geometric tracking
//! control of a quadrotor UAV on SE(3)", IEEE CDC 2010 (their attitude errors and moment), in
//! this crate's conventions (world NED, body FRD, R = `world_from_body`, ω in body FRD; Lee et
//! al. also take e₃ along gravity, so their equations carry over unchanged):
//!
//! - rotation error e_R = ½ vee(R_dᵀR − RᵀR_d) (= sin θ · axis of R_dᵀR, dimensionless);
//! - rate error e_ω = ω − RᵀR_d ω_d (ω_d is the desired rate in the desired body frame);
//! - moment τ = −K_R e_R − K_ω e_ω + ω × Jω − J(ω̂ RᵀR_d ω_d − RᵀR_d ω̇_d), with K_R, K_ω
//!   diagonal and positive (per-axis gains);
//! - error function Ψ = ½ tr(I − R_dᵀR) = 1 − cos θ ∈ \[0, 2\], θ the angle of R_dᵀR;
//! - optionally ([`AttitudeGains::with_max_rate`]) the proportional moment −K_R e_R written as
//!   a rate setpoint ω_r = −K_ω⁻¹K_R e_R whose norm is limited, so that large errors are
//!   turned at a bounded rate within what the rotors can give.
//!
//! With this τ the closed loop is J ė_ω = −K_R e_R − K_ω e_ω, and Ψ̇ = e_R · e_ω. For an
//! **isotropic** K_R = k_R I (any positive K_ω) the function V = ½ e_ωᵀJ e_ω + k_R Ψ therefore
//! obeys V̇ = −e_ωᵀK_ω e_ω ≤ 0 everywhere on SO(3) × ℝ³, and the equilibrium is exponentially
//! stable from Ψ(0) < 2 with ‖e_ω(0)‖² < 2k_R(2 − Ψ(0))/λ_max(J) (Lee et al., Prop. 1). With
//! per-axis K_R the loop is still locally exponentially stable (near R_d it linearises to
//! J θ̈ + K_ω θ̇ + K_R θ = 0 with symmetric positive-definite coefficients), but V above is no
//! longer a Lyapunov function. Every 180° error is a critical point of Ψ (e_R = 0 there): the
//! controller produces no restoring moment exactly at θ = π, and leaves it at any perturbation.
//!
//! The setpoint builder [`attitude_from_thrust_axis`] turns a desired body down axis b₃_d (the
//! thrust acts along −b₃_d) and a heading ψ_d into R_d = \[b₁ b₂ b₃\]: with
//! y_c = (−sin ψ_d, cos ψ_d, 0), b₁ = (y_c × b₃)/‖y_c × b₃‖ and b₂ = b₃ × b₁. This is Lee et
//! al.'s heading projection written with the heading's right axis (as PX4 does), so that for an
//! upright thrust axis (b₃·e₃ > 0) the ZYX heading atan2(R₂₁, R₁₁) of R_d is exactly ψ_d. Where
//! y_c × b₃ vanishes (b₃ horizontal along ±y_c: a 90° roll) the heading is undefined; there the
//! builder switches to b₂ = (b₃ × x_c)/‖b₃ × x_c‖, b₁ = b₂ × b₃ with x_c = (cos ψ_d, sin ψ_d, 0),
//! which is well conditioned exactly there, so the result is always a finite rotation.

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::error::{finite, positive, ParamError};
use crate::real::{all_finite, lit, Real};
use crate::vehicle::QuadParams;

const K_R_FIELDS: [&str; 3] = ["k_r_n_m[0]", "k_r_n_m[1]", "k_r_n_m[2]"];
const K_OMEGA_FIELDS: [&str; 3] = ["k_omega_n_m_s[0]", "k_omega_n_m_s[1]", "k_omega_n_m_s[2]"];

/// Below this ‖y_c × b₃‖ (the sine of the angle between the thrust axis and the heading's right
/// axis, about 0.06°) the builder uses its fallback construction.
const DEGENERATE_SINE: f64 = 1e-3;

/// The per-axis gains K_R = diag(k_r) \[N·m\] (per unit of e_R, i.e. N·m/rad near the setpoint)
/// and K_ω = diag(k_ω) \[N·m·s/rad\], all positive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeGains<T: Real> {
    k_r_n_m: Vector3<T>,
    k_omega_n_m_s: Vector3<T>,
    max_rate_rad_s: Option<T>,
}

impl<T: Real> AttitudeGains<T> {
    /// Per-axis gains (body FRD roll, pitch, yaw); every component finite and > 0.
    pub fn new(k_r_n_m: Vector3<T>, k_omega_n_m_s: Vector3<T>) -> Result<Self, ParamError> {
        for i in 0..3 {
            positive(K_R_FIELDS[i], k_r_n_m[i])?;
            positive(K_OMEGA_FIELDS[i], k_omega_n_m_s[i])?;
        }
        Ok(Self {
            k_r_n_m,
            k_omega_n_m_s,
            max_rate_rad_s: None,
        })
    }

    /// The same gains with the proportional action limited to a rate: the moment is written
    /// as −K_ω(e_ω − ω_r) with ω_r = −K_ω⁻¹K_R e_R, and ‖ω_r‖ is cut to `max_rate_rad_s`
    /// (as PX4's attitude → rate cascade limits the rate setpoint). Where the cut does not act
    /// the moment is exactly the law above; where it does, a large attitude error turns the
    /// vehicle at the limited rate, damped, instead of asking for a moment K_R e_R that the
    /// rotors cannot give (a saturated proportional moment overrides the damping and the
    /// vehicle overshoots or tumbles).
    pub fn with_max_rate(mut self, max_rate_rad_s: T) -> Result<Self, ParamError> {
        self.max_rate_rad_s = Some(positive("max_rate_rad_s", max_rate_rad_s)?);
        Ok(self)
    }

    /// The rate limit of the proportional action, if any \[rad/s\].
    pub fn max_rate_rad_s(&self) -> Option<T> {
        self.max_rate_rad_s
    }

    /// The same gains on every axis: K_R = k_R I (the case with the Lyapunov function
    /// V = ½ e_ωᵀJe_ω + k_R Ψ), K_ω = k_ω I.
    pub fn isotropic(k_r_n_m: T, k_omega_n_m_s: T) -> Result<Self, ParamError> {
        Self::new(Vector3::repeat(k_r_n_m), Vector3::repeat(k_omega_n_m_s))
    }

    /// Per-axis gains that give each body axis (with its diagonal inertia J_ii) the
    /// small-angle natural frequency ω_n and damping ratio ζ: k_R,i = J_ii ω_n²,
    /// k_ω,i = 2ζω_n J_ii.
    pub fn from_bandwidth(
        inertia_frd_kg_m2: &Matrix3<T>,
        natural_freq_rad_s: T,
        damping_ratio: T,
    ) -> Result<Self, ParamError> {
        let w = positive("natural_freq_rad_s", natural_freq_rad_s)?;
        let z = positive("damping_ratio", damping_ratio)?;
        let j = Vector3::new(
            inertia_frd_kg_m2[(0, 0)],
            inertia_frd_kg_m2[(1, 1)],
            inertia_frd_kg_m2[(2, 2)],
        );
        Self::new(j * (w * w), j * (lit::<T>(2.0) * z * w))
    }

    /// diag(K_R) \[N·m\].
    pub fn k_r_n_m(&self) -> &Vector3<T> {
        &self.k_r_n_m
    }

    /// diag(K_ω) \[N·m·s/rad\].
    pub fn k_omega_n_m_s(&self) -> &Vector3<T> {
        &self.k_omega_n_m_s
    }

    /// True when K_R = k_R I, the case in which V = ½ e_ωᵀJe_ω + k_R Ψ is non-increasing.
    pub fn is_isotropic(&self) -> bool {
        self.k_r_n_m.x == self.k_r_n_m.y && self.k_r_n_m.y == self.k_r_n_m.z
    }
}

/// The desired attitude and its rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint<T: Real> {
    /// R_d: desired body FRD to world NED.
    pub world_from_body: Rotation3<T>,
    /// ω_d: desired angular rate in the desired body frame \[rad/s\].
    pub rate_frd_rad_s: Vector3<T>,
    /// ω̇_d: its time derivative, desired body frame \[rad/s²\].
    pub rate_dot_frd_rad_s2: Vector3<T>,
}

impl<T: Real> AttitudeSetpoint<T> {
    /// A constant attitude R_d (ω_d = ω̇_d = 0).
    pub fn fixed(world_from_body: Rotation3<T>) -> Self {
        Self {
            world_from_body,
            rate_frd_rad_s: Vector3::zeros(),
            rate_dot_frd_rad_s2: Vector3::zeros(),
        }
    }
}

/// The attitude and rate errors of Lee et al.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeError<T: Real> {
    /// e_R = ½ vee(R_dᵀR − RᵀR_d), body FRD (‖e_R‖ = sin θ).
    pub rotation: Vector3<T>,
    /// e_ω = ω − RᵀR_d ω_d, body FRD \[rad/s\].
    pub rate_frd_rad_s: Vector3<T>,
    /// Ψ = ½ tr(I − R_dᵀR) = 1 − cos θ ∈ \[0, 2\].
    pub psi: T,
    /// θ ∈ \[0, π\]: the angle of the rotation R_dᵀR \[rad\].
    pub angle_rad: T,
}

impl<T: Real> AttitudeError<T> {
    /// All zero (what a degenerate step reports).
    pub fn zero() -> Self {
        Self {
            rotation: Vector3::zeros(),
            rate_frd_rad_s: Vector3::zeros(),
            psi: T::zero(),
            angle_rad: T::zero(),
        }
    }
}

/// Conditions the attitude controller met and handled; empty in normal operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AttitudeFlags(u8);

impl AttitudeFlags {
    /// R, ω or the setpoint had a NaN or infinite component: the torque is zero.
    pub const NON_FINITE_INPUT: Self = Self(1);
    /// Finite input so large that the torque overflowed: the torque is zero.
    pub const NON_FINITE_RESULT: Self = Self(2);
}

crate::flags::impl_flag_set!(AttitudeFlags);

/// The moment and the errors of one attitude step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeOutput<T: Real> {
    /// τ, body FRD \[N·m\] (always finite).
    pub torque_frd_n_m: Vector3<T>,
    /// The errors (zero when the input was not finite).
    pub error: AttitudeError<T>,
    /// Degenerate conditions met.
    pub flags: AttitudeFlags,
}

/// The geometric attitude controller: gains and the inertia J it compensates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeController<T: Real> {
    gains: AttitudeGains<T>,
    inertia_frd_kg_m2: Matrix3<T>,
}

impl<T: Real> AttitudeController<T> {
    /// A controller for the vehicle `params` (its inertia J) with `gains`.
    pub fn new(params: &QuadParams<T>, gains: AttitudeGains<T>) -> Self {
        Self {
            gains,
            inertia_frd_kg_m2: *params.inertia_frd_kg_m2(),
        }
    }

    /// The gains.
    pub fn gains(&self) -> &AttitudeGains<T> {
        &self.gains
    }

    /// J \[kg·m²\].
    pub fn inertia_frd_kg_m2(&self) -> &Matrix3<T> {
        &self.inertia_frd_kg_m2
    }

    /// τ = −K_R e_R − K_ω e_ω + ω × Jω − J(ω̂ RᵀR_d ω_d − RᵀR_d ω̇_d) at attitude
    /// `world_from_body` (R) and body rate `rate_frd_rad_s` (ω). Never panics; a non-finite
    /// input (or an overflow) gives zero torque and a flag.
    pub fn torque(
        &self,
        world_from_body: &Rotation3<T>,
        rate_frd_rad_s: &Vector3<T>,
        setpoint: &AttitudeSetpoint<T>,
    ) -> AttitudeOutput<T> {
        let mut flags = AttitudeFlags::empty();
        let r = world_from_body.matrix();
        let rd = setpoint.world_from_body.matrix();
        let finite_input = r.iter().all(|x| x.is_finite())
            && rd.iter().all(|x| x.is_finite())
            && all_finite(rate_frd_rad_s)
            && all_finite(&setpoint.rate_frd_rad_s)
            && all_finite(&setpoint.rate_dot_frd_rad_s2);
        if !finite_input {
            flags.insert(AttitudeFlags::NON_FINITE_INPUT);
            return AttitudeOutput {
                torque_frd_n_m: Vector3::zeros(),
                error: AttitudeError::zero(),
                flags,
            };
        }
        let error = attitude_error(world_from_body, rate_frd_rad_s, setpoint);
        let j = &self.inertia_frd_kg_m2;
        let w = rate_frd_rad_s;
        // RᵀR_d maps the desired body frame into the current one.
        let body_from_desired = r.transpose() * rd;
        let wd_body = body_from_desired * setpoint.rate_frd_rad_s;
        let wd_dot_body = body_from_desired * setpoint.rate_dot_frd_rad_s2;
        let mut proportional = -self.gains.k_r_n_m.component_mul(&error.rotation);
        if let Some(max_rate) = self.gains.max_rate_rad_s {
            // ω_r = −K_ω⁻¹K_R e_R, limited in norm; the moment's part is K_ω ω_r.
            let rate_setpoint = proportional.component_div(&self.gains.k_omega_n_m_s);
            let n = rate_setpoint.norm();
            if n > max_rate {
                proportional =
                    (rate_setpoint * (max_rate / n)).component_mul(&self.gains.k_omega_n_m_s);
            }
        }
        let mut torque = proportional
            - self
                .gains
                .k_omega_n_m_s
                .component_mul(&error.rate_frd_rad_s)
            + w.cross(&(j * w))
            - j * (w.cross(&wd_body) - wd_dot_body);
        if !all_finite(&torque) {
            flags.insert(AttitudeFlags::NON_FINITE_RESULT);
            torque = Vector3::zeros();
        }
        AttitudeOutput {
            torque_frd_n_m: torque,
            error,
            flags,
        }
    }
}

/// vee of the skew-symmetric part of `m`: for m = x̂ it returns x.
#[inline]
pub fn vee_skew<T: Real>(m: &Matrix3<T>) -> Vector3<T> {
    let half = lit::<T>(0.5);
    Vector3::new(
        (m[(2, 1)] - m[(1, 2)]) * half,
        (m[(0, 2)] - m[(2, 0)]) * half,
        (m[(1, 0)] - m[(0, 1)]) * half,
    )
}

/// The errors e_R, e_ω, Ψ and θ of attitude R = `world_from_body` and rate ω =
/// `rate_frd_rad_s` against `setpoint` (no finiteness check; non-finite input gives
/// non-finite errors).
pub fn attitude_error<T: Real>(
    world_from_body: &Rotation3<T>,
    rate_frd_rad_s: &Vector3<T>,
    setpoint: &AttitudeSetpoint<T>,
) -> AttitudeError<T> {
    let r = world_from_body.matrix();
    let rd = setpoint.world_from_body.matrix();
    let e = rd.transpose() * r;
    // ½ vee(E − Eᵀ) = vee of the skew part of E.
    let rotation = vee_skew(&e);
    let body_from_desired = e.transpose();
    let rate = rate_frd_rad_s - body_from_desired * setpoint.rate_frd_rad_s;
    let cos_angle = ((e.trace() - T::one()) * lit::<T>(0.5)).clamp(-T::one(), T::one());
    // atan2(sin θ, cos θ) with sin θ = ‖e_R‖: accurate at both ends of [0, π].
    let angle_rad = rotation.norm().atan2(cos_angle);
    AttitudeError {
        rotation,
        rate_frd_rad_s: rate,
        psi: T::one() - cos_angle,
        angle_rad,
    }
}

/// R_d = \[b₁ b₂ b₃\] from the desired body down axis `thrust_axis_ned` (b₃_d, world NED; it
/// is normalised here, the thrust acts along −b₃_d) and the heading `heading_rad` (ψ_d, from
/// north towards east). See the module header for the construction and its fallback.
///
/// Returns `None` when b₃_d is zero or not finite, or ψ_d is not finite.
pub fn attitude_from_thrust_axis<T: Real>(
    thrust_axis_ned: &Vector3<T>,
    heading_rad: T,
) -> Option<Rotation3<T>> {
    if !all_finite(thrust_axis_ned) || finite("heading_rad", heading_rad).is_err() {
        return None;
    }
    // Scale by the largest component before normalising, so that tiny or huge (finite)
    // vectors neither underflow nor overflow.
    let scale = thrust_axis_ned.amax();
    if !(scale > T::zero()) {
        return None;
    }
    let b3 = (thrust_axis_ned / scale).normalize();
    let (s, c) = heading_rad.sin_cos();
    let y_c = Vector3::new(-s, c, T::zero());
    let cross = y_c.cross(&b3);
    let (b1, b2) = if cross.norm() >= lit::<T>(DEGENERATE_SINE) {
        let b1 = orthonormal_to(&cross, &b3);
        (b1, b3.cross(&b1))
    } else {
        let x_c = Vector3::new(c, s, T::zero());
        let b2 = orthonormal_to(&b3.cross(&x_c), &b3);
        (b2.cross(&b3), b2)
    };
    let m = Matrix3::from_columns(&[b1, b2, b3]);
    if m.iter().all(|x| x.is_finite()) {
        Some(Rotation3::from_matrix_unchecked(m))
    } else {
        None
    }
}

/// `v` with its component along the unit vector `axis` removed, normalised (one Gram–Schmidt
/// step: keeps the result orthogonal to `axis` to rounding even when `v` was computed from
/// nearly parallel vectors).
fn orthonormal_to<T: Real>(v: &Vector3<T>, axis: &Vector3<T>) -> Vector3<T> {
    let w = v - axis * axis.dot(v);
    w.normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::heading_rad;
    use core::f64::consts::{FRAC_PI_2, PI};
    use nalgebra::UnitQuaternion;
    use proptest::prelude::*;

    fn quad() -> QuadParams<f64> {
        let j = Matrix3::new(
            0.029, 0.0005, -0.0003, 0.0005, 0.031, 0.0002, -0.0003, 0.0002, 0.055,
        );
        QuadParams::new(1.5, j, 9.81).unwrap()
    }

    fn orthonormality_error(r: &Rotation3<f64>) -> f64 {
        let m = r.matrix();
        (m.transpose() * m - Matrix3::identity()).abs().max() + (m.determinant() - 1.0).abs()
    }

    /// The rate limit leaves small errors' moment unchanged and caps large ones at
    /// K_ω ω_r with ‖ω_r‖ = the limit (here at rest, so the damping term is zero).
    #[test]
    fn rate_limit_caps_only_large_errors() {
        let q = quad();
        let gains = AttitudeGains::from_bandwidth(q.inertia_frd_kg_m2(), 40.0, 0.9).unwrap();
        let free = AttitudeController::new(&q, gains);
        let limited = AttitudeController::new(&q, gains.with_max_rate(3.0).unwrap());
        let at_rest = Vector3::zeros();
        let sp = AttitudeSetpoint::fixed(Rotation3::identity());
        // 0.05 rad about x: ω_r = (k_R/k_ω) e_R = 22.2 · 0.05 = 1.1 rad/s < 3.
        let small = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.05);
        let a = free.torque(&small, &at_rest, &sp).torque_frd_n_m;
        let b = limited.torque(&small, &at_rest, &sp).torque_frd_n_m;
        assert!((a - b).norm() < 1e-15);
        // 1 rad about a tilted axis: capped.
        let axis = nalgebra::Unit::new_normalize(Vector3::new(1.0, -0.5, 0.3));
        let big = Rotation3::from_axis_angle(&axis, 1.0);
        let t = limited.torque(&big, &at_rest, &sp).torque_frd_n_m;
        let unlimited = free.torque(&big, &at_rest, &sp).torque_frd_n_m;
        // The ω×Jω and feed-forward terms vanish at rest with a fixed setpoint.
        let rate = t.component_div(gains.k_omega_n_m_s());
        assert!((rate.norm() - 3.0).abs() < 1e-12, "{}", rate.norm());
        assert!(t.norm() < unlimited.norm());
        // Same direction as the unlimited rate setpoint.
        let free_rate = unlimited.component_div(gains.k_omega_n_m_s());
        assert!((rate.normalize() - free_rate.normalize()).norm() < 1e-12);
        assert_eq!(
            AttitudeGains::isotropic(1.0, 1.0)
                .unwrap()
                .with_max_rate(0.0)
                .unwrap_err()
                .field(),
            "max_rate_rad_s"
        );
    }

    #[test]
    fn level_thrust_axis_gives_the_heading_rotation() {
        let r = attitude_from_thrust_axis(&Vector3::new(0.0, 0.0, 3.0), 0.7).unwrap();
        let expected = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7);
        assert!((r.matrix() - expected.matrix()).abs().max() < 1e-15);
    }

    proptest! {
        /// For any upright thrust axis and heading: R_d is a rotation, its third column is b₃_d
        /// and its ZYX heading is ψ_d.
        #[test]
        fn builder_keeps_axis_and_heading(
            x in -1.0..1.0f64, y in -1.0..1.0f64, z in 0.01..1.0f64, psi in -PI..PI,
        ) {
            let b3 = Vector3::new(x, y, z);
            let r = attitude_from_thrust_axis(&b3, psi).unwrap();
            prop_assert!(orthonormality_error(&r) < 1e-12);
            prop_assert!((r.matrix().column(2) - b3.normalize()).norm() < 1e-12);
            let dpsi = heading_rad(r.matrix()) - psi;
            let wrapped = (dpsi + PI).rem_euclid(2.0 * PI) - PI;
            prop_assert!(wrapped.abs() < 1e-9, "heading off by {}", wrapped);
        }

        /// Any finite non-zero axis, including horizontal and inverted ones, gives a rotation
        /// with that third column; f32 too.
        #[test]
        fn builder_is_total_on_nonzero_axes(
            x in -1.0..1.0f64, y in -1.0..1.0f64, z in -1.0..1.0f64, psi in -10.0..10.0f64,
        ) {
            let b3 = Vector3::new(x, y, z);
            prop_assume!(b3.norm() > 1e-9);
            let r = attitude_from_thrust_axis(&b3, psi).unwrap();
            prop_assert!(orthonormality_error(&r) < 1e-12);
            prop_assert!((r.matrix().column(2) - b3.normalize()).norm() < 1e-12);
            let r32 = attitude_from_thrust_axis(&b3.cast::<f32>(), psi as f32).unwrap();
            let m = r32.matrix();
            prop_assert!((m.transpose() * m - Matrix3::identity()).abs().max() < 1e-5);
        }
    }

    #[test]
    fn builder_handles_the_degenerate_axis_without_nan() {
        for psi in [0.0, 0.3, -2.0, FRAC_PI_2] {
            let y_c = Vector3::new(-f64::sin(psi), psi.cos(), 0.0);
            for b3 in [y_c, -y_c, y_c + Vector3::new(1e-7, 0.0, 1e-9)] {
                let r = attitude_from_thrust_axis(&b3, psi).unwrap();
                assert!(orthonormality_error(&r) < 1e-12);
                assert!((r.matrix().column(2) - b3.normalize()).norm() < 1e-12);
            }
        }
        // Tiny and huge finite axes are fine; zero and non-finite ones are refused.
        assert!(attitude_from_thrust_axis(&Vector3::new(1e-300, 0.0, 1e-300), 0.0).is_some());
        assert!(attitude_from_thrust_axis(&Vector3::new(1e300, 0.0, 1e308), 0.0).is_some());
        assert!(attitude_from_thrust_axis(&Vector3::<f64>::zeros(), 0.0).is_none());
        assert!(attitude_from_thrust_axis(&Vector3::new(0.0, f64::NAN, 1.0), 0.0).is_none());
        assert!(attitude_from_thrust_axis(&Vector3::new(0.0, 0.0, 1.0), f64::INFINITY).is_none());
    }

    #[test]
    fn errors_of_a_known_rotation() {
        let rd = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4f64);
        let axis = Vector3::new(1.0, -2.0, 0.5).normalize();
        let theta = 2.5f64;
        let r = rd * Rotation3::from_scaled_axis(axis * theta);
        let sp = AttitudeSetpoint::fixed(rd);
        let e = attitude_error(&r, &Vector3::new(0.1, 0.2, 0.3), &sp);
        assert!((e.rotation - axis * theta.sin()).norm() < 1e-14);
        assert!((e.angle_rad - theta).abs() < 1e-14);
        assert!((e.psi - (1.0 - theta.cos())).abs() < 1e-14);
        assert!((e.rate_frd_rad_s - Vector3::new(0.1, 0.2, 0.3)).norm() < 1e-15);
        // Small angles keep their precision (acos of (tr − 1)/2 would return 0 here).
        let r = rd * Rotation3::from_scaled_axis(axis * 1e-9);
        let e = attitude_error(&r, &Vector3::zeros(), &sp);
        assert!((e.angle_rad - 1e-9).abs() < 1e-15, "{}", e.angle_rad);
    }

    #[test]
    fn torque_matches_the_formula() {
        let p = quad();
        let gains =
            AttitudeGains::new(Vector3::new(3.0, 3.5, 1.0), Vector3::new(0.4, 0.5, 0.2)).unwrap();
        let c = AttitudeController::new(&p, gains);
        let r = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 1.0));
        let rd = Rotation3::from_scaled_axis(Vector3::new(-0.1, 0.4, 0.2));
        let w = Vector3::new(0.5, -1.0, 2.0);
        let sp = AttitudeSetpoint {
            world_from_body: rd,
            rate_frd_rad_s: Vector3::new(0.2, 0.1, -0.3),
            rate_dot_frd_rad_s2: Vector3::new(1.0, -2.0, 0.5),
        };
        let out = c.torque(&r, &w, &sp);
        assert!(out.flags.is_empty());
        // Written out with quaternions, independently of the matrix code above.
        let q = UnitQuaternion::from_rotation_matrix(&r);
        let qd = UnitQuaternion::from_rotation_matrix(&rd);
        let body_from_desired = q.inverse() * qd;
        let wd = body_from_desired * sp.rate_frd_rad_s;
        let wd_dot = body_from_desired * sp.rate_dot_frd_rad_s2;
        let em =
            (rd.matrix().transpose() * r.matrix() - r.matrix().transpose() * rd.matrix()) * 0.5;
        let er = Vector3::new(em[(2, 1)], em[(0, 2)], em[(1, 0)]);
        let ew = w - wd;
        let j = p.inertia_frd_kg_m2();
        let expected = -Vector3::new(3.0 * er.x, 3.5 * er.y, 1.0 * er.z)
            - Vector3::new(0.4 * ew.x, 0.5 * ew.y, 0.2 * ew.z)
            + w.cross(&(j * w))
            - j * (w.cross(&wd) - wd_dot);
        assert!((out.torque_frd_n_m - expected).norm() < 1e-14);
    }

    #[test]
    fn at_the_setpoint_only_the_gyroscopic_terms_remain() {
        let p = quad();
        let c = AttitudeController::new(&p, AttitudeGains::isotropic(3.0, 0.5).unwrap());
        let rd = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.2, 1.0));
        let wd = Vector3::new(0.3, 0.2, -1.0);
        let sp = AttitudeSetpoint {
            world_from_body: rd,
            rate_frd_rad_s: wd,
            rate_dot_frd_rad_s2: Vector3::new(0.5, 0.0, 0.1),
        };
        let out = c.torque(&rd, &wd, &sp);
        // e = 0 and ω = ω_d: τ = ω × Jω + Jω̇_d, i.e. exactly what keeps ω on ω_d.
        let j = p.inertia_frd_kg_m2();
        let expected = wd.cross(&(j * wd)) + j * sp.rate_dot_frd_rad_s2;
        assert!((out.torque_frd_n_m - expected).norm() < 1e-15);
        assert!(out.error.angle_rad < 1e-15 && out.error.psi.abs() < 1e-15);
    }

    #[test]
    fn non_finite_input_gives_zero_torque_and_a_flag() {
        let p = quad();
        let c = AttitudeController::new(&p, AttitudeGains::isotropic(3.0, 0.5).unwrap());
        let sp = AttitudeSetpoint::fixed(Rotation3::identity());
        let out = c.torque(
            &Rotation3::identity(),
            &Vector3::new(f64::NAN, 0.0, 0.0),
            &sp,
        );
        assert_eq!(out.torque_frd_n_m, Vector3::zeros());
        assert!(out.flags.contains(AttitudeFlags::NON_FINITE_INPUT));
        let out = c.torque(
            &Rotation3::identity(),
            &Vector3::new(1e200, 1e200, 0.0),
            &sp,
        );
        assert_eq!(out.torque_frd_n_m, Vector3::zeros());
        assert!(out.flags.contains(AttitudeFlags::NON_FINITE_RESULT));
    }

    #[test]
    fn gains_are_validated_by_field() {
        let e = AttitudeGains::new(Vector3::new(1.0, 0.0, 1.0), Vector3::repeat(1.0)).unwrap_err();
        assert_eq!(e.field(), "k_r_n_m[1]");
        let e =
            AttitudeGains::new(Vector3::repeat(1.0), Vector3::new(1.0, 1.0, f64::NAN)).unwrap_err();
        assert_eq!(e.field(), "k_omega_n_m_s[2]");
        let e = AttitudeGains::from_bandwidth(quad().inertia_frd_kg_m2(), -1.0, 0.7).unwrap_err();
        assert_eq!(e.field(), "natural_freq_rad_s");
        let g = AttitudeGains::from_bandwidth(quad().inertia_frd_kg_m2(), 20.0, 0.8).unwrap();
        assert!((g.k_r_n_m().x - 0.029 * 400.0).abs() < 1e-12);
        assert!((g.k_omega_n_m_s().z - 0.055 * 32.0).abs() < 1e-12);
        assert!(!g.is_isotropic() && AttitudeGains::isotropic(1.0, 1.0).unwrap().is_isotropic());
    }
}
