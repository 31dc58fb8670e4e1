//! End to end with real processes: `cbfly-sim` flies the paper's examples against a real
//! firmware over iceoryx2, UDP and in process (and Example 4 over serial, a socat PTY pair);
//! faults on the link, a dying firmware and a dying simulator; a real-time run; the flight
//! log read by pymavlink.
//!
//! The firmware process is always `cbfly-sim firmware --no-clients`, the runtime built with
//! this very `cbfly-sim` (no `cbfly-fw` binary is looked up).

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use cbfly_link::messages::Statustext;
use cbfly_link::FrameParser;
use cbfly_sim::bench::lockstep::pty::PtyPair;

mod support;
use support::python;

const SIM: &str = env!("CARGO_BIN_EXE_cbfly-sim");

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

fn out_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("sitl")
        .join(tag);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run(args: &[&str]) -> Output {
    Command::new(SIM)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("cbfly-sim runs")
}

fn run_ok(scn: &str, transport: &str, tag: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let out = out_dir(tag);
    let s = scenario(scn);
    let mut args = vec![
        "run",
        s.to_str().unwrap(),
        "--transport",
        transport,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let o = run(&args);
    assert!(
        o.status.success(),
        "{tag}: cbfly-sim failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (out, summary)
}

fn positions(csv: &Path) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (n, e, d) = (col("north_m"), col("east_m"), col("down_m"));
    lines
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect();
            [v[n], v[e], v[d]]
        })
        .collect()
}

/// Every example over iceoryx2, UDP and in process: the same bytes in trajectory.csv, no
/// collision and never inside an obstacle's clearance √δ (the plant's true state), and the
/// firmware (f32) within `tolerance_m` of the f64 reference loop for the whole run.
fn example_everywhere(scn: &str, tag: &str, tolerance_m: f64) {
    let (ice, s_ice) = run_ok(scn, "iceoryx2", &format!("{tag}-iceoryx2"), &[]);
    let (udp, s_udp) = run_ok(scn, "udp:127.0.0.1:0", &format!("{tag}-udp"), &[]);
    let (inp, s_inp) = run_ok(scn, "inproc", &format!("{tag}-inproc"), &[]);
    let (refr, s_ref) = run_ok(scn, "reference", &format!("{tag}-reference"), &[]);
    let a = std::fs::read(ice.join("trajectory.csv")).unwrap();
    assert_eq!(
        a,
        std::fs::read(udp.join("trajectory.csv")).unwrap(),
        "{tag}: iceoryx2 and UDP differ"
    );
    assert_eq!(
        a,
        std::fs::read(inp.join("trajectory.csv")).unwrap(),
        "{tag}: iceoryx2 and inproc differ"
    );
    for s in [&s_ice, &s_udp, &s_inp, &s_ref] {
        // Judged on the plant's true state: never inside a physical radius, nor inside an
        // obstacle's clearance √δ.
        assert_eq!(s["collisions"], 0, "{tag}: {s}");
        let margin = s["min_clearance_margin_m"].as_f64();
        assert!(
            margin.is_some_and(|m| m >= 0.0),
            "{tag}: true distance − √δ = {margin:?}: {s}"
        );
        assert!(s["error"].is_null(), "{tag}: {s}");
    }
    assert_eq!(s_ice["ticks"], s_ref["ticks"]);
    assert_eq!(s_ice["firmware"]["timing"], "lockstep");
    assert_eq!(s_ice["link_errors"], 0, "{tag}: a clean link has no errors");
    // The firmware (f32, on f32 ODOMETRY) against the f64 reference loop on the exact state.
    let (p, q) = (
        positions(&ice.join("trajectory.csv")),
        positions(&refr.join("trajectory.csv")),
    );
    assert_eq!(p.len(), q.len());
    let worst = p
        .iter()
        .zip(&q)
        .map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max);
    eprintln!("{tag}: max |p_firmware − p_reference| = {worst:.3e} m");
    assert!(
        worst < tolerance_m,
        "{tag}: the firmware strays {worst} m from the reference loop (tolerance {tolerance_m} m)"
    );
}

#[test]
fn example1_over_every_transport() {
    // Measured 5–9 µm (f32 against f64).
    example_everywhere("example1-point-mass.toml", "ex1", 5e-5);
}

