//! Real-time loop quality against cyclictest: the distribution of the firmware's wake-up
//! latency (when a tick started against its deadline) beside cyclictest's, measured at the
//! same time, at the same interval, for the same duration, with the same timer slack and the
//! same scheduling policy.
//!
//! Each configuration ([`session`]) flies Example 4 in real time (`cbfly-sim run --realtime`,
//! the plant stepping at the tick rate on the wall clock) against a firmware started with
//! `--realtime --latency-out` (so every tick does its real work: link decode, commander,
//! reference, filter, DFL, mixer, replies), while cyclictest runs beside it. The firmware's
//! log ([`fwlog`]) and cyclictest's histogram file ([`cyclictest`]) are read into the same
//! histogram type, so p50, p99 and max are the same nearest-rank quantiles of the same 1 µs
//! bins on both sides. Configurations: 1 kHz and 4 kHz, each with the default scheduler and
//! with SCHED_FIFO + mlockall (`--rt`, cyclictest `-m -p`); `--quick` runs the first two only,
//! shorter.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use cbfly_runtime::executive::realtime::LatencyHistogram;
use serde_json::json;

use super::stats::{fmt, ratio};
use super::{Chart, Ctx, SectionReport};

pub mod cyclictest;
pub mod fwlog;
pub mod session;

/// The figures this section reports (for each configuration suffix: `1khz`, `4khz`,
/// `1khz_rt`, `4khz_rt`).
pub const FIGURES: &[&str] = &[
    "rt_wakeup_p50_us_cbfly_1khz",
    "rt_wakeup_p99_us_cbfly_1khz",
    "rt_wakeup_max_us_cbfly_1khz",
    "rt_wakeup_p50_us_cyclictest_1khz",
    "rt_wakeup_p99_us_cyclictest_1khz",
    "rt_wakeup_max_us_cyclictest_1khz",
    "rt_wakeup_p99_ratio_1khz",
    "rt_misses_compute_1khz",
    "rt_misses_preempted_1khz",
    "rt_misses_wakeup_1khz",
    "rt_compute_p99_us_1khz",
    "rt_compute_max_us_1khz",
    "rt_wakeup_p50_us_cbfly_4khz",
    "rt_wakeup_p99_us_cbfly_4khz",
    "rt_wakeup_max_us_cbfly_4khz",
    "rt_wakeup_p50_us_cyclictest_4khz",
    "rt_wakeup_p99_us_cyclictest_4khz",
    "rt_wakeup_max_us_cyclictest_4khz",
    "rt_wakeup_p99_ratio_4khz",
    "rt_misses_compute_4khz",
    "rt_misses_preempted_4khz",
    "rt_misses_wakeup_4khz",
    "rt_compute_p99_us_4khz",
    "rt_compute_max_us_4khz",
    "rt_wakeup_p50_us_cbfly_1khz_rt",
    "rt_wakeup_p99_us_cbfly_1khz_rt",
    "rt_wakeup_max_us_cbfly_1khz_rt",
    "rt_wakeup_p50_us_cyclictest_1khz_rt",
    "rt_wakeup_p99_us_cyclictest_1khz_rt",
    "rt_wakeup_max_us_cyclictest_1khz_rt",
    "rt_wakeup_p99_ratio_1khz_rt",
    "rt_misses_compute_1khz_rt",
    "rt_misses_preempted_1khz_rt",
    "rt_misses_wakeup_1khz_rt",
    "rt_compute_p99_us_1khz_rt",
    "rt_compute_max_us_1khz_rt",
    "rt_wakeup_p50_us_cbfly_4khz_rt",
    "rt_wakeup_p99_us_cbfly_4khz_rt",
    "rt_wakeup_max_us_cbfly_4khz_rt",
    "rt_wakeup_p50_us_cyclictest_4khz_rt",
    "rt_wakeup_p99_us_cyclictest_4khz_rt",
    "rt_wakeup_max_us_cyclictest_4khz_rt",
    "rt_wakeup_p99_ratio_4khz_rt",
    "rt_misses_compute_4khz_rt",
    "rt_misses_preempted_4khz_rt",
    "rt_misses_wakeup_4khz_rt",
    "rt_compute_p99_us_4khz_rt",
    "rt_compute_max_us_4khz_rt",
];

/// The timer slack of both the firmware's loop and cyclictest \[ns\] (cbfly-fw's default).
const TIMER_SLACK_NS: u64 = 1;
/// The SCHED_FIFO priority of both in the `--rt` configurations (cyclictest's usual `-p 80`).
const FIFO_PRIORITY: i32 = 80;
/// Histogram bins: 1 µs up to 5 ms, then overflow (both sides).
const RANGE_US: usize = 5_000;
/// The goal: the firmware's p99 at most this many times cyclictest's.
const GOAL_P99_RATIO: f64 = 2.0;
/// Rows of the longest-ticks table per configuration.
const SLOWEST_SHOWN: usize = 3;

