//! The flight controller the firmware runs each tick, built from the parameter table: the
//! on-board reference (ellipse, helix, line or hold), the airframe's controller from the core —
//! Example 1's PD + filter (9), Example 2's unicycle DFL + (9), Example 3's hierarchical
//! quadrotor (outer (9) → thrust vector → geometric attitude loop), Example 4's DFL quadrotor
//! (4th-order tracking + barrier (20)) — and for quadrotors the X mixer. The safety plan of the
//! core ([`cbfly_core::barrier::plan`]) gives the filter's options (braking term, active rule,
//! junction) and the governor from the vehicle's envelope; [`Flight::certify`] certifies the
//! filter and sets the governor's approach limit, or refuses. Everything is f32,
//! as on a Cortex-M4F, and nothing here allocates.
//!
//! What the actuator channels mean (HIL_ACTUATOR_CONTROLS `controls`):
//! - quadrotors: motors 0..3 in PX4's quad-X order, normalised 0..1 (thrust ∝ command²);
//! - point mass: channels 0..2 are the commanded acceleration, NED \[m/s²\];
//! - unicycle: channel 0 is the forward speed \[m/s\], channel 1 the turn rate \[rad/s\].

use cbfly_core::barrier::plan::{
    self, GovernorRequest, Plan, PlanError, PlanRequest, Refusal, Setting,
};
use cbfly_core::barrier::{
    validate_theorem1, AccelEnvelope, ActiveRule, BarrierFilter, BarrierGains, CertLimit,
    Certificate, FilterDiagnostics, Obstacle,
};
use cbfly_core::control::attitude::AttitudeGains;
use cbfly_core::control::dfl::{DflController, DflFlags, DflLimits, ThrustCompensator};
use cbfly_core::control::disturbance::DisturbanceObserver;
use cbfly_core::control::hierarchical::{
    HierarchicalConfig, HierarchicalController, HierarchicalFlags,
};
use cbfly_core::control::mixer::Mixer;
use cbfly_core::control::point_mass::PointMassController;
use cbfly_core::control::unicycle::{
    SpeedCompensator, UnicycleController, UnicycleFlags, UnicycleLimits, UnicyclePose,
};
use cbfly_core::error::ParamError;
use cbfly_core::probe::{NoProbe, Stage, StageProbe};
use cbfly_core::reference::ellipse::Ellipse;
use cbfly_core::reference::governor::{steer, Governor, GovernorConfig, GovernorOutput};
use cbfly_core::reference::helix::Helix;
use cbfly_core::reference::hold::Hold;
use cbfly_core::reference::line::Line;
use cbfly_core::reference::yaw::YawMode;
use cbfly_core::reference::{Reference, ReferenceSample};
use cbfly_core::tracking::{ChainTracking, YawTracking};
use cbfly_core::vehicle::{heading_rad, QuadParams, RigidBodyState};
use cbfly_link::diag::TickDiagnostics;
use nalgebra::{Matrix3, Vector3};

use crate::params::{Id, Params};

/// Why the flight controller could not be built, or its filter not certified: the parameter
/// and the reason.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfigError {
    /// The parameter at fault.
    pub param: &'static str,
    /// What is wrong with it.
    pub kind: ConfigErrorKind,
}

/// What is wrong with a [`ConfigError`]'s parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigErrorKind {
    /// The core refused a value.
    Param(ParamError),
    /// The certification refused (docs/math.md §18).
    Refusal(Refusal),
    /// The safety plan refused.
    Plan(PlanError),
    /// A reason of the runtime's own.
    Reason(&'static str),
}

impl ConfigError {
    pub(crate) fn param(param: &'static str, error: ParamError) -> Self {
        Self {
            param,
            kind: ConfigErrorKind::Param(error),
        }
    }
    pub(crate) fn reason(param: &'static str, reason: &'static str) -> Self {
        Self {
            param,
            kind: ConfigErrorKind::Reason(reason),
        }
    }

    /// True when the certification or the safety plan refused (the configuration is
    /// otherwise buildable).
    pub fn is_certification(&self) -> bool {
        matches!(
            self.kind,
            ConfigErrorKind::Refusal(_)
                | ConfigErrorKind::Plan(PlanError::EnvelopeUsedByReference { .. })
                | ConfigErrorKind::Plan(PlanError::EnvelopeUsedByDisturbance { .. })
        )
    }
}

impl core::fmt::Display for ConfigError {
    /// Short enough for a STATUSTEXT after a few words of context.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let p = self.param;
        match self.kind {
            ConfigErrorKind::Refusal(Refusal::TooFast {
                reference_speed_m_s,
                certified_m_s,
                ..
            }) => write!(
                f,
                "{p} {reference_speed_m_s:.1} m/s > certified {certified_m_s:.2}"
            ),
            ConfigErrorKind::Refusal(Refusal::GustTooFast {
                gust_speed_m_s,
                certified_m_s,
            }) => write!(
                f,
                "{p} gust {gust_speed_m_s:.2} m/s > certified {certified_m_s:.2}"
            ),
            ConfigErrorKind::Refusal(Refusal::NothingCertified { limit }) => {
                write!(f, "{p} none certified: {}", limit.short())
            }
            ConfigErrorKind::Plan(PlanError::EnvelopeUsedByReference {
                reference_accel_m_s2,
                radius_m_s2,
                ..
            }) => write!(
                f,
                "{p} needs {reference_accel_m_s2:.1} of {radius_m_s2:.1} m/s2"
            ),
            ConfigErrorKind::Plan(PlanError::EnvelopeUsedByDisturbance {
                disturbance_m_s2,
                reference_accel_m_s2,
                radius_m_s2,
                ..
            }) => write!(
                f,
                "{p} {disturbance_m_s2:.1}+{reference_accel_m_s2:.1} of {radius_m_s2:.1} m/s2"
            ),
            ConfigErrorKind::Plan(PlanError::AutoNeedsEnvelope { .. }) => {
                write!(f, "{p} auto needs an envelope")
            }
            ConfigErrorKind::Plan(PlanError::Param(e)) | ConfigErrorKind::Param(e) => {
                write!(f, "{p} {e}")
            }
            ConfigErrorKind::Reason(r) => write!(f, "{p} {r}"),
        }
    }
}

