//! Examples 3 and 4: the core's quadrotor controllers — [`HierarchicalController`] (outer r = 2
//! filter, thrust vector, geometric attitude loop) or [`DflController`] (4th-order tracking,
//! barrier (20), DFL with its thrust compensator) — and the X-quad [`Mixer`], flying the
//! simulator's 6-DoF rigid body (RK4, rotors with thrust and drag ∝ speed², motor lag, drag,
//! wind).
//!
//! The controllers see the true rigid-body state (as the firmware will from ODOMETRY) and use
//! the scenario's `mass_kg` and inertia as their model ([`plant_params`]); the simulated plant
//! flies with those times `[vehicle] plant_mass_scale` and `plant_inertia_scale`
//! ([`true_plant_params`]), so a scenario can fly a controller whose model is wrong. The plant
//! starts at the attitude of `[initial]`'s ZYX Euler angles. The DFL loop feeds the thrust the
//! mixer actually applied back into the compensator (anti-windup).

use cbfly_core::barrier::{validate_theorem1, BarrierFilter, BarrierGains, Certificate};
use cbfly_core::control::attitude::AttitudeGains;
use cbfly_core::control::dfl::{DflController, DflLimits, ThrustCompensator};
use cbfly_core::control::disturbance::DisturbanceObserver;
use cbfly_core::control::hierarchical::{HierarchicalConfig, HierarchicalController};
use cbfly_core::control::mixer::Mixer;
use cbfly_core::tracking::{ChainTracking, YawTracking};
use cbfly_core::vehicle::{QuadCommand, QuadParams, RigidBodyState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::{engage_geometry, true_barrier_margin, ClosedLoop, Record, Steering};
use crate::plant::quadrotor::{Quadrotor, QuadrotorParams, QuadrotorState};
use crate::scenario::schema::{BarrierSection, GuardsSection, InitialSection, VehicleSection};
use crate::scenario::{positive_finite, required, safety, Airframe, FieldError, Scenario};

enum Controller {
    Hierarchical(Box<HierarchicalController<f64>>),
    Dfl {
        controller: Box<DflController<f64>>,
        compensator: ThrustCompensator<f64>,
    },
}

/// The quadrotor closed loop.
pub struct QuadrotorLoop<'a> {
    scenario: &'a Scenario,
    controller: Controller,
    mixer: Mixer<f64>,
    plant: Quadrotor,
    state: QuadrotorState,
    substeps: usize,
    steering: Steering,
    /// The envelope's radius r_A (+∞ when unknown): a model acceleration beyond it counts as
    /// leaving the envelope.
    envelope_m_s2: f64,
    envelope_left: bool,
    /// The disturbance observer (`[disturbance]`) and the vehicle it models.
    observer: Option<(DisturbanceObserver<f64>, QuadParams<f64>)>,
}

/// The DFL barrier's coefficients from `[barrier]`: (μ, q[, μ₃]) — the paper's (20) when
/// μ₃ = 0 — or the real-root barrier (1 + τs)³ from `time_constant_s` (docs/math.md §18).
pub fn dfl_gains(b: &BarrierSection, context: &str) -> Result<BarrierGains<f64, 4>, FieldError> {
    if let Some(tau) = b.time_constant_s {
        for (key, given) in [
            ("mu", b.mu.is_some()),
            ("q", b.q.is_some()),
            ("mu3", b.mu3.is_some()),
        ] {
            if given {
                return Err(FieldError::new(
                    format!("barrier.{key}"),
                    "give either time_constant_s or mu, q (and mu3), not both",
                ));
            }
        }
        let tau = positive_finite("barrier.time_constant_s", tau)?;
        return BarrierGains::new([2.0, 3.0 * tau, 3.0 * tau * tau, tau * tau * tau]).map_err(
            |e| {
                FieldError::from_param("barrier", e, &[])
                    .with_path("barrier.time_constant_s".into())
            },
        );
    }
    let mu = required(b.mu, "barrier.mu", context)?;
    let q = required(b.q, "barrier.q", context)?;
    let gains = BarrierGains::remark4(mu, q).map_err(|e| {
        let key = if e.field() == "q" { "q" } else { "mu" };
        FieldError::from_param("barrier", e, &[]).with_path(format!("barrier.{key}"))
    })?;
    match b.mu3 {
        None => Ok(gains),
        Some(mu3) => {
            let mut m = *gains.as_array();
            m[2] = mu3;
            BarrierGains::new(m).map_err(|e| {
                FieldError::from_param("barrier", e, &[]).with_path("barrier.mu3".into())
            })
        }
    }
}

