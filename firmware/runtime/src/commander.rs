//! The commander: arming, flight mode, landed state and failsafes, as a pure state machine
//! with PX4's semantics and mode encoding (PX4's `px4_custom_mode.h`: HEARTBEAT
//! `custom_mode` = main << 16 | sub << 24), so MAVSDK, QGroundControl and pymavlink read it as
//! they read PX4 (docs/interop.md §3).
//!
//! - **Modes**: AUTO.LOITER ("Hold", 4/3) brakes and hovers where it is, and is the mode after
//!   boot, after a take-off and after a failsafe; AUTO.TAKEOFF (4/2) climbs to the take-off
//!   altitude, then holds; AUTO.LAND (4/6) descends, and disarms once the land detector says
//!   the vehicle is down; OFFBOARD (6) follows SET_POSITION_TARGET_LOCAL_NED, and is accepted
//!   only while setpoints stream; AUTO.MISSION (4/4) flies the on-board reference (`REF_*`).
//! - **Arming** needs a vehicle state (the caller also runs the pre-arm configuration check).
//!   Disarming in the air is refused unless forced (MAVSDK's `kill`, p2 = 21196).
//! - **Failsafes**: offboard loss (no setpoint for `COM_OF_LOSS_T` while in OFFBOARD) switches
//!   to the `COM_OBL_RC_ACT` action (Hold or Land); state loss (no ODOMETRY for
//!   `COM_STATE_LOSS`) stops the motors, disarms and waits for a simulator.
//!
//! Everything here is decided from the inputs passed in; no clock, no I/O.

use core::fmt;

/// PX4 main modes used here.
pub mod main_mode {
    /// AUTO.
    pub const AUTO: u8 = 4;
    /// OFFBOARD.
    pub const OFFBOARD: u8 = 6;
}

/// PX4 AUTO sub-modes used here.
pub mod auto_sub_mode {
    /// AUTO.TAKEOFF.
    pub const TAKEOFF: u8 = 2;
    /// AUTO.LOITER ("Hold").
    pub const LOITER: u8 = 3;
    /// AUTO.MISSION.
    pub const MISSION: u8 = 4;
    /// AUTO.LAND.
    pub const LAND: u8 = 6;
}

/// The flight modes the firmware has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Brake and hover where the mode was entered.
    Hold,
    /// Climb to the take-off altitude.
    Takeoff,
    /// Descend and land.
    Land,
    /// Follow offboard setpoints.
    Offboard,
    /// Fly the on-board reference.
    Mission,
}

impl Mode {
    /// PX4's (main, sub).
    pub fn px4(self) -> (u8, u8) {
        match self {
            Self::Hold => (main_mode::AUTO, auto_sub_mode::LOITER),
            Self::Takeoff => (main_mode::AUTO, auto_sub_mode::TAKEOFF),
            Self::Land => (main_mode::AUTO, auto_sub_mode::LAND),
            Self::Offboard => (main_mode::OFFBOARD, 0),
            Self::Mission => (main_mode::AUTO, auto_sub_mode::MISSION),
        }
    }

    /// HEARTBEAT `custom_mode`.
    pub fn custom_mode(self) -> u32 {
        let (main, sub) = self.px4();
        (u32::from(main) << 16) | (u32::from(sub) << 24)
    }

    /// From PX4's (main, sub), as DO_SET_MODE and SET_MODE carry them; `None` for a mode this
    /// firmware does not have.
    pub fn from_px4(main: u8, sub: u8) -> Option<Self> {
        match (main, sub) {
            (main_mode::AUTO, auto_sub_mode::LOITER) => Some(Self::Hold),
            (main_mode::AUTO, auto_sub_mode::TAKEOFF) => Some(Self::Takeoff),
            (main_mode::AUTO, auto_sub_mode::LAND) => Some(Self::Land),
            (main_mode::AUTO, auto_sub_mode::MISSION) => Some(Self::Mission),
            (main_mode::OFFBOARD, _) => Some(Self::Offboard),
            _ => None,
        }
    }

    /// The mode's name, as PX4 and QGroundControl show it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hold => "Hold",
            Self::Takeoff => "Takeoff",
            Self::Land => "Land",
            Self::Offboard => "Offboard",
            Self::Mission => "Mission",
        }
    }
}

/// What the offboard-loss failsafe does (`COM_OBL_RC_ACT`, PX4's values).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossAction {
    /// 4: land.
    Land,
    /// 5: hold.
    Hold,
}

impl LossAction {
    /// From `COM_OBL_RC_ACT`; `None` for PX4 actions this firmware does not have (it has no
    /// RC, no return and no manual modes).
    pub fn from_param(v: i32) -> Option<Self> {
        match v {
            4 => Some(Self::Land),
            5 => Some(Self::Hold),
            _ => None,
        }
    }