/// The airframes (`CBF_AIRFRAME`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Airframe {
    /// 0: double integrator (Example 1).
    PointMass,
    /// 1: unicycle (Example 2).
    Unicycle,
    /// 2: quadrotor, hierarchical (Example 3).
    QuadHierarchical,
    /// 3: quadrotor, DFL (Example 4).
    QuadDfl,
}

impl Airframe {
    /// From `CBF_AIRFRAME`.
    pub fn from_param(v: f32) -> Option<Self> {
        match v as i32 {
            0 => Some(Self::PointMass),
            1 => Some(Self::Unicycle),
            2 => Some(Self::QuadHierarchical),
            3 => Some(Self::QuadDfl),
            _ => None,
        }
    }

    /// Whether it is a quadrotor.
    pub fn is_quadrotor(self) -> bool {
        matches!(self, Self::QuadHierarchical | Self::QuadDfl)
    }
}

/// The on-board reference.
#[derive(Debug, Clone, Copy)]
pub enum OnboardReference {
    /// A point held.
    Hold(Hold<f32>),
    /// An ellipse.
    Ellipse(Ellipse<f32>),
    /// A helix.
    Helix(Helix<f32>),
    /// A straight line.
    Line(Line<f32>),
}

impl Reference<f32> for OnboardReference {
    fn sample(&self, t_s: f32) -> ReferenceSample<f32> {
        match self {
            Self::Hold(r) => r.sample(t_s),
            Self::Ellipse(r) => r.sample(t_s),
            Self::Helix(r) => r.sample(t_s),
            Self::Line(r) => r.sample(t_s),
        }
    }
}

/// What the safety plan and the certification need to know of a reference: its largest
/// speed and acceleration, and the parameter that sets them (for messages).
pub trait ReferenceBounds {
    /// The largest speed along it \[m/s\].
    fn max_speed_m_s(&self) -> f32;
    /// The largest acceleration along it \[m/s²\].
    fn max_accel_m_s2(&self) -> f32;
    /// The parameter that sets its speed.
    fn speed_param(&self) -> &'static str;
    /// Whether a speed above the certified one is refused (true), or the caller caps its
    /// speed at the certified one instead (false: the guided modes).
    fn refused_when_too_fast(&self) -> bool {
        true
    }
}

/// The bounds of the guided modes' reference (docs/interop.md §4): the guidance limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidedBounds {
    /// The largest speed \[m/s\].
    pub max_speed_m_s: f32,
    /// The largest acceleration \[m/s²\].
    pub max_accel_m_s2: f32,
}

impl ReferenceBounds for GuidedBounds {
    fn max_speed_m_s(&self) -> f32 {
        self.max_speed_m_s
    }
    fn max_accel_m_s2(&self) -> f32 {
        self.max_accel_m_s2
    }
    fn speed_param(&self) -> &'static str {
        "MPC_XY_VEL_MAX"
    }
    fn refused_when_too_fast(&self) -> bool {
        false
    }
}

impl ReferenceBounds for OnboardReference {
    fn max_speed_m_s(&self) -> f32 {
        OnboardReference::max_speed_m_s(self)
    }
    fn max_accel_m_s2(&self) -> f32 {
        OnboardReference::max_accel_m_s2(self)
    }
    fn speed_param(&self) -> &'static str {
        OnboardReference::speed_param(self)
    }
}

impl OnboardReference {
    /// The largest speed along it \[m/s\].
    pub fn max_speed_m_s(&self) -> f32 {
        match self {
            Self::Hold(_) => 0.0,
            Self::Ellipse(r) => r.max_speed_m_s(),
            Self::Helix(r) => r.max_speed_m_s(),
            Self::Line(r) => r.max_speed_m_s(),
        }
    }

    /// The largest acceleration along it \[m/s²\].
    pub fn max_accel_m_s2(&self) -> f32 {
        match self {
            Self::Hold(_) => 0.0,
            Self::Ellipse(r) => r.max_accel_m_s2(),
            Self::Helix(r) => r.max_accel_m_s2(),
            Self::Line(r) => r.max_accel_m_s2(),
        }
    }

    /// The parameter that sets its speed (for messages).
    pub fn speed_param(&self) -> &'static str {
        match self {
            Self::Line(_) => "REF_VN",
            _ => "REF_OMEGA",
        }
    }
}

