//! Closed-loop checks of the geometric attitude loop, the hierarchical (Example 3) controller
//! and the X-quad mixer, against an independent rigid-body model written here (RK4 of
//! ṗ = v, m v̇ = m g e₃ − f R e₃, q̇ = ½ q ⊗ (0, ω), J ω̇ = τ − ω × Jω, with plain quaternion
//! arithmetic, not the crate's code).
// The loops mirror the per-rotor / per-component index notation of the formulas.
#![allow(clippy::needless_range_loop)]

use cbfly_core::barrier::Obstacle;
use cbfly_core::control::attitude::{AttitudeController, AttitudeGains, AttitudeSetpoint};
use cbfly_core::control::hierarchical::{
    HierarchicalConfig, HierarchicalController, HierarchicalFlags,
};
use cbfly_core::control::mixer::{Mixer, MixerFlags};
use cbfly_core::reference::ReferenceSample;
use cbfly_core::vehicle::{QuadCommand, QuadParams, RigidBodyState};
use cbfly_core::Vector3;
use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion};
use proptest::prelude::*;

const MASS: f64 = 1.5;
const G: f64 = 9.81;

fn inertia() -> Matrix3<f64> {
    Matrix3::new(
        0.029, 0.0005, -0.0003, 0.0005, 0.031, 0.0002, -0.0003, 0.0002, 0.055,
    )
}

fn quad() -> QuadParams<f64> {
    QuadParams::new(MASS, inertia(), G).unwrap()
}

// ---------------------------------------------------------------------------------------------
// The independent plant.

type Q = [f64; 4]; // (w, x, y, z), body to world

