//! The firmware's f32 control loop closed around the simulator's plant in one thread, without
//! MAVLink or any transport: the runtime's flight controller (`cbfly_runtime::flight::Flight`,
//! what the firmware's tick runs in Mission mode: the on-board reference through the governor,
//! the airframe's law with its barrier filter, the mixer) built from the scenario's firmware
//! parameters (what the SITL set-up uploads), stepping the same plant the SITL transports step
//! ([`SitlPlant`]). The vehicle state is the plant's truth rounded to f32, as ODOMETRY carries
//! it; the obstacles are the scenario's, all of them known from the start (over MAVLink the
//! spheres arrive from the obstacle sensor within its range).

use cbfly_core::barrier::Obstacle;
use cbfly_core::reference::ReferenceSample;
use cbfly_runtime::flight::{onboard_reference, BodyState, Flight, OnboardReference};
use cbfly_runtime::params::Params;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::scenario::Scenario;
use crate::sitl::params::firmware_params;
use crate::sitl::plant::SitlPlant;
use crate::sitl::sensors::TrueState;

/// The firmware's parameter table for `s`, as the SITL set-up uploads it.
pub fn params_for(s: &Scenario) -> Result<Params, String> {
    let mut p = Params::new();
    let list = firmware_params(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
    for (name, value) in list {
        let index = Params::index_of(name.as_bytes())
            .ok_or_else(|| format!("the firmware has no parameter {name}"))?;
        p.set(index, value)
            .map_err(|e| format!("{name} = {value}: {}", e.reason()))?;
    }
    Ok(p)
}

/// The body state the firmware reads (ODOMETRY's fields, in f32) from the plant's truth.
pub fn body_state(t: &TrueState) -> BodyState {
    let f = |v: [f64; 3]| Vector3::new(v[0] as f32, v[1] as f32, v[2] as f32);
    let [w, i, j, k] = t.world_from_body.map(|x| x as f32);
    BodyState {
        pos_ned_m: f(t.pos_ned_m),
        vel_ned_m_s: f(t.vel_ned_m_s),
        world_from_body: UnitQuaternion::from_quaternion(Quaternion::new(w, i, j, k)),
        rate_frd_rad_s: f(t.rate_frd_rad_s),
    }
}

/// The scenario's obstacles in f32.
pub fn obstacles_f32(s: &Scenario) -> Result<Vec<Obstacle<f32>>, String> {
    s.obstacles
        .iter()
        .map(|o| {
            let b = &o.obstacle;
            Obstacle::new(
                b.shape(),
                b.center_ned_m().cast::<f32>(),
                b.delta_m2() as f32,
                b.delta1_m2() as f32,
            )
            .map_err(|e| format!("obstacle: {e}"))
        })
        .collect()
}

/// What the controller saw and did on one tick (for replaying its inputs).
#[derive(Debug, Clone, Copy)]
pub struct TickInputs {
    /// The vehicle state.
    pub state: BodyState,
    /// The governed reference sample.
    pub reference: ReferenceSample<f32>,
    /// The barrier filter changed the command.
    pub filter_active: bool,
}

/// The loop (module header).
pub struct FirmwareLoop {
    flight: Flight,
    reference: OnboardReference,
    obstacles: Vec<Obstacle<f32>>,
    plant: SitlPlant,
    dt_us: u64,
    dt_s: f32,
    plant_dt_s: f64,
}

impl FirmwareLoop {
    /// Builds the controller (and certifies it, as the firmware does before it arms) and the
    /// plant in the scenario's initial state.
    pub fn new(s: &Scenario) -> Result<Self, String> {
        let p = params_for(s)?;
        let plant = SitlPlant::new(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
        let body = body_state(&plant.true_state(0));
        let reference = onboard_reference(&p).map_err(|e| e.to_string())?;
        let mut flight = Flight::new(&p, &body, &reference).map_err(|e| e.to_string())?;
        let obstacles = obstacles_f32(s)?;
        let mut classes: Vec<(f32, f32)> = Vec::new();
        for o in &obstacles {
            let c = (o.delta_m2(), o.delta1_m2());
            if !classes.contains(&c) {
                classes.push(c);
            }
        }
        let dt_us = (s.dt_s * 1e6).round() as u64;
        let dt_s = (dt_us as f64 * 1e-6) as f32;
        flight
            .certify(&classes, &reference, dt_s)
            .map_err(|e| e.to_string())?;
        Ok(Self {
            flight,
            reference,
            obstacles,
            plant,
            dt_us,
            dt_s,
            plant_dt_s: s.dt_s,
        })
    }

    /// Runs tick `k` (time k·dt) and advances the plant by dt.
    #[inline]
    pub fn tick(&mut self, k: u64) -> TickInputs {
        let body = body_state(&self.plant.true_state(0));
        let t_s = (k * self.dt_us) as f32 * 1e-6;
        let steered = self.flight.steer(
            &self.reference,
            &body.pos_ned_m,
            &self.obstacles,
            t_s,
            self.dt_s,
        );
        let out = self
            .flight
            .step(&body, &steered.sample, &self.obstacles, self.dt_s);
        self.plant.step(&out.controls, self.plant_dt_s);
        TickInputs {
            state: body,
            reference: steered.sample,
            filter_active: out.diag.filter_active,
        }
    }

    /// The plant's position \[m\].
    pub fn pos_ned_m(&self) -> Vector3<f64> {
        Vector3::from(self.plant.true_state(0).pos_ned_m)
    }
}
