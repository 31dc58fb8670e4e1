//! What a scenario's vehicle can do and what its filter is certified for (docs/math.md §18):
//! the acceleration envelope from the vehicle's limits, and the core's safety plan
//! ([`cbfly_core::barrier::plan`]) — the budget, the filter's options, the governor, the
//! certified approach speed and the refusals it implies — with its errors named by the
//! scenario's keys.

use cbfly_core::barrier::plan::{self, GovernorRequest, PlanError, PlanRequest, Refusal, Setting};
use cbfly_core::barrier::{AccelEnvelope, BarrierFilter, BarrierOptions, Certificate};
use cbfly_core::reference::governor::GovernorConfig;
use cbfly_core::tracking::ChainTracking;

use super::schema::{AutoOr, ScenarioFile};
use super::{Airframe, FieldError, ScenarioObstacle, ScenarioReference};

/// The fastest approach speed the certification searches \[m/s\].
pub const SEARCH_SPEED_M_S: f64 = 25.0;

/// The scenario's safety configuration (module header).
#[derive(Debug, Clone, PartialEq)]
pub struct Safety {
    /// The envelope (None: the vehicle states no acceleration limit).
    pub envelope: Option<AccelEnvelope<f64>>,
    /// The reference's largest speed \[m/s\].
    pub reference_speed_m_s: f64,
    /// The reference's largest acceleration \[m/s²\].
    pub reference_accel_m_s2: f64,
    /// r_A − the reference's acceleration \[m/s²\] (+∞ without an envelope).
    pub available_m_s2: f64,
    /// The filter's options beyond the paper's: braking term, active rule, junction.
    pub options: BarrierOptions<f64>,
    /// The governor (None: disabled); its approach limit is set from the certificate.
    pub governor: Option<GovernorConfig<f64>>,
    /// Whether the governor limits approaches to the certified speed.
    pub approach_limit: bool,
    /// The certified approach speed (None without obstacles).
    pub certificate: Option<Certificate<f64>>,
    /// Why the certification refuses this configuration, when it was loaded with
    /// `Certification::Report` (never set otherwise: such a scenario is refused).
    pub refusal: Option<String>,
    /// The disturbance the vehicle must reject and the observer that estimates it.
    pub disturbance: Disturbance,
    /// The lag of the realised acceleration behind the command \[s\], for the certification:
    /// the rotors' for the DFL quadrotor, the rotors' and the attitude loop's for the
    /// hierarchical one, 0 for the point mass and the unicycle.
    pub actuator_lag_s: f64,
    /// The speed a step of the whole disturbance adds before the observer catches up \[m/s\].
    pub gust_speed_m_s: f64,
}

/// The disturbance of a scenario (docs/math.md §18.9).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Disturbance {
    /// The observer's bandwidth λ \[rad/s\] (None: no observer).
    pub observer_rad_s: Option<f64>,
    /// The bound reserved in the budget and the clamp of the estimate \[m/s²\].
    pub max_m_s2: f64,
    /// The vehicle's linear drag c_d \[N·s/m\] (0: none).
    pub linear_drag_n_s_m: f64,
    /// The key a refusal for too much disturbance names: the bound when given, else the wind
    /// (or the drag, when there is no wind).
    pub key: &'static str,
}

/// The observer's bandwidth when the vehicle has drag and the scenario gives none \[rad/s\].
pub const DEFAULT_OBSERVER_RAD_S: f64 = 10.0;

