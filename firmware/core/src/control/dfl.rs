//! The quadrotor's dynamic-feedback-linearization (DFL) controller of the paper's Example 4, in
//! world NED / body FRD (thrust f > 0 along −z_b).
//!
//! Equations of the DFL of docs/math.md §15 implemented here (NED/FRD signs):
//!
//! - §1: the model v̇ = g e₃ − (f/m) R e₃, Ṙ = R\[ω\]×, Jω̇ = τ − ω×Jω (any SPD J), and the
//!   dynamic extension ḟ = f_d, ḟ_d = ū₁ — the [`ThrustCompensator`].
//! - §5 (§8 signs): the state map z(x) of the barrier, [`flat_state`]:
//!   z₁ = p, z₂ = v, z₃ = a = g e₃ − (f/m) r₃, z₄ = j = −(1/m) R (f ω_y, −f ω_x, ḟ)ᵀ,
//!   ψ = atan2(R₂₁, R₁₁), ψ̇ = (R₃₂ω_y + R₃₃ω_z)/(1 − R₃₁²); and its inverse (flat → state,
//!   f > 0 branch), [`state_from_flat`], in the NED form worked out below.
//! - §4: u* of the 4th-order chain law ([`ChainTracking`]) and ψ̈_cmd of the yaw law
//!   ([`YawTracking`]); ‖u*‖ is limited before the filter ([`clamp_norm`], docs/math.md §10).
//! - The paper's barrier (20) (Remark 4: h = ‖e‖² + μ eᵀ(q z₂ + z₄), μ = 0.05, q = 8) through
//!   [`BarrierFilter`]`<T, 4>`, which turns u* into the safe snap w.
//! - §3 steps 1–8, the control law (w, ψ̈_cmd) → (ū₁, α) → τ, [`linearizing_input`] and
//!   [`body_torque`], with §8's step 1 b = −m Rᵀ w:
//!   ū₁ = b₃ + f(ω_x² + ω_y²), α_x = ω_yω_z − (b₂ + 2ḟω_x)/f, α_y = −ω_xω_z + (b₁ − 2ḟω_y)/f,
//!   α_z = [D ψ̈_cmd − Ṙ₃₁(2R₃₁ψ̇ − ω_x) − R₃₂α_y]/R₃₃ (D = 1 − R₃₁², Ṙ₃₁ = R₃₂ω_z − R₃₃ω_y),
//!   τ = Jα + ω×(Jω); the thrust sent is the compensator **state** f; then the exact ZOH update
//!   f ← f + ḟΔt + ½ū₁Δt², ḟ ← ḟ + ū₁Δt.
//! - §2 (NED): the snap s = −(1/m) R [ū₁e₃ + 2ḟ(ω×e₃) + f ω×(ω×e₃) + f α×e₃], used to report
//!   the snap actually realised when a guard changed (ū₁, α), [`realised_snap`].
//!
//! Inverse map in NED (§5 rewritten with §8's signs): t = g e₃ − a, f = m‖t‖, r₃ = t/‖t‖,
//! y_c = (−sin ψ, cos ψ, 0), r₁ = y_c×r₃/‖y_c×r₃‖, r₂ = r₃×r₁, ḟ = −m r₃ᵀj,
//! ω_x = m r₂ᵀj/f, ω_y = −m r₁ᵀj/f, ω_z = ((1 − R₃₁²)ψ̇ − R₃₂ω_y)/R₃₃.
//!
//! # Guards (what [`DflController::step`] does outside the regular domain f > 0, R₃₃ > 0)
//!
//! Flags in [`DflFlags`]; whenever a guard acts, exactness (p⁽⁴⁾ = w) is lost for that tick and
//! [`DflOutput::snap_ned_m_s4`] reports the snap of §2 for the (ū₁, α) actually applied.
//!
//! - **Nominal limit** (`NOMINAL_LIMITED`): u* is scaled to ‖u*‖ ≤ `max_nominal_snap_m_s4`
//!   before the filter, so the filter's guarantee holds for the limited command.
//! - **Thrust guard** (`THRUST_GUARD`), f ∈ [`min_thrust_n`, `max_thrust_n`] always:
//!   1. on entry, a compensator outside the range (set by the user, or by
//!      [`ThrustCompensator::accept_applied`]) is clamped into it, and a rate ḟ that points
//!      further out (ḟ > 0 at the upper bound, ḟ < 0 at the lower) is zeroed;
//!   2. at a bound with ḟ = 0, a ū₁ that pushes further out is zeroed (so the reported ū₁ and
//!      snap are what is applied);
//!   3. if the exact update would leave the range, f is clamped to the bound and ḟ is set to
//!      zero unless it already points back into the range (anti-windup of the double
//!      integrator: the state never winds up beyond the bound).
//!
//!   The law always divides by an f ≥ `min_thrust_n` > 0.
//! - **Tilt guard** (`TILT_GUARD`), R₃₃ < cos(`max_tilt_rad`): the DFL (which divides by R₃₃)
//!   is not evaluated. Instead the vehicle is righted with a critically damped law at
//!   λ = `righting_lambda_rad_s`: α = λ²(e₃ × ρ) − 2λω with ρ = Rᵀe₃ the world down axis in body
//!   axes (e₃ × ρ = (−R₃₂, R₃₁, 0), normalised when upside down, and a fixed body-x axis when
//!   exactly inverted), so the yaw correction is dropped and the yaw rate damped; and
//!   ū₁ = λ²(m g − f) − 2λḟ steers the thrust to hover. The barrier's guarantee is not kept while
//!   the tilt guard is active (the snap is whatever righting produces); the filter is still
//!   evaluated for its diagnostics.
//! - **Non-finite input** (`NON_FINITE_STATE`: state or compensator NaN/∞;
//!   `NON_FINITE_RESULT`: finite input so large that the arithmetic overflowed): the command is
//!   the compensator's f clamped into the guards (m g if f is not finite) with zero torque;
//!   the compensator is set to (that f, ḟ = 0); ū₁, α and the snap are reported as 0.
//!   A non-finite reference gives u* = 0 in the filter and ψ̈_cmd = 0 (`NON_FINITE_REFERENCE`).
//!   A non-finite or negative Δt skips the integration (`INVALID_DT`). Nothing panics, nothing
//!   allocates, and for finite input every output is finite.
//!
//! # Anti-windup with the mixer
//!
//! The mixer may saturate and apply a thrust other than the f it was sent. After
//! [`DflController::step`] (which has already advanced the compensator to the next tick), call
//! [`ThrustCompensator::accept_applied`] with the thrust the mixer applied. The compensator
//! remembers the f it last commanded; if the applied thrust differs from it by more than
//! [`APPLIED_THRUST_REL_TOL`] (relative, at least that many newtons):
//!
//! - delivered **less** (upper saturation): f ← min(f, applied), ḟ ← min(ḟ, 0);
//! - delivered **more** (lower saturation, e.g. motor idle): f ← max(f, applied), ḟ ← max(ḟ, 0).
//!
//! So the integrator never sits beyond what the actuators delivered, and its rate never keeps
//! pushing into the saturation; the next step clamps f into the guards again if needed. A thrust
//! inside the tolerance (mixer rounding) changes nothing.

use crate::probe::{NoProbe, Stage, StageProbe};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::barrier::{BarrierFilter, BarrierGains, Chain, FilterDiagnostics, Obstacle};
use crate::error::{positive, ParamError};
use crate::real::{all_finite, lit, Real};
use crate::reference::ReferenceSample;
use crate::tracking::{clamp_norm, ChainTracking, YawTracking};
use crate::vehicle::{cos_tilt, heading_rad, QuadCommand, QuadParams, RigidBodyState};

/// The largest tilt limit accepted \[rad\] (85°): the law divides by R₃₃ ≥ cos(max_tilt).
pub const MAX_TILT_LIMIT_RAD: f64 = 85.0 * core::f64::consts::PI / 180.0;

