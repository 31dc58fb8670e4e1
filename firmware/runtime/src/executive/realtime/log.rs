//! What the real-time loop records about its own timing, tick by tick, without allocating:
//! each tick's wake-up latency (when it started against its deadline), its compute time (wall
//! time from the wake-up to the end of its housekeeping: link decode, autopilot, replies,
//! client links) and the CPU time its thread used meanwhile, in preallocated 1 µs histograms;
//! the [`WORST_KEPT`] ticks with the longest compute; and the deadline misses by cause.
//!
//! A tick due at `d` that wakes `late` after it and computes for `wall` ends after the next
//! deadline `d + period` — a **miss** — when `late + wall > period`. Its cause
//! ([`classify`]):
//! - **compute** when the tick's own CPU time is longer than a period: waking on time and
//!   running undisturbed would not have saved it;
//! - **preempted** when its CPU time fits in a period but its wall time does not: the thread
//!   lost the CPU during the tick;
//! - **late wake-up** otherwise: compute that fits in a period, started too late.
//!
//! After a miss the schedule skips to the first deadline still ahead ([`next_deadline_ns`])
//! instead of bursting to catch up.
//!
//! [`RealtimeLog::to_json`] writes it all out at the end of a run (cbfly-fw's
//! `--latency-out`), with what the run was given ([`RealtimeSetup`]).

use std::fmt::Write;

use super::histogram::LatencyHistogram;

/// One tick's timing \[ns\].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickTiming {
    /// Wake-up latency: the tick's start − its deadline.
    pub late_ns: u64,
    /// Compute, in wall time: start to end of the tick.
    pub wall_ns: u64,
    /// CPU time the loop's thread used over the tick.
    pub cpu_ns: u64,
}

/// Where a tick's wall time went \[ns\] (kept for the slowest ticks).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stages {
    /// Decoding what the simulator sent since the last tick.
    pub decode_ns: u64,
    /// The autopilot's tick and sending its replies.
    pub autopilot_ns: u64,
    /// Serving the client links.
    pub clients_ns: u64,
    /// Housekeeping: heartbeat, the autopilot's poll (protocol retries, state loss, the
    /// pre-arm check after a configuration change), events, stale frames.
    pub housekeeping_ns: u64,
}

/// Why a tick ended after its next deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissCause {
    /// Its own CPU time was longer than a period.
    Compute,
    /// Its CPU time fits in a period, but it lost the CPU during the tick.
    Preempted,
    /// It woke so late that compute that fits in a period still ran past the next deadline.
    Wakeup,
}

/// Whether a tick with timing `t` missed the next deadline, one `period_ns` after its own,
/// and why (module header).
pub fn classify(period_ns: u64, t: &TickTiming) -> Option<MissCause> {
    if t.late_ns.saturating_add(t.wall_ns) <= period_ns {
        None
    } else if t.cpu_ns > period_ns {
        Some(MissCause::Compute)
    } else if t.wall_ns > period_ns {
        Some(MissCause::Preempted)
    } else {
        Some(MissCause::Wakeup)
    }
}

/// The deadline after the tick due at `deadline_ns` that ended at `end_ns`: one period on if
/// that is still ahead (or now), else the first deadline of the schedule that is; with the
/// number of deadlines skipped (0 unless the tick missed).
pub fn next_deadline_ns(deadline_ns: u64, period_ns: u64, end_ns: u64) -> (u64, u64) {
    let next = deadline_ns + period_ns;
    if end_ns <= next {
        return (next, 0);
    }
    let skipped = (end_ns - next).div_ceil(period_ns);
    (next + skipped * period_ns, skipped)
}

/// Deadline misses by cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Misses {
    /// Ticks whose own CPU time was longer than a period.
    pub compute: u64,
    /// Ticks that lost the CPU while computing.
    pub preempted: u64,
    /// Ticks that woke too late for compute that fits in a period.
    pub wakeup: u64,
    /// Deadlines passed without a tick, skipping ahead after the misses.
    pub skipped_deadlines: u64,
    /// When the last compute miss started, since the loop started \[ns\].
    pub compute_last_at_ns: Option<u64>,
}

impl Misses {
    /// All misses.
    pub fn total(&self) -> u64 {
        self.compute + self.preempted + self.wakeup
    }
}

/// How many of the longest ticks a [`RealtimeLog`] keeps.
pub const WORST_KEPT: usize = 8;

/// How many of the last compute misses a [`RealtimeLog`] keeps.
pub const COMPUTE_MISSES_KEPT: usize = 32;

