//! The differential-drive (unicycle) robot of the paper's Example 2, in the horizontal plane of
//! world NED.
//!
//! State: north n and east e \[m\] and the heading ψ \[rad\], from north towards east (clockwise
//! seen from above, as yaw is in NED). Input: forward speed v \[m/s\] and turn rate ω \[rad/s\]
//! (ω > 0 turns right), held over the step:
//!
//! ```text
//! ṅ = v cos ψ,   ė = v sin ψ,   ψ̇ = ω
//! ```
//!
//! The step is classical RK4 ([`super::rk4`]); with v, ω held the exact path is a circle arc of
//! radius v/ω, which RK4 follows to O((ω dt)⁴) over a lap. The heading is wrapped to \[−π, π)
//! after each step. The controller's dynamic extension (speed as a state, acceleration as its
//! input, for the DFL) lives in the controller; this plant takes the speed itself.
//!
//! Optional limits ([`UnicycleParams`]) clamp |v| and |ω| (symmetric: reversing is allowed);
//! [`Unicycle::limit`] says which were hit. [`WheelGeometry`] converts wheel speeds to (v, ω).

use core::f64::consts::{PI, TAU};

use nalgebra::Vector3;

use super::rk4::rk4_step;

use super::positive;
pub use super::ParamError;

/// Pose of the robot in the horizontal plane of world NED.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnicycleState {
    /// North \[m\].
    pub north_m: f64,
    /// East \[m\].
    pub east_m: f64,
    /// Heading ψ from north towards east \[rad\], in \[−π, π) after a step.
    pub heading_rad: f64,
}

impl UnicycleState {
    /// At (`north_m`, `east_m`) heading `heading_rad`.
    pub fn new(north_m: f64, east_m: f64, heading_rad: f64) -> Self {
        Self {
            north_m,
            east_m,
            heading_rad,
        }
    }

    /// The position in world NED, on the ground plane z = 0 \[m\].
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        Vector3::new(self.north_m, self.east_m, 0.0)
    }

    fn to_array(self) -> [f64; 3] {
        [self.north_m, self.east_m, self.heading_rad]
    }
}

/// The inputs, held over a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UnicycleInput {
    /// Forward speed v along the heading \[m/s\] (negative: reversing).
    pub speed_m_s: f64,
    /// Turn rate ω = ψ̇ \[rad/s\] (positive: turning right, towards east from north).
    pub turn_rate_rad_s: f64,
}

/// Which inputs [`Unicycle::limit`] changed (clamped, or NaN replaced by 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Saturation {
    /// The speed was clamped or was NaN.
    pub speed: bool,
    /// The turn rate was clamped or was NaN.
    pub turn_rate: bool,
}

impl Saturation {
    /// Either input was changed.
    pub fn any(&self) -> bool {
        self.speed || self.turn_rate
    }
}

/// Optional input limits; `None` is unlimited.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UnicycleParams {
    /// |v| ≤ max_speed_m_s \[m/s\], > 0.
    pub max_speed_m_s: Option<f64>,
    /// |ω| ≤ max_turn_rate_rad_s \[rad/s\], > 0.
    pub max_turn_rate_rad_s: Option<f64>,
}

impl UnicycleParams {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ParamError> {
        if let Some(v) = self.max_speed_m_s {
            positive("max_speed_m_s", v)?;
        }
        if let Some(w) = self.max_turn_rate_rad_s {
            positive("max_turn_rate_rad_s", w)?;
        }
        Ok(())
    }
}

/// Wheel radius and track of a differential drive, to map wheel speeds to (v, ω).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelGeometry {
    /// Wheel radius r \[m\], > 0.
    pub wheel_radius_m: f64,
    /// Distance b between the wheels' contact points \[m\], > 0.
    pub track_width_m: f64,
}

impl WheelGeometry {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("wheel_radius_m", self.wheel_radius_m)?;
        positive("track_width_m", self.track_width_m)
    }

    /// v = r (ω_L + ω_R)/2, ω = r (ω_L − ω_R)/b: the left wheel faster turns right (ψ grows).
    /// Wheel speeds \[rad/s\], positive rolling forward.
    pub fn input_from_wheel_speeds(&self, left_rad_s: f64, right_rad_s: f64) -> UnicycleInput {
        let r = self.wheel_radius_m;
        UnicycleInput {
            speed_m_s: 0.5 * r * (left_rad_s + right_rad_s),
            turn_rate_rad_s: r * (left_rad_s - right_rad_s) / self.track_width_m,
        }
    }

    /// The inverse: (ω_L, ω_R) = ((v + ω b/2)/r, (v − ω b/2)/r) \[rad/s\].
    pub fn wheel_speeds_rad_s(&self, input: &UnicycleInput) -> (f64, f64) {
        let half = 0.5 * input.turn_rate_rad_s * self.track_width_m;
        (
            (input.speed_m_s + half) / self.wheel_radius_m,
            (input.speed_m_s - half) / self.wheel_radius_m,
        )
    }
}