fn qmul(a: &Q, b: &Q) -> Q {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn qnormalize(q: &Q) -> Q {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
}

/// R e₃ of the unit quaternion q (third column of its rotation matrix).
fn q_down_axis(q: &Q) -> Vector3<f64> {
    let [w, x, y, z] = *q;
    Vector3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// q̇ = ½ q ⊗ (0, ω) for a body rate ω.
fn q_dot(q: &Q, w: &Vector3<f64>) -> Q {
    let p = qmul(q, &[0.0, w.x, w.y, w.z]);
    [0.5 * p[0], 0.5 * p[1], 0.5 * p[2], 0.5 * p[3]]
}

fn q_axpy(q: &Q, k: f64, d: &Q) -> Q {
    [
        q[0] + k * d[0],
        q[1] + k * d[1],
        q[2] + k * d[2],
        q[3] + k * d[3],
    ]
}

fn to_unit(q: &Q) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn from_unit(q: &UnitQuaternion<f64>) -> Q {
    [q.w, q.i, q.j, q.k]
}

/// Jω̇ = τ − ω × Jω.
fn omega_dot(
    j: &Matrix3<f64>,
    j_inv: &Matrix3<f64>,
    w: &Vector3<f64>,
    tau: &Vector3<f64>,
) -> Vector3<f64> {
    j_inv * (tau - w.cross(&(j * w)))
}

#[derive(Clone, Copy, Debug)]
struct Body {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Q,
    w: Vector3<f64>,
}

impl Body {
    fn state(&self) -> RigidBodyState<f64> {
        RigidBodyState {
            pos_ned_m: self.p,
            vel_ned_m_s: self.v,
            world_from_body: to_unit(&self.q),
            rate_frd_rad_s: self.w,
        }
    }
}

/// One RK4 step of the 6-DoF body with the command held constant over the step.
fn rk4_body(b: &Body, cmd: &QuadCommand<f64>, dt: f64) -> Body {
    let j = inertia();
    let j_inv = j.try_inverse().unwrap();
    let deriv = |s: &Body| {
        let a = Vector3::z() * G - q_down_axis(&qnormalize(&s.q)) * (cmd.thrust_n / MASS);
        (
            s.v,
            a,
            q_dot(&s.q, &s.w),
            omega_dot(&j, &j_inv, &s.w, &cmd.torque_frd_n_m),
        )
    };
    let step = |s: &Body, k: &(Vector3<f64>, Vector3<f64>, Q, Vector3<f64>), h: f64| Body {
        p: s.p + k.0 * h,
        v: s.v + k.1 * h,
        q: q_axpy(&s.q, h, &k.2),
        w: s.w + k.3 * h,
    };
    let k1 = deriv(b);
    let k2 = deriv(&step(b, &k1, dt / 2.0));
    let k3 = deriv(&step(b, &k2, dt / 2.0));
    let k4 = deriv(&step(b, &k3, dt));
    let mut q = b.q;
    for i in 0..4 {
        q[i] += dt / 6.0 * (k1.2[i] + 2.0 * k2.2[i] + 2.0 * k3.2[i] + k4.2[i]);
    }
    Body {
        p: b.p + (k1.0 + k2.0 * 2.0 + k3.0 * 2.0 + k4.0) * (dt / 6.0),
        v: b.v + (k1.1 + k2.1 * 2.0 + k3.1 * 2.0 + k4.1) * (dt / 6.0),
        q: qnormalize(&q),
        w: b.w + (k1.3 + k2.3 * 2.0 + k3.3 * 2.0 + k4.3) * (dt / 6.0),
    }
}

/// A small deterministic generator (xorshift64*), so the "random" cases are reproducible.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    fn unit_vector(&mut self) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
                self.uniform(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Attitude loop.

/// The test's own Ψ = ½ tr(I − R_dᵀR), e_ω = ω − RᵀR_d ω_d and angle of R_dᵀR.
fn psi_and_rate_error(
    q: &Q,
    qd: &Q,
    w: &Vector3<f64>,
    wd: &Vector3<f64>,
) -> (f64, Vector3<f64>, f64) {
    let r = to_unit(q).to_rotation_matrix().into_inner();
    let rd = to_unit(qd).to_rotation_matrix().into_inner();
    let e = rd.transpose() * r;
    let psi = 0.5 * (3.0 - e.trace());
    let ew = w - r.transpose() * rd * wd;
    let angle = to_unit(qd).angle_to(&to_unit(q));
    (psi, ew, angle)
}

/// A time-varying desired rate and its derivative (desired body frame).
fn desired_rate(t: f64) -> (Vector3<f64>, Vector3<f64>) {
    (
        Vector3::new(0.6 * (1.3 * t).sin(), 0.4 * (0.7 * t).cos(), 0.5),
        Vector3::new(0.78 * (1.3 * t).cos(), -0.28 * (0.7 * t).sin(), 0.0),
    )
}

struct AttitudeRun {
    /// First time the angle stays below 1e-3 rad until the end of the run [s].
    settle_s: f64,
    final_angle_rad: f64,
    /// max over steps of V(t_{k+1}) − V(t_k), relative to V(0).
    max_v_increase_rel: f64,
    /// max over steps of Ψ(t_{k+1}) − Ψ(t_k).
    max_psi_increase: f64,
    v0: f64,
    v_final: f64,
    psi0: f64,
}

/// Integrates body + desired attitude for `duration` s with dt = 1 ms, the controller evaluated
/// at every RK4 stage (continuous-time feedback, so V̇ ≤ 0 is checked to RK4 accuracy).
fn run_attitude(
    c: &AttitudeController<f64>,
    q0: Q,
    w0: Vector3<f64>,
    qd0: Q,
    duration: f64,
) -> AttitudeRun {
    let j = inertia();
    let j_inv = j.try_inverse().unwrap();
    let k_r = c.gains().k_r_n_m().x;
    assert!(c.gains().is_isotropic());
    let dt = 1e-3;
    let lyapunov = |q: &Q, qd: &Q, w: &Vector3<f64>, t: f64| {
        let (psi, ew, angle) = psi_and_rate_error(q, qd, w, &desired_rate(t).0);
        (0.5 * ew.dot(&(j * ew)) + k_r * psi, angle, psi)
    };
    // State: (q, ω, q_d); R_d evolves by Ṙ_d = R_d ω̂_d.
    let deriv = |q: &Q, w: &Vector3<f64>, qd: &Q, t: f64| {
        let (wd, wd_dot) = desired_rate(t);
        let sp = AttitudeSetpoint {
            world_from_body: to_unit(&qnormalize(qd)).to_rotation_matrix(),
            rate_frd_rad_s: wd,
            rate_dot_frd_rad_s2: wd_dot,
        };
        let out = c.torque(&to_unit(&qnormalize(q)).to_rotation_matrix(), w, &sp);
        assert!(out.flags.is_empty());
        (
            q_dot(q, w),
            omega_dot(&j, &j_inv, w, &out.torque_frd_n_m),
            q_dot(qd, &wd),
        )
    };
    let (mut q, mut w, mut qd) = (q0, w0, qd0);
    let (v0, _, psi0) = lyapunov(&q, &qd, &w, 0.0);
    let mut v_prev = v0;
    let mut psi_prev = psi0;
    let mut max_inc: f64 = f64::NEG_INFINITY;
    let mut max_psi_inc: f64 = f64::NEG_INFINITY;
    let mut settle_s = f64::NAN;
    let mut angle = f64::NAN;
    let n = (duration / dt).round() as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        let k1 = deriv(&q, &w, &qd, t);
        let (q2, w2, d2) = (
            q_axpy(&q, dt / 2.0, &k1.0),
            w + k1.1 * (dt / 2.0),
            q_axpy(&qd, dt / 2.0, &k1.2),
        );
        let k2 = deriv(&q2, &w2, &d2, t + dt / 2.0);
        let (q3, w3, d3) = (
            q_axpy(&q, dt / 2.0, &k2.0),
            w + k2.1 * (dt / 2.0),
            q_axpy(&qd, dt / 2.0, &k2.2),
        );
        let k3 = deriv(&q3, &w3, &d3, t + dt / 2.0);
        let (q4, w4, d4) = (q_axpy(&q, dt, &k3.0), w + k3.1 * dt, q_axpy(&qd, dt, &k3.2));
        let k4 = deriv(&q4, &w4, &d4, t + dt);
        for i in 0..4 {
            q[i] += dt / 6.0 * (k1.0[i] + 2.0 * k2.0[i] + 2.0 * k3.0[i] + k4.0[i]);
            qd[i] += dt / 6.0 * (k1.2[i] + 2.0 * k2.2[i] + 2.0 * k3.2[i] + k4.2[i]);
        }
        q = qnormalize(&q);
        qd = qnormalize(&qd);
        w += (k1.1 + k2.1 * 2.0 + k3.1 * 2.0 + k4.1) * (dt / 6.0);
        let (v, a, psi) = lyapunov(&q, &qd, &w, t + dt);
        max_inc = max_inc.max(v - v_prev);
        max_psi_inc = max_psi_inc.max(psi - psi_prev);
        v_prev = v;
        psi_prev = psi;
        angle = a;
        if a < 1e-3 {
            if settle_s.is_nan() {
                settle_s = t + dt;
            }
        } else {
            settle_s = f64::NAN;
        }
    }
    AttitudeRun {
        settle_s,
        final_angle_rad: angle,
        max_v_increase_rel: max_inc / v0,
        max_psi_increase: max_psi_inc,
        v0,
        v_final: v_prev,
        psi0,
    }
}

/// From initial errors of 170°–179° about random axes, random initial rates (each component
/// in ±2 rad/s) and a time-varying desired attitude (ω_d, ω̇_d ≠ 0), with the non-diagonal J
/// and isotropic k_R = 3 N·m, k_ω = 0.5 N·m·s/rad, 24 seeded cases of 6 s:
///
/// - the attitude error angle goes below 1e-3 rad and stays there within 6 s (measured: the
///   slowest case settles at 3.14 s), and V(6 s) < 1e-6 V(0);
/// - V = ½ e_ωᵀJe_ω + k_R Ψ is non-increasing: no step raises it by more than 1e-9 · V(0)
///   (RK4 and rounding; measured max 7.7e-16 · V(0)). This is what the theory guarantees
///   (V̇ = −e_ωᵀK_ωe_ω ≤ 0 for isotropic K_R, on all of SO(3) × ℝ³). Nearly all these cases start
///   outside Lee et al.'s exponential-stability basin (V(0) ≥ 2k_R), so convergence there is
///   the almost-global attractivity, not the theorem's rate.
/// - Ψ itself is *not* monotone, and the theory does not say it is: with initial rates the
///   kinetic term turns into Ψ. The test asserts that this is seen in at least one case
///   (measured: in all 24; 23 of 24 start with V(0) ≥ 2k_R).
#[test]
fn attitude_converges_from_near_upside_down_with_nonincreasing_lyapunov_function() {
    let k_r = 3.0;
    let c = AttitudeController::new(&quad(), AttitudeGains::isotropic(k_r, 0.5).unwrap());
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut worst_settle: f64 = 0.0;
    let mut worst_inc: f64 = f64::NEG_INFINITY;
    let mut psi_not_monotone = 0;
    let mut outside_basin = 0;
    let cases = 24;
    for case in 0..cases {
        let qd0 = UnitQuaternion::from_scaled_axis(rng.unit_vector() * rng.uniform(0.0, 3.0));
        let theta = rng.uniform(170.0, 179.0).to_radians();
        let q0 = qd0 * UnitQuaternion::from_scaled_axis(rng.unit_vector() * theta);
        let w0 = Vector3::new(
            rng.uniform(-2.0, 2.0),
            rng.uniform(-2.0, 2.0),
            rng.uniform(-2.0, 2.0),
        );
        let run = run_attitude(&c, from_unit(&q0), w0, from_unit(&qd0), 6.0);
        assert!((run.psi0 - (1.0 - theta.cos())).abs() < 1e-12);
        assert!(
            run.settle_s.is_finite() && run.final_angle_rad < 1e-3,
            "case {case}: θ0 = {theta}, final angle {} rad",
            run.final_angle_rad
        );
        assert!(run.v_final < 1e-6 * run.v0, "case {case}");
        assert!(
            run.max_v_increase_rel < 1e-9,
            "case {case}: V rose by {} V0 (V0 = {})",
            run.max_v_increase_rel,
            run.v0
        );
        worst_settle = worst_settle.max(run.settle_s);
        worst_inc = worst_inc.max(run.max_v_increase_rel);
        if run.max_psi_increase > 1e-9 {
            psi_not_monotone += 1;
        }
        if run.v0 >= 2.0 * k_r {
            outside_basin += 1;
        }
    }
    println!(
        "attitude: worst settle {worst_settle:.3} s, worst V increase {worst_inc:.2e} V0, Ψ \
         rose in {psi_not_monotone}/{cases} cases, {outside_basin}/{cases} start with V0 ≥ 2k_R"
    );
    assert!(psi_not_monotone > 0);
}

/// Per-axis (anisotropic) gains from a bandwidth also converge from large errors (no Lyapunov
/// claim is made for them): 120° about random axes, at rest, below 1e-3 rad within 2 s.
#[test]
fn per_axis_gains_converge_from_large_errors() {
    let gains = AttitudeGains::from_bandwidth(&inertia(), 20.0, 0.8).unwrap();
    let c = AttitudeController::new(&quad(), gains);
    let mut rng = Rng(42);
    for _ in 0..8 {
        let q0 = UnitQuaternion::from_scaled_axis(rng.unit_vector() * 120f64.to_radians());
        let rd = Rotation3::identity();
        let sp = AttitudeSetpoint::fixed(rd);
        let (mut q, mut w) = (from_unit(&q0), Vector3::zeros());
        let dt = 1e-3;
        for _ in 0..2000 {
            let tau = c
                .torque(&to_unit(&q).to_rotation_matrix(), &w, &sp)
                .torque_frd_n_m;
            let body = rk4_body(
                &Body {
                    p: Vector3::zeros(),
                    v: Vector3::zeros(),
                    q,
                    w,
                },
                &QuadCommand {
                    thrust_n: 0.0,
                    torque_frd_n_m: tau,
                },
                dt,
            );
            q = body.q;
            w = body.w;
        }
        let angle = to_unit(&q).angle();
        assert!(angle < 1e-3, "angle after 2 s: {angle}");
    }
}

// ---------------------------------------------------------------------------------------------
// Hierarchical controller (Example 3) in closed loop, dt = 1 ms, zero-order hold, (f, τ)
// applied directly (no mixer).

fn controller() -> HierarchicalController<f64> {
    HierarchicalController::new(HierarchicalConfig::example3(quad()).unwrap()).unwrap()
}

struct Trace {
    t: Vec<f64>,
    body: Vec<Body>,
    flags: Vec<HierarchicalFlags>,
    filter_active: Vec<bool>,
    accel_cmd: Vec<Vector3<f64>>,
}

fn fly(
    c: &HierarchicalController<f64>,
    start: Body,
    reference: impl Fn(f64) -> ReferenceSample<f64>,
    obstacles: &[Obstacle<f64>],
    duration: f64,
) -> Trace {
    let dt = 1e-3;
    let n = (duration / dt).round() as usize;
    let mut b = start;
    let mut tr = Trace {
        t: Vec::with_capacity(n + 1),
        body: Vec::with_capacity(n + 1),
        flags: Vec::with_capacity(n),
        filter_active: Vec::with_capacity(n),
        accel_cmd: Vec::with_capacity(n),
    };
    tr.t.push(0.0);
    tr.body.push(b);
    for k in 0..n {
        let t = k as f64 * dt;
        let out = c.step(&b.state(), &reference(t), obstacles);
        assert!(
            out.command.thrust_n.is_finite()
                && out.command.torque_frd_n_m.iter().all(|x| x.is_finite())
        );
        tr.flags.push(out.flags);
        tr.filter_active.push(out.filter.filter_active);
        tr.accel_cmd.push(out.accel_cmd_ned_m_s2);
        b = rk4_body(&b, &out.command, dt);
        tr.t.push(t + dt);
        tr.body.push(b);
    }
    tr
}

fn at_rest(p: Vector3<f64>, yaw: f64) -> Body {
    Body {
        p,
        v: Vector3::zeros(),
        q: from_unit(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)),
        w: Vector3::zeros(),
    }
}

/// Hover at a setpoint is held: started at the setpoint, at rest, level, the vehicle stays
/// within 1e-9 m for 5 s; started 0.2 m off, 0.5 m/s, 0.3 rad of tilt and 1 rad/s, it is back
/// within 1 mm after 3 s and stays within 1 mm to 5 s.
#[test]
fn hierarchical_holds_hover() {
    let c = controller();
    let p_sp = Vector3::new(1.0, 2.0, -3.0);
    let yaw = 0.5;
    let tr = fly(
        &c,
        at_rest(p_sp, yaw),
        |_| ReferenceSample::at_rest(p_sp, yaw),
        &[],
        5.0,
    );
    let max_dev = tr
        .body
        .iter()
        .map(|b| (b.p - p_sp).norm())
        .fold(0.0, f64::max);
    println!("hover: max deviation {max_dev:.2e} m");
    assert!(max_dev < 1e-9);

    let start = Body {
        p: p_sp + Vector3::new(0.2, -0.1, 0.1),
        v: Vector3::new(0.5, 0.0, -0.2),
        q: from_unit(
            &(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
                * UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.2, 0.1))),
        ),
        w: Vector3::new(1.0, -0.5, 0.3),
    };
    let tr = fly(&c, start, |_| ReferenceSample::at_rest(p_sp, yaw), &[], 5.0);
    let after3 =
        tr.t.iter()
            .zip(&tr.body)
            .filter(|(t, _)| **t >= 3.0)
            .map(|(_, b)| (b.p - p_sp).norm())
            .fold(0.0, f64::max);
    let last = tr.body.last().unwrap();
    let yaw_err = (to_unit(&last.q).to_rotation_matrix().into_inner()[(1, 0)])
        .atan2(to_unit(&last.q).to_rotation_matrix().into_inner()[(0, 0)])
        - yaw;
    println!("perturbed hover: max error after 3 s {after3:.2e} m, final yaw error {yaw_err:.2e}");
    assert!(after3 < 1e-3);
    assert!(yaw_err.abs() < 1e-3);
}

