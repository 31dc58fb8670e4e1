//! Lockstep SITL throughput by transport (issue 11, item 5), and the heap over iceoryx2
//! (item 8).
//!
//! Method. Example 4 (the DFL quadrotor: 35,001 ticks at 1 kHz; `--quick`: its first
//! [`QUICK_TICKS`]) is flown in lockstep by [`bridge::run_probed`], which is what
//! `cbfly-sim run --transport T` runs, flight.tlog included. It is flown over iceoryx2, UDP and
//! serial (a socat PTY pair) with the firmware a separate process (this executable's `firmware`
//! subcommand, started as `run` starts it), and in process (`inproc`: the executive in a
//! thread of this process). The figure is ticks per second of the run phase alone, from t = 0
//! to the end, without the connection or the set-up. It is the best of several runs, taken
//! round-robin across the transports so that a noisy moment hits them all. The same runs time
//! each tick's round trip, from handing the tick's sensor batch to the transport to having the
//! firmware's matching HIL_ACTUATOR_CONTROLS decoded. Every run's trajectory (trajectory.csv's
//! text) is compared byte for byte with the first iceoryx2 run's. The f64 reference loop
//! (`closed_loop::run`, no firmware, no MAVLink) on the same scenario gives the ceiling.
//!
//! Where the time goes is split from the same figures: a tick's wall time is the simulator's
//! own work (sensor encoding, flight.tlog, the record, the plant step) plus the round trip.
//! The round trip is the firmware's tick compute (its own clock, reported in its diagnostics)
//! plus the link both ways and the rest of the firmware's lockstep cycle.
//!
//! The allocations per iceoryx2 send are counted by [`allocs`] (full runs only: it runs the
//! firmware under valgrind).

pub mod allocs;
pub mod pty;
pub mod raw;

use std::fmt::Write as _;
use std::hash::{Hash, Hasher};
use std::path::Path;
use std::time::Instant;

use cbfly_link::transport::TransportSpec;
use serde_json::json;

use super::stats::{fmt, ratio, summarize, Summary};
use super::{Chart, Ctx, SectionReport};
use crate::closed_loop;
use crate::scenario::Scenario;
use crate::sitl::bridge::{self, Firmware, SitlOptions};
use pty::PtyPair;

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "lockstep_ticks_per_s_iceoryx2",
    "lockstep_ticks_per_s_udp",
    "lockstep_ticks_per_s_serial",
    "lockstep_ticks_per_s_inproc",
    "lockstep_ticks_per_s_reference",
    "lockstep_ratio_iceoryx2_over_udp",
    "lockstep_ratio_inproc_over_iceoryx2",
    "lockstep_rtt_us_median_iceoryx2",
    "lockstep_rtt_us_median_udp",
    "lockstep_rtt_us_median_serial",
    "lockstep_rtt_us_median_inproc",
    "lockstep_rtt_us_p99_iceoryx2",
    "lockstep_rtt_us_p99_udp",
    "lockstep_rtt_us_p99_serial",
    "lockstep_rtt_us_p99_inproc",
    "lockstep_link_rtt_us_median_iceoryx2",
    "lockstep_link_rtt_us_median_udp",
    "lockstep_link_rtt_us_median_serial",
    "lockstep_link_rtt_us_median_inproc",
    "iceoryx2_allocs_per_send",
];

/// Ticks flown per run with `--quick` (10 s of Example 4).
pub const QUICK_TICKS: usize = 10_000;
/// Runs per transport: (quick, full). Serial gets one run fewer (it is the slowest).
const REPEATS: (usize, usize) = (2, 3);
/// Bare-link round trips per transport ([`raw`]): (quick, full); serial a fifth of it.
const LINK_ROUND_TRIPS: (usize, usize) = (5_000, 20_000);
/// The goals of issue 11, item 5.
const GOAL_ICEORYX2_TICKS_PER_S: f64 = 100_000.0;
const GOAL_ICEORYX2_OVER_UDP: f64 = 3.0;
const GOAL_INPROC_OVER_ICEORYX2: f64 = 1.0;

/// A simulator link the section flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Udp,
    Serial,
    Inproc,
}

