//! Links and their stream tables (docs/interop.md §2): which messages each link streams, how
//! often, and when each is due next, as PX4's `mavlink` module configures them (its
//! `configure_streams_to_default`: "normal" mode for the ground station, "onboard" for the
//! offboard API). SET_MESSAGE_INTERVAL changes one entry of one link's table; the scheduling
//! runs on the firmware's clock, from one tick counter per link, like Crazyflie's
//! `RATE_DO_EXECUTE`.

use cbfly_link::messages::{
    Altitude, Attitude, AttitudeQuaternion, ExtendedSysState, GlobalPositionInt, GpsRawInt,
    HomePosition, LocalPositionNed, NamedValueFloat, PositionTargetLocalNed, SysStatus, SystemTime,
    VfrHud,
};
use cbfly_link::Message;

/// Who is on the other end of a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkKind {
    /// The simulator: vehicle state in, actuators and diagnostics out.
    Sim,
    /// The offboard/API link (MAVSDK, pymavlink scripts): PX4's "onboard" rates.
    Api,
    /// The ground station link (QGroundControl, MAVProxy): PX4's "normal" rates.
    Gcs,
}

impl LinkKind {
    /// Whether the link serves clients (common-dialect messages only, no simulator frames).
    pub fn is_client(self) -> bool {
        self != Self::Sim
    }
}

/// A streamable message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// SYS_STATUS.
    SysStatus,
    /// EXTENDED_SYS_STATE.
    ExtendedSysState,
    /// GPS_RAW_INT.
    GpsRawInt,
    /// GLOBAL_POSITION_INT.
    GlobalPositionInt,
    /// LOCAL_POSITION_NED.
    LocalPositionNed,
    /// ATTITUDE.
    Attitude,
    /// ATTITUDE_QUATERNION.
    AttitudeQuaternion,
    /// HOME_POSITION.
    HomePosition,
    /// SYSTEM_TIME.
    SystemTime,
    /// ALTITUDE.
    Altitude,
    /// VFR_HUD.
    VfrHud,
    /// POSITION_TARGET_LOCAL_NED (the reference the controller tracks).
    PositionTargetLocalNed,
    /// NAMED_VALUE_FLOAT: the barrier value and the active obstacle.
    NamedValueFloat,
}

/// Every stream, in table order.
pub const STREAMS: [Stream; 13] = [
    Stream::SysStatus,
    Stream::ExtendedSysState,
    Stream::GpsRawInt,
    Stream::GlobalPositionInt,
    Stream::LocalPositionNed,
    Stream::Attitude,
    Stream::AttitudeQuaternion,
    Stream::HomePosition,
    Stream::SystemTime,
    Stream::Altitude,
    Stream::VfrHud,
    Stream::PositionTargetLocalNed,
    Stream::NamedValueFloat,
];

impl Stream {
    /// Its message id.
    pub fn message_id(self) -> u32 {
        match self {
            Self::SysStatus => SysStatus::ID,
            Self::ExtendedSysState => ExtendedSysState::ID,
            Self::GpsRawInt => GpsRawInt::ID,
            Self::GlobalPositionInt => GlobalPositionInt::ID,
            Self::LocalPositionNed => LocalPositionNed::ID,
            Self::Attitude => Attitude::ID,
            Self::AttitudeQuaternion => AttitudeQuaternion::ID,
            Self::HomePosition => HomePosition::ID,
            Self::SystemTime => SystemTime::ID,
            Self::Altitude => Altitude::ID,
            Self::VfrHud => VfrHud::ID,
            Self::PositionTargetLocalNed => PositionTargetLocalNed::ID,
            Self::NamedValueFloat => NamedValueFloat::ID,
        }
    }

    /// The stream of a message id.
    pub fn from_message_id(id: u32) -> Option<Self> {
        STREAMS.iter().copied().find(|s| s.message_id() == id)
    }