/// Steps of 2 m from hover (north, and up): reached within 1 cm in 3 s and held there to
/// 6 s, overshoot below 2 cm, tilt never above the 45° limit plus 2°.
#[test]
fn hierarchical_reaches_a_two_metre_step() {
    let c = controller();
    let p0 = Vector3::new(0.0, 0.0, -2.0);
    for (name, step) in [
        ("north", Vector3::new(2.0, 0.0, 0.0)),
        ("up", Vector3::new(0.0, 0.0, -2.0)),
        ("diagonal", Vector3::new(1.2, -1.2, 0.8944)),
    ] {
        let target = p0 + step;
        let tr = fly(
            &c,
            at_rest(p0, 0.0),
            |_| ReferenceSample::at_rest(target, 0.0),
            &[],
            6.0,
        );
        let settle =
            tr.t.iter()
                .zip(&tr.body)
                .rev()
                .find(|(_, b)| (b.p - target).norm() >= 0.01)
                .map(|(t, _)| *t)
                .unwrap_or(0.0);
        let dir = step.normalize();
        let overshoot = tr
            .body
            .iter()
            .map(|b| (b.p - p0).dot(&dir) - step.norm())
            .fold(f64::NEG_INFINITY, f64::max);
        let max_tilt = tr
            .body
            .iter()
            .map(|b| q_down_axis(&b.q).z.clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max);
        println!(
            "step {name}: within 1 cm after {settle:.3} s, overshoot {overshoot:.4} m, max tilt {:.1}°",
            max_tilt.to_degrees()
        );
        assert!(settle < 3.0, "{name}: settled at {settle}");
        assert!(overshoot < 0.02, "{name}: overshoot {overshoot}");
        assert!(max_tilt < 47f64.to_radians(), "{name}: tilt {max_tilt}");
        assert!(tr
            .flags
            .iter()
            .any(|f| f.contains(HierarchicalFlags::NOMINAL_LIMITED)));
    }
}