/// The model of the vehicle from `[vehicle]`, as the controllers, the firmware's parameters and
/// the certification use it: `mass_kg` and the inertia as given, without the plant's mismatch
/// scales (see [`true_plant_params`] for the simulated plant).
pub fn plant_params(v: &VehicleSection) -> QuadrotorParams {
    let [jxx, jyy, jzz] = v.inertia_kg_m2;
    let [jxy, jxz, jyz] = v.inertia_products_kg_m2;
    QuadrotorParams {
        mass_kg: v.mass_kg,
        inertia_frd_kg_m2: Matrix3::new(jxx, jxy, jxz, jxy, jyy, jyz, jxz, jyz, jzz),
        arm_length_m: v.arm_length_m,
        thrust_coefficient_n_s2: v.thrust_coefficient_n_s2,
        drag_torque_coefficient_n_m_s2: v.drag_torque_coefficient_n_m_s2,
        max_rotor_speed_rad_s: v.max_rotor_speed_rad_s,
        motor_time_constant_s: v.motor_time_constant_s,
        linear_drag_n_s_m: v.linear_drag_n_s_m,
        wind_ned_m_s: Vector3::from(v.wind_ned_m_s),
        gravity_m_s2: v.gravity_m_s2,
    }
}

/// The simulated plant's true parameters from `[vehicle]`: the model's ([`plant_params`]) with
/// the mass times `plant_mass_scale` and the whole inertia tensor (moments and products) times
/// `plant_inertia_scale`. Only [`plant_and_start`] uses them.
pub fn true_plant_params(v: &VehicleSection) -> QuadrotorParams {
    let model = plant_params(v);
    QuadrotorParams {
        mass_kg: model.mass_kg * v.plant_mass_scale,
        inertia_frd_kg_m2: model.inertia_frd_kg_m2 * v.plant_inertia_scale,
        ..model
    }
}

/// The initial attitude world_from_body (world NED from body FRD) of `[initial]`'s ZYX Euler
/// angles, as PX4 has them: R = Rz(yaw) Ry(pitch) Rx(roll).
pub fn initial_attitude(init: &InitialSection) -> UnitQuaternion<f64> {
    // nalgebra's from_euler_angles(roll, pitch, yaw) is this product (roll first, about the
    // fixed x axis, then pitch about y, then yaw about z).
    UnitQuaternion::from_euler_angles(init.roll_rad, init.pitch_rad, init.yaw_rad)
}

/// The scenario's quadrotor plant (its true parameters, [`true_plant_params`]) and its initial
/// state: at the initial position and attitude ([`initial_attitude`]), with the initial
/// velocity, zero body rate and every rotor at the plant's own hover speed. Shared with the
/// SITL plant.
pub fn plant_and_start(
    v: &VehicleSection,
    init: &InitialSection,
) -> Result<(Quadrotor, QuadrotorState), FieldError> {
    let plant = Quadrotor::new(true_plant_params(v))
        .map_err(|e| FieldError::new(format!("vehicle.{}", vehicle_key(e.field)), e.reason))?;
    let mut state = plant.hover_state(Vector3::from(init.pos_ned_m), init.yaw_rad);
    state.world_from_body = initial_attitude(init);
    state.vel_ned_m_s = Vector3::from(init.vel_ned_m_s);
    Ok((plant, state))
}

fn vehicle_key(plant_field: &str) -> &str {
    match plant_field {
        "inertia_frd_kg_m2" => "inertia_kg_m2",
        other => other,
    }
}

