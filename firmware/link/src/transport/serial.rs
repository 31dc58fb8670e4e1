//! Serial transport (`serial:PATH[:BAUD]`): a raw byte stream over a tty — a USB/UART adapter or,
//! in tests, one end of a socat PTY pair. The port is opened and configured (raw mode, 8N1, no
//! flow control, exclusive access) by the `serialport` crate; after that the transport works on
//! the file descriptor directly: `recv` reads only what `ppoll(2)` says is waiting, and
//! `wait_readable` polls for the adaptive spin of [`super::spin`], then blocks in `ppoll(2)`,
//! so neither allocates (serialport's own timed read builds a boxed error on every timeout). The role does not matter: both ends are alike. `send`
//! writes the whole chunk, waiting for room in the tty's output buffer at most
//! [`SEND_TIMEOUT`] plus twice the chunk's time on the wire; if the peer stops reading for that
//! long it returns `Err(Io(TimedOut))` and the stream may hold a partial frame (the MAVLink parser
//! resynchronises). A peer that closed its end is not visible on a real serial line; on a PTY
//! pair it is not an error either (socat keeps both PTYs and discards what nobody reads), but
//! if the tty itself goes away (socat killed, adapter unplugged) `send` and `recv` return
//! `Err(Io(..))` (EIO or broken pipe) rather than hanging, and `wait_readable` returns at once
//! (readable, so that the caller's `recv` sees the error, or the error itself).

use std::io::{self, ErrorKind};
use std::os::unix::io::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

use serialport::{DataBits, FlowControl, Parity, StopBits, TTYPort};

use super::poll::{self, Ready};
use super::spin::Spin;
use super::{Transport, TransportError};

/// The base time `send` waits for room in the output buffer (more for slow lines).
pub const SEND_TIMEOUT: Duration = Duration::from_millis(100);

/// A serial (tty) link. See the module docs.
#[derive(Debug)]
pub struct SerialTransport {
    port: TTYPort,
    baud: u32,
    description: String,
    spin: Spin,
}

fn hangup() -> io::Error {
    io::Error::from(ErrorKind::BrokenPipe)
}

impl SerialTransport {
    /// Opens `path` at `baud` bit/s (8N1, no flow control), in raw mode with exclusive access.
    pub fn open(path: &str, baud: u32) -> Result<Self, TransportError> {
        let port = serialport::new(path, baud)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .timeout(SEND_TIMEOUT)
            .open_native()
            .map_err(|e| {
                TransportError::Config(format!("serial: cannot open {path} at {baud} baud: {e}"))
            })?;
        Ok(SerialTransport {
            port,
            baud,
            description: format!("serial {path} @{baud}"),
            spin: Spin::new(),
        })
    }

    fn fd(&self) -> RawFd {
        self.port.as_raw_fd()
    }

    /// How long `len` bytes take on the wire (10 bits per byte with start and stop bits).
    fn wire_time(&self, len: usize) -> Duration {
        Duration::from_nanos((len as u64 * 10).saturating_mul(1_000_000_000) / u64::from(self.baud))
    }
}

impl Transport for SerialTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let budget = SEND_TIMEOUT + 2 * self.wire_time(bytes.len());
        let start = Instant::now();
        let mut rest = bytes;
        while !rest.is_empty() {
            let left = budget.saturating_sub(start.elapsed());
            match poll::writable(self.fd(), left)? {
                Ready::Yes => {}
                Ready::TimedOut => return Err(TransportError::Io(ErrorKind::TimedOut.into())),
                Ready::Error | Ready::Hangup => return Err(TransportError::Io(hangup())),
            }
            match nix::unistd::write(self.fd(), rest) {
                Ok(n) => rest = &rest[n..],
                Err(nix::errno::Errno::EINTR | nix::errno::Errno::EAGAIN) => {}
                Err(e) => return Err(TransportError::Io(e.into())),
            }
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        if buf.is_empty() {
            return Ok(0);
        }
        loop {
            match poll::readable(self.fd(), Duration::ZERO)? {
                Ready::TimedOut => return Ok(0),
                Ready::Error | Ready::Hangup => return Err(TransportError::Io(hangup())),
                Ready::Yes => {}
            }
            // The fd is in blocking mode, but poll said bytes are waiting, so this returns at once.
            match nix::unistd::read(self.fd(), buf) {
                Ok(0) => return Err(TransportError::Io(hangup())),
                Ok(n) => return Ok(n),
                Err(nix::errno::Errno::EINTR | nix::errno::Errno::EAGAIN) => continue,
                Err(e) => return Err(TransportError::Io(e.into())),
            }
        }
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let start = Instant::now();
        let fd = self.fd();
        let ready = |left| match poll::readable(fd, left)? {
            Ready::Yes => Ok(true),
            Ready::TimedOut => Ok(false),
            Ready::Error | Ready::Hangup => Err(TransportError::Io(hangup())),
        };
        // `ppoll` without a timeout while spinning (see super::spin), then blocking.
        if self.spin.until(start, timeout, || ready(Duration::ZERO))? {
            return Ok(true);
        }
        ready(timeout.saturating_sub(start.elapsed()))
    }

    fn describe(&self) -> &str {
        &self.description
    }
}
