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
//! 3. **Client links** (with [`Mcu::poll_with_clients`]: the offboard API and the ground
//!    station, each a UART of its own, as a Pixhawk's TELEM2 and TELEM1): every frame received
//!    passes the signing policy ([`ClientSigning`], the one `cbfly-fw` uses) and goes to the
//!    autopilot on that link, with its replies sent back on it; then the link's protocol poll,
//!    its due streams (after a tick), its new events and, once a second on the board's clock,
//!    a HEARTBEAT. A serial line has one peer, so "answer the sender" and "send to the link's
//!    clients" are the same write.
//! 4. **Housekeeping**: a HEARTBEAT (every 100 ms until the simulator is heard, then once a
//!    second), the protocol poll (mission retries, state loss, pre-arm checks), the events as
//!    STATUSTEXT, and a frame left incomplete on an idle line for 5 ms dropped and counted (a
//!    serial line has no datagram boundary to end it), on every link.
//!
//! **Signing** ([`Mcu::set_signing_key`]): as in `cbfly-fw`, the client links pass only frames
//! signed with the key (and the unsigned messages PX4 lets through) and sign all they send;
//! the simulator link stays unsigned. The signing timestamp is the latest of the calendar
//! clock (the Unix time at boot the board gives, [`Mcu::set_unix_time_at_boot`], plus the
//! uptime) and of every timestamp accepted, as MAVLink's signing asks. A board without a
//! calendar starts from its uptime and follows the first signed frame it accepts; until then a
//! client (pymavlink, MAVSDK) refuses its frames as an old stream, so a board should give one.
//!
//! Everything is fixed-size: the parser's buffer, a 256-byte receive chunk, the outbox. What
//! the UART has no room for stays in the outbox, in order, and is offered again on the next
//! pass. The loop never blocks; the caller sleeps until the next interrupt when a pass did
//! nothing and nothing waits to be sent.

use cbfly_link::messages::HilActuatorControls;
use cbfly_link::signing::{timestamp_from_unix_us, SecretKey};
use cbfly_link::{encode, FrameParser, Header, LinkStats, MAX_FRAME_LEN};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::client_signing::{link_id, ClientSigning};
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

/// A client link's parser and outbox (its own sequence numbers), and when a byte last arrived.
struct ClientPort {
    kind: LinkKind,
    parser: FrameParser,
    out: Outbox,
    last_rx_us: u64,
    tx_bytes: u64,
}

impl ClientPort {
    fn new(kind: LinkKind) -> Self {
        Self {
            kind,
            parser: FrameParser::new(),
            out: Outbox::default(),
            last_rx_us: 0,
            tx_bytes: 0,
        }
    }

    /// Hands the UART what it has room for; the rest stays queued, in order.
    fn flush(&mut self, uart: &mut dyn Uart) {
        if self.out.is_empty() {
            return;
        }
        let n = uart.write(self.out.bytes());
        self.tx_bytes += n as u64;
        self.out.consume(n);
    }
}

/// What a client link counted since boot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClientStats {
    /// The parser's counters (malformed frames dropped and counted).
    pub link: LinkStats,
    /// Bytes the UART took to send.
    pub tx_bytes: u64,
    /// Frames dropped because the link's outbox was full.
    pub send_drops: u32,
}

/// The autopilot, its links' parsers and outboxes, and the loop's state.
pub struct Mcu {
    autopilot: Autopilot,
    parser: FrameParser,
    out: Outbox,
    /// The offboard API link and the ground-station link.
    clients: [ClientPort; 2],
    signing: ClientSigning,
    /// The calendar at boot \[µs since 1970\], when the board has one.
    unix_us_at_boot: Option<u64>,
    next_client_heartbeat_us: u64,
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
            clients: [
                ClientPort::new(LinkKind::Api),
                ClientPort::new(LinkKind::Gcs),
            ],
            signing: ClientSigning::default(),
            unix_us_at_boot: None,
            next_client_heartbeat_us: 0,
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

    /// Requires MAVLink 2 signing with `key` on the client links (none: everything unsigned
    /// passes), with a fresh replay table, as `cbfly-fw --signing-key` does.
    pub fn set_signing_key(&mut self, key: Option<SecretKey>) {
        self.signing = ClientSigning::new(key);
    }

    /// Gives the calendar: Unix time \[s\] when the board's clock read 0 (`None`: the board
    /// has none). Only the signing timestamps use it.
    pub fn set_unix_time_at_boot(&mut self, unix_s: Option<u64>) {
        self.unix_us_at_boot = unix_s.map(|s| s.saturating_mul(1_000_000));
    }

    /// The signing clock at `now_us` of the board (module header), before what was accepted.
    fn signing_clock(&self, now_us: u64) -> u64 {
        match self.unix_us_at_boot {
            Some(boot) => timestamp_from_unix_us(boot.saturating_add(now_us)),
            None => now_us / 10,
        }
    }

