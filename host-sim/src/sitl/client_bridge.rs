//! PX4's UDP client ports for the firmware on QEMU (`cbfly-sim sitl --firmware qemu`): each of
//! the image's client UARTs (UART1, the offboard API link; UART2, the ground-station link; on
//! pseudo-terminals) is bridged to a UDP socket bound where `cbfly-fw` binds its client link,
//! so MAVSDK, pymavlink and QGroundControl connect to the MCU exactly as to the host firmware.
//!
//! One thread per link moves bytes both ways, never parsing more than it must:
//!
//! - **UDP → UART**: every datagram is written to the terminal as it came. Its sender becomes
//!   a peer of the socket ([`ClientSocket::admit`]) when the datagram holds a MAVLink frame
//!   whose checksum is valid, so garbage from many ports cannot push the real clients out.
//! - **UART → UDP**: the bytes are cut into whole frames (the MAVLink 1 or 2 length fields, the
//!   signature included; a byte that starts no frame is skipped and counted) and the frames read
//!   together go out as one datagram to the link's default remote and every peer
//!   ([`ClientSocket::broadcast`]). A serial line has a single peer, so the firmware cannot
//!   address one client: its replies reach every client of the link, as on a telemetry radio.
//!
//! The bridge adds at most a millisecond of polling latency each way. It never signs or checks
//! signatures: with signing on, the image verifies what it receives and signs what it sends
//! (`cbfly_mcu::firmware`, its client links).

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use cbfly_link::transport::{open, ClientSocket, Role, Transport, TransportSpec, MAX_CHUNK};
use cbfly_link::FrameParser;

/// How long an idle bridge waits on its terminal before looking at the socket again.
const IDLE_WAIT: Duration = Duration::from_millis(1);

/// What one link's bridge counted.
#[derive(Debug, Default)]
pub struct BridgeCounters {
    /// Datagrams from clients written to the UART.
    pub datagrams_in: AtomicU64,
    /// Datagrams of the firmware's frames sent to the clients.
    pub datagrams_out: AtomicU64,
    /// Bytes from the UART that started no frame (skipped).
    pub bytes_skipped: AtomicU64,
}

/// A running bridge: its thread stops and is joined when this is dropped.
pub struct ClientBridge {
    description: String,
    stop: Arc<AtomicBool>,
    counters: Arc<BridgeCounters>,
    error: Arc<std::sync::Mutex<Option<String>>>,
    thread: Option<JoinHandle<()>>,
}

impl ClientBridge {
    /// Bridges the terminal at `pty` to a UDP socket bound at `local` that sends to `remote`
    /// until clients speak.
    pub fn start(pty: &str, local: SocketAddr, remote: SocketAddr) -> Result<Self, String> {
        let socket = ClientSocket::bind(local, remote).map_err(|e| e.to_string())?;
        let spec = TransportSpec::Serial {
            path: pty.to_string(),
            baud: 115_200,
        };
        let uart = open(&spec, Role::Simulator)
            .map_err(|e| format!("cannot open QEMU's UART at {pty}: {e}"))?;
        let description = format!("udp:{local} -> {remote} <-> {pty}");
        let stop = Arc::new(AtomicBool::new(false));
        let counters = Arc::new(BridgeCounters::default());
        let error = Arc::new(std::sync::Mutex::new(None));
        let (stop2, counters2, error2) = (stop.clone(), counters.clone(), error.clone());
        let thread = std::thread::Builder::new()
            .name(format!("bridge {local}"))
            .spawn(move || {
                if let Err(e) = run(socket, uart, &stop2, &counters2) {
                    *error2.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                }
            })
            .map_err(|e| format!("cannot start the bridge thread: {e}"))?;
        Ok(Self {
            description,
            stop,
            counters,
            error,
            thread: Some(thread),
        })
    }

    /// `udp:LOCAL -> REMOTE <-> PTY`.
    pub fn describe(&self) -> &str {
        &self.description
    }

