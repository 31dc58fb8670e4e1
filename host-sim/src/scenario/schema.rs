//! The scenario file's schema, as serde reads it. Every table refuses unknown keys, so a typo
//! is an error that names the key and its line rather than a silently ignored setting. Which
//! keys an airframe needs is checked afterwards, in [`super::build`].

use serde::Deserialize;

/// A whole scenario file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name; the default output directory is `out/<name>/`.
    pub name: String,
    /// One line for humans.
    #[serde(default)]
    pub description: String,
    /// `point-mass`, `unicycle`, `quadrotor-hierarchical` or `quadrotor-dfl`.
    pub airframe: String,
    /// Timing of the run.
    pub run: RunSection,
    /// The reference trajectory.
    pub reference: ReferenceSection,
    /// The initial state.
    pub initial: InitialSection,
    /// The tracking law.
    pub tracking: TrackingSection,
    /// The barrier filter.
    pub barrier: BarrierSection,
    /// The obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSection>,
    /// The quadrotor's physics (quadrotor airframes).
    pub vehicle: Option<VehicleSection>,
    /// The quadrotor's guards (quadrotor airframes).
    pub guards: Option<GuardsSection>,
    /// The attitude loop (hierarchical quadrotor).
    pub attitude: Option<AttitudeSection>,
    /// The unicycle's limits.
    pub unicycle: Option<UnicycleSection>,
    /// How the run is judged.
    #[serde(default)]
    pub evaluation: EvaluationSection,
    /// The simulated obstacle sensor (SITL transports).
    #[serde(default)]
    pub sensor: SensorSection,
    /// The reference governor.
    #[serde(default)]
    pub governor: GovernorSection,
    /// The point mass's actuator limit (point mass only).
    pub point_mass: Option<PointMassSection>,
    /// The disturbance observer (quadrotor airframes).
    #[serde(default)]
    pub disturbance: DisturbanceSection,
}

/// `[disturbance]`: the observer of the acceleration the model does not know, and the bound
/// the safety budget reserves for it (docs/math.md §18.9).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSection {
    /// Its bandwidth λ \[rad/s\]; 0 turns it off. Default: 10 when the vehicle has drag, off
    /// otherwise.
    pub observer_rad_s: Option<f64>,
    /// The largest disturbance acceleration \[m/s²\] reserved in the budget (and the clamp of
    /// the estimate), or "auto" (the default): the drag at the reference's speed plus the
    /// wind's, c_d (v_ref + ‖w‖)/m.
    pub max_accel_m_s2: Option<AutoOr>,
}

/// A number, or the word "auto" (derived from the vehicle's envelope).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum AutoOr {
    /// A value.
    Value(f64),
    /// A word; only "auto" is accepted (checked when the scenario is validated, naming the
    /// key).
    Word(String),
}

/// `[governor]`: slows the reference along its path when flying it as planned would leave
/// what the filter is certified for (docs/math.md §18.3).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GovernorSection {
    /// Whether the governor runs (default true).
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Whether it limits the approach speed near obstacles to the certified one (default true).
    #[serde(default = "default_true")]
    pub approach_limit: bool,
    /// λ of its filter on the reference's clock rate \[rad/s\].
    #[serde(default = "default_governor_lambda")]
    pub lambda_rad_s: f64,
    /// Tracking error at which the reference starts to wait \[m\].
    #[serde(default = "default_slow_error")]
    pub slow_error_m: f64,
    /// Tracking error at which the reference creeps at `min_scale` \[m\].
    #[serde(default = "default_stop_error")]
    pub stop_error_m: f64,
    /// Its deceleration \[m/s²\], or "auto" (a quarter of what the envelope leaves).
    #[serde(default = "default_auto")]
    pub decel_m_s2: AutoOr,
    /// The smallest rate of the reference's clock.
    #[serde(default = "default_min_scale")]
    pub min_scale: f64,
}