/// One of the longest ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlowTick {
    /// Its number (0: the first tick).
    pub tick: u64,
    /// When it started, since the loop started \[ns\].
    pub at_ns: u64,
    /// Its timing.
    pub timing: TickTiming,
    /// Where its wall time went.
    pub stages: Stages,
}

/// The bins of a [`RealtimeLog`]'s histograms by default: 1 µs up to 5 ms.
pub const DEFAULT_RANGE_US: usize = 5_000;

/// A real-time run's timing record.
#[derive(Debug, Clone)]
pub struct RealtimeLog {
    period_ns: u64,
    timer_slack_ns: Option<u64>,
    /// Wake-up latency: tick start − its deadline.
    pub wakeup: LatencyHistogram,
    /// Compute time (wall): tick start to the end of the tick (link decode, autopilot,
    /// replies, client links, housekeeping).
    pub compute: LatencyHistogram,
    /// CPU time of the loop's thread over each tick.
    pub compute_cpu: LatencyHistogram,
    /// Deadline misses by cause.
    pub misses: Misses,
    worst: [SlowTick; WORST_KEPT],
    worst_len: usize,
    /// The last compute misses, a ring indexed by `misses.compute`.
    compute_misses: [SlowTick; COMPUTE_MISSES_KEPT],
}

impl RealtimeLog {
    /// An empty log whose histograms bin 0 to `range_us` µs (allocated here, once).
    pub fn new(range_us: usize) -> Self {
        Self {
            period_ns: 0,
            timer_slack_ns: None,
            wakeup: LatencyHistogram::new(range_us),
            compute: LatencyHistogram::new(range_us),
            compute_cpu: LatencyHistogram::new(range_us),
            misses: Misses::default(),
            worst: [SlowTick::default(); WORST_KEPT],
            worst_len: 0,
            compute_misses: [SlowTick::default(); COMPUTE_MISSES_KEPT],
        }
    }

    /// Starts a run: ticks every `period_ns`, on a thread whose timer slack is
    /// `timer_slack_ns` as the kernel applies it. Clears what was recorded.
    pub fn begin(&mut self, period_ns: u64, timer_slack_ns: Option<u64>) {
        self.period_ns = period_ns;
        self.timer_slack_ns = timer_slack_ns;
        self.wakeup.clear();
        self.compute.clear();
        self.compute_cpu.clear();
        self.misses = Misses::default();
        self.worst_len = 0;
    }

    /// The tick period \[ns\].
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// The timer slack the loop ran with \[ns\].
    pub fn timer_slack_ns(&self) -> Option<u64> {
        self.timer_slack_ns
    }

    /// Records the next tick, started `at_ns` after the loop, with timing `t` spent in
    /// `stages`; returns its miss, if it was one. Never allocates.
    pub fn record(&mut self, at_ns: u64, t: TickTiming, stages: Stages) -> Option<MissCause> {
        let tick = self.wakeup.count();
        self.wakeup.record(t.late_ns);
        self.compute.record(t.wall_ns);
        self.compute_cpu.record(t.cpu_ns);
        let slow = SlowTick {
            tick,
            at_ns,
            timing: t,
            stages,
        };
        self.keep_if_slow(slow);
        let miss = classify(self.period_ns, &t);
        match miss {
            Some(MissCause::Compute) => {
                let ring = COMPUTE_MISSES_KEPT as u64;
                self.compute_misses[(self.misses.compute % ring) as usize] = slow;
                self.misses.compute += 1;
                self.misses.compute_last_at_ns = Some(at_ns);
            }
            Some(MissCause::Preempted) => self.misses.preempted += 1,
            Some(MissCause::Wakeup) => self.misses.wakeup += 1,
            None => {}
        }
        miss
    }

    fn keep_if_slow(&mut self, s: SlowTick) {
        if self.worst_len < WORST_KEPT {
            self.worst[self.worst_len] = s;
            self.worst_len += 1;
            return;
        }
        let (i, least) = self
            .worst
            .iter()
            .enumerate()
            .min_by_key(|(_, w)| w.timing.wall_ns)
            .map(|(i, w)| (i, w.timing.wall_ns))
            .unwrap_or((0, 0));
        if s.timing.wall_ns > least {
            self.worst[i] = s;
        }
    }

    /// The longest ticks (by compute wall time), longest first.
    pub fn slowest(&self) -> Vec<SlowTick> {
        let mut v = self.worst[..self.worst_len].to_vec();
        v.sort_by_key(|s| std::cmp::Reverse(s.timing.wall_ns));
        v
    }

