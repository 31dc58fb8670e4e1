//! The adaptive spin-then-block wait every transport's `wait_readable` starts with.
//!
//! A lockstep peer answers within microseconds, and waking a thread that sleeps in the OS on
//! another CPU costs more than that (a futex or socket wake-up, an inter-processor interrupt,
//! on a VM a halted vCPU brought back), so a waiter first polls its link without sleeping, then
//! blocks. But spinning only pays while the peer runs at the same time on another CPU: when the
//! CPUs are taken (other programs, or socat relaying a serial line), a spinning waiter keeps
//! the peer it waits for off the CPU, and every hand-over costs a whole spin. So the spin
//! ADAPTS, like an adaptive mutex: a wait that is answered within its spin restores the full
//! [`SPIN`]; a wait that has to block halves the next spin (down to none); and every
//! [`PROBE_EVERY`]th wait spins in full, so a peer that is back on its own CPU is noticed. On a
//! single CPU there is no spin at all.

use std::time::{Duration, Instant};

/// The longest a `wait_readable` polls its link before it blocks in the OS. Longer than a
/// lockstep answer takes (a few µs) by enough to ride out the peer's occasional hiccups (a page
/// fault, an interrupt, a buffered file write: tens of µs), each of which would otherwise cost
/// a blocking hand-over; measured on 2 vCPUs, 50 µs left 1 % of the waits blocking and cost a
/// quarter of the throughput, and beyond 200 µs nothing more was gained.
pub const SPIN: Duration = Duration::from_micros(200);
/// Every this many waits spin in full whatever the last ones did (see the module docs).
pub const PROBE_EVERY: u32 = 256;
/// A spin budget halved below this is none.
const SPIN_FLOOR: Duration = Duration::from_nanos(500);

/// One waiter's adaptive spin budget (the module docs).
#[derive(Debug, Clone)]
pub struct Spin {
    max: Duration,
    current: Duration,
    waits: u32,
}

impl Default for Spin {
    fn default() -> Self {
        Self::new()
    }
}

impl Spin {
    /// A budget of [`SPIN`], or none when this process may run on one CPU only (asked once,
    /// here).
    pub fn new() -> Self {
        let max = match std::thread::available_parallelism() {
            Ok(n) if n.get() > 1 => SPIN,
            _ => Duration::ZERO,
        };
        Self::with_max(max)
    }

    /// A budget of at most `max`.
    pub fn with_max(max: Duration) -> Self {
        Self {
            max,
            current: max,
            waits: 0,
        }
    }

    /// How long the next wait will spin (unless it is a probe).
    pub fn current(&self) -> Duration {
        self.current
    }

    /// Calls `ready` until it says yes (Ok(true)) or this wait's spin, at most `timeout`, has
    /// passed since `start` (Ok(false): the caller blocks next); `ready` is called at least
    /// once. Adapts the next spin to the outcome. Reads the clock once per call of `ready`.
    pub fn until<E>(
        &mut self,
        start: Instant,
        timeout: Duration,
        mut ready: impl FnMut() -> Result<bool, E>,
    ) -> Result<bool, E> {
        self.waits = self.waits.wrapping_add(1);
        let budget = if self.waits.is_multiple_of(PROBE_EVERY) {
            self.max
        } else {
            self.current
        }
        .min(timeout);
        loop {
            if ready()? {
                self.current = self.max;
                return Ok(true);
            }
            if start.elapsed() >= budget {
                self.current /= 2;
                if self.current < SPIN_FLOOR {
                    self.current = Duration::ZERO;
                }
                return Ok(false);
            }
            core::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAX: Duration = Duration::from_micros(40);

    fn never(spin: &mut Spin) -> bool {
        spin.until(Instant::now(), Duration::from_secs(1), || {
            Ok::<_, ()>(false)
        })
        .unwrap()
    }

    #[test]
    fn it_stops_at_the_first_yes_and_restores_the_full_spin() {
        let mut spin = Spin::with_max(Duration::from_secs(10));
        let mut calls = 0;
        let r = spin.until(Instant::now(), Duration::from_secs(10), || {
            calls += 1;
            Ok::<_, ()>(calls == 3)
        });
        assert_eq!((r, calls), (Ok(true), 3));
        assert_eq!(spin.current(), Duration::from_secs(10));
    }

    #[test]
    fn waits_that_block_halve_the_spin_down_to_none_and_an_answer_restores_it() {
        let mut spin = Spin::with_max(MAX);
        let mut expected = MAX;
        while expected >= SPIN_FLOOR {
            assert_eq!(spin.current(), expected);
            assert!(!never(&mut spin));
            expected /= 2;
        }
        assert_eq!(spin.current(), Duration::ZERO);
        assert!(!never(&mut spin));
        assert_eq!(spin.current(), Duration::ZERO);
        let r = spin.until(Instant::now(), Duration::from_secs(1), || Ok::<_, ()>(true));
        assert_eq!(r, Ok(true));
        assert_eq!(spin.current(), MAX);
    }

    #[test]
    fn without_a_spin_ready_is_asked_once() {
        let mut spin = Spin::with_max(Duration::ZERO);
        let mut calls = 0;
        let r = spin.until(Instant::now(), Duration::from_secs(1), || {
            calls += 1;
            Ok::<_, ()>(false)
        });
        assert_eq!((r, calls), (Ok(false), 1));
    }

    #[test]
    fn every_probe_spins_in_full_even_when_the_budget_is_none() {
        let mut spin = Spin::with_max(Duration::from_millis(2));
        while spin.current() > Duration::ZERO {
            never(&mut spin);
        }
        let mut probed = 0;
        for _ in 0..2 * PROBE_EVERY {
            let mut calls = 0u32;
            let _ = spin.until(Instant::now(), Duration::from_secs(1), || {
                calls += 1;
                Ok::<_, ()>(false)
            });
            // A wait without a spin asks once; a probe keeps asking for its 2 ms.
            if calls > 1 {
                probed += 1;
            }
        }
        assert_eq!(probed, 2);
    }

    #[test]
    fn the_timeout_caps_the_spin() {
        let mut spin = Spin::with_max(Duration::from_secs(60));
        let mut calls = 0;
        let r = spin.until(Instant::now(), Duration::ZERO, || {
            calls += 1;
            Ok::<_, ()>(false)
        });
        assert_eq!((r, calls), (Ok(false), 1));
    }

    #[test]
    fn errors_pass_through() {
        let mut spin = Spin::with_max(MAX);
        let r: Result<bool, &str> = spin.until(Instant::now(), Duration::from_secs(1), || Err("x"));
        assert_eq!(r, Err("x"));
    }
}