#[test]
fn example2_over_every_transport() {
    // Measured 5–9 µm (f32 against f64).
    example_everywhere("example2-unicycle.toml", "ex2", 5e-5);
}

#[test]
fn example3_over_every_transport() {
    // Measured 5–9 µm (f32 against f64).
    example_everywhere("example3-quadrotor-hierarchical.toml", "ex3", 5e-5);
}

#[test]
fn example4_over_every_transport() {
    // Measured 3.7 mm: the DFL's chain (thrust, its two integrators, jerk and snap) in f32.
    example_everywhere("example4-quadrotor-dfl.toml", "ex4", 5e-3);
}

/// Safe at speed through the firmware (docs/safety.md): a straight line at 8 m/s head-on
/// through three obstacles with the recommended DFL barrier, calm and in a 10 m/s tailwind
/// through drag, flown in process by the real firmware with the bridge's parameters. Judged
/// on the plant's true state: no collision, h ≥ δ; and on the approach the firmware (f32)
/// stays within 1 cm of the f64 reference loop.
#[test]
fn a_fast_line_through_obstacles_is_safe_through_the_firmware() {
    use cbfly_sim::scenario::Airframe;
    use cbfly_sim::sweep::{scenario_text, Case, Design};
    let case = Case {
        airframe: Airframe::QuadrotorDfl,
        design: Design::All,
        speed_m_s: 8.0,
        offset_m: 0.0,
        obstacles: 3,
    };
    let calm = scenario_text(&case);
    let windy = calm.replace(
        "[vehicle]\n",
        "[vehicle]\nlinear_drag_n_s_m = 0.1\nwind_ned_m_s = [10.0, 0.0, 0.0]\n",
    );
    for (tag, text) in [("fast-line", calm), ("fast-line-windy", windy)] {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("sitl-scenarios");
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join(format!("{tag}.toml"));
        std::fs::write(&file, text).unwrap();
        let file = file.to_str().unwrap();
        let (fw, s_fw) = run_ok(file, "inproc", &format!("{tag}-inproc"), &[]);
        let (refr, s_ref) = run_ok(file, "reference", &format!("{tag}-reference"), &[]);
        for s in [&s_fw, &s_ref] {
            assert_eq!(s["collisions"], 0, "{tag}: {s}");
            let h = s["min_true_barrier_value"].as_f64().expect("judged");
            assert!(h >= 0.0, "{tag}: min true h - delta {h}");
            let margin = s["min_clearance_margin_m"].as_f64().expect("judged");
            assert!(margin >= 0.0, "{tag}: true distance − √δ = {margin}");
        }
        let (p, q) = (
            positions(&fw.join("trajectory.csv")),
            positions(&refr.join("trajectory.csv")),
        );
        let gap = |(a, b): (&[f64; 3], &[f64; 3])| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        // Up to the stall in front of the first obstacle (centre at north 0): when and to
        // which side the vehicle slides off it depends on rounding, so only the approach is
        // compared.
        let approach = q.iter().position(|b| b[0] > -2.0).expect("it gets there");
        let worst = p.iter().zip(&q).take(approach).map(gap).fold(0.0, f64::max);
        let overall = p.iter().zip(&q).map(gap).fold(0.0, f64::max);
        eprintln!(
            "{tag}: min true h - delta {} (firmware) {} (reference), max |p_fw - p_ref| = \
             {worst:.3e} m on the approach, {overall:.3e} m overall",
            s_fw["min_true_barrier_value"], s_ref["min_true_barrier_value"]
        );
        assert!(worst < 0.01, "{tag}: the firmware strays {worst} m");
    }
}

/// Over a serial line (a socat PTY pair: a byte stream, not datagrams) the firmware flies
/// Example 4 exactly as over iceoryx2: the same bytes in trajectory.csv.
#[test]
fn example4_over_serial_is_byte_identical_to_iceoryx2() {
    let pty = PtyPair::start(&out_dir("ex4-serial-pty"))
        .expect("socat runs (the serial tests need it: apt-get install socat)");
    let (ser, s_ser) = run_ok(
        "example4-quadrotor-dfl.toml",
        &format!("serial:{}", pty.sim.display()),
        "ex4-serial",
        &[
            "--duration",
            "3",
            "--firmware-link",
            &format!("serial:{}", pty.firmware.display()),
        ],
    );
    let (ice, _) = run_ok(
        "example4-quadrotor-dfl.toml",
        "iceoryx2",
        "ex4-serial-iceoryx2",
        &["--duration", "3"],
    );
    assert_eq!(s_ser["ticks"], 3001);
    assert_eq!(s_ser["link_errors"], 0, "{s_ser}");
    assert_eq!(
        std::fs::read(ser.join("trajectory.csv")).unwrap(),
        std::fs::read(ice.join("trajectory.csv")).unwrap(),
        "serial and iceoryx2 differ"
    );
}

