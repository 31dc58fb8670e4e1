//! `cbfly-sim sitl`: the counterpart of PX4's `make px4_sitl`. The firmware and the simulator
//! run until they are told to stop; a ground station or an offboard API flies the vehicle over
//! the firmware's client links.
//!
//! - **Start**: the scenario's quadrotor **landed at PX4 SITL's default home** (local origin,
//!   47.397742° N, 8.545594° E, 488 m; level, at rest, motors stopped) on a ground plane at
//!   z = 0 ([`crate::plant::ground`]), not at the scenario's initial state. The scenario's
//!   obstacles stay where they are: the spheres are reported by the obstacle sensor, the
//!   cylinders uploaded as the fence, as in `cbfly-sim run`.
//! - **Set-up**: the handshake, the scenario's parameters and the fence ([`super::setup`]);
//!   no arming and no mode change. Then the one `ready` line ([`ClientPorts::ready_line`]).
//! - **Loop**: lockstep, paced at the wall clock: every control period dt the stepping core
//!   ([`super::step`]: sensors, the actuator answer with the same stamp, the record, the plant
//!   step), then a sleep until `start + k·dt/speed` (`speed` as PX4_SIM_SPEED_FACTOR). When
//!   behind, it does not sleep and just goes on, so a small lag (scheduling jitter) is made
//!   up; a step that starts more than a period late is counted (`sim_late_steps`), and one
//!   more than [`MAX_CATCH_UP`] late moves the schedule to now, so a stall (a slow firmware)
//!   is never followed by a burst of steps.
//! - **Firmware loss** (docs/reliability.md §4): a started firmware that dies, or any
//!   firmware that does not answer for [`super::step::FIRMWARE_TIMEOUT`], is replaced: a
//!   started one is killed (if still there) and started again, an external one is waited
//!   for; then the set-up is done again (handshake, parameters, fence) and the loop goes on
//!   from the period it stopped at. The plant waits meanwhile, as a lockstep simulator does
//!   for its firmware; the new firmware finds the vehicle where the old one left it, landed
//!   or not. Each replacement is counted (`sitl.firmware_restarts`) and said on stderr.
//!   With `exit_on_firmware_loss`, and always for the firmware on QEMU (whose terminals die
//!   with it), the run ends with an error instead.
//! - **State faults**: `state_fault` passes the state messages through
//!   [`super::faults`].
//! - **Stop**: when the stop flag is set (SIGINT or SIGTERM in the CLI), or after
//!   `duration_s` of simulated time. The firmware gets SIGTERM (SIGKILL after
//!   [`FIRMWARE_STOP_GRACE`]) and is reaped, the link closed; the counters it wrote at exit
//!   (`--counters-out`) go into summary.json as `sitl.firmware_counters` (null when none).
//! - **Records**: the summary accumulates every tick; the trajectory is kept decimated in
//!   bounded memory ([`super::history`]), so a flight of any length can be written out.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use cbfly_link::geo::LocalFrame;
use cbfly_link::transport::TransportSpec;

use super::faults::StateFault;
use super::history::History;
use super::link::{Link, SitlError};
use super::plant::SitlPlant;
use super::process::{connect, spawn_firmware, ClientLinks, Firmware, Running, SpawnArgs};
use super::setup;
use super::step::{Answer, FirmwareReport, Stepper};
use crate::scenario::Scenario;
use crate::summary::{Accumulator, Summary};
use crate::tlog::TlogWriter;

/// The firmware's client links for instance N, as PX4 numbers them (`px4-rc.mavlink`): the
/// offboard/API link binds 14580 + N and sends to 14540 + N (where MAVSDK listens), the
/// ground-station link binds 18570 + N and sends to 14550 (QGroundControl's port, the same for
/// every instance). The firmware opens them; the simulator only names them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientPorts {
    /// The instance.
    pub instance: u16,
    /// The API link's own UDP port.
    pub api_local: u16,
    /// Where the API link sends.
    pub api_remote: u16,
    /// The ground-station link's own UDP port.
    pub gcs_local: u16,
    /// Where the ground-station link sends.
    pub gcs_remote: u16,
}

