//! `cbfly-sim sitl` as a user runs it: it prints its `ready` line, stops cleanly on SIGTERM
//! and SIGINT (exit 0, the firmware process gone, the outputs written), keeps the disarmed
//! vehicle on the ground at home, refuses what it cannot fly with exit 2, and fails with exit 1
//! (outputs written) when its firmware goes silent. The firmware's client links are not
//! exercised here beyond an optional look for its HEARTBEAT (tests/tests/interop_clients.rs
//! flies real clients).
//!
//! Each test has its own instance (200 + k), so its ports and iceoryx2 names are its own. The
//! time bounds are generous: these processes share two cores with the rest of the suite.

use std::io::{BufRead, BufReader, Read};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const SIM: &str = env!("CARGO_BIN_EXE_cbfly-sim");
/// How long a debug build may take to start the firmware and set it up.
const READY_TIMEOUT: Duration = Duration::from_secs(120);
/// How long it may take to stop and write its outputs.
const STOP_TIMEOUT: Duration = Duration::from_secs(60);

fn out_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("sitl-live")
        .join(tag);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A running `cbfly-sim sitl`, killed on drop if still running.
struct Sitl {
    child: Child,
    lines: mpsc::Receiver<String>,
    instance: u16,
}

impl Sitl {
    fn start(instance: u16, out: &Path, extra: &[&str]) -> Sitl {
        let mut child = Command::new(SIM)
            .args(["sitl", "--instance", &instance.to_string(), "--out"])
            .arg(out)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("cbfly-sim starts");
        let stdout: ChildStdout = child.stdout.take().expect("stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Sitl {
            child,
            lines,
            instance,
        }
    }

    /// Waits for the `ready` line; panics with stderr if the process ends first.
    fn ready(&mut self) -> String {
        let t = Instant::now();
        while t.elapsed() < READY_TIMEOUT {
            match self.lines.recv_timeout(Duration::from_millis(200)) {
                Ok(line) if line.contains("ready") => return line,
                Ok(_) => {}
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if let Some(status) = self.child.try_wait().unwrap() {
                        panic!("sitl ended before ready ({status}): {}", self.stderr());
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = self.child.wait().unwrap();
                    panic!("sitl ended before ready ({status}): {}", self.stderr());
                }
            }
        }
        panic!("no ready line within {READY_TIMEOUT:?}");
    }

    /// The rest of stdout after the process ended.
    fn rest_of_stdout(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([&format!("-{sig}"), &self.child.id().to_string()])
            .status()
            .expect("kill runs")
            .success();
        assert!(ok, "kill -{sig} failed");
    }

