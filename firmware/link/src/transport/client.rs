//! A client link (feature `std`): one UDP socket serving many MAVLink clients, as PX4 SITL's
//! `mavlink` instances do (docs/interop.md §1). It binds a local port (14580 for the offboard
//! API link, 18570 for the ground station) and starts with one remote: the port a client
//! listens on (127.0.0.1:14540 for MAVSDK, 14550 for QGroundControl), where streams go before
//! anyone has spoken. An address becomes a peer once a datagram from it held a valid frame
//! ([`ClientSocket::admit`]; until then it is only the provisional sender of that datagram), so
//! a flood of garbage from many ports cannot push the real clients out of the table; streams
//! go to the default remote and to every peer, replies only to the peer that asked. A peer silent for
//! [`PEER_TIMEOUT`] is forgotten; a client that went away is not an error (ICMP "port
//! unreachable" is swallowed) and sends never block (a full buffer drops the datagram,
//! counted).

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::os::unix::io::AsRawFd;
use std::time::{Duration, Instant};

use super::poll::{self, Ready};
use super::{TransportError, MAX_CHUNK};

/// Most clients served at once on one link.
pub const MAX_PEERS: usize = 8;
/// A peer that sent nothing for this long is forgotten.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// Which client a datagram came from: an index into the link's peer table, or
/// [`PROVISIONAL`] for an address not (yet) in it; valid until the next [`ClientSocket::recv`].
pub type PeerId = usize;

/// The [`PeerId`] of the last datagram's sender while it is not a peer.
pub const PROVISIONAL: PeerId = usize::MAX;

#[derive(Debug, Clone, Copy)]
struct Peer {
    addr: SocketAddr,
    last_heard: Instant,
}

/// One client link's socket and its peers.
#[derive(Debug)]
pub struct ClientSocket {
    socket: UdpSocket,
    default_remote: SocketAddr,
    peers: heapless::Vec<Peer, MAX_PEERS>,
    /// The sender of the last datagram when it is not a peer.
    provisional: Option<SocketAddr>,
    dropped_sends: u64,
    description: String,
}

fn transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionReset | ErrorKind::WouldBlock
    )
}

