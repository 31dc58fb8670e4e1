//! Byte transports between the simulator and the firmware (feature `std`).
//!
//! A [`Transport`] carries opaque bytes — whole MAVLink frames, which it never parses — to one
//! peer. The receiver feeds what arrives to the streaming frame parser, so a transport must keep
//! ORDER and INTEGRITY but need not keep message boundaries. Three implementations:
//! [`udp::UdpTransport`] (PX4-style: the simulator binds the port and learns its peer from the
//! first datagram), [`shm::ShmTransport`] (iceoryx2 zero-copy publish–subscribe plus an event per
//! direction, so the receiver can block instead of spinning) and [`serial::SerialTransport`] (a
//! tty, e.g. a socat PTY pair in tests, or a real UART). A spec string
//! (`udp:HOST:PORT`, `iceoryx2:NAME`, `serial:PATH[:BAUD]`) is parsed into a [`TransportSpec`]
//! and [`open`] boxes the chosen transport once at start-up; the per-tick calls
//! (`send`, `recv`, `wait_readable`) do not touch the heap in steady state (the conformance suite
//! counts allocations to check it). Decision: all transports are Unix-only (they wait with
//! `poll(2)`/`ppoll(2)` through `nix`, which is safe code), which is what the host build targets.
//! Every `wait_readable` first polls its link without sleeping, for up to [`SPIN`] (a lockstep
//! peer answers within microseconds, sooner than the OS wakes a sleeping thread), then blocks;
//! the spin adapts to whether the peer answers within it ([`spin`]).

use core::fmt;
use core::str::FromStr;
use std::net::{SocketAddr, ToSocketAddrs};

#[cfg(not(unix))]
compile_error!("cbfly-link's transports (feature `std`) need a Unix host (poll(2), ttys)");

pub mod client;
mod poll;
pub mod serial;
pub mod shm;
pub mod spin;
pub mod udp;

pub use client::ClientSocket;
pub use serial::SerialTransport;
pub use shm::ShmTransport;
pub use spin::SPIN;
pub use udp::UdpTransport;

/// A bidirectional byte link to one peer.
pub trait Transport {
    /// Sends `bytes` (one or more whole frames, at most MAX_CHUNK bytes) to the peer. Never blocks
    /// for long. A peer that is not there (yet) is not an error for datagram/shm transports: the bytes are dropped (Ok).
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError>;
    /// Copies bytes that have arrived into `buf` without blocking; Ok(0) when nothing is waiting.
    /// `buf.len() >= MAX_CHUNK` is guaranteed by callers.
    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError>;
    /// Waits until bytes may be available or `timeout` elapses; Ok(true) when something is readable.
    /// Must not busy-spin for the whole timeout: it may spin briefly (≤ ~200 µs, and not at all
    /// where that cannot pay) and then must block in the OS.
    /// The transports here spin adaptively for up to [`SPIN`] ([`spin::Spin`]), then block.
    fn wait_readable(&mut self, timeout: core::time::Duration) -> Result<bool, TransportError>;
    /// A short description for logs, e.g. "udp 127.0.0.1:4560".
    fn describe(&self) -> &str;
    /// Datagrams dropped because they came from someone other than the peer (the simulator's
    /// UDP end; 0 for transports that cannot receive from strangers).
    fn foreign_datagrams(&self) -> u64 {
        0
    }
}

/// The largest chunk one [`Transport::send`] carries (and so the size of a shm sample's payload
/// and the receive buffer callers must pass to [`Transport::recv`]). Every transport splits a
/// longer `send` into pieces of this size rather than failing.
pub const MAX_CHUNK: usize = 2048;

/// The baud rate a `serial:PATH` spec without `:BAUD` gets.
pub const DEFAULT_BAUD: u32 = 921_600;

/// What went wrong in a transport.
#[derive(Debug)]
pub enum TransportError {
    /// An operating-system I/O error (socket, tty, poll).
    Io(std::io::Error),
    /// An iceoryx2 error, stringified with what was being done.
    Ipc(String),
    /// A bad transport spec or configuration (the message names what is wrong).
    Config(String),
}

