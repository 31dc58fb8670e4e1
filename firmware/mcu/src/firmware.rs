//! The firmware's main loop on a microcontroller: the autopilot of `cbfly-fw` (the same
//! [`Autopilot`], controllers and MAVLink link layer, not a copy) driven over the board seam
//! ([`crate::board`]) instead of the host executive's sockets and clocks.
//!
//! One pass of [`Mcu::poll`], in the order of the host executive's lockstep cycle
//! (`cbfly_runtime::executive`):
//!
//! 1. **Drain the UART**: every byte received goes through the stream parser; each complete
//!    frame is handed to the autopilot on the simulator link. In **lockstep** the frame that
//!    makes a tick due (the simulator's HIL_SENSOR) runs the tick right there, stamped with
//!    the simulator's time, and its replies (the diagnostics and HIL_ACTUATOR_CONTROLS) are
//!    sent before another byte is read.
//! 2. **Real time**: when the tick source says a period elapsed, the tick runs stamped with the
//!    board's clock, with the periods missed counted as deadline misses.
//! 3. **Housekeeping**: a HEARTBEAT (every 100 ms until the simulator is heard, then once a
//!    second), the protocol poll (mission retries, state loss, pre-arm checks), the events as
//!    STATUSTEXT, and a frame left incomplete on an idle line for 5 ms dropped and counted (a
//!    serial line has no datagram boundary to end it).
//!
//! Everything is fixed-size: the parser's buffer, a 256-byte receive chunk, the outbox. What
//! the UART has no room for stays in the outbox, in order, and is offered again on the next
//! pass. The loop never blocks; the caller sleeps until the next interrupt when a pass did
//! nothing and nothing waits to be sent.

use cbfly_link::messages::HilActuatorControls;
use cbfly_link::{encode, FrameParser, Header, LinkStats, MAX_FRAME_LEN};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::{Outbox, COMPONENT_ID, SYSTEM_ID};
use cbfly_runtime::params::Id;
use cbfly_runtime::streams::LinkKind;

use crate::board::{Clock, TickSource, Uart};

/// What paces the tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// One tick per simulator HIL_SENSOR, stamped with its time.
    Lockstep,
    /// One tick per period of the tick source, stamped with the board's clock.
    RealTime,
}

/// Bytes read from the UART per parser push.
pub const RX_CHUNK: usize = 256;
/// An incomplete frame on a line idle this long is dropped \[µs\].
pub const STALE_FRAME_US: u64 = 5_000;
/// HEARTBEAT interval before the simulator is heard \[µs\].
pub const HEARTBEAT_SEARCH_US: u64 = 100_000;
/// HEARTBEAT interval once it is \[µs\].
pub const HEARTBEAT_US: u64 = 1_000_000;

/// What the loop counted since boot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct McuStats {
    /// Ticks run.
    pub ticks: u64,
    /// Bytes received.
    pub rx_bytes: u64,
    /// Bytes the UART took to send.
    pub tx_bytes: u64,
    /// Bytes the UART lost on receive (its buffer full, or an overrun).
    pub rx_dropped: u32,
    /// Real time: tick periods that elapsed without a tick (deadline misses).
    pub deadline_misses: u32,
}

/// The autopilot, its simulator link's parser and outbox, and the loop's state.
pub struct Mcu {
    autopilot: Autopilot,
    parser: FrameParser,
    out: Outbox,
    timing: Timing,
    rx: [u8; RX_CHUNK],
    next_heartbeat_us: u64,
    heard_sim: bool,
    /// When the last byte arrived while a frame was pending.
    last_rx_us: u64,
    /// The tick rate the tick source was started at (real time).
    rate_hz: u32,
    stats: McuStats,
}

impl Mcu {
    /// At boot: default parameters, disarmed, nothing received.
    pub fn new(timing: Timing) -> Self {
        Self {
            autopilot: Autopilot::new(),
            parser: FrameParser::new(),
            out: Outbox::default(),
            timing,
            rx: [0; RX_CHUNK],
            next_heartbeat_us: 0,
            heard_sim: false,
            last_rx_us: 0,
            rate_hz: 0,
            stats: McuStats::default(),
        }
    }

    /// The autopilot.
    pub fn autopilot(&self) -> &Autopilot {
        &self.autopilot
    }

    /// The loop's counters.
    pub fn stats(&self) -> McuStats {
        self.stats
    }

    /// The simulator link's parser counters (malformed frames dropped and counted).
    pub fn link_stats(&self) -> LinkStats {
        self.parser.stats()
    }

    /// The timing.
    pub fn timing(&self) -> Timing {
        self.timing
    }

