//! The 6-DoF rigid-body quadrotor with four rotors and first-order motors (the plant of the
//! paper's Examples 3 and 4), world NED, body FRD, SI units.
//!
//! State: position p and velocity v in NED, the attitude q = world_from_body (R = R(q) maps body
//! FRD vectors to NED), the body rate ω in FRD and the four rotor speeds ω_i. Dynamics:
//!
//! ```text
//! ṗ   = v
//! m v̇ = m g e₃ − T R e₃ − c_d (v − w)          T = Σ k_f ω_i², w the (constant) wind
//! q̇   = ½ q ⊗ (0, ω)
//! J ω̇ = τ − ω × J ω                            J symmetric positive definite, full 3×3
//! ω̇_i = (u_i ω_max − ω_i) / τ_m                 (τ_m = 0: ω_i = u_i ω_max, algebraic)
//! ```
//!
//! The drag is linear and isotropic: a single coefficient c_d \[N·s/m\] ≥ 0 on the air-relative
//! velocity v − w in the world frame (a crude model of rotor drag and fuselage drag; 0 turns it
//! off). It is the only way the wind acts.
//!
//! Rotors, shared with the firmware's mixer (PX4 quad-X order, d = l/√2):
//!
//! | rotor | where       | body FRD (x, y)  | spin, seen from above | s_i |
//! |-------|-------------|------------------|-----------------------|-----|
//! | 0     | front-right | (+d, +d)         | CCW                   | +1  |
//! | 1     | rear-left   | (−d, −d)         | CCW                   | +1  |
//! | 2     | front-left  | (+d, −d)         | CW                    | −1  |
//! | 3     | rear-right  | (−d, +d)         | CW                    | −1  |
//!
//! Rotor i pushes T_i = k_f ω_i² along −z_b at r_i = (x_i, y_i, 0), so its torque is
//! r_i × (0, 0, −T_i) = (−y_i T_i, x_i T_i, 0); its drag reaction about body z is s_i k_m ω_i²
//! (a CCW rotor yaws the body clockwise from above, +z in FRD). Hence right rotors faster →
//! roll left (τ_x < 0), front rotors faster → pitch up (τ_y > 0), CCW rotors faster → yaw right
//! (τ_z > 0).
//!
//! The input is the four normalised motor commands u_i ∈ \[0, 1\] (clamped, NaN read as 0), held
//! over a step. [`Quadrotor::step`] is one classical RK4 step of the whole ODE
//! ([`super::rk4`]) followed by a renormalisation of q. RK4 is stable on the motor mode for
//! dt < 2.78 τ_m and accurate for dt ≲ τ_m/5; substep ([`Quadrotor::step_n`]) when the control
//! period is longer.
//!
//! Optionally ([`Quadrotor::with_ground`], off by default) a ground plane holds the vehicle
//! after each step while the thrust does not exceed the weight ([`super::ground`]).

use nalgebra::{Matrix3, Quaternion, SVector, UnitQuaternion, Vector3};

use super::ground::{level_keeping_heading, GroundPlane};
use super::rk4::rk4_step;

/// The packed ODE state: p (3), v (3), q as (w, x, y, z) (4), ω (3), rotor speeds (4).
type Packed = SVector<f64, 17>;

/// The spin signs s_i of the drag reaction about body z: +1 for the CCW rotors 0 and 1, −1 for
/// the CW rotors 2 and 3.
pub const ROTOR_SPIN_SIGN: [f64; 4] = [1.0, 1.0, -1.0, -1.0];

pub use super::ParamError;
use super::{invalid, non_negative, positive};

/// Physical parameters of the quadrotor; see the module header for the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorParams {
    /// Mass m \[kg\], > 0.
    pub mass_kg: f64,
    /// Inertia J about the body FRD axes at the centre of mass \[kg·m²\], symmetric positive
    /// definite.
    pub inertia_frd_kg_m2: Matrix3<f64>,
    /// Distance l from the centre to each rotor hub \[m\], > 0.
    pub arm_length_m: f64,
    /// Thrust coefficient k_f, T_i = k_f ω_i² \[N/(rad/s)²\], > 0.
    pub thrust_coefficient_n_s2: f64,
    /// Drag-torque coefficient k_m, |τ_z,i| = k_m ω_i² \[N·m/(rad/s)²\], ≥ 0.
    pub drag_torque_coefficient_n_m_s2: f64,
    /// Rotor speed at full command ω_max \[rad/s\], > 0.
    pub max_rotor_speed_rad_s: f64,
    /// Motor time constant τ_m \[s\], ≥ 0 (0: ideal motors).
    pub motor_time_constant_s: f64,
    /// Isotropic linear drag coefficient c_d on the air-relative velocity \[N·s/m\], ≥ 0.
    pub linear_drag_n_s_m: f64,
    /// Constant wind, world NED \[m/s\] (acts only through the drag).
    pub wind_ned_m_s: Vector3<f64>,
    /// Gravity g along +z (down) \[m/s²\], > 0.
    pub gravity_m_s2: f64,
}

impl Default for QuadrotorParams {
    /// The example airframe: a 1.5 kg, 0.25 m-arm quad-X with J = diag(0.029, 0.031, 0.055)
    /// kg·m², k_f = 1e-5 N/(rad/s)², ω_max = 960 rad/s (9.216 N per rotor, thrust-to-weight
    /// 2.51, hover at 606.4 rad/s = 63.2 % command), k_m/k_f = 0.016 m, τ_m = 20 ms, no drag, no
    /// wind, g = 9.80665 m/s² (standard gravity, PX4's `CONSTANTS_ONE_G`).
    fn default() -> Self {
        Self {
            mass_kg: 1.5,
            inertia_frd_kg_m2: Matrix3::from_diagonal(&Vector3::new(0.029, 0.031, 0.055)),
            arm_length_m: 0.25,
            thrust_coefficient_n_s2: 1e-5,
            drag_torque_coefficient_n_m_s2: 1.6e-7,
            max_rotor_speed_rad_s: 960.0,
            motor_time_constant_s: 0.02,
            linear_drag_n_s_m: 0.0,
            wind_ned_m_s: Vector3::zeros(),
            gravity_m_s2: 9.80665,
        }
    }
}