/// The scenario's disturbance: the observer (default on when the vehicle has drag) and the
/// bound, "auto" = c_d (v_ref + ‖w‖)/m: the drag at the reference's speed in the worst wind.
pub fn disturbance(
    file: &ScenarioFile,
    airframe: Airframe,
    reference_speed_m_s: f64,
) -> Result<Disturbance, FieldError> {
    let d = &file.disturbance;
    let quadrotor = matches!(
        airframe,
        Airframe::QuadrotorHierarchical | Airframe::QuadrotorDfl
    );
    if !quadrotor {
        if d.observer_rad_s.is_some() || d.max_accel_m_s2.is_some() {
            return Err(FieldError::new(
                "disturbance",
                "only the quadrotor airframes have a disturbance observer",
            ));
        }
        return Ok(Disturbance::default());
    }
    let (drag, wind, mass) = file.vehicle.as_ref().map_or((0.0, 0.0, 1.0), |v| {
        (
            v.linear_drag_n_s_m,
            nalgebra::Vector3::from(v.wind_ned_m_s).norm(),
            v.mass_kg,
        )
    });
    let observer_rad_s = match d.observer_rad_s {
        None if drag > 0.0 => Some(DEFAULT_OBSERVER_RAD_S),
        None => None,
        Some(0.0) => None,
        Some(x) => {
            if !(x > 0.0 && x <= cbfly_core::control::disturbance::MAX_BANDWIDTH_RAD_S) {
                return Err(FieldError::new(
                    "disturbance.observer_rad_s",
                    format!(
                        "must be 0 (off) or in (0, {}] rad/s (got {x})",
                        cbfly_core::control::disturbance::MAX_BANDWIDTH_RAD_S
                    ),
                ));
            }
            Some(x)
        }
    };
    let auto = if mass > 0.0 {
        drag.max(0.0) * (reference_speed_m_s + wind) / mass
    } else {
        0.0
    };
    let max_m_s2 = match setting(d.max_accel_m_s2.as_ref(), "disturbance.max_accel_m_s2")? {
        Setting::Off | Setting::Auto => auto,
        Setting::Value(x) => x,
    };
    let key = if d.max_accel_m_s2.is_some() {
        "disturbance.max_accel_m_s2"
    } else if wind > 0.0 {
        "vehicle.wind_ned_m_s"
    } else {
        "vehicle.linear_drag_n_s_m"
    };
    Ok(Disturbance {
        observer_rad_s,
        max_m_s2,
        linear_drag_n_s_m: drag,
        key,
    })
}

impl Safety {
    /// The approach speed the governor holds the vehicle to near obstacles, if any.
    pub fn approach_speed_m_s(&self) -> Option<f64> {
        let g = self.governor.as_ref()?;
        g.approach_speed_m_s
            .is_finite()
            .then_some(g.approach_speed_m_s)
    }
}

fn setting(value: Option<&AutoOr>, key: &str) -> Result<Setting<f64>, FieldError> {
    match value {
        None => Ok(Setting::Off),
        Some(AutoOr::Value(x)) if x.is_finite() && *x >= 0.0 => Ok(Setting::Value(*x)),
        Some(AutoOr::Value(x)) => Err(FieldError::new(
            key,
            format!("must be a finite number >= 0 (got {x})"),
        )),
        Some(AutoOr::Word(w)) if w == "auto" => Ok(Setting::Auto),
        Some(AutoOr::Word(w)) => Err(FieldError::new(
            key,
            format!("expected a number or \"auto\" (got {w:?})"),
        )),
    }
}

/// The envelope of the scenario's vehicle: from `[vehicle]` and `[guards]` for the
/// quadrotors, `[point_mass] max_accel_m_s2` for the point mass, none for the unicycle (whose
/// model has no acceleration limit; its speed is limited).
pub fn envelope(
    file: &ScenarioFile,
    airframe: Airframe,
) -> Result<Option<AccelEnvelope<f64>>, FieldError> {
    match airframe {
        Airframe::QuadrotorHierarchical | Airframe::QuadrotorDfl => {
            let (Some(v), Some(g)) = (&file.vehicle, &file.guards) else {
                return Ok(None); // the airframe's own validation names the missing table
            };
            let params = crate::closed_loop::quadrotor::plant_params(v);
            let max_thrust = g.max_thrust_n.unwrap_or(4.0 * params.max_rotor_thrust_n());
            AccelEnvelope::quadrotor(
                v.gravity_m_s2,
                g.max_tilt_deg.to_radians(),
                g.min_thrust_n,
                max_thrust,
                v.mass_kg,
            )
            .map(Some)
            .map_err(|e| {
                let key = match e.field() {
                    "max_tilt_rad" => "guards.max_tilt_deg",
                    "min_thrust_n" => "guards.min_thrust_n",
                    "max_thrust_n" => "guards.max_thrust_n",
                    "mass_kg" => "vehicle.mass_kg",
                    _ => "vehicle.gravity_m_s2",
                };
                FieldError::from_param("", e, &[]).with_path(key.into())
            })
        }
        Airframe::PointMass => match &file.point_mass {
            Some(p) => AccelEnvelope::isotropic(p.max_accel_m_s2)
                .map(Some)
                .map_err(|e| {
                    FieldError::from_param("", e, &[]).with_path("point_mass.max_accel_m_s2".into())
                }),
            None => Ok(None),
        },
        Airframe::Unicycle => Ok(None),
    }
}

