//! Hostile and careless clients against a running `cbfly-sim sitl` (docs/reliability.md §2):
//! `tests/interop/hostile_clients.py` (pymavlink, real frames over loopback UDP) floods every
//! port with random and mutated frames, sends NaN, ±Inf and absurd values in every field of
//! every setpoint, command, parameter and fence item, misuses the mission protocol, addresses
//! other systems and components, and sends faster than the loop runs. The script checks each
//! answer (COMMAND_ACK, MISSION_ACK, PARAM_VALUE echo, STATUSTEXT) and that the vehicle's
//! mode, arming, landed state, position, parameters and fence did not change; this harness then
//! stops the sitl and holds what the script sent against the firmware's own counters, which
//! `cbfly-sim sitl` writes into summary.json (`sitl.firmware_counters`, from `cbfly-fw
//! --counters-out`), and the telemetry rates the script measured during the floods against
//! those before.
//!
//! Instances 210 (iceoryx2 simulator link) and 211 (`--transport udp`, whose simulator port is
//! flooded too). The sitl (`cbfly_tests::cbfly_sim!`) runs at `--speed 2`; one at a time.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use cbfly_tests::harness::{python, workspace_root};
use serde_json::Value;

const READY_TIMEOUT: Duration = Duration::from_secs(90);
/// What the client is told (`--timeout`), and when it is killed.
const CLIENT_TIMEOUT_S: u64 = 150;
const CLIENT_KILL: Duration = Duration::from_secs(CLIENT_TIMEOUT_S + 20);
const STOP_TIMEOUT: Duration = Duration::from_secs(20);

static SERIAL: Mutex<()> = Mutex::new(());

fn run_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("hostile_clients")
        .join(name);
    std::fs::create_dir_all(&d).expect("run dir");
    d
}

/// A running sitl, SIGKILLed on drop if still running.
struct Sitl {
    child: Child,
    log: PathBuf,
}

impl Sitl {
    fn start(instance: u16, extra: &[&str], out: &Path) -> Sitl {
        let log = out.join("sitl.log");
        let err = std::fs::File::create(&log).expect("sitl log");
        let mut child = Command::new(cbfly_tests::cbfly_sim!())
            .arg("sitl")
            .args(["--instance", &instance.to_string(), "--speed", "2"])
            .args(extra)
            .arg("--out")
            .arg(out)
            .current_dir(workspace_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(err)
            .spawn()
            .expect("cbfly-sim sitl starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { return };
                let _ = tx.send(line);
            }
        });
        let mut sitl = Sitl { child, log };
        let until = Instant::now() + READY_TIMEOUT;
        loop {
            match rx.recv_timeout(Duration::from_millis(200)) {
                Ok(line) if line.contains("ready") => break,
                Ok(_) | Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = sitl.child.wait().ok();
                    panic!(
                        "sitl {instance} ended before `ready` ({status:?}): {}",
                        sitl.tail()
                    );
                }
            }
            assert!(
                Instant::now() < until,
                "sitl {instance}: no `ready` within {READY_TIMEOUT:?}: {}",
                sitl.tail()
            );
        }
        std::thread::spawn(move || for _ in rx {});
        sitl
    }

    fn tail(&self) -> String {
        let s = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = s.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    /// SIGTERM, and the exit within [`STOP_TIMEOUT`].
    fn stop(mut self) -> ExitStatus {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let until = Instant::now() + STOP_TIMEOUT;
        loop {
            if let Some(s) = self.child.try_wait().expect("wait sitl") {
                return s;
            }
            assert!(Instant::now() < until, "sitl did not stop: {}", self.tail());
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

/// Runs the script with `args` against a sitl started with `sitl_args`; returns the script's
/// JSON line and the sitl's summary.json.
fn attack(instance: u16, sitl_args: &[&str], args: &[String]) -> (Value, Value) {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let out = run_dir(&format!("instance-{instance}"));
    let _ = std::fs::remove_file(out.join("summary.json"));
    let sitl = Sitl::start(instance, sitl_args, &out);
    let mut child = Command::new(python("CBFLY_PYTHON", ".venv"))
        .arg(workspace_root().join("tests/interop/hostile_clients.py"))
        .args(["--instance", &instance.to_string()])
        .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()])
        .args(args)
        .current_dir(workspace_root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the client starts");
    let mut so = child.stdout.take().expect("stdout");
    let mut se = child.stderr.take().expect("stderr");
    let t_out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = so.read_to_string(&mut s);
        s
    });
    let t_err = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = se.read_to_string(&mut s);
        s
    });
    let until = Instant::now() + CLIENT_KILL;
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait client") {
            break Some(s);
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let stdout = t_out.join().unwrap_or_default();
    let stderr = t_err.join().unwrap_or_default();
    std::fs::write(out.join("client.log"), &stderr).ok();
    let sitl_tail = sitl.tail();
    let sitl_status = sitl.stop();
    let json = stdout
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str::<Value>(l.trim()).ok())
        .unwrap_or(Value::Null);
    assert!(
        status.is_some_and(|s| s.success()) && json["ok"] == Value::Bool(true),
        "hostile_clients.py against instance {instance}: exit {status:?}\nresult: {json}\n\
         client stderr (tail): {}\nsitl stderr (tail):\n{sitl_tail}",
        stderr.lines().rev().take(30).collect::<Vec<_>>().join("\n")
    );
    let summary = std::fs::read_to_string(out.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str::<Value>(&s).ok())
        .unwrap_or(Value::Null);
    eprintln!("instance {instance}: sitl exit {sitl_status:?}\nresult: {json}");
    (json, summary)
}