impl QuadrotorParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("mass_kg", self.mass_kg)?;
        let j = &self.inertia_frd_kg_m2;
        if j.iter().any(|x| !x.is_finite()) {
            return Err(invalid("inertia_frd_kg_m2", "must be finite"));
        }
        if (j - j.transpose()).abs().max() > 1e-9 * j.abs().max() {
            return Err(invalid("inertia_frd_kg_m2", "must be symmetric"));
        }
        if j.abs().max() == 0.0 || j.cholesky().is_none() {
            return Err(invalid("inertia_frd_kg_m2", "must be positive definite"));
        }
        positive("arm_length_m", self.arm_length_m)?;
        positive("thrust_coefficient_n_s2", self.thrust_coefficient_n_s2)?;
        non_negative(
            "drag_torque_coefficient_n_m_s2",
            self.drag_torque_coefficient_n_m_s2,
        )?;
        positive("max_rotor_speed_rad_s", self.max_rotor_speed_rad_s)?;
        non_negative("motor_time_constant_s", self.motor_time_constant_s)?;
        non_negative("linear_drag_n_s_m", self.linear_drag_n_s_m)?;
        if self.wind_ned_m_s.iter().any(|x| !x.is_finite()) {
            return Err(invalid("wind_ned_m_s", "must be finite"));
        }
        positive("gravity_m_s2", self.gravity_m_s2)?;
        Ok(())
    }

    /// The thrust of one rotor at full speed, k_f ω_max² \[N\].
    pub fn max_rotor_thrust_n(&self) -> f64 {
        self.thrust_coefficient_n_s2 * self.max_rotor_speed_rad_s * self.max_rotor_speed_rad_s
    }

    /// The yaw-moment-to-thrust ratio k_m/k_f \[m\] (|τ_z,i| = (k_m/k_f) T_i).
    pub fn yaw_moment_ratio_m(&self) -> f64 {
        self.drag_torque_coefficient_n_m_s2 / self.thrust_coefficient_n_s2
    }

    /// The rotor speed at which four equal rotors carry the weight, √(m g / (4 k_f)) \[rad/s\]
    /// (may exceed ω_max on an airframe that cannot hover).
    pub fn hover_rotor_speed_rad_s(&self) -> f64 {
        (self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coefficient_n_s2)).sqrt()
    }

    /// The normalised command that holds a rotor at hover speed, ω_hover/ω_max.
    pub fn hover_command(&self) -> f64 {
        self.hover_rotor_speed_rad_s() / self.max_rotor_speed_rad_s
    }

    /// Total thrust at full speed over weight, 4 k_f ω_max² / (m g).
    pub fn thrust_to_weight(&self) -> f64 {
        4.0 * self.max_rotor_thrust_n() / (self.mass_kg * self.gravity_m_s2)
    }

    /// The rotor hubs r_i in body FRD \[m\], PX4 quad-X order (module header).
    pub fn rotor_positions_frd_m(&self) -> [Vector3<f64>; 4] {
        let d = self.arm_length_m * core::f64::consts::FRAC_1_SQRT_2;
        [
            Vector3::new(d, d, 0.0),
            Vector3::new(-d, -d, 0.0),
            Vector3::new(d, -d, 0.0),
            Vector3::new(-d, d, 0.0),
        ]
    }
}

/// The quadrotor's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorState {
    /// Position of the centre of mass, world NED \[m\].
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, world NED \[m/s\].
    pub vel_ned_m_s: Vector3<f64>,
    /// Attitude world_from_body: maps body FRD vectors to NED.
    pub world_from_body: UnitQuaternion<f64>,
    /// Body rate ω, FRD \[rad/s\].
    pub rate_frd_rad_s: Vector3<f64>,
    /// Rotor speeds ω_i ≥ 0 in PX4 quad-X order \[rad/s\].
    pub rotor_speed_rad_s: [f64; 4],
}

impl QuadrotorState {
    /// At rest at `pos_ned_m`, level, nose north, rotors stopped.
    pub fn at_rest(pos_ned_m: Vector3<f64>) -> Self {
        Self {
            pos_ned_m,
            vel_ned_m_s: Vector3::zeros(),
            world_from_body: UnitQuaternion::identity(),
            rate_frd_rad_s: Vector3::zeros(),
            rotor_speed_rad_s: [0.0; 4],
        }
    }

    fn pack(&self) -> Packed {
        let q = self.world_from_body.quaternion();
        let r = &self.rotor_speed_rad_s;
        let (p, v, w) = (&self.pos_ned_m, &self.vel_ned_m_s, &self.rate_frd_rad_s);
        Packed::from_column_slice(&[
            p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.i, q.j, q.k, w.x, w.y, w.z, r[0], r[1], r[2], r[3],
        ])
    }

    /// The packed vector back to a state, with q renormalised.
    fn unpack(x: &Packed) -> Self {
        Self {
            pos_ned_m: x.fixed_rows::<3>(0).into_owned(),
            vel_ned_m_s: x.fixed_rows::<3>(3).into_owned(),
            world_from_body: UnitQuaternion::new_normalize(packed_quaternion(x)),
            rate_frd_rad_s: x.fixed_rows::<3>(10).into_owned(),
            rotor_speed_rad_s: [x[13], x[14], x[15], x[16]],
        }
    }
}

fn packed_quaternion(x: &Packed) -> Quaternion<f64> {
    Quaternion::new(x[6], x[7], x[8], x[9])
}

/// The time derivative of a [`QuadrotorState`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadrotorDerivative {
    /// ṗ = v, world NED \[m/s\].
    pub pos_dot_ned_m_s: Vector3<f64>,
    /// v̇, world NED \[m/s²\].
    pub vel_dot_ned_m_s2: Vector3<f64>,
    /// q̇ = ½ q ⊗ (0, ω), (w, x, y, z) \[1/s\].
    pub quat_dot: Quaternion<f64>,
    /// ω̇, body FRD \[rad/s²\].
    pub rate_dot_frd_rad_s2: Vector3<f64>,
    /// ω̇_i \[rad/s²\] (0 with ideal motors, whose speed is algebraic).
    pub rotor_accel_rad_s2: [f64; 4],
}

/// Collective thrust and body torque of the rotors (the forward allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyWrench {
    /// Total thrust T = Σ k_f ω_i² along −z_b \[N\].
    pub thrust_n: f64,
    /// Torque about the centre of mass, body FRD \[N·m\].
    pub torque_frd_n_m: Vector3<f64>,
}

/// The quadrotor plant: validated parameters, the cached J⁻¹ and the ground, if any.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quadrotor {
    params: QuadrotorParams,
    inertia_inv_frd: Matrix3<f64>,
    ground: Option<GroundPlane>,
}

impl Default for Quadrotor {
    /// The example airframe ([`QuadrotorParams::default`]).
    fn default() -> Self {
        Self::new(QuadrotorParams::default()).expect("the default airframe is valid")
    }
}