struct Guards {
    min_thrust_n: f64,
    max_thrust_n: f64,
    max_tilt_rad: f64,
}

fn guards(g: &GuardsSection, all_rotors_n: f64) -> Result<Guards, FieldError> {
    let max_thrust_n = match g.max_thrust_n {
        Some(x) => positive_finite("guards.max_thrust_n", x)?,
        None => all_rotors_n,
    };
    if !(g.max_tilt_deg > 0.0 && g.max_tilt_deg < 90.0) {
        return Err(FieldError::new(
            "guards.max_tilt_deg",
            format!("must be in (0, 90) (got {})", g.max_tilt_deg),
        ));
    }
    Ok(Guards {
        min_thrust_n: g.min_thrust_n,
        max_thrust_n,
        max_tilt_rad: g.max_tilt_deg.to_radians(),
    })
}

impl<'a> QuadrotorLoop<'a> {
    /// Builds the controller, mixer and plant from the scenario.
    pub fn new(scenario: &'a Scenario) -> Result<Self, FieldError> {
        let f = &scenario.file;
        let context = &format!("for airframe {}", scenario.airframe.name());
        let vehicle = f
            .vehicle
            .as_ref()
            .ok_or_else(|| FieldError::missing("vehicle", context))?;
        // The controllers' model; the plant flies with its true (possibly scaled) values.
        let params = plant_params(vehicle);
        let (plant, state) = plant_and_start(vehicle, &f.initial)?;
        let mixer = Mixer::quad_x(
            params.arm_length_m,
            params.max_rotor_thrust_n(),
            params.yaw_moment_ratio_m(),
        )
        .map_err(|e| FieldError::from_param("vehicle", e, &[]))?;
        let quad = QuadParams::new(
            params.mass_kg,
            params.inertia_frd_kg_m2,
            params.gravity_m_s2,
        )
        .map_err(|e| FieldError::from_param("vehicle", e, &[]))?;
        let g = guards(
            f.guards
                .as_ref()
                .ok_or_else(|| FieldError::missing("guards", context))?,
            4.0 * params.max_rotor_thrust_n(),
        )?;

        let controller = match scenario.airframe {
            Airframe::QuadrotorHierarchical => {
                let a = f
                    .attitude
                    .as_ref()
                    .ok_or_else(|| FieldError::missing("attitude", context))?;
                let attitude =
                    match (a.natural_frequency_rad_s, a.damping_ratio, a.k_r, a.k_omega) {
                        (Some(wn), Some(zeta), None, None) => {
                            AttitudeGains::from_bandwidth(&params.inertia_frd_kg_m2, wn, zeta)
                        }
                        (None, None, Some(kr), Some(kw)) => {
                            AttitudeGains::new(Vector3::from(kr), Vector3::from(kw))
                        }
                        _ => return Err(FieldError::new(
                            "attitude",
                            "give either natural_frequency_rad_s and damping_ratio, or k_r and \
                             k_omega",
                        )),
                    }
                    .and_then(|g| match a.max_rate_deg_s {
                        Some(deg) => g.with_max_rate(deg.to_radians()),
                        None => Ok(g),
                    })
                    .map_err(|e| {
                        FieldError::from_param(
                            "attitude",
                            e,
                            &[
                                ("natural_freq_rad_s", "natural_frequency_rad_s"),
                                ("max_rate_rad_s", "max_rate_deg_s"),
                            ],
                        )
                    })?;
                let kp = required(f.tracking.kp, "tracking.kp", context)?;
                let kd = required(f.tracking.kd, "tracking.kd", context)?;
                let mu = required(f.barrier.mu, "barrier.mu", context)?;
                validate_theorem1(mu, kp, kd)
                    .map_err(|e| FieldError::from_param("barrier", e, &[]))?;
                let config = HierarchicalConfig {
                    quad,
                    kp,
                    kd,
                    mu_s: mu,
                    blend_band_m2: f.barrier.blend_band_m2,
                    max_accel_m_s2: required(
                        f.tracking.max_nominal,
                        "tracking.max_nominal",
                        context,
                    )?,
                    max_tilt_rad: g.max_tilt_rad,
                    min_thrust_n: g.min_thrust_n,
                    max_thrust_n: g.max_thrust_n,
                    attitude,
                };
                let controller = HierarchicalController::new(config).map_err(|e| {
                    let section = match e.field() {
                        "kp" | "kd" | "max_accel_m_s2" => "tracking",
                        "min_thrust_n" | "max_thrust_n" | "max_tilt_rad" => "guards",
                        _ => "barrier",
                    };
                    FieldError::from_param(
                        section,
                        e,
                        &[
                            ("mu_s", "mu"),
                            ("max_accel_m_s2", "max_nominal"),
                            ("max_tilt_rad", "max_tilt_deg"),
                        ],
                    )
                })?;
                Controller::Hierarchical(Box::new(
                    controller
                        .with_barrier_options(scenario.safety.options)
                        .map_err(|e| FieldError::from_param("barrier", e, &[]))?,
                ))
            }
            _ => {
                let poles = required(f.tracking.poles_rad_s, "tracking.poles_rad_s", context)?;
                let tracking = ChainTracking::from_real_poles(poles).map_err(|e| {
                    let i = e.field().trim_start_matches("poles");
                    FieldError::from_param("tracking", e, &[])
                        .with_path(format!("tracking.poles_rad_s{i}"))
                })?;
                let yaw = YawTracking::from_double_pole(f.tracking.yaw_lambda_rad_s)
                    .map_err(|e| FieldError::from_param("tracking", e, &[]))?;
                let gains = dfl_gains(&f.barrier, context)?;
                let filter = BarrierFilter::new(gains, f.barrier.blend_band_m2)
                    .map_err(|e| FieldError::from_param("barrier", e, &[]))?
                    .with_options(scenario.safety.options)
                    .map_err(|e| FieldError::from_param("barrier", e, &[]))?;
                let mut limits = DflLimits::for_vehicle(&quad);
                limits.max_nominal_snap_m_s4 =
                    required(f.tracking.max_nominal, "tracking.max_nominal", context)?;
                limits.min_thrust_n = g.min_thrust_n;
                limits.max_thrust_n = g.max_thrust_n;
                limits.max_tilt_rad = g.max_tilt_rad;
                let controller =
                    DflController::new(quad, tracking, yaw, filter, limits).map_err(|e| {
                        let section = if e.field() == "max_nominal_snap_m_s4" {
                            "tracking"
                        } else {
                            "guards"
                        };
                        FieldError::from_param(
                            section,
                            e,
                            &[
                                ("max_nominal_snap_m_s4", "max_nominal"),
                                ("max_tilt_rad", "max_tilt_deg"),
                            ],
                        )
                    })?;
                let compensator = controller.engage(&rigid_body(&state));
                Controller::Dfl {
                    controller: Box::new(controller),
                    compensator,
                }
            }
        };
        let engage = match &controller {
            Controller::Hierarchical(c) => engage_geometry(c.filter()),
            Controller::Dfl { controller, .. } => engage_geometry(controller.filter()),
        };
        let d = scenario.safety.disturbance;
        let observer = match d.observer_rad_s {
            Some(bw) => {
                let mut o = DisturbanceObserver::new(bw, d.max_m_s2).map_err(|e| {
                    let key = if e.field() == "max_m_s2" {
                        "disturbance.max_accel_m_s2"
                    } else {
                        "disturbance.observer_rad_s"
                    };
                    FieldError::from_param("", e, &[]).with_path(key.into())
                })?;
                o.reset(&state.vel_ned_m_s);
                Some((o, quad))
            }
            None => None,
        };
        Ok(Self {
            scenario,
            controller,
            mixer,
            plant,
            state,
            substeps: f.run.physics_substeps as usize,
            steering: Steering::new(scenario, engage)?,
            envelope_m_s2: scenario
                .safety
                .envelope
                .map_or(f64::INFINITY, |e| e.radius_m_s2()),
            envelope_left: false,
            observer,
        })
    }