    /// The last [`COMPUTE_MISSES_KEPT`] compute misses, oldest first.
    pub fn last_compute_misses(&self) -> Vec<SlowTick> {
        let (n, ring) = (self.misses.compute, COMPUTE_MISSES_KEPT as u64);
        (n - n.min(ring)..n)
            .map(|i| self.compute_misses[(i % ring) as usize])
            .collect()
    }

    /// Adds `n` deadlines skipped after a miss.
    pub fn skipped(&mut self, n: u64) {
        self.misses.skipped_deadlines += n;
    }

    /// Ticks recorded.
    pub fn ticks(&self) -> u64 {
        self.wakeup.count()
    }

    /// The whole record as one JSON document (the module header; `setup` says what the run was
    /// given).
    pub fn to_json(&self, setup: &RealtimeSetup) -> String {
        let mut s = String::new();
        let rate_hz = if self.period_ns > 0 {
            1e9 / self.period_ns as f64
        } else {
            0.0
        };
        let _ = writeln!(s, "{{");
        let _ = writeln!(s, "  \"format\": \"cbfly-fw latency log 1\",");
        let _ = writeln!(s, "  \"period_ns\": {},", self.period_ns);
        let _ = writeln!(s, "  \"rate_hz\": {rate_hz},");
        let _ = writeln!(s, "  \"ticks\": {},", self.ticks());
        let _ = writeln!(
            s,
            "  \"timer_slack_ns\": {{\"requested\": {}, \"effective\": {}}},",
            opt(setup.timer_slack_requested_ns),
            opt(self.timer_slack_ns)
        );
        let messages: Vec<String> = setup.rt_messages.iter().map(|m| json_string(m)).collect();
        let _ = writeln!(
            s,
            "  \"rt\": {{\"requested\": {}, \"sched_fifo\": {}, \"priority\": {}, \"mlockall\": {}, \
             \"pinned_cpu\": {}, \"messages\": [{}]}},",
            setup.rt_requested,
            setup.sched_fifo,
            opt(setup.priority),
            setup.mlockall,
            opt(setup.pinned_cpu),
            messages.join(", ")
        );
        let m = &self.misses;
        let _ = writeln!(
            s,
            "  \"misses\": {{\"total\": {}, \"compute\": {}, \"preempted\": {}, \"wakeup\": {}, \
             \"skipped_deadlines\": {}, \"compute_last_at_ns\": {}}},",
            m.total(),
            m.compute,
            m.preempted,
            m.wakeup,
            m.skipped_deadlines,
            opt(m.compute_last_at_ns)
        );
        let ticks = |v: Vec<SlowTick>| v.iter().map(slow_tick_json).collect::<Vec<_>>().join(", ");
        let _ = writeln!(s, "  \"slowest_ticks\": [{}],", ticks(self.slowest()));
        let _ = writeln!(
            s,
            "  \"last_compute_misses\": [{}],",
            ticks(self.last_compute_misses())
        );
        let _ = writeln!(s, "  \"wakeup_us\": {},", histogram_json(&self.wakeup));
        let _ = writeln!(s, "  \"compute_us\": {},", histogram_json(&self.compute));
        let _ = writeln!(
            s,
            "  \"compute_cpu_us\": {}",
            histogram_json(&self.compute_cpu)
        );
        let _ = writeln!(s, "}}");
        s
    }
}

/// What a real-time run was given, for [`RealtimeLog::to_json`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeSetup {
    /// The timer slack asked for \[ns\] (`None`: left as inherited).
    pub timer_slack_requested_ns: Option<u64>,
    /// `--rt` was asked for.
    pub rt_requested: bool,
    /// SCHED_FIFO was granted.
    pub sched_fifo: bool,
    /// Its priority, when granted.
    pub priority: Option<i32>,
    /// mlockall was granted.
    pub mlockall: bool,
    /// The CPU the thread was pinned to.
    pub pinned_cpu: Option<usize>,
    /// Why something asked for was not granted.
    pub rt_messages: Vec<String>,
}

fn opt<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or_else(|| "null".to_string(), |v| v.to_string())
}