fn n(v: &Value) -> u64 {
    v.as_u64().unwrap_or(0)
}

/// The firmware's parser counters of link `name` (api, gcs, sim).
fn parser<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["sitl"]["firmware_counters"]["links"]
        .as_array()
        .and_then(|l| l.iter().find(|x| x["name"] == name))
        .map(|x| &x["parser"])
        .unwrap_or_else(|| panic!("no counters of link {name}: {}", summary["sitl"]))
}

/// A rate measured in a flood window is within `tol` (relative) of the baseline.
fn rate_kept(json: &Value, window: &Value, key: &str, tol: f64) {
    let base = json["baseline_rates"][key].as_f64();
    let got = window[key].as_f64();
    assert!(
        matches!((base, got), (Some(b), Some(g)) if (g - b).abs() <= tol * b),
        "{key}: {got:?} in the flood against {base:?} before: {window}"
    );
}

#[test]
fn hostile_clients_get_their_defined_answers_and_change_nothing() {
    let (json, summary) = attack(210, &[], &["--flood".into(), "4000".into()]);
    assert_eq!(summary["sitl"]["end"], "stopped", "{}", summary["sitl"]);
    let sent = &json["sent"];
    for port in ["api", "gcs"] {
        let s = &sent[port];
        let p = parser(&summary, port);
        // Every bad datagram left at least one drop in the counters (garbage is counted by
        // bytes, so more).
        let bad: u64 = [
            "random",
            "bit_flip",
            "wrong_length",
            "wrong_crc",
            "unknown_id",
            "v1_wrong_crc",
            "truncated",
            "signed_flag",
        ]
        .iter()
        .map(|k| n(&s[k]))
        .sum();
        assert!(bad >= 1000, "{port}: only {bad} bad datagrams sent: {s}");
        assert!(n(&p["errors"]) >= bad, "{port}: {p} for {s}");
        assert!(
            n(&p["crc_errors"]) >= n(&s["wrong_crc"]) + n(&s["v1_wrong_crc"]),
            "{port}: {p} for {s}"
        );
        assert!(
            n(&p["unknown_messages"]) >= n(&s["unknown_id"]),
            "{port}: {p} for {s}"
        );
        assert!(
            n(&p["truncated"]) >= n(&s["truncated"]),
            "{port}: {p} for {s}"
        );
    }
    let ap = &summary["sitl"]["firmware_counters"]["autopilot"];
    // Every setpoint with a bad used field or frame was refused and counted.
    assert!(
        n(&ap["bad_setpoints"]) >= n(&sent["api"]["bad_setpoints"]),
        "{ap} for {sent}"
    );
    // The commands, sets and uploads addressed to other systems and components.
    assert!(n(&ap["not_for_us"]) >= 12, "{ap}");
    // The PARAM_REQUEST_LIST flood got one list per interval, the rest dropped and counted.
    assert!(n(&ap["param_lists_dropped"]) > 0, "{ap}");
    // A PARAM_SET the firmware took (and the script put back) had a value in the parameter's
    // range: ±Inf or ±1e30 is a value only where the range is unbounded (TRK_MAX_NOM).
    for a in json["params"]["accepted"]
        .as_array()
        .expect("params.accepted")
    {
        let (name, v) = (a[0].as_str().unwrap_or(""), a[1].as_str().unwrap_or(""));
        let v: f32 = match v {
            "inf" => f32::INFINITY,
            "-inf" => f32::NEG_INFINITY,
            v => v.parse().expect("a float"),
        };
        let i = cbfly_runtime::params::Params::index_of(name.as_bytes()).expect("a parameter");
        let d = &cbfly_runtime::params::DEFS[i];
        assert!(
            d.min <= v && v <= d.max,
            "{name} = {v} accepted, range [{}, {}]",
            d.min,
            d.max
        );
    }
    // The telemetry kept its rate per simulated second during every flood, on the API link's
    // default remote and at a ground station that is one of the GCS link's peers.
    for (name, w) in [
        ("api flood", &json["floods"]["api"]["rates"]),
        ("gcs flood", &json["floods"]["gcs"]["rates"]),
        (
            "PARAM_REQUEST_LIST flood",
            &json["rate"]["param_request_list"]["rates"],
        ),
        ("setpoint flood", &json["rate"]["setpoints"]["rates"]),
    ] {
        eprintln!("{name}: {w}");
        rate_kept(&json, w, "attitude_per_sim_s", 0.1);
        rate_kept(&json, w, "gcs_peer_attitude_per_sim_s", 0.2);
        // The loop went on (the sitl's lockstep advanced in the flood).
        assert!(
            w["sim_s_per_wall_s"].as_f64().is_some_and(|v| v > 0.0),
            "{name}: {w}"
        );
    }
    eprintln!(
        "sim_late_steps {} of {} ticks; firmware counters {}",
        summary["firmware"]["sim_late_steps"],
        summary["firmware"]["ticks"],
        summary["sitl"]["firmware_counters"]
    );
}

