//! The real-time loop of the [`Executive`]: one tick per period at absolute deadlines on the
//! monotonic clock (see the parent module's header).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cbfly_link::transport::{Transport, TransportError};

use super::Executive;
use crate::params::Id;

impl Executive {
    /// Runs in real time until `stop` is set.
    pub fn run_realtime(
        &mut self,
        link: &mut dyn Transport,
        stop: &AtomicBool,
    ) -> Result<(), TransportError> {
        let rate = f64::from(self.autopilot.params().get(Id::COM_RATE_HZ));
        let period = Duration::from_secs_f64(1.0 / rate);
        let mut deadline = Instant::now() + period;
        while !stop.load(Ordering::Relaxed) {
            // Sleep to the deadline, waking early for link traffic only to decode it.
            loop {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                let left = deadline - now;
                if left > Duration::from_micros(200) {
                    link.wait_readable(left - Duration::from_micros(100))?;
                    self.drain(link)?;
                } else {
                    std::thread::sleep(left);
                }
            }
            let started = Instant::now();
            let late_us = (started - deadline).as_secs_f64() * 1e6;
            self.drain(link)?;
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
            let compute_us = started.elapsed().as_secs_f64() * 1e6;
            self.serve_clients(true)?;
            self.stats.ticks += 1;
            self.stats.total_compute_us += compute_us;
            self.stats.max_compute_us = self.stats.max_compute_us.max(compute_us);
            self.stats.max_start_late_us = self.stats.max_start_late_us.max(late_us);
            self.housekeeping(link)?;
            deadline += period;
            let now = Instant::now();
            if now > deadline {
                // This tick ended after the next one was due: a miss. Skip ahead.
                self.stats.deadline_misses += 1;
                while deadline < now {
                    deadline += period;
                }
            }
        }
        Ok(())
    }
}