    fn mode(self) -> Mode {
        match self {
            Self::Land => Mode::Land,
            Self::Hold => Mode::Hold,
        }
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandError {
    /// No vehicle state yet (or it was lost).
    NoState,
    /// Disarming in the air without force.
    InAir,
    /// The command needs the vehicle armed.
    Disarmed,
    /// OFFBOARD without a setpoint stream.
    NoSetpoints,
    /// Already on the ground.
    Landed,
}

impl CommandError {
    /// The MAV_RESULT the command is answered with.
    pub fn result(self) -> u8 {
        use cbfly_link::consts::mav_result;
        match self {
            Self::NoSetpoints | Self::NoState => mav_result::TEMPORARILY_REJECTED,
            _ => mav_result::DENIED,
        }
    }
}

impl fmt::Display for CommandError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::NoState => "no vehicle state",
            Self::InAir => "in the air (force to kill)",
            Self::Disarmed => "not armed",
            Self::NoSetpoints => "no offboard setpoint stream",
            Self::Landed => "already landed",
        })
    }
}

/// What changed on a tick, for the autopilot to report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Offboard setpoints stopped: the failsafe switched to this mode.
    OffboardLost(Mode),
    /// The take-off altitude was reached: holding.
    TakeoffDone,
    /// The land detector saw the vehicle down: disarmed.
    Landed,
    /// The vehicle left the ground.
    LiftedOff,
}

/// What the commander needs to know on each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInputs {
    /// Firmware time \[µs\].
    pub now_us: u64,
    /// When the last offboard setpoint came \[µs\], if one did.
    pub last_setpoint_us: Option<u64>,
    /// `COM_OF_LOSS_T` \[µs\].
    pub offboard_loss_us: u64,
    /// `COM_OBL_RC_ACT`.
    pub loss_action: LossAction,
    /// The take-off target is reached.
    pub takeoff_reached: bool,
    /// The land detector sees the vehicle on the ground.
    pub on_ground: bool,
}

/// Arming, mode, landed state and failsafes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Commander {
    /// Motors enabled.
    pub armed: bool,
    /// The flight mode.
    pub mode: Mode,
    /// On the ground (boot: landed).
    pub landed: bool,
    /// The state-loss failsafe has triggered and not been cleared by a new state.
    pub state_lost: bool,
    /// The flight controller must be (re)built at the next tick (after arming, or a change
    /// between the on-board reference and the guided modes).
    pub engage_pending: bool,
}

impl Default for Commander {
    fn default() -> Self {
        Self {
            armed: false,
            mode: Mode::Hold,
            landed: true,
            state_lost: false,
            engage_pending: false,
        }
    }
}

/// The offboard stream counts as live when its last setpoint is younger than this \[µs\]
/// (PX4 accepts OFFBOARD only while setpoints arrive faster than 2 Hz).
pub const SETPOINT_FRESH_US: u64 = 500_000;

impl Commander {
    /// HEARTBEAT `base_mode`: custom mode enabled, armed bit.
    pub fn base_mode(&self) -> u8 {
        use cbfly_link::consts::mav_mode_flag;
        mav_mode_flag::CUSTOM_MODE_ENABLED
            | if self.armed {
                mav_mode_flag::SAFETY_ARMED
            } else {
                0
            }
    }

    /// HEARTBEAT `system_status`.
    pub fn system_status(&self) -> u8 {
        use cbfly_link::consts::mav_state;
        if self.state_lost {
            mav_state::CRITICAL
        } else if self.armed {
            mav_state::ACTIVE
        } else {
            mav_state::STANDBY
        }
    }

    /// EXTENDED_SYS_STATE `landed_state`.
    pub fn landed_state(&self) -> u8 {
        use cbfly_link::consts::mav_landed_state;
        match (self.landed, self.armed, self.mode) {
            (true, true, Mode::Takeoff) => mav_landed_state::TAKEOFF,
            (true, _, _) => mav_landed_state::ON_GROUND,
            (false, _, Mode::Land) => mav_landed_state::LANDING,
            (false, _, _) => mav_landed_state::IN_AIR,
        }
    }

    /// Whether the motors should run the controller: armed, and in the air or in a mode that
    /// leaves the ground. Armed on the ground in Hold or Land, the motors idle.
    pub fn flying(&self) -> bool {
        self.armed
            && (!self.landed || matches!(self.mode, Mode::Takeoff | Mode::Offboard | Mode::Mission))
    }