    /// The default rate on a link \[Hz\] (0: off until requested). PX4's defaults, plus
    /// SYS_STATUS/EXTENDED_SYS_STATE/HOME_POSITION on both client links (MAVSDK's health and
    /// in-air checks read them) and the barrier's NAMED_VALUE_FLOAT at 10 Hz on the ground
    /// station link, for a live plot.
    pub fn default_rate_hz(self, link: LinkKind) -> f32 {
        match link {
            LinkKind::Sim => 0.0,
            LinkKind::Gcs => match self {
                Self::SysStatus => 1.0,
                Self::ExtendedSysState => 1.0,
                Self::GpsRawInt => 1.0,
                Self::GlobalPositionInt => 5.0,
                Self::LocalPositionNed => 1.0,
                Self::Attitude => 15.0,
                Self::AttitudeQuaternion => 0.0,
                Self::HomePosition => 0.5,
                Self::SystemTime => 1.0,
                Self::Altitude => 1.0,
                Self::VfrHud => 4.0,
                Self::PositionTargetLocalNed => 1.5,
                Self::NamedValueFloat => 10.0,
            },
            LinkKind::Api => match self {
                Self::SysStatus => 5.0,
                Self::ExtendedSysState => 5.0,
                Self::GpsRawInt => 5.0,
                Self::GlobalPositionInt => 50.0,
                Self::LocalPositionNed => 30.0,
                Self::Attitude => 100.0,
                Self::AttitudeQuaternion => 50.0,
                Self::HomePosition => 0.5,
                Self::SystemTime => 1.0,
                Self::Altitude => 10.0,
                Self::VfrHud => 10.0,
                Self::PositionTargetLocalNed => 10.0,
                Self::NamedValueFloat => 0.0,
            },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    interval_us: u64,
    next_us: u64,
}

/// One link's stream table.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamTable {
    entries: [Entry; STREAMS.len()],
}

fn interval_of(rate_hz: f32) -> u64 {
    if rate_hz > 0.0 {
        (1e6 / rate_hz) as u64
    } else {
        0
    }
}

/// Why SET_MESSAGE_INTERVAL was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalError {
    /// Not a message this link can stream.
    NotStreamable,
    /// The interval is neither −1, 0 nor a positive number of microseconds.
    BadInterval,
}

impl core::fmt::Display for IntervalError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NotStreamable => "not a streamed message",
            Self::BadInterval => "interval must be -1, 0 or > 0 us",
        })
    }
}

impl StreamTable {
    /// The defaults of `link`.
    pub fn new(link: LinkKind) -> Self {
        Self {
            entries: STREAMS.map(|s| Entry {
                interval_us: interval_of(s.default_rate_hz(link)),
                next_us: 0,
            }),
        }
    }

    /// The interval of `stream` \[µs\] (0: off).
    pub fn interval_us(&self, stream: Stream) -> u64 {
        self.entries[stream as usize].interval_us
    }

    /// SET_MESSAGE_INTERVAL: `interval_us` −1 stops the stream, 0 restores the default, a
    /// positive value up to [`MAX_INTERVAL_US`] sets it (faster than the tick means every
    /// tick); anything else (NaN, ±Inf, other negatives, longer) is refused.
    pub fn set_interval(
        &mut self,
        link: LinkKind,
        message_id: u32,
        interval_us: f32,
    ) -> Result<(), IntervalError> {
        let s = Stream::from_message_id(message_id).ok_or(IntervalError::NotStreamable)?;
        let e = &mut self.entries[s as usize];
        if interval_us == -1.0 {
            e.interval_us = 0;
        } else if interval_us == 0.0 {
            e.interval_us = interval_of(s.default_rate_hz(link));
        } else if interval_us > 0.0 && interval_us <= MAX_INTERVAL_US {
            e.interval_us = (interval_us as u64).max(1);
        } else {
            return Err(IntervalError::BadInterval);
        }
        e.next_us = 0;
        Ok(())
    }

    /// Calls `emit` for every stream due at `now_us` and schedules its next time (skipping
    /// ahead rather than bursting after a pause).
    pub fn due(&mut self, now_us: u64, mut emit: impl FnMut(Stream)) {
        for (i, e) in self.entries.iter_mut().enumerate() {
            if e.interval_us == 0 || now_us < e.next_us {
                continue;
            }
            emit(STREAMS[i]);
            e.next_us = if e.next_us == 0 || now_us - e.next_us >= e.interval_us {
                now_us.saturating_add(e.interval_us)
            } else {
                e.next_us.saturating_add(e.interval_us)
            };
        }
    }
}

