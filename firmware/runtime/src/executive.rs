//! The host executive (feature `std`): runs the [`Autopilot`] against a simulator link on the
//! monotonic clock (docs/architecture.md §2).
//!
//! - **Lockstep**: block on the link (the transport's wait spins briefly, then sleeps in the
//!   OS), decode what arrived, and run one tick per HIL_SENSOR, on simulator time, right when
//!   that HIL_SENSOR is decoded — so every frame the simulator sent before it (ODOMETRY, obstacle
//!   reports) has been applied. The tick's replies are sent as soon as the chunk that held the
//!   HIL_SENSOR is decoded, before anything else (the client links, the housekeeping), which
//!   then overlaps the simulator's own work.
//! - **Real time**: one tick per period (`COM_RATE_HZ`, default 1 kHz) at absolute deadlines
//!   `start + k·period` on the monotonic clock, reading the latest state; a tick that ends after
//!   its next deadline is a deadline miss (counted, and the schedule skips ahead instead of
//!   bursting). `--rt` asks for SCHED_FIFO, mlockall and CPU pinning; where that is not
//!   permitted the executive says so and runs without.
//!
//! Client links ([`ClientLink`], PX4's offboard API and ground-station ports) are served after
//! every simulator cycle or real-time tick, without blocking: each datagram is handled and
//! answered to the client it came from, then the link's due streams (on the firmware's clock)
//! and new events go to every client of the link, and a HEARTBEAT once a second.
//!
//! Both modes send HEARTBEAT at 1 Hz (and every 100 ms before the first simulator message, so
//! a simulator waiting for the handshake sees it quickly), watch for state loss, and drop and
//! count malformed frames (the parser's [`cbfly_link::LinkStats`]). With a signing key
//! ([`Executive::set_signing_key`]) the client links pass only what [`ClientSigning`] admits
//! and sign what they send (docs/reliability.md §3); the simulator link stays unsigned. A datagram transport
//! delivers whole frames, so an incomplete frame at the end of a datagram is dropped at once; on a
//! byte stream (serial) it is dropped after the line has been idle for 5 ms.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cbfly_link::transport::{ClientSocket, Transport, TransportError, MAX_CHUNK};
use cbfly_link::{FrameParser, LinkStats};

use cbfly_link::signing::{timestamp_from_unix_us, SecretKey};

use crate::autopilot::Autopilot;
use crate::client_signing::{link_id, ClientSigning};
use crate::outbox::Outbox;
use crate::streams::LinkKind;

pub mod affinity;
pub mod counters;

/// The most datagrams one client link's socket is read for in one cycle.
pub const MAX_DATAGRAMS_PER_SERVE: usize = 64;
pub mod realtime;

/// A client link: its socket, parser and outbox (own sequence numbers).
pub struct ClientLink {
    /// Offboard API or ground station.
    pub kind: LinkKind,
    socket: ClientSocket,
    parser: FrameParser,
    out: Outbox,
}

impl ClientLink {
    /// A client link of `kind` on `socket`.
    pub fn new(kind: LinkKind, socket: ClientSocket) -> Self {
        Self {
            kind,
            socket,
            parser: FrameParser::new(),
            out: Outbox::default(),
        }
    }

    /// What the parser dropped on this link.
    pub fn stats(&self) -> LinkStats {
        self.parser.stats()
    }

    /// Frames dropped on sending: the outbox was full, or the socket's buffer (a datagram of
    /// whole frames, counted once per datagram).
    pub fn send_drops(&self) -> u64 {
        u64::from(self.out.dropped()) + self.socket.dropped_sends()
    }

    /// `udp:LOCAL -> REMOTE`.
    pub fn describe(&self) -> &str {
        self.socket.describe()
    }

    fn broadcast(&mut self) -> Result<(), TransportError> {
        let mut r = Ok(());
        for chunk in self.out.chunks(MAX_CHUNK) {
            r = r.and(self.socket.broadcast(chunk));
        }
        self.out.clear();
        r
    }
}

/// How the executive is clocked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// One tick per HIL_SENSOR.
    Lockstep,
    /// Fixed rate on the monotonic clock.
    RealTime,
}