impl fmt::Display for TransportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportError::Io(e) => write!(f, "transport I/O error: {e}"),
            TransportError::Ipc(s) => write!(f, "iceoryx2 error: {s}"),
            TransportError::Config(s) => write!(f, "transport configuration error: {s}"),
        }
    }
}

impl std::error::Error for TransportError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            TransportError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<std::io::Error> for TransportError {
    fn from(e: std::io::Error) -> Self {
        TransportError::Io(e)
    }
}

/// Parses `udp:HOST:PORT`, `iceoryx2:NAME`, `serial:PATH[:BAUD]` (default baud 921600).
///
/// `HOST` may be an IPv4 address, a bracketed IPv6 address (`udp:[::1]:4560`) or a host name,
/// which is resolved when the spec is parsed (the first address wins), so [`fmt::Display`] prints
/// the resolved address. `NAME` is 1..=64 characters from `[A-Za-z0-9_.-]`; it becomes the
/// iceoryx2 services `cbfly/NAME/to_fw` and `cbfly/NAME/to_sim`. `PATH` must not contain `:`
/// (the text after the last `:` is the baud rate). Display always writes the baud, and parsing
/// what Display wrote gives the same spec back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransportSpec {
    /// UDP to/from this address (the simulator binds it, the firmware sends to it).
    Udp(SocketAddr),
    /// iceoryx2 shared memory under this name.
    Iceoryx2(String),
    /// A serial port (tty) at this path and baud rate.
    Serial {
        /// The tty, e.g. `/dev/ttyUSB0` or a socat PTY link.
        path: String,
        /// The line rate in bit/s.
        baud: u32,
    },
}

const SPEC_FORMS: &str = "expected udp:HOST:PORT, iceoryx2:NAME or serial:PATH[:BAUD]";

/// The longest accepted iceoryx2 `NAME` (service names stay well inside iceoryx2's limits).
const MAX_SHM_NAME: usize = 64;

fn config_err(msg: String) -> TransportError {
    TransportError::Config(msg)
}

impl FromStr for TransportSpec {
    type Err = TransportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let Some((scheme, rest)) = s.split_once(':') else {
            return Err(config_err(format!(
                "transport spec '{s}' has no 'KIND:' prefix; {SPEC_FORMS}"
            )));
        };
        match scheme {
            "udp" => parse_udp(s, rest),
            "iceoryx2" => parse_shm(s, rest),
            "serial" => parse_serial(s, rest),
            other => Err(config_err(format!(
                "unknown transport kind '{other}' in '{s}'; {SPEC_FORMS}"
            ))),
        }
    }
}

fn parse_udp(s: &str, rest: &str) -> Result<TransportSpec, TransportError> {
    if let Ok(addr) = rest.parse::<SocketAddr>() {
        return Ok(TransportSpec::Udp(addr));
    }
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err(config_err(format!(
            "udp spec '{s}' has no port: write udp:HOST:PORT, e.g. udp:127.0.0.1:4560"
        )));
    };
    if host.is_empty() {
        return Err(config_err(format!(
            "udp spec '{s}' has an empty host: write udp:HOST:PORT, e.g. udp:127.0.0.1:4560"
        )));
    }
    let port: u16 = port.parse().map_err(|_| {
        config_err(format!(
            "udp spec '{s}': port '{port}' is not a number in 0..=65535"
        ))
    })?;
    let mut addrs = (host, port).to_socket_addrs().map_err(|e| {
        config_err(format!(
            "udp spec '{s}': host '{host}' is not an address and could not be resolved ({e})"
        ))
    })?;
    addrs.next().map(TransportSpec::Udp).ok_or_else(|| {
        config_err(format!(
            "udp spec '{s}': host '{host}' resolved to no address"
        ))
    })
}