impl Quadrotor {
    /// A plant for `params`, validated ([`QuadrotorParams::validate`]).
    pub fn new(params: QuadrotorParams) -> Result<Self, ParamError> {
        params.validate()?;
        let inertia_inv_frd = params
            .inertia_frd_kg_m2
            .try_inverse()
            .ok_or(invalid("inertia_frd_kg_m2", "must be invertible"))?;
        Ok(Self {
            params,
            inertia_inv_frd,
            ground: None,
        })
    }

    /// The same plant standing on `ground` ([`super::ground`]): held by it after each step
    /// while the thrust does not exceed the weight.
    pub fn with_ground(mut self, ground: GroundPlane) -> Self {
        self.ground = Some(ground);
        self
    }

    /// The ground plane, if the plant has one.
    pub fn ground(&self) -> Option<&GroundPlane> {
        self.ground.as_ref()
    }

    /// Whether the ground holds `state` with the rotors at `rotor_speed_rad_s`: on it, not
    /// rising, and the net vertical force pressing it down ([`super::ground`]).
    pub fn on_ground(&self, state: &QuadrotorState, rotor_speed_rad_s: &[f64; 4]) -> bool {
        let Some(g) = &self.ground else {
            return false;
        };
        let z = state.pos_ned_m.z;
        if !g.touches(z) {
            return false;
        }
        let rot = state.world_from_body.to_rotation_matrix();
        let thrust = self.wrench(rotor_speed_rad_s).thrust_n;
        let a = self.acceleration(&state.vel_ned_m_s, rot.matrix(), thrust);
        g.holds(z, state.vel_ned_m_s.z, a.z)
    }

    /// The ground's answer to a free-flight step that ended in `state` (module header of
    /// [`super::ground`]).
    fn touch_ground(&self, mut state: QuadrotorState) -> QuadrotorState {
        let Some(g) = &self.ground else {
            return state;
        };
        if !g.touches(state.pos_ned_m.z) {
            return state;
        }
        state.pos_ned_m.z = g.z_ned_m;
        let level = level_keeping_heading(&state.world_from_body);
        let thrust = self.wrench(&state.rotor_speed_rad_s).thrust_n;
        let a = self.acceleration(
            &Vector3::zeros(),
            level.to_rotation_matrix().matrix(),
            thrust,
        );
        if a.z >= 0.0 {
            state.vel_ned_m_s = Vector3::zeros();
            state.rate_frd_rad_s = Vector3::zeros();
            state.world_from_body = level;
        } else {
            state.vel_ned_m_s.z = state.vel_ned_m_s.z.min(0.0);
        }
        state
    }

    /// The parameters.
    pub fn params(&self) -> &QuadrotorParams {
        &self.params
    }

    /// True when τ_m = 0: rotor speeds follow the commands instantly.
    pub fn ideal_motors(&self) -> bool {
        self.params.motor_time_constant_s == 0.0
    }