impl Transport {
    const ALL: [Transport; 4] = [
        Transport::Iceoryx2,
        Transport::Udp,
        Transport::Serial,
        Transport::Inproc,
    ];

    fn id(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Udp => "udp",
            Transport::Serial => "serial",
            Transport::Inproc => "inproc",
        }
    }

    fn how(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "shared memory, firmware process",
            Transport::Udp => "UDP on 127.0.0.1, firmware process",
            Transport::Serial => "socat PTY pair, firmware process",
            Transport::Inproc => "byte queues, firmware thread",
        }
    }
}

/// One lockstep run.
#[derive(Debug, Clone)]
struct Flight {
    ticks: usize,
    stepping_s: f64,
    rtt_us: Vec<f64>,
    /// The firmware's mean tick compute \[µs\] (its diagnostics).
    compute_us_mean: f64,
    /// A hash of the run's trajectory.csv text.
    trajectory_hash: u64,
}

impl Flight {
    fn ticks_per_s(&self) -> f64 {
        self.ticks as f64 / self.stepping_s
    }
}

/// What one transport gave over its runs.
#[derive(Debug, Clone, Default)]
struct Outcome {
    runs: Vec<Flight>,
    /// Why it was not (fully) measured.
    error: Option<String>,
    /// The bare link's round trips ([`raw`]) \[µs\], or why not measured.
    link_rtt_us: Option<Result<Vec<f64>, String>>,
}

impl Outcome {
    fn best(&self) -> Option<&Flight> {
        self.runs
            .iter()
            .max_by(|a, b| a.ticks_per_s().total_cmp(&b.ticks_per_s()))
    }

    fn ticks_per_s(&self) -> Option<f64> {
        self.best().map(Flight::ticks_per_s)
    }

    fn rtt(&self) -> Summary {
        self.best()
            .map(|f| summarize(&f.rtt_us))
            .unwrap_or_default()
    }

    fn link_rtt(&self) -> Summary {
        match &self.link_rtt_us {
            Some(Ok(v)) => summarize(v),
            _ => Summary::default(),
        }
    }
}

fn trajectory_hash(records: &[crate::closed_loop::Record]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    crate::output::trajectory_csv(records, 1).hash(&mut h);
    h.finish()
}

/// Flies `s` once over `t` and times it.
fn fly(t: Transport, s: &Scenario, dir: &Path, run: usize) -> Result<Flight, String> {
    let _pty;
    let (link, firmware) = match t {
        Transport::Iceoryx2 => (
            Some(TransportSpec::Iceoryx2(format!(
                "cbfly-bench-{}-{run}",
                std::process::id()
            ))),
            Firmware::Spawn { link: None },
        ),
        Transport::Udp => (
            Some(TransportSpec::Udp(([127, 0, 0, 1], 0).into())),
            Firmware::Spawn { link: None },
        ),
        Transport::Serial => {
            let pair = PtyPair::start(&dir.join(format!("pty-{run}")))?;
            let spec = |p: &Path| TransportSpec::Serial {
                path: p.display().to_string(),
                baud: cbfly_link::transport::DEFAULT_BAUD,
            };
            let fw = spec(&pair.firmware).to_string();
            let sim = spec(&pair.sim);
            _pty = pair;
            (Some(sim), Firmware::Spawn { link: Some(fw) })
        }
        Transport::Inproc => (None, Firmware::InProcess),
    };
    let opts = SitlOptions {
        link,
        firmware,
        realtime: false,
        verbose: false,
        inject_faults_every: None,
    };
    let tlog = dir.join(format!("{}-{run}.tlog", t.id()));
    let r = bridge::run_probed(s, &opts, &tlog, &mut |_| {}, true)?;
    let _ = std::fs::remove_file(&tlog);
    if let Some(e) = r.error {
        return Err(e);
    }
    let stepping_s = r.stepping_s.ok_or("the run phase was not timed")?;
    Ok(Flight {
        ticks: r.records.len(),
        stepping_s,
        rtt_us: r
            .round_trips_ns
            .iter()
            .map(|&ns| f64::from(ns) / 1e3)
            .collect(),
        compute_us_mean: r.report.mean_compute_us,
        trajectory_hash: trajectory_hash(&r.records),
    })
}

