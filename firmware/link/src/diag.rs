//! The firmware's per-tick diagnostics on the wire: one DEBUG_FLOAT_ARRAY (#350, common
//! dialect) with `array_id` [`DIAG_ARRAY_ID`] and name `"cbfly.tick"`, sent on the simulator
//! link right before each HIL_ACTUATOR_CONTROLS. It carries what the controller knows and the
//! simulator cannot see: the filtered and nominal commands, the barrier's state, the reference
//! and the tick's timing. The layout is fixed by [`TickDiagnostics::to_message`].

use crate::messages::DebugFloatArray;

/// `array_id` of the tick diagnostics.
pub const DIAG_ARRAY_ID: u16 = 0xCBF1;
/// `name` of the tick diagnostics.
pub const DIAG_NAME: &[u8; 10] = b"cbfly.tick";

/// One tick's diagnostics (f32, as the firmware computes them). NaN means "not applicable".
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickDiagnostics {
    /// The filtered command at the end of the chain (acceleration m/s² or snap m/s⁴), NED.
    pub command_ned: [f32; 3],
    /// The nominal command u* (after its limit), NED.
    pub nominal_ned: [f32; 3],
    /// Whether the filter changed the command.
    pub filter_active: bool,
    /// The filter's flag bits.
    pub filter_flags: u8,
    /// σ(h) of the active obstacle.
    pub blend_weight: f32,
    /// c(u) of the active obstacle at the applied command.
    pub c_applied: f32,
    /// h of the active obstacle \[m²\] (∞ without one).
    pub active_h_m2: f32,
    /// ‖e‖ to the active obstacle \[m\] (∞ without one).
    pub active_distance_m: f32,
    /// Remark 4's guaranteed distance to the active obstacle \[m\].
    pub guaranteed_distance_m: f32,
    /// min over obstacles of h − δ \[m²\] (∞ without obstacles).
    pub min_h_minus_delta_m2: f32,
    /// Collective thrust commanded \[N\].
    pub thrust_n: f32,
    /// The airframe controller's flag bits.
    pub controller_flags: u32,
    /// ‖u*‖ was cut to its limit.
    pub nominal_limited: bool,
    /// The mixer saturated.
    pub saturated: bool,
    /// Reference position, NED \[m\].
    pub ref_pos_ned_m: [f32; 3],
    /// Reference heading \[rad\].
    pub ref_yaw_rad: f32,
    /// Commanded forward speed \[m/s\] (unicycle).
    pub speed_cmd_m_s: f32,
    /// Commanded turn rate \[rad/s\] (unicycle).
    pub turn_rate_cmd_rad_s: f32,
    /// Time the tick's computation took \[µs\] (from tick start to actuator message).
    pub compute_us: f32,
    /// Deadline misses so far (real-time mode).
    pub deadline_misses: u32,
    /// Ticks run so far.
    pub ticks: u32,
    /// Number of obstacles in the firmware's table.
    pub obstacles: u32,
    /// Index of the active obstacle in the table, −1 for none.
    pub active_obstacle: i32,
    /// The flight mode (PX4 main mode) and arming: `main_mode | 0x100 if armed`.
    pub mode: u32,
    /// Frames the firmware dropped on the simulator link so far (bad checksum, unknown id,
    /// bad header, truncated; runs of garbage count by bytes).
    pub link_errors: u32,
    /// The governor's rate of the reference's clock s (1: full speed).
    pub governor_scale: f32,
    /// The governor's flag bits (why it slows).
    pub governor_flags: u8,
    /// τ, the reference's own time \[s\].
    pub reference_time_s: f32,
    /// The vehicle left its acceleration envelope this tick (a guard, the mixer or the
    /// acceleration demand): the governor holds the reference.
    pub envelope_left: bool,
    /// The disturbance observer's estimate d̂ (wind and drag), NED \[m/s²\]; 0 without one.
    pub disturbance_ned_m_s2: [f32; 3],
}

fn b(x: bool) -> f32 {
    if x {
        1.0
    } else {
        0.0
    }
}

/// A counter as its low and high 16 bits, each exact as an f32.
fn halves(n: u32) -> [f32; 2] {
    [f32::from((n & 0xFFFF) as u16), f32::from((n >> 16) as u16)]
}

/// The counter whose 16-bit halves are `low` and `high`.
fn from_halves(low: f32, high: f32) -> u32 {
    (high as u32) << 16 | (low as u32 & 0xFFFF)
}