/// One configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Config {
    rate_hz: u32,
    rt: bool,
}

const CONFIGS: [Config; 4] = [
    Config {
        rate_hz: 1000,
        rt: false,
    },
    Config {
        rate_hz: 4000,
        rt: false,
    },
    Config {
        rate_hz: 1000,
        rt: true,
    },
    Config {
        rate_hz: 4000,
        rt: true,
    },
];

impl Config {
    /// The figure-name suffix: `1khz`, `4khz_rt`.
    fn suffix(&self) -> String {
        format!(
            "{}khz{}",
            self.rate_hz / 1000,
            if self.rt { "_rt" } else { "" }
        )
    }

    /// The table's label.
    fn label(&self) -> String {
        format!(
            "{} kHz, {}",
            self.rate_hz / 1000,
            if self.rt {
                "SCHED_FIFO (`--rt`)"
            } else {
                "default scheduler"
            }
        )
    }
}

/// One side's wake-up figures.
#[derive(Debug, Clone, Copy, Default)]
struct Wakeup {
    p50: Option<f64>,
    p99: Option<f64>,
    max: Option<f64>,
    count: u64,
}

impl Wakeup {
    fn of(h: &LatencyHistogram) -> Self {
        let f = |v: Option<u64>| v.map(|v| v as f64);
        Self {
            p50: f(h.quantile_us(0.5)),
            p99: f(h.quantile_us(0.99)),
            max: f(h.max_us()),
            count: h.count(),
        }
    }
}

/// What one configuration measured.
struct Measured {
    config: Config,
    fw: fwlog::FwLog,
    fw_wakeup: LatencyHistogram,
    fw_compute: LatencyHistogram,
    fw_cpu: LatencyHistogram,
    /// cyclictest's histogram, or why there is none.
    ct: Result<LatencyHistogram, String>,
    ct_slack_ns: Option<u64>,
    wall_s: f64,
    /// When the simulator's set-up ended, since the firmware started (about) \[s\].
    setup_end_s: Option<f64>,
    /// When the simulator had exited, since the firmware started \[s\].
    flight_end_s: f64,
}

impl Measured {
    fn cbfly(&self) -> Wakeup {
        Wakeup::of(&self.fw_wakeup)
    }

    fn cyclictest(&self) -> Wakeup {
        self.ct.as_ref().map(Wakeup::of).unwrap_or_default()
    }

    fn p99_ratio(&self) -> Option<f64> {
        ratio(self.cbfly().p99, self.cyclictest().p99)
    }
}

/// The figures of one configuration, named with its suffix; all `None` when not run.
fn config_figures(config: Config, m: Option<&Measured>) -> Vec<(String, Option<f64>)> {
    let s = config.suffix();
    let (fw, ct) = m.map_or((Wakeup::default(), Wakeup::default()), |m| {
        (m.cbfly(), m.cyclictest())
    });
    let us = |v: Option<u64>| v.map(|v| v as f64);
    vec![
        (format!("rt_wakeup_p50_us_cbfly_{s}"), fw.p50),
        (format!("rt_wakeup_p99_us_cbfly_{s}"), fw.p99),
        (format!("rt_wakeup_max_us_cbfly_{s}"), fw.max),
        (format!("rt_wakeup_p50_us_cyclictest_{s}"), ct.p50),
        (format!("rt_wakeup_p99_us_cyclictest_{s}"), ct.p99),
        (format!("rt_wakeup_max_us_cyclictest_{s}"), ct.max),
        (
            format!("rt_wakeup_p99_ratio_{s}"),
            m.and_then(Measured::p99_ratio),
        ),
        (
            format!("rt_misses_compute_{s}"),
            m.map(|m| m.fw.misses.compute as f64),
        ),
        (
            format!("rt_misses_preempted_{s}"),
            m.map(|m| m.fw.misses.preempted as f64),
        ),
        (
            format!("rt_misses_wakeup_{s}"),
            m.map(|m| m.fw.misses.wakeup as f64),
        ),
        (
            format!("rt_compute_p99_us_{s}"),
            m.and_then(|m| us(m.fw_compute.quantile_us(0.99))),
        ),
        (
            format!("rt_compute_max_us_{s}"),
            m.and_then(|m| us(m.fw_compute.max_us())),
        ),
    ]
}