impl Default for GovernorSection {
    fn default() -> Self {
        Self {
            enabled: true,
            approach_limit: true,
            lambda_rad_s: default_governor_lambda(),
            slow_error_m: default_slow_error(),
            stop_error_m: default_stop_error(),
            decel_m_s2: default_auto(),
            min_scale: default_min_scale(),
        }
    }
}

fn default_true() -> bool {
    true
}
fn default_governor_lambda() -> f64 {
    4.0
}
fn default_slow_error() -> f64 {
    1.0
}
fn default_stop_error() -> f64 {
    2.5
}
fn default_auto() -> AutoOr {
    AutoOr::Word("auto".into())
}
fn default_min_scale() -> f64 {
    0.05
}

/// `[point_mass]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointMassSection {
    /// The largest acceleration the actuators give \[m/s²\] (the plant clips to it, and it is
    /// the envelope).
    pub max_accel_m_s2: f64,
}

/// `[sensor]`: the simulator's obstacle sensor, which reports every sphere whose centre is
/// within range as OBSTACLE_DISTANCE_3D each control period (the SITL transports; the
/// reference loop knows every obstacle from the start).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSection {
    /// Range \[m\] (omit: unlimited, so the firmware knows every sphere from t = 0).
    pub range_m: Option<f64>,
}

/// `[run]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Simulated duration \[s\].
    pub duration_s: f64,
    /// Control rate \[Hz\] (one tick per control period).
    #[serde(default = "default_rate_hz")]
    pub control_rate_hz: f64,
    /// Physics integration steps per control period.
    #[serde(default = "default_substeps")]
    pub physics_substeps: u32,
    /// Rows per second in trajectory.csv.
    #[serde(default = "default_csv_rate_hz")]
    pub csv_rate_hz: f64,
}

fn default_rate_hz() -> f64 {
    1000.0
}
fn default_substeps() -> u32 {
    1
}
fn default_csv_rate_hz() -> f64 {
    100.0
}

/// `[reference]`: `kind` selects which of the other keys are needed.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSection {
    /// `ellipse`, `helix`, `line` or `hold`.
    pub kind: String,
    /// Centre (ellipse, helix), the start (line) or the held point (hold), world NED \[m\].
    pub center_ned_m: Option<[f64; 3]>,
    /// Ellipse semi-axis along north \[m\].
    pub semi_axis_north_m: Option<f64>,
    /// Ellipse semi-axis along east \[m\].
    pub semi_axis_east_m: Option<f64>,
    /// Helix radius \[m\].
    pub radius_m: Option<f64>,
    /// Angular rate along the path \[rad/s\].
    pub omega_rad_s: Option<f64>,
    /// Phase at t = 0 \[rad\].
    #[serde(default)]
    pub phase_rad: f64,
    /// Helix vertical rate, positive down \[m/s\] (negative climbs).
    pub down_rate_m_s: Option<f64>,
    /// Line: the cruise velocity, world NED \[m/s\] (the line starts at `center_ned_m`).
    pub velocity_ned_m_s: Option<[f64; 3]>,
    /// Line: the time to reach the cruise velocity from rest \[s\].
    pub ramp_s: Option<f64>,
    /// `fixed` (heading `yaw_rad`) or `tangent` (along the path, plus `yaw_rad`).
    #[serde(default = "default_yaw")]
    pub yaw: String,
    /// The fixed heading, or the offset from the tangent \[rad\].
    #[serde(default)]
    pub yaw_rad: f64,
}

fn default_yaw() -> String {
    "fixed".to_string()
}

