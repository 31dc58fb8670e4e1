//! The simulator side of the measured run: the frames the firmware receives, encoded as
//! cbfly-sim's lockstep encodes them (sender system 1, component 200).
//!
//! The vehicle is the DFL quadrotor of the default parameters (`CBF_AIRFRAME` 3) flying its
//! default on-board reference in AUTO.MISSION: the helix of radius 2 m about (0, 0, −1) m
//! at 0.5 rad/s, climbing at 0.5 m/s. There is no plant: the reported state moves along the
//! helix itself, level, whatever the firmware commands, so the run is the same on every
//! machine and the vehicle keeps closing on the obstacles placed ahead of it on its path —
//! the barrier filter acts (the run is a workload for the tick, not a flight).
//!
//! - Set-up, [`Scenario::setup`]: step 0 a state (ODOMETRY) at the helix's start, so the
//!   firmware's next poll runs the pre-arm check; step 1 ARM and DO_SET_MODE AUTO.MISSION
//!   (COMMAND_LONG 400 and 176).
//! - Tick k, [`Scenario::tick`], at simulator time [`T0_US`] + k·[`DT_US`]: an
//!   OBSTACLE_DISTANCE_3D for each of the scenario's spheres ([`obstacle_ned`]; 1, 8 or 32 in
//!   the measured runs, [`OBSTACLE_COUNTS`]), ODOMETRY, HIL_SENSOR last (the lockstep tick).
//!   The first tick engages the controller (build and certification).
//!
//! Every count shares the first sphere, the one the filter acts on; the others only add to
//! the work per tick (one more report to decode, one more barrier to evaluate).

use cbfly_link::consts::mav_cmd;
use cbfly_link::messages::{CommandLong, HilSensor, ObstacleDistance3d, Odometry};
use cbfly_link::{encode, Header, Message, MAX_FRAME_LEN};
use cbfly_runtime::obstacles::MAX_OBSTACLES;
use nalgebra::Vector3;

/// Simulator time of tick 0 \[µs\] (cbfly-sim's).
pub const T0_US: u64 = 1_000_000;
/// The tick period \[µs\]: the default `COM_RATE_HZ`, 1 kHz.
pub const DT_US: u64 = 1_000;
/// The obstacle counts the runs are measured with: one sphere, eight (the count the goals
/// are set for), and 32, as many as the firmware's table holds.
pub const OBSTACLE_COUNTS: [usize; 3] = [1, 8, 32];
const _: () = assert!(
    OBSTACLE_COUNTS[2] <= MAX_OBSTACLES,
    "the firmware's obstacle table holds fewer than the largest measured count"
);
/// Obstacles on the helix's circle per layer ([`obstacle_ned`]).
pub const OBSTACLES_PER_LAYER: usize = 8;
/// The height between two layers of obstacles \[m\]: more than twice the working radius
/// √`CBF_DELTA1` (1.34 m at the default), so a layer above the first never engages the filter
/// in the run.
pub const LAYER_SPACING_M: f32 = 3.0;
/// Set-up steps before tick 0.
pub const SETUP_STEPS: usize = 2;
/// The largest datagram the scenario builds \[bytes\]: one tick's frames with
/// [`MAX_OBSTACLES`] reports (40 B each) fit with room.
pub const DATAGRAM_BYTES: usize = 2048;

/// The helix of the default parameters: centre \[m\], radius \[m\], rate \[rad/s\], down rate
/// \[m/s\] (`REF_N/E/D`, `REF_AX_N`, `REF_OMEGA`, `REF_VD`).
const CENTER_NED_M: [f32; 3] = [0.0, 0.0, -1.0];
const RADIUS_M: f32 = 2.0;
const OMEGA_RAD_S: f32 = 0.5;
const DOWN_RATE_M_S: f32 = -0.5;

/// MAV_FRAME_LOCAL_NED.
const FRAME_LOCAL_NED: u8 = 1;
/// cbfly-sim's MAVLink identity on the simulator link.
const SENDER: (u8, u8) = (1, 200);

/// One datagram's bytes.
pub struct Datagram {
    buf: [u8; DATAGRAM_BYTES],
    len: usize,
    sequence: u8,
}

impl Default for Datagram {
    fn default() -> Self {
        Self::new()
    }
}

impl Datagram {
    /// Empty.
    pub const fn new() -> Self {
        Self {
            buf: [0; DATAGRAM_BYTES],
            len: 0,
            sequence: 0,
        }
    }

    /// The encoded frames.
    pub fn bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }

    /// Empties it (the sequence number goes on).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Encodes `m` at the end.
    ///
    /// # Panics
    /// When the frame does not fit ([`DATAGRAM_BYTES`]).
    pub fn push<M: Message>(&mut self, m: &M) {
        let mut frame = [0u8; MAX_FRAME_LEN];
        let header = Header {
            system_id: SENDER.0,
            component_id: SENDER.1,
            sequence: self.sequence,
        };
        let n = encode(header, m, &mut frame);
        self.buf[self.len..self.len + n].copy_from_slice(&frame[..n]);
        self.len += n;
        self.sequence = self.sequence.wrapping_add(1);
    }
}

