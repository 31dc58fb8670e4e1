//! UDP transport (`udp:HOST:PORT`), laid out like PX4's simulator link: the simulator BINDS the
//! spec's address (it owns port 4560) and learns its peer from the first datagram it receives;
//! until it knows a peer, `send` drops the bytes. A datagram from another address is dropped
//! and counted ([`UdpTransport::foreign_datagrams`]) while the peer is heard from, and makes
//! that address the peer once the peer has been silent for [`PEER_SILENCE`] (a restarted
//! firmware gets a new ephemeral port): so a flood from a stranger can neither take the
//! simulator's traffic nor reach its parser while the firmware talks. The firmware binds an
//! ephemeral port (`127.0.0.1:0` for a loopback simulator, the unspecified address otherwise) and
//! `connect`s to the spec's address, so it only hears from the simulator. The socket is
//! non-blocking; `wait_readable` polls it (`ppoll(2)` without a timeout) for the adaptive spin of
//! [`super::spin`], then blocks in `ppoll(2)`. A missing peer is not an error: the ICMP
//! "port unreachable" that Linux reports as ECONNREFUSED on a connected socket is swallowed, and
//! a full send buffer (EWOULDBLOCK, not seen on loopback in practice) drops the datagram and
//! counts it ([`UdpTransport::dropped_sends`]). UDP can lose datagrams under overload; the MAVLink
//! parser downstream tolerates a lost frame, but on loopback with a reader that keeps up nothing
//! is lost or reordered (the conformance suite checks 5,000 chunks).

use std::io::{self, ErrorKind};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::os::unix::io::AsRawFd;
use std::time::{Duration, Instant};

use super::poll::{self, Ready};
use super::spin::Spin;
use super::{Transport, TransportError, MAX_CHUNK};

/// How long the simulator's peer must be silent before another address may replace it. The
/// firmware answers every lockstep step and sends a HEARTBEAT every second otherwise.
pub const PEER_SILENCE: Duration = Duration::from_secs(2);

/// Which end this socket is.
#[derive(Debug)]
enum Mode {
    /// Bound to the well-known address; the peer and when it was last heard.
    Simulator { peer: Option<(SocketAddr, Instant)> },
    /// Ephemeral port, connected to the simulator.
    Firmware,
}

/// A UDP link to one peer. See the module docs for who binds what.
#[derive(Debug)]
pub struct UdpTransport {
    socket: UdpSocket,
    mode: Mode,
    description: String,
    dropped_sends: u64,
    foreign: u64,
    peer_silence: Duration,
    spin: Spin,
}

/// Errors that mean "the peer is not there (yet)" rather than a broken socket.
fn peer_missing(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionReset
    )
}

impl UdpTransport {
    /// Binds the simulator's end at `addr` (port 0 picks a free port) and returns it with the
    /// address actually bound. The peer is learned from the first datagram received.
    pub fn bind_sim(addr: SocketAddr) -> Result<(Self, SocketAddr), TransportError> {
        let socket = UdpSocket::bind(addr).map_err(|e| {
            TransportError::Config(format!("udp: cannot bind the simulator port {addr}: {e}"))
        })?;
        socket.set_nonblocking(true)?;
        let bound = socket.local_addr()?;
        Ok((
            UdpTransport {
                socket,
                mode: Mode::Simulator { peer: None },
                description: format!("udp {bound} (simulator)"),
                dropped_sends: 0,
                foreign: 0,
                peer_silence: PEER_SILENCE,
                spin: Spin::new(),
            },
            bound,
        ))
    }

    /// Opens the firmware's end: binds an ephemeral port and sends to the simulator at `sim`.
    pub fn connect_fw(sim: SocketAddr) -> Result<Self, TransportError> {
        let local_ip = match (sim.ip(), sim.ip().is_loopback()) {
            (IpAddr::V4(_), true) => IpAddr::V4(Ipv4Addr::LOCALHOST),
            (IpAddr::V4(_), false) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            (IpAddr::V6(_), true) => IpAddr::V6(Ipv6Addr::LOCALHOST),
            (IpAddr::V6(_), false) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
        };
        let socket = UdpSocket::bind(SocketAddr::new(local_ip, 0))?;
        socket.connect(sim).map_err(|e| {
            TransportError::Config(format!("udp: cannot address the simulator at {sim}: {e}"))
        })?;
        socket.set_nonblocking(true)?;
        let local = socket.local_addr()?;
        Ok(UdpTransport {
            socket,
            mode: Mode::Firmware,
            description: format!("udp {sim} (firmware, from {local})"),
            dropped_sends: 0,
            foreign: 0,
            peer_silence: PEER_SILENCE,
            spin: Spin::new(),
        })
    }