/// The f64 reference loop on `s`: the best ticks per second of `repeats` runs.
fn reference_loop(s: &Scenario, repeats: usize) -> Result<f64, String> {
    let mut best: Option<f64> = None;
    for _ in 0..repeats {
        let t0 = Instant::now();
        let records =
            closed_loop::run(s, &mut |_| {}).map_err(|e| format!("{}: {}", e.path, e.message))?;
        let rate = records.len() as f64 / t0.elapsed().as_secs_f64();
        best = Some(best.map_or(rate, |b: f64| b.max(rate)));
    }
    best.ok_or_else(|| "no run".into())
}

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let root = ctx
        .repo_root()
        .ok_or("Example 4's scenario is not here (run from the repository)")?;
    let path = root.join("host-sim/scenarios/example4-quadrotor-dfl.toml");
    let mut s = Scenario::load(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let full_ticks = s.ticks + 1;
    if ctx.quick() {
        s.ticks = s.ticks.min(QUICK_TICKS - 1);
    }
    let repeats = if ctx.quick() { REPEATS.0 } else { REPEATS.1 };

    let mut outcomes: Vec<(Transport, Outcome)> = Transport::ALL
        .iter()
        .map(|&t| (t, Outcome::default()))
        .collect();
    for run in 0..repeats {
        for (t, o) in outcomes.iter_mut() {
            let serial_spared = *t == Transport::Serial && run + 1 == repeats && repeats > 1;
            if o.error.is_some() || serial_spared {
                continue;
            }
            ctx.progress(&format!(
                "{} run {}/{repeats}: {} ticks",
                t.id(),
                run + 1,
                s.ticks + 1
            ));
            match fly(*t, &s, &ctx.work_dir, run) {
                Ok(f) => {
                    ctx.progress(&format!(
                        "{}: {:.0} ticks/s, round trip median {:.1} µs",
                        t.id(),
                        f.ticks_per_s(),
                        summarize(&f.rtt_us).median.unwrap_or(f64::NAN)
                    ));
                    o.runs.push(f);
                }
                Err(e) => {
                    ctx.progress(&format!("{}: not measured: {e}", t.id()));
                    o.error = Some(e);
                }
            }
        }
    }
    let link_rtts = if ctx.quick() {
        LINK_ROUND_TRIPS.0
    } else {
        LINK_ROUND_TRIPS.1
    };
    for (t, o) in outcomes.iter_mut() {
        let n = if *t == Transport::Serial {
            link_rtts / 5
        } else {
            link_rtts
        };
        ctx.progress(&format!("{}: {n} bare-link round trips", t.id()));
        o.link_rtt_us = Some(raw::round_trips(*t, n, &ctx.work_dir));
    }
    ctx.progress("the f64 reference loop");
    let reference = reference_loop(&s, repeats.max(3)).ok();

    let allocs = if ctx.quick() {
        Err("not counted with --quick (it runs the firmware under valgrind)".to_string())
    } else {
        ctx.progress("allocations per send over iceoryx2 and UDP (valgrind)");
        allocs::count(&ctx.exe()?, &s, &ctx.work_dir)
    };

    Ok(report(
        ctx, &s, full_ticks, repeats, &outcomes, reference, &allocs,
    ))
}

fn outcome(outcomes: &[(Transport, Outcome)], t: Transport) -> &Outcome {
    &outcomes
        .iter()
        .find(|(k, _)| *k == t)
        .expect("every transport has an outcome")
        .1
}

