//! Real MAVLink clients fly the real firmware: each test starts `cbfly-sim sitl --instance N
//! --speed 2` (the firmware as its own process, PX4's client ports for instance N), waits for
//! its `ready` line, runs one client against it, and checks the client's exit status and the
//! JSON line it prints. Then the sitl gets SIGTERM and must exit. For the flights, the
//! vehicle stayed out of the exclusion circle the client uploaded: judged on the plant's true
//! state (the sitl's trajectory.csv) against the clearance the firmware claims, radius +
//! CBF_FENCE_MRG, and by the client's own telemetry against the radius.
//!
//! The clients:
//! - `cbfly-rust-offboard` (examples/rust-offboard, the `mavlink` crate);
//! - `tests/interop/pymavlink_flight.py`, `mavsdk4_flight.py` (MAVSDK 4, the native binding,
//!   from `CBFLY_PYTHON`, default `.venv`), `mavsdk_flight.py` (MAVSDK-Python 3, the gRPC
//!   wrapper and its mavsdk_server, from `CBFLY_PYTHON_MAVSDK3`, default `.venv-mavsdk3`);
//! - `pymavlink_gcs_startup.py` (MAVProxy's/QGroundControl's start-up on the ground-station
//!   link), `pymavlink_params.py` (a parameter set and a refused one), `offboard_loss.py`
//!   (the client dies in OFFBOARD: the vehicle holds).
//!
//! `CBFLY_INTEROP_SCENARIO` (a scenario file) and `CBFLY_INTEROP_SPEED` (default 2) change
//! what the sitl flies and how fast. The sitl is `cbfly-sim-under-test`, built by `cargo test`
//! with the test (`cbfly_tests::cbfly_sim!`). `scripts/setup-python` makes both Python environments. The sitls run one at a time (two
//! cores run one lockstep sitl at speed 2, not seven); each test has its own instance
//! (20..28: the offboard ports 14560..14568 stay clear of 14550, where every instance's
//! ground-station link sends). Logs of every run (the sitl's and the client's stderr) are
//! kept under the test's temporary directory.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use cbfly_tests::harness::{cargo_bin, python, run_client, tail, workspace_root};
use serde_json::Value;

/// How long the sitl may take to print `ready`.
const READY_TIMEOUT: Duration = Duration::from_secs(90);
/// What a client is told (`--timeout`), and when it is killed.
const CLIENT_TIMEOUT_S: u64 = 170;
const CLIENT_KILL: Duration = Duration::from_secs(CLIENT_TIMEOUT_S + 30);
/// How long the sitl may take to exit after SIGTERM.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);

/// One sitl at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn log_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("interop_clients");
    std::fs::create_dir_all(&d).expect("log dir");
    d
}

/// A running `cbfly-sim sitl`; SIGKILLed on drop if still running.
struct Sitl {
    child: Child,
    log: PathBuf,
    /// Where it writes summary.json and trajectory.csv (the plant's true state) on stop.
    out: PathBuf,
}