struct PassResult {
    /// min over the run of ‖p − c‖² [m²].
    min_dist_sq_m2: f64,
    /// min over the run of h − δ₁ = ‖e‖² + μ eᵀv − δ₁ [m²].
    min_h_minus_delta1_m2: f64,
    /// Largest change of a_d between consecutive 1 ms steps [m/s²].
    max_accel_jump_m_s2: f64,
    filter_active_s: f64,
    final_error_m: f64,
}

/// Flies a straight reference p_d = (−5 + v t, 0, −2) at `speed` past a sphere (δ = 0.9 m²,
/// δ₁ = 1.8 m²) centred `offset_m` to the right of the path, starting on the path at speed.
fn pass_sphere(cfg: HierarchicalConfig<f64>, speed: f64, offset_m: f64) -> PassResult {
    let c = HierarchicalController::new(cfg).unwrap();
    let center = Vector3::new(0.0, offset_m, -2.0);
    let obstacle = Obstacle::sphere(center, 0.9, 1.8).unwrap();
    let reference = move |t: f64| {
        let mut r = ReferenceSample::at_rest(Vector3::new(-5.0 + speed * t, 0.0, -2.0), 0.0);
        r.vel_ned_m_s = Vector3::new(speed, 0.0, 0.0);
        r
    };
    let mut start = at_rest(Vector3::new(-5.0, 0.0, -2.0), 0.0);
    start.v = Vector3::new(speed, 0.0, 0.0);
    let duration = 12.0;
    let tr = fly(&c, start, reference, &[obstacle], duration);
    let h = |b: &Body| {
        let e = b.p - center;
        e.norm_squared() + 0.05 * e.dot(&b.v)
    };
    PassResult {
        min_dist_sq_m2: tr
            .body
            .iter()
            .map(|b| (b.p - center).norm_squared())
            .fold(f64::INFINITY, f64::min),
        min_h_minus_delta1_m2: tr.body.iter().map(h).fold(f64::INFINITY, f64::min) - 1.8,
        max_accel_jump_m_s2: tr
            .accel_cmd
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .fold(0.0, f64::max),
        filter_active_s: tr.filter_active.iter().filter(|a| **a).count() as f64 * 1e-3,
        final_error_m: (tr.body.last().unwrap().p - reference(duration).pos_ned_m).norm(),
    }
}