/// Relative tolerance (and absolute, in newtons, for small thrusts) within which
/// [`ThrustCompensator::accept_applied`] treats the applied thrust as the commanded one.
pub const APPLIED_THRUST_REL_TOL: f64 = 1.0e-4;

/// Conditions the DFL controller met and handled; empty in normal operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DflFlags(u8);

impl DflFlags {
    /// ‖u*‖ exceeded `max_nominal_snap_m_s4` and was scaled down before the filter.
    pub const NOMINAL_LIMITED: Self = Self(1);
    /// The thrust guard acted: f was clamped into [min_thrust_n, max_thrust_n], or ḟ or ū₁
    /// was stopped from pushing further out of the range.
    pub const THRUST_GUARD: Self = Self(2);
    /// R₃₃ < cos(max_tilt_rad): the righting law replaced the DFL this tick.
    pub const TILT_GUARD: Self = Self(4);
    /// The state or the compensator was not finite: safe fallback command.
    pub const NON_FINITE_STATE: Self = Self(8);
    /// The reference gave a non-finite u* or ψ̈_cmd; replaced by zero.
    pub const NON_FINITE_REFERENCE: Self = Self(16);
    /// Finite input overflowed to a non-finite command: safe fallback command.
    pub const NON_FINITE_RESULT: Self = Self(32);
    /// Δt was not finite or negative; the compensator was not integrated.
    pub const INVALID_DT: Self = Self(64);
}

crate::flags::impl_flag_set!(DflFlags);

/// The dynamic extension of the thrust (§1): the controller states f and ḟ, integrated from
/// ū₁ = f̈, plus the f last sent to the mixer (for [`accept_applied`](Self::accept_applied)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCompensator<T: Real> {
    thrust_n: T,
    thrust_rate_n_s: T,
    commanded_thrust_n: T,
}

impl<T: Real> ThrustCompensator<T> {
    /// A compensator at thrust f = `thrust_n` \[N\] and rate ḟ = `thrust_rate_n_s` \[N/s\].
    /// (For engagement use [`DflController::engage`]; to start on a reference,
    /// [`state_from_flat`].)
    pub fn new(thrust_n: T, thrust_rate_n_s: T) -> Self {
        Self {
            thrust_n,
            thrust_rate_n_s,
            commanded_thrust_n: thrust_n,
        }
    }

    /// f \[N\].
    pub fn thrust_n(&self) -> T {
        self.thrust_n
    }

    /// ḟ \[N/s\].
    pub fn thrust_rate_n_s(&self) -> T {
        self.thrust_rate_n_s
    }

    /// The thrust \[N\] sent by the last [`DflController::step`] (f at construction before any
    /// step).
    pub fn commanded_thrust_n(&self) -> T {
        self.commanded_thrust_n
    }

    /// True when f, ḟ and the last command are finite.
    pub fn is_finite(&self) -> bool {
        self.thrust_n.is_finite()
            && self.thrust_rate_n_s.is_finite()
            && self.commanded_thrust_n.is_finite()
    }

    /// Anti-windup with the mixer: `applied_thrust_n` is the thrust the mixer actually applied
    /// for the last command. If it differs from the command by more than
    /// [`APPLIED_THRUST_REL_TOL`] (relative; at least that many newtons), the state is pulled
    /// back to it and the rate stopped from pushing further into the saturation (see the module
    /// header). Returns true if the state was adjusted. A non-finite applied thrust is ignored.
    pub fn accept_applied(&mut self, applied_thrust_n: T) -> bool {
        if !applied_thrust_n.is_finite() || !self.is_finite() {
            return false;
        }
        let cmd = self.commanded_thrust_n;
        let tol = lit::<T>(APPLIED_THRUST_REL_TOL) * cmd.abs().max(T::one());
        let deficit = applied_thrust_n - cmd;
        if deficit < -tol {
            // Delivered less than commanded: saturated at the top.
            self.thrust_n = self.thrust_n.min(applied_thrust_n);
            self.thrust_rate_n_s = self.thrust_rate_n_s.min(T::zero());
        } else if deficit > tol {
            // Delivered more than commanded: saturated at the bottom.
            self.thrust_n = self.thrust_n.max(applied_thrust_n);
            self.thrust_rate_n_s = self.thrust_rate_n_s.max(T::zero());
        } else {
            return false;
        }
        self.commanded_thrust_n = applied_thrust_n;
        true
    }

    /// Guard 1: clamps f into [min, max] and zeroes a rate pointing further out; true if
    /// anything changed.
    fn clamp_into(&mut self, min_n: T, max_n: T) -> bool {
        let mut changed = false;
        if self.thrust_n >= max_n {
            if self.thrust_n > max_n {
                self.thrust_n = max_n;
                changed = true;
            }
            if self.thrust_rate_n_s > T::zero() {
                self.thrust_rate_n_s = T::zero();
                changed = true;
            }
        } else if self.thrust_n <= min_n {
            if self.thrust_n < min_n {
                self.thrust_n = min_n;
                changed = true;
            }
            if self.thrust_rate_n_s < T::zero() {
                self.thrust_rate_n_s = T::zero();
                changed = true;
            }
        }
        changed
    }

    /// §3 step 8, the exact ZOH update of the double integrator, with guard 3; true if clamped.
    fn integrate(&mut self, thrust_acc_n_s2: T, dt_s: T, min_n: T, max_n: T) -> bool {
        let f = self.thrust_n
            + self.thrust_rate_n_s * dt_s
            + lit::<T>(0.5) * thrust_acc_n_s2 * dt_s * dt_s;
        let f_dot = self.thrust_rate_n_s + thrust_acc_n_s2 * dt_s;
        if f > max_n {
            self.thrust_n = max_n;
            self.thrust_rate_n_s = f_dot.min(T::zero());
            true
        } else if f < min_n {
            self.thrust_n = min_n;
            self.thrust_rate_n_s = f_dot.max(T::zero());
            true
        } else {
            self.thrust_n = f;
            self.thrust_rate_n_s = f_dot;
            false
        }
    }
}

/// The flat outputs and their derivatives ξ = (p, v, a, j, ψ, ψ̇) (§1's new coordinates): the
/// chain z of the barrier (§5) and the heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatState<T: Real> {
    /// z = (p \[m\], v \[m/s\], a \[m/s²\], j \[m/s³\]), world NED.
    pub chain: Chain<T, 4>,
    /// ψ = atan2(R₂₁, R₁₁) \[rad\].
    pub yaw_rad: T,
    /// ψ̇ = (R₃₂ω_y + R₃₃ω_z)/(1 − R₃₁²) \[rad/s\] (0 where 1 − R₃₁² vanishes).
    pub yaw_rate_rad_s: T,
}

impl<T: Real> FlatState<T> {
    fn zero() -> Self {
        Self {
            chain: [Vector3::zeros(); 4],
            yaw_rad: T::zero(),
            yaw_rate_rad_s: T::zero(),
        }
    }

    fn is_finite(&self) -> bool {
        self.chain.iter().all(all_finite)
            && self.yaw_rad.is_finite()
            && self.yaw_rate_rad_s.is_finite()
    }
}

/// The new inputs of the linearized system: ū₁ = f̈ and the body angular acceleration α = ω̇.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearizingInput<T: Real> {
    /// ū₁ = f̈ \[N/s²\].
    pub thrust_acc_n_s2: T,
    /// α = ω̇, body FRD \[rad/s²\].
    pub ang_acc_frd_rad_s2: Vector3<T>,
}

/// The state map z(x) of §5 (NED/FRD signs of §8): position, velocity, the model's acceleration
/// a = g e₃ − (f/m) r₃ and jerk j = −(1/m) R (f ω_y, −f ω_x, ḟ)ᵀ, and ψ, ψ̇. The acceleration
/// and jerk come from the model (f, ḟ, R, ω), not from an IMU.
pub fn flat_state<T: Real>(
    quad: &QuadParams<T>,
    state: &RigidBodyState<T>,
    compensator: &ThrustCompensator<T>,
) -> FlatState<T> {
    let r = state.rotation().into_inner();
    flat_state_with(quad, state, &r, compensator)
}