impl ClientPorts {
    /// The ports of instance `n`.
    pub fn of(n: u16) -> Self {
        Self {
            instance: n,
            api_local: 14580 + n,
            api_remote: 14540 + n,
            gcs_local: 18570 + n,
            gcs_remote: 14550,
        }
    }

    /// The line `cbfly-sim sitl` prints on stdout once the firmware is set up.
    pub fn ready_line(&self) -> String {
        format!(
            "cbfly-sim sitl: ready: offboard/API udp {} -> {}, ground station udp {} -> {} \
             (instance {})",
            self.api_local, self.api_remote, self.gcs_local, self.gcs_remote, self.instance
        )
    }
}

/// The highest instance: its simulator port (4560 + N) stays below the API range and its API
/// ports (14580 + N) below the ground-station range (18570 + N).
pub const MAX_INSTANCE: u16 = 3_989;

/// The simulator link of instance `n` by default: iceoryx2 `cbfly-sitl-N`.
pub fn default_iceoryx2_name(n: u16) -> String {
    format!("cbfly-sitl-{n}")
}

/// The simulator's UDP port of instance `n` by default: 4560 + N (PX4's).
pub fn default_udp_port(n: u16) -> u16 {
    4560 + n
}

/// How to run `cbfly-sim sitl`.
#[derive(Debug, Clone)]
pub struct LiveOptions {
    /// The simulator link.
    pub link: TransportSpec,
    /// A started firmware ([`Firmware::Spawn`]) or one started by hand.
    pub firmware: Firmware,
    /// The instance (client ports, default link names).
    pub instance: u16,
    /// Simulated seconds per wall-clock second (> 0).
    pub speed: f64,
    /// Let the firmware print its messages.
    pub verbose: bool,
    /// The key file a started firmware requires MAVLink 2 signing with on its client links
    /// (`cbfly-fw --signing-key`).
    pub signing_key: Option<std::path::PathBuf>,
    /// Stop after this much simulated time (testing); `None`: until stopped.
    pub duration_s: Option<f64>,
    /// End the run when the firmware dies or goes silent, instead of replacing it.
    pub exit_on_firmware_loss: bool,
    /// Duplicate, reorder or delay the state messages ([`super::faults`]).
    pub state_fault: Option<StateFault>,
    /// Where a started firmware writes its counters when it is stopped (`cbfly-fw
    /// --counters-out`); they are read back into [`LiveRun::firmware_counters`].
    pub counters_out: Option<PathBuf>,
}

/// Why the loop ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum End {
    /// The stop flag was set.
    Stopped,
    /// `duration_s` of simulated time were flown.
    Duration,
    /// The firmware died or went silent, or the link failed.
    Failed(String),
}

/// What a `cbfly-sim sitl` flight leaves.
#[derive(Debug, Clone)]
pub struct LiveRun {
    /// The decimated trajectory.
    pub history: History,
    /// The summary of every tick flown (wall time included).
    pub summary: Summary,
    /// Ticks summarized with a tracking error and as clear (for what was measured).
    pub tracked_records: usize,
    /// Ticks counted as clear.
    pub clear_records: usize,
    /// The firmware's counters and the pacing's lateness.
    pub report: FirmwareReport,
    /// How it ended.
    pub end: End,
    /// The largest height above home the vehicle reached \[m\] (−min z over every tick).
    pub max_height_m: f64,
    /// Ticks the firmware answered while armed.
    pub armed_ticks: u64,
    /// Firmwares that replaced a dead or silent one (module header).
    pub firmware_restarts: u32,
    /// Periods the state-fault stage touched (`None`: no stage).
    pub state_faults_injected: Option<u64>,
    /// The firmware's own counters (`cbfly-fw --counters-out`: each link's dropped frames,
    /// the autopilot's refusals), when it wrote them; `None` when not asked for or not
    /// written (an external firmware, one that was killed).
    pub firmware_counters: Option<serde_json::Value>,
    /// Datagrams on the simulator link that did not come from the firmware (dropped; UDP).
    pub sim_foreign_datagrams: u64,
}

