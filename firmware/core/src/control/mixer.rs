//! The quadrotor mixer: (collective thrust, body torques) → four rotor thrusts → normalised
//! motor commands, with a documented saturation strategy, and the forward allocation.
//!
//! **Convention (shared with the simulator's plant; do not change one without the other).**
//! Body FRD. PX4's quad-X rotor order, with a = l/√2 for arm length l (centre to rotor):
//!
//! | index | position (x, y) \[m\] | spin (seen from above) | s_i |
//! |---|---|---|---|
//! | 0 | front right (+a, +a) | CCW | +1 |
//! | 1 | rear left (−a, −a) | CCW | +1 |
//! | 2 | front left (+a, −a) | CW | −1 |
//! | 3 | rear right (−a, +a) | CW | −1 |
//!
//! Rotor i produces thrust T_i ≥ 0 along −z_b at r_i, hence the moment r_i × (0, 0, −T_i) =
//! (−y_i T_i, x_i T_i, 0), and a drag reaction yaw moment s_i c_m T_i, with c_m = k_m/k_f \[m\]
//! the drag-to-thrust ratio (a CCW rotor pushes the body clockwise seen from above: +yaw in FRD).
//! The forward allocation is therefore
//!
//! (f, τ_x, τ_y, τ_z)ᵀ = A T, with column i of A equal to (1, −y_i, x_i, s_i c_m)ᵀ.
//!
//! Motor command: u_i ∈ \[0, 1\] with T_i = T_max u_i² (rotor speed ∝ u_i, thrust ∝ speed²),
//! so u_i = √(T_i / T_max).
//!
//! **Saturation strategy** (priorities: roll/pitch torque, then collective thrust, then yaw
//! torque). With T = A⁻¹(f, τ) split into its collective, roll/pitch and yaw parts,
//! T = T_f + T_rp + T_y:
//!
//! 1. If every T_i ∈ \[0, T_max\]: done, nothing is changed.
//! 2. Else, if T_f + T_rp fits: keep it and scale the yaw part by the largest γ ∈ \[0, 1\] that
//!    fits (yaw authority reduced, [`MixerFlags::YAW_REDUCED`]).
//! 3. Else drop the yaw part and shift the collective by the smallest amount that makes
//!    T_f + T_rp fit ([`MixerFlags::COLLECTIVE_SHIFTED`]). If no collective fits — the
//!    roll/pitch request alone spans more than \[0, T_max\] — scale the roll/pitch torque by the
//!    largest κ < 1 for which one does, keeping its direction, and take the collective closest
//!    to the request ([`MixerFlags::ROLL_PITCH_REDUCED`]). Then add back as much of the yaw
//!    part as still fits (often none).
//! 4. Clip each T_i to \[0, T_max\] (this only removes rounding; [`MixerFlags::CLIPPED`] if it
//!    removes more than that).
//!
//! The reported applied thrust and torques are the forward allocation A T of the final rotor
//! thrusts, so they are what the rotors really produce. The one deviation from "reduce yaw,
//! shift collective, then clip" is step 3's κ: scaling roll/pitch keeps the torque direction
//! where clipping would not.
//!
//! Non-finite input: a NaN or infinite torque component is replaced by a zero torque (the
//! collective is kept); a NaN or infinite thrust gives zero thrust and zero torque (all motors
//! 0). Both set [`MixerFlags::NON_FINITE_INPUT`]. Huge finite requests are first scaled down
//! (uniformly, so every ratio is kept) to a size at which the arithmetic cannot overflow; they
//! saturate to the same result.

use nalgebra::{Matrix4, Vector3, Vector4};

use crate::error::{finite, positive, ParamError};
use crate::real::{all_finite, lit, Real};
use crate::vehicle::QuadCommand;

/// The spin direction of a rotor, seen from above (looking down along +z_b).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spin {
    /// Counter-clockwise seen from above: its drag pushes the body towards +yaw (FRD), s = +1.
    Ccw,
    /// Clockwise seen from above: s = −1.
    Cw,
}

impl Spin {
    /// s_i: +1 for CCW, −1 for CW.
    pub fn sign<T: Real>(self) -> T {
        match self {
            Spin::Ccw => T::one(),
            Spin::Cw => -T::one(),
        }
    }
}

