//! The bare link's round trip per transport, for the lockstep section's time budget: a
//! [`PING_BYTES`]-byte chunk (Example 4's sensor batch per tick, on average) sent from the
//! simulator's end and, once a thread at the firmware's end has it whole, a
//! [`REPLY_BYTES`]-byte answer (its replies per tick) read back whole, with the two ends'
//! threads pinned to two CPUs as in the lockstep runs. No MAVLink, no firmware: what the
//! transport itself costs both ways, spin and wake-up included.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cbfly_link::transport::{open, Role, Transport, TransportSpec, UdpTransport, MAX_CHUNK};
use cbfly_runtime::executive::affinity;

use super::pty::PtyPair;
use super::Transport as Kind;
use crate::sitl::memory;

/// The chunk sent to the firmware's end.
pub const PING_BYTES: usize = 475;
/// The answer sent back.
pub const REPLY_BYTES: usize = 261;
/// What the answer is made of.
const REPLY_BYTE: u8 = 0x5A;
/// Untimed round trips first.
const WARM_UP: usize = 500;
/// How long one read may stall before the measurement gives up.
const GIVE_UP: Duration = Duration::from_secs(5);

type Boxed = Box<dyn Transport + Send>;

/// The two ends of a link of kind `kind` (and the PTY pair behind a serial one).
fn ends(kind: Kind, dir: &std::path::Path) -> Result<(Boxed, Boxed, Option<PtyPair>), String> {
    let err = |e: cbfly_link::transport::TransportError| e.to_string();
    Ok(match kind {
        Kind::Iceoryx2 => {
            let spec = TransportSpec::Iceoryx2(format!("cbfly-bench-raw-{}", std::process::id()));
            (
                open(&spec, Role::Simulator).map_err(err)?,
                open(&spec, Role::Firmware).map_err(err)?,
                None,
            )
        }
        Kind::Udp => {
            let (sim, addr) = UdpTransport::bind_sim(([127, 0, 0, 1], 0).into()).map_err(err)?;
            let fw = UdpTransport::connect_fw(addr).map_err(err)?;
            (Box::new(sim), Box::new(fw), None)
        }
        Kind::Serial => {
            let pty = PtyPair::start(&dir.join("pty-raw"))?;
            let spec = |p: &std::path::Path| TransportSpec::Serial {
                path: p.display().to_string(),
                baud: cbfly_link::transport::DEFAULT_BAUD,
            };
            (
                open(&spec(&pty.sim), Role::Simulator).map_err(err)?,
                open(&spec(&pty.firmware), Role::Firmware).map_err(err)?,
                Some(pty),
            )
        }
        Kind::Inproc => {
            let (sim, fw) = memory::pair();
            (Box::new(sim), Box::new(fw), None)
        }
    })
}

/// Reads until `out.len()` bytes came (a byte stream may deliver a chunk in pieces), through
/// `scratch` (the MAX_CHUNK buffer `recv` asks for).
fn read_exactly(t: &mut Boxed, scratch: &mut [u8], out: &mut [u8]) -> Result<(), String> {
    let mut have = 0;
    let start = Instant::now();
    while have < out.len() {
        if start.elapsed() > GIVE_UP {
            return Err(format!("{}: the echo stalled", t.describe()));
        }
        if t.wait_readable(Duration::from_millis(50))
            .map_err(|e| e.to_string())?
        {
            let n = t.recv(scratch).map_err(|e| e.to_string())?;
            if have + n > out.len() {
                return Err(format!(
                    "{}: more bytes came back than were sent",
                    t.describe()
                ));
            }
            out[have..have + n].copy_from_slice(&scratch[..n]);
            have += n;
        }
    }
    Ok(())
}

/// `round_trips` timed round trips over `kind` \[µs\].
pub(super) fn round_trips(
    kind: Kind,
    round_trips: usize,
    dir: &std::path::Path,
) -> Result<Vec<f64>, String> {
    let (mut sim, mut fw, _pty) = ends(kind, dir)?;
    let pair = affinity::pair();
    let stop = Arc::new(AtomicBool::new(false));
    let stop_echo = stop.clone();
    let echo = std::thread::spawn(move || -> Result<(), String> {
        if let Some((_, theirs)) = pair {
            let _ = affinity::set(0, &[theirs]);
        }
        // Speak first, so a UDP simulator end learns its peer.
        fw.send(&[REPLY_BYTE]).map_err(|e| e.to_string())?;
        let mut buf = vec![0u8; MAX_CHUNK];
        let reply = [REPLY_BYTE; REPLY_BYTES];
        let mut have = 0;
        while !stop_echo.load(Ordering::Relaxed) {
            if fw
                .wait_readable(Duration::from_millis(20))
                .map_err(|e| e.to_string())?
            {
                have += fw.recv(&mut buf).map_err(|e| e.to_string())?;
                if have >= PING_BYTES {
                    have -= PING_BYTES;
                    fw.send(&reply).map_err(|e| e.to_string())?;
                }
            }
        }
        Ok(())
    });
    let previous = affinity::allowed(0).ok();
    if let Some((mine, _)) = pair {
        let _ = affinity::set(0, &[mine]);
    }
    let mut scratch = vec![0u8; MAX_CHUNK];
    let ping: Vec<u8> = (0..PING_BYTES).map(|i| (i * 7) as u8).collect();
    let mut pong = vec![0u8; REPLY_BYTES];
    let measured = (|| {
        read_exactly(&mut sim, &mut scratch, &mut pong[..1])?;
        let mut samples = Vec::with_capacity(round_trips);
        for i in 0..WARM_UP + round_trips {
            let t0 = Instant::now();
            sim.send(&ping).map_err(|e| e.to_string())?;
            read_exactly(&mut sim, &mut scratch, &mut pong)?;
            if i >= WARM_UP {
                samples.push(t0.elapsed().as_secs_f64() * 1e6);
            }
        }
        if pong.iter().any(|&b| b != REPLY_BYTE) {
            return Err(format!("{}: the answer came back changed", sim.describe()));
        }
        Ok(samples)
    })();
    stop.store(true, Ordering::Relaxed);
    let echoed = echo
        .join()
        .map_err(|_| "the echo thread panicked".to_string())?;
    if let Some(p) = previous {
        let _ = affinity::set(0, &p);
    }
    echoed?;
    measured
}
