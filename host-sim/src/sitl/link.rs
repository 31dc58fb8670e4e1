//! The simulator's end of the MAVLink link to the firmware: encodes and sends frames, parses
//! what comes back, and writes every frame either way into flight.tlog, stamped with the wall
//! clock. It also carries the run's stop flag (set by SIGINT/SIGTERM in `cbfly-sim sitl`), so
//! that every wait on the link can end early with [`SitlError::Stopped`].

use std::fmt;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use cbfly_link::messages::Heartbeat;
use cbfly_link::transport::{Transport, MAX_CHUNK};
use cbfly_link::{encode, Frame, FrameParser, Header, Message, MAX_FRAME_LEN};

use crate::tlog::{unix_time_us, TlogWriter};

/// The simulator's MAVLink ids (system 1, component 200, as Gazebo's PX4 plugin sends).
pub const SIM_HEADER: (u8, u8) = (1, 200);

/// Why a SITL step or set-up did not complete.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SitlError {
    /// A stop was asked for (the stop flag was set): not a failure.
    Stopped,
    /// The run failed: the firmware died or went silent, the link failed, or it refused the
    /// set-up.
    Failed(String),
}

impl fmt::Display for SitlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Stopped => f.write_str("stopped on request"),
            Self::Failed(why) => f.write_str(why),
        }
    }
}

impl From<String> for SitlError {
    fn from(why: String) -> Self {
        Self::Failed(why)
    }
}

impl From<&str> for SitlError {
    fn from(why: &str) -> Self {
        Self::Failed(why.to_string())
    }
}

/// A connected link: the transport, its parser and the flight log.
pub struct Link {
    t: Box<dyn Transport + Send>,
    parser: FrameParser,
    tlog: TlogWriter,
    seq: u8,
    wall0_us: u64,
    started: Instant,
    buf: Vec<u8>,
    datagram: bool,
    stop: Arc<AtomicBool>,
}

impl Link {
    /// A link over `t` (`datagram`: one frame set per receive, as UDP and iceoryx2 deliver
    /// them), logging into `tlog`, ending its waits when `stop` is set.
    pub fn new(
        t: Box<dyn Transport + Send>,
        datagram: bool,
        tlog: TlogWriter,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            t,
            parser: FrameParser::new(),
            tlog,
            seq: 0,
            wall0_us: unix_time_us(SystemTime::now()),
            started: Instant::now(),
            buf: vec![0u8; MAX_CHUNK],
            datagram,
            stop,
        }
    }

    /// `Err(Stopped)` once the stop flag is set.
    pub fn check_stop(&self) -> Result<(), SitlError> {
        if self.stop.load(Ordering::Relaxed) {
            Err(SitlError::Stopped)
        } else {
            Ok(())
        }
    }

    /// Whether the stop flag is set.
    pub fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Frames from the firmware that failed to parse.
    pub fn parse_errors(&self) -> u32 {
        self.parser.stats().errors()
    }

    /// Writes out what flight.tlog buffered.
    pub fn flush_tlog(&mut self) -> Result<(), String> {
        self.tlog.flush().map_err(|e| format!("flight.tlog: {e}"))
    }

    fn now_us(&self) -> u64 {
        self.wall0_us + self.started.elapsed().as_micros() as u64
    }

    /// Sends four malformed frames, one per write (see
    /// [`super::bridge::SitlOptions::inject_faults_every`]); they are not logged.
    pub fn send_faults(&mut self) -> Result<(), String> {
        let mut f = [0u8; MAX_FRAME_LEN];
        let hb = Heartbeat {
            type_: 6,
            autopilot: 8,
            ..Default::default()
        };
        let n = encode(
            Header {
                system_id: SIM_HEADER.0,
                component_id: SIM_HEADER.1,
                sequence: 0,
            },
            &hb,
            &mut f,
        );
        let garbage = [0x55u8, 0x00, 0x13, 0x37, 0xAA, 0x42, 0x00, 0x99];
        let mut bad_crc = f;
        bad_crc[n - 1] ^= 0xFF;
        let truncated = &f[..n - 3];
        let mut unknown = f;
        unknown[7] = 0x10; // message id 0x270F10: no such message in the dialects
        unknown[8] = 0x0F;
        unknown[9] = 0x27;
        for bytes in [&garbage[..], &bad_crc[..n], truncated, &unknown[..n]] {
            self.t
                .send(bytes)
                .map_err(|e| format!("simulator link: {e}"))?;
        }
        Ok(())
    }

    /// Encodes, logs and sends `msg`.
    pub fn send<M: Message>(&mut self, msg: &M) -> Result<(), String> {
        let mut f = [0u8; MAX_FRAME_LEN];
        let n = encode(
            Header {
                system_id: SIM_HEADER.0,
                component_id: SIM_HEADER.1,
                sequence: self.seq,
            },
            msg,
            &mut f,
        );
        self.seq = self.seq.wrapping_add(1);
        let now = self.now_us();
        self.tlog
            .record(now, &f[..n])
            .map_err(|e| format!("flight.tlog: {e}"))?;
        self.t
            .send(&f[..n])
            .map_err(|e| format!("simulator link: {e}"))
    }

    /// Waits up to `timeout` for bytes and hands every frame to `on` (and to flight.tlog).
    pub fn poll(&mut self, timeout: Duration, on: &mut dyn FnMut(&Frame)) -> Result<(), String> {
        self.t
            .wait_readable(timeout)
            .map_err(|e| format!("simulator link: {e}"))?;
        loop {
            let n = self
                .t
                .recv(&mut self.buf)
                .map_err(|e| format!("simulator link: {e}"))?;
            if n == 0 {
                return Ok(());
            }
            let now = self.now_us();
            let Self {
                parser, tlog, buf, ..
            } = self;
            let mut raw = [0u8; MAX_FRAME_LEN];
            let mut handle = |f: &Frame| {
                let len = f.to_bytes(&mut raw);
                let _ = tlog.record(now, &raw[..len]);
                on(f);
            };
            parser.push(&buf[..n], &mut handle);
            if self.datagram {
                self.parser.end_of_datagram(&mut handle);
            }
        }
    }
}