/// Real-time statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DeadlineStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that ended after their next deadline.
    pub deadline_misses: u64,
    /// Largest lateness of a tick's start past its deadline \[µs\].
    pub max_start_late_us: f64,
    /// Largest tick compute time \[µs\].
    pub max_compute_us: f64,
    /// Sum of compute times \[µs\] (for the mean).
    pub total_compute_us: f64,
    /// Lockstep ticks were timed on the thread's CPU clock too
    /// ([`Executive::measure_tick_cpu`]); the three figures below are measured only then.
    pub cpu_measured: bool,
    /// Lockstep ticks whose CPU time exceeded the control period (1 / COM_RATE_HZ): the
    /// tick's own work overran, whatever the machine did.
    pub cpu_overruns: u64,
    /// Lockstep ticks whose wall time exceeded the control period: the overruns plus the
    /// ticks the OS preempted (a busy or virtual machine).
    pub wall_overruns: u64,
    /// Largest CPU time of a lockstep tick \[µs\].
    pub max_cpu_us: f64,
    /// Lockstep ticks whose CPU time exceeded their wall time by more than 10 µs: impossible
    /// for a true thread clock, so a count of how far this machine's CPU clock can be trusted.
    pub cpu_above_wall: u64,
    /// The simulator times of the first [`OVERRUNS_KEPT`] CPU overruns \[µs\] (the first
    /// `cpu_overruns.min(OVERRUNS_KEPT)` entries), to find what they coincided with.
    pub first_cpu_overruns_us: [u64; OVERRUNS_KEPT],
}

/// How many CPU overruns' times [`DeadlineStats`] keeps.
pub const OVERRUNS_KEPT: usize = 8;

/// The executive: autopilot, parser and outbox for the simulator link.
pub struct Executive {
    /// The autopilot.
    pub autopilot: Autopilot,
    parser: FrameParser,
    out: Outbox,
    datagram: bool,
    timing: Timing,
    start: Instant,
    next_heartbeat_us: u64,
    heard_sim: bool,
    stats: DeadlineStats,
    idle_since_pending: Option<Instant>,
    buf: Box<[u8; MAX_CHUNK]>,
    clients: Vec<ClientLink>,
    next_client_heartbeat_us: u64,
    signing: ClientSigning,
}

impl Executive {
    /// An executive for a link that delivers datagrams (`datagram`: UDP, iceoryx2) or a byte
    /// stream (serial).
    pub fn new(autopilot: Autopilot, timing: Timing, datagram: bool) -> Self {
        Self {
            autopilot,
            parser: FrameParser::new(),
            out: Outbox::default(),
            datagram,
            timing,
            start: Instant::now(),
            next_heartbeat_us: 0,
            heard_sim: false,
            stats: DeadlineStats::default(),
            idle_since_pending: None,
            buf: Box::new([0u8; MAX_CHUNK]),
            clients: Vec::new(),
            next_client_heartbeat_us: 0,
            signing: ClientSigning::default(),
        }
    }

    /// Serves `link` too (the offboard API or ground-station link).
    pub fn add_client_link(&mut self, link: ClientLink) {
        self.clients.push(link);
    }

    /// Times every lockstep tick on the thread's CPU clock as well as the wall clock, to tell
    /// a tick that overran (CPU time above the period) from one the OS preempted (wall time
    /// above it): two more clock reads per tick (`cbfly-fw --tick-cpu-time`).
    pub fn measure_tick_cpu(&mut self, on: bool) {
        self.stats.cpu_measured = on;
    }

    /// The client links.
    pub fn client_links(&self) -> &[ClientLink] {
        &self.clients
    }

    /// Requires MAVLink 2 signing with `key` on the client links (none: everything unsigned,
    /// as without signing), with a fresh replay table.
    pub fn set_signing_key(&mut self, key: Option<SecretKey>) {
        self.signing = ClientSigning::new(key);
    }

    /// The client links' signing state: the current key, the verifier's and SETUP_SIGNING's
    /// counters.
    pub fn signing(&self) -> &ClientSigning {
        &self.signing
    }

    /// Reads every client datagram waiting, handles it, and answers the client it came from;
    /// then each link's due streams (after a tick) and its new events.
    fn serve_clients(&mut self, ticked: bool) -> Result<(), TransportError> {
        if self.clients.is_empty() {
            return Ok(());
        }
        let now = self.now_us();
        // The signing clock: the system clock as 10 µs units since 2015 (0 if it reads
        // before 1970), never behind what was accepted or sent already.
        let unix_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let sign_clock = self.signing.observe_time(timestamp_from_unix_us(unix_us));
        let Self {
            autopilot,
            clients,
            buf,
            signing,
            ..
        } = self;
        for link in clients.iter_mut() {
            link.out.set_key(signing.key(), link_id(link.kind));
            link.out.set_clock(sign_clock);
            // At most MAX_DATAGRAMS_PER_SERVE a cycle: a client faster than the loop waits in
            // the socket's buffer (the kernel drops what overflows it) instead of stalling it.
            for _ in 0..MAX_DATAGRAMS_PER_SERVE {
                let Some((n, from)) = link.socket.recv(buf)? else {
                    break;
                };
                let ClientLink {
                    kind, parser, out, ..
                } = link;
                let mut handled = false;
                let mut on_frame = |f: &cbfly_link::Frame| {
                    if signing.admit(f, *kind, out) {
                        handled = true;
                        autopilot.handle(f, *kind, now, out);
                    }
                };
                parser.push(&buf[..n], &mut on_frame);
                parser.end_of_datagram(&mut on_frame);
                // Only a sender of a frame that was handled becomes one of the link's peers.
                let from = if handled {
                    link.socket.admit(from)
                } else {
                    from
                };
                for chunk in link.out.chunks(MAX_CHUNK) {
                    link.socket.send_to(from, chunk)?;
                }
                link.out.clear();
            }
            autopilot.poll_link(link.kind, now, &mut link.out);
            if ticked {
                autopilot.stream(link.kind, &mut link.out);
            }
            autopilot.drain_events(link.kind, &mut link.out);
            if now >= self.next_client_heartbeat_us {
                autopilot.heartbeat(&mut link.out);
            }
            link.broadcast()?;
        }
        if now >= self.next_client_heartbeat_us {
            self.next_client_heartbeat_us = now + 1_000_000;
        }
        Ok(())
    }