    /// One pass of the loop (module header). Returns whether it did anything; when it did
    /// not, the caller may sleep until the next interrupt.
    pub fn poll(
        &mut self,
        uart: &mut impl Uart,
        clock: &impl Clock,
        ticks: &mut impl TickSource,
    ) -> bool {
        let mut busy = self.drain(uart, clock);
        if self.timing == Timing::RealTime {
            busy |= self.realtime_tick(uart, clock, ticks);
        }
        self.housekeeping(uart, clock);
        self.stats.rx_dropped = uart.rx_dropped();
        // Bytes the UART had no room for yet: come back for them.
        busy || !self.out.is_empty()
    }

    fn drain(&mut self, uart: &mut impl Uart, clock: &impl Clock) -> bool {
        let mut busy = false;
        loop {
            let n = uart.read(&mut self.rx);
            if n == 0 {
                return busy;
            }
            busy = true;
            self.heard_sim = true;
            self.stats.rx_bytes += n as u64;
            let now_us = clock.now_us();
            self.last_rx_us = now_us;
            let lockstep = self.timing == Timing::Lockstep;
            let mut ticked = 0u64;
            let Self {
                autopilot,
                parser,
                out,
                rx,
                ..
            } = self;
            let errors = parser.stats().errors();
            parser.push(&rx[..n], |f| {
                autopilot.handle(f, LinkKind::Sim, now_us, out);
                if lockstep {
                    if let Some(t_us) = autopilot.take_tick_due() {
                        let t0 = clock.now_us();
                        autopilot.tick(
                            t_us,
                            true,
                            errors,
                            0,
                            &|| clock.now_us().saturating_sub(t0) as f32,
                            out,
                        );
                        ticked += 1;
                    }
                }
            });
            self.stats.ticks += ticked;
            if ticked > 0 {
                self.flush(uart);
            }
        }
    }

    fn realtime_tick(
        &mut self,
        uart: &mut impl Uart,
        clock: &impl Clock,
        ticks: &mut impl TickSource,
    ) -> bool {
        let rate_hz = self.autopilot.params().get(Id::COM_RATE_HZ) as u32;
        if rate_hz != self.rate_hz {
            ticks.start(rate_hz.max(1));
            self.rate_hz = rate_hz;
        }
        let Some(missed) = ticks.take_tick() else {
            return false;
        };
        self.stats.deadline_misses = self.stats.deadline_misses.saturating_add(missed);
        let t0 = clock.now_us();
        self.autopilot.tick(
            t0,
            false,
            self.parser.stats().errors(),
            self.stats.deadline_misses,
            &|| clock.now_us().saturating_sub(t0) as f32,
            &mut self.out,
        );
        self.stats.ticks += 1;
        self.flush(uart);
        true
    }

    fn housekeeping(&mut self, uart: &mut impl Uart, clock: &impl Clock) {
        let now_us = clock.now_us();
        if now_us >= self.next_heartbeat_us {
            self.autopilot.heartbeat(&mut self.out);
            let every = if self.heard_sim {
                HEARTBEAT_US
            } else {
                HEARTBEAT_SEARCH_US
            };
            self.next_heartbeat_us = now_us + every;
        }
        self.autopilot.poll(now_us, &mut self.out);
        self.autopilot.drain_events(LinkKind::Sim, &mut self.out);
        if self.parser.pending() > 0 && now_us.saturating_sub(self.last_rx_us) >= STALE_FRAME_US {
            let Self {
                autopilot,
                parser,
                out,
                ..
            } = self;
            parser.flush_stale(|f| autopilot.handle(f, LinkKind::Sim, now_us, out));
        }
        self.flush(uart);
    }

    /// Hands the UART what it has room for; the rest stays queued, in order.
    fn flush(&mut self, uart: &mut impl Uart) {
        if self.out.is_empty() {
            return;
        }
        let n = uart.write(self.out.bytes());
        self.stats.tx_bytes += n as u64;
        self.out.consume(n);
    }
}

/// The frame a failing firmware sends last (its panic handler): HIL_ACTUATOR_CONTROLS with
/// every motor at 0 and the lockstep flag set, so a simulator waiting for the tick's answer
/// gets stopped motors rather than the last command. Returns its length in `frame`.
pub fn stop_motors_frame(time_us: u64, frame: &mut [u8; MAX_FRAME_LEN]) -> usize {
    let header = Header {
        system_id: SYSTEM_ID,
        component_id: COMPONENT_ID,
        sequence: 0,
    };
    encode(
        header,
        &HilActuatorControls {
            time_usec: time_us,
            flags: 1,
            controls: [0.0; 16],
            mode: 0,
        },
        frame,
    )
}