/// The lag of the hierarchical quadrotor's attitude loop \[s\]: 2ζ/ω_n of its roll axis
/// (ω_n = √(k_R/J_xx), ζ = k_ω/(2√(k_R J_xx))), the delay of a second-order step response;
/// 0 for the other airframes (their acceleration command is realised directly).
pub fn attitude_lag_s(file: &ScenarioFile) -> f64 {
    let (Some(a), Some(v)) = (&file.attitude, &file.vehicle) else {
        return 0.0;
    };
    let j = v.inertia_kg_m2[0];
    match (a.natural_frequency_rad_s, a.damping_ratio, a.k_r, a.k_omega) {
        (Some(w), Some(z), _, _) if w > 0.0 => 2.0 * z / w,
        (_, _, Some(kr), Some(kw)) if kr[0] > 0.0 && j > 0.0 => kw[0] / kr[0],
        _ => 0.0,
    }
}

/// The lag of the realised acceleration behind the command \[s\] (see [`Safety`]).
pub fn actuator_lag_s(file: &ScenarioFile, airframe: Airframe) -> f64 {
    let motor = file
        .vehicle
        .as_ref()
        .map_or(0.0, |v| v.motor_time_constant_s);
    match airframe {
        Airframe::QuadrotorDfl => motor,
        Airframe::QuadrotorHierarchical => motor + attitude_lag_s(file),
        Airframe::PointMass | Airframe::Unicycle => 0.0,
    }
}

/// Everything but the certificate: the envelope and the plan. Refuses wind without drag,
/// and a reference that uses the whole envelope.
pub fn prepare(
    file: &ScenarioFile,
    airframe: Airframe,
    reference: &ScenarioReference,
) -> Result<Safety, FieldError> {
    if let Some(v) = &file.vehicle {
        let wind = nalgebra::Vector3::from(v.wind_ned_m_s);
        if wind.norm() > 0.0 && v.linear_drag_n_s_m == 0.0 {
            return Err(FieldError::new(
                "vehicle.wind_ned_m_s",
                "wind acts only through the linear drag, and vehicle.linear_drag_n_s_m is 0: \
                 give a drag coefficient, or no wind",
            ));
        }
    }
    let envelope = envelope(file, airframe)?;
    let disturbance = disturbance(file, airframe, reference.max_speed_m_s())?;
    let b = &file.barrier;
    let active_rule = match b.active.as_deref() {
        None => None,
        Some("nearest") => Some(cbfly_core::barrier::ActiveRule::Nearest),
        Some("most-constraining") => Some(cbfly_core::barrier::ActiveRule::MostConstraining),
        Some(other) => {
            return Err(FieldError::new(
                "barrier.active",
                format!("expected \"nearest\" or \"most-constraining\" (got {other:?})"),
            ))
        }
    };
    if let Some(a) = b.approach_rate_per_s {
        super::positive_finite("barrier.approach_rate_per_s", a)?;
    }
    let braking = setting(b.braking_accel_m_s2.as_ref(), "barrier.braking_accel_m_s2")?;
    if braking == Setting::Value(0.0) {
        return Err(FieldError::new(
            "barrier.braking_accel_m_s2",
            "must be > 0, or \"auto\" (omit the key for no braking term)",
        ));
    }
    let g = &file.governor;
    let governor = if g.enabled {
        let decel = match setting(Some(&g.decel_m_s2), "governor.decel_m_s2")? {
            Setting::Value(x) if !(x > 0.0) => {
                return Err(FieldError::new(
                    "governor.decel_m_s2",
                    format!("must be > 0 (got {x})"),
                ))
            }
            s => s,
        };
        Some(GovernorRequest {
            config: GovernorConfig {
                lambda_rad_s: g.lambda_rad_s,
                slow_error_m: g.slow_error_m,
                stop_error_m: g.stop_error_m,
                approach_speed_m_s: f64::INFINITY,
                decel_m_s2: 1.0,
                min_scale: g.min_scale,
            },
            decel,
            approach_limit: g.approach_limit,
        })
    } else {
        None
    };
    let request = PlanRequest {
        envelope,
        reference_accel_m_s2: reference.max_accel_m_s2(),
        disturbance_m_s2: disturbance.max_m_s2,
        observer_rad_s: disturbance.observer_rad_s.unwrap_or(0.0),
        braking,
        braking_reaction: setting(b.braking_reaction_s.as_ref(), "barrier.braking_reaction_s")?,
        attitude_lag_s: attitude_lag_s(file),
        active_rule,
        approach_rate_per_s: b.approach_rate_per_s,
        governor,
    };
    let plan = plan::plan(&request).map_err(|e| match e {
        PlanError::EnvelopeUsedByReference {
            reference_accel_m_s2,
            radius_m_s2,
            limit,
        } => FieldError::new(
            reference.speed_key(),
            format!(
                "the reference accelerates by up to {reference_accel_m_s2:.2} m/s^2, but the \
                 vehicle can give {radius_m_s2:.2} m/s^2 in every direction ({}): nothing is \
                 left to brake with",
                limit.name()
            ),
        ),
        PlanError::EnvelopeUsedByDisturbance {
            disturbance_m_s2,
            reference_accel_m_s2,
            radius_m_s2,
            limit,
        } => FieldError::new(
            disturbance.key,
            format!(
                "the disturbance (drag and wind) pushes with up to {disturbance_m_s2:.2} m/s^2 \
                 and the reference accelerates by up to {reference_accel_m_s2:.2} m/s^2, but \
                 the vehicle can give {radius_m_s2:.2} m/s^2 in every direction ({}): nothing \
                 is left to brake with",
                limit.name()
            ),
        ),
        PlanError::AutoNeedsEnvelope { field } => FieldError::new(
            if field == "braking_accel_m_s2" {
                "barrier.braking_accel_m_s2"
            } else {
                "governor.decel_m_s2"
            },
            "\"auto\" needs an acceleration envelope (give the vehicle's limits or a number)",
        ),
        PlanError::Param(p) => {
            let section = if p.field().starts_with("braking") {
                "barrier"
            } else {
                "governor"
            };
            FieldError::from_param(section, p, &[("braking_reaction_s", "braking_reaction_s")])
        }
    })?;
    Ok(Safety {
        envelope,
        reference_speed_m_s: reference.max_speed_m_s(),
        reference_accel_m_s2: request.reference_accel_m_s2,
        available_m_s2: plan.available_m_s2,
        options: plan.options,
        governor: plan.governor,
        approach_limit: plan.approach_limit,
        certificate: None,
        refusal: None,
        disturbance,
        actuator_lag_s: actuator_lag_s(file, airframe),
        gust_speed_m_s: plan.gust_speed_m_s,
    })
}