fn parse_shm(s: &str, name: &str) -> Result<TransportSpec, TransportError> {
    if name.is_empty() {
        return Err(config_err(format!(
            "iceoryx2 spec '{s}' has an empty NAME: write iceoryx2:NAME, e.g. iceoryx2:cbfly"
        )));
    }
    if name.len() > MAX_SHM_NAME {
        return Err(config_err(format!(
            "iceoryx2 spec '{s}': NAME is {} characters, at most {MAX_SHM_NAME} are allowed",
            name.len()
        )));
    }
    if let Some(bad) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')))
    {
        return Err(config_err(format!(
            "iceoryx2 spec '{s}': NAME contains '{bad}'; only letters, digits, '_', '-' and '.' are allowed"
        )));
    }
    Ok(TransportSpec::Iceoryx2(name.to_owned()))
}

fn parse_serial(s: &str, rest: &str) -> Result<TransportSpec, TransportError> {
    let (path, baud) = match rest.rsplit_once(':') {
        None => (rest, DEFAULT_BAUD),
        Some((path, baud)) => {
            let baud: u32 = baud.parse().map_err(|_| {
                config_err(format!(
                    "serial spec '{s}': baud rate '{baud}' is not a positive whole number \
                     (write serial:PATH[:BAUD]; PATH must not contain ':')"
                ))
            })?;
            if baud == 0 {
                return Err(config_err(format!(
                    "serial spec '{s}': baud rate must be positive"
                )));
            }
            (path, baud)
        }
    };
    if path.is_empty() {
        return Err(config_err(format!(
            "serial spec '{s}' has an empty PATH: write serial:PATH[:BAUD], e.g. serial:/dev/ttyUSB0:921600"
        )));
    }
    Ok(TransportSpec::Serial {
        path: path.to_owned(),
        baud,
    })
}

impl fmt::Display for TransportSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            TransportSpec::Udp(addr) => write!(f, "udp:{addr}"),
            TransportSpec::Iceoryx2(name) => write!(f, "iceoryx2:{name}"),
            TransportSpec::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

/// Which end of the simulator ↔ firmware link a transport is opened for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The host simulator (binds the UDP port, like PX4's simulator owns 4560).
    Simulator,
    /// The firmware (sends to the simulator's address).
    Firmware,
}