/// The scenario flown at `rate_hz`: Example 4 itself at 1 kHz, else a copy at the rate in
/// `dir` (only its control rate changed, so the rate the simulator uploads agrees with the
/// firmware's `--param COM_RATE_HZ`).
fn scenario_at(rate_hz: u32, dir: &Path) -> Result<PathBuf, String> {
    let base = crate::cli::default_scenario();
    if rate_hz == 1000 {
        return Ok(base);
    }
    let text = std::fs::read_to_string(&base)
        .map_err(|e| format!("cannot read {}: {e}", base.display()))?;
    let from = "control_rate_hz = 1000.0";
    if text.matches(from).count() != 1 {
        return Err(format!("{}: expected one '{from}' line", base.display()));
    }
    let path = dir.join(format!("example4-{}khz.toml", rate_hz / 1000));
    std::fs::write(
        &path,
        text.replace(from, &format!("control_rate_hz = {rate_hz}.0")),
    )
    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}

fn measure(
    ctx: &Ctx,
    config: Config,
    duration_s: f64,
    cyclictest: Option<&Path>,
) -> Result<Measured, String> {
    let dir = ctx.work_dir.join(config.suffix());
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let scenario = scenario_at(config.rate_hz, &dir)?;
    let startup_params = crate::scenario::Scenario::load(&scenario)
        .map_err(|e| format!("{}: {e}", scenario.display()))
        .and_then(|s| {
            crate::sitl::params::firmware_params(&s)
                .map_err(|e| format!("{}: {}: {}", scenario.display(), e.path, e.message))
        })?
        .into_iter()
        .map(|(n, v)| (n.to_string(), v))
        .collect();
    let plan = session::Plan {
        rate_hz: config.rate_hz,
        fifo_priority: config.rt.then_some(FIFO_PRIORITY),
        timer_slack_ns: TIMER_SLACK_NS,
        range_us: RANGE_US,
        duration_s,
        startup_params,
        scenario,
        cyclictest: cyclictest.map(Path::to_path_buf),
        dir,
    };
    ctx.progress(&format!(
        "{}: Example 4 in real time for {duration_s:.0} s{}",
        config.label(),
        if cyclictest.is_some() {
            ", cyclictest beside it"
        } else {
            ""
        }
    ));
    let label = config.label();
    let out = session::run(&ctx.exe()?, &plan, &|m| {
        ctx.progress(&format!("{label}: {m}"))
    })?;
    let text = std::fs::read_to_string(&out.fw_log)
        .map_err(|e| format!("cannot read {}: {e}", out.fw_log.display()))?;
    let fw = fwlog::parse(&text)?;
    let ct = match &out.histfile {
        None => Err("cyclictest is not installed".to_string()),
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| format!("cannot read {}: {e}", p.display()))
            .and_then(|t| cyclictest::parse_histfile(&t))
            .map(|h| h.histogram(RANGE_US)),
    };
    let m = Measured {
        config,
        fw_wakeup: fw.wakeup_us.histogram(),
        fw_compute: fw.compute_us.histogram(),
        fw_cpu: fw.compute_cpu_us.histogram(),
        fw,
        ct,
        ct_slack_ns: out.cyclictest_slack_ns,
        wall_s: out.wall_s,
        setup_end_s: setup_s(&plan.dir.join("run").join("summary.json"))
            .map(|s| out.sim_started_s + s),
        flight_end_s: out.sim_ended_s,
    };
    let (a, b) = (m.cbfly(), m.cyclictest());
    ctx.progress(&format!(
        "{}: p99 cbfly-fw {} µs, cyclictest {} µs; misses: {} by compute, {} preempted, {} by a \
         late wake-up",
        config.label(),
        fmt(a.p99, 0),
        fmt(b.p99, 0),
        m.fw.misses.compute,
        m.fw.misses.preempted,
        m.fw.misses.wakeup
    ));
    Ok(m)
}