/// The on-board reference from `REF_*`.
pub fn onboard_reference(p: &Params) -> Result<OnboardReference, ConfigError> {
    let yaw = if p.get(Id::REF_YAW_MODE) as i32 == 1 {
        YawMode::Tangent {
            offset_rad: p.get(Id::REF_YAW),
        }
    } else {
        YawMode::Fixed(p.get(Id::REF_YAW))
    };
    let c = Vector3::new(p.get(Id::REF_N), p.get(Id::REF_E), p.get(Id::REF_D));
    let err = |e: ParamError| {
        let param = match e.field() {
            "a_m" | "radius_m" => "REF_AX_N",
            "b_m" => "REF_AX_E",
            "omega_rad_s" => "REF_OMEGA",
            "phase_rad" => "REF_PHASE",
            "down_rate_m_s" => "REF_VD",
            "velocity_ned_m_s" => "REF_VN",
            "ramp_s" => "REF_RAMP",
            "yaw" | "yaw_rad" => "REF_YAW",
            _ => "REF_N",
        };
        ConfigError::param(param, e)
    };
    Ok(match p.get(Id::REF_KIND) as i32 {
        0 => OnboardReference::Hold(Hold::new(c, p.get(Id::REF_YAW)).map_err(err)?),
        1 => OnboardReference::Ellipse(
            Ellipse::new(
                c,
                p.get(Id::REF_AX_N),
                p.get(Id::REF_AX_E),
                p.get(Id::REF_OMEGA),
                p.get(Id::REF_PHASE),
                yaw,
            )
            .map_err(err)?,
        ),
        3 => OnboardReference::Line(
            Line::new(
                c,
                Vector3::new(p.get(Id::REF_VN), p.get(Id::REF_VE), p.get(Id::REF_VD)),
                p.get(Id::REF_RAMP),
                yaw,
            )
            .map_err(err)?,
        ),
        _ => OnboardReference::Helix(
            Helix::new(
                c,
                p.get(Id::REF_AX_N),
                p.get(Id::REF_OMEGA),
                p.get(Id::REF_PHASE),
                p.get(Id::REF_VD),
                yaw,
            )
            .map_err(err)?,
        ),
    })
}

/// The vehicle state the controller reads (from ODOMETRY).
pub type BodyState = RigidBodyState<f32>;

#[allow(clippy::large_enum_variant)]
enum Law {
    PointMass(PointMassController<f32>),
    Unicycle {
        controller: UnicycleController<f32>,
        compensator: SpeedCompensator<f32>,
    },
    Hierarchical(HierarchicalController<f32>),
    Dfl {
        controller: DflController<f32>,
        compensator: ThrustCompensator<f32>,
    },
}

/// One tick's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    /// HIL_ACTUATOR_CONTROLS channels (meaning by airframe, see the module header).
    pub controls: [f32; 16],
    /// What the controller knows.
    pub diag: TickDiagnostics,
}

/// What a certification found: the certificate (None without obstacle classes), or why the
/// search failed. See [`Flight::certificate_for`].
pub type CertOutcome = Result<Option<Certificate<f32>>, ParamError>;

/// The flight controller: law, mixer and the airframe, the safety plan and the governor.
pub struct Flight {
    airframe: Airframe,
    law: Law,
    mixer: Option<Mixer<f32>>,
    max_nominal: f32,
    plan: Plan<f32>,
    governor: Option<Governor<f32>>,
    certificate: Option<Certificate<f32>>,
    /// r_A (+∞ without an envelope): a model acceleration beyond it leaves the envelope.
    envelope_m_s2: f32,
    /// The vehicle left its envelope on the last tick: the governor holds the reference.
    envelope_left: bool,
    /// The disturbance observer (quadrotors with `DOB_BW` > 0) and the vehicle it models.
    observer: Option<(DisturbanceObserver<f32>, QuadParams<f32>)>,
    /// The lag of the realised acceleration behind the command \[s\], for the certification:
    /// the rotors' (`VEH_MOTOR_TAU`), plus the attitude loop's for the hierarchical quadrotor.
    actuator_lag_s: f32,
}

/// One governed reference sample: the sample, s, its flags and τ.
pub type Steered = GovernorOutput<f32>;

/// A parameter that may be derived: −1 "auto", 0 off, > 0 the value.
fn setting(v: f32) -> Setting<f32> {
    if v < 0.0 {
        Setting::Auto
    } else if v == 0.0 {
        Setting::Off
    } else {
        Setting::Value(v)
    }
}

/// The hierarchical quadrotor's attitude lag \[s\]: 2ζ/ω_n of its roll axis (k_ω/k_R).
fn attitude_lag_s(p: &Params) -> f32 {
    let wn = p.get(Id::ATT_WN);
    if wn > 0.0 {
        2.0 * p.get(Id::ATT_ZETA) / wn
    } else if p.get(Id::ATT_KR_X) > 0.0 {
        p.get(Id::ATT_KW_X) / p.get(Id::ATT_KR_X)
    } else {
        0.0
    }
}

/// The vehicle's acceleration envelope from the parameters (docs/math.md §18.1): the
/// quadrotors' from the guards and the mass, the point mass's `PM_ACC_MAX` (0: none), none for
/// the unicycle.
pub fn envelope(p: &Params, airframe: Airframe) -> Result<Option<AccelEnvelope<f32>>, ConfigError> {
    match airframe {
        Airframe::QuadHierarchical | Airframe::QuadDfl => AccelEnvelope::quadrotor(
            p.get(Id::VEH_GRAVITY),
            p.get(Id::GRD_TILT_MAX).to_radians(),
            p.get(Id::GRD_THR_MIN),
            max_thrust(p),
            p.get(Id::VEH_MASS),
        )
        .map(Some)
        .map_err(|e| ConfigError::param(guard_param(e.field()), e)),
        Airframe::PointMass => {
            let a = p.get(Id::PM_ACC_MAX);
            if a > 0.0 {
                AccelEnvelope::isotropic(a)
                    .map(Some)
                    .map_err(|e| ConfigError::param("PM_ACC_MAX", e))
            } else {
                Ok(None)
            }
        }
        Airframe::Unicycle => Ok(None),
    }
}

