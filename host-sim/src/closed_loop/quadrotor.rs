//! Examples 3 and 4: the core's quadrotor controllers — [`HierarchicalController`] (outer r = 2
//! filter, thrust vector, geometric attitude loop) or [`DflController`] (4th-order tracking,
//! barrier (20), DFL with its thrust compensator) — and the X-quad [`Mixer`], flying the
//! simulator's 6-DoF rigid body (RK4, rotors with thrust and drag ∝ speed², motor lag, drag,
//! wind).
//!
//! The controllers see the true rigid-body state (as the firmware will from ODOMETRY) and use
//! the scenario's mass and inertia as their model. The DFL loop feeds the thrust the mixer
//! actually applied back into the compensator (anti-windup).

use cbfly_core::barrier::{validate_theorem1, BarrierFilter, BarrierGains};
use cbfly_core::control::attitude::AttitudeGains;
use cbfly_core::control::dfl::{DflController, DflLimits, ThrustCompensator};
use cbfly_core::control::hierarchical::{HierarchicalConfig, HierarchicalController};
use cbfly_core::control::mixer::Mixer;
use cbfly_core::reference::Reference;
use cbfly_core::tracking::{ChainTracking, YawTracking};
use cbfly_core::vehicle::{QuadCommand, QuadParams, RigidBodyState};
use nalgebra::{Matrix3, Vector3};

use super::{ClosedLoop, Record};
use crate::plant::quadrotor::{Quadrotor, QuadrotorParams, QuadrotorState};
use crate::scenario::schema::{GuardsSection, InitialSection, VehicleSection};
use crate::scenario::{positive_finite, required, Airframe, FieldError, Scenario};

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
}

/// The plant's parameters from `[vehicle]`.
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

/// The scenario's quadrotor plant and its initial state: hovering at the initial position and
/// heading, with the initial velocity. Shared with the SITL plant.
pub fn plant_and_start(
    v: &VehicleSection,
    init: &InitialSection,
) -> Result<(Quadrotor, QuadrotorState), FieldError> {
    let plant = Quadrotor::new(plant_params(v))
        .map_err(|e| FieldError::new(format!("vehicle.{}", vehicle_key(e.field)), e.reason))?;
    let mut state = plant.hover_state(Vector3::from(init.pos_ned_m), init.yaw_rad);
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
                validate_theorem1(f.barrier.mu, kp, kd)
                    .map_err(|e| FieldError::from_param("barrier", e, &[]))?;
                let config = HierarchicalConfig {
                    quad,
                    kp,
                    kd,
                    mu_s: f.barrier.mu,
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
                Controller::Hierarchical(Box::new(controller))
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
                let q = required(f.barrier.q, "barrier.q", context)?;
                let gains = BarrierGains::remark4(f.barrier.mu, q).map_err(|e| {
                    let key = if e.field() == "q" { "q" } else { "mu" };
                    FieldError::from_param("barrier", e, &[]).with_path(format!("barrier.{key}"))
                })?;
                let filter = BarrierFilter::new(gains, f.barrier.blend_band_m2)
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
        Ok(Self {
            scenario,
            controller,
            mixer,
            plant,
            state,
            substeps: f.run.physics_substeps as usize,
        })
    }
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
        let r = s.reference.sample(t_s);
        let body = rigid_body(&self.state);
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
        let command: QuadCommand<f64> = match &mut self.controller {
            Controller::Hierarchical(c) => {
                let out = c.step(&body, &r, s.obstacle_slice());
                rec.command_ned = out.accel_cmd_ned_m_s2.into();
                rec.nominal_ned = out.accel_nominal_ned_m_s2.into();
                rec.controller_flags = u32::from(out.flags.bits());
                rec.nominal_limited = out.flags.contains(
                    cbfly_core::control::hierarchical::HierarchicalFlags::NOMINAL_LIMITED,
                );
                rec.set_safety(&out.filter, &s.obstacles, &body.pos_ned_m);
                out.command
            }
            Controller::Dfl {
                controller,
                compensator,
            } => {
                let out = controller.step(compensator, &body, &r, s.obstacle_slice(), s.dt_s);
                rec.command_ned = out.snap_ned_m_s4.into();
                rec.nominal_ned = out.nominal_snap_ned_m_s4.into();
                rec.controller_flags = u32::from(out.flags.bits());
                rec.nominal_limited = out
                    .flags
                    .contains(cbfly_core::control::dfl::DflFlags::NOMINAL_LIMITED);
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
        self.state = self
            .plant
            .step_n(&self.state, &mix.motor_commands, s.dt_s, self.substeps);
        rec
    }
}