/// Wraps an angle to \[−π, π), leaving one already there untouched (no rounding).
fn wrap_pi(a: f64) -> f64 {
    if (-PI..PI).contains(&a) {
        a
    } else {
        (a + PI).rem_euclid(TAU) - PI
    }
}

/// Clamps to ±`max` (NaN → 0); reports whether it changed the value.
fn clamp_symmetric(x: f64, max: Option<f64>) -> (f64, bool) {
    if x.is_nan() {
        return (0.0, true);
    }
    match max {
        Some(m) if x.abs() > m => (m.copysign(x), true),
        _ => (x, false),
    }
}

/// The unicycle plant with its (validated) limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Unicycle {
    params: UnicycleParams,
}

impl Unicycle {
    /// A plant with `params`, validated.
    pub fn new(params: UnicycleParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self { params })
    }

    /// The limits.
    pub fn params(&self) -> &UnicycleParams {
        &self.params
    }

    /// The input the plant applies: each component clamped to its limit, NaN read as 0.
    pub fn limit(&self, input: &UnicycleInput) -> (UnicycleInput, Saturation) {
        let (speed_m_s, speed) = clamp_symmetric(input.speed_m_s, self.params.max_speed_m_s);
        let (turn_rate_rad_s, turn_rate) =
            clamp_symmetric(input.turn_rate_rad_s, self.params.max_turn_rate_rad_s);
        (
            UnicycleInput {
                speed_m_s,
                turn_rate_rad_s,
            },
            Saturation { speed, turn_rate },
        )
    }

    /// (ṅ, ė, ψ̇) \[m/s, m/s, rad/s\] at `state` for `input` as given (not limited).
    pub fn derivative(&self, state: &UnicycleState, input: &UnicycleInput) -> [f64; 3] {
        rates(&state.to_array(), input)
    }

    /// The state after `dt_s` seconds with the limited `input` held (one RK4 step).
    pub fn step(&self, state: &UnicycleState, input: &UnicycleInput, dt_s: f64) -> UnicycleState {
        self.step_reporting(state, input, dt_s).0
    }

    /// [`Unicycle::step`], also reporting which inputs the limits changed.
    pub fn step_reporting(
        &self,
        state: &UnicycleState,
        input: &UnicycleInput,
        dt_s: f64,
    ) -> (UnicycleState, Saturation) {
        let (input, saturation) = self.limit(input);
        let [n, e, psi] = rk4_step(|x: &[f64; 3]| rates(x, &input), &state.to_array(), dt_s);
        (UnicycleState::new(n, e, wrap_pi(psi)), saturation)
    }
}