fn flat_state_with<T: Real>(
    quad: &QuadParams<T>,
    state: &RigidBodyState<T>,
    r: &Matrix3<T>,
    compensator: &ThrustCompensator<T>,
) -> FlatState<T> {
    let m = quad.mass_kg();
    let g = quad.gravity_m_s2();
    let f = compensator.thrust_n;
    let f_dot = compensator.thrust_rate_n_s;
    let w = &state.rate_frd_rad_s;
    let r3 = r.column(2).into_owned();
    let acc = Vector3::new(T::zero(), T::zero(), g) - r3 * (f / m);
    let jerk = (r * Vector3::new(f * w.y, -(f * w.x), f_dot)) * (-T::one() / m);
    FlatState {
        chain: [state.pos_ned_m, state.vel_ned_m_s, acc, jerk],
        yaw_rad: heading_rad(r),
        yaw_rate_rad_s: yaw_rate(r, w),
    }
}

/// ψ̇ = (R₃₂ω_y + R₃₃ω_z)/D, D = 1 − R₃₁²; 0 where D is not positive (θ = ±90°).
fn yaw_rate<T: Real>(r: &Matrix3<T>, w: &Vector3<T>) -> T {
    let r31 = r[(2, 0)];
    let d = T::one() - r31 * r31;
    if !(d > T::default_epsilon()) {
        return T::zero();
    }
    (r[(2, 1)] * w.y + r[(2, 2)] * w.z) / d
}

/// The inverse of the state map (§5, f > 0 branch, NED signs; see the module header): the rigid
/// body state and compensator at which the flat outputs are those of `reference` (position up
/// to jerk, heading and heading rate). Use it to start exactly on a reference.
///
/// `None` where the inverse does not exist: free fall (a = g e₃, f = 0), a thrust axis at or
/// below the horizontal (R₃₃ ≤ 0, the singularity of the law), a thrust axis along the heading's
/// y_c, or non-finite input.
pub fn state_from_flat<T: Real>(
    quad: &QuadParams<T>,
    reference: &ReferenceSample<T>,
) -> Option<(RigidBodyState<T>, ThrustCompensator<T>)> {
    let m = quad.mass_kg();
    let g = quad.gravity_m_s2();
    let eps = T::default_epsilon();
    let t = Vector3::new(T::zero(), T::zero(), g) - reference.acc_ned_m_s2;
    let t_norm = t.norm();
    if !(t_norm > eps) || !t_norm.is_finite() {
        return None;
    }
    let f = m * t_norm;
    let r3 = t / t_norm;
    let psi = reference.yaw_rad;
    let y_c = Vector3::new(-psi.sin(), psi.cos(), T::zero());
    let x = y_c.cross(&r3);
    let x_norm = x.norm();
    if !(x_norm > eps) {
        return None;
    }
    let r1 = x / x_norm;
    let r2 = r3.cross(&r1);
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    let r33 = r[(2, 2)];
    if !(r33 > eps) {
        return None;
    }
    let j = &reference.jerk_ned_m_s3;
    let f_dot = -m * r3.dot(j);
    let wx = m * r2.dot(j) / f;
    let wy = -m * r1.dot(j) / f;
    let r31 = r[(2, 0)];
    let wz = ((T::one() - r31 * r31) * reference.yaw_rate_rad_s - r[(2, 1)] * wy) / r33;
    let rate = Vector3::new(wx, wy, wz);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let state = RigidBodyState {
        pos_ned_m: reference.pos_ned_m,
        vel_ned_m_s: reference.vel_ned_m_s,
        world_from_body: q,
        rate_frd_rad_s: rate,
    };
    let ok = state.is_finite() && f_dot.is_finite();
    ok.then_some((state, ThrustCompensator::new(f, f_dot)))
}

/// §3 steps 1–5 with §8's step 1: the (ū₁, α) that make p⁽⁴⁾ = `snap_ned_m_s4` (w) and
/// ψ̈ = `yaw_acc_rad_s2` (ψ̈_cmd) at attitude `world_from_body` (R), body rate
/// `rate_frd_rad_s` (ω) and compensator state (f, ḟ).
///
/// The formula's domain is f ≠ 0 and R₃₃ ≠ 0 (it divides by both); outside it the result is
/// not finite. [`DflController::step`] evaluates it only inside its guards.
pub fn linearizing_input<T: Real>(
    quad: &QuadParams<T>,
    world_from_body: &Matrix3<T>,
    rate_frd_rad_s: &Vector3<T>,
    compensator: &ThrustCompensator<T>,
    snap_ned_m_s4: &Vector3<T>,
    yaw_acc_rad_s2: T,
) -> LinearizingInput<T> {
    let r = world_from_body;
    let m = quad.mass_kg();
    let f = compensator.thrust_n;
    let f_dot = compensator.thrust_rate_n_s;
    let (wx, wy, wz) = (rate_frd_rad_s.x, rate_frd_rad_s.y, rate_frd_rad_s.z);
    let two = lit::<T>(2.0);
    // 1. b = −m Rᵀ w (NED/FRD).
    let b = r.tr_mul(snap_ned_m_s4) * (-m);
    // 2. ū₁.
    let u1 = b.z + f * (wx * wx + wy * wy);
    // 3. α_x, α_y.
    let inv_f = T::one() / f;
    let ax = wy * wz - (b.y + two * f_dot * wx) * inv_f;
    let ay = -(wx * wz) + (b.x - two * f_dot * wy) * inv_f;
    // 4. D, ψ̇, Ṙ₃₁.
    let (r31, r32, r33) = (r[(2, 0)], r[(2, 1)], r[(2, 2)]);
    let d = T::one() - r31 * r31;
    let psi_dot = (r32 * wy + r33 * wz) / d;
    let r31_dot = r32 * wz - r33 * wy;
    // 5. α_z.
    let az = (d * yaw_acc_rad_s2 - r31_dot * (two * r31 * psi_dot - wx) - r32 * ay) / r33;
    LinearizingInput {
        thrust_acc_n_s2: u1,
        ang_acc_frd_rad_s2: Vector3::new(ax, ay, az),
    }
}

/// §3 step 6: τ = Jα + ω × (Jω) \[N·m\], body FRD, for the (general, non-diagonal) inertia J.
pub fn body_torque<T: Real>(
    quad: &QuadParams<T>,
    rate_frd_rad_s: &Vector3<T>,
    ang_acc_frd_rad_s2: &Vector3<T>,
) -> Vector3<T> {
    let j = quad.inertia_frd_kg_m2();
    j * ang_acc_frd_rad_s2 + rate_frd_rad_s.cross(&(j * rate_frd_rad_s))
}

/// §2's snap in NED/FRD form, s = −(1/m) R [ū₁e₃ + 2ḟ(ω×e₃) + f ω×(ω×e₃) + f α×e₃]
/// \[m/s⁴\]: the p⁽⁴⁾ that `input` produces at this state.
pub fn realised_snap<T: Real>(
    quad: &QuadParams<T>,
    world_from_body: &Matrix3<T>,
    rate_frd_rad_s: &Vector3<T>,
    compensator: &ThrustCompensator<T>,
    input: &LinearizingInput<T>,
) -> Vector3<T> {
    let f = compensator.thrust_n;
    let f_dot = compensator.thrust_rate_n_s;
    let (wx, wy, wz) = (rate_frd_rad_s.x, rate_frd_rad_s.y, rate_frd_rad_s.z);
    let al = &input.ang_acc_frd_rad_s2;
    let two = lit::<T>(2.0);
    let body = Vector3::new(
        f * al.y + two * f_dot * wy + f * wx * wz,
        -(f * al.x) - two * f_dot * wx + f * wy * wz,
        input.thrust_acc_n_s2 - f * (wx * wx + wy * wy),
    );
    (world_from_body * body) * (-T::one() / quad.mass_kg())
}