fn slow_tick_json(w: &SlowTick) -> String {
    let (t, g) = (&w.timing, &w.stages);
    format!(
        "{{\"tick\": {}, \"at_ns\": {}, \"late_ns\": {}, \"wall_ns\": {}, \"cpu_ns\": {}, \
         \"decode_ns\": {}, \"autopilot_ns\": {}, \"clients_ns\": {}, \"housekeeping_ns\": {}}}",
        w.tick,
        w.at_ns,
        t.late_ns,
        t.wall_ns,
        t.cpu_ns,
        g.decode_ns,
        g.autopilot_ns,
        g.clients_ns,
        g.housekeeping_ns
    )
}

fn histogram_json(h: &LatencyHistogram) -> String {
    let bins: Vec<String> = h.bins().map(|(k, c)| format!("[{k}, {c}]")).collect();
    format!(
        "{{\"bin_us\": 1, \"range_us\": {}, \"count\": {}, \"overflow\": {}, \"p50\": {}, \
         \"p99\": {}, \"max\": {}, \"max_ns\": {}, \"bins\": [{}]}}",
        h.range_us(),
        h.count(),
        h.overflow(),
        opt(h.quantile_us(0.5)),
        opt(h.quantile_us(0.99)),
        opt(h.max_us()),
        h.max_ns(),
        bins.join(", ")
    )
}