/// The safety plan of the parameters (docs/math.md §18): `CBF_BRK_ACC` −1 is cbfly's
/// recommendation for the airframe (docs/safety.md): the braking term from the envelope for the
/// DFL quadrotor and a point mass with `PM_ACC_MAX`, none for the hierarchical quadrotor
/// (its attitude loop lags the term's commands) and the unicycle.
pub fn safety_plan(
    p: &Params,
    airframe: Airframe,
    reference: &dyn ReferenceBounds,
) -> Result<Plan<f32>, ConfigError> {
    let envelope = envelope(p, airframe)?;
    let braking = match setting(p.get(Id::CBF_BRK_ACC)) {
        Setting::Auto => match airframe {
            Airframe::QuadDfl | Airframe::PointMass if envelope.is_some() => Setting::Auto,
            _ => Setting::Off,
        },
        s => s,
    };
    let reaction = match p.get(Id::CBF_BRK_REACT) {
        v if v < 0.0 => Setting::Auto,
        v => Setting::Value(v),
    };
    let active_rule = match p.get(Id::CBF_ACTIVE) as i32 {
        0 => Some(ActiveRule::Nearest),
        1 => Some(ActiveRule::MostConstraining),
        _ => None,
    };
    let rate = p.get(Id::CBF_RATE);
    let governor = (p.get(Id::GOV_EN) as i32 == 1).then(|| GovernorRequest {
        config: GovernorConfig {
            lambda_rad_s: p.get(Id::GOV_LAMBDA),
            slow_error_m: p.get(Id::GOV_ERR_SLOW),
            stop_error_m: p.get(Id::GOV_ERR_STOP),
            approach_speed_m_s: f32::INFINITY,
            decel_m_s2: 1.0,
            min_scale: p.get(Id::GOV_MIN_SCALE),
        },
        decel: setting(p.get(Id::GOV_DECEL)),
        approach_limit: p.get(Id::GOV_APPROACH) as i32 == 1,
    });
    let req = PlanRequest {
        envelope,
        reference_accel_m_s2: reference.max_accel_m_s2(),
        disturbance_m_s2: disturbance_bound_m_s2(p, airframe),
        observer_rad_s: if disturbance_bound_m_s2(p, airframe) > 0.0 {
            p.get(Id::DOB_BW)
        } else {
            0.0
        },
        braking,
        braking_reaction: reaction,
        attitude_lag_s: if airframe == Airframe::QuadHierarchical {
            attitude_lag_s(p)
        } else {
            0.0
        },
        active_rule,
        approach_rate_per_s: (rate >= 0.0).then_some(rate),
        governor,
    };
    plan::plan(&req).map_err(|e| {
        let param = match e {
            PlanError::EnvelopeUsedByReference { .. } => reference.speed_param(),
            PlanError::EnvelopeUsedByDisturbance { .. } => "DOB_MAX",
            PlanError::AutoNeedsEnvelope { field } if field.starts_with("governor") => "GOV_DECEL",
            PlanError::AutoNeedsEnvelope { .. } => "CBF_BRK_ACC",
            PlanError::Param(pe) => match pe.field() {
                "braking_reaction_s" => "CBF_BRK_REACT",
                "braking_accel_m_s2" => "CBF_BRK_ACC",
                "lambda_rad_s" => "GOV_LAMBDA",
                "slow_error_m" => "GOV_ERR_SLOW",
                "stop_error_m" => "GOV_ERR_STOP",
                "decel_m_s2" => "GOV_DECEL",
                "min_scale" => "GOV_MIN_SCALE",
                "disturbance_m_s2" => "DOB_MAX",
                _ => "CBF_RATE",
            },
        };
        ConfigError {
            param,
            kind: ConfigErrorKind::Plan(e),
        }
    })
}

/// The disturbance the budget reserves (`DOB_MAX`) when the disturbance observer runs
/// (`DOB_BW` > 0, quadrotors); 0 otherwise.
fn disturbance_bound_m_s2(p: &Params, airframe: Airframe) -> f32 {
    let quadrotor = matches!(airframe, Airframe::QuadHierarchical | Airframe::QuadDfl);
    if quadrotor && p.get(Id::DOB_BW) > 0.0 {
        p.get(Id::DOB_MAX)
    } else {
        0.0
    }
}

/// The disturbance observer of `DOB_BW` and `DOB_MAX` (None when off or not a quadrotor),
/// started at the state's velocity.
fn observer(
    p: &Params,
    airframe: Airframe,
    state: &BodyState,
) -> Result<Option<DisturbanceObserver<f32>>, ConfigError> {
    let quadrotor = matches!(airframe, Airframe::QuadHierarchical | Airframe::QuadDfl);
    if !quadrotor || p.get(Id::DOB_BW) == 0.0 {
        return Ok(None);
    }
    let mut o = DisturbanceObserver::new(p.get(Id::DOB_BW), p.get(Id::DOB_MAX)).map_err(|e| {
        let param = if e.field() == "max_m_s2" {
            "DOB_MAX"
        } else {
            "DOB_BW"
        };
        ConfigError::param(param, e)
    })?;
    o.reset(&state.vel_ned_m_s);
    Ok(Some(o))
}

fn limit_or_inf(v: f32) -> f32 {
    if v > 0.0 {
        v
    } else {
        f32::INFINITY
    }
}

fn second_order(p: &Params) -> Result<(ChainTracking<f32, 2>, BarrierFilter<f32, 2>), ConfigError> {
    let (kp, kd, mu) = (p.get(Id::TRK_KP), p.get(Id::TRK_KD), p.get(Id::CBF_MU));
    let tracking = ChainTracking::second_order(kp, kd).map_err(|e| {
        ConfigError::param(
            if e.field() == "kd" {
                "TRK_KD"
            } else {
                "TRK_KP"
            },
            e,
        )
    })?;
    let gains = BarrierGains::order2(mu).map_err(|e| ConfigError::param("CBF_MU", e))?;
    validate_theorem1(mu, kp, kd).map_err(|e| ConfigError::param("CBF_MU", e))?;
    let filter = BarrierFilter::new(gains, p.get(Id::CBF_BAND))
        .map_err(|e| ConfigError::param("CBF_BAND", e))?;
    Ok((tracking, filter))
}