/// `[initial]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSection {
    /// Position, world NED \[m\].
    pub pos_ned_m: [f64; 3],
    /// Velocity, world NED \[m/s\] (the unicycle uses its norm along the heading).
    #[serde(default)]
    pub vel_ned_m_s: [f64; 3],
    /// Heading \[rad\]: the yaw of the ZYX Euler angles (for the quadrotors), or the
    /// unicycle's heading.
    #[serde(default)]
    pub yaw_rad: f64,
    /// Roll of the ZYX Euler angles \[rad\] (quadrotors only; default 0): the plant starts at
    /// world_from_body = Rz(yaw) Ry(pitch) Rx(roll), world NED from body FRD.
    #[serde(default)]
    pub roll_rad: f64,
    /// Pitch of the ZYX Euler angles \[rad\] (quadrotors only; default 0).
    #[serde(default)]
    pub pitch_rad: f64,
}

/// `[tracking]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingSection {
    /// k_p of the second-order law \[1/s²\].
    pub kp: Option<f64>,
    /// k_d of the second-order law \[1/s\].
    pub kd: Option<f64>,
    /// The DFL law's four real poles λ (at −λ) \[rad/s\].
    pub poles_rad_s: Option<[f64; 4]>,
    /// The heading law's double pole \[rad/s\].
    #[serde(default = "default_yaw_lambda")]
    pub yaw_lambda_rad_s: f64,
    /// Limit on ‖u*‖ before the filter: m/s² (second order) or m/s⁴ (DFL). Omit for none.
    pub max_nominal: Option<f64>,
}

fn default_yaw_lambda() -> f64 {
    3.0
}

/// `[barrier]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarrierSection {
    /// μ of (2) / (20) (the DFL quadrotor may give `time_constant_s` instead).
    pub mu: Option<f64>,
    /// q of (20) (the DFL quadrotor only).
    pub q: Option<f64>,
    /// μ₃, the coefficient of eᵀz₃ in (19) (the DFL quadrotor only; default 0 as in (20)).
    pub mu3: Option<f64>,
    /// τ of the real-root barrier (1 + τs)³: μ₂ = 3τ, μ₃ = 3τ², μ₄ = τ³ \[s\] (the DFL
    /// quadrotor only; instead of mu, q, mu3).
    pub time_constant_s: Option<f64>,
    /// A_b of the braking-distance term \[m/s²\], or "auto" (half of what the envelope
    /// leaves); omit for the paper's barrier.
    pub braking_accel_m_s2: Option<AutoOr>,
    /// T_r of the braking-distance term \[s\], or "auto" (the attitude loop's lag for the
    /// hierarchical quadrotor, 0 otherwise).
    pub braking_reaction_s: Option<AutoOr>,
    /// Which obstacle the filter acts on: "nearest" (the paper's) or "most-constraining"
    /// (docs/math.md §18.5).
    pub active: Option<String>,
    /// α of the exponential junction \[1/s\]: above δ₁ the filter keeps ḣ ≥ −α(h − δ₁)
    /// instead of blending over `blend_band_m2` (docs/math.md §18.6); omit for the band.
    pub approach_rate_per_s: Option<f64>,
    /// Default certified clearance δ \[m²\] for the obstacles.
    pub delta_m2: Option<f64>,
    /// Default working level δ₁ \[m²\].
    pub delta1_m2: Option<f64>,
    /// Smooth-junction band b \[m²\] (0: the paper's hard switch).
    #[serde(default)]
    pub blend_band_m2: f64,
}

/// One `[[obstacles]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSection {
    /// `sphere` (a point obstacle) or `cylinder` (vertical, e.g. a fence circle).
    #[serde(default = "default_obstacle_kind")]
    pub kind: String,
    /// Centre (a point of the axis for a cylinder), world NED \[m\].
    pub center_ned_m: [f64; 3],
    /// Physical radius: inside it is a collision \[m\].
    pub radius_m: f64,
    /// δ for this obstacle \[m²\] (default: `barrier.delta_m2`).
    pub delta_m2: Option<f64>,
    /// δ₁ for this obstacle \[m²\] (default: `barrier.delta1_m2`).
    pub delta1_m2: Option<f64>,
}

fn default_obstacle_kind() -> String {
    "sphere".to_string()
}