    /// The local address of the socket.
    pub fn local_addr(&self) -> Result<SocketAddr, TransportError> {
        Ok(self.socket.local_addr()?)
    }

    /// The simulator's current peer (None before the first datagram); for the firmware, the
    /// simulator's address.
    pub fn peer(&self) -> Option<SocketAddr> {
        match self.mode {
            Mode::Simulator { peer } => peer.map(|(a, _)| a),
            Mode::Firmware => self.socket.peer_addr().ok(),
        }
    }

    /// How long the peer must be silent before another address replaces it (the
    /// simulator's end; [`PEER_SILENCE`] unless set).
    pub fn set_peer_silence(&mut self, silence: Duration) {
        self.peer_silence = silence;
    }

    /// How many datagrams `send` dropped because the socket's send buffer was full.
    pub fn dropped_sends(&self) -> u64 {
        self.dropped_sends
    }

    fn send_one(&mut self, chunk: &[u8]) -> Result<(), TransportError> {
        loop {
            let sent = match self.mode {
                Mode::Simulator { peer: None } => return Ok(()),
                Mode::Simulator {
                    peer: Some((peer, _)),
                } => self.socket.send_to(chunk, peer),
                Mode::Firmware => self.socket.send(chunk),
            };
            return match sent {
                Ok(_) => Ok(()),
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) if peer_missing(&e) => Ok(()),
                Err(e) if e.kind() == ErrorKind::WouldBlock => {
                    self.dropped_sends += 1;
                    Ok(())
                }
                Err(e) => Err(TransportError::Io(e)),
            };
        }
    }
}