/// Flights past one sphere obstacle (δ = 0.9 m², δ₁ = 1.8 m²) near a straight reference, with
/// the Example 3 configuration (45° tilt limit, ‖u*‖ ≤ 10 m/s², attitude ω_n = 40 rad/s). The
/// order-2 guarantee is for the double integrator; the real vehicle reaches a_d only through
/// the attitude loop (and the tilt limit), so h dips below δ₁. Measured (and asserted with the
/// margin in brackets):
///
/// | case | min ‖p−c‖² | min h − δ₁ | max Δa_d per step |
/// |---|---|---|---|
/// | 1 m/s, 0.3 m off, band 0.5 m² | 1.897 (≥ δ) | +0.097 (≥ −0.01) | 0.27 m/s² (< 1) |
/// | 1 m/s, 0.3 m off, hard switch | 1.613 (≥ δ) | −0.193 (≥ −0.25) | 39 m/s² (> 20) |
/// | 2 m/s, 0.05 m off, band 0.5 m² | 1.514 (≥ δ) | −0.292 (≥ −0.35) | 1.6 m/s² |
///
/// So min ‖p − c‖² ≥ δ holds with no tolerance in these cases: the attitude lag shows as a
/// few centimetres inside the working level δ₁ (−0.19 m² at ‖e‖ ≈ 1.34 m is 7 cm), and the
/// smooth junction removes the step of several g in a_d. Afterwards the reference is tracked
/// again within 1 mm.
#[test]
fn hierarchical_flies_past_a_sphere() {
    let cfg = HierarchicalConfig::example3(quad()).unwrap();
    let hard = HierarchicalConfig {
        blend_band_m2: 0.0,
        ..cfg
    };
    let cases = [
        ("1 m/s, blend", cfg, 1.0, 0.3, -0.01),
        ("1 m/s, hard switch", hard, 1.0, 0.3, -0.25),
        ("2 m/s, blend", cfg, 2.0, 0.05, -0.35),
    ];
    for (name, cfg, speed, offset, h_tol) in cases {
        let r = pass_sphere(cfg, speed, offset);
        println!(
            "sphere {name}: min |p-c|^2 = {:.4} m² (δ = 0.9), min h − δ₁ = {:.4} m², max Δa_d \
             {:.2} m/s² per step, filter active {:.3} s, final error {:.1e} m",
            r.min_dist_sq_m2,
            r.min_h_minus_delta1_m2,
            r.max_accel_jump_m_s2,
            r.filter_active_s,
            r.final_error_m
        );
        assert!(r.filter_active_s > 0.5, "{name}");
        assert!(
            r.min_dist_sq_m2 >= 0.9,
            "{name}: min |p − c|² = {}",
            r.min_dist_sq_m2
        );
        assert!(
            r.min_h_minus_delta1_m2 >= h_tol,
            "{name}: {}",
            r.min_h_minus_delta1_m2
        );
        assert!(
            r.final_error_m < 1e-3,
            "{name}: final error {}",
            r.final_error_m
        );
    }
    let blended = pass_sphere(cfg, 1.0, 0.3);
    let switched = pass_sphere(hard, 1.0, 0.3);
    assert!(blended.max_accel_jump_m_s2 < 1.0);
    assert!(switched.max_accel_jump_m_s2 > 20.0);
}

