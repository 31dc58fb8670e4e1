//! Example 2's loop: the core's [`UnicycleController`] (DFL through the speed extension + PD +
//! filter (9)) driving the simulator's unicycle (RK4), which applies the same speed and
//! turn-rate limits as physical ones.

use cbfly_core::barrier::Certificate;
use cbfly_core::control::unicycle::{
    SpeedCompensator, UnicycleController, UnicycleLimits, UnicyclePose,
};
use nalgebra::Vector3;

use super::point_mass::second_order_parts;
use super::{engage_geometry, true_barrier_margin, ClosedLoop, Record, Steering};
use crate::plant::unicycle::{Unicycle, UnicycleInput, UnicycleParams, UnicycleState};
use crate::scenario::schema::UnicycleSection;
use crate::scenario::{safety, FieldError, Scenario};

/// The scenario's unicycle plant, its initial state, and its initial speed (the initial
/// velocity's component along the heading). Shared with the SITL plant.
pub fn plant_and_start(
    scenario: &Scenario,
    section: &UnicycleSection,
) -> Result<(Unicycle, UnicycleState, f64), FieldError> {
    let plant = Unicycle::new(UnicycleParams {
        max_speed_m_s: Some(section.max_speed_m_s),
        max_turn_rate_rad_s: Some(section.max_turn_rate_rad_s),
    })
    .map_err(|e| FieldError::new(format!("unicycle.{}", e.field), e.reason))?;
    let init = &scenario.file.initial;
    let heading = init.yaw_rad;
    let v0 = Vector3::from(init.vel_ned_m_s);
    let speed0 = v0.x * heading.cos() + v0.y * heading.sin();
    let state = UnicycleState::new(init.pos_ned_m[0], init.pos_ned_m[1], heading);
    Ok((plant, state, speed0))
}

/// The unicycle closed loop.
pub struct UnicycleLoop<'a> {
    scenario: &'a Scenario,
    controller: UnicycleController<f64>,
    compensator: SpeedCompensator<f64>,
    plant: Unicycle,
    state: UnicycleState,
    substeps: usize,
    limit: f64,
    steering: Steering,
    envelope_left: bool,
}

impl<'a> UnicycleLoop<'a> {
    /// Builds the controller and the plant from the scenario.
    pub fn new(scenario: &'a Scenario) -> Result<Self, FieldError> {
        let (tracking, filter, limit) = second_order_parts(scenario)?;
        let section = scenario
            .file
            .unicycle
            .as_ref()
            .ok_or_else(|| FieldError::missing("unicycle", "for airframe unicycle"))?;
        let controller = UnicycleController::new(
            tracking,
            filter,
            UnicycleLimits {
                min_speed_m_s: section.min_speed_m_s,
                max_speed_m_s: section.max_speed_m_s,
                max_turn_rate_rad_s: section.max_turn_rate_rad_s,
                max_nominal_accel_m_s2: limit,
            },
        )
        .map_err(|e| FieldError::from_param("unicycle", e, &[]))?;
        let (plant, state, speed0) = plant_and_start(scenario, section)?;
        Ok(Self {
            scenario,
            controller,
            compensator: SpeedCompensator::new(speed0),
            plant,
            state,
            substeps: scenario.file.run.physics_substeps as usize,
            limit,
            steering: Steering::new(scenario, engage_geometry(&filter))?,
            envelope_left: false,
        })
    }

    /// The certified approach speed of the unicycle's r = 2 filter (docs/math.md §18.2); the
    /// model has no acceleration limit, so it is set by the filter and the governor alone.
    pub fn certify(&self) -> Result<Option<Certificate<f64>>, FieldError> {
        let pose = UnicyclePose {
            pos_ned_m: self.state.pos_ned_m(),
            heading_rad: self.state.heading_rad,
        };
        safety::certify(
            &self.scenario.safety,
            &self.scenario.obstacles,
            self.controller.filter(),
            self.controller.tracking(),
            self.limit,
            self.scenario.dt_s,
            &UnicycleController::chain(&pose, &self.compensator),
            safety::StartRule::OutsideWorkingBand,
        )
    }
}

impl ClosedLoop for UnicycleLoop<'_> {
    fn tick(&mut self, k: usize) -> Record {
        let s = self.scenario;
        let t_s = k as f64 * s.dt_s;
        let pose = UnicyclePose {
            pos_ned_m: self.state.pos_ned_m(),
            heading_rad: self.state.heading_rad,
        };
        let z = UnicycleController::chain(&pose, &self.compensator);
        let steered = self.steering.step(s, &z[0], self.envelope_left, t_s);
        let r = steered.sample;
        let out =
            self.controller
                .step(&mut self.compensator, &pose, &r, s.obstacle_slice(), s.dt_s);
        let input = UnicycleInput {
            speed_m_s: out.speed_m_s,
            turn_rate_rad_s: out.turn_rate_rad_s,
        };
        let mut rec = Record {
            t_s,
            pos_ned_m: z[0].into(),
            vel_ned_m_s: z[1].into(),
            ref_pos_ned_m: [r.pos_ned_m.x, r.pos_ned_m.y, 0.0],
            yaw_rad: pose.heading_rad,
            ref_yaw_rad: r.yaw_rad,
            command_ned: out.accel_ned_m_s2.into(),
            speed_m_s: out.speed_m_s,
            turn_rate_rad_s: out.turn_rate_rad_s,
            controller_flags: u32::from(out.flags.bits()),
            nominal_limited: out
                .flags
                .contains(cbfly_core::control::unicycle::UnicycleFlags::NOMINAL_LIMITED),
            true_min_h_minus_delta_m2: true_barrier_margin(
                self.controller.filter(),
                &z,
                &s.obstacles,
            ),
            ..Record::default()
        };
        rec.set_steering(&steered);
        rec.set_safety(&out.filter, &s.obstacles, &z[0]);
        let h = s.dt_s / self.substeps as f64;
        for _ in 0..self.substeps {
            self.state = self.plant.step(&self.state, &input, h);
        }
        rec
    }
}
