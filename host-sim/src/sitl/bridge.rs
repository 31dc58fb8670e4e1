//! `cbfly-sim run` over SITL: flies a scenario against a real firmware over a MAVLink link,
//! following PX4's simulator interface (docs/architecture.md §3), from the scenario's initial
//! state to its end.
//!
//! 1. **Connect** ([`super::process`]): open the simulator link and start the firmware (this
//!    executable's `firmware --sim SPEC --no-clients`, or an external one, or a thread).
//! 2. **Set-up** ([`super::setup`]), before t = 0: handshake, parameters, fence, a sensor set
//!    at t = −dt, ARM and AUTO.MISSION.
//! 3. **Run** ([`super::step`]): every control period the shared stepping core (sensors, the
//!    firmware's answer, the record, the plant step). In lockstep it waits for the answer
//!    stamped with the step's time, with this thread and a firmware of ours pinned to two
//!    different CPUs for the run ([`Running::pin_apart`]: the waits spin, which pays only
//!    while each side has its own CPU); in real time the plant steps on the wall clock
//!    (`start + k·dt`) with the latest answer, and steps that start more than a period late
//!    are counted.
//!
//! Every frame either way goes into flight.tlog. If the firmware stops answering (its process
//! exits, or no actuator message for [`FIRMWARE_TIMEOUT`]), the run stops with an error and
//! the records so far.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cbfly_link::geo::LocalFrame;
use cbfly_link::transport::TransportSpec;

use super::link::{Link, SitlError};
use super::plant::SitlPlant;
use super::process::{connect, ClientLinks, Running, SpawnArgs};
use super::setup;
use super::step::{Answer, Stepper};
use crate::closed_loop::Record;
use crate::scenario::Scenario;
use crate::tlog::TlogWriter;

pub use super::link::SIM_HEADER;
pub use super::process::Firmware;
pub use super::step::{FirmwareReport, FIRMWARE_TIMEOUT, T0_US};

/// How to run.
#[derive(Debug, Clone)]
pub struct SitlOptions {
    /// The simulator's link (ignored for [`Firmware::InProcess`]).
    pub link: Option<TransportSpec>,
    /// Where the firmware runs.
    pub firmware: Firmware,
    /// Wall-clock mode instead of lockstep.
    pub realtime: bool,
    /// Print the firmware's messages.
    pub verbose: bool,
    /// Testing aid: every this many ticks, send the firmware four bad frames (garbage, a wrong
    /// checksum, a truncated frame, an unknown message id) before the sensors. They are not
    /// written to flight.tlog.
    pub inject_faults_every: Option<u64>,
}

/// A SITL run's result: the records (possibly cut short) and what went wrong, if anything.
#[derive(Debug, Clone, Default)]
pub struct SitlRun {
    /// One per tick flown.
    pub records: Vec<Record>,
    /// The firmware's counters.
    pub report: FirmwareReport,
    /// Set when the run stopped early.
    pub error: Option<String>,
    /// Wall time of the run phase alone (every tick from t = 0, without the connection and
    /// the set-up) \[s\]; `None` when the set-up failed.
    pub stepping_s: Option<f64>,
    /// Every tick's round trip, when [`run_probed`] was asked for them \[ns\] (see
    /// [`Stepper::record_round_trips`]).
    pub round_trips_ns: Vec<u32>,
}

/// The flight.tlog write buffer: a write(2) every few hundred ticks, not every dozen.
const TLOG_BUFFER_BYTES: usize = 1 << 20;

/// Runs `s` over SITL and returns its records; `Err` when the run could not start at all.
pub fn run(
    s: &Scenario,
    opts: &SitlOptions,
    tlog_path: &Path,
    progress: &mut dyn FnMut(f64),
) -> Result<SitlRun, String> {
    run_probed(s, opts, tlog_path, progress, false)
}