fn rates(x: &[f64; 3], input: &UnicycleInput) -> [f64; 3] {
    let (s, c) = x[2].sin_cos();
    [
        input.speed_m_s * c,
        input.speed_m_s * s,
        input.turn_rate_rad_s,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line_along_the_heading() {
        // ω = 0: ψ constant, the step is exact (the solution is linear in t).
        let plant = Unicycle::default();
        let psi = 0.6f64;
        let start = UnicycleState::new(1.0, -2.0, psi);
        let u = UnicycleInput {
            speed_m_s: 1.5,
            turn_rate_rad_s: 0.0,
        };
        let mut s = start;
        for _ in 0..1000 {
            s = plant.step(&s, &u, 0.01);
        }
        // 10 s at 1.5 m/s = 15 m along (cos ψ, sin ψ).
        assert!((s.north_m - (1.0 + 15.0 * psi.cos())).abs() < 1e-11);
        assert!((s.east_m - (-2.0 + 15.0 * psi.sin())).abs() < 1e-11);
        assert_eq!(s.heading_rad, psi);
        // Heading north, straight ahead is +north; heading east (π/2), +east.
        let d = plant.derivative(&UnicycleState::new(0.0, 0.0, PI / 2.0), &u);
        assert!(d[0].abs() < 1e-15 && (d[1] - 1.5).abs() < 1e-15);
    }

    #[test]
    fn constant_turn_closes_a_circle() {
        // v = 2 m/s, ω = 0.5 rad/s: radius 4 m, period 4π s. Heading north and turning right
        // (ω > 0), the centre is 4 m east of the start. RK4 at ω dt = 2π/2000: closure error
        // ≈ R·2π·(ω dt)⁴/120 ≈ 2e-10 m.
        let plant = Unicycle::default();
        let (v, w) = (2.0, 0.5);
        let u = UnicycleInput {
            speed_m_s: v,
            turn_rate_rad_s: w,
        };
        let n = 2000;
        let dt = TAU / w / n as f64;
        let start = UnicycleState::new(10.0, 20.0, 0.0);
        let centre = (10.0, 20.0 + v / w);
        let mut s = start;
        let mut max_radius_err = 0.0f64;
        for k in 0..n {
            s = plant.step(&s, &u, dt);
            let r = (s.north_m - centre.0).hypot(s.east_m - centre.1);
            max_radius_err = max_radius_err.max((r - v / w).abs());
            if k == n / 4 - 1 {
                // A quarter lap (clockwise from above) later: the circle's northmost point, 4 m
                // north and 4 m east of the start, heading east.
                assert!((s.north_m - 14.0).abs() < 1e-9 && (s.east_m - 24.0).abs() < 1e-9);
                assert!((s.heading_rad - PI / 2.0).abs() < 1e-12);
            }
        }
        let closure = (s.north_m - start.north_m).hypot(s.east_m - start.east_m);
        assert!(closure < 1e-9, "closure {closure:e} m");
        assert!(max_radius_err < 1e-9, "radius error {max_radius_err:e} m");
        assert!(wrap_pi(s.heading_rad - start.heading_rad).abs() < 1e-12);
    }

    #[test]
    fn limits_clamp_and_report() {
        let plant = Unicycle::new(UnicycleParams {
            max_speed_m_s: Some(1.0),
            max_turn_rate_rad_s: Some(0.5),
        })
        .unwrap();
        let (u, sat) = plant.limit(&UnicycleInput {
            speed_m_s: -3.0,
            turn_rate_rad_s: 0.2,
        });
        assert_eq!((u.speed_m_s, u.turn_rate_rad_s), (-1.0, 0.2));
        assert_eq!(
            sat,
            Saturation {
                speed: true,
                turn_rate: false
            }
        );
        let (u, sat) = plant.limit(&UnicycleInput {
            speed_m_s: f64::NAN,
            turn_rate_rad_s: 2.0,
        });
        assert_eq!((u.speed_m_s, u.turn_rate_rad_s), (0.0, 0.5));
        assert!(sat.speed && sat.turn_rate);
        // The step uses the limited input: 1 s at −3 m/s asked, −1 m/s applied.
        let (s, sat) = plant.step_reporting(
            &UnicycleState::new(0.0, 0.0, 0.0),
            &UnicycleInput {
                speed_m_s: -3.0,
                turn_rate_rad_s: 0.0,
            },
            1.0,
        );
        assert!((s.north_m + 1.0).abs() < 1e-15 && sat.any());
        // Unlimited: nothing is clamped.
        let (_, sat) = Unicycle::default().limit(&UnicycleInput {
            speed_m_s: 1e6,
            turn_rate_rad_s: -1e6,
        });
        assert!(!sat.any());
        // Validation names the field.
        let e = Unicycle::new(UnicycleParams {
            max_speed_m_s: None,
            max_turn_rate_rad_s: Some(0.0),
        })
        .unwrap_err();
        assert_eq!(e.field, "max_turn_rate_rad_s");
    }

    #[test]
    fn wheel_speeds_round_trip() {
        let g = WheelGeometry {
            wheel_radius_m: 0.05,
            track_width_m: 0.3,
        };
        assert!(g.validate().is_ok());
        // Left faster → turning right (ψ̇ > 0).
        let u = g.input_from_wheel_speeds(12.0, 8.0);
        assert!((u.speed_m_s - 0.5).abs() < 1e-15);
        assert!((u.turn_rate_rad_s - 0.05 * 4.0 / 0.3).abs() < 1e-15);
        let (l, r) = g.wheel_speeds_rad_s(&u);
        assert!((l - 12.0).abs() < 1e-12 && (r - 8.0).abs() < 1e-12);
        let bad = WheelGeometry {
            track_width_m: -1.0,
            ..g
        };
        assert_eq!(bad.validate().unwrap_err().field, "track_width_m");
    }

    #[test]
    fn heading_wraps() {
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert_eq!(wrap_pi(PI), -PI);
        assert!((wrap_pi(-0.1) + 0.1).abs() < 1e-15);
    }
}