/// `[vehicle]`: the simulated quadrotor. The controllers, the firmware's parameters and the
/// certification use `mass_kg` and the inertia as their model; the simulated plant's true mass
/// and inertia are those times `plant_mass_scale` and `plant_inertia_scale` (both 1 by
/// default: an exact model).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleSection {
    /// m \[kg\].
    pub mass_kg: f64,
    /// Principal moments (J_xx, J_yy, J_zz), body FRD \[kg·m²\].
    pub inertia_kg_m2: [f64; 3],
    /// Products (J_xy, J_xz, J_yz) \[kg·m²\].
    #[serde(default)]
    pub inertia_products_kg_m2: [f64; 3],
    /// Centre to rotor \[m\].
    pub arm_length_m: f64,
    /// k_f: rotor thrust = k_f ω² \[N/(rad/s)²\].
    pub thrust_coefficient_n_s2: f64,
    /// k_m: rotor drag torque = k_m ω² \[N·m/(rad/s)²\].
    pub drag_torque_coefficient_n_m_s2: f64,
    /// Rotor speed at motor command 1 \[rad/s\].
    pub max_rotor_speed_rad_s: f64,
    /// First-order motor lag (0: ideal motors) \[s\].
    #[serde(default)]
    pub motor_time_constant_s: f64,
    /// Linear drag coefficient \[N·s/m\].
    #[serde(default)]
    pub linear_drag_n_s_m: f64,
    /// Constant wind, world NED \[m/s\].
    #[serde(default)]
    pub wind_ned_m_s: [f64; 3],
    /// g \[m/s²\].
    #[serde(default = "default_gravity")]
    pub gravity_m_s2: f64,
    /// The plant's true mass over the model's `mass_kg` (in \[0.5, 2\]; default 1).
    #[serde(default = "default_scale")]
    pub plant_mass_scale: f64,
    /// The plant's true inertia (moments and products) over the model's (in \[0.5, 2\];
    /// default 1).
    #[serde(default = "default_scale")]
    pub plant_inertia_scale: f64,
}

fn default_gravity() -> f64 {
    9.81
}
fn default_scale() -> f64 {
    1.0
}

/// `[guards]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuardsSection {
    /// Smallest collective thrust \[N\].
    pub min_thrust_n: f64,
    /// Largest collective thrust \[N\] (default: what the four rotors can give).
    pub max_thrust_n: Option<f64>,
    /// Largest tilt of the thrust axis \[deg\].
    pub max_tilt_deg: f64,
}

/// `[attitude]`: either a bandwidth (natural frequency and damping, gains scaled by the
/// inertia) or explicit per-axis gains.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeSection {
    /// Natural frequency of each axis \[rad/s\].
    pub natural_frequency_rad_s: Option<f64>,
    /// Damping ratio of each axis.
    pub damping_ratio: Option<f64>,
    /// k_R per body axis \[N·m/rad\].
    pub k_r: Option<[f64; 3]>,
    /// k_ω per body axis \[N·m·s/rad\].
    pub k_omega: Option<[f64; 3]>,
    /// Limit on the rate the proportional action asks for \[deg/s\] (PX4's MC_ROLLRATE_MAX
    /// is 220); omit for none.
    pub max_rate_deg_s: Option<f64>,
}

/// `[unicycle]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnicycleSection {
    /// The speed the turn rate is divided by near the singularity \[m/s\].
    pub min_speed_m_s: f64,
    /// Largest forward speed \[m/s\].
    pub max_speed_m_s: f64,
    /// Largest turn rate \[rad/s\].
    pub max_turn_rate_rad_s: f64,
}

/// `[evaluation]`: how tracking is judged.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationSection {
    /// Samples count as "clear" once the filter has been idle this long (and not before this
    /// time from the start) \[s\].
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
}

impl Default for EvaluationSection {
    fn default() -> Self {
        Self {
            settle_s: default_settle_s(),
        }
    }
}

fn default_settle_s() -> f64 {
    2.0
}
