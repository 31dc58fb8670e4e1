//! The real-time loop of the [`Executive`]: one tick per period (`COM_RATE_HZ` as it stands
//! when the loop starts) at absolute deadlines `start + k·period` on `CLOCK_MONOTONIC` (see the
//! parent module's header).
//!
//! - **Sleep**: straight to the deadline with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`
//!   ([`clock`]), as cyclictest does, so the wake-up is the timer's and nothing else's: the
//!   loop never waits on the link, whose wake-up (and the sleep after it) would come on top.
//!   The thread's timer slack is whatever it was given (cbfly-fw's `--timer-slack-ns`, default
//!   1 ns; [`clock`] explains it) and is recorded.
//! - **Link**: what the simulator sent since the last tick (typically one or two datagrams) is
//!   decoded first thing in the tick, so the tick reads the latest state; that decode is part
//!   of the tick's compute, not of its wake-up.
//! - **Record** ([`log`]): each tick's wake-up latency (its start against its deadline), its
//!   compute time (start to the end of its housekeeping) and its thread's CPU time meanwhile
//!   go into preallocated 1 µs histograms ([`histogram`]); a tick that ends after the next
//!   deadline is a miss, counted by cause (compute, preempted, late wake-up), and the schedule
//!   skips to the next deadline still ahead instead of bursting. Nothing in the loop
//!   allocates.
//!
//! A signal (SIGTERM, SIGINT) interrupts the sleep; the loop then looks at `stop` and either
//! returns or sleeps again to the same deadline.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use cbfly_link::transport::{Transport, TransportError};

use super::Executive;
use crate::params::Id;

pub mod clock;
pub mod histogram;
pub mod log;

pub use clock::Slept;
pub use histogram::LatencyHistogram;
pub use log::{MissCause, Misses, RealtimeLog, RealtimeSetup, SlowTick, Stages, TickTiming};

impl Executive {
    /// The real-time tick period from `COM_RATE_HZ` \[ns\].
    pub fn realtime_period_ns(&self) -> u64 {
        let rate_hz = f64::from(self.autopilot.params().get(Id::COM_RATE_HZ));
        (1e9 / rate_hz).round() as u64
    }

    /// Runs in real time until `stop` is set.
    pub fn run_realtime(
        &mut self,
        link: &mut dyn Transport,
        stop: &AtomicBool,
    ) -> Result<(), TransportError> {
        let mut log = RealtimeLog::new(log::DEFAULT_RANGE_US);
        self.run_realtime_logged(link, stop, &mut log)
    }

    /// Runs in real time until `stop` is set, recording every tick's timing in `log` (cleared
    /// first; its histograms are allocated by the caller, before the loop).
    pub fn run_realtime_logged(
        &mut self,
        link: &mut dyn Transport,
        stop: &AtomicBool,
        log: &mut RealtimeLog,
    ) -> Result<(), TransportError> {
        let period_ns = self.realtime_period_ns();
        log.begin(period_ns, clock::timer_slack_ns());
        let start_ns = clock::monotonic_ns();
        let mut deadline_ns = start_ns + period_ns;
        while !stop.load(Ordering::Relaxed) {
            if clock::sleep_until_ns(deadline_ns) == Slept::Interrupted {
                continue;
            }
            let woke_ns = clock::monotonic_ns();
            let cpu0_ns = clock::thread_cpu_ns();
            let started = Instant::now();
            self.drain(link)?;
            let decoded_ns = clock::monotonic_ns();
            let now_us = self.now_us();
            let errors = self.parser.stats().errors();
            let misses = self.stats.deadline_misses as u32;
            self.autopilot.tick(
                now_us,
                false,
                errors,
                misses,
                &|| started.elapsed().as_secs_f32() * 1e6,
                &mut self.out,
            );
            self.flush(link)?;
            let ticked_ns = clock::monotonic_ns();
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            self.serve_clients(true)?;
            let served_ns = clock::monotonic_ns();
            self.housekeeping(link)?;
            let cpu_ns = clock::thread_cpu_ns() - cpu0_ns;
            let end_ns = clock::monotonic_ns();

            let late_ns = woke_ns.saturating_sub(deadline_ns);
            self.stats.ticks += 1;
            self.stats.total_compute_us += compute_us;
            self.stats.max_compute_us = self.stats.max_compute_us.max(compute_us);
            self.stats.max_start_late_us = self.stats.max_start_late_us.max(late_ns as f64 / 1e3);
            let timing = TickTiming {
                late_ns,
                wall_ns: end_ns - woke_ns,
                cpu_ns,
            };
            let stages = Stages {
                decode_ns: decoded_ns - woke_ns,
                autopilot_ns: ticked_ns - decoded_ns,
                clients_ns: served_ns - ticked_ns,
                housekeeping_ns: end_ns - served_ns,
            };
            if log.record(woke_ns - start_ns, timing, stages).is_some() {
                self.stats.deadline_misses += 1;
            }
            let (next_ns, skipped) = log::next_deadline_ns(deadline_ns, period_ns, end_ns);
            log.skipped(skipped);
            deadline_ns = next_ns;
        }
        Ok(())
    }
}