/// How long the simulator's real-time run took beyond its flight (connect, set-up), from its
/// summary.json: wall time − simulated time \[s\].
fn setup_s(summary: &Path) -> Option<f64> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary).ok()?).ok()?;
    Some(v["wall_time_s"].as_f64()? - v["duration_s"].as_f64()?)
}

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let quick = ctx.quick();
    let duration_s = if quick { 10.0 } else { 30.0 };
    let ct_path = cyclictest::find();
    if ct_path.is_none() {
        ctx.progress(
            "cyclictest is not installed (apt-get install -y rt-tests): its figures are null",
        );
    }
    let mut measured: Vec<Measured> = Vec::new();
    for config in CONFIGS {
        if quick && config.rt {
            continue;
        }
        measured.push(measure(ctx, config, duration_s, ct_path.as_deref())?);
    }

    let mut report = SectionReport::default();
    for config in CONFIGS {
        let m = measured.iter().find(|m| m.config == config);
        for (name, v) in config_figures(config, m) {
            report.figure(name, v);
        }
    }
    report.markdown = markdown(&measured, quick, duration_s, ct_path.is_some());
    for rate_hz in [1000, 4000] {
        let cap_us = chart_cap_us(&measured, rate_hz);
        let series = chart_series(&measured, rate_hz, cap_us);
        if !series.is_empty() {
            report.charts.push(Chart::Histogram {
                file: format!("bench-rt-{}khz.png", rate_hz / 1000),
                title: format!(
                    "Wake-up latency at {} kHz (later than {cap_us:.0} µs: in the last bin)",
                    rate_hz / 1000
                ),
                x_label: "wake-up latency (tick start − deadline) [µs]".into(),
                series,
                log_count: true,
            });
        }
    }
    report.data = json!(measured.iter().map(data).collect::<Vec<_>>());
    report.commands = commands(quick);
    Ok(report)
}

/// One configuration for bench.json's `sections.realtime.data`.
fn data(m: &Measured) -> serde_json::Value {
    let (a, b) = (m.cbfly(), m.cyclictest());
    json!({
        "config": m.config.suffix(),
        "rate_hz": m.config.rate_hz,
        "wall_s": m.wall_s,
        "cbfly": {
            "ticks": m.fw.ticks,
            "wakeup_us": {"p50": a.p50, "p99": a.p99, "max": a.max},
            "compute_us": {"p50": m.fw_compute.quantile_us(0.5), "p99": m.fw_compute.quantile_us(0.99), "max": m.fw_compute.max_us()},
            "cpu_us": {"p50": m.fw_cpu.quantile_us(0.5), "p99": m.fw_cpu.quantile_us(0.99), "max": m.fw_cpu.max_us()},
            "misses": {"compute": m.fw.misses.compute, "preempted": m.fw.misses.preempted, "wakeup": m.fw.misses.wakeup, "skipped_deadlines": m.fw.misses.skipped_deadlines},
            "timer_slack_ns": {"requested": m.fw.timer_slack_ns.requested, "effective": m.fw.timer_slack_ns.effective},
            "sched_fifo": m.fw.rt.sched_fifo, "priority": m.fw.rt.priority, "mlockall": m.fw.rt.mlockall,
            "pinned_cpu": m.fw.rt.pinned_cpu, "rt_messages": m.fw.rt.messages,
        },
        "cyclictest": match &m.ct {
            Ok(_) => json!({"samples": b.count, "wakeup_us": {"p50": b.p50, "p99": b.p99, "max": b.max}, "timer_slack_ns": m.ct_slack_ns}),
            Err(e) => json!({"error": e}),
        },
    })
}

/// Samples for the chart at `rate_hz` (each 1 µs bin as that many samples at its lower edge,
/// overflows at the max), every configuration at that rate, clipped at `cap_us` so the bulk
/// of the distribution is not squashed into one bin by a few long wake-ups.
fn chart_series(measured: &[Measured], rate_hz: u32, cap_us: f64) -> Vec<(String, Vec<f64>)> {
    let expand = |h: &LatencyHistogram| -> Vec<f64> {
        let mut v: Vec<f64> = Vec::with_capacity(h.count() as usize);
        for (k, c) in h.bins() {
            v.extend(std::iter::repeat_n((k as f64).min(cap_us), c as usize));
        }
        let max = h.max_us().unwrap_or(0) as f64;
        v.extend(std::iter::repeat_n(max.min(cap_us), h.overflow() as usize));
        v
    };
    let mut series = Vec::new();
    for m in measured.iter().filter(|m| m.config.rate_hz == rate_hz) {
        let tag = if m.config.rt { " (SCHED_FIFO)" } else { "" };
        series.push((format!("cbfly-fw{tag}"), expand(&m.fw_wakeup)));
        if let Ok(h) = &m.ct {
            series.push((format!("cyclictest{tag}"), expand(h)));
        }
    }
    series
}

/// Where the chart at `rate_hz` is clipped: twice the largest p99 there (at least 50 µs).
fn chart_cap_us(measured: &[Measured], rate_hz: u32) -> f64 {
    measured
        .iter()
        .filter(|m| m.config.rate_hz == rate_hz)
        .flat_map(|m| [m.cbfly().p99, m.cyclictest().p99])
        .flatten()
        .fold(25.0, f64::max)
        * 2.0
}

