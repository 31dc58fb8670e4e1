//! The firmware side of one lockstep cycle over the simulator link, as the host executive
//! (`cbfly_runtime::executive`, feature `std`) runs it, without transport or clock: the
//! datagram's frames are decoded and handled in order, the tick runs when a HIL_SENSOR is
//! handled (so the state and obstacle reports before it are applied), and the replies are
//! encoded into the outbox; then the housekeeping: a HEARTBEAT once a second, the protocol
//! poll (mission retries, state loss, the pre-arm check when the configuration changed) and
//! the new events. The image has no clock: the caller's `now_us` is the monotonic time, and
//! the tick's computation time in the diagnostics is 0.

use cbfly_link::diag::TickDiagnostics;
use cbfly_link::{Frame, FrameParser};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::streams::LinkKind;

/// The receive buffer of the sized image (`cbfly-footprint`) \[bytes\]: a tick's datagram
/// with 8 obstacle reports (597 B) fits; one with 32 (1,557 B) does not, and would need a
/// 2 KiB buffer (1 KiB more static RAM) or its frames split over two datagrams (a frame cut
/// at a datagram's end is dropped).
pub const RX_BUFFER_BYTES: usize = 1024;

/// The interval between two HEARTBEATs \[µs\].
pub const HEARTBEAT_INTERVAL_US: u64 = 1_000_000;

/// What one cycle did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cycle {
    /// Ticks run (one per HIL_SENSOR).
    pub ticks: u32,
    /// The last tick's diagnostics, when a tick ran.
    pub diag: Option<TickDiagnostics>,
}

/// The autopilot with the simulator link's parser and outbox.
pub struct Firmware {
    autopilot: Autopilot,
    parser: FrameParser,
    out: Outbox,
    next_heartbeat_us: u64,
}

impl Default for Firmware {
    fn default() -> Self {
        Self::new()
    }
}

impl Firmware {
    /// At boot: default parameters, disarmed, nothing received.
    pub fn new() -> Self {
        Self {
            autopilot: Autopilot::new(),
            parser: FrameParser::new(),
            out: Outbox::default(),
            next_heartbeat_us: 0,
        }
    }

    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    /// One cycle: handles the simulator's `datagram` (whole frames) at monotonic time
    /// `now_us`, ticking on each HIL_SENSOR, then the housekeeping. The replies accumulate in
    /// [`Firmware::sent`].
    pub fn cycle(&mut self, datagram: &[u8], now_us: u64) -> Cycle {
        let mut cycle = Cycle::default();
        let Self {
            autopilot,
            parser,
            out,
            ..
        } = self;
        let mut on_frame = |f: &Frame, link_errors: u32| {
            autopilot.handle(f, LinkKind::Sim, now_us, out);
            if let Some(t_us) = autopilot.take_tick_due() {
                let o = autopilot.tick(t_us, true, link_errors, 0, &|| 0.0, out);
                cycle.ticks += 1;
                cycle.diag = Some(o.diag);
            }
        };
        let errors = parser.stats().errors();
        parser.push(datagram, |f| on_frame(f, errors));
        let errors = parser.stats().errors();
        parser.end_of_datagram(|f| on_frame(f, errors));

        if now_us >= self.next_heartbeat_us {
            self.autopilot.heartbeat(&mut self.out);
            self.next_heartbeat_us = now_us + HEARTBEAT_INTERVAL_US;
        }
        self.autopilot.poll(now_us, &mut self.out);
        self.autopilot.drain_events(LinkKind::Sim, &mut self.out);
        cycle
    }

    /// The encoded replies not yet taken.
    pub fn sent(&self) -> &[u8] {
        self.out.bytes()
    }

    /// Empties the replies (after sending them).
    pub fn clear_sent(&mut self) {
        self.out.clear();
    }
}