impl ClientSocket {
    /// Binds `local` and sends streams to `default_remote` until clients speak.
    pub fn bind(local: SocketAddr, default_remote: SocketAddr) -> Result<Self, TransportError> {
        let socket = UdpSocket::bind(local).map_err(|e| {
            TransportError::Config(format!("cannot bind the client link udp:{local}: {e}"))
        })?;
        socket.set_nonblocking(true)?;
        let bound = socket.local_addr()?;
        Ok(Self {
            socket,
            default_remote,
            peers: heapless::Vec::new(),
            provisional: None,
            dropped_sends: 0,
            description: format!("udp:{bound} -> {default_remote}"),
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// `udp:LOCAL -> REMOTE`.
    pub fn describe(&self) -> &str {
        &self.description
    }

    /// Peers now known.
    pub fn peer_count(&self) -> usize {
        self.peers.len()
    }

    /// Datagrams dropped on send (full buffer).
    pub fn dropped_sends(&self) -> u64 {
        self.dropped_sends
    }

    /// Reads one datagram if there is one: its length and the peer it came from
    /// ([`PROVISIONAL`] for an address that is not a peer: [`Self::admit`] makes it one).
    pub fn recv(
        &mut self,
        buf: &mut [u8; MAX_CHUNK],
    ) -> Result<Option<(usize, PeerId)>, TransportError> {
        loop {
            match self.socket.recv_from(buf) {
                Ok((n, from)) => {
                    let now = Instant::now();
                    self.peers
                        .retain(|p| now.duration_since(p.last_heard) < PEER_TIMEOUT);
                    let id = match self.peers.iter().position(|p| p.addr == from) {
                        Some(i) => {
                            self.peers[i].last_heard = now;
                            self.provisional = None;
                            i
                        }
                        None => {
                            self.provisional = Some(from);
                            PROVISIONAL
                        }
                    };
                    return Ok(Some((n, id)));
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(None),
                // An ICMP error from an earlier send to a client that left: not data.
                Err(e) if transient(&e) => continue,
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Makes the sender of the last datagram (`id` from [`Self::recv`]) a peer, if it is not
    /// one (the oldest-heard one makes room when the table is full); returns its id.
    pub fn admit(&mut self, id: PeerId) -> PeerId {
        let Some(addr) = self.provisional.filter(|_| id == PROVISIONAL) else {
            return id;
        };
        self.provisional = None;
        if self.peers.is_full() {
            let oldest = (0..self.peers.len())
                .min_by_key(|&i| self.peers[i].last_heard)
                .unwrap_or(0);
            self.peers.swap_remove(oldest);
        }
        let _ = self.peers.push(Peer {
            addr,
            last_heard: Instant::now(),
        });
        self.peers.len() - 1
    }

    fn send_one(&mut self, to: SocketAddr, bytes: &[u8]) -> Result<(), TransportError> {
        match self.socket.send_to(bytes, to) {
            Ok(_) => Ok(()),
            Err(e) if transient(&e) => {
                if e.kind() == ErrorKind::WouldBlock {
                    self.dropped_sends += 1;
                }
                Ok(())
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Sends `bytes` (≤ [`MAX_CHUNK`], whole frames) to the peer `to`.
    pub fn send_to(&mut self, to: PeerId, bytes: &[u8]) -> Result<(), TransportError> {
        if to == PROVISIONAL {
            return match self.provisional {
                Some(addr) => self.send_one(addr, bytes),
                None => Ok(()),
            };
        }
        match self.peers.get(to) {
            Some(p) => {
                let addr = p.addr;
                self.send_one(addr, bytes)
            }
            None => Ok(()),
        }
    }

    /// Sends `bytes` to the default remote and to every peer, each once.
    pub fn broadcast(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let remote = self.default_remote;
        self.send_one(remote, bytes)?;
        for i in 0..self.peers.len() {
            let addr = self.peers[i].addr;
            if addr != remote {
                self.send_one(addr, bytes)?;
            }
        }
        Ok(())
    }

    /// Waits up to `timeout` for a datagram.
    pub fn wait_readable(&self, timeout: Duration) -> Result<bool, TransportError> {
        Ok(poll::readable(self.socket.as_raw_fd(), timeout)? == Ready::Yes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loopback(port: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], port))
    }

    #[test]
    fn streams_reach_the_default_remote_and_every_peer_replies_only_the_asker() {
        let listener = UdpSocket::bind(loopback(0)).unwrap();
        let mut link = ClientSocket::bind(loopback(0), listener.local_addr().unwrap()).unwrap();
        let a = UdpSocket::bind(loopback(0)).unwrap();
        let b = UdpSocket::bind(loopback(0)).unwrap();
        for s in [&listener, &a, &b] {
            s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        }
        let to = link.local_addr().unwrap();
        a.send_to(b"from a", to).unwrap();
        b.send_to(b"from b", to).unwrap();
        let mut buf = [0u8; MAX_CHUNK];
        let mut ids = Vec::new();
        while ids.len() < 2 {
            link.wait_readable(Duration::from_secs(2)).unwrap();
            while let Some((_, id)) = link.recv(&mut buf).unwrap() {
                ids.push(link.admit(id));
            }
        }
        assert_eq!(link.peer_count(), 2);
        link.broadcast(b"stream").unwrap();
        let mut got = [0u8; 16];
        for s in [&listener, &a, &b] {
            let n = s.recv(&mut got).unwrap();
            assert_eq!(&got[..n], b"stream");
        }
        // The reply to the first peer goes to it alone: b's next datagram is the next stream.
        link.send_to(ids[0], b"reply").unwrap();
        link.broadcast(b"again").unwrap();
        let n = a.recv(&mut got).unwrap();
        assert_eq!(&got[..n], b"reply");
        let n = b.recv(&mut got).unwrap();
        assert_eq!(&got[..n], b"again");
    }

    #[test]
    fn senders_that_are_not_admitted_never_push_a_peer_out() {
        let listener = UdpSocket::bind(loopback(0)).unwrap();
        let mut link = ClientSocket::bind(loopback(0), listener.local_addr().unwrap()).unwrap();
        let to = link.local_addr().unwrap();
        let client = UdpSocket::bind(loopback(0)).unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        client.send_to(b"a frame", to).unwrap();
        let mut buf = [0u8; MAX_CHUNK];
        link.wait_readable(Duration::from_secs(2)).unwrap();
        let (_, id) = link.recv(&mut buf).unwrap().expect("a datagram");
        assert_eq!(id, PROVISIONAL);
        let id = link.admit(id);
        assert_eq!((id, link.peer_count()), (0, 1));
        // Twice as many strangers as there are places, none admitted.
        let strangers: Vec<UdpSocket> = (0..2 * MAX_PEERS)
            .map(|_| UdpSocket::bind(loopback(0)).unwrap())
            .collect();
        for s in &strangers {
            s.send_to(b"garbage", to).unwrap();
        }
        let mut seen = 0;
        while seen < strangers.len() {
            link.wait_readable(Duration::from_secs(2)).unwrap();
            while let Some((_, id)) = link.recv(&mut buf).unwrap() {
                assert_eq!(id, PROVISIONAL);
                seen += 1;
            }
        }
        assert_eq!(link.peer_count(), 1);
        link.broadcast(b"stream").unwrap();
        let mut got = [0u8; 16];
        let n = client.recv(&mut got).unwrap();
        assert_eq!(&got[..n], b"stream");
    }

    #[test]
    fn a_client_that_went_away_is_no_error() {
        let gone = UdpSocket::bind(loopback(0)).unwrap();
        let gone_addr = gone.local_addr().unwrap();
        let mut link = ClientSocket::bind(loopback(0), gone_addr).unwrap();
        gone.send_to(b"hi", link.local_addr().unwrap()).unwrap();
        drop(gone);
        let mut buf = [0u8; MAX_CHUNK];
        link.wait_readable(Duration::from_secs(2)).unwrap();
        assert!(link.recv(&mut buf).unwrap().is_some());
        // Sending to the closed port provokes ICMP errors; neither send nor recv fails.
        for _ in 0..5 {
            link.broadcast(b"stream").unwrap();
            assert!(link.recv(&mut buf).unwrap().is_none());
        }
    }
}