fn quad_params(p: &Params) -> Result<(QuadParams<f32>, Mixer<f32>), ConfigError> {
    let (jxx, jyy, jzz) = (p.get(Id::VEH_JXX), p.get(Id::VEH_JYY), p.get(Id::VEH_JZZ));
    let (jxy, jxz, jyz) = (p.get(Id::VEH_JXY), p.get(Id::VEH_JXZ), p.get(Id::VEH_JYZ));
    let inertia = Matrix3::new(jxx, jxy, jxz, jxy, jyy, jyz, jxz, jyz, jzz);
    let quad =
        QuadParams::new(p.get(Id::VEH_MASS), inertia, p.get(Id::VEH_GRAVITY)).map_err(|e| {
            let param = match e.field() {
                "mass_kg" => "VEH_MASS",
                "gravity_m_s2" => "VEH_GRAVITY",
                _ => "VEH_JXX",
            };
            ConfigError::param(param, e)
        })?;
    let mixer = Mixer::quad_x(
        p.get(Id::VEH_ARM),
        p.get(Id::VEH_ROTOR_MAX),
        p.get(Id::VEH_YAW_RATIO),
    )
    .map_err(|e| {
        let param = match e.field() {
            "arm_length_m" => "VEH_ARM",
            "yaw_moment_ratio_m" => "VEH_YAW_RATIO",
            _ => "VEH_ROTOR_MAX",
        };
        ConfigError::param(param, e)
    })?;
    Ok((quad, mixer))
}

fn max_thrust(p: &Params) -> f32 {
    let v = p.get(Id::GRD_THR_MAX);
    if v > 0.0 {
        v
    } else {
        4.0 * p.get(Id::VEH_ROTOR_MAX)
    }
}

fn guard_param(field: &str) -> &'static str {
    match field {
        "min_thrust_n" => "GRD_THR_MIN",
        "max_thrust_n" => "GRD_THR_MAX",
        "max_tilt_rad" => "GRD_TILT_MAX",
        "max_nominal_snap_m_s4" | "max_accel_m_s2" => "TRK_MAX_NOM",
        "kp" => "TRK_KP",
        "kd" => "TRK_KD",
        "mu_s" => "CBF_MU",
        "blend_band_m2" => "CBF_BAND",
        _ => "CBF_AIRFRAME",
    }
}