/// Where a vehicle may start, relative to each obstacle's barrier h at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartRule {
    /// h(0) ≥ δ: anywhere in the certified set (Theorem 1). For the point mass, whose
    /// double integrator realises the filter's command exactly from the first tick.
    InCertifiedSet,
    /// h(0) > δ₁: outside the working band, where the filter is not yet engaged. For the
    /// airframes whose input is not realised at once: the unicycle (its lateral acceleration
    /// is at most |speed| times its turn-rate limit, so a slow or reversing robot cannot follow
    /// the engaged filter) and the quadrotors (the rotors spin at the speeds they had, not at
    /// the engaged filter's thrust, for a motor time constant). Inside the band the vehicle
    /// would start on the filter with only h(0) − δ of slack for that lag (docs/campaign.md
    /// §6).
    OutsideWorkingBand,
}

/// The certified approach speed of `filter` and `tracking` (order `R`) over the scenario's
/// obstacle classes (each distinct δ, δ₁), up to [`SEARCH_SPEED_M_S`]: the smallest. Also
/// refuses a vehicle that starts where `start` does not allow. None without obstacles.
#[allow(clippy::too_many_arguments)]
pub fn certify<const R: usize>(
    safety: &Safety,
    obstacles: &[ScenarioObstacle],
    filter: &BarrierFilter<f64, R>,
    tracking: &ChainTracking<f64, R>,
    max_nominal: f64,
    dt_s: f64,
    initial_chain: &[nalgebra::Vector3<f64>; R],
    start: StartRule,
) -> Result<Option<Certificate<f64>>, FieldError> {
    for (i, o) in obstacles.iter().enumerate() {
        let at_start = filter.apply(initial_chain, nalgebra::Vector3::zeros(), &[o.obstacle]);
        if let Some(a) = at_start.diagnostics.active {
            if a.h_minus_delta_m2 < 0.0 {
                return Err(FieldError::new(
                    "initial.pos_ned_m",
                    format!(
                        "the vehicle starts inside obstacles[{i}]'s certified set (h - delta = \
                         {:.3} m^2, with its initial velocity and, for the DFL quadrotor, the \
                         acceleration its initial tilt gives): the filter can only keep a \
                         vehicle in it (forward invariance, the paper's Theorem 1)",
                        a.h_minus_delta_m2
                    ),
                ));
            }
            let delta1_m2 = o.obstacle.delta1_m2();
            if start == StartRule::OutsideWorkingBand && a.h_m2 <= delta1_m2 {
                return Err(FieldError::new(
                    "initial.pos_ned_m",
                    format!(
                        "the vehicle starts inside obstacles[{i}]'s working band (h = {:.3} \
                         m^2 <= delta1 = {delta1_m2:.3} m^2, with its initial velocity and \
                         tilt), on the engaged filter with {:.3} m^2 above delta: this airframe \
                         cannot realise the filter's input from the first tick (the unicycle's \
                         turn-rate limit at low speed, the quadrotor's rotor lag), and \
                         Theorem 1 assumes it does; start farther away (docs/campaign.md)",
                        a.h_m2, a.h_minus_delta_m2
                    ),
                ));
            }
        }
    }
    let mut classes: Vec<(f64, f64)> = Vec::new();
    for o in obstacles {
        let c = (o.obstacle.delta_m2(), o.obstacle.delta1_m2());
        if !classes.contains(&c) {
            classes.push(c);
        }
    }
    plan::certify_classes(
        filter,
        tracking,
        max_nominal,
        &classes,
        safety.available_m_s2,
        dt_s,
        safety.governor,
        safety.actuator_lag_s,
        SEARCH_SPEED_M_S,
    )
    .map_err(|e| FieldError::from_param("barrier", e, &[]))
}