/// [`run`], also timing every tick's round trip when `round_trips` (for the benchmarks).
pub fn run_probed(
    s: &Scenario,
    opts: &SitlOptions,
    tlog_path: &Path,
    progress: &mut dyn FnMut(f64),
    round_trips: bool,
) -> Result<SitlRun, String> {
    let params =
        super::params::firmware_params(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
    let tlog = File::create(tlog_path)
        .map(|f| TlogWriter::new(BufWriter::with_capacity(TLOG_BUFFER_BYTES, f)))
        .map_err(|e| format!("{}: {e}", tlog_path.display()))?;
    let spawn = SpawnArgs {
        realtime: opts.realtime,
        verbose: opts.verbose,
        clients: ClientLinks::None,
        signing_key: None,
        counters_out: None,
    };
    let conn = if opts.firmware == Firmware::Inline {
        super::inline::connection(&params)?
    } else {
        connect(opts.link.as_ref(), &opts.firmware, &spawn)?
    };
    let mut running = conn.running;
    // Nothing stops a scenario run but its end.
    let never = Arc::new(AtomicBool::new(false));
    let mut link = Link::new(conn.transport, conn.datagram, tlog, never);
    let mut plant = SitlPlant::new(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
    let home = LocalFrame::px4_sitl();
    let answer = if opts.realtime {
        Answer::Latest
    } else {
        Answer::Matching
    };
    let inject = opts.inject_faults_every.filter(|_| !opts.realtime);
    let mut stepper = Stepper::new(s, home, answer, inject)?;

    let set_up = setup::handshake(&mut link, &mut running)
        .and_then(|()| setup::upload_params(&mut link, &mut running, &params))
        .and_then(|()| setup::upload_fence(s, &mut link, &mut running, &home))
        .and_then(|()| {
            setup::first_tick(&mut link, &mut running, &mut stepper, &plant, opts.realtime)
        })
        .and_then(|()| setup::arm_and_start_mission(&mut link, &mut running));
    if let Err(e) = set_up {
        link.flush_tlog().ok();
        return Err(e.to_string());
    }

    let mut out = SitlRun::default();
    out.records.reserve(s.ticks + 1);
    if round_trips {
        stepper.record_round_trips(s.ticks + 1);
    }
    // Lockstep: the firmware and this thread on two different CPUs (Running::pin_apart).
    let pinned = (!opts.realtime).then(|| running.pin_apart()).flatten();
    let started = Instant::now();
    let r = if opts.realtime {
        fly_realtime(
            s,
            &mut link,
            &mut running,
            &mut plant,
            &mut stepper,
            &mut out,
            progress,
        )
    } else {
        fly_lockstep(
            s,
            &mut link,
            &mut running,
            &mut plant,
            &mut stepper,
            &mut out,
            progress,
        )
    };
    out.stepping_s = Some(started.elapsed().as_secs_f64());
    drop(pinned);
    if let Err(e) = r {
        out.error = Some(e.to_string());
    }
    out.round_trips_ns = stepper.take_round_trips_ns();
    out.report = stepper.report;
    out.report.sim_link_errors = link.parse_errors();
    link.flush_tlog()?;
    Ok(out)
}

/// Progress is reported about a hundred times over the run.
fn progress_every(s: &Scenario) -> usize {
    (s.ticks / 100).max(1)
}

fn fly_lockstep(
    s: &Scenario,
    link: &mut Link,
    running: &mut Running,
    plant: &mut SitlPlant,
    stepper: &mut Stepper<'_>,
    out: &mut SitlRun,
    progress: &mut dyn FnMut(f64),
) -> Result<(), SitlError> {
    let (n, every) = (s.ticks, progress_every(s));
    for k in 0..=n {
        out.records
            .push(stepper.step(k as u64, link, running, plant)?);
        if k % every == 0 {
            progress(k as f64 / n.max(1) as f64);
        }
    }
    Ok(())
}

fn fly_realtime(
    s: &Scenario,
    link: &mut Link,
    running: &mut Running,
    plant: &mut SitlPlant,
    stepper: &mut Stepper<'_>,
    out: &mut SitlRun,
    progress: &mut dyn FnMut(f64),
) -> Result<(), SitlError> {
    let (n, every) = (s.ticks, progress_every(s));
    let period = Duration::from_secs_f64(s.dt_s);
    let start = Instant::now();
    let (mut late_steps, mut max_late_us) = (0u32, 0.0f64);
    for k in 0..=n {
        let due = start + period.mul_f64(k as f64);
        let now = Instant::now();
        if now < due {
            std::thread::sleep(due - now);
        }
        let late = Instant::now().saturating_duration_since(due);
        max_late_us = max_late_us.max(late.as_secs_f64() * 1e6);
        if late > period {
            late_steps += 1;
        }
        let r = stepper.step(k as u64, link, running, plant);
        stepper.report.sim_late_steps = late_steps;
        stepper.report.sim_max_late_us = max_late_us;
        out.records.push(r?);
        if k % every == 0 {
            progress(k as f64 / n.max(1) as f64);
        }
    }
    Ok(())
}