impl TickDiagnostics {
    /// Packs into a DEBUG_FLOAT_ARRAY stamped `time_usec`. The counters that grow without
    /// bound (ticks, deadline misses, link errors) travel as two 16-bit halves, each an f32
    /// integer below 2¹⁶ and so exact: a single f32 would stop counting at 2²⁴ ticks, 4.7 h
    /// at 1 kHz. The small integers (flags, mode, obstacle count and index) travel as one f32
    /// each.
    pub fn to_message(&self, time_usec: u64) -> DebugFloatArray {
        let mut d = [0.0f32; 58];
        d[0..3].copy_from_slice(&self.command_ned);
        d[3..6].copy_from_slice(&self.nominal_ned);
        d[6] = b(self.filter_active);
        d[7] = f32::from(self.filter_flags);
        d[8] = self.blend_weight;
        d[9] = self.c_applied;
        d[10] = self.active_h_m2;
        d[11] = self.active_distance_m;
        d[12] = self.guaranteed_distance_m;
        d[13] = self.min_h_minus_delta_m2;
        d[14] = self.thrust_n;
        d[15] = self.controller_flags as f32;
        d[16] = b(self.nominal_limited);
        d[17] = b(self.saturated);
        d[18..21].copy_from_slice(&self.ref_pos_ned_m);
        d[21] = self.ref_yaw_rad;
        d[22] = self.speed_cmd_m_s;
        d[23] = self.turn_rate_cmd_rad_s;
        d[24] = self.compute_us;
        [d[25], d[38]] = halves(self.deadline_misses);
        [d[26], d[39]] = halves(self.ticks);
        d[27] = self.obstacles as f32;
        d[28] = self.active_obstacle as f32;
        d[29] = self.mode as f32;
        [d[30], d[40]] = halves(self.link_errors);
        d[31] = self.governor_scale;
        d[32] = f32::from(self.governor_flags);
        d[33] = self.reference_time_s;
        d[34] = b(self.envelope_left);
        d[35..38].copy_from_slice(&self.disturbance_ned_m_s2);
        DebugFloatArray {
            time_usec,
            array_id: DIAG_ARRAY_ID,
            name: *DIAG_NAME,
            data: d,
        }
    }

    /// Unpacks a DEBUG_FLOAT_ARRAY; `None` unless it is the tick diagnostics.
    pub fn from_message(m: &DebugFloatArray) -> Option<Self> {
        if m.array_id != DIAG_ARRAY_ID || &m.name != DIAG_NAME {
            return None;
        }
        let d = &m.data;
        let v3 = |i: usize| [d[i], d[i + 1], d[i + 2]];
        Some(Self {
            command_ned: v3(0),
            nominal_ned: v3(3),
            filter_active: d[6] != 0.0,
            filter_flags: d[7] as u8,
            blend_weight: d[8],
            c_applied: d[9],
            active_h_m2: d[10],
            active_distance_m: d[11],
            guaranteed_distance_m: d[12],
            min_h_minus_delta_m2: d[13],
            thrust_n: d[14],
            controller_flags: d[15] as u32,
            nominal_limited: d[16] != 0.0,
            saturated: d[17] != 0.0,
            ref_pos_ned_m: v3(18),
            ref_yaw_rad: d[21],
            speed_cmd_m_s: d[22],
            turn_rate_cmd_rad_s: d[23],
            compute_us: d[24],
            deadline_misses: from_halves(d[25], d[38]),
            ticks: from_halves(d[26], d[39]),
            obstacles: d[27] as u32,
            active_obstacle: d[28] as i32,
            mode: d[29] as u32,
            link_errors: from_halves(d[30], d[40]),
            governor_scale: d[31],
            governor_flags: d[32] as u8,
            reference_time_s: d[33],
            envelope_left: d[34] != 0.0,
            disturbance_ned_m_s2: v3(35),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let t = TickDiagnostics {
            command_ned: [1.0, -2.0, 3.5],
            filter_active: true,
            filter_flags: 5,
            active_h_m2: f32::INFINITY,
            controller_flags: 0x1234,
            ticks: 35_001,
            active_obstacle: -1,
            mode: 0x104,
            governor_scale: 0.25,
            governor_flags: 3,
            reference_time_s: 12.5,
            envelope_left: true,
            disturbance_ned_m_s2: [0.5, -0.25, 0.0],
            ..Default::default()
        };
        let m = t.to_message(7);
        assert_eq!(TickDiagnostics::from_message(&m), Some(t));
        // Counters past 2²⁴ (where an f32 skips integers) come back exact.
        let big = TickDiagnostics {
            ticks: 86_400_001,
            deadline_misses: u32::MAX,
            link_errors: (1 << 24) + 1,
            ..t
        };
        assert_eq!(TickDiagnostics::from_message(&big.to_message(7)), Some(big));
        let mut other = m;
        other.array_id = 1;
        assert_eq!(TickDiagnostics::from_message(&other), None);
    }
}
