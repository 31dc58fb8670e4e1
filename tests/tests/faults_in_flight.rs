//! Faults in flight, end to end (docs/reliability.md §4): each test starts `cbfly-sim sitl
//! --instance N --speed 2 --transport udp` (instances 220..229; the firmware as its own
//! process, or started here for the simulator restart), flies
//! `tests/interop/faults_in_flight.py` (pymavlink) to the edge of Example 4's first sphere,
//! lets the fault strike there, and checks
//!
//! - what the client saw the firmware report (its JSON line: mode, arming, landed state and
//!   STATUSTEXTs, asserted by the client);
//! - the plant's true clearance from summary.json, written by the simulator from its own
//!   state at every control period: no collision, the closest true distance to the
//!   sphere's surface above 0, and the true distance never below sqrt(delta), the clearance
//!   the scenario claims;
//! - the simulator's own account: how it ended, the firmware restarts, the state faults
//!   injected, and for duplicated or reordered states one firmware tick per simulator step.
//!
//! The sitls run one at a time. Logs (the sitl's and the client's stderr) are kept under the
//! test's temporary directory.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use cbfly_tests::harness::{python, tail, workspace_root};
use serde_json::Value;

const READY_TIMEOUT: Duration = Duration::from_secs(90);
const CLIENT_TIMEOUT_S: u64 = 150;
const CLIENT_KILL: Duration = Duration::from_secs(CLIENT_TIMEOUT_S + 20);
const STOP_TIMEOUT: Duration = Duration::from_secs(30);
/// The sphere the client flies to (Example 4's first): radius \[m\].
const SPHERE_RADIUS_M: f64 = 0.5;

/// One sitl at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn log_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("faults_in_flight");
    std::fs::create_dir_all(&d).expect("log dir");
    d
}

/// A running `cbfly-sim sitl`; SIGKILLed on drop if still running.
struct Sitl {
    child: Child,
    log: PathBuf,
    out: PathBuf,
}