    /// The client links' signing state (the key, the verifier's and SETUP_SIGNING's
    /// counters).
    pub fn signing(&self) -> &ClientSigning {
        &self.signing
    }

    /// What the client link of `kind` counted (`None` for the simulator link).
    pub fn client_stats(&self, kind: LinkKind) -> Option<ClientStats> {
        self.clients
            .iter()
            .find(|c| c.kind == kind)
            .map(|c| ClientStats {
                link: c.parser.stats(),
                tx_bytes: c.tx_bytes,
                send_drops: c.out.dropped(),
            })
    }

    /// One pass of the loop on the simulator link alone (module header). Returns whether it
    /// did anything; when it did not, the caller may sleep until the next interrupt.
    pub fn poll(
        &mut self,
        uart: &mut impl Uart,
        clock: &impl Clock,
        ticks: &mut impl TickSource,
    ) -> bool {
        self.pass(uart, [None, None], clock, ticks)
    }

    /// One pass of the loop with the client links served too: the offboard API link on
    /// `api`, the ground-station link on `gcs` (module header).
    pub fn poll_with_clients(
        &mut self,
        sim: &mut impl Uart,
        api: &mut impl Uart,
        gcs: &mut impl Uart,
        clock: &impl Clock,
        ticks: &mut impl TickSource,
    ) -> bool {
        self.pass(sim, [Some(api), Some(gcs)], clock, ticks)
    }

    fn pass(
        &mut self,
        sim: &mut impl Uart,
        mut clients: [Option<&mut dyn Uart>; 2],
        clock: &impl Clock,
        ticks: &mut impl TickSource,
    ) -> bool {
        let ticks_before = self.stats.ticks;
        let mut busy = self.drain(sim, clock);
        if self.timing == Timing::RealTime {
            busy |= self.realtime_tick(sim, clock, ticks);
        }
        let ticked = self.stats.ticks > ticks_before;
        busy |= self.serve_clients(&mut clients, ticked, clock);
        self.housekeeping(sim, clock);
        self.stats.rx_dropped = sim.rx_dropped();
        // Bytes a UART had no room for yet: come back for them.
        busy || !self.out.is_empty()
            || clients
                .iter()
                .zip(&self.clients)
                .any(|(uart, port)| uart.is_some() && !port.out.is_empty())
    }

    /// Serves each client link that has a UART (module header, step 3). Returns whether any
    /// byte arrived.
    fn serve_clients(
        &mut self,
        uarts: &mut [Option<&mut dyn Uart>; 2],
        ticked: bool,
        clock: &impl Clock,
    ) -> bool {
        let mut busy = false;
        let now_us = clock.now_us();
        let calendar = self.signing_clock(now_us);
        let heartbeat_due = now_us >= self.next_client_heartbeat_us;
        let Self {
            autopilot,
            clients,
            signing,
            rx,
            ..
        } = self;
        for (uart, port) in uarts.iter_mut().zip(clients.iter_mut()) {
            let Some(uart) = uart.as_deref_mut() else {
                continue;
            };
            let kind = port.kind;
            port.out.set_key(signing.key(), link_id(kind));
            port.out.set_clock(signing.observe_time(calendar));
            loop {
                let n = uart.read(rx);
                if n == 0 {
                    break;
                }
                busy = true;
                port.last_rx_us = now_us;
                let ClientPort { parser, out, .. } = port;
                parser.push(&rx[..n], |f| {
                    if signing.admit(f, kind, out) {
                        // The reply is signed no earlier than what was just accepted.
                        out.set_clock(signing.observe_time(calendar));
                        autopilot.handle(f, kind, now_us, out);
                    }
                });
                // Replies go out as they are made, so a burst cannot fill the outbox.
                port.flush(uart);
            }
            if port.parser.pending() > 0 && now_us.saturating_sub(port.last_rx_us) >= STALE_FRAME_US
            {
                let ClientPort { parser, out, .. } = port;
                parser.flush_stale(|f| {
                    if signing.admit(f, kind, out) {
                        autopilot.handle(f, kind, now_us, out);
                    }
                });
            }
            autopilot.poll_link(kind, now_us, &mut port.out);
            if ticked {
                autopilot.stream(kind, &mut port.out);
            }
            autopilot.drain_events(kind, &mut port.out);
            if heartbeat_due {
                autopilot.heartbeat(&mut port.out);
            }
            port.flush(uart);
        }
        if heartbeat_due && uarts.iter().any(Option::is_some) {
            self.next_client_heartbeat_us = now_us + HEARTBEAT_US;
        }
        busy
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
        // Bytes that arrived while this pass was busy (a tick, the client links) are no idle
        // line: read them first, so that only a frame the line really left incomplete is
        // dropped.
        let late = self.drain(uart, clock);
        let now_us = clock.now_us();
        if !late
            && self.parser.pending() > 0
            && now_us.saturating_sub(self.last_rx_us) >= STALE_FRAME_US
        {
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