impl Sitl {
    fn start(instance: u16) -> Sitl {
        // Release: the sitl runs paced by the wall clock, and a debug firmware cannot keep up.
        let exe = cbfly_tests::cbfly_sim!();
        let log = log_dir().join(format!("sitl-{instance}.log"));
        let out = log_dir().join(format!("sitl-{instance}"));
        let err = std::fs::File::create(&log).expect("sitl log");
        let mut cmd = Command::new(&exe);
        cmd.arg("sitl");
        // A scenario other than the sitl's default, e.g. a lighter one on a slow machine.
        if let Some(scenario) = std::env::var_os("CBFLY_INTEROP_SCENARIO") {
            cmd.arg(scenario);
        }
        let speed = std::env::var("CBFLY_INTEROP_SPEED").unwrap_or_else(|_| "2".into());
        let mut child = cmd
            .args(["--instance", &instance.to_string(), "--speed", &speed])
            .arg("--out")
            .arg(&out)
            .current_dir(workspace_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", exe.display()));
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { return };
                let _ = tx.send(line);
            }
        });
        let mut sitl = Sitl { child, log, out };
        let until = Instant::now() + READY_TIMEOUT;
        let mut seen = Vec::new();
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(line) if line.contains("ready") => {
                    eprintln!("sitl {instance}: {line}");
                    break;
                }
                Ok(line) => seen.push(line),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = sitl.child.wait().ok();
                    panic!(
                        "cbfly-sim sitl --instance {instance} ended before `ready` ({status:?}); \
                         stdout: {seen:?}; stderr: {}",
                        sitl.stderr()
                    );
                }
            }
            assert!(
                Instant::now() < until,
                "cbfly-sim sitl --instance {instance}: no `ready` line within {READY_TIMEOUT:?}; \
                 stdout: {seen:?}; stderr: {}",
                sitl.stderr()
            );
        }
        // Keep draining stdout so the sitl never blocks on a full pipe.
        std::thread::spawn(move || for _ in rx {});
        sitl
    }

    fn stderr(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let tail: Vec<&str> = s.lines().rev().take(40).collect();
        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
    }

    /// SIGTERM, then the exit within [`STOP_TIMEOUT`].
    fn stop(mut self) -> ExitStatus {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let until = Instant::now() + STOP_TIMEOUT;
        loop {
            if let Some(status) = self.child.try_wait().expect("wait sitl") {
                return status;
            }
            assert!(
                Instant::now() < until,
                "cbfly-sim sitl did not exit within {STOP_TIMEOUT:?} of SIGTERM; stderr: {}",
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// The plant's true horizontal positions (north, east) [m] over the flight, from the
/// trajectory.csv the sitl wrote on stop (every 10 ms for flights this short).
fn true_positions_ne(out: &Path) -> Vec<[f64; 2]> {
    let text = std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap_or_else(|e| panic!("{}/trajectory.csv: {e}", out.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name} column"))
    };
    let (n, e) = (col("north_m"), col("east_m"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            [f[n].parse().unwrap(), f[e].parse().unwrap()]
        })
        .collect()
}

/// Adds `true_min_fence_distance_m` (and the same per watched circle, for clients that watch
/// several: `{"A": {…}, …}`) to a client's result: the plant's closest horizontal approach to
/// each circle the client reported (`fence_centre_ne_m`, in the local frame whose origin is
/// home, as the simulator's), over the whole flight.
fn add_truth(json: &mut Value, truth: &[[f64; 2]]) {
    let closest = |c: &Value| -> Option<f64> {
        let (cn, ce) = (c.get(0)?.as_f64()?, c.get(1)?.as_f64()?);
        truth
            .iter()
            .map(|p| (p[0] - cn).hypot(p[1] - ce))
            .reduce(f64::min)
    };
    if let Some(d) = json.get("fence_centre_ne_m").and_then(closest) {
        json["true_min_fence_distance_m"] = d.into();
    }
}

/// The firmware's default margin outside a fence circle: its claimed clearance is the radius
/// plus this (CBF_FENCE_MRG) [m].
fn fence_margin_m() -> f64 {
    let def = cbfly_runtime::params::DEFS
        .iter()
        .find(|d| d.name == "CBF_FENCE_MRG")
        .expect("CBF_FENCE_MRG");
    f64::from(def.default)
}

/// Starts the sitl, runs the client, stops the sitl; returns the client's JSON line after
/// checking it succeeded, with the plant's true closest approach to its circle added
/// ([`add_truth`]).
fn fly(instance: u16, name: &str, mut client: Command) -> Value {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let sitl = Sitl::start(instance);
    let out = sitl.out.clone();
    client.current_dir(workspace_root());
    let run = run_client(client, name, CLIENT_KILL);
    std::fs::write(
        log_dir().join(format!("{name}-{instance}.log")),
        &run.stderr,
    )
    .ok();
    let sitl_log = sitl.stderr();
    let sitl_status = sitl.stop();
    let mut json = run.json();
    if json.is_object() {
        add_truth(&mut json, &true_positions_ne(&out));
    }
    assert!(
        run.ok(),
        "{name} against sitl instance {instance}: exit {:?}\nresult: {json}\n\
         stdout:\n{}\nclient stderr (tail):\n{}\nsitl stderr (tail):\n{sitl_log}",
        run.status,
        run.stdout,
        tail(&run.stderr, 60)
    );
    eprintln!("{name}: {json}; sitl exit {sitl_status:?}");
    json
}

fn script(py: &Path, name: &str, instance: u16) -> Command {
    let mut cmd = Command::new(py);
    cmd.arg(workspace_root().join("tests/interop").join(name))
        .args(["--instance", &instance.to_string()])
        .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()]);
    cmd
}

/// The vehicle stayed out of the client's circle, judged on the plant's true state: never
/// inside the radius (a collision) nor inside the clearance the firmware claims (radius +
/// CBF_FENCE_MRG); and by the client's own telemetry too.
fn check_fence_truth(name: &str, json: &Value) {
    let radius = json["fence_radius_m"].as_f64().expect("fence_radius_m");
    let truth = json["true_min_fence_distance_m"]
        .as_f64()
        .unwrap_or_else(|| panic!("{name}: no true distance (fence_centre_ne_m?): {json}"));
    let clearance = radius + fence_margin_m();
    eprintln!(
        "{name}: true closest approach {truth:.4} m, clearance {clearance} m, radius {radius} m"
    );
    assert!(
        truth >= clearance,
        "{name}: the vehicle came {truth} m from the circle's centre, inside its clearance \
         {clearance} m (radius {radius} m): {json}"
    );
    let seen = json["min_fence_distance_m"].as_f64();
    assert!(
        seen.is_some_and(|m| m >= radius),
        "{name}: by its own telemetry the client saw the vehicle inside the circle: {json}"
    );
}

/// The flight clients: out of the circle (true state), at the goal, velocity tracked,
/// disarmed.
fn check_flight(name: &str, json: &Value) {
    check_fence_truth(name, json);
    for key in ["reached", "velocity_tracked", "disarmed"] {
        assert_eq!(json[key], Value::Bool(true), "{name}: {key}: {json}");
    }
}

#[test]
fn rust_mavlink_client_flies_the_fenced_offboard_mission() {
    let exe = cargo_bin("cbfly-rust-offboard", "cbfly-rust-offboard", false);
    let instance = 20;
    let mut cmd = Command::new(exe);
    cmd.args(["--port", &(14540 + instance).to_string()])
        .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()]);
    let json = fly(instance, "cbfly-rust-offboard", cmd);
    check_flight("cbfly-rust-offboard", &json);
}