    /// Hovering at `pos_ned_m`: at rest, level, heading `heading_rad` (from north towards east),
    /// all rotors at [`QuadrotorParams::hover_rotor_speed_rad_s`].
    pub fn hover_state(&self, pos_ned_m: Vector3<f64>, heading_rad: f64) -> QuadrotorState {
        QuadrotorState {
            world_from_body: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading_rad),
            rotor_speed_rad_s: [self.params.hover_rotor_speed_rad_s(); 4],
            ..QuadrotorState::at_rest(pos_ned_m)
        }
    }

    /// The rotor speeds the motors settle at, u_i ω_max \[rad/s\], with u_i clamped to \[0, 1\] and
    /// NaN read as 0.
    pub fn rotor_targets_rad_s(&self, motor_commands: &[f64; 4]) -> [f64; 4] {
        motor_commands.map(|u| {
            let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
            u * self.params.max_rotor_speed_rad_s
        })
    }

    /// Thrust and body torque from rotor speeds (module header).
    pub fn wrench(&self, rotor_speed_rad_s: &[f64; 4]) -> BodyWrench {
        let p = &self.params;
        let r = p.rotor_positions_frd_m();
        let mut thrust_n = 0.0;
        let mut torque = Vector3::zeros();
        for i in 0..4 {
            let w2 = rotor_speed_rad_s[i] * rotor_speed_rad_s[i];
            let t = p.thrust_coefficient_n_s2 * w2;
            thrust_n += t;
            torque += Vector3::new(
                -r[i].y * t,
                r[i].x * t,
                ROTOR_SPIN_SIGN[i] * p.drag_torque_coefficient_n_m_s2 * w2,
            );
        }
        BodyWrench {
            thrust_n,
            torque_frd_n_m: torque,
        }
    }

    /// v̇ in world NED from (v, R, T) \[m/s²\].
    fn acceleration(&self, vel: &Vector3<f64>, rot: &Matrix3<f64>, thrust_n: f64) -> Vector3<f64> {
        let p = &self.params;
        let inv_m = 1.0 / p.mass_kg;
        Vector3::new(0.0, 0.0, p.gravity_m_s2)
            - rot.column(2) * (thrust_n * inv_m)
            - (vel - p.wind_ned_m_s) * (p.linear_drag_n_s_m * inv_m)
    }

    /// The right-hand side at (v, q, ω) with the rotor speeds that make the force and torque
    /// (`rotor_speed`) and the motor targets. q need not be unit (RK4's stages drift off it): R
    /// is taken from q/|q|, q̇ from q itself.
    fn rates(
        &self,
        vel: &Vector3<f64>,
        q: &Quaternion<f64>,
        rate: &Vector3<f64>,
        rotor_speed: &[f64; 4],
        targets: &[f64; 4],
    ) -> QuadrotorDerivative {
        let rot = UnitQuaternion::new_normalize(*q).to_rotation_matrix();
        let wrench = self.wrench(rotor_speed);
        let j = &self.params.inertia_frd_kg_m2;
        let rate_dot = self.inertia_inv_frd * (wrench.torque_frd_n_m - rate.cross(&(j * rate)));
        let rotor_accel = if self.ideal_motors() {
            [0.0; 4]
        } else {
            let inv_tau = 1.0 / self.params.motor_time_constant_s;
            core::array::from_fn(|i| (targets[i] - rotor_speed[i]) * inv_tau)
        };
        QuadrotorDerivative {
            pos_dot_ned_m_s: *vel,
            vel_dot_ned_m_s2: self.acceleration(vel, rot.matrix(), wrench.thrust_n),
            quat_dot: q * Quaternion::from_imag(*rate) * 0.5,
            rate_dot_frd_rad_s2: rate_dot,
            rotor_accel_rad_s2: rotor_accel,
        }
    }

    /// ẋ at `state` with `motor_commands` applied. With ideal motors the force and torque come
    /// from the commanded speeds (the state's rotor speeds are ignored), as they would an
    /// instant into the step.
    pub fn derivative(
        &self,
        state: &QuadrotorState,
        motor_commands: &[f64; 4],
    ) -> QuadrotorDerivative {
        let targets = self.rotor_targets_rad_s(motor_commands);
        let speeds = if self.ideal_motors() {
            targets
        } else {
            state.rotor_speed_rad_s
        };
        let mut d = self.rates(
            &state.vel_ned_m_s,
            state.world_from_body.quaternion(),
            &state.rate_frd_rad_s,
            &speeds,
            &targets,
        );
        if self.on_ground(state, &speeds) {
            d.pos_dot_ned_m_s = Vector3::zeros();
            d.vel_dot_ned_m_s2 = Vector3::zeros();
            d.quat_dot = Quaternion::new(0.0, 0.0, 0.0, 0.0);
            d.rate_dot_frd_rad_s2 = Vector3::zeros();
        }
        d
    }

    fn packed_rates(&self, x: &Packed, targets: &[f64; 4]) -> Packed {
        let v = x.fixed_rows::<3>(3).into_owned();
        let w = x.fixed_rows::<3>(10).into_owned();
        let speeds = [x[13], x[14], x[15], x[16]];
        let d = self.rates(&v, &packed_quaternion(x), &w, &speeds, targets);
        let (pd, vd, qd, wd, rd) = (
            &d.pos_dot_ned_m_s,
            &d.vel_dot_ned_m_s2,
            &d.quat_dot,
            &d.rate_dot_frd_rad_s2,
            &d.rotor_accel_rad_s2,
        );
        Packed::from_column_slice(&[
            pd.x, pd.y, pd.z, vd.x, vd.y, vd.z, qd.w, qd.i, qd.j, qd.k, wd.x, wd.y, wd.z, rd[0],
            rd[1], rd[2], rd[3],
        ])
    }

    /// The state after `dt_s` seconds with `motor_commands` held: one RK4 step of the full ODE,
    /// then q renormalised (and, with a ground, the ground's answer). With ideal motors the
    /// rotor speeds jump to the targets at the start of the step.
    pub fn step(
        &self,
        state: &QuadrotorState,
        motor_commands: &[f64; 4],
        dt_s: f64,
    ) -> QuadrotorState {
        let targets = self.rotor_targets_rad_s(motor_commands);
        let mut x = state.pack();
        if self.ideal_motors() {
            x.fixed_rows_mut::<4>(13).copy_from_slice(&targets);
        }
        let x = rk4_step(|x: &Packed| self.packed_rates(x, &targets), &x, dt_s);
        self.touch_ground(QuadrotorState::unpack(&x))
    }

    /// `substeps` ≥ 1 RK4 steps of `dt_s / substeps` with `motor_commands` held over all of
    /// `dt_s` (0 is read as 1).
    pub fn step_n(
        &self,
        state: &QuadrotorState,
        motor_commands: &[f64; 4],
        dt_s: f64,
        substeps: usize,
    ) -> QuadrotorState {
        let n = substeps.max(1);
        let h = dt_s / n as f64;
        (0..n).fold(*state, |s, _| self.step(&s, motor_commands, h))
    }

    /// The state's acceleration v̇, world NED \[m/s²\], from its rotor speeds (with ideal motors,
    /// those the last step set); 0 while the ground holds it.
    pub fn acceleration_ned_m_s2(&self, state: &QuadrotorState) -> Vector3<f64> {
        if self.on_ground(state, &state.rotor_speed_rad_s) {
            return Vector3::zeros();
        }
        let rot = state.world_from_body.to_rotation_matrix();
        let thrust = self.wrench(&state.rotor_speed_rad_s).thrust_n;
        self.acceleration(&state.vel_ned_m_s, rot.matrix(), thrust)
    }

    /// The true chain (p, v, v̇, v̈) of the state with `motor_commands` applied —
    /// position, velocity, acceleration and jerk in world NED — for judging the barrier on
    /// the plant's truth. The jerk differentiates v̇ = g e₃ − (T/m) r₃ − (c_d/m)(v − w):
    /// j = −(Ṫ/m) r₃ − (T/m) R(ω × e₃) − (c_d/m) v̇, with T = Σ k_f ω_i² and
    /// Ṫ = Σ 2 k_f ω_i ω̇_i from the motors' rates (0 for ideal motors, whose speed jumps).
    pub fn true_chain(
        &self,
        state: &QuadrotorState,
        motor_commands: &[f64; 4],
    ) -> [Vector3<f64>; 4] {
        let d = self.derivative(state, motor_commands);
        let speeds = if self.ideal_motors() {
            self.rotor_targets_rad_s(motor_commands)
        } else {
            state.rotor_speed_rad_s
        };
        if self.on_ground(state, &speeds) {
            return [
                state.pos_ned_m,
                state.vel_ned_m_s,
                Vector3::zeros(),
                Vector3::zeros(),
            ];
        }
        let p = &self.params;
        let thrust = self.wrench(&speeds).thrust_n;
        let thrust_rate: f64 = (0..4)
            .map(|i| 2.0 * p.thrust_coefficient_n_s2 * speeds[i] * d.rotor_accel_rad_s2[i])
            .sum();
        let rot = state.world_from_body.to_rotation_matrix();
        let r3 = rot.matrix().column(2).into_owned();
        let r3_dot = rot * state.rate_frd_rad_s.cross(&Vector3::z());
        let inv_m = 1.0 / p.mass_kg;
        let jerk = -r3 * (thrust_rate * inv_m)
            - r3_dot * (thrust * inv_m)
            - d.vel_dot_ned_m_s2 * (p.linear_drag_n_s_m * inv_m);
        [state.pos_ned_m, state.vel_ned_m_s, d.vel_dot_ned_m_s2, jerk]
    }

    /// What an ideal accelerometer at the centre of mass reads, v̇ − g e₃, in world NED
    /// \[m/s²\] (−g e₃ at hover and resting on the ground, 0 in free fall).
    pub fn specific_force_ned_m_s2(&self, state: &QuadrotorState) -> Vector3<f64> {
        self.acceleration_ned_m_s2(state) - Vector3::new(0.0, 0.0, self.params.gravity_m_s2)
    }

    /// The specific force in body FRD, Rᵀ (v̇ − g e₃) \[m/s²\].
    pub fn specific_force_frd_m_s2(&self, state: &QuadrotorState) -> Vector3<f64> {
        state
            .world_from_body
            .inverse_transform_vector(&self.specific_force_ned_m_s2(state))
    }

    /// Angular momentum about the centre of mass in world NED, L = R J ω \[kg·m²/s\]; constant
    /// when no torque acts.
    pub fn angular_momentum_ned_kg_m2_s(&self, state: &QuadrotorState) -> Vector3<f64> {
        state
            .world_from_body
            .transform_vector(&(self.params.inertia_frd_kg_m2 * state.rate_frd_rad_s))
    }

    /// Rotational kinetic energy ½ ωᵀ J ω \[J\].
    pub fn rotational_energy_j(&self, state: &QuadrotorState) -> f64 {
        let w = &state.rate_frd_rad_s;
        0.5 * w.dot(&(self.params.inertia_frd_kg_m2 * w))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1e-3;

    fn run(
        plant: &Quadrotor,
        mut s: QuadrotorState,
        u: &[f64; 4],
        steps: usize,
        dt: f64,
    ) -> QuadrotorState {
        for _ in 0..steps {
            s = plant.step(&s, u, dt);
        }
        s
    }

    fn with(f: impl FnOnce(&mut QuadrotorParams)) -> Quadrotor {
        let mut p = QuadrotorParams::default();
        f(&mut p);
        Quadrotor::new(p).unwrap()
    }

    fn grounded(f: impl FnOnce(&mut QuadrotorParams)) -> Quadrotor {
        with(f).with_ground(GroundPlane::HOME)
    }

    #[test]
    fn on_the_ground_with_the_motors_off_it_stays_put() {
        let plant = grounded(|_| {});
        let start = QuadrotorState::at_rest(Vector3::zeros());
        let s = run(&plant, start, &[0.0; 4], 3000, DT);
        assert_eq!(s.pos_ned_m, Vector3::zeros());
        assert_eq!(s.vel_ned_m_s, Vector3::zeros());
        assert_eq!(s.rate_frd_rad_s, Vector3::zeros());
        // The accelerometer reads the normal force, as at hover.
        let f = plant.specific_force_frd_m_s2(&s);
        assert!((f - Vector3::new(0.0, 0.0, -9.80665)).norm() < 1e-12, "{f}");
        assert_eq!(plant.acceleration_ned_m_s2(&s), Vector3::zeros());
        assert_eq!(plant.true_chain(&s, &[0.0; 4])[2], Vector3::zeros());
    }

    #[test]
    fn without_a_ground_it_falls_through_the_origin() {
        let plant = Quadrotor::default();
        assert!(plant.ground().is_none());
        let s = run(
            &plant,
            QuadrotorState::at_rest(Vector3::zeros()),
            &[0.0; 4],
            1000,
            DT,
        );
        assert!((s.pos_ned_m.z - 0.5 * 9.80665).abs() < 1e-9);
    }

    #[test]
    fn at_hover_thrust_it_stays_on_the_ground() {
        for tau in [0.02, 0.0] {
            let plant = grounded(|p| p.motor_time_constant_s = tau);
            let u = [plant.params().hover_command(); 4];
            // From stopped rotors (they spool up to hover) and from rotors already at hover.
            for start in [
                QuadrotorState::at_rest(Vector3::zeros()),
                plant.hover_state(Vector3::zeros(), 0.4),
            ] {
                let s = run(&plant, start, &u, 5000, DT);
                assert!(s.pos_ned_m.norm() < 1e-9, "τ_m = {tau}: {}", s.pos_ned_m);
                assert!(
                    s.vel_ned_m_s.norm() < 1e-9,
                    "τ_m = {tau}: {}",
                    s.vel_ned_m_s
                );
            }
        }
    }

    #[test]
    fn above_hover_thrust_it_lifts_off_and_climbs() {
        let plant = grounded(|_| {});
        let u = [1.1 * plant.params().hover_command(); 4];
        let s = run(
            &plant,
            QuadrotorState::at_rest(Vector3::zeros()),
            &u,
            2000,
            DT,
        );
        // (1.21 − 1) g ≈ 2.06 m/s² up, less the motors' spool-up: well over a metre in 2 s.
        assert!(s.pos_ned_m.z < -1.0, "{}", s.pos_ned_m);
        assert!(s.vel_ned_m_s.z < -1.0, "{}", s.vel_ned_m_s);
        assert!(s.pos_ned_m.xy().norm() < 1e-12);
    }

    #[test]
    fn dropped_from_a_metre_it_lands_and_stops() {
        let plant = grounded(|_| {});
        let mut start = QuadrotorState::at_rest(Vector3::new(2.0, -1.0, -1.0));
        // Drifting east, tilted and turning: it lands level with its heading, and sticks.
        start.vel_ned_m_s = Vector3::new(0.0, 0.5, 0.0);
        start.world_from_body = UnitQuaternion::from_euler_angles(0.1, 0.05, 0.7);
        start.rate_frd_rad_s = Vector3::new(0.0, 0.0, 0.2);
        let mut s = start;
        let mut landed_at = None;
        for k in 1..=2000 {
            s = plant.step(&s, &[0.0; 4], DT);
            if landed_at.is_none() && s.pos_ned_m.z >= 0.0 {
                landed_at = Some(k as f64 * DT);
            }
        }
        // Free fall from 1 m: √(2/g) = 0.4516 s.
        let t = landed_at.expect("it lands");
        assert!(
            (t - (2.0 / 9.80665f64).sqrt()).abs() < 2e-3,
            "landed at {t} s"
        );
        assert_eq!(s.pos_ned_m.z, 0.0);
        assert_eq!(s.vel_ned_m_s, Vector3::zeros());
        assert_eq!(s.rate_frd_rad_s, Vector3::zeros());
        let (roll, pitch, _) = s.world_from_body.euler_angles();
        assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12);
        // It slid no further than it drifted in the air (0.5 m/s for 0.45 s).
        let east = s.pos_ned_m.y - start.pos_ned_m.y;
        assert!((east - 0.5 * t).abs() < 2e-3, "{east}");
        let later = run(&plant, s, &[0.0; 4], 1000, DT);
        assert_eq!(later.pos_ned_m, s.pos_ned_m);
    }

    #[test]
    fn default_airframe_numbers() {
        let p = QuadrotorParams::default();
        assert!(p.validate().is_ok());
        assert!((p.max_rotor_thrust_n() - 9.216).abs() < 1e-12);
        assert!((p.yaw_moment_ratio_m() - 0.016).abs() < 1e-15);
        let hover = p.hover_rotor_speed_rad_s();
        // 4 k_f ω_h² = m g.
        assert!((4.0 * p.thrust_coefficient_n_s2 * hover * hover - 1.5 * 9.80665).abs() < 1e-12);
        assert!((hover - 606.4234).abs() < 1e-3, "{hover}");
        assert!((p.hover_command() - 0.63169).abs() < 1e-5);
        assert!((p.thrust_to_weight() - 2.506).abs() < 1e-3);
    }

    #[test]
    fn validation_names_the_field() {
        let field = |f: fn(&mut QuadrotorParams)| {
            let mut p = QuadrotorParams::default();
            f(&mut p);
            p.validate().unwrap_err().field
        };
        assert_eq!(field(|p| p.mass_kg = 0.0), "mass_kg");
        assert_eq!(field(|p| p.mass_kg = f64::NAN), "mass_kg");
        assert_eq!(
            field(|p| p.inertia_frd_kg_m2[(0, 1)] = 0.001),
            "inertia_frd_kg_m2"
        );
        assert_eq!(
            field(|p| p.inertia_frd_kg_m2[(2, 2)] = -0.055),
            "inertia_frd_kg_m2"
        );
        assert_eq!(
            field(|p| p.inertia_frd_kg_m2 = Matrix3::zeros()),
            "inertia_frd_kg_m2"
        );
        assert_eq!(field(|p| p.arm_length_m = -0.1), "arm_length_m");
        assert_eq!(
            field(|p| p.thrust_coefficient_n_s2 = 0.0),
            "thrust_coefficient_n_s2"
        );
        assert_eq!(
            field(|p| p.drag_torque_coefficient_n_m_s2 = -1e-9),
            "drag_torque_coefficient_n_m_s2"
        );
        assert_eq!(
            field(|p| p.max_rotor_speed_rad_s = f64::INFINITY),
            "max_rotor_speed_rad_s"
        );
        assert_eq!(
            field(|p| p.motor_time_constant_s = -0.01),
            "motor_time_constant_s"
        );
        assert_eq!(field(|p| p.linear_drag_n_s_m = -0.1), "linear_drag_n_s_m");
        assert_eq!(field(|p| p.wind_ned_m_s.x = f64::NAN), "wind_ned_m_s");
        assert_eq!(field(|p| p.gravity_m_s2 = 0.0), "gravity_m_s2");
        // Zero drag torque and ideal motors are allowed.
        let p = QuadrotorParams {
            drag_torque_coefficient_n_m_s2: 0.0,
            motor_time_constant_s: 0.0,
            ..Default::default()
        };
        assert!(Quadrotor::new(p).is_ok());
        let e = field(|p| p.mass_kg = -1.0);
        assert_eq!(
            ParamError {
                field: e,
                reason: "must be positive and finite"
            }
            .to_string(),
            "mass_kg: must be positive and finite"
        );
    }

    #[test]
    fn allocation_is_px4_quad_x() {
        let plant = Quadrotor::default();
        let p = plant.params();
        let (kf, km) = (p.thrust_coefficient_n_s2, p.drag_torque_coefficient_n_m_s2);
        let d = 0.25 / 2f64.sqrt();
        let w = 500.0;
        let t = kf * w * w;
        // Rotor i alone: torque r_i × (0, 0, −T) computed by nalgebra, and the stated signs.
        let expected = [
            Vector3::new(-d * t, d * t, km * w * w),
            Vector3::new(d * t, -d * t, km * w * w),
            Vector3::new(d * t, d * t, -km * w * w),
            Vector3::new(-d * t, -d * t, -km * w * w),
        ];
        for i in 0..4 {
            let mut speeds = [0.0; 4];
            speeds[i] = w;
            let wr = plant.wrench(&speeds);
            assert!((wr.thrust_n - t).abs() < 1e-12);
            let r = p.rotor_positions_frd_m()[i];
            let mut cross = r.cross(&Vector3::new(0.0, 0.0, -t));
            cross.z = ROTOR_SPIN_SIGN[i] * km * w * w;
            assert!((wr.torque_frd_n_m - cross).norm() < 1e-12, "rotor {i}");
            assert!(
                (wr.torque_frd_n_m - expected[i]).norm() < 1e-12,
                "rotor {i}"
            );
        }
        // Equal speeds: no torque at all.
        let wr = plant.wrench(&[w; 4]);
        assert!(wr.torque_frd_n_m.norm() < 1e-15);
        assert!((wr.thrust_n - 4.0 * t).abs() < 1e-12);
    }

    #[test]
    fn commands_are_clamped_and_nan_is_zero() {
        let plant = Quadrotor::default();
        let t = plant.rotor_targets_rad_s(&[f64::NAN, -1.0, 2.0, 0.5]);
        assert_eq!(t, [0.0, 0.0, 960.0, 480.0]);
        let t = plant.rotor_targets_rad_s(&[f64::INFINITY, f64::NEG_INFINITY, 0.0, 1.0]);
        assert_eq!(t, [960.0, 0.0, 0.0, 960.0]);
    }

    #[test]
    fn hover_is_an_equilibrium() {
        // 4 k_f ω_h² equals m g up to rounding, the four torques cancel exactly (equal speeds)
        // and the command u_h ω_max reproduces ω_h to an ulp, so the residual acceleration is a
        // few ulp of g (≈ 1e-15 m/s²) and the drift over 10 s is ≲ ½·1e-15·100 ≈ 1e-13 m.
        for tau in [0.02, 0.0] {
            let plant = with(|p| p.motor_time_constant_s = tau);
            let start = plant.hover_state(Vector3::new(1.0, -2.0, -10.0), 0.3);
            let u = [plant.params().hover_command(); 4];
            let s = run(&plant, start, &u, 10_000, DT);
            let drift = (s.pos_ned_m - start.pos_ned_m).norm();
            assert!(drift < 1e-9, "τ_m = {tau}: drift {drift:e} m");
            assert!(s.vel_ned_m_s.norm() < 1e-10);
            assert!(s.rate_frd_rad_s.norm() < 1e-12);
            assert!(s.world_from_body.angle_to(&start.world_from_body) < 1e-12);
            let f = plant.specific_force_frd_m_s2(&s);
            assert!((f - Vector3::new(0.0, 0.0, -9.80665)).norm() < 1e-9, "{f}");
        }
    }

    #[test]
    fn free_fall_is_a_parabola() {
        // Motors off, no drag: p(t) = p₀ + v₀t + ½ g e₃ t², a quadratic that RK4 integrates
        // exactly; the body may tumble meanwhile without affecting it.
        let plant = Quadrotor::default();
        let mut start = QuadrotorState::at_rest(Vector3::new(3.0, 4.0, -50.0));
        start.vel_ned_m_s = Vector3::new(1.0, -2.0, -5.0);
        start.rate_frd_rad_s = Vector3::new(0.4, -1.0, 2.0);
        start.world_from_body = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let t = 3.0;
        let s = run(&plant, start, &[0.0; 4], 3000, DT);
        let g = Vector3::new(0.0, 0.0, 9.80665);
        let p = start.pos_ned_m + start.vel_ned_m_s * t + g * (0.5 * t * t);
        let err = (s.pos_ned_m - p).norm();
        assert!(err < 1e-9, "err {err:e}");
        assert!((s.vel_ned_m_s - (start.vel_ned_m_s + g * t)).norm() < 1e-9);
        assert!(plant.specific_force_ned_m_s2(&s).norm() < 1e-12);
    }

    #[test]
    fn linear_drag_reaches_terminal_velocity() {
        // m v̇ = m g − c_d v from rest: v(t) = v_T (1 − e^{−t c_d/m}), v_T = m g/c_d = 29.42 m/s,
        // time constant 3 s.
        let plant = with(|p| p.linear_drag_n_s_m = 0.5);
        let v_t = 1.5 * 9.80665 / 0.5;
        let mut s = QuadrotorState::at_rest(Vector3::zeros());
        let mut max_err = 0.0f64;
        for k in 1..=40_000 {
            s = plant.step(&s, &[0.0; 4], DT);
            let exact = v_t * (1.0 - (-(k as f64) * DT / 3.0).exp());
            max_err = max_err.max((s.vel_ned_m_s.z - exact).abs());
        }
        assert!(max_err < 1e-9, "max error {max_err:e}");
        // After 40 s (13.3 time constants) within 29.42·e^{−13.3} ≈ 4.7e-5 m/s.
        assert!((s.vel_ned_m_s.z - v_t).abs() < 1e-4);
        assert!(s.vel_ned_m_s.z < v_t);
        assert!(s.vel_ned_m_s.xy().norm() < 1e-12);
    }

    #[test]
    fn wind_with_drag_carries_the_vehicle() {
        // Hovering (thrust = weight, level) in a 5 m/s wind with c_d = 0.3 N·s/m: the horizontal
        // velocity follows v = w (1 − e^{−t c_d/m}) (time constant 5 s), the height holds.
        let wind = Vector3::new(4.0, -3.0, 0.0);
        let plant = with(|p| {
            p.linear_drag_n_s_m = 0.3;
            p.wind_ned_m_s = wind;
            p.motor_time_constant_s = 0.0;
        });
        let start = plant.hover_state(Vector3::new(0.0, 0.0, -5.0), 0.0);
        let u = [plant.params().hover_command(); 4];
        let mut s = start;
        let mut max_err = 0.0f64;
        for k in 1..=60_000 {
            s = plant.step(&s, &u, DT);
            let exact = wind * (1.0 - (-(k as f64) * DT / 5.0).exp());
            max_err = max_err.max((s.vel_ned_m_s - exact).norm());
        }
        assert!(max_err < 1e-9, "max error {max_err:e}");
        assert!((s.vel_ned_m_s - wind).norm() < 1e-4);
        let moved = s.pos_ned_m - start.pos_ned_m;
        // Along the wind: 60 s minus the 5 s lag = 55 s of wind, 275 m.
        assert!((moved.xy().norm() - 5.0 * 55.0).abs() < 1e-3, "{moved}");
        assert!(moved.xy().perp(&wind.xy()).abs() < 1e-9);
        assert!(moved.z.abs() < 1e-9);
    }

    #[test]
    fn torque_free_rotation_conserves_momentum_and_energy() {
        // Motors off: no torque, gravity acts on the translation only. Non-principal J and
        // tumbling ω: Euler's equations are non-trivial, ω moves in the body.
        //
        // Tolerance: RK4's local error per step is ≲ (Ω h)⁵/120 relative, with Ω ≲ 4 rad/s the
        // fastest rate in these motions and h = 1 ms: 8.5e-15; over 10⁴ steps ≲ 8.5e-11, plus
        // ~1e-13 of rounding. The renormalisation of q changes R by O(h⁵) only. So 1e-10. (The
        // bound is loose: the measured drift is 4e-14..7e-13, and ×16 at h = 2 ms: fourth order.)
        let mut j = Matrix3::new(
            0.029, 0.002, -0.001, //
            0.002, 0.031, 0.0015, //
            -0.001, 0.0015, 0.055,
        );
        j = (j + j.transpose()) * 0.5;
        let plant = with(|p| p.inertia_frd_kg_m2 = j);
        // Deterministic "random" rates from a small LCG, |ω_k| ≤ 3 rad/s.
        let mut seed: u64 = 0x2545_f491_4f6c_dd1d;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 6.0 - 3.0
        };
        for case in 0..3 {
            let mut start = QuadrotorState::at_rest(Vector3::zeros());
            start.rate_frd_rad_s = Vector3::new(rnd(), rnd(), rnd());
            start.world_from_body = UnitQuaternion::from_euler_angles(rnd(), rnd(), rnd());
            let l0 = plant.angular_momentum_ned_kg_m2_s(&start);
            let e0 = plant.rotational_energy_j(&start);
            let mut s = start;
            let (mut l_err, mut e_err, mut swing) = (0.0f64, 0.0f64, 0.0f64);
            for _ in 0..10_000 {
                s = plant.step(&s, &[0.0; 4], DT);
                let l = plant.angular_momentum_ned_kg_m2_s(&s);
                l_err = l_err.max((l - l0).norm() / l0.norm());
                e_err = e_err.max((plant.rotational_energy_j(&s) - e0).abs() / e0);
                swing = swing.max(s.rate_frd_rad_s.angle(&start.rate_frd_rad_s));
            }
            assert!(l_err < 1e-10, "case {case}: |ΔL|/|L| = {l_err:e}");
            assert!(e_err < 1e-10, "case {case}: |ΔE|/E = {e_err:e}");
            // The body rate does wander (so conservation is not trivially true).
            assert!(swing > 0.1, "case {case}: body rate swing {swing} rad");
        }
    }

    #[test]
    fn body_rate_is_integrated_in_the_body_frame() {
        // Yawed 90° (nose east), spinning about the body x axis (a principal axis, so ω stays):
        // q(t) = q₀ ⊗ exp(ω t/2), a roll about the nose, not about world north.
        let plant = Quadrotor::default();
        let mut start = QuadrotorState::at_rest(Vector3::zeros());
        start.world_from_body =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::FRAC_PI_2);
        start.rate_frd_rad_s = Vector3::new(1.0, 0.0, 0.0);
        let s = run(&plant, start, &[0.0; 4], 1000, DT);
        let expected =
            start.world_from_body * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1.0);
        let err = s.world_from_body.angle_to(&expected);
        assert!(err < 1e-12, "err {err:e} rad");
        // The nose still points east.
        let nose = s.world_from_body.transform_vector(&Vector3::x());
        assert!((nose - Vector3::y()).norm() < 1e-12);
    }

    /// Body rate after `steps` ms from hover (level, at rest, rotors at hover speed) with the
    /// four commands held: with motor lag the rotors spool from hover speed to the targets.
    fn rate_after(plant: &Quadrotor, u: [f64; 4], steps: usize) -> Vector3<f64> {
        let start = plant.hover_state(Vector3::zeros(), 0.0);
        run(plant, start, &u, steps, DT).rate_frd_rad_s
    }

    #[test]
    fn ccw_rotors_faster_yaw_right() {
        // Ideal motors, diagonal J, only ω_z ≠ 0 so ω × Jω = 0: ω_z(t) = τ_z t/J_zz exactly.
        let plant = with(|p| p.motor_time_constant_s = 0.0);
        let (hi, lo) = (0.7, 0.6);
        let w = rate_after(&plant, [hi, hi, lo, lo], 200);
        let (wh, wl) = (hi * 960.0, lo * 960.0);
        let tau_z = 2.0 * 1.6e-7 * (wh * wh - wl * wl);
        let expected = tau_z * 0.2 / 0.055;
        assert!(w.z > 0.0);
        assert!(
            (w.z - expected).abs() < 1e-12 * expected,
            "{} vs {expected}",
            w.z
        );
        assert!(w.xy().norm() < 1e-15);
        // Same sign with motor lag, a little less (the rotors take ~τ_m to spool apart).
        let w = rate_after(&Quadrotor::default(), [hi, hi, lo, lo], 200);
        assert!(w.z > 0.8 * expected && w.z < expected, "{w}");
        assert!(w.xy().norm() < 1e-12, "{w}");
    }

    #[test]
    fn front_rotors_faster_pitch_up() {
        // Front pair = rotors 0 and 2 (one CCW, one CW: their yaw torques cancel).
        let w = rate_after(&Quadrotor::default(), [0.7, 0.6, 0.7, 0.6], 200);
        assert!(w.y > 0.0, "{w}");
        assert!(w.x.abs() < 1e-12 && w.z.abs() < 1e-12, "{w}");
    }

    #[test]
    fn right_rotors_faster_roll_left() {
        // Right pair = rotors 0 and 3.
        let w = rate_after(&Quadrotor::default(), [0.7, 0.6, 0.6, 0.7], 200);
        assert!(w.x < 0.0, "{w}");
        assert!(w.y.abs() < 1e-12 && w.z.abs() < 1e-12, "{w}");
    }

    #[test]
    fn tilt_directs_the_thrust() {
        // At hover thrust, nose up 10° → accelerates south (backwards); right wing down 10° →
        // east (to the right).
        let plant = Quadrotor::default();
        let hover = plant.hover_state(Vector3::zeros(), 0.0);
        let t_over_m = 9.80665;
        let a = 10f64.to_radians();
        let pitched = QuadrotorState {
            world_from_body: UnitQuaternion::from_euler_angles(0.0, a, 0.0),
            ..hover
        };
        let acc = plant.acceleration_ned_m_s2(&pitched);
        assert!((acc.x + t_over_m * a.sin()).abs() < 1e-12, "{acc}");
        let rolled = QuadrotorState {
            world_from_body: UnitQuaternion::from_euler_angles(a, 0.0, 0.0),
            ..hover
        };
        let acc = plant.acceleration_ned_m_s2(&rolled);
        assert!((acc.y - t_over_m * a.sin()).abs() < 1e-12, "{acc}");
        assert!((acc.z - 9.80665 * (1.0 - a.cos())).abs() < 1e-12, "{acc}");
        // The accelerometer reads −T/m along body z whatever the tilt.
        let f = plant.specific_force_frd_m_s2(&rolled);
        assert!(
            (f - Vector3::new(0.0, 0.0, -t_over_m)).norm() < 1e-12,
            "{f}"
        );
    }

    #[test]
    fn motor_lag_is_first_order() {
        // From stopped, u = 0.5: ω(t) = 480 (1 − e^{−t/τ_m}); at t = τ_m, 1 − e⁻¹ of the way.
        // RK4 at h = τ_m/20: ≈ (1/20)⁵/120 ≈ 2.6e-9 relative per step, ≲ 5e-8 over 20 steps
        // (measured 3.2e-8).
        let plant = Quadrotor::default();
        let s = run(
            &plant,
            QuadrotorState::at_rest(Vector3::zeros()),
            &[0.5; 4],
            20,
            DT,
        );
        let expected = 480.0 * (1.0 - (-1.0f64).exp());
        for w in s.rotor_speed_rad_s {
            assert!((w - expected).abs() < 1e-6 * expected, "{w} vs {expected}");
        }
        // A long step settles at the target.
        let s = run(&plant, s, &[0.5; 4], 500, DT);
        assert!(s.rotor_speed_rad_s.iter().all(|w| (w - 480.0).abs() < 1e-6));
    }

    #[test]
    fn ideal_motors_follow_the_command_instantly() {
        // τ_m = 0: after one step the rotors are at u ω_max and the thrust acted over all of it:
        // level, v_z = (g − T/m) dt exactly (constant acceleration).
        let plant = with(|p| p.motor_time_constant_s = 0.0);
        let u = [0.9; 4];
        let s = plant.step(&QuadrotorState::at_rest(Vector3::zeros()), &u, 0.01);
        assert_eq!(s.rotor_speed_rad_s, [0.9 * 960.0; 4]);
        let t = 4.0 * 1e-5 * (0.9f64 * 960.0).powi(2);
        let vz = (9.80665 - t / 1.5) * 0.01;
        assert!(
            (s.vel_ned_m_s.z - vz).abs() < 1e-15,
            "{} vs {vz}",
            s.vel_ned_m_s.z
        );
        let d = plant.derivative(&QuadrotorState::at_rest(Vector3::zeros()), &u);
        assert_eq!(d.rotor_accel_rad_s2, [0.0; 4]);
        assert!((d.vel_dot_ned_m_s2.z - (9.80665 - t / 1.5)).abs() < 1e-12);
    }

    #[test]
    fn substeps_agree_with_small_steps() {
        let plant = Quadrotor::default();
        let start = plant.hover_state(Vector3::zeros(), 0.0);
        let u = [0.7, 0.6, 0.65, 0.62];
        let a = plant.step_n(&start, &u, 0.01, 10);
        let b = run(&plant, start, &u, 10, 1e-3);
        assert!((a.pos_ned_m - b.pos_ned_m).norm() < 1e-12);
        assert!((a.rate_frd_rad_s - b.rate_frd_rad_s).norm() < 1e-12);
    }
}