fn commands(quick: bool) -> Vec<String> {
    let q = if quick { " --quick" } else { "" };
    vec![
        "sudo apt-get install -y rt-tests   # cyclictest".into(),
        format!("cargo run --release -p cbfly-sim -- bench --only realtime{q}"),
        "# by hand, one configuration (1 kHz, default scheduler), three shells at once:".into(),
        format!(
            "cbfly-sim firmware --sim iceoryx2:rt --realtime --no-clients --param COM_RATE_HZ=1000 \
             --param NAME=VALUE...(the scenario's) --timer-slack-ns {TIMER_SLACK_NS} --latency-out fw.json   # add --rt --rt-priority {FIFO_PRIORITY}; stop with SIGTERM"
        ),
        format!(
            "cyclictest -q -i 1000 -h {RANGE_US} --histfile=ct.txt   # add -m -p {FIFO_PRIORITY}; stop with SIGINT \
             (run it under a timer slack of {TIMER_SLACK_NS} ns)"
        ),
        "cbfly-sim run host-sim/scenarios/example4-quadrotor-dfl.toml --realtime --firmware external \
         --transport iceoryx2:rt --duration 30"
            .into(),
    ]
}

/// "met" or by how much the goal is missed.
fn ratio_goal(m: &Measured) -> String {
    let (a, b) = (m.cbfly(), m.cyclictest());
    match (a.p99, b.p99, m.p99_ratio()) {
        (Some(x), Some(y), Some(r)) if r <= GOAL_P99_RATIO => {
            format!("met ({x:.0} ≤ {:.0} µs)", GOAL_P99_RATIO * y)
        }
        (Some(x), Some(y), Some(_)) => format!(
            "**missed** by {:.0} µs ({x:.0} against {:.0} µs allowed)",
            x - GOAL_P99_RATIO * y,
            GOAL_P99_RATIO * y
        ),
        _ => "not measured".into(),
    }
}

/// A duration in ns as µs for a table.
fn us(ns: u64) -> String {
    fmt(Some(ns as f64 / 1e3), 0)
}

/// Whole µs (a histogram's) for a table.
fn us_opt(v: Option<u64>) -> String {
    fmt(v.map(|v| v as f64), 0)
}