#[test]
fn pymavlink_flies_the_fenced_offboard_mission() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(
        21,
        "pymavlink_flight",
        script(&py, "pymavlink_flight.py", 21),
    );
    check_flight("pymavlink_flight", &json);
}

#[test]
fn mavsdk3_grpc_flies_the_fenced_offboard_mission() {
    let py = python("CBFLY_PYTHON_MAVSDK3", ".venv-mavsdk3");
    let json = fly(22, "mavsdk_flight", script(&py, "mavsdk_flight.py", 22));
    check_flight("mavsdk_flight", &json);
}

#[test]
fn mavsdk4_native_flies_the_fenced_offboard_mission() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(23, "mavsdk4_flight", script(&py, "mavsdk4_flight.py", 23));
    check_flight("mavsdk4_flight", &json);
}

#[test]
fn ground_station_start_up_sequence_is_answered() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(
        24,
        "pymavlink_gcs_startup",
        script(&py, "pymavlink_gcs_startup.py", 24),
    );
    let params = &json["params"];
    assert!(params["count"].as_u64().is_some_and(|n| n > 0), "{json}");
    assert_eq!(params["count"], params["received"], "{json}");
    for t in ["0", "1", "2"] {
        assert!(
            json["missions"][t]["count"].is_u64(),
            "mission type {t}: {json}"
        );
    }
}

#[test]
fn parameters_are_set_and_a_bad_one_refused_with_a_reason() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(
        25,
        "pymavlink_params",
        script(&py, "pymavlink_params.py", 25),
    );
    assert_eq!(
        json["MIS_TAKEOFF_ALT"]["echo"].as_f64(),
        Some(3.0),
        "{json}"
    );
    assert_eq!(
        json["CBF_DELTA"]["echo"].as_f64(),
        json["CBF_DELTA"]["old"].as_f64(),
        "{json}"
    );
}

#[test]
fn a_killed_offboard_client_leaves_the_vehicle_holding() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(26, "offboard_loss", script(&py, "offboard_loss.py", 26));
    let after = json["switched_after_s"].as_f64().expect("switched_after_s");
    let limit = json["COM_OF_LOSS_T"].as_f64().unwrap_or(1.0) + 1.0;
    assert!(after <= limit, "{json}");
    assert!(
        json["hover_max_speed_m_s"]
            .as_f64()
            .is_some_and(|v| v < 0.3),
        "{json}"
    );
}

#[test]
fn a_fence_replaced_in_flight_takes_effect_at_once() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(27, "fence_replace", script(&py, "fence_replace.py", 27));
    let min = |k: &str| json[k]["min_fence_distance_m"].as_f64();
    let radius = |k: &str| json[k]["fence_radius_m"].as_f64();
    // Out of circle A while it was the fence, out of B once it replaced A.
    for k in ["A_while_fenced", "B_after_replacement"] {
        assert!(
            matches!((min(k), radius(k)), (Some(m), Some(r)) if m >= r),
            "{k}: {json}"
        );
    }
    // Through A's old circle on the way back: A was gone.
    assert!(
        matches!((min("A_after_replacement"), radius("A_after_replacement")), (Some(m), Some(r)) if m < r),
        "{json}"
    );
}

#[test]
fn a_setpoint_straight_behind_a_circle_stops_the_vehicle_and_reports_a_stall() {
    let py = python("CBFLY_PYTHON", ".venv");
    let json = fly(28, "fence_stall", script(&py, "fence_stall.py", 28));
    // Outside the circle's clearance (true state), stopped short of it, and the stall
    // reported.
    check_fence_truth("fence_stall", &json);
    assert!(
        json["stall_text"]
            .as_str()
            .is_some_and(|t| t.starts_with("stall at obstacle 0")),
        "{json}"
    );
}