#[test]
fn a_flood_on_the_simulator_port_does_not_stall_the_lockstep() {
    let instance = 211u16;
    let sim_port = (4560 + instance).to_string();
    let (json, summary) = attack(
        instance,
        &["--transport", "udp"],
        &[
            "--phases".into(),
            "simport".into(),
            "--sim-port".into(),
            sim_port,
        ],
    );
    // The run did not fail (a firmware silent for 5 s ends it), and the simulator's lockstep
    // kept the telemetry's rate per simulated second.
    assert_eq!(summary["sitl"]["end"], "stopped", "{}", summary["sitl"]);
    let w = &json["simport"]["rates"];
    rate_kept(&json, w, "attitude_per_sim_s", 0.1);
    assert!(
        w["sim_s_per_wall_s"].as_f64().is_some_and(|v| v > 0.0),
        "{w}"
    );
    // What came from elsewhere than the firmware never reached the simulator's parser: it was
    // dropped and counted by the transport (all of it but what the kernel dropped when the
    // socket's buffer was full, which nobody counts).
    let s = &json["sent"]["sim"];
    let sent = n(&s["random"]) + n(&s["mutated"]);
    let foreign = n(&summary["sitl"]["sim_foreign_datagrams"]);
    assert!(
        sent >= 1000 && foreign > sent / 2 && foreign <= sent,
        "{foreign} foreign datagrams counted for {s}"
    );
    assert_eq!(
        n(&summary["firmware"]["sim_link_errors"]),
        0,
        "{}",
        summary["firmware"]
    );
    // The firmware's own simulator link saw none of it.
    assert_eq!(
        n(&parser(&summary, "sim")["errors"]),
        0,
        "{}",
        summary["sitl"]
    );
}