fn markdown(measured: &[Measured], quick: bool, duration_s: f64, have_ct: bool) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "**What**: the wake-up latency of cbfly-fw's real-time loop — when a tick started \
         against its deadline — beside cyclictest's, measured at the same time, at the same \
         interval, for the same time. A tick's deadline is `start + k·period` on \
         CLOCK_MONOTONIC; the loop sleeps to it with `clock_nanosleep(CLOCK_MONOTONIC, \
         TIMER_ABSTIME)`, as cyclictest does, and reads the clock first thing on waking \
         (firmware/runtime/src/executive/realtime.rs). What the simulator sent between ticks \
         is decoded at the start of the tick, so it counts in the tick's compute, not in its \
         wake-up. A tick that ends after the next deadline is a miss: the **compute**'s when \
         the tick's own CPU time (CLOCK_THREAD_CPUTIME_ID) exceeds a period, **preempted** when \
         its CPU time fits but its wall time does not, else a **late wake-up**'s. (In a virtual \
         machine a thread's CPU time also counts what the hypervisor took from its virtual CPU, \
         so a compute miss there can be the host's.)\n"
    );
    let _ = writeln!(
        md,
        "**How**: for each configuration, three processes at once for {duration_s:.0} s of \
         flight: `cbfly-sim firmware --realtime --latency-out` (the firmware, keeping 1 µs \
         histograms of every tick's wake-up latency, compute wall time and CPU time, without \
         allocating), `cbfly-sim run --realtime --firmware external` flying Example 4 against \
         it over iceoryx2 (so every tick does its real work: link decode, commander, \
         reference, filter, DFL, mixer, replies), and `cyclictest -q -i PERIOD -h {RANGE_US}` \
         (one thread). The firmware's record covers its whole life (start, the simulator's \
         set-up, the flight, the stop) and cyclictest's the same window. Both histograms go \
         through the same nearest-rank quantiles of the same 1 µs bins (latencies truncated \
         to whole µs, as cyclictest does). 4 kHz flies a copy of Example 4 with \
         `control_rate_hz = 4000` and the firmware's `--param COM_RATE_HZ=4000`. The \
         firmware starts with the scenario's parameters (`--param NAME=VALUE` for each, what \
         the simulator uploads), as a vehicle boots with its stored parameters: it checks and \
         certifies that configuration once, before its loop starts, and the simulator's upload \
         then finds every value in place. (A parameter change that alters the flight \
         configuration is certified inside the loop, a search of several milliseconds: such \
         a change on a running vehicle costs deadline misses, which this run does not \
         make.)\n"
    );
    let _ = writeln!(
        md,
        "**Settings, the same for both**: timer slack {TIMER_SLACK_NS} ns (cbfly-fw's \
         `--timer-slack-ns` default; cyclictest sets none of its own and inherits the bench's, \
         which starts it from a thread with that slack; Linux's default for a normal thread \
         is 50 µs, and a SCHED_FIFO thread has none). Without `--rt` both run under the \
         default scheduler (SCHED_OTHER) without mlockall; with `--rt`, SCHED_FIFO priority \
         {FIFO_PRIORITY} and mlockall for both (cbfly-fw `--rt --rt-priority \
         {FIFO_PRIORITY}`, cyclictest `-m -p {FIFO_PRIORITY}`). Neither is pinned to a CPU: on \
         2 cores, pinning both to one would make them compete, and pinning them apart would \
         compare two different CPUs. cyclictest holds `/dev/cpu_dma_latency` at 0 while it \
         runs, machine-wide, so for both.\n"
    );
    if !have_ct {
        let _ = writeln!(
            md,
            "**cyclictest is not installed on this machine**, so its figures are null: \
             `apt-get install -y rt-tests` (Debian's rt-tests) and run again.\n"
        );
    }
    let _ = writeln!(
        md,
        "| configuration | ticks | cbfly-fw p50 / p99 / max [µs] | cyclictest p50 / p99 / max [µs] | p99 ratio | goal p99 ≤ 2× cyclictest | misses: compute / preempted / late wake-up | compute p99 / max [µs] | CPU p99 / max [µs] |\n|---|--:|--:|--:|--:|---|--:|--:|--:|"
    );
    let triple = |w: Wakeup| format!("{} / {} / {}", fmt(w.p50, 0), fmt(w.p99, 0), fmt(w.max, 0));
    for config in CONFIGS {
        match measured.iter().find(|m| m.config == config) {
            Some(m) => {
                let n = &m.fw.misses;
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} | {} / {} / {} | {} / {} | {} / {} |",
                    config.label(),
                    fmt(Some(m.fw.ticks as f64), 0),
                    triple(m.cbfly()),
                    triple(m.cyclictest()),
                    fmt(m.p99_ratio(), 2),
                    ratio_goal(m),
                    n.compute,
                    n.preempted,
                    n.wakeup,
                    us_opt(m.fw_compute.quantile_us(0.99)),
                    us_opt(m.fw_compute.max_us()),
                    us_opt(m.fw_cpu.quantile_us(0.99)),
                    us_opt(m.fw_cpu.max_us()),
                );
            }
            None => {
                let _ = writeln!(
                    md,
                    "| {} | — | — | — | — | {} | — | — | — |",
                    config.label(),
                    if quick { "full run only" } else { "not run" }
                );
            }
        }
    }
    md.push('\n');
    let _ = writeln!(
        md,
        "What each side was granted:\n\n| configuration | cbfly-fw: timer slack applied, SCHED_FIFO, mlockall | cyclictest's thread: timer slack applied | cyclictest samples | wall time [s] |\n|---|---|--:|--:|--:|"
    );
    for m in measured {
        let rt = &m.fw.rt;
        let _ = writeln!(
            md,
            "| {} | {} ns, {}, {} | {} | {} | {:.1} |",
            m.config.label(),
            m.fw.timer_slack_ns
                .effective
                .map_or("?".into(), |v| v.to_string()),
            match (rt.requested, rt.sched_fifo) {
                (false, _) => "not asked".to_string(),
                (true, true) => format!("granted (priority {})", rt.priority.unwrap_or(0)),
                (true, false) => "**refused**".to_string(),
            },
            match (rt.requested, rt.mlockall) {
                (false, _) => "not asked",
                (true, true) => "granted",
                (true, false) => "**refused**",
            },
            m.ct_slack_ns.map_or("—".into(), |v| format!("{v} ns")),
            m.ct.as_ref()
                .map_or("—".into(), |h| fmt(Some(h.count() as f64), 0)),
            m.wall_s
        );
    }
    md.push('\n');
    for m in measured.iter().filter(|m| !m.fw.rt.messages.is_empty()) {
        let _ = writeln!(
            md,
            "{}: cbfly-fw said: {}\n",
            m.config.label(),
            m.fw.rt.messages.join("; ")
        );
    }
    let _ = writeln!(
        md,
        "The {SLOWEST_SHOWN} longest ticks of each configuration, where their time went \
         ({STAGES}):\n\n| configuration | tick at [s] | wake-up [µs] | compute [µs] | CPU [µs] | decode / autopilot / clients / housekeeping [µs] |\n|---|--:|--:|--:|--:|--:|"
    );
    for m in measured {
        for t in m.fw.slowest_ticks.iter().take(SLOWEST_SHOWN) {
            let _ = writeln!(
                md,
                "| {} | {:.3} | {} | {} | {} | {} / {} / {} / {} |",
                m.config.label(),
                t.at_ns as f64 / 1e9,
                us(t.late_ns),
                us(t.wall_ns),
                us(t.cpu_ns),
                us(t.decode_ns),
                us(t.autopilot_ns),
                us(t.clients_ns),
                us(t.housekeeping_ns)
            );
        }
    }
    md.push('\n');
    md.push_str(&goals(measured, quick));
    md
}