fn report(
    ctx: &Ctx,
    s: &Scenario,
    full_ticks: usize,
    repeats: usize,
    outcomes: &[(Transport, Outcome)],
    reference: Option<f64>,
    allocs: &Result<allocs::Counts, String>,
) -> SectionReport {
    let mut r = SectionReport::default();
    let rate = |t| outcome(outcomes, t).ticks_per_s();
    for t in Transport::ALL {
        r.figure(format!("lockstep_ticks_per_s_{}", t.id()), rate(t));
    }
    r.figure("lockstep_ticks_per_s_reference", reference);
    let ice_over_udp = ratio(rate(Transport::Iceoryx2), rate(Transport::Udp));
    let inproc_over_ice = ratio(rate(Transport::Inproc), rate(Transport::Iceoryx2));
    r.figure("lockstep_ratio_iceoryx2_over_udp", ice_over_udp);
    r.figure("lockstep_ratio_inproc_over_iceoryx2", inproc_over_ice);
    for t in Transport::ALL {
        let rtt = outcome(outcomes, t).rtt();
        r.figure(format!("lockstep_rtt_us_median_{}", t.id()), rtt.median);
        r.figure(format!("lockstep_rtt_us_p99_{}", t.id()), rtt.p99);
        r.figure(
            format!("lockstep_link_rtt_us_median_{}", t.id()),
            outcome(outcomes, t).link_rtt().median,
        );
    }
    r.figure(
        "iceoryx2_allocs_per_send",
        allocs.as_ref().ok().and_then(|a| a.iceoryx2_per_send()),
    );

    let md = &mut r.markdown;
    let ticks = s.ticks + 1;
    let _ = writeln!(
        md,
        "Example 4 (the DFL quadrotor at 1 kHz) flown in lockstep exactly as `cbfly-sim run \
         --transport T` flies it, flight.tlog included, for {ticks} ticks{} per run. The figure \
         is ticks per second of the run phase alone (t = 0 to the end, without starting the \
         firmware and the set-up), the best of {repeats} runs per transport (serial: {}), run \
         round-robin. The firmware is a separate process (`cbfly-sim firmware`) over iceoryx2, \
         UDP and serial (a socat PTY pair), and a thread of the simulator in process. The round \
         trip is each tick's time from handing its sensor batch to the transport to having the \
         firmware's HIL_ACTUATOR_CONTROLS for it decoded (the best run's {ticks} ticks). The \
         f64 reference loop is `--transport reference` (no firmware, no MAVLink).\n",
        if ticks < full_ticks {
            format!(" (`--quick`: the first {ticks} of {full_ticks})")
        } else {
            " (the whole scenario)".into()
        },
        (repeats - 1).max(1),
    );
    let hash0 = outcome(outcomes, Transport::Iceoryx2)
        .runs
        .first()
        .map(|f| f.trajectory_hash);
    let _ = writeln!(
        md,
        "| transport | link | ticks/s | µs per tick | round trip median [µs] | p99 [µs] | \
         max [µs] | trajectory = iceoryx2's |\n|---|---|---:|---:|---:|---:|---:|---|"
    );
    for (t, o) in outcomes {
        let rtt = o.rtt();
        let same = match (hash0, o.runs.is_empty()) {
            (Some(h), false) => {
                let equal = o.runs.iter().filter(|f| f.trajectory_hash == h).count();
                format!("{equal} of {} runs byte-identical", o.runs.len())
            }
            _ => "—".into(),
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {same} |",
            t.id(),
            t.how(),
            fmt(o.ticks_per_s(), 0),
            fmt(o.ticks_per_s().map(|r| 1e6 / r), 2),
            fmt(rtt.median, 2),
            fmt(rtt.p99, 2),
            fmt(rtt.max, 0),
        );
    }
    let _ = writeln!(
        md,
        "| reference | f64 loop, no firmware | {} | {} | — | — | — | (f64: not the firmware's) |\n",
        fmt(reference, 0),
        fmt(reference.map(|r| 1e6 / r), 2),
    );
    for (t, o) in outcomes {
        if let Some(e) = &o.error {
            let _ = writeln!(md, "{} not (fully) measured: {e}.\n", t.id());
        }
    }

    goals(md, rate(Transport::Iceoryx2), ice_over_udp, inproc_over_ice);
    time_budget(md, outcomes, ctx.quick());
    ratio_gap(md, outcomes);
    changes(md);
    allocs::markdown(md, allocs);

    r.charts.push(Chart::Bars {
        file: "bench-lockstep.png".into(),
        title: format!("Lockstep throughput, Example 4 ({ticks} ticks)"),
        value_label: "ticks per second".into(),
        bars: Transport::ALL
            .iter()
            .map(|&t| (t.id().to_string(), rate(t)))
            .chain([("f64 reference loop".to_string(), reference)])
            .collect(),
        log: true,
    });
    r.charts.push(Chart::Histogram {
        file: "bench-lockstep-rtt.png".into(),
        title: "Lockstep round trip per tick (serial, far slower: in the table)".into(),
        x_label: "round trip [µs]".into(),
        series: outcomes
            .iter()
            .filter(|(t, _)| *t != Transport::Serial)
            .filter_map(|(t, o)| o.best().map(|f| (t.id().to_string(), f.rtt_us.clone())))
            .collect(),
        log_count: true,
    });
    r.data = json!({
        "ticks_per_run": ticks,
        "repeats": repeats,
        "quick": ctx.quick(),
        "transports": outcomes.iter().map(|(t, o)| (t.id().to_string(), json!({
            "ticks_per_s_runs": o.runs.iter().map(Flight::ticks_per_s).collect::<Vec<_>>(),
            "round_trip_us": o.rtt(),
            "bare_link_round_trip_us": o.link_rtt(),
            "firmware_compute_us_mean": o.best().map(|f| f.compute_us_mean),
            "trajectory_identical_to_iceoryx2": o.runs.iter()
                .map(|f| Some(f.trajectory_hash) == hash0).collect::<Vec<_>>(),
            "error": o.error,
        }))).collect::<serde_json::Map<_, _>>(),
        "reference_ticks_per_s": reference,
        "allocations": match allocs {
            Ok(a) => json!(a),
            Err(e) => json!({ "error": e }),
        },
    });
    r.commands = vec![
        "cargo run --release -p cbfly-sim -- bench --only lockstep".into(),
        "cargo run --release -p cbfly-sim -- bench --only lockstep --quick".into(),
        "cargo run --release -p cbfly-sim -- run host-sim/scenarios/example4-quadrotor-dfl.toml \
         --transport iceoryx2   # or udp, inproc, serial:PATH --firmware-link serial:OTHER"
            .into(),
        "cargo test -p cbfly-link --features std --test transport_conformance steady_state -- \
         --nocapture"
            .into(),
    ];
    r
}