    /// The certified approach speed (docs/math.md §18.2): the outer r = 2 loop with the
    /// acceleration clipped to the envelope (hierarchical), or the 4th-order chain whose
    /// acceleration must stay inside it (DFL).
    pub fn certify(&self) -> Result<Option<Certificate<f64>>, FieldError> {
        let s = self.scenario;
        let body = rigid_body(&self.state);
        match &self.controller {
            Controller::Hierarchical(c) => safety::certify(
                &s.safety,
                &s.obstacles,
                c.filter(),
                c.tracking(),
                c.max_accel_m_s2(),
                s.dt_s,
                &[body.pos_ned_m, body.vel_ned_m_s],
                safety::StartRule::OutsideWorkingBand,
            ),
            Controller::Dfl { controller, .. } => safety::certify(
                &s.safety,
                &s.obstacles,
                controller.filter(),
                controller.tracking(),
                controller.limits().max_nominal_snap_m_s4,
                s.dt_s,
                &[
                    body.pos_ned_m,
                    body.vel_ned_m_s,
                    engaged_accel_ned_m_s2(
                        &self.state,
                        s.file.vehicle.as_ref().map_or(9.81, |v| v.gravity_m_s2),
                    ),
                    Vector3::zeros(),
                ],
                safety::StartRule::OutsideWorkingBand,
            ),
        }
    }
}