    /// Microseconds on the monotonic clock since the executive started.
    pub fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }

    /// What the parser dropped.
    pub fn link_stats(&self) -> LinkStats {
        self.parser.stats()
    }

    /// Real-time statistics so far.
    pub fn deadline_stats(&self) -> DeadlineStats {
        self.stats
    }

    fn flush(&mut self, link: &mut dyn Transport) -> Result<(), TransportError> {
        let mut r = Ok(());
        for chunk in self.out.chunks(MAX_CHUNK) {
            r = r.and(link.send(chunk));
        }
        self.out.clear();
        r
    }

    /// Decodes what has arrived; in lockstep runs a tick for every HIL_SENSOR, and sends the
    /// replies as soon as the chunk that ticked is decoded (before looking for more), so the
    /// simulator's wait for them does not include this side's next `recv`. Returns the number
    /// of ticks run.
    fn drain(&mut self, link: &mut dyn Transport) -> Result<u32, TransportError> {
        let mut ticks = 0;
        loop {
            let ticks_before = ticks;
            let n = link.recv(&mut self.buf[..])?;
            if n == 0 {
                break;
            }
            self.heard_sim = true;
            let now = self.now_us();
            let lockstep = self.timing == Timing::Lockstep;
            let Self {
                autopilot,
                parser,
                out,
                buf,
                stats,
                ..
            } = self;
            let mut on_frame = |f: &cbfly_link::Frame, errors: u32| {
                autopilot.handle(f, LinkKind::Sim, now, out);
                if lockstep {
                    if let Some(t) = autopilot.take_tick_due() {
                        let cpu0 = stats.cpu_measured.then(realtime::clock::thread_cpu_ns);
                        let t0 = Instant::now();
                        autopilot.tick(
                            t,
                            true,
                            errors,
                            0,
                            &|| t0.elapsed().as_secs_f32() * 1e6,
                            out,
                        );
                        if let Some(cpu0) = cpu0 {
                            let cpu_ns = realtime::clock::thread_cpu_ns().saturating_sub(cpu0);
                            let wall_ns = t0.elapsed().as_nanos() as u64;
                            count_tick_cpu(stats, autopilot, t, cpu_ns, wall_ns);
                        }
                        ticks += 1;
                    }
                }
            };
            // The parser's counters as they stand when a frame is handled.
            let errors_before = parser.stats().errors();
            parser.push(&buf[..n], |f| on_frame(f, errors_before));
            if self.datagram {
                let errors = parser.stats().errors();
                parser.end_of_datagram(|f| on_frame(f, errors));
            }
            if ticks > ticks_before {
                self.flush(link)?;
            }
        }
        if ticks > 0 {
            self.stats.ticks += u64::from(ticks);
        }
        Ok(ticks)
    }

    fn housekeeping(&mut self, link: &mut dyn Transport) -> Result<(), TransportError> {
        let now = self.now_us();
        if now >= self.next_heartbeat_us {
            self.autopilot.heartbeat(&mut self.out);
            self.next_heartbeat_us = now + if self.heard_sim { 1_000_000 } else { 100_000 };
        }
        self.autopilot.poll(now, &mut self.out);
        self.autopilot.drain_events(LinkKind::Sim, &mut self.out);
        if !self.datagram && self.parser.pending() > 0 {
            let since = *self.idle_since_pending.get_or_insert_with(Instant::now);
            if since.elapsed() >= Duration::from_millis(5) {
                let Self {
                    autopilot,
                    parser,
                    out,
                    ..
                } = self;
                parser.flush_stale(|f| autopilot.handle(f, LinkKind::Sim, now, out));
                self.idle_since_pending = None;
            }
        } else {
            self.idle_since_pending = None;
        }
        self.flush(link)
    }

    /// One lockstep cycle: wait up to `max_wait` for the simulator, decode, tick, reply.
    /// Returns the number of ticks run.
    pub fn lockstep_once(
        &mut self,
        link: &mut dyn Transport,
        max_wait: Duration,
    ) -> Result<u32, TransportError> {
        let wait = if self.parser.pending() > 0 && !self.datagram {
            max_wait.min(Duration::from_millis(5))
        } else {
            max_wait
        };
        link.wait_readable(wait)?;
        let ticks = self.drain(link)?;
        self.flush(link)?;
        self.serve_clients(ticks > 0)?;
        self.housekeeping(link)?;
        Ok(ticks)
    }

    /// Runs lockstep until `stop` is set.
    pub fn run_lockstep(
        &mut self,
        link: &mut dyn Transport,
        stop: &AtomicBool,
    ) -> Result<(), TransportError> {
        while !stop.load(Ordering::Relaxed) {
            self.lockstep_once(link, Duration::from_millis(50))?;
        }
        Ok(())
    }
}