/// Where a rotor is and how it spins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor<T: Real> {
    /// Forward offset of the rotor from the centre of mass, body FRD x \[m\].
    pub x_frd_m: T,
    /// Rightward offset, body FRD y \[m\].
    pub y_frd_m: T,
    /// Spin direction.
    pub spin: Spin,
}

/// What the mixer changed to fit the request into \[0, T_max\] per rotor; empty when the
/// request was met exactly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MixerFlags(u8);

impl MixerFlags {
    /// The yaw torque was reduced (step 2 or 3).
    pub const YAW_REDUCED: Self = Self(1);
    /// The collective thrust was changed to keep the roll/pitch torque (step 3).
    pub const COLLECTIVE_SHIFTED: Self = Self(2);
    /// The roll/pitch torque was scaled down (step 3, direction kept).
    pub const ROLL_PITCH_REDUCED: Self = Self(4);
    /// The final clip removed more than rounding (should not happen).
    pub const CLIPPED: Self = Self(8);
    /// The request had a NaN or infinite component (see the module header).
    pub const NON_FINITE_INPUT: Self = Self(16);
}

crate::flags::impl_flag_set!(MixerFlags);

/// The result of one mix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixerOutput<T: Real> {
    /// Normalised motor commands u_i ∈ \[0, 1\], PX4 rotor order.
    pub motor_commands: [T; 4],
    /// Rotor thrusts T_i = T_max u_i² ∈ \[0, T_max\] \[N\].
    pub rotor_thrust_n: [T; 4],
    /// The collective thrust the rotor thrusts produce \[N\].
    pub applied_thrust_n: T,
    /// The body torques they produce, FRD \[N·m\].
    pub applied_torque_frd_n_m: Vector3<T>,
    /// True when the request could not be met exactly (any of the saturation flags).
    pub saturated: bool,
    /// Rotor i is at 0 or at T_max.
    pub motor_at_limit: [bool; 4],
    /// What was changed, and why.
    pub flags: MixerFlags,
}

/// The mixer of a four-rotor vehicle: its allocation matrix A, A⁻¹ and the rotor limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mixer<T: Real> {
    allocation: Matrix4<T>,
    inverse: Matrix4<T>,
    max_rotor_thrust_n: T,
    yaw_moment_ratio_m: T,
    /// Requests beyond these are scaled down before mixing (overflow guard).
    request_limit_thrust_n: T,
    request_limit_torque_n_m: T,
}

impl<T: Real> Mixer<T> {
    /// PX4's quad-X (the table in the module header) with arm length `arm_length_m` (l),
    /// per-rotor thrust limit `max_rotor_thrust_n` (T_max) and drag-to-thrust ratio
    /// `yaw_moment_ratio_m` (c_m); all > 0.
    pub fn quad_x(
        arm_length_m: T,
        max_rotor_thrust_n: T,
        yaw_moment_ratio_m: T,
    ) -> Result<Self, ParamError> {
        let a =
            positive("arm_length_m", arm_length_m)? * lit::<T>(core::f64::consts::FRAC_1_SQRT_2);
        let rotor = |x: T, y: T, spin| Rotor {
            x_frd_m: x,
            y_frd_m: y,
            spin,
        };
        Self::new(
            [
                rotor(a, a, Spin::Ccw),
                rotor(-a, -a, Spin::Ccw),
                rotor(a, -a, Spin::Cw),
                rotor(-a, a, Spin::Cw),
            ],
            max_rotor_thrust_n,
            yaw_moment_ratio_m,
        )
    }