    /// Arms (the caller has run the pre-arm configuration check).
    pub fn arm(&mut self, has_state: bool) -> Result<(), CommandError> {
        if !has_state || self.state_lost {
            return Err(CommandError::NoState);
        }
        if !self.armed {
            self.armed = true;
            self.engage_pending = true;
        }
        Ok(())
    }

    /// Disarms; in the air only when `force`d.
    pub fn disarm(&mut self, force: bool) -> Result<(), CommandError> {
        if self.armed && !self.landed && !force {
            return Err(CommandError::InAir);
        }
        self.armed = false;
        self.engage_pending = false;
        Ok(())
    }

    /// Changes mode. OFFBOARD needs `setpoints_live`; TAKEOFF needs the vehicle armed and
    /// on the ground.
    pub fn set_mode(&mut self, mode: Mode, setpoints_live: bool) -> Result<(), CommandError> {
        match mode {
            Mode::Offboard if !setpoints_live => return Err(CommandError::NoSetpoints),
            Mode::Takeoff if !self.armed => return Err(CommandError::Disarmed),
            Mode::Takeoff if !self.landed => {
                self.enter(Mode::Hold);
                return Ok(());
            }
            _ => {}
        }
        self.enter(mode);
        Ok(())
    }

    fn enter(&mut self, mode: Mode) {
        if mode != self.mode {
            // The on-board reference and the guided modes plan with different references.
            let rebuild = (mode == Mode::Mission) != (self.mode == Mode::Mission);
            self.mode = mode;
            self.engage_pending |= self.armed && rebuild;
        }
    }

    /// NAV_LAND.
    pub fn land(&mut self) -> Result<(), CommandError> {
        if self.landed {
            return Err(CommandError::Landed);
        }
        self.enter(Mode::Land);
        Ok(())
    }

    /// One tick: failsafes, take-off completion, landing and lift-off.
    pub fn on_tick(&mut self, t: &TickInputs) -> Option<Event> {
        if self.mode == Mode::Offboard {
            let fresh = t
                .last_setpoint_us
                .is_some_and(|s| t.now_us.saturating_sub(s) <= t.offboard_loss_us);
            if !fresh {
                let mode = t.loss_action.mode();
                self.enter(mode);
                return Some(Event::OffboardLost(mode));
            }
        }
        if !self.armed {
            // Disarmed in the air (a failsafe, a firmware booted there): down once the land
            // detector says so, and only then may it arm again.
            if !self.landed && t.on_ground {
                self.landed = true;
                return Some(Event::Landed);
            }
            return None;
        }
        if self.landed && !t.on_ground && self.flying() {
            self.landed = false;
            return Some(Event::LiftedOff);
        }
        if self.mode == Mode::Takeoff && !self.landed && t.takeoff_reached {
            self.enter(Mode::Hold);
            return Some(Event::TakeoffDone);
        }
        if self.mode == Mode::Land && !self.landed && t.on_ground {
            self.landed = true;
            self.armed = false;
            return Some(Event::Landed);
        }
        None
    }

    /// State loss: disarm, back to Hold.
    pub fn state_loss(&mut self) {
        self.state_lost = true;
        self.armed = false;
        self.engage_pending = false;
        self.mode = Mode::Hold;
    }