impl Transport for UdpTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        for chunk in bytes.chunks(MAX_CHUNK) {
            self.send_one(chunk)?;
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        loop {
            let got = match &mut self.mode {
                Mode::Simulator { peer } => match self.socket.recv_from(buf) {
                    Ok((n, from)) => {
                        let now = Instant::now();
                        match peer {
                            Some((p, heard)) if *p != from => {
                                if now.duration_since(*heard) < self.peer_silence {
                                    // A stranger while the peer talks: dropped, counted.
                                    self.foreign += 1;
                                    continue;
                                }
                                *peer = Some((from, now));
                            }
                            _ => *peer = Some((from, now)),
                        }
                        Ok(n)
                    }
                    Err(e) => Err(e),
                },
                Mode::Firmware => self.socket.recv(buf),
            };
            match got {
                // An empty datagram carries nothing; look for the next one.
                Ok(0) => continue,
                Ok(n) => return Ok(n),
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(0),
                // A pending ICMP error is consumed by this call; the next one reads on.
                Err(e) if e.kind() == ErrorKind::Interrupted || peer_missing(&e) => continue,
                Err(e) => return Err(TransportError::Io(e)),
            }
        }
    }

    fn foreign_datagrams(&self) -> u64 {
        self.foreign
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let start = Instant::now();
        let Self { socket, spin, .. } = self;
        // Some(readable), or None after clearing a pending ICMP error (peer not there).
        let check = |left: Duration| -> Result<Option<bool>, TransportError> {
            match poll::readable(socket.as_raw_fd(), left)? {
                Ready::Yes | Ready::Hangup => Ok(Some(true)),
                Ready::TimedOut => Ok(Some(false)),
                Ready::Error => match socket.take_error()? {
                    Some(e) if !peer_missing(&e) => Err(TransportError::Io(e)),
                    _ => Ok(None),
                },
            }
        };
        // `ppoll` without a timeout while spinning (see super::spin), then blocking.
        if spin.until(start, timeout, || {
            Ok::<_, TransportError>(check(Duration::ZERO)? == Some(true))
        })? {
            return Ok(true);
        }
        loop {
            match check(timeout.saturating_sub(start.elapsed()))? {
                Some(readable) => return Ok(readable),
                None if start.elapsed() >= timeout => return Ok(false),
                None => {}
            }
        }
    }

    fn describe(&self) -> &str {
        &self.description
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loopback0() -> SocketAddr {
        "127.0.0.1:0".parse().unwrap()
    }

    fn recv_within(t: &mut UdpTransport, buf: &mut [u8]) -> usize {
        for _ in 0..100 {
            if t.wait_readable(Duration::from_millis(50)).unwrap() {
                let n = t.recv(buf).unwrap();
                if n > 0 {
                    return n;
                }
            }
        }
        panic!("nothing arrived on {}", t.describe());
    }

    #[test]
    fn sim_drops_until_it_knows_a_peer_then_relearns_a_restarted_one() {
        let (mut sim, addr) = UdpTransport::bind_sim(loopback0()).unwrap();
        assert_ne!(addr.port(), 0);
        assert_eq!(sim.peer(), None);
        sim.send(b"nobody hears this").unwrap();

        let mut fw1 = UdpTransport::connect_fw(addr).unwrap();
        let mut buf = [0u8; MAX_CHUNK];
        assert_eq!(
            fw1.recv(&mut buf).unwrap(),
            0,
            "the sim sent before it knew a peer"
        );
        fw1.send(b"one").unwrap();
        let n = recv_within(&mut sim, &mut buf);
        assert_eq!(&buf[..n], b"one");
        assert_eq!(sim.peer(), Some(fw1.local_addr().unwrap()));

        // A second sender while the first talks is a stranger: dropped and counted.
        let mut fw2 = UdpTransport::connect_fw(addr).unwrap();
        fw2.send(b"stranger").unwrap();
        std::thread::sleep(Duration::from_millis(50));
        assert_eq!(sim.recv(&mut buf).unwrap(), 0);
        assert_eq!(sim.foreign_datagrams(), 1);
        assert_eq!(sim.peer(), Some(fw1.local_addr().unwrap()));
        // Once the first has been silent long enough, the second is the restarted peer.
        sim.set_peer_silence(Duration::from_millis(100));
        std::thread::sleep(Duration::from_millis(150));
        fw2.send(b"two").unwrap();
        let n = recv_within(&mut sim, &mut buf);
        assert_eq!(&buf[..n], b"two");
        assert_eq!(sim.peer(), Some(fw2.local_addr().unwrap()));
        sim.send(b"to two").unwrap();
        let n = recv_within(&mut fw2, &mut buf);
        assert_eq!(&buf[..n], b"to two");
        assert_eq!(
            fw1.recv(&mut buf).unwrap(),
            0,
            "the old peer still got traffic"
        );
    }

    #[test]
    fn firmware_ignores_a_missing_simulator() {
        // Bind and drop a socket to get a port nobody listens on.
        let addr = UdpSocket::bind(loopback0()).unwrap().local_addr().unwrap();
        let mut fw = UdpTransport::connect_fw(addr).unwrap();
        let mut buf = [0u8; MAX_CHUNK];
        for _ in 0..20 {
            fw.send(b"anyone?").unwrap();
            assert_eq!(fw.recv(&mut buf).unwrap(), 0);
            assert!(!fw.wait_readable(Duration::from_millis(1)).unwrap());
        }
        assert!(fw.describe().starts_with("udp 127.0.0.1:"));
        assert_eq!(fw.peer(), Some(addr));
    }

    #[test]
    fn a_long_send_is_split_into_max_chunk_datagrams() {
        let (mut sim, addr) = UdpTransport::bind_sim(loopback0()).unwrap();
        let mut fw = UdpTransport::connect_fw(addr).unwrap();
        let data: Vec<u8> = (0..MAX_CHUNK * 2 + 10).map(|i| (i * 7) as u8).collect();
        fw.send(&data).unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; MAX_CHUNK];
        while got.len() < data.len() {
            let n = recv_within(&mut sim, &mut buf);
            assert!(n <= MAX_CHUNK);
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got, data);
    }
}