/// The vehicle's position \[m\] and velocity \[m/s\] (NED) at `t_s` on the helix.
pub fn helix_ned(t_s: f32) -> (Vector3<f32>, Vector3<f32>) {
    let a = OMEGA_RAD_S * t_s;
    let (s, c) = (libm::sinf(a), libm::cosf(a));
    let pos = Vector3::new(
        CENTER_NED_M[0] + RADIUS_M * c,
        CENTER_NED_M[1] + RADIUS_M * s,
        CENTER_NED_M[2] + DOWN_RATE_M_S * t_s,
    );
    let speed = RADIUS_M * OMEGA_RAD_S;
    (pos, Vector3::new(-speed * s, speed * c, DOWN_RATE_M_S))
}

/// Obstacle `i`'s centre (NED \[m\]): in layers of [`OBSTACLES_PER_LAYER`] on the helix's
/// circle ahead of the start, from 1.1 rad on, 0.6 rad apart, alternately 0.3 m outside and
/// inside it; the first layer at the height the vehicle has at the start, each next one
/// [`LAYER_SPACING_M`] higher (where the helix climbs to). The first is about 2.3 m ahead:
/// the filter acts from about tick 220 on.
pub fn obstacle_ned(i: usize) -> Vector3<f32> {
    let layer = (i / OBSTACLES_PER_LAYER) as f32;
    let i = i % OBSTACLES_PER_LAYER;
    let a = 1.1 + 0.6 * i as f32;
    let r = if i.is_multiple_of(2) {
        RADIUS_M + 0.3
    } else {
        RADIUS_M - 0.3
    };
    Vector3::new(
        CENTER_NED_M[0] + r * libm::cosf(a),
        CENTER_NED_M[1] + r * libm::sinf(a),
        CENTER_NED_M[2] - LAYER_SPACING_M * layer,
    )
}

/// Simulator time of tick `k` \[µs\].
pub fn tick_time_us(k: u32) -> u64 {
    T0_US + u64::from(k) * DT_US
}

fn odometry(time_usec: u64, t_s: f32) -> Odometry {
    let (p, v) = helix_ned(t_s);
    Odometry {
        time_usec,
        x: p.x,
        y: p.y,
        z: p.z,
        q: [1.0, 0.0, 0.0, 0.0],
        vx: v.x,
        vy: v.y,
        vz: v.z,
        frame_id: FRAME_LOCAL_NED,
        child_frame_id: FRAME_LOCAL_NED,
        quality: 100,
        ..Default::default()
    }
}

fn command(command: u16, params: [f32; 3]) -> CommandLong {
    CommandLong {
        target_system: 1,
        target_component: 1,
        command,
        param1: params[0],
        param2: params[1],
        param3: params[2],
        ..Default::default()
    }
}

/// The simulator's frames.
pub struct Scenario {
    datagram: Datagram,
    obstacles: usize,
}

impl Scenario {
    /// Before anything is sent, with `obstacles` spheres reported each tick.
    ///
    /// # Panics
    /// When `obstacles` is more than the firmware's table holds ([`MAX_OBSTACLES`]).
    pub const fn new(obstacles: usize) -> Self {
        assert!(
            obstacles <= MAX_OBSTACLES,
            "more obstacles than the firmware's table holds"
        );
        Self {
            datagram: Datagram::new(),
            obstacles,
        }
    }

    /// The spheres reported each tick.
    pub const fn obstacles(&self) -> usize {
        self.obstacles
    }

    /// Set-up step `step` (< [`SETUP_STEPS`]): its datagram and its monotonic time \[µs\].
    pub fn setup(&mut self, step: usize) -> (&[u8], u64) {
        let d = &mut self.datagram;
        d.clear();
        let now_us = T0_US - (SETUP_STEPS - step) as u64 * DT_US;
        match step {
            0 => d.push(&odometry(now_us, 0.0)),
            _ => {
                d.push(&command(mav_cmd::COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0]));
                // DO_SET_MODE: custom mode, AUTO (4), MISSION (4).
                d.push(&command(mav_cmd::DO_SET_MODE, [1.0, 4.0, 4.0]));
            }
        }
        (d.bytes(), now_us)
    }

    /// Tick `k`'s datagram and its simulator time \[µs\].
    pub fn tick(&mut self, k: u32) -> (&[u8], u64) {
        let d = &mut self.datagram;
        d.clear();
        let t_us = tick_time_us(k);
        let t_s = k as f32 * (DT_US as f32 * 1e-6);
        for i in 0..self.obstacles {
            let c = obstacle_ned(i);
            d.push(&ObstacleDistance3d {
                time_boot_ms: (t_us / 1000) as u32,
                x: c.x,
                y: c.y,
                z: c.z,
                min_distance: 0.0,
                max_distance: f32::MAX,
                obstacle_id: i as u16,
                sensor_type: 4,
                frame: FRAME_LOCAL_NED,
            });
        }
        d.push(&odometry(t_us, t_s));
        d.push(&HilSensor {
            time_usec: t_us,
            zacc: -9.81,
            id: 0,
            ..Default::default()
        });
        (d.bytes(), t_us)
    }
}