/// Limits and guards of the DFL controller. Validated by [`DflController::new`]; every error
/// names its field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DflLimits<T: Real> {
    /// Limit on ‖u*‖ (the nominal snap) before the filter \[m/s⁴\]: > 0, `+∞` for none.
    pub max_nominal_snap_m_s4: T,
    /// f_min \[N\]: > 0 and below the hover thrust m g.
    pub min_thrust_n: T,
    /// f_max \[N\]: above the hover thrust m g (and so above `min_thrust_n`).
    pub max_thrust_n: T,
    /// The tilt beyond which the tilt guard acts (R₃₃ < cos max_tilt) \[rad\]: in
    /// (0, [`MAX_TILT_LIMIT_RAD`]].
    pub max_tilt_rad: T,
    /// λ of the critically damped righting law used under the tilt guard \[rad/s\]: > 0.
    pub righting_lambda_rad_s: T,
}

impl<T: Real> DflLimits<T> {
    /// Defaults for a vehicle: ‖u*‖ ≤ 200 m/s⁴ (about 20 rad/s² of angular acceleration),
    /// f ∈ [0.2, 2.5]·m g, tilt ≤ 60°, righting at λ = 4 rad/s.
    pub fn for_vehicle(quad: &QuadParams<T>) -> Self {
        let hover = quad.hover_thrust_n();
        Self {
            max_nominal_snap_m_s4: lit(200.0),
            min_thrust_n: hover * lit(0.2),
            max_thrust_n: hover * lit(2.5),
            max_tilt_rad: lit(core::f64::consts::FRAC_PI_3),
            righting_lambda_rad_s: lit(4.0),
        }
    }

    fn validate(&self, quad: &QuadParams<T>) -> Result<(), ParamError> {
        let s = self.max_nominal_snap_m_s4;
        // +∞ (no limit) is accepted; NaN is neither > 0 nor ≤ 0.
        if !(s > T::zero()) {
            return Err(if s <= T::zero() {
                ParamError::NotPositive {
                    field: "max_nominal_snap_m_s4",
                    value: crate::error::as_f64(s),
                }
            } else {
                ParamError::NotFinite {
                    field: "max_nominal_snap_m_s4",
                }
            });
        }
        positive("min_thrust_n", self.min_thrust_n)?;
        positive("max_thrust_n", self.max_thrust_n)?;
        if !(self.min_thrust_n < self.max_thrust_n) {
            return Err(ParamError::Invalid {
                field: "min_thrust_n",
                reason: "must be below max_thrust_n",
            });
        }
        let hover = quad.hover_thrust_n();
        if !(self.min_thrust_n < hover) {
            return Err(ParamError::Invalid {
                field: "min_thrust_n",
                reason: "must be below the hover thrust m*g",
            });
        }
        if !(self.max_thrust_n > hover) {
            return Err(ParamError::Invalid {
                field: "max_thrust_n",
                reason: "must be above the hover thrust m*g",
            });
        }
        positive("max_tilt_rad", self.max_tilt_rad)?;
        if self.max_tilt_rad > lit(MAX_TILT_LIMIT_RAD) {
            return Err(ParamError::Invalid {
                field: "max_tilt_rad",
                reason: "must be at most 85 deg (1.4835 rad): the law divides by cos(max_tilt)",
            });
        }
        positive("righting_lambda_rad_s", self.righting_lambda_rad_s)?;
        Ok(())
    }
}

/// What one step of the DFL controller commands, and what it saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DflOutput<T: Real> {
    /// To the mixer: thrust f (the compensator state at the start of the step) and τ.
    pub command: QuadCommand<T>,
    /// The snap actually realised at this state \[m/s⁴\], world NED: the filter's w when no
    /// guard acted; otherwise §2's snap of the applied (ū₁, α) (0 in the non-finite fallback).
    pub snap_ned_m_s4: Vector3<T>,
    /// u* after the limit on its norm: the nominal command given to the filter \[m/s⁴\].
    pub nominal_snap_ned_m_s4: Vector3<T>,
    /// w: the filter's safe snap, the DFL's command \[m/s⁴\].
    pub filtered_snap_ned_m_s4: Vector3<T>,
    /// ψ̈_cmd of the yaw law \[rad/s²\] (realised unless the tilt guard acted).
    pub yaw_acc_cmd_rad_s2: T,
    /// ū₁ = f̈ applied to the compensator \[N/s²\].
    pub thrust_acc_n_s2: T,
    /// α = ω̇ that τ produces, body FRD \[rad/s²\].
    pub ang_acc_frd_rad_s2: Vector3<T>,
    /// ξ = z(x) and (ψ, ψ̇) at the start of the step (zero in the non-finite fallback).
    pub flat: FlatState<T>,
    /// The barrier filter's diagnostics (h, active obstacle, …).
    pub filter: FilterDiagnostics<T>,
    /// Guards and degenerate conditions met.
    pub flags: DflFlags,
}

/// The quadrotor DFL controller of Example 4: 4th-order tracking, barrier (20), DFL in
/// NED/FRD with guards (see the module header).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DflController<T: Real> {
    quad: QuadParams<T>,
    tracking: ChainTracking<T, 4>,
    yaw: YawTracking<T>,
    filter: BarrierFilter<T, 4>,
    limits: DflLimits<T>,
    cos_max_tilt: T,
}

impl<T: Real> DflController<T> {
    /// A controller from its parts; `limits` are validated against `quad` (errors name the
    /// field).
    pub fn new(
        quad: QuadParams<T>,
        tracking: ChainTracking<T, 4>,
        yaw: YawTracking<T>,
        filter: BarrierFilter<T, 4>,
        limits: DflLimits<T>,
    ) -> Result<Self, ParamError> {
        limits.validate(&quad)?;
        Ok(Self {
            quad,
            tracking,
            yaw,
            filter,
            limits,
            cos_max_tilt: limits.max_tilt_rad.cos(),
        })
    }

    /// Example 4's defaults: all four position poles at −2 rad/s, a yaw double pole at
    /// −3 rad/s, the barrier (20) with μ = 0.05, q = 8 and a 0.5 m² smooth-junction band, and
    /// [`DflLimits::for_vehicle`].
    pub fn example4(quad: QuadParams<T>) -> Result<Self, ParamError> {
        let filter = BarrierFilter::new(BarrierGains::remark4(lit(0.05), lit(8.0))?, lit(0.5))?;
        let limits = DflLimits::for_vehicle(&quad);
        Self::new(
            quad,
            ChainTracking::critically_damped(lit(2.0))?,
            YawTracking::from_double_pole(lit(3.0))?,
            filter,
            limits,
        )
    }

    /// The vehicle model.
    pub fn quad(&self) -> &QuadParams<T> {
        &self.quad
    }

    /// The 4th-order chain law.
    pub fn tracking(&self) -> &ChainTracking<T, 4> {
        &self.tracking
    }

    /// The yaw law.
    pub fn yaw_tracking(&self) -> &YawTracking<T> {
        &self.yaw
    }

    /// The barrier filter.
    pub fn filter(&self) -> &BarrierFilter<T, 4> {
        &self.filter
    }

    /// The limits and guards.
    pub fn limits(&self) -> &DflLimits<T> {
        &self.limits
    }

    /// The compensator at engagement (§3, embedded notes): f = m g / R₃₃ (R₃₃ taken no smaller
    /// than cos max_tilt), clamped into the thrust guards, and ḟ = 0. For a non-finite state
    /// f = m g.
    pub fn engage(&self, state: &RigidBodyState<T>) -> ThrustCompensator<T> {
        let hover = self.quad.hover_thrust_n();
        let r33 = if state.is_finite() {
            cos_tilt(&state.rotation().into_inner())
        } else {
            T::one()
        };
        let r33 = if r33 > self.cos_max_tilt {
            r33
        } else {
            self.cos_max_tilt
        };
        ThrustCompensator::new(self.clamp_thrust(hover / r33), T::zero())
    }

    fn clamp_thrust(&self, f: T) -> T {
        f.max(self.limits.min_thrust_n)
            .min(self.limits.max_thrust_n)
    }