impl Sitl {
    fn start(exe: &Path, instance: u16, tag: &str, extra: &[&str]) -> Sitl {
        let log = log_dir().join(format!("sitl-{tag}.log"));
        let out = log_dir().join(format!("out-{tag}"));
        let _ = std::fs::remove_dir_all(&out);
        let err = std::fs::File::create(&log).expect("sitl log");
        let mut child = Command::new(exe)
            .args(["sitl", "--instance", &instance.to_string(), "--speed", "2"])
            .args(["--transport", "udp", "--out"])
            .arg(&out)
            .args(extra)
            .current_dir(workspace_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", exe.display()));
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let mut sitl = Sitl { child, log, out };
        let until = Instant::now() + READY_TIMEOUT;
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(line) if line.contains("ready") => break,
                Ok(_) | Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = sitl.child.wait().ok();
                    panic!(
                        "sitl {tag} ended before `ready` ({status:?}): {}",
                        sitl.stderr()
                    );
                }
            }
            assert!(
                Instant::now() < until,
                "sitl {tag}: no `ready` within {READY_TIMEOUT:?}: {}",
                sitl.stderr()
            );
        }
        std::thread::spawn(move || for _ in rx {});
        sitl
    }

    fn stderr(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        tail(&s, 40)
    }

    /// Waits for the exit (after a signal someone sent) within [`STOP_TIMEOUT`].
    fn wait(&mut self) -> ExitStatus {
        let until = Instant::now() + STOP_TIMEOUT;
        loop {
            if let Some(status) = self.child.try_wait().expect("wait sitl") {
                return status;
            }
            assert!(
                Instant::now() < until,
                "the sitl did not exit within {STOP_TIMEOUT:?}: {}",
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// SIGTERM and the exit; then summary.json.
    fn stop(mut self) -> Value {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let status = self.wait();
        assert!(status.success(), "sitl exit {status:?}: {}", self.stderr());
        self.summary()
    }

    fn summary(&self) -> Value {
        let p = self.out.join("summary.json");
        let text = std::fs::read_to_string(&p)
            .unwrap_or_else(|e| panic!("{}: {e}; {}", p.display(), self.stderr()));
        serde_json::from_str(&text).expect("summary.json parses")
    }
}

impl Drop for Sitl {
    /// SIGTERM first, so the sitl stops and reaps the firmware it started (a SIGKILLed sitl
    /// would leave it running, holding the instance's ports); SIGKILL after 10 s.
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pid = self.child.id().to_string();
            let _ = Command::new("kill").args(["-TERM", &pid]).status();
            let until = Instant::now() + Duration::from_secs(10);
            while Instant::now() < until {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A process started here, killed and reaped when dropped (also when a test panics).
struct KillOnDrop(Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The client's command for `fault` on `instance`, told the sitl's pid.
fn client(instance: u16, fault: &str, sitl_pid: u32) -> Command {
    let mut cmd = Command::new(python("CBFLY_PYTHON", ".venv"));
    cmd.arg(workspace_root().join("tests/interop/faults_in_flight.py"))
        .args(["--instance", &instance.to_string()])
        .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()])
        .args(["--fault", fault, "--sitl-pid", &sitl_pid.to_string()])
        .current_dir(workspace_root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// A started client: its stdout and stderr collected by two threads.
struct Client {
    child: Child,
    name: String,
    out: std::thread::JoinHandle<String>,
    err: std::thread::JoinHandle<String>,
}

impl Client {
    fn start(mut cmd: Command, name: &str) -> Client {
        let mut child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start the client: {e}"));
        let mut o = child.stdout.take().expect("stdout");
        let mut e = child.stderr.take().expect("stderr");
        let out = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = o.read_to_string(&mut s);
            s
        });
        let err = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = e.read_to_string(&mut s);
            s
        });
        Client {
            child,
            name: name.into(),
            out,
            err,
        }
    }

    /// Waits for the exit (killed after [`CLIENT_KILL`]); asserts it succeeded; its JSON line.
    fn result(mut self, sitl_log: &str) -> Value {
        let until = Instant::now() + CLIENT_KILL;
        let status = loop {
            if let Some(s) = self.child.try_wait().expect("wait client") {
                break Some(s);
            }
            if Instant::now() > until {
                let _ = self.child.kill();
                let _ = self.child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        let stdout = self.out.join().unwrap_or_default();
        let stderr = self.err.join().unwrap_or_default();
        std::fs::write(log_dir().join(format!("client-{}.log", self.name)), &stderr).ok();
        let json = stdout
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str::<Value>(l.trim()).ok())
            .unwrap_or(Value::Null);
        assert!(
            status.is_some_and(|s| s.success()) && json["ok"] == Value::Bool(true),
            "client {}: exit {status:?}\nresult: {json}\nclient stderr (tail):\n{}\n\
             sitl stderr (tail):\n{sitl_log}",
            self.name,
            tail(&stderr, 60)
        );
        eprintln!("{}: {json}", self.name);
        json
    }
}

/// The plant's true clearance in `summary`: no collision, the closest approach to the
/// sphere's surface above 0 (also printed, with the centre distance, for the docs).
fn check_true_clearance(name: &str, summary: &Value) {
    let surface = summary["min_surface_distance_m"].as_f64();
    let centre = summary["min_obstacle_distance_m"].as_f64();
    eprintln!(
        "{name}: closest true distance to an obstacle's centre {centre:?} m (radius \
         {SPHERE_RADIUS_M} m), to its surface {surface:?} m; collisions {}",
        summary["collisions"]
    );
    assert_eq!(summary["collisions"], 0, "{name}: {summary}");
    assert!(
        surface.is_some_and(|d| d > 0.0),
        "{name}: true surface distance {surface:?}"
    );
    assert!(
        centre.is_some_and(|d| d > SPHERE_RADIUS_M),
        "{name}: true centre distance {centre:?}"
    );
    // The clearance the scenario claims: the true distance minus sqrt(delta), every obstacle.
    let margin = summary["min_clearance_margin_m"].as_f64();
    eprintln!("{name}: true distance minus sqrt(delta), least: {margin:?} m");
    assert!(
        margin.is_some_and(|m| m >= 0.0),
        "{name}: true clearance margin {margin:?}"
    );
}

/// Flies `fault` against a sitl started with `extra`; the client's JSON and summary.json.
fn fly(instance: u16, fault: &str, tag: &str, extra: &[&str]) -> (Value, Value) {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let exe = cbfly_tests::cbfly_sim!();
    let sitl = Sitl::start(&exe, instance, tag, extra);
    let c = Client::start(client(instance, fault, sitl.child.id()), tag);
    let json = c.result(&sitl.stderr());
    let summary = sitl.stop();
    check_true_clearance(tag, &summary);
    (json, summary)
}

fn texts(json: &Value) -> Vec<String> {
    json["texts"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|t| t.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn a_paused_simulator_resumes_the_flight_where_it_stopped() {
    let (json, summary) = fly(220, "pause", "pause", &[]);
    let t = texts(&json);
    assert!(t.iter().any(|t| t.starts_with("simulator paused")), "{t:?}");
    assert!(t.iter().any(|t| t == "simulator resumed"), "{t:?}");
    assert!(t.iter().all(|t| !t.starts_with("state lost")), "{t:?}");
    assert_eq!(summary["sitl"]["end"], "stopped");
}

/// The state fault `spec`: the flight holds and the firmware ticked once per step.
fn state_fault(instance: u16, spec: &str, tag: &str) {
    let (_json, summary) = fly(instance, "state", tag, &["--state-fault", spec]);
    let injected = summary["sitl"]["state_faults_injected"].as_u64();
    assert!(injected.is_some_and(|n| n > 0), "{tag}: {injected:?}");
    // Every step is answered once: a tick on a duplicated or overtaken HIL_SENSOR would be one
    // more firmware tick than simulator steps.
    assert_eq!(
        summary["firmware"]["ticks"], summary["ticks"],
        "{tag}: firmware ticks vs simulator steps"
    );
}

#[test]
fn duplicated_state_messages_are_ticked_once() {
    state_fault(221, "duplicate:7", "duplicate");
}

#[test]
fn reordered_state_messages_never_tick_back_in_time() {
    state_fault(222, "reorder:11", "reorder");
}

#[test]
fn delayed_states_leave_the_vehicle_clear() {
    // ODOMETRY held back for 20 ms every 0.3 s.
    state_fault(223, "delay:300:20", "delay");
}

#[test]
fn offboard_loss_at_the_obstacle_holds_clear_of_it() {
    let (json, _summary) = fly(224, "offboard-loss", "offboard-loss", &[]);
    assert!(json["hover_speed_m_s"].as_f64().is_some_and(|v| v < 0.3));
}

#[test]
fn a_killed_firmware_is_restarted_disarmed_and_the_simulator_goes_on() {
    let (json, summary) = fly(225, "firmware-kill", "firmware-kill", &[]);
    let t = texts(&json);
    assert!(
        t.iter().any(|t| t.starts_with("booted in the air")),
        "{t:?}"
    );
    assert_eq!(
        summary["sitl"]["firmware_restarts"], 1,
        "{}",
        summary["sitl"]
    );
    assert_eq!(summary["sitl"]["end"], "stopped");
}

#[test]
fn a_fence_around_the_vehicle_is_refused_and_it_stays_put() {
    let (json, _summary) = fly(226, "fence", "fence", &[]);
    assert!(json["moved_m"].as_f64().is_some_and(|m| m <= 0.2));
}

#[test]
fn a_restarted_simulator_finds_the_firmware_disarmed_and_landed() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let exe = cbfly_tests::cbfly_sim!();
    let instance = 227u16;
    let port = 4560 + instance;
    // The firmware started here, on PX4's client ports of the instance: it outlives both
    // simulators.
    let fw_log = std::fs::File::create(log_dir().join("firmware-sim-restart.log")).expect("log");
    let fw = Command::new(&exe)
        .args(["firmware", "--sim", &format!("udp:127.0.0.1:{port}")])
        .args(["--instance", &instance.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(fw_log)
        .spawn()
        .expect("the firmware starts");
    let fw = KillOnDrop(fw);
    let external = ["--firmware", "external"];
    let mut first = Sitl::start(&exe, instance, "sim-restart-1", &external);
    let c = Client::start(
        client(instance, "sim-restart", first.child.id()),
        "sim-restart",
    );
    // The client sends the first simulator SIGTERM at the sphere; then a new one starts.
    let status = first.wait();
    assert!(
        status.success(),
        "first sitl: {status:?}: {}",
        first.stderr()
    );
    let before = first.summary();
    check_true_clearance("sim-restart-1", &before);
    let second = Sitl::start(&exe, instance, "sim-restart-2", &external);
    let json = c.result(&second.stderr());
    let after = second.stop();
    check_true_clearance("sim-restart-2", &after);
    drop(fw);
    let t = texts(&json);
    assert!(
        t.iter().any(|t| t.starts_with("simulator restarted")),
        "{t:?}"
    );
    // The new simulator's vehicle never flew: the firmware stayed disarmed.
    assert_eq!(after["sitl"]["armed_s"], 0.0, "{}", after["sitl"]);
}