    fn wait(&mut self, limit: Duration) -> ExitStatus {
        let t = Instant::now();
        while t.elapsed() < limit {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("cbfly-sim sitl did not exit within {limit:?}");
    }

    fn stderr(&mut self) -> String {
        let mut s = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            let _ = e.read_to_string(&mut s);
        }
        s
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Processes whose command line runs this binary's firmware for `instance` (from /proc).
fn firmware_processes(instance: u16) -> Vec<String> {
    let mut found = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return found;
    };
    for e in dir.flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        let is_ours = args.first().is_some_and(|a| a == SIM)
            && args.get(1).is_some_and(|a| a == "firmware")
            && args
                .windows(2)
                .any(|w| w[0] == "--instance" && w[1] == instance.to_string());
        // A zombie has an empty command line: not running.
        if is_ours {
            found.push(args.join(" "));
        }
    }
    found
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The largest |down| and |velocity| over trajectory.csv's rows, and the row count.
fn worst_on_ground(out: &Path) -> (f64, f64, usize) {
    let text = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (n, e, d) = (col("north_m"), col("east_m"), col("down_m"));
    let v = [
        col("vel_north_m_s"),
        col("vel_east_m_s"),
        col("vel_down_m_s"),
    ];
    let (mut pos, mut vel, mut rows) = (0.0f64, 0.0f64, 0);
    for l in lines {
        let x: Vec<f64> = l
            .split(',')
            .map(|s| s.parse().unwrap_or(f64::NAN))
            .collect();
        pos = pos.max(x[n].abs()).max(x[e].abs()).max(x[d].abs());
        vel = v.iter().fold(vel, |m, &i| m.max(x[i].abs()));
        rows += 1;
    }
    (pos, vel, rows)
}

#[test]
fn sigterm_stops_it_cleanly_with_the_vehicle_still_on_the_ground() {
    let out = out_dir("sigterm");
    let mut sitl = Sitl::start(201, &out, &["--quiet"]);
    let ready = sitl.ready();
    assert_eq!(
        ready,
        "cbfly-sim sitl: ready: offboard/API udp 14781 -> 14741, ground station udp 18771 -> \
         14550 (instance 201)"
    );
    assert_eq!(firmware_processes(sitl.instance).len(), 1, "one firmware");
    // Let it fly (sit) a little: the flight log grows while it runs.
    let t = Instant::now();
    while std::fs::metadata(out.join("flight.tlog")).map_or(0, |m| m.len()) < 100_000 {
        assert!(t.elapsed() < READY_TIMEOUT, "the flight log does not grow");
        assert!(
            sitl.child.try_wait().unwrap().is_none(),
            "it stopped on its own"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    sitl.signal("TERM");
    let status = sitl.wait(STOP_TIMEOUT);
    assert_eq!(status.code(), Some(0), "{}", sitl.stderr());
    // Not another ready line, and the firmware is gone (killed and reaped).
    assert!(sitl.rest_of_stdout().iter().all(|l| !l.contains("ready")));
    assert_eq!(firmware_processes(sitl.instance), Vec::<String>::new());
    for f in [
        "summary.json",
        "flight.tlog",
        "trajectory.csv",
        "run.png",
        "run.svg",
    ] {
        assert!(out.join(f).is_file(), "{f} not written");
    }
    let s = summary(&out);
    assert_eq!(s["sitl"]["end"], "stopped", "{s}");
    assert!(s["error"].is_null(), "{s}");
    assert_eq!(s["sitl"]["instance"], 201);
    assert_eq!(s["sitl"]["armed_s"], 0.0, "nobody armed it");
    assert_eq!(s["sitl"]["max_height_m"], 0.0, "{s}");
    let duration = s["duration_s"].as_f64().unwrap();
    assert!(duration > 0.1, "{s}");
    assert_eq!(s["collisions"], 0);
    // Disarmed, nothing was tracked or certified by the firmware: not claimed as 0.
    for key in [
        "tracking_rmse_m",
        "tracking_error_clear_max_m",
        "min_barrier_value",
        "deadline_misses",
    ] {
        assert!(s[key].is_null(), "{key}: {}", s[key]);
    }
    // Landed at home and still there: every row at the origin and at rest.
    let (pos, vel, rows) = worst_on_ground(&out);
    assert!(rows > 10, "{rows} rows");
    assert!(pos < 1e-9 && vel < 1e-9, "moved: |p| {pos}, |v| {vel}");
}

#[test]
fn sigint_stops_it_too_and_duration_ends_it_on_its_own() {
    let out = out_dir("sigint");
    let mut sitl = Sitl::start(202, &out, &["--speed", "2", "--quiet"]);
    sitl.ready();
    std::thread::sleep(Duration::from_millis(500));
    sitl.signal("INT");
    let status = sitl.wait(STOP_TIMEOUT);
    assert_eq!(status.code(), Some(0), "{}", sitl.stderr());
    assert_eq!(firmware_processes(202), Vec::<String>::new());
    assert_eq!(summary(&out)["sitl"]["end"], "stopped");

    // --duration: 0.2 simulated seconds at twice real time, then it stops by itself.
    let out = out_dir("duration");
    let mut sitl = Sitl::start(203, &out, &["--speed", "2", "--duration", "0.2", "--quiet"]);
    sitl.ready();
    let status = sitl.wait(STOP_TIMEOUT);
    assert_eq!(status.code(), Some(0), "{}", sitl.stderr());
    let s = summary(&out);
    assert_eq!(s["sitl"]["end"], "duration");
    assert_eq!(s["ticks"], 201, "{s}");
    assert_eq!(s["sitl"]["speed"], 2.0);
    assert_eq!(firmware_processes(203), Vec::<String>::new());
}

#[test]
fn the_firmware_started_for_instance_n_sends_its_heartbeat_to_the_api_port() {
    // The API link of instance N sends to 14540 + N: listen there (the GCS port, 14550, is
    // every instance's).
    let instance = 204;
    let api = match UdpSocket::bind(("127.0.0.1", 14540 + instance)) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("skipped: cannot bind the API port: {e}");
            return;
        }
    };
    api.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let out = out_dir("heartbeat");
    let mut sitl = Sitl::start(instance, &out, &["--quiet"]);
    sitl.ready();
    let mut parser = cbfly_link::FrameParser::new();
    let mut buf = [0u8; 2048];
    let mut heartbeat = None;
    let t = Instant::now();
    while heartbeat.is_none() && t.elapsed() < Duration::from_secs(10) {
        if let Ok(n) = api.recv(&mut buf) {
            parser.push(&buf[..n], |f| {
                if let Some(h) = f.decode::<cbfly_link::messages::Heartbeat>() {
                    heartbeat = Some(h);
                }
            });
            parser.end_of_datagram(|_| {});
        }
    }
    sitl.signal("TERM");
    assert_eq!(sitl.wait(STOP_TIMEOUT).code(), Some(0));
    let h = heartbeat.expect("a HEARTBEAT on the API port within 10 s");
    assert_eq!(h.base_mode & 128, 0, "disarmed");
}

#[test]
fn a_silent_firmware_ends_it_with_exit_1_and_its_outputs() {
    // An external firmware killed after set-up: a firmware it did not start is noticed gone
    // only by its silence, 5 s without an answer; --exit-on-firmware-loss ends the run then
    // (without it, the sitl waits for a new firmware: tests/tests/faults_in_flight.rs).
    let instance = 205;
    let port = 4560 + instance;
    let out = out_dir("silent");
    let mut sitl = Sitl::start(
        instance,
        &out,
        &[
            "--transport",
            "udp",
            "--firmware",
            "external",
            "--quiet",
            "--exit-on-firmware-loss",
        ],
    );
    let mut fw = Command::new(SIM)
        .args([
            "firmware",
            "--sim",
            &format!("udp:127.0.0.1:{port}"),
            "--no-clients",
            "--quiet",
        ])
        .stdin(Stdio::null())
        .spawn()
        .expect("the firmware starts");
    sitl.ready();
    std::thread::sleep(Duration::from_millis(500));
    let _ = fw.kill();
    let _ = fw.wait();
    let status = sitl.wait(STOP_TIMEOUT);
    assert_eq!(status.code(), Some(1), "{}", sitl.stderr());
    let s = summary(&out);
    assert_eq!(s["sitl"]["end"], "failed");
    let e = s["error"].as_str().expect("the error is reported");
    assert!(e.contains("stopped answering"), "{e}");
    assert!(out.join("trajectory.csv").is_file() && out.join("flight.tlog").is_file());
}

#[test]
fn what_it_cannot_fly_is_refused_with_exit_2() {
    let scenarios = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let out = out_dir("refused");
    let o = Command::new(SIM)
        .args(["sitl", "--out"])
        .arg(&out)
        .arg(scenarios.join("example2-unicycle.toml"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("airframe") && err.contains("unicycle"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
    for (args, flag) in [
        (&["sitl", "--speed", "0"][..], "--speed"),
        (&["sitl", "--speed", "-1"][..], "--speed"),
        (&["sitl", "--transport", "inproc"][..], "--transport"),
    ] {
        let o = Command::new(SIM).args(args).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(flag), "{args:?}: {err}");
    }
    let help = Command::new(SIM).args(["sitl", "--help"]).output().unwrap();
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for flag in [
        "--instance",
        "--speed",
        "--transport",
        "--firmware",
        "--out",
        "--quiet",
        "--verbose",
        "--duration",
    ] {
        assert!(text.contains(flag), "sitl --help lacks {flag}");
    }
}