/// The cascade needs an attitude loop faster than the outer loop's fast pole
/// (k_p = 100, k_d = 30: s² + 30s + 100 has roots −3.8 and −26.2 rad/s). A 10 cm step, error
/// over the last 2 s of 10 s: with ω_n = 40 rad/s (the default) it is below 1e-9 m; with
/// ω_n = 20 rad/s the loop does not settle (measured 1.9–2.6 cm of sustained oscillation).
#[test]
fn hierarchical_needs_a_fast_attitude_loop() {
    let late_error = |wn: f64| {
        let cfg = HierarchicalConfig {
            attitude: AttitudeGains::from_bandwidth(&inertia(), wn, 0.9).unwrap(),
            ..HierarchicalConfig::example3(quad()).unwrap()
        };
        let c = HierarchicalController::new(cfg).unwrap();
        let p0 = Vector3::new(0.0, 0.0, -2.0);
        let target = p0 + Vector3::new(0.1, 0.0, 0.0);
        let tr = fly(
            &c,
            at_rest(p0, 0.0),
            |_| ReferenceSample::at_rest(target, 0.0),
            &[],
            10.0,
        );
        let late = tr.body[8000..].iter().map(|b| (b.p - target).norm());
        let (lo, hi) = late.fold((f64::INFINITY, 0.0f64), |(lo, hi), e| {
            (lo.min(e), hi.max(e))
        });
        println!("attitude ω_n = {wn} rad/s: late error in [{lo:.2e}, {hi:.2e}] m");
        (lo, hi)
    };
    assert!(late_error(40.0).1 < 1e-9);
    assert!(late_error(20.0).0 > 1e-2);
}