/// The goals against what was measured, with the gaps and where the time goes.
fn goals(measured: &[Measured], quick: bool) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "**Goals**: the firmware's p99 wake-up latency at most {GOAL_P99_RATIO}× \
         cyclictest's, and no deadline miss caused by compute.\n"
    );
    for m in measured {
        let (a, b) = (m.cbfly(), m.cyclictest());
        let n = &m.fw.misses;
        let mut line = format!(
            "- {}: p99 ratio {}; misses by compute: {} ({})",
            m.config.label(),
            ratio_goal(m),
            n.compute,
            if n.compute == 0 { "met" } else { "**missed**" }
        );
        if n.preempted + n.wakeup > 0 {
            let _ = write!(
                line,
                "; besides, misses by preemption: {}, by a late wake-up: {} ({} deadlines \
                 skipped in all)",
                n.preempted, n.wakeup, n.skipped_deadlines
            );
        }
        if let (Some(x), Some(y)) = (a.p99, b.p99) {
            if x > GOAL_P99_RATIO * y {
                let bound = (GOAL_P99_RATIO * y) as usize;
                let total = m.fw_wakeup.count();
                let over = total - count_below(&m.fw_wakeup, bound);
                let _ = write!(
                    line,
                    ". Where the time goes: {over} of {total} wake-ups ({:.2} %) came {bound} µs \
                     or more late; the sleep is the same call on the same clock with the same \
                     slack as cyclictest's, so the gap is the wait for a CPU once the timer has \
                     fired (2 cores shared by the firmware, the simulator stepping the plant at \
                     the same rate, cyclictest and whatever else runs){}",
                    100.0 * over as f64 / total.max(1) as f64,
                    if m.config.rt {
                        ""
                    } else {
                        "; under SCHED_OTHER the scheduler may let another task finish its slice first"
                    }
                );
            }
        }
        if n.compute > 0 {
            line.push_str(&compute_misses(m));
        }
        let _ = writeln!(md, "{line}.");
    }
    if quick {
        let _ = writeln!(
            md,
            "- SCHED_FIFO (`--rt`) configurations: full run only (`--quick` keeps to its budget)."
        );
    }
    md.push('\n');
    md
}

/// What the stages of the longest-ticks table do.
const STAGES: &str = "decode is handling the simulator's frames, where a PARAM_SET that \
    changes a flight parameter re-runs the whole-configuration check, building and certifying \
    both flight controllers (firmware/runtime/src/param_protocol.rs); autopilot is the tick \
    itself and its replies; housekeeping is the heartbeat, events and the autopilot's poll, \
    whose pre-arm check builds and certifies them again after a configuration change";

