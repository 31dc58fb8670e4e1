//! cbfly-fw's `--latency-out` file read back: the real-time loop's wake-up and compute
//! histograms, its deadline misses by cause, its timer slack and what `--rt` was granted
//! (written by `cbfly_runtime::executive::realtime::RealtimeLog::to_json`).

use cbfly_runtime::executive::realtime::LatencyHistogram;
use serde::Deserialize;

/// The file as written.
#[derive(Debug, Clone, Deserialize)]
pub struct FwLog {
    /// The tick period \[ns\].
    pub period_ns: u64,
    /// Ticks run.
    pub ticks: u64,
    /// Timer slack asked for and applied \[ns\].
    pub timer_slack_ns: Slack,
    /// What `--rt` asked for and got.
    pub rt: Rt,
    /// Deadline misses by cause.
    pub misses: Misses,
    /// Wake-up latency \[µs bins\].
    pub wakeup_us: Hist,
    /// Compute time per tick, wall \[µs bins\].
    pub compute_us: Hist,
    /// The loop thread's CPU time per tick \[µs bins\].
    pub compute_cpu_us: Hist,
    /// The ticks with the longest compute, longest first.
    pub slowest_ticks: Vec<SlowTick>,
    /// The last compute misses, oldest first.
    pub last_compute_misses: Vec<SlowTick>,
}

/// One of the longest ticks \[ns\].
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct SlowTick {
    /// Its number.
    pub tick: u64,
    /// When it started, since the loop started.
    pub at_ns: u64,
    /// Its wake-up latency.
    pub late_ns: u64,
    /// Its compute, wall time.
    pub wall_ns: u64,
    /// Its thread's CPU time.
    pub cpu_ns: u64,
    /// Of its wall time: decoding the simulator's frames.
    pub decode_ns: u64,
    /// The autopilot's tick and its replies.
    pub autopilot_ns: u64,
    /// The client links.
    pub clients_ns: u64,
    /// Housekeeping (heartbeat, the autopilot's poll with its pre-arm check, events).
    pub housekeeping_ns: u64,
}

/// Timer slack \[ns\].
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Slack {
    /// Asked for (`None`: left as inherited).
    pub requested: Option<u64>,
    /// As the kernel applies it to the loop's thread.
    pub effective: Option<u64>,
}

/// What `--rt` asked for and got.
#[derive(Debug, Clone, Deserialize)]
pub struct Rt {
    /// `--rt` was given.
    pub requested: bool,
    /// SCHED_FIFO granted.
    pub sched_fifo: bool,
    /// Its priority.
    pub priority: Option<i32>,
    /// mlockall granted.
    pub mlockall: bool,
    /// The CPU pinned to.
    pub pinned_cpu: Option<usize>,
    /// What was refused, and why.
    pub messages: Vec<String>,
}

/// Deadline misses.
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Misses {
    /// All of them.
    pub total: u64,
    /// CPU time alone longer than a period.
    pub compute: u64,
    /// Lost the CPU while computing.
    pub preempted: u64,
    /// Woke too late for compute that fits.
    pub wakeup: u64,
    /// Deadlines passed without a tick.
    pub skipped_deadlines: u64,
    /// When the last compute miss started, since the loop started \[ns\].
    pub compute_last_at_ns: Option<u64>,
}

/// A histogram as written: 1 µs bins below `range_us`, the overflow and the exact max.
#[derive(Debug, Clone, Deserialize)]
pub struct Hist {
    /// Bins 0..range_us.
    pub range_us: usize,
    /// Samples at or past the range.
    pub overflow: u64,
    /// The largest sample \[ns\].
    pub max_ns: u64,
    /// Non-empty bins: (µs, count).
    pub bins: Vec<(usize, u64)>,
}

impl Hist {
    /// As a histogram again.
    pub fn histogram(&self) -> LatencyHistogram {
        LatencyHistogram::from_counts(
            self.range_us,
            self.bins.iter().copied(),
            self.overflow,
            self.max_ns,
        )
    }
}

/// Reads a `--latency-out` file's text.
pub fn parse(text: &str) -> Result<FwLog, String> {
    serde_json::from_str(text).map_err(|e| format!("cbfly-fw latency log: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbfly_runtime::executive::realtime::{RealtimeLog, RealtimeSetup, Stages, TickTiming};

    #[test]
    fn what_the_firmware_writes_reads_back_to_the_same_histograms() {
        let mut log = RealtimeLog::new(100);
        log.begin(250_000, Some(1));
        for (i, (late_ns, wall_ns, cpu_ns)) in [
            (3_100, 20_000, 19_000),
            (7_900, 30_000, 30_000),
            (180_000, 90_000, 80_000),
            (0, 300_000, 290_000),
            (0, 400_000, 20_000),
        ]
        .into_iter()
        .enumerate()
        {
            let t = TickTiming {
                late_ns,
                wall_ns,
                cpu_ns,
            };
            let stages = Stages {
                housekeeping_ns: wall_ns / 2,
                ..Stages::default()
            };
            log.record(i as u64 * 250_000, t, stages);
        }
        let setup = RealtimeSetup {
            timer_slack_requested_ns: Some(1),
            ..RealtimeSetup::default()
        };
        let back = parse(&log.to_json(&setup)).unwrap();
        assert_eq!(back.wakeup_us.histogram(), log.wakeup);
        assert_eq!(back.compute_us.histogram(), log.compute);
        assert_eq!(back.compute_cpu_us.histogram(), log.compute_cpu);
        assert_eq!((back.period_ns, back.ticks), (250_000, 5));
        let m = back.misses;
        assert_eq!((m.compute, m.preempted, m.wakeup, m.total), (1, 1, 1, 3));
        assert_eq!(m.compute_last_at_ns, Some(750_000));
        let slow = &back.slowest_ticks[0];
        assert_eq!(
            (slow.tick, slow.at_ns, slow.wall_ns, slow.cpu_ns),
            (4, 1_000_000, 400_000, 20_000)
        );
        assert_eq!(slow.housekeeping_ns, 200_000);
        let last: Vec<u64> = back.last_compute_misses.iter().map(|t| t.tick).collect();
        assert_eq!(last, [3]);
        assert_eq!(back.timer_slack_ns.effective, Some(1));
        assert!(!back.rt.requested && back.rt.priority.is_none());
        assert!(parse("{\"period_ns\": 1}").is_err());
    }
}
