//! The simulated vehicle on the simulator side of the SITL link: the same plants as the
//! reference loops ([`crate::closed_loop`]), started in the same state, driven by the
//! firmware's HIL_ACTUATOR_CONTROLS (channel meaning per airframe as in
//! `cbfly_runtime::flight`), and read out as the [`TrueState`] the sensor messages are built
//! from. `cbfly-sim sitl` starts a quadrotor landed at home instead, standing on the ground
//! ([`SitlPlant::landed_at_home`], [`crate::plant::ground`]).

use nalgebra::{UnitQuaternion, Vector3};

use super::sensors::{TrueState, STANDARD_GRAVITY_M_S2};
use crate::closed_loop::Record;
use crate::closed_loop::{quadrotor, unicycle};
use crate::plant::double_integrator::{DoubleIntegrator, PointMassState};
use crate::plant::ground::GroundPlane;
use crate::plant::quadrotor::{Quadrotor, QuadrotorState};
use crate::plant::unicycle::{Unicycle, UnicycleInput, UnicycleState};
use crate::scenario::{Airframe, FieldError, Scenario};

/// One airframe's plant and state.
#[allow(clippy::large_enum_variant)] // one per run
pub enum SitlPlant {
    /// Example 1; the actuators give at most `max_accel_m_s2` (∞ without `[point_mass]`).
    PointMass {
        /// The state.
        state: PointMassState,
        /// The actuators' limit \[m/s²\].
        max_accel_m_s2: f64,
    },
    /// Example 2 (the speed is the last commanded one).
    Unicycle {
        /// The plant.
        plant: Unicycle,
        /// Its state.
        state: UnicycleState,
        /// The last commanded speed \[m/s\].
        speed_m_s: f64,
        /// The last commanded turn rate \[rad/s\].
        turn_rate_rad_s: f64,
        /// RK4 steps per control period.
        substeps: usize,
    },
    /// Examples 3 and 4.
    Quadrotor {
        /// The plant.
        plant: Quadrotor,
        /// Its state.
        state: QuadrotorState,
        /// RK4 steps per control period.
        substeps: usize,
        /// The last motor commands.
        motors: [f64; 4],
    },
}

impl SitlPlant {
    /// The plant in the scenario's initial state.
    pub fn new(s: &Scenario) -> Result<Self, FieldError> {
        let init = &s.file.initial;
        Ok(match s.airframe {
            Airframe::PointMass => Self::PointMass {
                state: PointMassState {
                    pos_ned_m: Vector3::from(init.pos_ned_m),
                    vel_ned_m_s: Vector3::from(init.vel_ned_m_s),
                },
                max_accel_m_s2: s
                    .file
                    .point_mass
                    .as_ref()
                    .map_or(f64::INFINITY, |p| p.max_accel_m_s2),
            },
            Airframe::Unicycle => {
                let u = s
                    .file
                    .unicycle
                    .as_ref()
                    .ok_or_else(|| FieldError::missing("unicycle", "for airframe unicycle"))?;
                let (plant, state, speed_m_s) = unicycle::plant_and_start(s, u)?;
                Self::Unicycle {
                    plant,
                    state,
                    speed_m_s,
                    turn_rate_rad_s: 0.0,
                    substeps: s.file.run.physics_substeps as usize,
                }
            }
            Airframe::QuadrotorHierarchical | Airframe::QuadrotorDfl => {
                let v = s
                    .file
                    .vehicle
                    .as_ref()
                    .ok_or_else(|| FieldError::missing("vehicle", "for a quadrotor"))?;
                let (plant, state) = quadrotor::plant_and_start(v, &s.file.initial)?;
                // The commands that hold the rotors at their starting (hover) speed: the
                // true chain of the first record, before the firmware's first command, is
                // then the hovering vehicle's, not one whose rotors are commanded to stop.
                let max = v.max_rotor_speed_rad_s;
                let motors = state.rotor_speed_rad_s.map(|w| w / max);
                Self::Quadrotor {
                    plant,
                    state,
                    substeps: s.file.run.physics_substeps as usize,
                    motors,
                }
            }
        })
    }

    /// The scenario's quadrotor landed at PX4 SITL's home: at the local origin, level, nose
    /// north, at rest with the rotors stopped, on the ground plane z = 0 (the scenario's
    /// initial state is not used). Refuses any other airframe, naming `airframe`.
    pub fn landed_at_home(s: &Scenario) -> Result<Self, FieldError> {
        if !s.airframe.is_quadrotor() {
            return Err(FieldError::new(
                "airframe",
                format!(
                    "{}: only a quadrotor (quadrotor-dfl or quadrotor-hierarchical) can start \
                     landed",
                    s.airframe.name()
                ),
            ));
        }
        let v = s
            .file
            .vehicle
            .as_ref()
            .ok_or_else(|| FieldError::missing("vehicle", "for a quadrotor"))?;
        let (plant, _) = quadrotor::plant_and_start(v, &s.file.initial)?;
        Ok(Self::Quadrotor {
            plant: plant.with_ground(GroundPlane::HOME),
            state: QuadrotorState::at_rest(Vector3::zeros()),
            substeps: s.file.run.physics_substeps as usize,
            motors: [0.0; 4],
        })
    }