impl Flight {
    /// Builds the controller for `CBF_AIRFRAME` from the table, engaged at `state` (the DFL
    /// compensator starts at the thrust and thrust rate the state implies, the unicycle's
    /// speed state at the speed along the heading).
    pub fn new(
        p: &Params,
        state: &BodyState,
        reference: &dyn ReferenceBounds,
    ) -> Result<Self, ConfigError> {
        let airframe = Airframe::from_param(p.get(Id::CBF_AIRFRAME))
            .ok_or(ConfigError::reason("CBF_AIRFRAME", "unknown airframe"))?;
        let plan = safety_plan(p, airframe, reference)?;
        let options = |e: ParamError| ConfigError::param("CBF_RATE", e);
        let max_nominal = limit_or_inf(p.get(Id::TRK_MAX_NOM));
        let (law, mixer) = match airframe {
            Airframe::PointMass => {
                let (tracking, filter) = second_order(p)?;
                let filter = filter.with_options(plan.options).map_err(options)?;
                (
                    Law::PointMass(PointMassController::new(tracking, filter, max_nominal)),
                    None,
                )
            }
            Airframe::Unicycle => {
                let (tracking, filter) = second_order(p)?;
                let filter = filter.with_options(plan.options).map_err(options)?;
                let controller = UnicycleController::new(
                    tracking,
                    filter,
                    UnicycleLimits {
                        min_speed_m_s: p.get(Id::UNI_SPD_MIN),
                        max_speed_m_s: p.get(Id::UNI_SPD_MAX),
                        max_turn_rate_rad_s: p.get(Id::UNI_TURN_MAX),
                        max_nominal_accel_m_s2: max_nominal,
                    },
                )
                .map_err(|e| {
                    let param = match e.field() {
                        "min_speed_m_s" => "UNI_SPD_MIN",
                        "max_speed_m_s" => "UNI_SPD_MAX",
                        "max_turn_rate_rad_s" => "UNI_TURN_MAX",
                        _ => "TRK_MAX_NOM",
                    };
                    ConfigError::param(param, e)
                })?;
                let rot = state.rotation().into_inner();
                let psi = heading_rad(&rot);
                let v = state.vel_ned_m_s;
                let speed0 = v.x * libm::cosf(psi) + v.y * libm::sinf(psi);
                (
                    Law::Unicycle {
                        controller,
                        compensator: SpeedCompensator::new(speed0),
                    },
                    None,
                )
            }
            Airframe::QuadHierarchical => {
                let (quad, mixer) = quad_params(p)?;
                let wn = p.get(Id::ATT_WN);
                let gains = if wn > 0.0 {
                    AttitudeGains::from_bandwidth(quad.inertia_frd_kg_m2(), wn, p.get(Id::ATT_ZETA))
                } else {
                    AttitudeGains::new(
                        Vector3::new(
                            p.get(Id::ATT_KR_X),
                            p.get(Id::ATT_KR_Y),
                            p.get(Id::ATT_KR_Z),
                        ),
                        Vector3::new(
                            p.get(Id::ATT_KW_X),
                            p.get(Id::ATT_KW_Y),
                            p.get(Id::ATT_KW_Z),
                        ),
                    )
                };
                let rate = p.get(Id::ATT_RATE_MAX);
                let attitude = gains
                    .and_then(|g| {
                        if rate > 0.0 {
                            g.with_max_rate(rate.to_radians())
                        } else {
                            Ok(g)
                        }
                    })
                    .map_err(|e| {
                        let param = match e.field() {
                            "natural_freq_rad_s" => "ATT_WN",
                            "damping_ratio" => "ATT_ZETA",
                            "max_rate_rad_s" => "ATT_RATE_MAX",
                            f if f.starts_with("k_omega") => "ATT_KW_X",
                            _ => "ATT_KR_X",
                        };
                        ConfigError::param(param, e)
                    })?;
                let (kp, kd, mu) = (p.get(Id::TRK_KP), p.get(Id::TRK_KD), p.get(Id::CBF_MU));
                validate_theorem1(mu, kp, kd).map_err(|e| ConfigError::param("CBF_MU", e))?;
                let config = HierarchicalConfig {
                    quad,
                    kp,
                    kd,
                    mu_s: mu,
                    blend_band_m2: p.get(Id::CBF_BAND),
                    max_accel_m_s2: max_nominal,
                    max_tilt_rad: p.get(Id::GRD_TILT_MAX).to_radians(),
                    min_thrust_n: p.get(Id::GRD_THR_MIN),
                    max_thrust_n: max_thrust(p),
                    attitude,
                };
                let c = HierarchicalController::new(config)
                    .and_then(|c| c.with_barrier_options(plan.options))
                    .map_err(|e| ConfigError::param(guard_param(e.field()), e))?;
                (Law::Hierarchical(c), Some(mixer))
            }
            Airframe::QuadDfl => {
                let (quad, mixer) = quad_params(p)?;
                let poles = [
                    p.get(Id::TRK_POLE1),
                    p.get(Id::TRK_POLE2),
                    p.get(Id::TRK_POLE3),
                    p.get(Id::TRK_POLE4),
                ];
                let tracking = ChainTracking::from_real_poles(poles)
                    .map_err(|e| ConfigError::param("TRK_POLE1", e))?;
                let yaw = YawTracking::from_double_pole(p.get(Id::TRK_YAW_LAM))
                    .map_err(|e| ConfigError::param("TRK_YAW_LAM", e))?;
                // (19) with μ₂ = μq, μ₃ = CBF_MU3, μ₄ = μ: the paper's (20) when μ₃ = 0.
                let gains = BarrierGains::remark4(p.get(Id::CBF_MU), p.get(Id::CBF_Q))
                    .and_then(|g| {
                        let mut m = *g.as_array();
                        m[2] = p.get(Id::CBF_MU3);
                        BarrierGains::new(m)
                    })
                    .map_err(|e| {
                        let param = match e.field() {
                            "q" => "CBF_Q",
                            "mu[2]" => "CBF_MU3",
                            _ => "CBF_MU",
                        };
                        ConfigError::param(param, e)
                    })?;
                let filter = BarrierFilter::new(gains, p.get(Id::CBF_BAND))
                    .and_then(|f| f.with_options(plan.options))
                    .map_err(|e| ConfigError::param("CBF_BAND", e))?;
                let mut limits = DflLimits::for_vehicle(&quad);
                limits.max_nominal_snap_m_s4 = max_nominal;
                limits.min_thrust_n = p.get(Id::GRD_THR_MIN);
                limits.max_thrust_n = max_thrust(p);
                limits.max_tilt_rad = p.get(Id::GRD_TILT_MAX).to_radians();
                let controller = DflController::new(quad, tracking, yaw, filter, limits)
                    .map_err(|e| ConfigError::param(guard_param(e.field()), e))?;
                let compensator = controller.engage(state);
                (
                    Law::Dfl {
                        controller,
                        compensator,
                    },
                    Some(mixer),
                )
            }
        };
        let envelope_m_s2 = envelope(p, airframe)?.map_or(f32::INFINITY, |e| e.radius_m_s2());
        let observer = match observer(p, airframe, state)? {
            Some(o) => Some((o, quad_params(p)?.0)),
            None => None,
        };
        Ok(Self {
            airframe,
            law,
            mixer,
            max_nominal,
            plan,
            governor: None,
            certificate: None,
            envelope_m_s2,
            envelope_left: false,
            observer,
            actuator_lag_s: match airframe {
                Airframe::QuadDfl => p.get(Id::VEH_MOTOR_TAU),
                Airframe::QuadHierarchical => p.get(Id::VEH_MOTOR_TAU) + attitude_lag_s(p),
                Airframe::PointMass | Airframe::Unicycle => 0.0,
            },
        })
    }

    /// The engaged filter's geometry (the governor is built on it).
    fn engage_geometry(&self) -> cbfly_core::reference::governor::EngageGeometry<f32> {
        match &self.law {
            Law::PointMass(c) => c.filter().engage_geometry(),
            Law::Unicycle { controller, .. } => controller.filter().engage_geometry(),
            Law::Hierarchical(c) => c.filter().engage_geometry(),
            Law::Dfl { controller, .. } => controller.filter().engage_geometry(),
        }
    }

    /// The filter's options and the governor the safety plan gave.
    pub fn plan(&self) -> &Plan<f32> {
        &self.plan
    }

    /// The certificate of the last [`certify`](Self::certify) (None without obstacles).
    pub fn certificate(&self) -> Option<Certificate<f32>> {
        self.certificate
    }

    /// Certifies the filter (docs/math.md §18.2) over the obstacle classes `classes` ((δ, δ₁)
    /// of the sensed spheres and of each fence circle) for `reference`, searching up to twice
    /// its speed (at least 2 m/s, at most 25 m/s), at the control period `dt_s`; sets the
    /// governor's approach limit, or refuses naming the reference's speed parameter.
    pub fn certify(
        &mut self,
        classes: &[(f32, f32)],
        reference: &dyn ReferenceBounds,
        dt_s: f32,
    ) -> Result<Option<Certificate<f32>>, ConfigError> {
        let outcome = self.certificate_for(classes, reference, dt_s);
        self.apply_certificate(outcome, reference)
    }