#[test]
fn malformed_frames_are_dropped_and_counted_and_change_nothing() {
    let ex4 = "example4-quadrotor-dfl.toml";
    for transport in ["udp:127.0.0.1:0", "iceoryx2"] {
        let tag = if transport == "iceoryx2" {
            "faults-ice"
        } else {
            "faults-udp"
        };
        let (clean, s_clean) = run_ok(
            ex4,
            transport,
            &format!("{tag}-clean"),
            &["--duration", "3"],
        );
        let (bad, s_bad) = run_ok(
            ex4,
            transport,
            tag,
            &["--duration", "3", "--inject-faults", "30"],
        );
        // 100 injections of 4 bad frames each; garbage counts by bytes, so at least 400.
        let errors = s_bad["link_errors"].as_u64().unwrap();
        assert!(
            errors >= 400,
            "{transport}: only {errors} link errors counted"
        );
        assert_eq!(s_clean["link_errors"], 0);
        assert_eq!(s_bad["ticks"], s_clean["ticks"], "every tick ran");
        assert_eq!(
            std::fs::read(bad.join("trajectory.csv")).unwrap(),
            std::fs::read(clean.join("trajectory.csv")).unwrap(),
            "{transport}: the bad frames changed the flight"
        );
    }
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn firmware(port: u16) -> Child {
    Command::new(SIM)
        .args([
            "firmware",
            "--sim",
            &format!("udp:127.0.0.1:{port}"),
            // Tests run in parallel: no client links on the fixed ports.
            "--no-clients",
            "--quiet",
        ])
        .stdin(Stdio::null())
        .spawn()
        .expect("the firmware starts")
}

fn sim_external(port: u16, out: &Path, extra: &[&str]) -> Child {
    let s = scenario("example4-quadrotor-dfl.toml");
    let spec = format!("udp:127.0.0.1:{port}");
    let mut args = vec![
        "run",
        s.to_str().unwrap(),
        "--transport",
        &spec,
        "--firmware",
        "external",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    Command::new(SIM)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("cbfly-sim starts")
}

fn wait_exit(c: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let t = Instant::now();
    while t.elapsed() < limit {
        if let Some(s) = c.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// Waits until the run has flown at least some ticks (its trajectory is written only at the
/// end, so watch the flight log grow instead).
fn wait_flying(out: &Path) {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(60) {
        if std::fs::metadata(out.join("flight.tlog"))
            .map(|m| m.len() > 200_000)
            .unwrap_or(false)
        {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("the run did not start flying");
}

#[test]
fn a_dead_firmware_stops_the_simulator_with_its_outputs_written() {
    let port = free_udp_port();
    let out = out_dir("firmware-dies");
    let mut sim = sim_external(port, &out, &[]);
    let mut fw = firmware(port);
    wait_flying(&out);
    fw.kill().unwrap();
    fw.wait().unwrap();
    let status = wait_exit(&mut sim, Duration::from_secs(60)).expect("cbfly-sim stops");
    assert_eq!(status.code(), Some(1), "a non-zero exit");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let error = summary["error"].as_str().expect("the summary says why");
    assert!(error.contains("firmware"), "{error}");
    let rows = std::fs::read_to_string(out.join("trajectory.csv"))
        .unwrap()
        .lines()
        .count();
    assert!(rows > 2, "the trajectory so far is written ({rows} lines)");
    assert!(summary["ticks"].as_u64().unwrap() < 35_000);
}

/// In lockstep the firmware's clock is the simulator's: a simulator that dies is, to the
/// firmware, a world that stopped (as in PX4's lockstep). It says so once, stays alive and
/// holds; a new simulator's clock starts again, which the firmware takes for a new simulator
/// (disarmed, docs/reliability.md §4), and that one flies.
#[test]
fn a_dead_simulator_pauses_the_firmware_and_a_new_one_flies_again() {
    let port = free_udp_port();
    let mut fw = firmware(port);
    let out_a = out_dir("sim-dies-a");
    let mut a = sim_external(port, &out_a, &[]);
    wait_flying(&out_a);
    a.kill().unwrap();
    a.wait().unwrap();
    // Listen where the simulator was: the firmware must say that it holds.
    let sock = UdpSocket::bind(("127.0.0.1", port)).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut parser = FrameParser::new();
    let mut buf = [0u8; 2048];
    let t = Instant::now();
    let mut paused = None;
    while paused.is_none() && t.elapsed() < Duration::from_secs(20) {
        if let Ok(n) = sock.recv(&mut buf) {
            parser.push(&buf[..n], |f| {
                if let Some(m) = f.decode::<Statustext>() {
                    let text = String::from_utf8_lossy(&m.text).into_owned();
                    if text.starts_with("simulator paused") {
                        paused = Some(text);
                    }
                }
            });
            parser.end_of_datagram(|_| {});
        }
    }
    assert!(
        paused.is_some(),
        "no 'simulator paused' STATUSTEXT after the simulator died"
    );
    assert!(fw.try_wait().unwrap().is_none(), "the firmware stays alive");
    drop(sock);
    // A new simulator flies with the same firmware.
    let out_b = out_dir("sim-dies-b");
    let mut b = sim_external(port, &out_b, &["--duration", "3"]);
    let status = wait_exit(&mut b, Duration::from_secs(120)).expect("the second run ends");
    let mut err = String::new();
    if let Some(mut e) = b.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    assert!(status.success(), "the second run failed: {err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_b.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["ticks"], 3001);
    assert_eq!(summary["collisions"], 0);
    fw.kill().unwrap();
    fw.wait().unwrap();
}

#[test]
fn a_real_time_run_reports_its_deadline_statistics() {
    let (_, s) = run_ok(
        "example4-quadrotor-dfl.toml",
        "udp:127.0.0.1:0",
        "realtime",
        &["--realtime", "--duration", "2"],
    );
    let fw = &s["firmware"];
    assert_eq!(fw["timing"], "realtime");
    assert!(fw["ticks"].as_u64().unwrap() > 0, "{fw}");
    for key in [
        "deadline_misses",
        "max_compute_us",
        "mean_compute_us",
        "sim_late_steps",
        "sim_max_late_us",
    ] {
        assert!(fw[key].is_number(), "{key} missing: {fw}");
    }
    assert!(s["deadline_misses"].is_number());
    assert_eq!(s["ticks"], 2001);
    // The firmware's diagnostics are recorded as in lockstep: h − δ over the obstacles (far
    // from both in these 2 s, so well above 0) and the tracking error of a start off the path.
    let h = s["min_barrier_value"]
        .as_f64()
        .expect("min_barrier_value measured");
    assert!(h > 0.5, "{s}");
    assert!(
        s["tracking_rmse_m"].as_f64().is_some_and(|e| e > 0.0),
        "{s}"
    );
}

#[test]
fn the_flight_log_decodes_with_pymavlink() {
    let (out, s) = run_ok(
        "example1-point-mass.toml",
        "inproc",
        "tlog",
        &["--duration", "2"],
    );
    let tlog = out.join("flight.tlog");
    let script = r#"
import sys, collections, warnings
warnings.filterwarnings("ignore")
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], dialect="ardupilotmega")
counts = collections.Counter()
while True:
    msg = m.recv_match(blocking=False)
    if msg is None:
        break
    counts[msg.get_type()] += 1
for k, v in sorted(counts.items()):
    print(k, v)
"#;
    let o = Command::new(python())
        .arg("-c")
        .arg(script)
        .arg(&tlog)
        .output()
        .expect("python runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let count = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{name} ")))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    let ticks = s["ticks"].as_u64().unwrap();
    // One set-up tick at t = -dt, then the run's.
    assert_eq!(count("HIL_SENSOR"), ticks + 1, "{text}");
    assert_eq!(count("HIL_ACTUATOR_CONTROLS"), ticks + 1, "{text}");
    assert_eq!(count("ODOMETRY"), ticks + 1, "{text}");
    assert!(
        count("HEARTBEAT") >= 1 && count("PARAM_VALUE") > 10 && count("COMMAND_ACK") == 2,
        "{text}"
    );
    assert_eq!(count("BAD_DATA"), 0, "{text}");
}