/// A NaN state gives a finite command (hover thrust, zero torque) and the flag.
#[test]
fn hierarchical_nan_state_is_flagged() {
    let c = controller();
    let mut s = at_rest(Vector3::zeros(), 0.0).state();
    s.rate_frd_rad_s.x = f64::NAN;
    let out = c.step(&s, &ReferenceSample::at_rest(Vector3::zeros(), 0.0), &[]);
    assert!(out.flags.contains(HierarchicalFlags::NON_FINITE_STATE));
    assert_eq!(out.command.thrust_n, MASS * G);
    assert_eq!(out.command.torque_frd_n_m, Vector3::zeros());
}

// ---------------------------------------------------------------------------------------------
// Mixer.

const ARM: f64 = 0.25;
const T_MAX: f64 = 8.0;
const C_M: f64 = 0.016;

fn mixer() -> Mixer<f64> {
    Mixer::quad_x(ARM, T_MAX, C_M).unwrap()
}

/// The test's own allocation: Σ of r_i × (0, 0, −T_i) and s_i c_m T_i for the PX4 X.
fn forward(t: &[f64; 4]) -> (f64, Vector3<f64>) {
    let a = ARM / 2f64.sqrt();
    let pos = [(a, a), (-a, -a), (a, -a), (-a, a)];
    let spin = [1.0, 1.0, -1.0, -1.0];
    let mut f = 0.0;
    let mut tau = Vector3::zeros();
    for i in 0..4 {
        f += t[i];
        tau += Vector3::new(pos[i].0, pos[i].1, 0.0).cross(&Vector3::new(0.0, 0.0, -t[i]));
        tau.z += spin[i] * C_M * t[i];
    }
    (f, tau)
}