    /// The expensive half of [`certify`](Self::certify): the certified approach speed over
    /// `classes` (the search of docs/math.md §18.2), without changing the controller. It
    /// depends only on the parameters the controller was built from, `classes`, `reference`'s
    /// bounds and `dt_s`, so a caller may keep it for the same configuration.
    pub fn certificate_for(
        &self,
        classes: &[(f32, f32)],
        reference: &dyn ReferenceBounds,
        dt_s: f32,
    ) -> CertOutcome {
        let speed = reference.max_speed_m_s();
        let search = (2.0 * speed).clamp(2.0, 25.0);
        let (cert, _) = match &self.law {
            Law::PointMass(c) => (
                self.certify_law(
                    c.filter(),
                    c.tracking(),
                    self.max_nominal,
                    classes,
                    dt_s,
                    search,
                ),
                c.filter().engage_geometry(),
            ),
            Law::Unicycle { controller, .. } => (
                self.certify_law(
                    controller.filter(),
                    controller.tracking(),
                    self.max_nominal,
                    classes,
                    dt_s,
                    search,
                ),
                controller.filter().engage_geometry(),
            ),
            Law::Hierarchical(c) => (
                self.certify_law(
                    c.filter(),
                    c.tracking(),
                    c.max_accel_m_s2(),
                    classes,
                    dt_s,
                    search,
                ),
                c.filter().engage_geometry(),
            ),
            Law::Dfl { controller, .. } => (
                self.certify_law(
                    controller.filter(),
                    controller.tracking(),
                    controller.limits().max_nominal_snap_m_s4,
                    classes,
                    dt_s,
                    search,
                ),
                controller.filter().engage_geometry(),
            ),
        };
        cert
    }

    /// The cheap half of [`certify`](Self::certify): judges `outcome` (from
    /// [`certificate_for`](Self::certificate_for) on this configuration) against
    /// `reference`'s speed and sets the governor's approach limit, or refuses naming the
    /// parameter.
    pub fn apply_certificate(
        &mut self,
        outcome: CertOutcome,
        reference: &dyn ReferenceBounds,
    ) -> Result<Option<Certificate<f32>>, ConfigError> {
        let speed = reference.max_speed_m_s();
        let engage = self.engage_geometry();
        let cert = outcome.map_err(|e| ConfigError::param("CBF_DELTA", e))?;
        self.certificate = cert;
        let judged = if reference.refused_when_too_fast() {
            speed
        } else {
            0.0
        };
        self.plan.judge(cert, judged).map_err(|r| ConfigError {
            param: match r {
                Refusal::TooFast { .. } => reference.speed_param(),
                Refusal::NothingCertified {
                    limit: CertLimit::Unstable,
                } => "CBF_MU3",
                Refusal::NothingCertified {
                    limit: CertLimit::NoGovernor,
                } => "GOV_EN",
                Refusal::NothingCertified { .. } => "CBF_BRK_ACC",
                Refusal::GustTooFast { .. } => "DOB_MAX",
            },
            kind: ConfigErrorKind::Refusal(r),
        })?;
        self.governor = match self.plan.governor {
            Some(c) => {
                Some(Governor::new(c, engage).map_err(|e| ConfigError::param("GOV_LAMBDA", e))?)
            }
            None => None,
        };
        Ok(cert)
    }

    /// The certified approach speed of one law's filter and tracking law (order `R`) with the
    /// plan's budget and governor and the airframe's actuator lag.
    #[allow(clippy::too_many_arguments)]
    fn certify_law<const R: usize>(
        &self,
        filter: &BarrierFilter<f32, R>,
        tracking: &ChainTracking<f32, R>,
        max_nominal: f32,
        classes: &[(f32, f32)],
        dt_s: f32,
        search_m_s: f32,
    ) -> Result<Option<Certificate<f32>>, ParamError> {
        plan::certify_classes(
            filter,
            tracking,
            max_nominal,
            classes,
            self.plan.available_m_s2,
            dt_s,
            self.plan.governor,
            self.actuator_lag_s,
            search_m_s,
        )
    }

    /// The reference to track this tick: `reference` through the governor (when there is one)
    /// with the vehicle at `pos_ned_m` and the obstacles, holding when the vehicle left its
    /// envelope on the last tick; without a governor `reference` at `t_s`.
    pub fn steer(
        &mut self,
        reference: &OnboardReference,
        pos_ned_m: &Vector3<f32>,
        obstacles: &[Obstacle<f32>],
        t_s: f32,
        dt_s: f32,
    ) -> Steered {
        steer(
            self.governor.as_mut(),
            reference,
            pos_ned_m,
            obstacles,
            self.envelope_left,
            t_s,
            dt_s,
        )
    }

    /// The airframe.
    pub fn airframe(&self) -> Airframe {
        self.airframe
    }

    /// One control step of `dt_s` at reference sample `r`.
    pub fn step(
        &mut self,
        state: &BodyState,
        r: &ReferenceSample<f32>,
        obstacles: &[Obstacle<f32>],
        dt_s: f32,
    ) -> TickOutput {
        self.step_probed(state, r, obstacles, dt_s, &mut NoProbe)
    }