/// Where the compute misses' time went, from the longest ticks kept.
fn compute_misses(m: &Measured) -> String {
    let period_ns = m.fw.period_ns;
    let kept = &m.fw.last_compute_misses;
    let (mut in_setup, mut in_flight, mut after) = (Vec::new(), Vec::new(), Vec::new());
    for t in kept {
        let at_s = t.at_ns as f64 / 1e9;
        if m.setup_end_s.is_some_and(|end| at_s <= end) {
            in_setup.push(t);
        } else if at_s > m.flight_end_s {
            after.push(t);
        } else {
            in_flight.push(t);
        }
    }
    let mut parts = Vec::new();
    if !in_setup.is_empty() {
        parts.push(format!(
            "{} during the simulator's set-up (parameters, fence, arming: the first {:.2} s of \
             the firmware's run)",
            in_setup.len(),
            m.setup_end_s.unwrap_or(0.0)
        ));
    }
    if !in_flight.is_empty() {
        parts.push(format!("{} during the flight", in_flight.len()));
    }
    if !after.is_empty() {
        parts.push(format!(
            "{} after the simulator had stopped ({:.2} s in), while the firmware ran on alone \
             until it was stopped",
            after.len(),
            m.flight_end_s
        ));
    }
    let n = m.fw.misses.compute;
    let mut out = format!(
        ". Where the time goes: of {} compute misses, {}",
        if kept.len() as u64 == n {
            format!("all {n}")
        } else {
            format!("the last {} of {n}", kept.len())
        },
        parts.join(", ")
    );
    if let Some(t) = in_flight
        .iter()
        .chain(after.iter())
        .max_by_key(|t| t.cpu_ns)
    {
        let _ = write!(
            out,
            "; the longest of those after the set-up used {} µs of CPU, mostly in {}",
            us(t.cpu_ns),
            main_stage(t)
        );
    }
    let heavy: Vec<&fwlog::SlowTick> =
        m.fw.slowest_ticks
            .iter()
            .filter(|t| t.cpu_ns > period_ns)
            .collect();
    let cpu_ms = |t: &&fwlog::SlowTick| t.cpu_ns as f64 / 1e6;
    let Some(most_ms) = heavy.first().map(cpu_ms) else {
        return out;
    };
    let least_ms = heavy.iter().map(cpu_ms).fold(f64::INFINITY, f64::min);
    let count = |stage: &str| heavy.iter().filter(|t| main_stage(t) == stage).count();
    let (in_decode, in_housekeeping) = (count("decode"), count("housekeeping"));
    let _ = write!(
        out,
        ". The {} longest ticks used {least_ms:.1} to {most_ms:.1} ms of CPU each against a \
         {:.0} µs period; {in_decode} of them spent most of it decoding (where a PARAM_SET that \
         changes a flight parameter re-checks the whole configuration) and {in_housekeeping} in \
         housekeeping (the pre-arm check)",
        heavy.len(),
        period_ns as f64 / 1e3,
    );
    if in_decode + in_housekeeping > 0 {
        out.push_str(
            ". That check runs inside the tick: moving it out of the real-time loop, or \
             checking only what a parameter changes, would remove those misses",
        );
    }
    out
}

/// The stage where a tick spent most of its wall time.
fn main_stage(t: &fwlog::SlowTick) -> &'static str {
    [
        (t.decode_ns, "decode"),
        (t.autopilot_ns, "autopilot"),
        (t.clients_ns, "clients"),
        (t.housekeeping_ns, "housekeeping"),
    ]
    .into_iter()
    .max_by_key(|(ns, _)| *ns)
    .map_or("?", |(_, name)| name)
}

/// Samples below `us` µs.
fn count_below(h: &LatencyHistogram, us: usize) -> u64 {
    h.bins().filter(|(k, _)| *k < us).map(|(_, c)| c).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_figure_list_is_what_the_configurations_report() {
        let names: Vec<String> = CONFIGS
            .iter()
            .flat_map(|c| config_figures(*c, None))
            .map(|(n, v)| {
                assert_eq!(v, None, "{n}: a configuration not run has no figures");
                n
            })
            .collect();
        assert_eq!(names, FIGURES);
        assert!(FIGURES.contains(&"rt_wakeup_p99_us_cbfly_1khz"));
        assert!(FIGURES.contains(&"rt_wakeup_p99_us_cyclictest_1khz"));
    }

    #[test]
    fn another_rate_changes_only_the_scenarios_control_rate() {
        let dir = std::env::temp_dir().join(format!("cbfly-rt-bench-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(
            scenario_at(1000, &dir).unwrap(),
            crate::cli::default_scenario()
        );
        let p = scenario_at(4000, &dir).unwrap();
        let s = crate::scenario::Scenario::load(&p).unwrap();
        assert_eq!(s.file.run.control_rate_hz, 4000.0);
        assert!((s.dt_s - 2.5e-4).abs() < 1e-12);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_slow_tick_is_put_down_to_the_stage_that_took_most_of_it() {
        let t = fwlog::SlowTick {
            tick: 1,
            at_ns: 0,
            late_ns: 0,
            wall_ns: 100,
            cpu_ns: 90,
            decode_ns: 10,
            autopilot_ns: 20,
            clients_ns: 0,
            housekeeping_ns: 70,
        };
        assert_eq!(main_stage(&t), "housekeeping");
        let t = fwlog::SlowTick {
            decode_ns: 80,
            housekeeping_ns: 5,
            ..t
        };
        assert_eq!(main_stage(&t), "decode");
    }

    #[test]
    fn counts_below_a_bound_exclude_the_bound_and_the_overflow() {
        let h = LatencyHistogram::from_counts(10, [(1, 2), (4, 3), (5, 1)], 7, 99_000);
        assert_eq!(count_below(&h, 5), 5);
        assert_eq!(count_below(&h, 100), 6);
    }
}
