//! The monotonic clock as the real-time loop uses it (Linux): absolute nanoseconds on
//! `CLOCK_MONOTONIC`, a sleep to an absolute deadline with
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, …)` (what cyclictest measures by default),
//! and the calling thread's timer slack (`prctl(PR_SET_TIMERSLACK)`).
//!
//! The timer slack is how much later than asked the kernel may fire a sleeping thread's timer,
//! to batch wake-ups. Linux gives a normal thread 50 µs (inherited across fork and exec), which
//! would be most of a tick's wake-up latency; cbfly-fw sets 1 ns by default (`--timer-slack-ns`).
//! A SCHED_FIFO or SCHED_RR thread gets no slack at all from kernel 6.7 on, whatever was set
//! (older kernels also ignored it for real-time threads in `hrtimer_nanosleep`), so
//! [`timer_slack_ns`] read after `--rt` says 0.
//!
//! These are thin wrappers over libc: std offers none of the three.

/// Nanoseconds per second.
const NS_PER_S: u64 = 1_000_000_000;

/// Now on `clock` \[ns\].
#[allow(unsafe_code)]
fn read_clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call's duration; the clocks read
    // here (CLOCK_MONOTONIC, the calling thread's CPU clock) always exist on Linux, so the
    // call cannot fail (and if it did, `ts` stays zero).
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * NS_PER_S + ts.tv_nsec as u64
}

/// Now on `CLOCK_MONOTONIC` \[ns\] (the clock [`std::time::Instant`] reads on Linux).
pub fn monotonic_ns() -> u64 {
    read_clock_ns(libc::CLOCK_MONOTONIC)
}

/// CPU time this thread has used \[ns\] (`CLOCK_THREAD_CPUTIME_ID`: not advanced while the
/// thread waits or is preempted, unlike [`monotonic_ns`]).
pub fn thread_cpu_ns() -> u64 {
    read_clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// How a [`sleep_until_ns`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slept {
    /// The deadline has passed (or had already passed when called).
    Deadline,
    /// A signal handler ran first (EINTR); the deadline may still be ahead.
    Interrupted,
}

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (absolute: a late call does not push the
/// deadline back, and an early return cannot happen but for a signal).
#[allow(unsafe_code)]
pub fn sleep_until_ns(deadline_ns: u64) -> Slept {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / NS_PER_S) as libc::time_t,
        tv_nsec: (deadline_ns % NS_PER_S) as libc::c_long,
    };
    // SAFETY: `ts` is a valid timespec (tv_nsec < 1e9) read by the call only; with
    // TIMER_ABSTIME the remaining-time pointer is unused and may be null.
    let r = unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
    // clock_nanosleep returns the error number itself. With a valid timespec on
    // CLOCK_MONOTONIC the only error is EINTR.
    if r == libc::EINTR {
        Slept::Interrupted
    } else {
        Slept::Deadline
    }
}

/// Sets the calling thread's timer slack to `ns` (0: back to the slack the thread started
/// with, Linux's 50 µs unless its parent's was changed). Ignored by the kernel for a
/// real-time thread (module header).
#[allow(unsafe_code)]
pub fn set_timer_slack_ns(ns: u64) -> std::io::Result<()> {
    // SAFETY: PR_SET_TIMERSLACK takes its value by value and touches no memory of ours; the
    // unused arguments are zero as prctl(2) asks.
    let r = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            ns as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The calling thread's timer slack as the kernel applies it \[ns\]: 0 for a real-time thread
/// on kernel 6.7 or later (module header); `None` if it cannot be read.
#[allow(unsafe_code)]
pub fn timer_slack_ns() -> Option<u64> {
    // SAFETY: PR_GET_TIMERSLACK takes no pointer and returns the slack as the result.
    let r = unsafe {
        libc::prctl(
            libc::PR_GET_TIMERSLACK,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        )
    };
    u64::try_from(r).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_monotonic_clock_never_goes_back_and_a_past_deadline_returns_at_once() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        // An absolute deadline in the past returns at once, having reached it.
        assert_eq!(sleep_until_ns(a), Slept::Deadline);
        assert!(monotonic_ns() >= a);
    }

    #[test]
    fn the_thread_cpu_clock_does_not_run_while_asleep() {
        let cpu0 = thread_cpu_ns();
        let t0 = monotonic_ns();
        assert_eq!(sleep_until_ns(t0 + 20_000_000), Slept::Deadline);
        assert!(monotonic_ns() - t0 >= 20_000_000);
        // 20 ms asleep cost far less than 20 ms of this thread's CPU.
        assert!(thread_cpu_ns() - cpu0 < 10_000_000);
    }

    #[test]
    fn the_timer_slack_is_set_and_read_back_on_this_thread() {
        // A thread of its own: the slack is per thread and must not leak into other tests.
        std::thread::spawn(|| {
            set_timer_slack_ns(12_345).unwrap();
            assert_eq!(timer_slack_ns(), Some(12_345));
            set_timer_slack_ns(1).unwrap();
            assert_eq!(timer_slack_ns(), Some(1));
        })
        .join()
        .unwrap();
    }
}