    /// A general four-rotor geometry. The allocation A must be invertible and a pure collective
    /// thrust must need positive thrust on every rotor (true of any symmetric X or +).
    pub fn new(
        rotors: [Rotor<T>; 4],
        max_rotor_thrust_n: T,
        yaw_moment_ratio_m: T,
    ) -> Result<Self, ParamError> {
        positive("max_rotor_thrust_n", max_rotor_thrust_n)?;
        positive("yaw_moment_ratio_m", yaw_moment_ratio_m)?;
        let mut allocation = Matrix4::zeros();
        let mut extent = yaw_moment_ratio_m;
        for (i, r) in rotors.iter().enumerate() {
            finite("rotors.x_frd_m", r.x_frd_m)?;
            finite("rotors.y_frd_m", r.y_frd_m)?;
            allocation[(0, i)] = T::one();
            allocation[(1, i)] = -r.y_frd_m;
            allocation[(2, i)] = r.x_frd_m;
            allocation[(3, i)] = r.spin.sign::<T>() * yaw_moment_ratio_m;
            extent = extent.max(r.x_frd_m.abs() + r.y_frd_m.abs() + yaw_moment_ratio_m);
        }
        let inverse = allocation
            .try_inverse()
            .filter(|m| m.iter().all(|x| x.is_finite()))
            .ok_or(ParamError::Invalid {
                field: "rotors",
                reason: "the allocation matrix is singular",
            })?;
        if !inverse.column(0).iter().all(|&x| x > T::zero()) {
            return Err(ParamError::Invalid {
                field: "rotors",
                reason: "a pure collective thrust must load every rotor",
            });
        }
        let capacity_n = lit::<T>(4.0) * max_rotor_thrust_n;
        let big = lit::<T>(1e3);
        Ok(Self {
            allocation,
            inverse,
            max_rotor_thrust_n,
            yaw_moment_ratio_m,
            request_limit_thrust_n: big * capacity_n,
            request_limit_torque_n_m: big * capacity_n * extent,
        })
    }

    /// T_max \[N\].
    pub fn max_rotor_thrust_n(&self) -> T {
        self.max_rotor_thrust_n
    }

    /// c_m \[m\].
    pub fn yaw_moment_ratio_m(&self) -> T {
        self.yaw_moment_ratio_m
    }

    /// A: (f, τ_x, τ_y, τ_z) = A (T₀, T₁, T₂, T₃).
    pub fn allocation_matrix(&self) -> &Matrix4<T> {
        &self.allocation
    }