/// How long a started firmware has to exit after SIGTERM (and write its counters).
pub const FIRMWARE_STOP_GRACE: Duration = Duration::from_secs(3);

/// Flies `s` live (module header) until `stop` is set. `on_ready` runs once, after the
/// set-up; `progress` after each step with the simulated time \[s\]. `Err`: the flight
/// could not start (no firmware, a refused set-up); a stop during set-up is not an error.
pub fn run(
    s: &Scenario,
    opts: &LiveOptions,
    tlog_path: &Path,
    stop: Arc<AtomicBool>,
    on_ready: &mut dyn FnMut(),
    progress: &mut dyn FnMut(f64),
) -> Result<LiveRun, String> {
    if !(opts.speed > 0.0 && opts.speed.is_finite()) {
        return Err(format!("speed {}: must be positive and finite", opts.speed));
    }
    let mut plant =
        SitlPlant::landed_at_home(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
    let params =
        super::params::firmware_params(s).map_err(|e| format!("{}: {}", e.path, e.message))?;
    let tlog =
        TlogWriter::create(tlog_path).map_err(|e| format!("{}: {e}", tlog_path.display()))?;
    let spawn = SpawnArgs {
        realtime: false,
        verbose: opts.verbose,
        clients: ClientLinks::Instance(opts.instance),
        signing_key: opts.signing_key.clone(),
        counters_out: opts.counters_out.clone(),
    };
    // A file left by an earlier run must not pass for this one's.
    if let Some(p) = &opts.counters_out {
        let _ = std::fs::remove_file(p);
    }
    let conn = connect(Some(&opts.link), &opts.firmware, &spawn)?;
    let firmware_link = conn.firmware_link;
    // The firmware on QEMU's client links (PX4's UDP ports), open until the run ends.
    let client_bridges = conn.client_bridges;
    let mut running = conn.running;
    let mut link = Link::new(conn.transport, conn.datagram, tlog, stop);
    let home = LocalFrame::px4_sitl();
    let mut stepper = Stepper::new(s, home, Answer::Matching, None)?;
    if let Some(f) = opts.state_fault {
        stepper.inject_state_fault(f);
    }
    let mut firmware_restarts = 0u32;
    let mut started = Instant::now();
    let mut acc = Accumulator::new(s);
    let mut history = History::new(s.csv_every);
    let mut max_height_m = f64::NEG_INFINITY;
    let mut armed_ticks = 0u64;

    let set_up = setup::handshake(&mut link, &mut running)
        .and_then(|()| setup::upload_params(&mut link, &mut running, &params))
        .and_then(|()| setup::upload_fence(s, &mut link, &mut running, &home));
    let end = match set_up {
        Err(SitlError::Failed(e)) if !link.stop_requested() => {
            link.flush_tlog().ok();
            return Err(e);
        }
        Err(_) => End::Stopped,
        Ok(()) => {
            on_ready();
            // The summary's wall time is the loop's.
            started = Instant::now();
            let max_k = opts.duration_s.map(|d| (d / s.dt_s).round() as u64);
            let period_s = s.dt_s / opts.speed;
            let mut pace = Pacing::new(period_s);
            let mut k = 0u64;
            loop {
                if link.stop_requested() {
                    break End::Stopped;
                }
                if max_k.is_some_and(|n| k > n) {
                    break End::Duration;
                }
                match stepper.step(k, &mut link, &mut running, &mut plant) {
                    Ok(rec) => {
                        max_height_m = max_height_m.max(-rec.pos_ned_m[2]);
                        acc.push(&rec);
                        history.push(rec);
                        if stepper.armed() == Some(true) {
                            armed_ticks += 1;
                        }
                    }
                    Err(SitlError::Stopped) => break End::Stopped,
                    // The firmware dies with us on a terminal's Ctrl-C: not a failure then.
                    Err(SitlError::Failed(_)) if link.stop_requested() => break End::Stopped,
                    Err(SitlError::Failed(e)) if opts.exit_on_firmware_loss => {
                        break End::Failed(e)
                    }
                    // A new QEMU would have new terminals, and the link and bridges are
                    // opened on the old ones: the run ends instead.
                    Err(SitlError::Failed(e)) if matches!(opts.firmware, Firmware::Qemu { .. }) => {
                        break End::Failed(format!("{e} (the firmware on QEMU is not restarted)"))
                    }
                    Err(SitlError::Failed(e)) => {
                        eprintln!("cbfly-sim sitl: {e}: waiting for a firmware");
                        let again = replace_firmware(&mut running, &firmware_link, &spawn)
                            .map_err(SitlError::Failed)
                            .and_then(|()| setup::handshake(&mut link, &mut running))
                            .and_then(|()| setup::upload_params(&mut link, &mut running, &params))
                            .and_then(|()| setup::upload_fence(s, &mut link, &mut running, &home));
                        match again {
                            Ok(()) => {
                                firmware_restarts += 1;
                                eprintln!(
                                    "cbfly-sim sitl: a firmware is back (restart \
                                     {firmware_restarts}) at t = {:.3} s",
                                    k as f64 * s.dt_s
                                );
                                pace.wait(k, &link);
                                continue;
                            }
                            Err(SitlError::Stopped) => break End::Stopped,
                            Err(SitlError::Failed(_)) if link.stop_requested() => {
                                break End::Stopped
                            }
                            Err(SitlError::Failed(e)) => break End::Failed(e),
                        }
                    }
                }
                progress(k as f64 * s.dt_s);
                k += 1;
                pace.wait(k, &link);
                stepper.report.sim_late_steps = pace.late_steps;
                stepper.report.sim_max_late_us = pace.max_late_us;
            }
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    let mut report = stepper.report;
    report.sim_link_errors = link.parse_errors();
    let sim_foreign_datagrams = link.foreign_datagrams();
    let flushed = link.flush_tlog();
    // The firmware is stopped (SIGTERM: it writes its counters) and reaped, the link closed,
    // before the outputs are written.
    running.stop(FIRMWARE_STOP_GRACE);
    drop(running);
    drop(client_bridges);
    drop(link);
    flushed?;
    let firmware_counters = opts.counters_out.as_ref().and_then(|p| {
        let text = std::fs::read_to_string(p).ok()?;
        serde_json::from_str::<serde_json::Value>(&text).ok()
    });
    Ok(LiveRun {
        summary: acc.finish(wall_s),
        tracked_records: acc.tracked_records(),
        clear_records: acc.clear_records(),
        history,
        report,
        end,
        // (+ 0.0: a vehicle that never left the ground reached 0 m, not −0 m.)
        max_height_m: if max_height_m.is_finite() {
            max_height_m + 0.0
        } else {
            f64::NAN
        },
        armed_ticks,
        firmware_restarts,
        state_faults_injected: stepper.state_faults_injected(),
        firmware_counters,
        sim_foreign_datagrams,
    })
}

/// Makes way for a new firmware after a loss: a started one is killed and reaped (if it is
/// still there) and started again on `firmware_link`; an external one is left to come back
/// by itself (the handshake waits for it).
fn replace_firmware(
    running: &mut Running,
    firmware_link: &str,
    spawn: &SpawnArgs,
) -> Result<(), String> {
    if let Running::Process(_) = running {
        // The old process is killed and reaped when it is replaced.
        *running = Running::External;
        *running = Running::Process(spawn_firmware(firmware_link, spawn)?);
    }
    Ok(())
}

/// The most the loop catches up without sleeping: further behind, the schedule restarts.
pub const MAX_CATCH_UP: Duration = Duration::from_millis(50);

/// The wall-clock schedule of the loop: step k starts at `anchor + (k − k_anchor)·period`.
struct Pacing {
    period: Duration,
    anchor: Instant,
    anchor_k: u64,
    late_steps: u32,
    max_late_us: f64,
}

impl Pacing {
    fn new(period_s: f64) -> Self {
        Self {
            period: Duration::from_secs_f64(period_s),
            anchor: Instant::now(),
            anchor_k: 0,
            late_steps: 0,
            max_late_us: 0.0,
        }
    }

    /// Sleeps until step `k` is due (waking early when a stop is asked for); when behind,
    /// returns at once, and more than [`MAX_CATCH_UP`] behind moves the schedule to now.
    fn wait(&mut self, k: u64, link: &Link) {
        let due = self.anchor + self.period.mul_f64((k - self.anchor_k) as f64);
        loop {
            let now = Instant::now();
            if now >= due || link.stop_requested() {
                break;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(50)));
        }
        let late = Instant::now().saturating_duration_since(due);
        self.max_late_us = self.max_late_us.max(late.as_secs_f64() * 1e6);
        if late > self.period {
            self.late_steps += 1;
        }
        if late > MAX_CATCH_UP {
            self.anchor = Instant::now();
            self.anchor_k = k;
        }
    }
}

impl LiveRun {
    /// summary.json: the run's summary with what a live flight did not measure as null
    /// (tracking without a reference, clear-path figures without clear samples, deadline
    /// misses, which lockstep does not have), and a `sitl` section: the instance, speed,
    /// home, how it ended, the trajectory's spacing, the height reached and the armed time.
    pub fn summary_json(&self, opts: &LiveOptions, s: &Scenario) -> serde_json::Value {
        use serde_json::{json, Value};
        let mut v = serde_json::to_value(&self.summary).unwrap_or(Value::Null);
        if let Value::Object(m) = &mut v {
            let mut null = |k: &str| {
                m.insert(k.to_string(), Value::Null);
            };
            null("deadline_misses");
            if self.tracked_records == 0 {
                null("tracking_rmse_m");
                null("reference_time_lost_s");
            }
            if self.clear_records == 0 {
                null("tracking_rmse_clear_m");
                null("tracking_error_clear_max_m");
            }
            if let Some(Value::Object(fw)) = m.get_mut("firmware") {
                fw.insert("deadline_misses".into(), Value::Null);
            }
            let home = LocalFrame::px4_sitl().home();
            let (end, error) = match &self.end {
                End::Stopped => ("stopped", None),
                End::Duration => ("duration", None),
                End::Failed(e) => ("failed", Some(e.clone())),
            };
            m.insert("error".into(), json!(error));
            m.insert(
                "sitl".into(),
                json!({
                    "instance": opts.instance,
                    "speed": opts.speed,
                    "home": {"lat_deg": home.lat_deg, "lon_deg": home.lon_deg, "alt_m": home.alt_m},
                    "start": "landed at home",
                    "end": end,
                    "trajectory_every_s": self.history.every() as f64 * s.dt_s,
                    "trajectory_rows": self.history.records().len(),
                    "max_height_m": self.max_height_m,
                    "armed_s": self.armed_ticks as f64 * s.dt_s,
                    "firmware_restarts": self.firmware_restarts,
                    "state_fault": opts.state_fault.map(|f| format!("{f:?}")),
                    "state_faults_injected": self.state_faults_injected,
                    "firmware_counters": self.firmware_counters.clone(),
                    "sim_foreign_datagrams": self.sim_foreign_datagrams,
                }),
            );
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_ports_follow_px4() {
        assert_eq!(
            ClientPorts::of(0).ready_line(),
            "cbfly-sim sitl: ready: offboard/API udp 14580 -> 14540, ground station udp \
             18570 -> 14550 (instance 0)"
        );
        let p = ClientPorts::of(3);
        assert_eq!(
            (p.api_local, p.api_remote, p.gcs_local, p.gcs_remote),
            (14583, 14543, 18573, 14550)
        );
        assert_eq!(default_udp_port(2), 4562);
        assert_eq!(default_iceoryx2_name(2), "cbfly-sitl-2");
        let top = ClientPorts::of(MAX_INSTANCE);
        assert!(top.gcs_local > top.api_local);
    }
}