    /// One control step (docs/architecture.md §2): z(x) → u* (4th-order law) → ‖u*‖ limit →
    /// barrier filter (20) → w; ψ̈_cmd from the yaw law; DFL (§3 steps 1–6, NED) → (ū₁, α, τ);
    /// command (f, τ) with f the compensator state; then the compensator is integrated over
    /// `dt_s`. Guards as in the module header. Allocation-free, never panics; finite output
    /// for finite input.
    pub fn step(
        &self,
        compensator: &mut ThrustCompensator<T>,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        dt_s: T,
    ) -> DflOutput<T> {
        let none = Vector3::zeros();
        self.step_with_disturbance(compensator, state, reference, obstacles, &none, dt_s)
    }

    /// [`step`](Self::step) with an estimate d̂ of the acceleration the model does not know
    /// (world NED \[m/s²\], from a
    /// [`DisturbanceObserver`](crate::control::disturbance::DisturbanceObserver)): the chain's
    /// acceleration is a = g e₃ − (f/m) r₃ + d̂, so the tracking law and the barrier see the
    /// vehicle's true acceleration. d̂ is taken as constant over the tick, so the jerk, the
    /// snap and the linearizing input are the model's. A non-finite d̂ counts as 0.
    pub fn step_with_disturbance(
        &self,
        compensator: &mut ThrustCompensator<T>,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        disturbance_ned_m_s2: &Vector3<T>,
        dt_s: T,
    ) -> DflOutput<T> {
        self.step_probed(
            compensator,
            state,
            reference,
            obstacles,
            disturbance_ned_m_s2,
            dt_s,
            &mut NoProbe,
        )
    }

    /// [`step_with_disturbance`](Self::step_with_disturbance) with stage marks: `probe` hears
    /// [`Stage::Filter`] just before the barrier filter and [`Stage::Law`] right after it
    /// (the caller marks the law's start). The same computation, bit for bit.
    #[allow(clippy::too_many_arguments)]
    pub fn step_probed<P: StageProbe>(
        &self,
        compensator: &mut ThrustCompensator<T>,
        state: &RigidBodyState<T>,
        reference: &ReferenceSample<T>,
        obstacles: &[Obstacle<T>],
        disturbance_ned_m_s2: &Vector3<T>,
        dt_s: T,
        probe: &mut P,
    ) -> DflOutput<T> {
        let zero = T::zero();
        let mut flags = DflFlags::empty();
        let (f_min, f_max) = (self.limits.min_thrust_n, self.limits.max_thrust_n);
        let dt = if dt_s.is_finite() && dt_s >= zero {
            dt_s
        } else {
            flags.insert(DflFlags::INVALID_DT);
            zero
        };

        if !state.is_finite() || !compensator.is_finite() {
            flags.insert(DflFlags::NON_FINITE_STATE);
            let diagnostics = self
                .filter
                .apply(
                    &[Vector3::repeat(lit(f64::NAN)); 4],
                    Vector3::zeros(),
                    obstacles,
                )
                .diagnostics;
            return self.fallback(compensator, FlatState::zero(), diagnostics, flags);
        }

        // Guard 1: the compensator inside the thrust range.
        if compensator.clamp_into(f_min, f_max) {
            flags.insert(DflFlags::THRUST_GUARD);
        }

        let r = state.rotation().into_inner();
        let omega = state.rate_frd_rad_s;
        let mut flat = flat_state_with(&self.quad, state, &r, compensator);
        if all_finite(disturbance_ned_m_s2) {
            flat.chain[2] += disturbance_ned_m_s2;
        }

        // Nominal snap, its limit, the barrier filter.
        let u_raw = self.tracking.command(reference, &flat.chain);
        if !all_finite(&u_raw) {
            flags.insert(DflFlags::NON_FINITE_REFERENCE);
        }
        let (u_star, limited) = clamp_norm(u_raw, self.limits.max_nominal_snap_m_s4);
        if limited {
            flags.insert(DflFlags::NOMINAL_LIMITED);
        }
        probe.enter(Stage::Filter);
        let filtered = self.filter.apply(&flat.chain, u_star, obstacles);
        probe.enter(Stage::Law);
        let w = filtered.command;
        let u_star = if all_finite(&u_star) {
            u_star
        } else {
            Vector3::zeros()
        };
        let mut yaw_acc_cmd = self
            .yaw
            .command(reference, flat.yaw_rad, flat.yaw_rate_rad_s);
        if !yaw_acc_cmd.is_finite() {
            flags.insert(DflFlags::NON_FINITE_REFERENCE);
            yaw_acc_cmd = zero;
        }

        // The law, or the righting law beyond the tilt limit.
        let mut exact = true;
        let mut input = if cos_tilt(&r) < self.cos_max_tilt {
            flags.insert(DflFlags::TILT_GUARD);
            exact = false;
            self.righting_input(&r, &omega, compensator)
        } else {
            linearizing_input(&self.quad, &r, &omega, compensator, &w, yaw_acc_cmd)
        };

        // Guard 2: at a bound with ḟ = 0, ū₁ may not push further out.
        let (f, f_dot) = (compensator.thrust_n, compensator.thrust_rate_n_s);
        let u1 = input.thrust_acc_n_s2;
        if (f >= f_max && f_dot >= zero && u1 > zero) || (f <= f_min && f_dot <= zero && u1 < zero)
        {
            input.thrust_acc_n_s2 = zero;
            exact = false;
            flags.insert(DflFlags::THRUST_GUARD);
        }

        let torque = body_torque(&self.quad, &omega, &input.ang_acc_frd_rad_s2);
        let snap = if exact {
            w
        } else {
            realised_snap(&self.quad, &r, &omega, compensator, &input)
        };
        if !(input.thrust_acc_n_s2.is_finite()
            && all_finite(&input.ang_acc_frd_rad_s2)
            && all_finite(&torque)
            && all_finite(&snap)
            && flat.is_finite())
        {
            flags.insert(DflFlags::NON_FINITE_RESULT);
            let flat = if flat.is_finite() {
                flat
            } else {
                FlatState::zero()
            };
            return self.fallback(compensator, flat, filtered.diagnostics, flags);
        }

        let command = QuadCommand {
            thrust_n: f,
            torque_frd_n_m: torque,
        };
        compensator.commanded_thrust_n = f;
        // §3 step 8 with guard 3.
        if compensator.integrate(input.thrust_acc_n_s2, dt, f_min, f_max) {
            flags.insert(DflFlags::THRUST_GUARD);
        }

        DflOutput {
            command,
            snap_ned_m_s4: snap,
            nominal_snap_ned_m_s4: u_star,
            filtered_snap_ned_m_s4: w,
            yaw_acc_cmd_rad_s2: yaw_acc_cmd,
            thrust_acc_n_s2: input.thrust_acc_n_s2,
            ang_acc_frd_rad_s2: input.ang_acc_frd_rad_s2,
            flat,
            filter: filtered.diagnostics,
            flags,
        }
    }

    /// The righting law of the tilt guard (module header).
    fn righting_input(
        &self,
        r: &Matrix3<T>,
        omega: &Vector3<T>,
        compensator: &ThrustCompensator<T>,
    ) -> LinearizingInput<T> {
        let l = self.limits.righting_lambda_rad_s;
        let (kp, kd) = (l * l, l + l);
        // ρ = Rᵀe₃ (world down in body axes); e₃ × ρ = (−ρ₂, ρ₁, 0) turns body z towards it.
        let rho = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
        let mut axis = Vector3::new(-rho.y, rho.x, T::zero());
        if rho.z < T::zero() {
            let n = axis.norm();
            axis = if n > lit(1.0e-6) {
                axis / n
            } else {
                Vector3::x()
            };
        }
        let alpha = axis * kp - omega * kd;
        let f_target = self.clamp_thrust(self.quad.hover_thrust_n());
        let u1 = kp * (f_target - compensator.thrust_n) - kd * compensator.thrust_rate_n_s;
        LinearizingInput {
            thrust_acc_n_s2: u1,
            ang_acc_frd_rad_s2: alpha,
        }
    }