    /// The bridge's counters.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// Why the bridge stopped by itself (a socket or terminal error), if it did.
    pub fn error(&self) -> Option<String> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl Drop for ClientBridge {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(
    mut socket: ClientSocket,
    mut uart: Box<dyn Transport + Send>,
    stop: &AtomicBool,
    counters: &BridgeCounters,
) -> Result<(), String> {
    let mut buf = [0u8; MAX_CHUNK];
    let mut frames = FrameCutter::default();
    let mut datagram = Vec::with_capacity(MAX_CHUNK);
    let e = |e: cbfly_link::transport::TransportError| e.to_string();
    while !stop.load(Ordering::Relaxed) {
        let mut busy = false;
        while let Some((n, from)) = socket.recv(&mut buf).map_err(e)? {
            busy = true;
            if holds_valid_frame(&buf[..n]) {
                socket.admit(from);
            }
            uart.send(&buf[..n]).map_err(e)?;
            counters.datagrams_in.fetch_add(1, Ordering::Relaxed);
        }
        loop {
            let n = uart.recv(&mut buf).map_err(e)?;
            if n == 0 {
                break;
            }
            busy = true;
            frames.push(&buf[..n]);
            while let Some(frame) = frames.next_frame() {
                if datagram.len() + frame.len() > MAX_CHUNK {
                    socket.broadcast(&datagram).map_err(e)?;
                    counters.datagrams_out.fetch_add(1, Ordering::Relaxed);
                    datagram.clear();
                }
                datagram.extend_from_slice(frame);
            }
            counters
                .bytes_skipped
                .store(frames.skipped, Ordering::Relaxed);
        }
        if !datagram.is_empty() {
            socket.broadcast(&datagram).map_err(e)?;
            counters.datagrams_out.fetch_add(1, Ordering::Relaxed);
            datagram.clear();
        }
        if !busy {
            uart.wait_readable(IDLE_WAIT).map_err(e)?;
        }
    }
    Ok(())
}

/// Whether `bytes` hold at least one MAVLink frame with a valid checksum.
fn holds_valid_frame(bytes: &[u8]) -> bool {
    let mut parser = FrameParser::new();
    let mut any = false;
    parser.push(bytes, |_| any = true);
    parser.end_of_datagram(|_| any = true);
    any
}

/// MAVLink 1 and 2 start bytes.
const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// MAVLink 2's "signed" incompatibility flag and the signature's length.
const INCOMPAT_SIGNED: u8 = 0x01;
const SIGNATURE_LEN: usize = 13;

/// Cuts a byte stream into whole MAVLink frames by their length fields (the firmware's frames
/// are well formed; its checksums are the clients' to check).
#[derive(Debug, Default)]
struct FrameCutter {
    buf: Vec<u8>,
    /// Where the frame returned last ended (dropped on the next call).
    taken: usize,
    /// Bytes that started no frame.
    skipped: u64,
}

impl FrameCutter {
    fn push(&mut self, bytes: &[u8]) {
        self.buf.drain(..self.taken);
        self.taken = 0;
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole frame, if one has arrived.
    fn next_frame(&mut self) -> Option<&[u8]> {
        self.buf.drain(..self.taken);
        self.taken = 0;
        let start = self
            .buf
            .iter()
            .position(|&b| b == STX_V1 || b == STX_V2)
            .unwrap_or(self.buf.len());
        self.skipped += start as u64;
        self.buf.drain(..start);
        let len = frame_len(&self.buf)?;
        if self.buf.len() < len {
            return None;
        }
        self.taken = len;
        Some(&self.buf[..len])
    }
}

/// The length of the frame that starts `bytes` (with its STX), once its header has arrived.
fn frame_len(bytes: &[u8]) -> Option<usize> {
    match *bytes.first()? {
        STX_V1 => Some(6 + usize::from(*bytes.get(1)?) + 2),
        STX_V2 => {
            let payload = usize::from(*bytes.get(1)?);
            let signed = *bytes.get(2)? & INCOMPAT_SIGNED != 0;
            Some(10 + payload + 2 + if signed { SIGNATURE_LEN } else { 0 })
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stream_is_cut_into_whole_frames_signed_or_not_across_reads() {
        // An unsigned MAVLink 2 frame with a 3-byte payload (10 + 3 + 2 bytes), a signed one
        // with a 1-byte payload (10 + 1 + 2 + 13), and a MAVLink 1 frame with a 2-byte payload
        // (6 + 2 + 2).
        let mut v2 = vec![STX_V2, 3, 0];
        v2.resize(15, 7);
        let mut signed = vec![STX_V2, 1, INCOMPAT_SIGNED];
        signed.resize(26, 8);
        let mut v1 = vec![STX_V1, 2];
        v1.resize(10, 9);
        let stream = [vec![0x00, 0x11], v2.clone(), signed.clone(), v1.clone()].concat();
        let mut cut = FrameCutter::default();
        let mut got = Vec::new();
        // Two bytes at a time: every frame arrives split.
        for chunk in stream.chunks(2) {
            cut.push(chunk);
            while let Some(f) = cut.next_frame() {
                got.push(f.to_vec());
            }
        }
        assert_eq!(got, vec![v2, signed, v1]);
        assert_eq!(cut.skipped, 2);
    }

    #[test]
    fn only_a_datagram_with_a_valid_frame_makes_its_sender_a_peer() {
        use cbfly_link::messages::Heartbeat;
        use cbfly_link::{encode, Header, MAX_FRAME_LEN};
        let mut frame = [0u8; MAX_FRAME_LEN];
        let header = Header {
            system_id: 245,
            component_id: 190,
            sequence: 0,
        };
        let n = encode(header, &Heartbeat::default(), &mut frame);
        assert!(holds_valid_frame(&frame[..n]));
        // Garbage, and the same frame with its checksum broken.
        assert!(!holds_valid_frame(&[0x55; 40]));
        frame[n - 1] ^= 0xFF;
        assert!(!holds_valid_frame(&frame[..n]));
    }
}