/// `text` as a JSON string literal.
pub(crate) fn json_string(text: &str) -> String {
    let mut s = String::with_capacity(text.len() + 2);
    s.push('"');
    for c in text.chars() {
        match c {
            '"' => s.push_str("\\\""),
            '\\' => s.push_str("\\\\"),
            '\n' => s.push_str("\\n"),
            c if u32::from(c) < 0x20 => {
                let _ = write!(s, "\\u{:04x}", u32::from(c));
            }
            c => s.push(c),
        }
    }
    s.push('"');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 1_000_000; // 1 kHz

    fn t(late_ns: u64, wall_ns: u64, cpu_ns: u64) -> TickTiming {
        TickTiming {
            late_ns,
            wall_ns,
            cpu_ns,
        }
    }

    /// Stages with 1 µs of decode and `housekeeping_ns` of housekeeping.
    fn hk(housekeeping_ns: u64) -> Stages {
        Stages {
            decode_ns: 1_000,
            housekeeping_ns,
            ..Stages::default()
        }
    }

    #[test]
    fn a_tick_that_ends_by_the_next_deadline_is_no_miss() {
        assert_eq!(classify(P, &t(0, P, P)), None);
        assert_eq!(classify(P, &t(400_000, 600_000, 600_000)), None);
        // Preempted for long, but still in time.
        assert_eq!(classify(P, &t(20_000, 900_000, 5_000)), None);
    }

    #[test]
    fn a_miss_is_the_computes_only_when_its_cpu_time_exceeds_a_period() {
        // On time, and the tick's own CPU time is longer than a period.
        assert_eq!(classify(P, &t(0, P + 1, P + 1)), Some(MissCause::Compute));
        assert_eq!(
            classify(P, &t(3_000, 2 * P, P + 5)),
            Some(MissCause::Compute)
        );
        // Its wall time is over a period, its CPU time is not: it lost the CPU.
        assert_eq!(
            classify(P, &t(0, 3 * P, 20_000)),
            Some(MissCause::Preempted)
        );
        // Compute that fits, after a late wake-up.
        assert_eq!(
            classify(P, &t(400_001, 600_000, 600_000)),
            Some(MissCause::Wakeup)
        );
        assert_eq!(
            classify(P, &t(3 * P, 10_000, 9_000)),
            Some(MissCause::Wakeup)
        );
        assert_eq!(classify(P, &t(u64::MAX, 1, 1)), Some(MissCause::Wakeup));
    }

    #[test]
    fn after_a_miss_the_schedule_skips_to_the_first_deadline_ahead() {
        assert_eq!(next_deadline_ns(10 * P, P, 10 * P + 5), (11 * P, 0));
        assert_eq!(next_deadline_ns(10 * P, P, 11 * P), (11 * P, 0));
        assert_eq!(next_deadline_ns(10 * P, P, 11 * P + 1), (12 * P, 1));
        assert_eq!(next_deadline_ns(10 * P, P, 13 * P), (13 * P, 2));
        assert_eq!(next_deadline_ns(10 * P, P, 13 * P + 7), (14 * P, 3));
    }

    #[test]
    fn the_longest_ticks_are_kept_longest_first() {
        let mut log = RealtimeLog::new(100);
        log.begin(P, None);
        let walls = [5, 90, 3, 70, 1, 60, 2, 80, 4, 50, 6, 100];
        for (i, w) in walls.iter().enumerate() {
            log.record(i as u64 * P, t(0, w * 1_000, w * 1_000), Stages::default());
        }
        let slow = log.slowest();
        let kept: Vec<u64> = slow.iter().map(|s| s.timing.wall_ns / 1_000).collect();
        assert_eq!(kept, [100, 90, 80, 70, 60, 50, 6, 5]);
        assert_eq!((slow[0].tick, slow[0].at_ns), (11, 11 * P));
    }

    #[test]
    fn the_last_compute_misses_are_kept_oldest_first() {
        let mut log = RealtimeLog::new(100);
        log.begin(P, None);
        assert!(log.last_compute_misses().is_empty());
        // 10 more compute misses than are kept: every other tick, 1, 3, ...
        let n = 2 * COMPUTE_MISSES_KEPT as u64 + 20;
        for i in 0..n {
            let cpu = if i % 2 == 1 { 2 * P } else { 10_000 };
            log.record(i * P, t(0, cpu, cpu), Stages::default());
        }
        let ticks: Vec<u64> = log.last_compute_misses().iter().map(|m| m.tick).collect();
        let want: Vec<u64> = (0..n).filter(|i| i % 2 == 1).skip(10).collect();
        assert_eq!(ticks, want);
        assert_eq!(ticks.len(), COMPUTE_MISSES_KEPT);
        assert_eq!(log.misses.compute_last_at_ns, Some((n - 1) * P));
    }

    #[test]
    fn the_log_counts_misses_by_cause_and_writes_them_out() {
        let mut log = RealtimeLog::new(DEFAULT_RANGE_US);
        log.begin(P, Some(1));
        assert_eq!(log.record(0, t(12_000, 8_000, 7_000), hk(1)), None);
        assert_eq!(
            log.record(P, t(0, P + 50_000, P + 40_000), hk(2)),
            Some(MissCause::Compute)
        );
        assert_eq!(
            log.record(3 * P, t(990_000, 30_000, 30_000), hk(3)),
            Some(MissCause::Wakeup)
        );
        assert_eq!(
            log.record(4 * P, t(0, 2 * P, 9_000), hk(1_999_000)),
            Some(MissCause::Preempted)
        );
        log.skipped(3);
        assert_eq!(log.ticks(), 4);
        assert_eq!(
            log.misses,
            Misses {
                compute: 1,
                preempted: 1,
                wakeup: 1,
                skipped_deadlines: 3,
                compute_last_at_ns: Some(P),
            }
        );
        assert_eq!(log.wakeup.quantile_us(0.5), Some(0));
        assert_eq!(log.compute_cpu.max_us(), Some(1_040));
        let setup = RealtimeSetup {
            timer_slack_requested_ns: Some(1),
            rt_requested: true,
            rt_messages: vec!["SCHED_FIFO not granted (\"EPERM\")".into()],
            ..RealtimeSetup::default()
        };
        let json = log.to_json(&setup);
        for want in [
            "\"period_ns\": 1000000,",
            "\"rate_hz\": 1000,",
            "\"timer_slack_ns\": {\"requested\": 1, \"effective\": 1}",
            "\"misses\": {\"total\": 3, \"compute\": 1, \"preempted\": 1, \"wakeup\": 1, \"skipped_deadlines\": 3, \"compute_last_at_ns\": 1000000}",
            "\"priority\": null",
            "[\"SCHED_FIFO not granted (\\\"EPERM\\\")\"]",
            "\"slowest_ticks\": [{\"tick\": 3, \"at_ns\": 4000000, \"late_ns\": 0, \"wall_ns\": 2000000, \"cpu_ns\": 9000, \"decode_ns\": 1000, \"autopilot_ns\": 0, \"clients_ns\": 0, \"housekeeping_ns\": 1999000}, ",
            "\"wakeup_us\": {\"bin_us\": 1, \"range_us\": 5000, \"count\": 4, \"overflow\": 0, \"p50\": 0, \"p99\": 990, \"max\": 990, \"max_ns\": 990000, \"bins\": [[0, 2], [12, 1], [990, 1]]}",
        ] {
            assert!(json.contains(want), "{want}\nnot in\n{json}");
        }
        // Beginning again forgets the run.
        log.begin(P / 4, None);
        assert_eq!(
            (log.ticks(), log.misses.total(), log.slowest().len()),
            (0, 0, 0)
        );
    }

    #[test]
    fn control_characters_are_escaped_in_json_strings() {
        assert_eq!(json_string("a\"b\\c\nd\u{1}"), "\"a\\\"b\\\\c\\nd\\u0001\"");
    }
}