    /// The non-finite fallback: f clamped (m g if not finite), zero torque, ḟ = 0.
    fn fallback(
        &self,
        compensator: &mut ThrustCompensator<T>,
        flat: FlatState<T>,
        filter: FilterDiagnostics<T>,
        flags: DflFlags,
    ) -> DflOutput<T> {
        let f = if compensator.thrust_n.is_finite() {
            self.clamp_thrust(compensator.thrust_n)
        } else {
            self.clamp_thrust(self.quad.hover_thrust_n())
        };
        *compensator = ThrustCompensator::new(f, T::zero());
        DflOutput {
            command: QuadCommand {
                thrust_n: f,
                torque_frd_n_m: Vector3::zeros(),
            },
            snap_ned_m_s4: Vector3::zeros(),
            nominal_snap_ned_m_s4: Vector3::zeros(),
            filtered_snap_ned_m_s4: Vector3::zeros(),
            yaw_acc_cmd_rad_s2: T::zero(),
            thrust_acc_n_s2: T::zero(),
            ang_acc_frd_rad_s2: Vector3::zeros(),
            flat,
            filter,
            flags,
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use core::f64::consts::{FRAC_PI_2, FRAC_PI_3, PI};
    use nalgebra::Unit;

    const M: f64 = 1.5;
    const G: f64 = 9.81;

    fn inertia() -> Matrix3<f64> {
        Matrix3::new(
            0.029, 0.0005, -0.0003, //
            0.0005, 0.031, 0.0002, //
            -0.0003, 0.0002, 0.055,
        )
    }

    fn quad() -> QuadParams<f64> {
        QuadParams::new(M, inertia(), G).unwrap()
    }

    fn ctrl() -> DflController<f64> {
        DflController::example4(quad()).unwrap()
    }

    fn with_limits(limits: DflLimits<f64>) -> Result<DflController<f64>, ParamError> {
        let c = ctrl();
        DflController::new(quad(), c.tracking, c.yaw, c.filter, limits)
    }

    /// A state tilted by `tilt_rad` about the horizontal axis at angle `axis_rad`.
    fn tilted(tilt_rad: f64, axis_rad: f64, rate: Vector3<f64>) -> RigidBodyState<f64> {
        let axis = Unit::new_normalize(Vector3::new(axis_rad.cos(), axis_rad.sin(), 0.0));
        RigidBodyState {
            pos_ned_m: Vector3::new(0.0, 0.0, -2.0),
            vel_ned_m_s: Vector3::new(0.3, -0.2, 0.1),
            world_from_body: UnitQuaternion::from_axis_angle(&axis, tilt_rad),
            rate_frd_rad_s: rate,
        }
    }

    fn hover_ref() -> ReferenceSample<f64> {
        ReferenceSample::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0)
    }

    fn assert_finite(out: &DflOutput<f64>) {
        let vs = [
            out.command.torque_frd_n_m,
            out.snap_ned_m_s4,
            out.nominal_snap_ned_m_s4,
            out.filtered_snap_ned_m_s4,
            out.ang_acc_frd_rad_s2,
        ];
        assert!(vs.iter().all(all_finite), "{out:?}");
        assert!(out.command.thrust_n.is_finite() && out.command.thrust_n > 0.0);
        assert!(out.thrust_acc_n_s2.is_finite() && out.yaw_acc_cmd_rad_s2.is_finite());
        assert!(out.flat.is_finite());
    }

    #[test]
    fn limits_are_validated_and_errors_name_the_field() {
        let base = DflLimits::for_vehicle(&quad());
        assert!(with_limits(base).is_ok());
        let hover = M * G;
        type Edit = fn(&mut DflLimits<f64>);
        let cases: [(Edit, &str); 12] = [
            (|l| l.max_nominal_snap_m_s4 = 0.0, "max_nominal_snap_m_s4"),
            (
                |l| l.max_nominal_snap_m_s4 = f64::NAN,
                "max_nominal_snap_m_s4",
            ),
            (|l| l.min_thrust_n = 0.0, "min_thrust_n"),
            (|l| l.min_thrust_n = f64::NAN, "min_thrust_n"),
            (|l| l.max_thrust_n = -1.0, "max_thrust_n"),
            (|l| l.min_thrust_n = 40.0, "min_thrust_n"),
            (|l| l.min_thrust_n = 15.0, "min_thrust_n"),
            (|l| l.max_thrust_n = 14.0, "max_thrust_n"),
            (|l| l.max_tilt_rad = 0.0, "max_tilt_rad"),
            (|l| l.max_tilt_rad = FRAC_PI_2, "max_tilt_rad"),
            (|l| l.righting_lambda_rad_s = 0.0, "righting_lambda_rad_s"),
            (
                |l| l.righting_lambda_rad_s = f64::INFINITY,
                "righting_lambda_rad_s",
            ),
        ];
        for (edit, field) in cases {
            let mut l = base;
            edit(&mut l);
            let e = with_limits(l).unwrap_err();
            assert_eq!(e.field(), field, "{e}");
        }
        let mut l = base;
        l.min_thrust_n = 40.0;
        assert_eq!(
            with_limits(l).unwrap_err(),
            ParamError::Invalid {
                field: "min_thrust_n",
                reason: "must be below max_thrust_n"
            }
        );
        // No limit on ‖u*‖ is allowed; the extreme tilt limit is accepted.
        let mut l = base;
        l.max_nominal_snap_m_s4 = f64::INFINITY;
        l.max_tilt_rad = MAX_TILT_LIMIT_RAD;
        assert!(with_limits(l).is_ok());
        assert!(base.min_thrust_n < hover && base.max_thrust_n > hover);
    }

    #[test]
    fn engagement_thrust_is_hover_over_r33_within_the_guards() {
        let c = ctrl();
        let level = RigidBodyState::at_rest(Vector3::zeros(), 0.4);
        let comp = c.engage(&level);
        assert!((comp.thrust_n() - M * G).abs() < 1e-12);
        assert_eq!(comp.thrust_rate_n_s(), 0.0);
        let t30 = c.engage(&tilted(PI / 6.0, 0.3, Vector3::zeros()));
        assert!((t30.thrust_n() - M * G / (PI / 6.0).cos()).abs() < 1e-12);
        // Beyond the tilt limit R₃₃ is taken as cos 60° = 0.5.
        let t80 = c.engage(&tilted(80f64.to_radians(), 0.3, Vector3::zeros()));
        assert!((t80.thrust_n() - 2.0 * M * G).abs() < 1e-9);
        let mut nan = level;
        nan.pos_ned_m.x = f64::NAN;
        assert!((c.engage(&nan).thrust_n() - M * G).abs() < 1e-12);
    }

    #[test]
    fn the_disturbance_estimate_is_part_of_the_chain() {
        let c = ctrl();
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let d = Vector3::new(0.5, -0.25, 0.0);
        let mut comp = c.engage(&s);
        let out = c.step_with_disturbance(&mut comp, &s, &hover_ref(), &[], &d, 1e-3);
        // At hover the chain's acceleration is d̂ (the model's is zero) ...
        assert!((out.flat.chain[2] - d).norm() < 1e-12);
        // ... and the 4th-order law (poles at 2: k = 16, 32, 24, 8) answers it with −24 d̂.
        assert!((out.nominal_snap_ned_m_s4 + d * 24.0).norm() < 1e-9);
        // A non-finite estimate counts as none.
        let mut comp = c.engage(&s);
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        let out = c.step_with_disturbance(&mut comp, &s, &hover_ref(), &[], &nan, 1e-3);
        assert!(out.flat.chain[2].norm() < 1e-14 && out.flags.is_empty());
    }

    #[test]
    fn hover_on_the_reference_is_an_equilibrium() {
        let c = ctrl();
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let mut comp = c.engage(&s);
        let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
        assert!(out.flags.is_empty());
        assert!(out.command.torque_frd_n_m.norm() < 1e-15);
        assert!(out.thrust_acc_n_s2.abs() < 1e-12);
        assert!((out.command.thrust_n - M * G).abs() < 1e-12);
        assert!((comp.thrust_n() - M * G).abs() < 1e-12);
        assert!(out.flat.chain.iter().skip(1).all(|z| z.norm() < 1e-14));
    }

    #[test]
    fn min_thrust_guard_clamps_and_flags() {
        let c = ctrl();
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let mut comp = ThrustCompensator::new(0.1 * M * G, -5.0);
        let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
        assert!(out.flags.contains(DflFlags::THRUST_GUARD));
        assert_finite(&out);
        assert_eq!(out.command.thrust_n, c.limits().min_thrust_n);
        assert!(comp.thrust_n() >= c.limits().min_thrust_n);
        assert!(comp.thrust_rate_n_s() >= 0.0);
        // f = 0 (the law's singularity) and a negative thrust are guarded the same way.
        for f in [0.0, -3.0] {
            let mut comp = ThrustCompensator::new(f, 0.0);
            let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
            assert!(out.flags.contains(DflFlags::THRUST_GUARD));
            assert_finite(&out);
        }
    }

    /// At the upper bound the integrator does not wind up: while ū₁ pushes out, f stays at
    /// f_max with ḟ = 0 and ū₁ is reported as 0; as soon as the law asks for less, f leaves the
    /// bound on the next tick.
    #[test]
    fn max_thrust_anti_windup() {
        let c = ctrl();
        let f_max = c.limits().max_thrust_n;
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        // Reference 50 m above: the law wants much more thrust.
        let up = ReferenceSample::at_rest(Vector3::new(0.0, 0.0, -52.0), 0.0);
        let mut comp = ThrustCompensator::new(f_max - 0.01, 50.0);
        let out = c.step(&mut comp, &s, &up, &[], 1e-3);
        assert!(out.flags.contains(DflFlags::THRUST_GUARD));
        assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (f_max, 0.0));
        for _ in 0..100 {
            let out = c.step(&mut comp, &s, &up, &[], 1e-3);
            assert!(out.flags.contains(DflFlags::THRUST_GUARD));
            assert_eq!(out.thrust_acc_n_s2, 0.0);
            assert_eq!(out.command.thrust_n, f_max);
            assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (f_max, 0.0));
            assert_finite(&out);
            // The realised snap lacks the thrust part that was refused: w + (ū₁/m) r₃ at level.
            assert!(out.snap_ned_m_s4.z > out.filtered_snap_ned_m_s4.z);
        }
        // Reference 50 m below: the law wants less, and f leaves the bound at once.
        let down = ReferenceSample::at_rest(Vector3::new(0.0, 0.0, 48.0), 0.0);
        let out = c.step(&mut comp, &s, &down, &[], 1e-3);
        assert!(out.thrust_acc_n_s2 < 0.0);
        assert!(!out.flags.contains(DflFlags::THRUST_GUARD));
        assert!(comp.thrust_n() < f_max && comp.thrust_rate_n_s() < 0.0);
    }

    #[test]
    fn tilt_guard_rights_the_vehicle_without_dividing_by_r33() {
        let c = ctrl();
        let hover = M * G;
        for (tilt_deg, axis) in [
            (61.0, 0.0),
            (75.0, 1.0),
            (90.0, 2.0),
            (135.0, -1.0),
            (180.0, 0.5),
        ] {
            let s = tilted(f64::to_radians(tilt_deg), axis, Vector3::zeros());
            let mut comp = ThrustCompensator::new(hover, 0.0);
            let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
            assert!(out.flags.contains(DflFlags::TILT_GUARD), "{tilt_deg}");
            assert_finite(&out);
            // The angular acceleration turns body z towards world down: d/dt of R₃₃ = ρ₃
            // accelerates upwards, ρ̈₃ = (ρ × α)₃ > 0 at zero rate.
            // (Exactly inverted, ρ₃ = −1 is stationary to first order: there the check is that
            // α is a non-zero rotation about an axis perpendicular to ρ.)
            let r = s.rotation().into_inner();
            let rho = Vector3::new(r[(2, 0)], r[(2, 1)], r[(2, 2)]);
            let alpha = out.ang_acc_frd_rad_s2;
            if tilt_deg < 180.0 {
                assert!(rho.cross(&alpha).z > 0.0, "{tilt_deg}");
            } else {
                assert!(alpha.norm() > 1.0 && alpha.dot(&rho).abs() < 1e-9 * alpha.norm());
            }
            // The realised snap is reported from §2, not the command.
            assert_ne!(out.snap_ned_m_s4, out.filtered_snap_ned_m_s4);
        }
        // Just inside the limit: the DFL runs.
        let s = tilted(59f64.to_radians(), 0.0, Vector3::new(0.5, -0.3, 0.2));
        let mut comp = ThrustCompensator::new(2.0 * hover, 0.0);
        let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
        assert!(!out.flags.contains(DflFlags::TILT_GUARD));
        assert_finite(&out);
    }

    /// The righting law brings a vehicle tilted to 80° back inside the limit (simple Euler
    /// simulation of ω̇ = α with Ṙ = R[ω]×), and the DFL takes over.
    #[test]
    fn righting_returns_inside_the_tilt_limit() {
        let c = ctrl();
        for (tilt_deg, rate) in [
            (80.0, Vector3::new(1.0, -0.5, 2.0)),
            (180.0, Vector3::zeros()),
            (150.0, Vector3::new(-2.0, 1.0, 0.0)),
        ] {
            let mut s = tilted(f64::to_radians(tilt_deg), 0.7, rate);
            let mut comp = ThrustCompensator::new(M * G, 0.0);
            let dt = 1e-3;
            let mut guarded = 0;
            for _ in 0..3000 {
                let out = c.step(&mut comp, &s, &hover_ref(), &[], dt);
                assert_finite(&out);
                if out.flags.contains(DflFlags::TILT_GUARD) {
                    guarded += 1;
                }
                s.rate_frd_rad_s += out.ang_acc_frd_rad_s2 * dt;
                s.world_from_body *= UnitQuaternion::from_scaled_axis(s.rate_frd_rad_s * dt);
            }
            std::println!("righting from {tilt_deg}°: {guarded} ms under the tilt guard");
            assert!(guarded > 10 && guarded < 2000, "{tilt_deg}: {guarded}");
            assert!(cos_tilt(&s.rotation().into_inner()) > FRAC_PI_3.cos());
        }
    }

    #[test]
    fn non_finite_input_gives_a_finite_command() {
        let c = ctrl();
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let nan = f64::NAN;
        let mut bad_states = std::vec::Vec::new();
        let mut b = s;
        b.pos_ned_m.y = nan;
        bad_states.push(b);
        let mut b = s;
        b.vel_ned_m_s.z = f64::INFINITY;
        bad_states.push(b);
        let mut b = s;
        b.rate_frd_rad_s.x = nan;
        bad_states.push(b);
        let mut b = s;
        b.world_from_body =
            UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(nan, 0.0, 0.0, 0.0));
        bad_states.push(b);
        for b in &bad_states {
            let mut comp = ThrustCompensator::new(16.0, 3.0);
            let out = c.step(&mut comp, b, &hover_ref(), &[], 1e-3);
            assert!(out.flags.contains(DflFlags::NON_FINITE_STATE));
            assert_finite(&out);
            assert_eq!(out.command.torque_frd_n_m, Vector3::zeros());
            assert_eq!(out.command.thrust_n, 16.0);
            assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (16.0, 0.0));
        }
        // A NaN compensator: hover thrust, and it is reset.
        let mut comp = ThrustCompensator::new(nan, 0.0);
        let out = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
        assert!(out.flags.contains(DflFlags::NON_FINITE_STATE));
        assert_eq!(out.command.thrust_n, M * G);
        assert!(comp.is_finite());
        // A non-finite reference: u* = 0 and ψ̈_cmd = 0.
        let mut r = hover_ref();
        r.jerk_ned_m_s3.x = nan;
        r.yaw_rad = f64::INFINITY;
        let mut comp = c.engage(&s);
        let out = c.step(&mut comp, &s, &r, &[], 1e-3);
        assert!(out.flags.contains(DflFlags::NON_FINITE_REFERENCE));
        assert_finite(&out);
        // Finite but huge: overflow is caught.
        let mut huge = tilted(0.3, 0.0, Vector3::new(1e200, -1e200, 1e200));
        huge.pos_ned_m = Vector3::new(1e300, 0.0, 0.0);
        let mut comp = c.engage(&huge);
        let out = c.step(&mut comp, &huge, &hover_ref(), &[], 1e-3);
        assert!(
            out.flags.contains(DflFlags::NON_FINITE_RESULT),
            "{:?}",
            out.flags
        );
        assert_finite(&out);
        // Bad Δt: no integration.
        for dt in [nan, -1e-3, f64::INFINITY] {
            let mut comp = ThrustCompensator::new(16.0, 3.0);
            let out = c.step(&mut comp, &s, &hover_ref(), &[], dt);
            assert!(out.flags.contains(DflFlags::INVALID_DT));
            assert_finite(&out);
            assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (16.0, 3.0));
        }
    }

    #[test]
    fn accept_applied_keeps_the_integrator_consistent() {
        let c = ctrl();
        let s = RigidBodyState::at_rest(Vector3::new(0.0, 0.0, -2.0), 0.0);
        let up = ReferenceSample::at_rest(Vector3::new(0.0, 0.0, -12.0), 0.0);
        let mut comp = ThrustCompensator::new(17.0, 20.0);
        let out = c.step(&mut comp, &s, &up, &[], 1e-3);
        assert_eq!(comp.commanded_thrust_n(), out.command.thrust_n);
        let predicted = comp.thrust_n();
        assert!(predicted > 17.0);
        // Mixer rounding: nothing changes.
        assert!(!comp.accept_applied(17.0 * (1.0 + 1e-6)));
        assert_eq!(comp.thrust_n(), predicted);
        // The mixer saturated at 16.5 N: f is pulled back, the rate stops pushing up.
        assert!(comp.accept_applied(16.5));
        assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (16.5, 0.0));
        assert!(!comp.accept_applied(16.5), "idempotent");
        // Lower saturation (motor idle gives more than commanded).
        let mut comp = ThrustCompensator::new(4.0, -10.0);
        let _ = c.step(&mut comp, &s, &hover_ref(), &[], 1e-3);
        assert!(comp.accept_applied(5.0));
        assert!(comp.thrust_n() >= 5.0 && comp.thrust_rate_n_s() >= 0.0);
        // Inward motion is kept: applied below the command but the state already below it.
        let mut comp = ThrustCompensator::new(16.0, -5.0);
        comp.commanded_thrust_n = 17.0;
        assert!(comp.accept_applied(16.8));
        assert_eq!((comp.thrust_n(), comp.thrust_rate_n_s()), (16.0, -5.0));
        assert!(!comp.accept_applied(f64::NAN));
    }

    /// The f32 law agrees with the f64 one on a few states (relative 1e-3 of the scale of the
    /// terms: f32 has 6e-8 relative rounding and the law has a few cancellations).
    #[test]
    fn f32_agrees_with_f64() {
        let c64 = ctrl();
        let q32 = QuadParams::new(M as f32, inertia().cast::<f32>(), G as f32).unwrap();
        let c32 = DflController::<f32>::example4(q32).unwrap();
        let mut worst = 0.0f64;
        for (i, (tilt, axis, rate)) in [
            (0.0, 0.0, Vector3::new(0.0, 0.0, 0.0)),
            (0.4, 0.3, Vector3::new(0.5, -1.0, 0.3)),
            (0.9, -2.0, Vector3::new(-2.0, 1.5, -1.0)),
            (0.2, 1.0, Vector3::new(3.0, 0.1, 2.0)),
        ]
        .into_iter()
        .enumerate()
        {
            let s64 = tilted(tilt, axis, rate);
            let s32 = RigidBodyState::<f32> {
                pos_ned_m: s64.pos_ned_m.cast(),
                vel_ned_m_s: s64.vel_ned_m_s.cast(),
                world_from_body: s64.world_from_body.cast(),
                rate_frd_rad_s: s64.rate_frd_rad_s.cast(),
            };
            let r64 = ReferenceSample {
                pos_ned_m: Vector3::new(1.0, -0.5, -2.5 - i as f64),
                vel_ned_m_s: Vector3::new(0.5, 0.5, 0.0),
                acc_ned_m_s2: Vector3::new(0.1, 0.2, -0.3),
                jerk_ned_m_s3: Vector3::new(0.0, 0.3, 0.0),
                snap_ned_m_s4: Vector3::new(0.2, 0.0, 0.1),
                yaw_rad: 0.5,
                yaw_rate_rad_s: 0.1,
                yaw_acc_rad_s2: 0.0,
            };
            let r32 = ReferenceSample::<f32> {
                pos_ned_m: r64.pos_ned_m.cast(),
                vel_ned_m_s: r64.vel_ned_m_s.cast(),
                acc_ned_m_s2: r64.acc_ned_m_s2.cast(),
                jerk_ned_m_s3: r64.jerk_ned_m_s3.cast(),
                snap_ned_m_s4: r64.snap_ned_m_s4.cast(),
                yaw_rad: 0.5,
                yaw_rate_rad_s: 0.1,
                yaw_acc_rad_s2: 0.0,
            };
            let obstacle64 = Obstacle::sphere(Vector3::new(1.0, 0.0, -2.0), 0.3, 2.0).unwrap();
            let obstacle32 = Obstacle::sphere(Vector3::new(1.0f32, 0.0, -2.0), 0.3, 2.0).unwrap();
            let mut k64 = ThrustCompensator::new(15.0, 2.0);
            let mut k32 = ThrustCompensator::new(15.0f32, 2.0);
            let o64 = c64.step(&mut k64, &s64, &r64, &[obstacle64], 1e-3);
            let o32 = c32.step(&mut k32, &s32, &r32, &[obstacle32], 1e-3);
            assert_eq!(o64.flags.bits(), o32.flags.bits());
            let d = |a: f64, b: f32, scale: f64| (a - b as f64).abs() / (1.0 + scale);
            let scale_u1 = o64.thrust_acc_n_s2.abs() + 15.0 * rate.norm_squared();
            worst = worst.max(d(o64.thrust_acc_n_s2, o32.thrust_acc_n_s2, scale_u1));
            let scale_tau = o64.command.torque_frd_n_m.norm() + 0.06 * rate.norm_squared();
            for k in 0..3 {
                worst = worst.max(d(
                    o64.command.torque_frd_n_m[k],
                    o32.command.torque_frd_n_m[k],
                    scale_tau,
                ));
                worst = worst.max(d(
                    o64.snap_ned_m_s4[k],
                    o32.snap_ned_m_s4[k],
                    o64.snap_ned_m_s4.norm(),
                ));
            }
            worst = worst.max(d(k64.thrust_n(), k32.thrust_n(), 15.0));
        }
        std::println!("f32 vs f64: worst relative difference {worst:.2e}");
        assert!(worst < 1e-3, "{worst}");
    }

    #[test]
    fn state_from_flat_refuses_free_fall_and_inversion() {
        let mut r = hover_ref();
        r.acc_ned_m_s2 = Vector3::new(0.0, 0.0, G);
        assert!(state_from_flat(&quad(), &r).is_none());
        r.acc_ned_m_s2 = Vector3::new(0.0, 0.0, 2.0 * G);
        assert!(state_from_flat(&quad(), &r).is_none());
        r.acc_ned_m_s2 = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(state_from_flat(&quad(), &r).is_none());
        let (s, k) = state_from_flat(&quad(), &hover_ref()).unwrap();
        assert!((k.thrust_n() - M * G).abs() < 1e-12);
        assert!((s.world_from_body.angle()).abs() < 1e-12);
    }
}