proptest! {
    /// Inside the feasible set (requests made from random rotor thrusts in [0, T_max]), mix
    /// then forward allocation returns the request to 1e-12, and nothing is flagged.
    #[test]
    fn mixer_round_trip_inside_the_feasible_set(t in prop::array::uniform4(0.0..T_MAX)) {
        let m = mixer();
        let (f, tau) = forward(&t);
        let out = m.mix(f, &tau);
        prop_assert!(!out.saturated && out.flags.is_empty());
        let (fa, taua) = forward(&out.rotor_thrust_n);
        prop_assert!((fa - f).abs() < 1e-12, "thrust {} vs {}", fa, f);
        prop_assert!((taua - tau).amax() < 1e-12, "torque {:?} vs {:?}", taua, tau);
        prop_assert!((out.applied_thrust_n - f).abs() < 1e-12);
        prop_assert!((out.applied_torque_frd_n_m - tau).amax() < 1e-12);
        for i in 0..4 {
            prop_assert!((out.rotor_thrust_n[i] - t[i]).abs() < 1e-12);
            prop_assert!((out.motor_commands[i] - (t[i] / T_MAX).sqrt()).abs() < 1e-9);
        }
    }

    /// Any request: commands in [0, 1]; the applied outputs are the forward allocation of
    /// T_max u_i² of the reported commands; saturation is reported exactly when the applied
    /// outputs differ from the request; roll/pitch are exact whenever they alone fit.
    #[test]
    fn mixer_saturation_is_reported_and_consistent(
        f in -10.0..50.0f64, tx in -3.0..3.0f64, ty in -3.0..3.0f64, tz in -1.0..1.0f64,
    ) {
        let m = mixer();
        let tau = Vector3::new(tx, ty, tz);
        let out = m.mix(f, &tau);
        prop_assert!(out.motor_commands.iter().all(|u| (0.0..=1.0).contains(u)));
        let from_cmds = out.motor_commands.map(|u| T_MAX * u * u);
        let (fa, taua) = forward(&from_cmds);
        prop_assert!((fa - out.applied_thrust_n).abs() < 1e-12);
        prop_assert!((taua - out.applied_torque_frd_n_m).amax() < 1e-12);
        let met = (fa - f).abs() < 1e-9 && (taua - tau).amax() < 1e-9;
        prop_assert_eq!(met, !out.saturated, "flags {:?}", out.flags);
        // Roll/pitch alone fit at some collective iff their spread fits: then they are exact.
        let a = ARM / 2f64.sqrt();
        let rp_spread = (tx.abs() + ty.abs()) / (2.0 * a);
        if rp_spread < T_MAX - 1e-9 {
            prop_assert!((taua.x - tx).abs() < 1e-9 && (taua.y - ty).abs() < 1e-9);
        } else {
            prop_assert!(out.flags.contains(MixerFlags::ROLL_PITCH_REDUCED));
            // Direction kept.
            let k = taua.x * ty - taua.y * tx;
            prop_assert!(k.abs() < 1e-9);
        }
        // The collective is only changed when roll/pitch at the requested collective do not fit.
        if !out.flags.contains(MixerFlags::COLLECTIVE_SHIFTED)
            && !out.flags.contains(MixerFlags::ROLL_PITCH_REDUCED)
        {
            prop_assert!((fa - f).abs() < 1e-9);
        }
    }
}

/// Yaw is sacrificed before roll/pitch and collective: hover-ish thrust, a feasible roll/pitch
/// request and a yaw request far beyond authority → roll, pitch and thrust exact, yaw reduced
/// to the largest feasible value (a motor at a limit), same sign.
#[test]
fn mixer_sacrifices_yaw_first() {
    let m = mixer();
    let f = 14.7;
    let tau = Vector3::new(0.3, -0.2, 2.0);
    let out = m.mix(f, &tau);
    assert!(out.saturated);
    assert!(out.flags.contains(MixerFlags::YAW_REDUCED));
    assert!(!out.flags.contains(MixerFlags::COLLECTIVE_SHIFTED));
    assert!(!out.flags.contains(MixerFlags::ROLL_PITCH_REDUCED));
    assert!((out.applied_thrust_n - f).abs() < 1e-12);
    assert!((out.applied_torque_frd_n_m.x - 0.3).abs() < 1e-12);
    assert!((out.applied_torque_frd_n_m.y + 0.2).abs() < 1e-12);
    let yaw = out.applied_torque_frd_n_m.z;
    assert!(yaw > 0.0 && yaw < 2.0);
    assert!(out.motor_at_limit.iter().any(|x| *x));
    // Largest feasible: a little more yaw does not fit with the same f, τ_x, τ_y.
    let more = m.mix(f, &Vector3::new(0.3, -0.2, yaw * 1.001));
    assert!(more.saturated);
    println!("yaw first: requested 2.0 N·m, applied {yaw:.4} N·m");

    // Thrust near the top: roll/pitch kept by lowering the collective, yaw dropped.
    let out = m.mix(31.0, &Vector3::new(0.5, 0.0, 0.1));
    assert!(out.flags.contains(MixerFlags::COLLECTIVE_SHIFTED));
    assert!((out.applied_torque_frd_n_m.x - 0.5).abs() < 1e-12);
    assert!(out.applied_thrust_n < 31.0);
}
