//! Waiting on one file descriptor with `ppoll(2)` (Linux: nanosecond timeouts) or `poll(2)`
//! (other Unixes: the timeout is rounded up to whole milliseconds), through `nix`, so no unsafe
//! code. Interrupted waits (EINTR) resume with the time that is left. Nothing here allocates.

use std::io;
use std::os::unix::io::RawFd;
use std::time::{Duration, Instant};

use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags};

/// What a wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Ready {
    /// The requested event (readable / writable) is set.
    Yes,
    /// The descriptor reports an error condition (POLLERR), e.g. a pending ICMP error on a
    /// connected UDP socket.
    Error,
    /// The other end hung up (POLLHUP) or the descriptor is invalid (POLLNVAL).
    Hangup,
    /// The timeout passed with nothing to report.
    TimedOut,
}

/// Waits until `fd` is readable (or reports an error or hang-up) or `timeout` passes.
pub(crate) fn readable(fd: RawFd, timeout: Duration) -> io::Result<Ready> {
    wait(fd, PollFlags::POLLIN, timeout)
}

/// Waits until `fd` is writable (or reports an error or hang-up) or `timeout` passes.
pub(crate) fn writable(fd: RawFd, timeout: Duration) -> io::Result<Ready> {
    wait(fd, PollFlags::POLLOUT, timeout)
}

fn wait(fd: RawFd, events: PollFlags, timeout: Duration) -> io::Result<Ready> {
    // `checked_add` so that a huge timeout (Duration::MAX) means "as long as it takes".
    let deadline = Instant::now().checked_add(timeout);
    let mut left = timeout;
    loop {
        let mut fds = [PollFd::new(fd, events)];
        match poll_once(&mut fds, left) {
            Ok(0) => return Ok(Ready::TimedOut),
            Ok(_) => {
                let revents = fds[0].revents().unwrap_or(PollFlags::empty());
                return Ok(if revents.intersects(events) {
                    Ready::Yes
                } else if revents.intersects(PollFlags::POLLERR) {
                    Ready::Error
                } else if revents.intersects(PollFlags::POLLHUP | PollFlags::POLLNVAL) {
                    Ready::Hangup
                } else {
                    // Only flags nix does not know: report "maybe" and let the caller try.
                    Ready::Yes
                });
            }
            Err(Errno::EINTR) => {
                if let Some(deadline) = deadline {
                    left = deadline.saturating_duration_since(Instant::now());
                }
            }
            Err(e) => return Err(io::Error::from(e)),
        }
    }
}

#[cfg(any(target_os = "linux", target_os = "android", target_os = "freebsd"))]
fn poll_once(fds: &mut [PollFd], timeout: Duration) -> nix::Result<nix::libc::c_int> {
    use nix::sys::time::TimeSpec;
    // More than ~68 years (beyond what a 32-bit time_t holds) waits without a timeout.
    let spec = (timeout.as_secs() < i32::MAX as u64).then(|| TimeSpec::from(timeout));
    nix::poll::ppoll(fds, spec, None)
}

#[cfg(not(any(target_os = "linux", target_os = "android", target_os = "freebsd")))]
fn poll_once(fds: &mut [PollFd], timeout: Duration) -> nix::Result<nix::libc::c_int> {
    let ms = timeout.as_nanos().div_ceil(1_000_000);
    let ms = nix::libc::c_int::try_from(ms).unwrap_or(-1);
    nix::poll::poll(fds, ms)
}