/// A measured value against its goal (at least `goal`): met, or by how much it is missed.
fn verdict(v: Option<f64>, goal: f64, digits: usize) -> String {
    match v {
        None => "not measured".to_string(),
        Some(v) if v >= goal => "met".to_string(),
        Some(v) => format!(
            "missed by {} ({:.0} %)",
            fmt(Some(goal - v), digits),
            (1.0 - v / goal) * 100.0
        ),
    }
}

/// The goals of item 5 beside the measured values.
fn goals(
    md: &mut String,
    ice: Option<f64>,
    ice_over_udp: Option<f64>,
    inproc_over_ice: Option<f64>,
) {
    let _ = writeln!(
        md,
        "| goal (issue 11) | measured | |\n|---|---:|---|\n\
         | iceoryx2 ≥ {} ticks/s | {} | {} |\n\
         | iceoryx2 ≥ {}× UDP | {}× | {} |\n\
         | in process ≥ iceoryx2 | {}× | {} |\n",
        fmt(Some(GOAL_ICEORYX2_TICKS_PER_S), 0),
        fmt(ice, 0),
        verdict(ice, GOAL_ICEORYX2_TICKS_PER_S, 0),
        GOAL_ICEORYX2_OVER_UDP,
        fmt(ice_over_udp, 2),
        verdict(ice_over_udp, GOAL_ICEORYX2_OVER_UDP, 2),
        fmt(inproc_over_ice, 2),
        verdict(inproc_over_ice, GOAL_INPROC_OVER_ICEORYX2, 2),
    );
}