/// The longest interval SET_MESSAGE_INTERVAL takes \[µs\]: one hour (longer is "off", which
/// is −1).
pub const MAX_INTERVAL_US: f32 = 3.6e9;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_that_are_not_finite_negative_or_absurd_are_refused() {
        let mut t = StreamTable::new(LinkKind::Api);
        let id = 30; // ATTITUDE
        let before = t.interval_us(Stream::Attitude);
        for bad in [
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -2.0,
            -1e-3,
            1e30,
            3.7e9,
        ] {
            assert_eq!(
                t.set_interval(LinkKind::Api, id, bad),
                Err(IntervalError::BadInterval),
                "{bad}"
            );
            assert_eq!(t.interval_us(Stream::Attitude), before, "{bad}");
        }
        // The longest one taken is due once, not every tick (no overflow past it).
        t.set_interval(LinkKind::Api, id, MAX_INTERVAL_US).unwrap();
        assert_eq!(count(&mut t, Stream::Attitude, 0, 10_000_000, 1_000), 1);
    }

    fn count(t: &mut StreamTable, s: Stream, from_us: u64, to_us: u64, step_us: u64) -> u32 {
        let mut n = 0;
        let mut now = from_us;
        while now < to_us {
            t.due(now, |x| n += u32::from(x == s));
            now += step_us;
        }
        n
    }

    #[test]
    fn default_rates_are_kept_at_the_tick() {
        let mut t = StreamTable::new(LinkKind::Api);
        // 1 s of 1 kHz ticks: LOCAL_POSITION_NED at 30 Hz, SYSTEM_TIME at 1 Hz.
        assert_eq!(
            count(&mut t.clone(), Stream::LocalPositionNed, 0, 1_000_000, 1000),
            30
        );
        assert_eq!(count(&mut t, Stream::SystemTime, 0, 1_000_000, 1000), 1);
        let mut g = StreamTable::new(LinkKind::Gcs);
        assert_eq!(
            count(&mut g, Stream::AttitudeQuaternion, 0, 1_000_000, 1000),
            0
        );
    }

    #[test]
    fn set_message_interval_per_link_and_message() {
        let mut api = StreamTable::new(LinkKind::Api);
        let gcs = StreamTable::new(LinkKind::Gcs);
        api.set_interval(LinkKind::Api, ExtendedSysState::ID, 1e6)
            .unwrap();
        assert_eq!(api.interval_us(Stream::ExtendedSysState), 1_000_000);
        // The other link's table is its own.
        assert_eq!(gcs.interval_us(Stream::ExtendedSysState), 1_000_000);
        assert_eq!(api.interval_us(Stream::SysStatus), 200_000);
        api.set_interval(LinkKind::Api, SysStatus::ID, -1.0)
            .unwrap();
        assert_eq!(count(&mut api, Stream::SysStatus, 0, 1_000_000, 1000), 0);
        api.set_interval(LinkKind::Api, SysStatus::ID, 0.0).unwrap();
        assert_eq!(api.interval_us(Stream::SysStatus), 200_000);
        assert_eq!(
            api.set_interval(LinkKind::Api, 0, 1e6),
            Err(IntervalError::NotStreamable)
        );
        assert_eq!(
            api.set_interval(LinkKind::Api, SysStatus::ID, f32::NAN),
            Err(IntervalError::BadInterval)
        );
    }

    #[test]
    fn a_pause_does_not_burst() {
        let mut t = StreamTable::new(LinkKind::Gcs);
        t.due(0, |_| {});
        // 10 s later, one SYS_STATUS, then 1 Hz again.
        assert_eq!(
            count(&mut t, Stream::SysStatus, 10_000_000, 10_001_000, 1000),
            1
        );
        assert_eq!(
            count(&mut t, Stream::SysStatus, 10_001_000, 11_000_000, 1000),
            0
        );
        assert_eq!(
            count(&mut t, Stream::SysStatus, 11_000_000, 11_001_000, 1000),
            1
        );
    }
}