/// Counts the lockstep tick at simulator time `time_us` that took `cpu_ns` of CPU and
/// `wall_ns` of wall time against the control period.
fn count_tick_cpu(
    stats: &mut DeadlineStats,
    autopilot: &Autopilot,
    time_us: u64,
    cpu_ns: u64,
    wall_ns: u64,
) {
    let rate_hz = autopilot.params().get(crate::params::Id::COM_RATE_HZ);
    let period_ns = (1e9 / f64::from(rate_hz)) as u64;
    if cpu_ns > period_ns {
        if let Some(slot) = stats
            .first_cpu_overruns_us
            .get_mut(stats.cpu_overruns as usize)
        {
            *slot = time_us;
        }
        stats.cpu_overruns += 1;
    }
    if wall_ns > period_ns {
        stats.wall_overruns += 1;
    }
    if cpu_ns > wall_ns + 10_000 {
        stats.cpu_above_wall += 1;
    }
    stats.max_cpu_us = stats.max_cpu_us.max(cpu_ns as f64 / 1e3);
}

/// What `--rt` could and could not get.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    /// SCHED_FIFO was set.
    pub fifo: bool,
    /// Memory was locked.
    pub mlock: bool,
    /// Pinned to this CPU.
    pub pinned: Option<usize>,
    /// Why something was not granted.
    pub messages: Vec<String>,
}

/// Asks for SCHED_FIFO (priority `priority`), mlockall and pinning to `cpu`, reporting what
/// was refused (an unprivileged process usually gets none of the first two).
#[allow(unsafe_code)]
pub fn request_realtime(priority: i32, cpu: Option<usize>) -> RtReport {
    let mut r = RtReport::default();
    // SAFETY: sched_param is plain data; sched_setscheduler(0, ..) acts on this thread's
    // process and reads only the struct passed.
    let param = libc::sched_param {
        sched_priority: priority,
    };
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        r.fifo = true;
    } else {
        r.messages.push(format!(
            "SCHED_FIFO not granted ({}); running with the default scheduler (needs CAP_SYS_NICE or an rtprio limit)",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: mlockall takes flags only.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        r.mlock = true;
    } else {
        r.messages.push(format!(
            "mlockall not granted ({}); pages may fault in during the run (needs CAP_IPC_LOCK or a memlock limit)",
            std::io::Error::last_os_error()
        ));
    }
    if let Some(c) = cpu {
        // SAFETY: cpu_set_t is plain data, zeroed then set through libc's CPU_SET; the call
        // reads only the set passed, for this thread (pid 0).
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if ok {
            r.pinned = Some(c);
        } else {
            r.messages.push(format!(
                "could not pin to CPU {c} ({})",
                std::io::Error::last_os_error()
            ));
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_counts_as_an_overrun_by_its_cpu_time_and_as_late_by_its_wall_time() {
        // COM_RATE_HZ 1 kHz by default: a 1 ms period.
        let ap = Autopilot::new();
        let mut stats = DeadlineStats::default();
        count_tick_cpu(&mut stats, &ap, 5_000_000, 20_000, 2_000_000); // preempted
        count_tick_cpu(&mut stats, &ap, 5_001_000, 1_500_000, 1_600_000); // overran
        count_tick_cpu(&mut stats, &ap, 5_002_000, 10_000, 12_000); // on time
        count_tick_cpu(&mut stats, &ap, 5_003_000, 40_000, 12_000); // a clock that lies
        assert_eq!((stats.cpu_overruns, stats.wall_overruns), (1, 2));
        assert_eq!(stats.cpu_above_wall, 1);
        assert_eq!(stats.first_cpu_overruns_us[0], 5_001_000);
        assert_eq!(stats.max_cpu_us, 1500.0);
    }
}