/// Completes `safety` with the certificate ([`plan::Plan::judge`]): the governor's
/// approach limit, or a refusal naming the reference's speed key.
pub fn finish(
    mut safety: Safety,
    certificate: Option<Certificate<f64>>,
    reference: &ScenarioReference,
) -> Result<Safety, FieldError> {
    let mut plan = plan::Plan {
        available_m_s2: safety.available_m_s2,
        options: safety.options,
        governor: safety.governor,
        approach_limit: safety.approach_limit,
        gust_speed_m_s: safety.gust_speed_m_s,
    };
    safety.certificate = certificate;
    let verdict = plan.judge(certificate, safety.reference_speed_m_s);
    safety.governor = plan.governor;
    verdict.map_err(|r| match r {
        Refusal::NothingCertified { limit } if limit.is_structural() => {
            use cbfly_core::barrier::CertLimit;
            let (key, hint) = match limit {
                CertLimit::Unstable => (
                    "barrier",
                    "give real roots, e.g. barrier.time_constant_s = 0.3",
                ),
                CertLimit::NoGovernor => ("governor.enabled", "enable the governor"),
                _ => (
                    "barrier.braking_accel_m_s2",
                    "fly the hierarchical quadrotor without the braking term, with the governor",
                ),
            };
            FieldError::new(
                key,
                format!(
                    "no approach speed is certified: {} ({hint}; docs/safety.md)",
                    limit.reason()
                ),
            )
        }
        Refusal::NothingCertified { limit } => FieldError::new(
            "barrier",
            format!(
                "no approach speed is certified: {} even at {} m/s (docs/math.md §18)",
                limit.reason(),
                cbfly_core::barrier::certify::SCAN_M_S[0]
            ),
        ),
        Refusal::GustTooFast {
            gust_speed_m_s,
            certified_m_s,
        } => FieldError::new(
            safety.disturbance.key,
            format!(
                "a step of the whole disturbance ({:.2} m/s^2) would add {gust_speed_m_s:.2} \
                 m/s before the observer catches up, but the barrier is certified only up to \
                 {certified_m_s:.2} m/s with what the disturbance leaves of the envelope \
                 (docs/safety.md)",
                safety.disturbance.max_m_s2
            ),
        ),
        Refusal::TooFast {
            reference_speed_m_s,
            certified_m_s,
            limit,
        } => FieldError::new(
            reference.speed_key(),
            format!(
                "the reference flies at {reference_speed_m_s:.2} m/s, but the barrier is \
                 certified only up to {certified_m_s:.2} m/s ({} beyond): slow the reference \
                 or enable the governor's approach limit (docs/safety.md)",
                limit.reason()
            ),
        ),
    })?;
    let d = &safety.disturbance;
    if d.linear_drag_n_s_m > 0.0 && d.observer_rad_s.is_none() {
        return Err(FieldError::new(
            "disturbance.observer_rad_s",
            "the vehicle has drag (vehicle.linear_drag_n_s_m > 0) that the controller's model \
             does not know, and the observer that would estimate it is off: the barrier would \
             see a braking the vehicle does not get (docs/safety.md)",
        ));
    }
    Ok(safety)
}