    /// The true state at `time_usec`.
    pub fn true_state(&self, time_usec: u64) -> TrueState {
        let level = [1.0, 0.0, 0.0, 0.0];
        match self {
            Self::PointMass { state: s, .. } => TrueState {
                time_usec,
                pos_ned_m: s.pos_ned_m.into(),
                vel_ned_m_s: s.vel_ned_m_s.into(),
                world_from_body: level,
                rate_frd_rad_s: [0.0; 3],
                specific_force_frd_m_s2: [0.0, 0.0, -STANDARD_GRAVITY_M_S2],
            },
            Self::Unicycle {
                state,
                speed_m_s,
                turn_rate_rad_s,
                ..
            } => {
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), state.heading_rad);
                let (s, c) = state.heading_rad.sin_cos();
                TrueState {
                    time_usec,
                    pos_ned_m: state.pos_ned_m().into(),
                    vel_ned_m_s: [speed_m_s * c, speed_m_s * s, 0.0],
                    world_from_body: [q.w, q.i, q.j, q.k],
                    rate_frd_rad_s: [0.0, 0.0, *turn_rate_rad_s],
                    specific_force_frd_m_s2: [0.0, 0.0, -STANDARD_GRAVITY_M_S2],
                }
            }
            Self::Quadrotor { plant, state, .. } => {
                let q = state.world_from_body;
                TrueState {
                    time_usec,
                    pos_ned_m: state.pos_ned_m.into(),
                    vel_ned_m_s: state.vel_ned_m_s.into(),
                    world_from_body: [q.w, q.i, q.j, q.k],
                    rate_frd_rad_s: state.rate_frd_rad_s.into(),
                    specific_force_frd_m_s2: plant.specific_force_frd_m_s2(state).into(),
                }
            }
        }
    }

    /// Applies actuator channels for one control period `dt_s`.
    pub fn step(&mut self, controls: &[f32; 16], dt_s: f64) {
        match self {
            Self::PointMass {
                state,
                max_accel_m_s2,
            } => {
                let a = Vector3::new(
                    f64::from(controls[0]),
                    f64::from(controls[1]),
                    f64::from(controls[2]),
                );
                let (a, _) = cbfly_core::tracking::clamp_norm(a, *max_accel_m_s2);
                *state = DoubleIntegrator.step(state, &a, dt_s);
            }
            Self::Unicycle {
                plant,
                state,
                speed_m_s,
                turn_rate_rad_s,
                substeps,
            } => {
                let input = UnicycleInput {
                    speed_m_s: f64::from(controls[0]),
                    turn_rate_rad_s: f64::from(controls[1]),
                };
                *speed_m_s = input.speed_m_s;
                *turn_rate_rad_s = input.turn_rate_rad_s;
                // As the reference loop: `substeps` RK4 steps per control period.
                let h = dt_s / *substeps as f64;
                for _ in 0..*substeps {
                    *state = plant.step(state, &input, h);
                }
            }
            Self::Quadrotor {
                plant,
                state,
                substeps,
                motors,
            } => {
                *motors = core::array::from_fn(|i| f64::from(controls[i]));
                *state = plant.step_n(state, motors, dt_s, *substeps);
            }
        }
    }

    /// The record fields the plant knows (the firmware's go in by the bridge).
    /// The true chain (p, v, v̇, v̈) for judging the barrier on the plant's truth: the
    /// quadrotor's from its rotors ([`Quadrotor::true_chain`]) with the last motor commands;
    /// position and velocity (higher terms zero, unused at r = 2) for the others.
    pub fn true_chain(&self) -> [Vector3<f64>; 4] {
        match self {
            Self::Quadrotor {
                plant,
                state,
                motors,
                ..
            } => plant.true_chain(state, motors),
            _ => {
                let st = self.true_state(0);
                [
                    Vector3::from(st.pos_ned_m),
                    Vector3::from(st.vel_ned_m_s),
                    Vector3::zeros(),
                    Vector3::zeros(),
                ]
            }
        }
    }

    /// The record of the plant's side of a tick.
    pub fn record(&self, t_s: f64) -> Record {
        let st = self.true_state(0);
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            st.world_from_body[0],
            st.world_from_body[1],
            st.world_from_body[2],
            st.world_from_body[3],
        ));
        let rot = q.to_rotation_matrix().into_inner();
        let v = Vector3::from(st.vel_ned_m_s);
        let mut r = Record {
            t_s,
            pos_ned_m: st.pos_ned_m,
            vel_ned_m_s: st.vel_ned_m_s,
            yaw_rad: cbfly_core::vehicle::heading_rad(&rot),
            speed_m_s: v.norm(),
            ..Record::default()
        };
        if let Self::Quadrotor { .. } = self {
            r.tilt_deg = rot[(2, 2)].clamp(-1.0, 1.0).acos().to_degrees();
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE4: &str = include_str!("../../scenarios/example4-quadrotor-dfl.toml");

    #[test]
    fn the_sitl_quadrotor_has_the_true_mass_and_the_initial_attitude() {
        let text = EXAMPLE4
            .replacen(
                "[initial]\n",
                "[initial]\nroll_rad = -0.25\npitch_rad = 0.1\n",
                1,
            )
            .replacen(
                "[vehicle]\n",
                "[vehicle]\nplant_mass_scale = 0.9\nplant_inertia_scale = 1.3\n",
                1,
            );
        let s = Scenario::from_toml(&text, "t.toml").unwrap();
        let plant = SitlPlant::new(&s).unwrap();
        let SitlPlant::Quadrotor {
            plant: quad, state, ..
        } = &plant
        else {
            panic!("example 4 is a quadrotor");
        };
        // The simulated body is 0.6 kg x 0.9 with J_zz = 0.0014 x 1.3.
        assert!((quad.params().mass_kg - 0.54).abs() < 1e-12);
        assert!((quad.params().inertia_frd_kg_m2[(2, 2)] - 0.00182).abs() < 1e-15);
        // The attitude the firmware is told about is Rz(0) Ry(0.1) Rx(-0.25).
        let expected = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.1)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -0.25);
        let q = plant.true_state(0).world_from_body;
        let got =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
        assert!(got.angle_to(&expected) < 1e-12);
        assert!(state.world_from_body.angle_to(&expected) < 1e-12);
    }
}