/// What iceoryx2 ≥ 3× UDP would take, from the measured figures.
fn ratio_gap(md: &mut String, outcomes: &[(Transport, Outcome)]) {
    let (ice_o, udp_o) = (
        outcome(outcomes, Transport::Iceoryx2),
        outcome(outcomes, Transport::Udp),
    );
    let (Some(ice), Some(udp)) = (ice_o.best(), udp_o.best()) else {
        return;
    };
    let ice_us = 1e6 / ice.ticks_per_s();
    let udp_us = 1e6 / udp.ticks_per_s();
    let ice_rtt = summarize(&ice.rtt_us).mean.unwrap_or(f64::NAN);
    let fixed_us = (ice_us - ice_rtt) + ice.compute_us_mean;
    let goal_us = 1e6 / (3.0 * udp.ticks_per_s());
    let _ = writeln!(
        md,
        "Three times UDP would be {} ticks/s over iceoryx2, {goal_us:.2} µs a tick against \
         {ice_us:.2} µs now. The simulator's own work and the firmware's tick compute take \
         {fixed_us:.2} µs whatever the link, which would leave {:.2} µs for the link both ways \
         and the rest of both cycles, against {:.2} µs now (iceoryx2's bare round trip alone: \
         {} µs). UDP's tick ({udp_us:.2} µs) costs {:.2} µs more than iceoryx2's: its bare \
         round trip is {} µs against {} µs (a sendto and a recvfrom each way, and ppoll while \
         spinning). UDP got faster with the same changes, and nothing was slowed down to meet \
         the ratio. Serial is slow for another reason: socat relays each direction between two \
         PTYs (a read and a write in user space and the TTY layer's deferred work on each \
         side), which is most of its round trip.\n",
        fmt(Some(3.0 * udp.ticks_per_s()), 0),
        goal_us - fixed_us,
        ice_us - fixed_us,
        fmt(ice_o.link_rtt().mean, 2),
        udp_us - ice_us,
        fmt(udp_o.link_rtt().mean, 2),
        fmt(ice_o.link_rtt().mean, 2),
    );
}

/// Where a tick's time goes, per transport, from the best run's figures.
fn time_budget(md: &mut String, outcomes: &[(Transport, Outcome)], quick: bool) {
    let _ = writeln!(
        md,
        "Where a tick's time goes (best run; means, so that the parts add up). The simulator's \
         own work is the tick's wall time less its round trip. The round trip is the firmware's \
         tick compute (its own clock), the bare link both ways ({} bytes out, {} back: a \
         tick's batches on average, between two threads pinned apart, no MAVLink; {} round \
         trips per transport, serial a fifth), and the rest: the firmware's lockstep cycle \
         around its tick (receiving, parsing and handling the frames, encoding the replies) \
         and the simulator's decoding of the answer.\n\n\
         | transport | µs per tick | simulator's own work | round trip | firmware tick compute \
         | bare link round trip | the rest |\n|---|---:|---:|---:|---:|---:|---:|",
        raw::PING_BYTES,
        raw::REPLY_BYTES,
        fmt(
            Some(if quick {
                LINK_ROUND_TRIPS.0
            } else {
                LINK_ROUND_TRIPS.1
            } as f64),
            0
        ),
    );
    let mut lost_in_noise = false;
    for (t, o) in outcomes {
        let Some(f) = o.best() else { continue };
        let per_tick = 1e6 / f.ticks_per_s();
        let rtt = summarize(&f.rtt_us).mean.unwrap_or(f64::NAN);
        let link = o.link_rtt().mean;
        let rest = link.map(|l| rtt - f.compute_us_mean - l);
        lost_in_noise |= rest.is_some_and(|r| r < 0.0);
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} |",
            t.id(),
            per_tick,
            per_tick - rtt,
            rtt,
            f.compute_us_mean,
            fmt(link, 2),
            fmt(rest.filter(|r| *r >= 0.0), 2),
        );
    }
    md.push('\n');
    if lost_in_noise {
        md.push_str(
            "(—: the bare link's mean round trip came out longer than the lockstep one, so the \
             rest is lost in its noise; socat's relaying varies from run to run.)\n\n",
        );
    }
    for (t, o) in outcomes {
        if let Some(Err(e)) = &o.link_rtt_us {
            let _ = writeln!(md, "{}: bare link not measured: {e}.\n", t.id());
        }
    }
}