    /// The diagnostics' mode word: main mode | 0x100 if armed.
    pub fn mode_word(&self) -> u32 {
        u32::from(self.mode.px4().0) | if self.armed { 0x100 } else { 0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(now_us: u64) -> TickInputs {
        TickInputs {
            now_us,
            last_setpoint_us: None,
            offboard_loss_us: 1_000_000,
            loss_action: LossAction::Hold,
            takeoff_reached: false,
            on_ground: true,
        }
    }

    #[test]
    fn px4_encoding_matches_mavsdk() {
        // PX4 px4_custom_mode.h as MAVSDK decodes it.
        assert_eq!(Mode::Hold.custom_mode(), 50_593_792);
        assert_eq!(Mode::Takeoff.custom_mode(), 33_816_576);
        assert_eq!(Mode::Land.custom_mode(), 100_925_440);
        assert_eq!(Mode::Offboard.custom_mode(), 393_216);
        assert_eq!(Mode::Mission.custom_mode(), 67_371_008);
        for m in [
            Mode::Hold,
            Mode::Takeoff,
            Mode::Land,
            Mode::Offboard,
            Mode::Mission,
        ] {
            let (main, sub) = m.px4();
            assert_eq!(Mode::from_px4(main, sub), Some(m));
        }
        assert_eq!(Mode::from_px4(1, 0), None);
    }

    #[test]
    fn arming_needs_a_state_and_disarming_in_the_air_needs_force() {
        let mut c = Commander::default();
        assert_eq!(c.arm(false), Err(CommandError::NoState));
        assert!(!c.armed);
        c.arm(true).unwrap();
        assert!(c.armed && c.engage_pending);
        c.landed = false;
        assert_eq!(c.disarm(false), Err(CommandError::InAir));
        assert!(c.armed);
        c.disarm(true).unwrap();
        assert!(!c.armed);
    }

    #[test]
    fn disarmed_in_the_air_counts_as_landed_only_once_down() {
        let mut c = Commander::default();
        c.state_loss();
        c.landed = false;
        let mut t = inputs(0);
        t.on_ground = false;
        assert_eq!(c.on_tick(&t), None);
        assert_eq!(c.landed_state(), 2);
        t.on_ground = true;
        assert_eq!(c.on_tick(&t), Some(Event::Landed));
        assert_eq!(c.landed_state(), 1);
        assert!(!c.armed);
    }

    #[test]
    fn offboard_needs_a_live_stream() {
        let mut c = Commander::default();
        c.arm(true).unwrap();
        assert_eq!(
            c.set_mode(Mode::Offboard, false),
            Err(CommandError::NoSetpoints)
        );
        assert_eq!(c.mode, Mode::Hold);
        c.set_mode(Mode::Offboard, true).unwrap();
        assert_eq!(c.mode, Mode::Offboard);
    }

    #[test]
    fn takeoff_lifts_off_then_holds_at_altitude() {
        let mut c = Commander::default();
        assert_eq!(
            c.set_mode(Mode::Takeoff, false),
            Err(CommandError::Disarmed)
        );
        c.arm(true).unwrap();
        // Armed on the ground in Hold: the motors idle.
        assert!(!c.flying());
        c.set_mode(Mode::Takeoff, false).unwrap();
        assert!(c.flying());
        assert_eq!(c.landed_state(), 3);
        let mut t = inputs(0);
        t.on_ground = false;
        assert_eq!(c.on_tick(&t), Some(Event::LiftedOff));
        assert_eq!(c.landed_state(), 2);
        t.takeoff_reached = true;
        assert_eq!(c.on_tick(&t), Some(Event::TakeoffDone));
        assert_eq!(c.mode, Mode::Hold);
    }

    #[test]
    fn landing_disarms_on_touchdown() {
        let mut c = Commander::default();
        c.arm(true).unwrap();
        c.landed = false;
        c.land().unwrap();
        assert_eq!(c.landed_state(), 4);
        let mut t = inputs(0);
        t.on_ground = false;
        assert_eq!(c.on_tick(&t), None);
        t.on_ground = true;
        assert_eq!(c.on_tick(&t), Some(Event::Landed));
        assert!(!c.armed && c.landed);
        assert_eq!(c.land(), Err(CommandError::Landed));
    }

    #[test]
    fn offboard_loss_switches_to_the_loss_action_after_the_timeout() {
        let mut c = Commander::default();
        c.arm(true).unwrap();
        c.landed = false;
        c.set_mode(Mode::Offboard, true).unwrap();
        let mut t = inputs(2_000_000);
        t.on_ground = false;
        t.last_setpoint_us = Some(1_000_000);
        // Exactly COM_OF_LOSS_T old: still fresh.
        assert_eq!(c.on_tick(&t), None);
        t.now_us = 2_000_001;
        assert_eq!(c.on_tick(&t), Some(Event::OffboardLost(Mode::Hold)));
        assert_eq!(c.mode, Mode::Hold);
        // With COM_OBL_RC_ACT = Land.
        c.set_mode(Mode::Offboard, true).unwrap();
        t.loss_action = LossAction::Land;
        assert_eq!(c.on_tick(&t), Some(Event::OffboardLost(Mode::Land)));
    }

    #[test]
    fn state_loss_disarms_and_holds() {
        let mut c = Commander::default();
        c.arm(true).unwrap();
        c.set_mode(Mode::Mission, false).unwrap();
        c.state_loss();
        assert!(!c.armed && c.state_lost && c.mode == Mode::Hold);
        assert_eq!(c.system_status(), 5);
        assert_eq!(c.arm(true), Err(CommandError::NoState));
    }

    #[test]
    fn only_a_change_between_mission_and_guided_rebuilds_the_controller() {
        let mut c = Commander::default();
        c.arm(true).unwrap();
        c.engage_pending = false;
        c.landed = false;
        c.set_mode(Mode::Offboard, true).unwrap();
        c.set_mode(Mode::Hold, false).unwrap();
        assert!(!c.engage_pending);
        c.set_mode(Mode::Mission, false).unwrap();
        assert!(c.engage_pending);
    }
}
