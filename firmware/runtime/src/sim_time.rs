//! The simulator's clock as the firmware checks it: every state message (ODOMETRY) and every
//! lockstep tick (HIL_SENSOR) carries the simulator's `time_usec`, and the firmware judges it
//! against the newest one it has used before acting on it.
//!
//! - **Fresh**: later than anything used (a tick), or for a state no earlier than the state
//!   held (a duplicated ODOMETRY repeats the same state and is harmless).
//! - **Stale**: a HIL_SENSOR at or before the last tick's time (a duplicate, a reordered or a
//!   delayed frame), or an ODOMETRY older than the state held: ignored and counted, so the
//!   firmware never ticks twice on one time and never goes back in time.
//! - **Restarted**: more than the state-loss time (`COM_STATE_LOSS`) behind. No link
//!   delivers a frame that late into a running lockstep loop; what sends it is a new
//!   simulator that started its clock again (`cbfly-sim` starts every run at t = 1 s). The
//!   firmware then drops everything it knew of the old one, as on a state loss, and takes
//!   the frame as the new simulator's first.

/// What a frame's `time_usec` is, against the newest one used (module header).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleTime {
    /// Use it.
    Fresh,
    /// Ignore it (a duplicate, reordered or delayed frame).
    Stale,
    /// A new simulator: reset, then use it.
    Restarted,
}

/// Judges a HIL_SENSOR stamped `t_us` against the last tick's time `last_us` (none: the first
/// tick, or the first since a reset); `restart_us`: how far back counts as a new simulator.
pub fn tick_time(t_us: u64, last_us: Option<u64>, restart_us: u64) -> SampleTime {
    match last_us {
        Some(last) if t_us <= last => back(last - t_us, restart_us),
        _ => SampleTime::Fresh,
    }
}

/// Judges an ODOMETRY stamped `t_us` against the state held, stamped `held_us` (none: no
/// state); an equal time is a duplicate of the same state, and fresh.
pub fn state_time(t_us: u64, held_us: Option<u64>, restart_us: u64) -> SampleTime {
    match held_us {
        Some(held) if t_us < held => back(held - t_us, restart_us),
        _ => SampleTime::Fresh,
    }
}

fn back(by_us: u64, restart_us: u64) -> SampleTime {
    if by_us > restart_us {
        SampleTime::Restarted
    } else {
        SampleTime::Stale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOSS_US: u64 = 500_000;

    #[test]
    fn a_tick_is_fresh_only_after_the_last_one() {
        assert_eq!(tick_time(1_000, None, LOSS_US), SampleTime::Fresh);
        assert_eq!(tick_time(2_001, Some(2_000), LOSS_US), SampleTime::Fresh);
        // A duplicate, and a frame reordered behind the next one.
        assert_eq!(tick_time(2_000, Some(2_000), LOSS_US), SampleTime::Stale);
        assert_eq!(tick_time(1_999, Some(2_000), LOSS_US), SampleTime::Stale);
        // Exactly COM_STATE_LOSS behind is still a late frame; beyond it, a new simulator.
        assert_eq!(
            tick_time(1_500_000, Some(2_000_000), LOSS_US),
            SampleTime::Stale
        );
        assert_eq!(
            tick_time(1_000_000, Some(2_000_000), LOSS_US),
            SampleTime::Restarted
        );
    }

    #[test]
    fn a_state_as_old_as_the_held_one_is_a_harmless_duplicate() {
        assert_eq!(state_time(5, None, LOSS_US), SampleTime::Fresh);
        assert_eq!(state_time(5, Some(5), LOSS_US), SampleTime::Fresh);
        assert_eq!(state_time(4, Some(5), LOSS_US), SampleTime::Stale);
        assert_eq!(
            state_time(1_000_000, Some(30_000_000), LOSS_US),
            SampleTime::Restarted
        );
    }
}