    /// [`step`](Self::step) with stage marks for a timing probe: [`Stage::Law`] at the start,
    /// [`Stage::Filter`] and back around the barrier filter (inside the law),
    /// [`Stage::Mixer`] before the mixer and [`Stage::Monitor`] after it. The same
    /// computation, bit for bit.
    pub fn step_probed<P: StageProbe>(
        &mut self,
        state: &BodyState,
        r: &ReferenceSample<f32>,
        obstacles: &[Obstacle<f32>],
        dt_s: f32,
        probe: &mut P,
    ) -> TickOutput {
        probe.enter(Stage::Law);
        let mut d = TickDiagnostics {
            ref_pos_ned_m: r.pos_ned_m.into(),
            ref_yaw_rad: r.yaw_rad,
            speed_cmd_m_s: f32::NAN,
            turn_rate_cmd_rad_s: f32::NAN,
            thrust_n: f32::NAN,
            ..TickDiagnostics::default()
        };
        let mut controls = [0.0f32; 16];
        let disturbance = self
            .observer
            .as_ref()
            .map_or(Vector3::zeros(), |(o, _)| o.estimate_ned_m_s2());
        // The thrust the mixer applied (quadrotors), for the observer.
        let mut applied_thrust_n = None;
        let filter: FilterDiagnostics<f32> = match &mut self.law {
            Law::PointMass(c) => {
                let z = [state.pos_ned_m, state.vel_ned_m_s];
                let out = c.step_probed(&z, r, obstacles, probe);
                d.command_ned = out.accel_ned_m_s2.into();
                d.nominal_ned = out.nominal_ned_m_s2.into();
                d.nominal_limited = out.nominal_limited;
                d.envelope_left = out.accel_ned_m_s2.norm() > self.envelope_m_s2;
                controls[..3].copy_from_slice(out.accel_ned_m_s2.as_slice());
                out.filter
            }
            Law::Unicycle {
                controller,
                compensator,
            } => {
                let rot = state.rotation().into_inner();
                let pose = UnicyclePose {
                    pos_ned_m: state.pos_ned_m,
                    heading_rad: heading_rad(&rot),
                };
                let out = controller.step_probed(compensator, &pose, r, obstacles, dt_s, probe);
                d.command_ned = out.accel_ned_m_s2.into();
                d.controller_flags = u32::from(out.flags.bits());
                d.nominal_limited = out.flags.contains(UnicycleFlags::NOMINAL_LIMITED);
                d.speed_cmd_m_s = out.speed_m_s;
                d.turn_rate_cmd_rad_s = out.turn_rate_rad_s;
                controls[0] = out.speed_m_s;
                controls[1] = out.turn_rate_rad_s;
                out.filter
            }
            Law::Hierarchical(c) => {
                let out = c.step_probed(state, r, obstacles, &disturbance, probe);
                d.command_ned = out.accel_cmd_ned_m_s2.into();
                d.nominal_ned = out.accel_nominal_ned_m_s2.into();
                d.controller_flags = u32::from(out.flags.bits());
                d.nominal_limited = out.flags.contains(HierarchicalFlags::NOMINAL_LIMITED);
                d.thrust_n = out.command.thrust_n;
                d.envelope_left = out.flags.contains(HierarchicalFlags::TILT_LIMITED)
                    || out.flags.contains(HierarchicalFlags::THRUST_LIMITED);
                applied_thrust_n = Some(out.command.thrust_n);
                probe.enter(Stage::Mixer);
                if let Some(m) = &self.mixer {
                    let mix = m.mix_command(&out.command);
                    controls[..4].copy_from_slice(&mix.motor_commands);
                    d.saturated = mix.saturated;
                    applied_thrust_n = Some(mix.applied_thrust_n);
                }
                out.filter
            }
            Law::Dfl {
                controller,
                compensator,
            } => {
                let out = controller.step_probed(
                    compensator,
                    state,
                    r,
                    obstacles,
                    &disturbance,
                    dt_s,
                    probe,
                );
                d.command_ned = out.snap_ned_m_s4.into();
                d.nominal_ned = out.nominal_snap_ned_m_s4.into();
                d.controller_flags = u32::from(out.flags.bits());
                d.nominal_limited = out.flags.contains(DflFlags::NOMINAL_LIMITED);
                d.thrust_n = out.command.thrust_n;
                d.envelope_left = out.flags.contains(DflFlags::TILT_GUARD)
                    || out.flags.contains(DflFlags::THRUST_GUARD)
                    || (out.flat.chain[2] - disturbance).norm() > self.envelope_m_s2;
                applied_thrust_n = Some(out.command.thrust_n);
                probe.enter(Stage::Mixer);
                if let Some(m) = &self.mixer {
                    let mix = m.mix_command(&out.command);
                    compensator.accept_applied(mix.applied_thrust_n);
                    controls[..4].copy_from_slice(&mix.motor_commands);
                    d.saturated = mix.saturated;
                    applied_thrust_n = Some(mix.applied_thrust_n);
                }
                out.filter
            }
        };
        probe.enter(Stage::Monitor);
        d.envelope_left |= d.saturated;
        self.envelope_left = d.envelope_left;
        if let (Some((o, quad)), Some(f)) = (&mut self.observer, applied_thrust_n) {
            let a_model = quad.thrust_accel_ned_m_s2(state.rotation().matrix(), f);
            o.update(&state.vel_ned_m_s, &a_model, dt_s);
        }
        d.disturbance_ned_m_s2 = disturbance.into();
        d.filter_active = filter.filter_active;
        d.filter_flags = filter.flags.bits();
        d.min_h_minus_delta_m2 = filter.min_h_minus_delta_m2.unwrap_or(f32::INFINITY);
        match filter.active {
            Some(a) => {
                d.active_obstacle = a.index as i32;
                d.blend_weight = a.blend_weight;
                d.c_applied = a.c_applied;
                d.active_h_m2 = a.h_m2;
                d.active_distance_m = a.distance_m;
                d.guaranteed_distance_m = libm::sqrtf(a.guaranteed_distance_sq_m2);
            }
            None => {
                d.active_obstacle = -1;
                d.c_applied = f32::NAN;
                d.active_h_m2 = f32::INFINITY;
                d.active_distance_m = f32::INFINITY;
                d.guaranteed_distance_m = f32::INFINITY;
            }
        }
        d.obstacles = obstacles.len() as u32;
        TickOutput { controls, diag: d }
    }
}