/// The acceleration the DFL controller's chain starts with (its z₃): at engagement the
/// thrust compensator holds f = m g / R₃₃ with ḟ = 0 (`DflController::engage`), so a vehicle
/// starting tilted accelerates sideways at a = −g (R₁₃, R₂₃, 0) / R₃₃ and its jerk is zero at
/// rest rates. A start whose barrier h, with this term, is below δ is refused like any start
/// inside the certified set.
fn engaged_accel_ned_m_s2(s: &QuadrotorState, gravity_m_s2: f64) -> Vector3<f64> {
    let r = s.world_from_body.to_rotation_matrix().into_inner();
    let r33 = r[(2, 2)].max(1e-3);
    -Vector3::new(r[(0, 2)], r[(1, 2)], 0.0) * (gravity_m_s2 / r33)
}

/// The plant's state as the firmware sees it.
fn rigid_body(s: &QuadrotorState) -> RigidBodyState<f64> {
    RigidBodyState {
        pos_ned_m: s.pos_ned_m,
        vel_ned_m_s: s.vel_ned_m_s,
        world_from_body: s.world_from_body,
        rate_frd_rad_s: s.rate_frd_rad_s,
    }
}

impl ClosedLoop for QuadrotorLoop<'_> {
    fn tick(&mut self, k: usize) -> Record {
        let s = self.scenario;
        let t_s = k as f64 * s.dt_s;
        let body = rigid_body(&self.state);
        let steered = self
            .steering
            .step(s, &body.pos_ned_m, self.envelope_left, t_s);
        let r = steered.sample;
        let rot = body.rotation().into_inner();
        let mut rec = Record {
            t_s,
            pos_ned_m: body.pos_ned_m.into(),
            vel_ned_m_s: body.vel_ned_m_s.into(),
            ref_pos_ned_m: r.pos_ned_m.into(),
            yaw_rad: cbfly_core::vehicle::heading_rad(&rot),
            ref_yaw_rad: r.yaw_rad,
            speed_m_s: body.vel_ned_m_s.norm(),
            tilt_deg: rot[(2, 2)].clamp(-1.0, 1.0).acos().to_degrees(),
            ..Record::default()
        };
        let disturbance = self
            .observer
            .as_ref()
            .map_or(Vector3::zeros(), |(o, _)| o.estimate_ned_m_s2());
        let command: QuadCommand<f64> = match &mut self.controller {
            Controller::Hierarchical(c) => {
                let out = c.step_with_disturbance(&body, &r, s.obstacle_slice(), &disturbance);
                rec.command_ned = out.accel_cmd_ned_m_s2.into();
                rec.nominal_ned = out.accel_nominal_ned_m_s2.into();
                rec.controller_flags = u32::from(out.flags.bits());
                rec.nominal_limited = out.flags.contains(
                    cbfly_core::control::hierarchical::HierarchicalFlags::NOMINAL_LIMITED,
                );
                // The outer loop's acceleration was cut by the tilt or thrust limit.
                use cbfly_core::control::hierarchical::HierarchicalFlags as H;
                rec.envelope_left =
                    out.flags.contains(H::TILT_LIMITED) || out.flags.contains(H::THRUST_LIMITED);
                rec.set_safety(&out.filter, &s.obstacles, &body.pos_ned_m);
                out.command
            }
            Controller::Dfl {
                controller,
                compensator,
            } => {
                let out = controller.step_with_disturbance(
                    compensator,
                    &body,
                    &r,
                    s.obstacle_slice(),
                    &disturbance,
                    s.dt_s,
                );
                rec.command_ned = out.snap_ned_m_s4.into();
                rec.nominal_ned = out.nominal_snap_ned_m_s4.into();
                rec.controller_flags = u32::from(out.flags.bits());
                rec.nominal_limited = out
                    .flags
                    .contains(cbfly_core::control::dfl::DflFlags::NOMINAL_LIMITED);
                // A guard acted, or the model's acceleration left the envelope's ball.
                use cbfly_core::control::dfl::DflFlags as D;
                rec.envelope_left = out.flags.contains(D::TILT_GUARD)
                    || out.flags.contains(D::THRUST_GUARD)
                    || (out.flat.chain[2] - disturbance).norm() > self.envelope_m_s2;
                rec.set_safety(&out.filter, &s.obstacles, &body.pos_ned_m);
                out.command
            }
        };
        let mix = self.mixer.mix_command(&command);
        if let Controller::Dfl { compensator, .. } = &mut self.controller {
            compensator.accept_applied(mix.applied_thrust_n);
        }
        rec.thrust_n = command.thrust_n;
        rec.motors = mix.motor_commands;
        rec.saturated = mix.saturated;
        rec.envelope_left |= mix.saturated;
        self.envelope_left = rec.envelope_left;
        if let Some((o, quad)) = &mut self.observer {
            let a_model = quad.thrust_accel_ned_m_s2(&rot, mix.applied_thrust_n);
            o.update(&body.vel_ned_m_s, &a_model, s.dt_s);
        }
        rec.disturbance_ned_m_s2 = disturbance.into();
        rec.set_steering(&steered);
        let truth = self.plant.true_chain(&self.state, &mix.motor_commands);
        rec.true_min_h_minus_delta_m2 = match &self.controller {
            Controller::Hierarchical(c) => {
                true_barrier_margin(c.filter(), &[truth[0], truth[1]], &s.obstacles)
            }
            Controller::Dfl { controller, .. } => {
                true_barrier_margin(controller.filter(), &truth, &s.obstacles)
            }
        };
        self.state = self
            .plant
            .step_n(&self.state, &mix.motor_commands, s.dt_s, self.substeps);
        rec
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE4: &str = include_str!("../../scenarios/example4-quadrotor-dfl.toml");

    /// Example 4 with `initial` and `vehicle` lines added at the top of those tables.
    fn example4_with(initial: &str, vehicle: &str) -> Scenario {
        let text = EXAMPLE4
            .replacen("[initial]\n", &format!("[initial]\n{initial}\n"), 1)
            .replacen("[vehicle]\n", &format!("[vehicle]\n{vehicle}\n"), 1);
        Scenario::from_toml(&text, "example4-edited.toml").unwrap()
    }

    #[test]
    fn only_the_plant_gets_the_scaled_mass_and_inertia() {
        let s = example4_with(
            "",
            "plant_mass_scale = 1.15\nplant_inertia_scale = 0.8\n\
             inertia_products_kg_m2 = [0.00002, -0.00001, 0.00003]",
        );
        let v = s.file.vehicle.as_ref().unwrap();
        let (plant, start) = plant_and_start(v, &s.file.initial).unwrap();
        let p = plant.params();
        // The plant's mass is 0.6 kg x 1.15 and its whole tensor, products too, x 0.8.
        assert!((p.mass_kg - 0.69).abs() < 1e-12, "{}", p.mass_kg);
        let model_j = Matrix3::new(
            0.0008, 0.00002, -0.00001, 0.00002, 0.0008, 0.00003, -0.00001, 0.00003, 0.0014,
        );
        assert!((p.inertia_frd_kg_m2 - model_j * 0.8).abs().max() < 1e-15);
        // Its rotors start at its own hover speed (holding 0.69 kg, not 0.6 kg).
        let hover = (0.69 * 9.81 / (4.0 * 2.0e-6_f64)).sqrt();
        assert!(start
            .rotor_speed_rad_s
            .iter()
            .all(|w| (w - hover).abs() < 1e-9));
        // The model the controllers and the certification build from stays the file's.
        let model = plant_params(v);
        assert_eq!(model.mass_kg, 0.6);
        assert_eq!(model.inertia_frd_kg_m2, model_j);
        // The firmware's parameters are the model's too.
        let fw = crate::sitl::params::firmware_params(&s).unwrap();
        let get = |name: &str| {
            fw.iter()
                .find(|(n, _)| *n == name)
                .map(|(_, x)| *x)
                .unwrap()
        };
        assert_eq!(get("VEH_MASS"), 0.6_f32);
        assert_eq!(get("VEH_JXX"), 0.0008_f32);
        assert_eq!(get("VEH_JZZ"), 0.0014_f32);
        assert_eq!(get("VEH_JXY"), 0.00002_f32);
        assert_eq!(get("VEH_JYZ"), 0.00003_f32);
    }

    #[test]
    fn the_plant_starts_at_the_zyx_euler_attitude() {
        let s = example4_with("roll_rad = 0.2\npitch_rad = -0.3", "");
        let mut init = s.file.initial.clone();
        init.yaw_rad = 0.7;
        let v = s.file.vehicle.as_ref().unwrap();
        let (_, start) = plant_and_start(v, &init).unwrap();
        // R = Rz(yaw) Ry(pitch) Rx(roll), composed here from the three elementary rotations.
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7);
        let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.3);
        let rx = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2);
        let expected = rz * ry * rx;
        assert!(start.world_from_body.angle_to(&expected) < 1e-12);
        // The body's down axis in NED has down component cos(pitch) cos(roll): an independent
        // check of the tilt.
        let down = start.world_from_body * Vector3::z();
        assert!((down.z - (-0.3_f64).cos() * 0.2_f64.cos()).abs() < 1e-12);
        // At rest, not rotating, rotors at hover: only the attitude differs from a level start.
        assert_eq!(start.rate_frd_rad_s, Vector3::zeros());
        assert_eq!(start.vel_ned_m_s, Vector3::from(init.vel_ned_m_s));
        let hover = (0.6 * 9.81 / (4.0 * 2.0e-6_f64)).sqrt();
        assert!(start
            .rotor_speed_rad_s
            .iter()
            .all(|w| (w - hover).abs() < 1e-9));
    }

    #[test]
    fn example4_with_a_heavier_plant_and_a_rolled_start_flies_clear() {
        // The controller believes 0.6 kg; the plant is 0.69 kg and starts rolled 0.2 rad. The
        // reference loop must still end with no collision and the plant outside every
        // obstacle's physical radius throughout.
        let s = example4_with("roll_rad = 0.2", "plant_mass_scale = 1.15");
        let records = crate::closed_loop::run(&s, &mut |_| {}).unwrap();
        let summary = crate::summary::summarize(&s, &records, 0.0);
        assert_eq!(summary.collisions, 0, "{summary:?}");
        assert!(
            summary.min_clearance_margin_m >= 0.0,
            "min_clearance_margin_m = {}",
            summary.min_clearance_margin_m
        );
        // The rolled start is seen in the record: the first sample is tilted ~11.5 deg.
        assert!((records[0].tilt_deg - 0.2_f64.to_degrees()).abs() < 1e-9);
    }
}