    /// The forward allocation: the collective thrust \[N\] and body torques (FRD \[N·m\]) that
    /// rotor thrusts `rotor_thrust_n` produce.
    pub fn allocate(&self, rotor_thrust_n: &[T; 4]) -> (T, Vector3<T>) {
        let w = self.allocation * Vector4::from(*rotor_thrust_n);
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// T_i = T_max u_i² for motor commands `motor_commands` (each clamped to \[0, 1\] first).
    pub fn rotor_thrust_from_commands(&self, motor_commands: &[T; 4]) -> [T; 4] {
        motor_commands.map(|u| {
            let u = clamp01(u);
            self.max_rotor_thrust_n * u * u
        })
    }

    /// [`mix`](Self::mix) of a controller's command.
    pub fn mix_command(&self, command: &QuadCommand<T>) -> MixerOutput<T> {
        self.mix(command.thrust_n, &command.torque_frd_n_m)
    }

    /// Motor commands for collective thrust `thrust_n` (along −z_b) and body torques
    /// `torque_frd_n_m`, with the saturation strategy of the module header. Never panics; the
    /// commands are always in \[0, 1\].
    pub fn mix(&self, thrust_n: T, torque_frd_n_m: &Vector3<T>) -> MixerOutput<T> {
        let mut flags = MixerFlags::empty();
        let (mut f, mut tau) = (thrust_n, *torque_frd_n_m);
        if !f.is_finite() {
            flags.insert(MixerFlags::NON_FINITE_INPUT);
            f = T::zero();
            tau = Vector3::zeros();
        } else if !all_finite(&tau) {
            flags.insert(MixerFlags::NON_FINITE_INPUT);
            tau = Vector3::zeros();
        }
        // Overflow guard: requests this far beyond the rotors' capacity saturate to the same
        // result after a uniform scaling.
        let tau_max = tau.amax();
        let scale = (f.abs() / self.request_limit_thrust_n)
            .max(tau_max / self.request_limit_torque_n_m)
            .max(T::one());
        if scale > T::one() {
            f /= scale;
            tau /= scale;
        }

        let t_max = self.max_rotor_thrust_n;
        let tol = t_max * lit::<T>(64.0) * T::default_epsilon();
        let fits = |t: &Vector4<T>| t.iter().all(|&x| x >= -tol && x <= t_max + tol);
        let m_f: Vector4<T> = self.inverse.column(0).into_owned();
        let t_f = m_f * f;
        let t_rp = self.inverse.column(1) * tau.x + self.inverse.column(2) * tau.y;
        let t_y: Vector4<T> = self.inverse.column(3) * tau.z;

        let full = t_f + t_rp + t_y;
        let thrusts = if fits(&full) {
            full
        } else if fits(&(t_f + t_rp)) {
            let base = t_f + t_rp;
            let gamma = self.max_fraction(&base, &t_y);
            if gamma < T::one() {
                flags.insert(MixerFlags::YAW_REDUCED);
            }
            base + t_y * gamma
        } else {
            // Collective units: T = m_f (c + κ v) with v_i = T_rp,i / m_f,i; rotor i fits iff
            // c + κ v_i ∈ [0, U_i], U_i = T_max / m_f,i.
            let v = t_rp.component_div(&m_f);
            let u = m_f.map(|m| t_max / m);
            let mut kappa = T::one();
            for i in 0..4 {
                for j in 0..4 {
                    let spread = v[j] - v[i];
                    if spread > T::zero() {
                        kappa = kappa.min(u[j] / spread);
                    }
                }
            }
            let mut lo = -T::max_value().unwrap_or(lit(1e30));
            let mut hi = -lo;
            for i in 0..4 {
                lo = lo.max(-kappa * v[i]);
                hi = hi.min(u[i] - kappa * v[i]);
            }
            let c = if lo <= hi {
                f.clamp(lo, hi)
            } else {
                // Only rounding gets here (κ makes the interval non-empty).
                (lo + hi) * lit::<T>(0.5)
            };
            if (c - f).abs() > tol {
                flags.insert(MixerFlags::COLLECTIVE_SHIFTED);
            }
            if kappa < T::one() {
                flags.insert(MixerFlags::ROLL_PITCH_REDUCED);
            }
            let base = m_f * c + t_rp * kappa;
            let gamma = self.max_fraction(&base, &t_y);
            if gamma < T::one() && tau.z != T::zero() {
                flags.insert(MixerFlags::YAW_REDUCED);
            }
            base + t_y * gamma
        };

        let mut rotor_thrust_n = [T::zero(); 4];
        let mut motor_commands = [T::zero(); 4];
        let mut motor_at_limit = [false; 4];
        for i in 0..4 {
            let t = thrusts[i];
            let clipped = t.clamp(T::zero(), t_max);
            if (clipped - t).abs() > tol || !t.is_finite() {
                flags.insert(MixerFlags::CLIPPED);
            }
            let clipped = if clipped.is_finite() {
                clipped
            } else {
                T::zero()
            };
            let cmd = clamp01((clipped / t_max).sqrt());
            motor_commands[i] = cmd;
            rotor_thrust_n[i] = t_max * cmd * cmd;
            motor_at_limit[i] = clipped <= tol || clipped >= t_max - tol;
        }
        let (applied_thrust_n, applied_torque_frd_n_m) = self.allocate(&rotor_thrust_n);
        let saturated = flags.intersects(
            MixerFlags::YAW_REDUCED
                .union(MixerFlags::COLLECTIVE_SHIFTED)
                .union(MixerFlags::ROLL_PITCH_REDUCED)
                .union(MixerFlags::CLIPPED),
        );
        MixerOutput {
            motor_commands,
            rotor_thrust_n,
            applied_thrust_n,
            applied_torque_frd_n_m,
            saturated,
            motor_at_limit,
            flags,
        }
    }

    /// The largest γ ∈ \[0, 1\] with base + γ·dir inside \[0, T_max\] per rotor (`base` is
    /// clamped into the box first, so rounding cannot make γ negative).
    fn max_fraction(&self, base: &Vector4<T>, dir: &Vector4<T>) -> T {
        let t_max = self.max_rotor_thrust_n;
        let mut gamma = T::one();
        for i in 0..4 {
            let b = base[i].clamp(T::zero(), t_max);
            let d = dir[i];
            if d > T::zero() {
                gamma = gamma.min((t_max - b) / d);
            } else if d < T::zero() {
                gamma = gamma.min(b / -d);
            }
        }
        gamma.max(T::zero())
    }
}

#[inline]
fn clamp01<T: Real>(u: T) -> T {
    if u > T::one() {
        T::one()
    } else if u >= T::zero() {
        u
    } else {
        // Negative or NaN.
        T::zero()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_1_SQRT_2;

    const L: f64 = 0.25;
    const T_MAX: f64 = 8.0;
    const CM: f64 = 0.016;

    fn mixer() -> Mixer<f64> {
        Mixer::quad_x(L, T_MAX, CM).unwrap()
    }

    /// The PX4 table, written as the moments r_i × (0, 0, −T_i) plus s_i c_m T_i, one rotor at a
    /// time.
    #[test]
    fn each_rotor_produces_the_px4_moments() {
        let m = mixer();
        let a = L * FRAC_1_SQRT_2;
        let positions = [(a, a), (-a, -a), (a, -a), (-a, a)];
        let spins = [1.0, 1.0, -1.0, -1.0];
        for i in 0..4 {
            let mut t = [0.0; 4];
            t[i] = 2.0;
            let (f, tau) = m.allocate(&t);
            let r = Vector3::new(positions[i].0, positions[i].1, 0.0);
            let expected =
                r.cross(&Vector3::new(0.0, 0.0, -2.0)) + Vector3::z() * (spins[i] * CM * 2.0);
            assert!((f - 2.0).abs() < 1e-15);
            assert!(
                (tau - expected).norm() < 1e-15,
                "rotor {i}: {tau:?} vs {expected:?}"
            );
        }
        // Front-right rotor alone: roll left (−), pitch up (+), yaw right (+, CCW rotor).
        let (_, tau) = m.allocate(&[1.0, 0.0, 0.0, 0.0]);
        assert!(tau.x < 0.0 && tau.y > 0.0 && tau.z > 0.0);
    }

    #[test]
    fn hover_is_four_equal_commands() {
        let m = mixer();
        let out = m.mix(1.5 * 9.81, &Vector3::zeros());
        assert!(!out.saturated && out.flags.is_empty());
        let u = (1.5 * 9.81 / 4.0 / T_MAX).sqrt();
        for c in out.motor_commands {
            assert!((c - u).abs() < 1e-15);
        }
    }

    #[test]
    fn non_finite_requests_are_safe() {
        let m = mixer();
        let out = m.mix(10.0, &Vector3::new(f64::NAN, 0.0, 1.0));
        assert!(out.flags.contains(MixerFlags::NON_FINITE_INPUT));
        assert!((out.applied_thrust_n - 10.0).abs() < 1e-12);
        assert!(out.applied_torque_frd_n_m.norm() < 1e-12);
        let out = m.mix(f64::INFINITY, &Vector3::zeros());
        assert!(out.flags.contains(MixerFlags::NON_FINITE_INPUT));
        assert_eq!(out.motor_commands, [0.0; 4]);
        // Huge finite requests saturate without overflow.
        let out = m.mix(1e308, &Vector3::new(-1e308, 1e308, 1e308));
        assert!(out.saturated);
        assert!(out.motor_commands.iter().all(|u| (0.0..=1.0).contains(u)));
    }

    #[test]
    fn geometry_is_validated() {
        assert_eq!(
            Mixer::quad_x(0.0, T_MAX, CM).unwrap_err().field(),
            "arm_length_m"
        );
        assert_eq!(
            Mixer::quad_x(L, -1.0, CM).unwrap_err().field(),
            "max_rotor_thrust_n"
        );
        assert_eq!(
            Mixer::quad_x(L, T_MAX, f64::NAN).unwrap_err().field(),
            "yaw_moment_ratio_m"
        );
        let r = |x, y, spin| Rotor {
            x_frd_m: x,
            y_frd_m: y,
            spin,
        };
        // All rotors spinning the same way: no yaw authority.
        let same = [
            r(1.0, 1.0, Spin::Ccw),
            r(-1.0, -1.0, Spin::Ccw),
            r(1.0, -1.0, Spin::Ccw),
            r(-1.0, 1.0, Spin::Ccw),
        ];
        assert_eq!(Mixer::new(same, T_MAX, CM).unwrap_err().field(), "rotors");
        // f32 builds the same X.
        let m32 = Mixer::<f32>::quad_x(0.25, 8.0, 0.016).unwrap();
        let out = m32.mix(14.0, &Vector3::new(0.1, -0.2, 0.01));
        assert!(!out.saturated);
        assert!((out.applied_thrust_n - 14.0).abs() < 1e-4);
    }
}
