//! The simulator's end of the MAVLink link to the firmware: encodes and sends frames, parses
//! what comes back, and writes every frame either way into flight.tlog, stamped with the wall
//! clock. It also carries the run's stop flag (set by SIGINT/SIGTERM in `cbfly-sim sitl`), so
//! that every wait on the link can end early with [`SitlError::Stopped`].
//!
//! Frames are BATCHED: [`Link::send`] encodes a frame into a send buffer, and the buffer goes
//! to the transport as one write (one datagram, one shared-memory sample) when the link is
//! polled ([`Link::poll`] flushes before it waits), flushed ([`Link::flush`]), or when the
//! next frame would not fit in [`MAX_CHUNK`] bytes — so a batch always holds whole frames, and
//! a tick's sensor set (five frames or more) costs the transport one send instead of one per
//! frame. The firmware's parser handles several frames per datagram, in order, exactly as it
//! handles them one by one. A batch's frames go into flight.tlog right AFTER the send, while
//! the firmware works on them, all stamped with the time of the send (one clock read per
//! batch). [`Link::poll_until`] stops reading once the frame a caller waits for is in, so a
//! lockstep step does not wait for one more (empty) receive.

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
    /// Encoded frames not yet handed to the transport (at most MAX_CHUNK bytes).
    tx: Vec<u8>,
    /// Where each frame in `tx` ends.
    tx_ends: Vec<usize>,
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
            tx: Vec::with_capacity(MAX_CHUNK),
            // A frame is at least 12 bytes (an empty v2 payload).
            tx_ends: Vec::with_capacity(MAX_CHUNK / 12 + 1),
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

    /// Datagrams the transport dropped because they did not come from the firmware.
    pub fn foreign_datagrams(&self) -> u64 {
        self.t.foreign_datagrams()
    }

    /// Writes out what flight.tlog buffered.
    pub fn flush_tlog(&mut self) -> Result<(), String> {
        self.tlog.flush().map_err(|e| format!("flight.tlog: {e}"))
    }

    fn now_us(&self) -> u64 {
        self.wall0_us + self.started.elapsed().as_micros() as u64
    }

    /// Hands the batched frames to the transport (one write), if there are any, then logs
    /// them.
    pub fn flush(&mut self) -> Result<(), String> {
        if self.tx.is_empty() {
            return Ok(());
        }
        let now = self.now_us();
        let sent = self
            .t
            .send(&self.tx)
            .map_err(|e| format!("simulator link: {e}"));
        let mut start = 0;
        let mut logged = Ok(());
        for &end in &self.tx_ends {
            logged = logged.and(self.tlog.record(now, &self.tx[start..end]));
            start = end;
        }
        self.tx.clear();
        self.tx_ends.clear();
        sent?;
        logged.map_err(|e| format!("flight.tlog: {e}"))
    }

    /// Sends four malformed frames, one per write, after the batch so far (see
    /// [`super::bridge::SitlOptions::inject_faults_every`]); they are not logged.
    pub fn send_faults(&mut self) -> Result<(), String> {
        self.flush()?;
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

    /// Queues a fault stage's messages ([`super::faults`]) in their order.
    pub fn send_out(&mut self, out: &[super::faults::Out]) -> Result<(), String> {
        use super::faults::Out;
        for o in out {
            match o {
                Out::Odometry(m) => self.send(m)?,
                Out::Sensor(m) => self.send(m)?,
            }
        }
        Ok(())
    }

    /// Encodes `msg` and adds it to the batch (the module header), flushing the batch first
    /// when `msg` would not fit.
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
        if self.tx.len() + n > MAX_CHUNK {
            self.flush()?;
        }
        self.tx.extend_from_slice(&f[..n]);
        self.tx_ends.push(self.tx.len());
        Ok(())
    }

    /// Flushes the batch, then waits up to `timeout` for bytes and hands every frame to `on`
    /// (and to flight.tlog).
    pub fn poll(&mut self, timeout: Duration, on: &mut dyn FnMut(&Frame)) -> Result<(), String> {
        self.poll_until(timeout, &mut |f| {
            on(f);
            false
        })
        .map(|_| ())
    }

    /// [`Link::poll`], but stops reading after the chunk in which `on` first returns true
    /// (what is left is read by the next poll); Ok(true) when it did.
    pub fn poll_until(
        &mut self,
        timeout: Duration,
        on: &mut dyn FnMut(&Frame) -> bool,
    ) -> Result<bool, String> {
        self.flush()?;
        self.t
            .wait_readable(timeout)
            .map_err(|e| format!("simulator link: {e}"))?;
        let mut done = false;
        while !done {
            let n = self
                .t
                .recv(&mut self.buf)
                .map_err(|e| format!("simulator link: {e}"))?;
            if n == 0 {
                break;
            }
            let now = self.now_us();
            let Self {
                parser, tlog, buf, ..
            } = self;
            let mut raw = [0u8; MAX_FRAME_LEN];
            let mut handle = |f: &Frame| {
                let len = f.to_bytes(&mut raw);
                let _ = tlog.record(now, &raw[..len]);
                done |= on(f);
            };
            parser.push(&buf[..n], &mut handle);
            if self.datagram {
                self.parser.end_of_datagram(&mut handle);
            }
        }
        Ok(done)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tlog::TlogReader;
    use cbfly_link::messages::{Heartbeat, ParamSet};
    use std::path::PathBuf;

    fn tlog_path(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("cbfly-link-{tag}-{}.tlog", std::process::id()))
    }

    /// A transport that keeps every write it is given, one entry per `send`.
    #[derive(Clone, Default)]
    struct Writes(Arc<std::sync::Mutex<Vec<Vec<u8>>>>);

    impl Transport for Writes {
        fn send(&mut self, bytes: &[u8]) -> Result<(), cbfly_link::transport::TransportError> {
            self.0.lock().unwrap().push(bytes.to_vec());
            Ok(())
        }
        fn recv(&mut self, _: &mut [u8]) -> Result<usize, cbfly_link::transport::TransportError> {
            Ok(0)
        }
        fn wait_readable(
            &mut self,
            _: Duration,
        ) -> Result<bool, cbfly_link::transport::TransportError> {
            Ok(false)
        }
        fn describe(&self) -> &str {
            "writes"
        }
    }

    impl Writes {
        fn take(&self) -> Vec<Vec<u8>> {
            std::mem::take(&mut *self.0.lock().unwrap())
        }
    }

    /// A link whose writes are kept.
    fn link(tag: &str) -> (Link, Writes, PathBuf) {
        let writes = Writes::default();
        let path = tlog_path(tag);
        let tlog = TlogWriter::create(&path).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        (
            Link::new(Box::new(writes.clone()), true, tlog, stop),
            writes,
            path,
        )
    }

    fn frames(bytes: &[u8]) -> Vec<u32> {
        let mut ids = Vec::new();
        FrameParser::new().push(bytes, |f| ids.push(f.message_id));
        ids
    }

    fn param(i: usize) -> ParamSet {
        let mut id = [0u8; 16];
        id[0] = b'A' + (i % 26) as u8;
        ParamSet {
            param_value: i as f32,
            target_system: 1,
            target_component: 1,
            param_id: id,
            param_type: 9,
        }
    }

    #[test]
    fn frames_wait_for_the_flush_and_go_as_one_write_then_into_the_log() {
        let (mut link, fw, path) = link("batch");
        link.send(&Heartbeat::default()).unwrap();
        link.send(&param(0)).unwrap();
        link.send(&Heartbeat::default()).unwrap();
        assert!(fw.take().is_empty(), "sent before the flush");
        link.flush().unwrap();
        let got = fw.take();
        assert_eq!(got.len(), 1, "one write");
        assert_eq!(
            frames(&got[0]),
            [Heartbeat::ID, ParamSet::ID, Heartbeat::ID]
        );
        link.flush().unwrap();
        assert!(fw.take().is_empty(), "an empty flush wrote");
        link.flush_tlog().unwrap();
        let logged: Vec<_> = TlogReader::open(&path)
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(logged.len(), 3);
        assert_eq!(
            logged
                .iter()
                .map(|r| r.frame.clone())
                .collect::<Vec<_>>()
                .concat(),
            got[0],
            "the log holds the frames as sent"
        );
        assert!(logged
            .iter()
            .all(|r| r.unix_time_us == logged[0].unix_time_us));
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn a_batch_never_exceeds_a_chunk_and_ends_on_a_frame() {
        let (mut link, fw, path) = link("split");
        let n = 200; // PARAM_SET frames are 35 bytes: three chunks' worth
        for i in 0..n {
            link.send(&param(i)).unwrap();
        }
        link.flush().unwrap();
        let got = fw.take();
        assert!(got.len() >= 2, "{} chunks", got.len());
        let mut total = 0;
        for c in &got {
            assert!(c.len() <= MAX_CHUNK);
            let ids = frames(c);
            assert!(ids.iter().all(|&id| id == ParamSet::ID));
            total += ids.len();
        }
        assert_eq!(total, n, "a frame was split or lost");
        let _ = std::fs::remove_file(path);
    }

    #[test]
    fn poll_until_stops_after_the_datagram_it_waited_for() {
        use cbfly_link::transport::UdpTransport;
        let (sim, addr) = UdpTransport::bind_sim("127.0.0.1:0".parse().unwrap()).unwrap();
        let mut fw = UdpTransport::connect_fw(addr).unwrap();
        let path = tlog_path("until");
        let tlog = TlogWriter::create(&path).unwrap();
        let mut link = Link::new(Box::new(sim), true, tlog, Arc::new(AtomicBool::new(false)));
        let header = Header {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let mut f = [0u8; MAX_FRAME_LEN];
        let n = encode(header, &param(1), &mut f);
        fw.send(&f[..n]).unwrap();
        let n = encode(header, &Heartbeat::default(), &mut f);
        fw.send(&f[..n]).unwrap();
        let mut seen = Vec::new();
        let wait = |link: &mut Link, want: u32, seen: &mut Vec<u32>| {
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(10) {
                let done = link
                    .poll_until(Duration::from_millis(50), &mut |f| {
                        seen.push(f.message_id);
                        f.message_id == want
                    })
                    .unwrap();
                if done {
                    return;
                }
            }
            panic!("{want} never came");
        };
        wait(&mut link, ParamSet::ID, &mut seen);
        assert_eq!(
            seen,
            [ParamSet::ID],
            "it read on after the datagram it waited for"
        );
        wait(&mut link, Heartbeat::ID, &mut seen);
        assert_eq!(seen, [ParamSet::ID, Heartbeat::ID]);
        let _ = std::fs::remove_file(path);
    }
}