/// Opens a boxed transport for a spec and a role (boxing happens once at start-up, never per tick).
pub fn open(spec: &TransportSpec, role: Role) -> Result<Box<dyn Transport + Send>, TransportError> {
    Ok(match spec {
        TransportSpec::Udp(addr) => match role {
            Role::Simulator => Box::new(UdpTransport::bind_sim(*addr)?.0),
            Role::Firmware => Box::new(UdpTransport::connect_fw(*addr)?),
        },
        TransportSpec::Iceoryx2(name) => Box::new(ShmTransport::open(name, role)?),
        TransportSpec::Serial { path, baud } => Box::new(SerialTransport::open(path, *baud)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_of(s: &str) -> String {
        match s.parse::<TransportSpec>() {
            Ok(spec) => panic!("'{s}' parsed as {spec:?} but should have been refused"),
            Err(TransportError::Config(msg)) => msg,
            Err(e) => panic!("'{s}' gave a non-config error {e}"),
        }
    }

    fn round_trip(s: &str) -> TransportSpec {
        let spec: TransportSpec = s.parse().unwrap_or_else(|e| panic!("'{s}': {e}"));
        let again: TransportSpec = spec.to_string().parse().unwrap();
        assert_eq!(spec, again, "'{s}' → '{spec}' did not round-trip");
        spec
    }

    #[test]
    fn good_udp_specs() {
        assert_eq!(
            round_trip("udp:127.0.0.1:4560"),
            TransportSpec::Udp("127.0.0.1:4560".parse().unwrap())
        );
        assert_eq!(
            round_trip("udp:127.0.0.1:4560").to_string(),
            "udp:127.0.0.1:4560"
        );
        assert_eq!(
            round_trip("udp:[::1]:14540"),
            TransportSpec::Udp("[::1]:14540".parse().unwrap())
        );
        match round_trip("udp:localhost:4560") {
            TransportSpec::Udp(a) => {
                assert!(a.ip().is_loopback(), "localhost resolved to {a}");
                assert_eq!(a.port(), 4560);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn good_shm_specs() {
        assert_eq!(
            round_trip("iceoryx2:cbfly"),
            TransportSpec::Iceoryx2("cbfly".into())
        );
        assert_eq!(
            round_trip("iceoryx2:sim-1.a_b").to_string(),
            "iceoryx2:sim-1.a_b"
        );
    }

    #[test]
    fn good_serial_specs() {
        assert_eq!(
            round_trip("serial:/dev/ttyUSB0"),
            TransportSpec::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: DEFAULT_BAUD
            }
        );
        assert_eq!(
            round_trip("serial:/dev/ttyACM1:115200"),
            TransportSpec::Serial {
                path: "/dev/ttyACM1".into(),
                baud: 115_200
            }
        );
        assert_eq!(
            round_trip("serial:/dev/ttyUSB0").to_string(),
            "serial:/dev/ttyUSB0:921600"
        );
    }

    #[test]
    fn bad_specs_name_the_problem() {
        let cases: &[(&str, &[&str])] = &[
            ("", &["no 'KIND:' prefix", "udp:HOST:PORT"]),
            ("127.0.0.1:4560", &["unknown transport kind '127.0.0.1'"]),
            (
                "tcp:127.0.0.1:4560",
                &["unknown transport kind 'tcp'", "iceoryx2:NAME"],
            ),
            ("UDP:127.0.0.1:4560", &["unknown transport kind 'UDP'"]),
            ("udp:127.0.0.1", &["no port"]),
            ("udp:127.0.0.1:", &["port ''", "not a number"]),
            ("udp:127.0.0.1:70000", &["port '70000'"]),
            ("udp:127.0.0.1:x", &["port 'x'"]),
            ("udp::4560", &["empty host"]),
            (
                "udp:no-such-host.invalid:4560",
                &["host 'no-such-host.invalid'"],
            ),
            ("iceoryx2:", &["empty NAME"]),
            ("iceoryx2:a/b", &["NAME contains '/'"]),
            ("iceoryx2:a b", &["NAME contains ' '"]),
            ("iceoryx2:a:b", &["NAME contains ':'"]),
            ("serial:", &["empty PATH"]),
            ("serial::115200", &["empty PATH"]),
            ("serial:/dev/ttyUSB0:fast", &["baud rate 'fast'"]),
            ("serial:/dev/ttyUSB0:", &["baud rate ''"]),
            ("serial:/dev/ttyUSB0:-5", &["baud rate '-5'"]),
            ("serial:/dev/ttyUSB0:0", &["baud rate must be positive"]),
        ];
        for (input, needles) in cases {
            let msg = err_of(input);
            for needle in *needles {
                assert!(
                    msg.contains(needle),
                    "error for '{input}' is '{msg}', which does not mention '{needle}'"
                );
            }
        }
        let long = format!("iceoryx2:{}", "a".repeat(MAX_SHM_NAME + 1));
        assert!(err_of(&long).contains("at most 64"));
        assert_eq!(
            round_trip(&format!("iceoryx2:{}", "a".repeat(MAX_SHM_NAME))),
            TransportSpec::Iceoryx2("a".repeat(MAX_SHM_NAME))
        );
    }

    #[test]
    fn errors_display_their_kind() {
        let e = "tcp:x".parse::<TransportSpec>().unwrap_err();
        assert!(e
            .to_string()
            .starts_with("transport configuration error: unknown transport kind"));
        let io = TransportError::from(std::io::Error::from(std::io::ErrorKind::TimedOut));
        assert!(io.to_string().starts_with("transport I/O error"));
        assert!(std::error::Error::source(&io).is_some());
        assert!(TransportError::Ipc("x".into())
            .to_string()
            .contains("iceoryx2"));
    }
}