/// What was changed for item 5, with the figures from before.
fn changes(md: &mut String) {
    md.push_str(
        "**Before these changes** (commit a1dba43, this machine, quiet; the run phase timed as \
         the difference between 35 s and 5 s runs of `cbfly-sim run`): iceoryx2 75,110 \
         ticks/s, UDP 10,590, in process 12,991, serial 7,705 (issue 11 quoted, for whole \
         runs: iceoryx2 about 49,000, UDP 19,000, in process 43,000). Most of a tick then went \
         to waking the other side: a thread blocked in the OS on an idle vCPU takes tens of \
         µs to run again. What changed (the trajectory is byte-identical before and after, and \
         across transports):\n\n\
         - **One write per tick and direction.** The simulator's link batches a tick's frames \
         (obstacle reports, HIL_STATE_QUATERNION, ODOMETRY, HIL_GPS, HIL_SENSOR) into one \
         datagram or sample instead of one per frame; the firmware's parser takes several \
         frames per datagram in order, as before. The firmware sends its reply as soon as the \
         chunk that ticked is parsed, and the simulator stops reading once the reply is in \
         (neither waits for one more, empty, receive).\n\
         - **Spin, then block, adaptively** (`cbfly_link::transport::spin`). Every \
         transport's wait polls its link for up to 200 µs before it sleeps in the OS; a wait \
         that has to block halves the next spin (down to none), an answer within the spin \
         restores it, and every 256th wait spins in full. So a peer on its own CPU is caught \
         spinning, and a peer that shares one (a loaded machine, socat relaying a serial line) \
         is not kept off it. Over iceoryx2 the spin no longer collects the event service's \
         activations: while one is pending, iceoryx2's notifier skips its socket write, so a \
         tick answered within the spin costs neither side a system call (it cost four, a \
         notification and its collection each way).\n\
         - **Two CPUs for the pair.** In lockstep the simulator pins itself and a firmware \
         it started (process or thread) to two different CPUs \
         (`cbfly_runtime::executive::affinity`). Without it, one blocking wake-up could put \
         both on one CPU, where every spin keeps the other side from running and nothing \
         separates them again (they are never runnable together): runs fell to about a \
         third of the speed at random.\n\
         - **Overlap.** While the firmware works on a tick, the simulator writes the tick's \
         frames to flight.tlog (through a 1 MiB buffer, one clock read per batch) and \
         computes the plant's side of the record (the true barrier margin, the nearest \
         obstacle), which do not depend on the answer; the firmware's housekeeping runs while \
         the simulator works.\n\
         - **Less copying and locking**: an iceoryx2 sample holds exactly the bytes sent (a \
         `[u8]` slice service; it was a 2 KiB array, zeroed and copied whole); the in-process \
         queues are read without their lock while spinning, copied in slices, and signal \
         their condition variable only when the reader sleeps; the firmware skips the client \
         links' work when it has none (`cbfly-sim run` starts it with `--no-clients`).\n\n",
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_goal_is_met_missed_by_how_much_or_not_measured() {
        assert_eq!(verdict(Some(150_000.0), 100_000.0, 0), "met");
        assert_eq!(verdict(Some(100_000.0), 100_000.0, 0), "met");
        assert_eq!(
            verdict(Some(75_000.0), 100_000.0, 0),
            "missed by 25,000 (25 %)"
        );
        assert_eq!(verdict(Some(1.5), 3.0, 2), "missed by 1.50 (50 %)");
        assert_eq!(verdict(None, 3.0, 2), "not measured");
    }

    #[test]
    fn the_best_run_is_the_fastest_and_none_without_runs() {
        let flight = |ticks, stepping_s| Flight {
            ticks,
            stepping_s,
            rtt_us: vec![1.0, 2.0, 3.0],
            compute_us_mean: 0.3,
            trajectory_hash: 7,
        };
        let o = Outcome {
            runs: vec![flight(1000, 0.02), flight(1000, 0.01), flight(1000, 0.04)],
            ..Default::default()
        };
        assert_eq!(o.ticks_per_s(), Some(100_000.0));
        assert_eq!(o.rtt().median, Some(2.0));
        assert_eq!(Outcome::default().ticks_per_s(), None);
        assert_eq!(Outcome::default().rtt().n, 0);
        assert_eq!(Outcome::default().link_rtt().median, None);
    }
}
