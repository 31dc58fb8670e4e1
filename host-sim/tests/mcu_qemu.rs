//! The firmware on an emulated microcontroller, end to end: the `cbfly-mcu` image built for
//! the Cortex-M4F and run by QEMU's `mps2-an386`, the simulator link on its UART0 (a
//! pseudo-terminal). `cbfly-sim run --firmware qemu` flies Example 4 with no collision and to
//! the bit as the host firmware does (the same libm: every actuator command identical); a
//! flood of malformed frames is dropped, counted and changes nothing; pymavlink talks the
//! parameter protocol straight over the UART; the fence arrives over the mission protocol on it;
//! in real-time mode the image ticks on SysTick.
//!
//! Needs `qemu-system-arm` (Debian's package; scripts/test installs it) and the thumbv7em
//! target (the test builds the image with cargo).

use cbfly_sim::sitl::qemu::QemuOptions;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

use cbfly_link::messages::HilActuatorControls;
use cbfly_link::{Frame, FrameParser, Message};

mod support;
use support::python;

const SIM: &str = env!("CARGO_BIN_EXE_cbfly-sim");
/// Seconds of Example 4 flown (QEMU's UART model takes one byte per main-loop pass, so a
/// lockstep tick costs about 20 ms of wall time here).
const SECONDS: &str = "1.2";
const TICKS: u64 = 1201;

/// The image, built once for all tests (a no-op when up to date).
fn image() -> &'static Path {
    static IMAGE: OnceLock<PathBuf> = OnceLock::new();
    IMAGE.get_or_init(|| {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(root)
            .args([
                "build",
                "--release",
                "--target",
                "thumbv7em-none-eabihf",
                "-p",
                "cbfly-mcu",
            ])
            .status()
            .expect("cargo runs");
        assert!(status.success(), "the cbfly-mcu image builds");
        let target =
            std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
        let elf = target.join("thumbv7em-none-eabihf/release/cbfly-mcu");
        assert!(elf.exists(), "{}", elf.display());
        elf
    })
}

fn out_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mcu").join(tag);
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

/// `cbfly-sim run` Example 4 for [`SECONDS`] with `extra`; its directory and summary.
fn fly(tag: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    fly_scenario(tag, "example4-quadrotor-dfl.toml", SECONDS, extra)
}

/// `cbfly-sim run SCENARIO` for `seconds` with `extra`; its directory and summary.
fn fly_scenario(
    tag: &str,
    name: &str,
    seconds: &str,
    extra: &[&str],
) -> (PathBuf, serde_json::Value) {
    let out = out_dir(tag);
    let mut args = vec![
        "run".to_string(),
        scenario(name).display().to_string(),
        "--duration".into(),
        seconds.into(),
        "--out".into(),
        out.display().to_string(),
        "--quiet".into(),
    ];
    args.extend(extra.iter().map(|s| (*s).to_string()));
    let o: Output = Command::new(SIM)
        .args(&args)
        .stdin(Stdio::null())
        .output()
        .expect("cbfly-sim runs");
    assert!(
        o.status.success(),
        "{tag}: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (out, summary)
}

fn on_qemu(tag: &str, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let image = image().display().to_string();
    let mut args = vec!["--firmware", "qemu", "--firmware-image", image.as_str()];
    args.extend_from_slice(extra);
    fly(tag, &args)
}

/// The firmware's frames (system 1) in a flight log (8-byte timestamps before frames).
fn firmware_frames(tlog: &Path) -> Vec<Frame> {
    let bytes = std::fs::read(tlog).unwrap();
    let mut frames = Vec::new();
    let mut at = 0;
    while at + 8 < bytes.len() {
        let f = &bytes[at + 8..];
        let len = match f[0] {
            0xFD => 12 + usize::from(f[1]) + if f[2] & 1 != 0 { 13 } else { 0 },
            0xFE => 8 + usize::from(f[1]),
            b => panic!("not a frame start: {b:#x} at {at}"),
        };
        frames.extend_from_slice(&f[..len]);
        at += 8 + len;
    }
    let mut parser = FrameParser::new();
    let mut out = Vec::new();
    parser.push(&frames, |f| {
        if f.header.system_id == 1 {
            out.push(*f);
        }
    });
    out
}

/// The firmware's HIL_ACTUATOR_CONTROLS in a flight log.
fn actuator_commands(tlog: &Path) -> Vec<HilActuatorControls> {
    firmware_frames(tlog)
        .iter()
        .filter(|f| f.message_id == HilActuatorControls::ID)
        .map(|f| f.decode().unwrap())
        .collect()
}

fn bits(a: &HilActuatorControls) -> (u64, u64, [u32; 16], u8) {
    (a.time_usec, a.flags, a.controls.map(f32::to_bits), a.mode)
}

#[test]
fn example4_flies_on_the_mcu_as_on_the_host_to_the_bit_and_survives_a_malformed_flood() {
    let (mcu, s) = on_qemu("ex4-qemu", &[]);
    let (host, h) = fly("ex4-host", &["--transport", "iceoryx2"]);
    // It flew on the MCU, every tick, with no collision and nothing dropped.
    assert_eq!(
        s["firmware"]["runs_on"],
        "cbfly-mcu on QEMU mps2-an386 (Cortex-M4F)"
    );
    assert_eq!(h["firmware"]["runs_on"], "cbfly-fw (host)");
    assert_eq!(s["ticks"], TICKS, "{s}");
    assert_eq!(s["collisions"], 0);
    assert_eq!(s["link_errors"], 0, "{s}");
    // The same trajectory, and every actuator command identical in every bit.
    assert_eq!(
        std::fs::read(mcu.join("trajectory.csv")).unwrap(),
        std::fs::read(host.join("trajectory.csv")).unwrap(),
        "the MCU and the host flew differently"
    );
    let (a, b) = (
        actuator_commands(&mcu.join("flight.tlog")),
        actuator_commands(&host.join("flight.tlog")),
    );
    assert!(a.len() as u64 >= TICKS, "{} commands", a.len());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(x), bits(y), "at {} us", x.time_usec);
    }
    assert!(a.iter().any(|c| c.controls[0] > 0.1), "motors commanded");

    // Four malformed frames every 30 ticks over the UART: dropped, counted, nothing changed.
    let (bad, f) = on_qemu("ex4-qemu-faults", &["--inject-faults", "30"]);
    let errors = f["link_errors"].as_u64().unwrap();
    assert!(
        errors >= 4 * (TICKS / 30),
        "only {errors} link errors counted"
    );
    assert_eq!(f["ticks"], TICKS, "every tick ran");
    assert_eq!(
        std::fs::read(bad.join("trajectory.csv")).unwrap(),
        std::fs::read(mcu.join("trajectory.csv")).unwrap(),
        "the malformed frames changed the flight"
    );
}

/// pymavlink on the UART: the whole parameter list, a value set and echoed, a value out of its
/// range refused (the old one echoed), and after a burst of garbage bytes the firmware still
/// answers.
const PARAM_SCRIPT: &str = r#"
import json, sys, time
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1], baud=115200, source_system=255, source_component=190)
hb = m.wait_heartbeat(timeout=30)
assert hb is not None, "no HEARTBEAT"
def values(seconds, name=None):
    got, end = [], time.time() + seconds
    while time.time() < end:
        v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if v is not None and (name is None or v.param_id == name):
            got.append(v)
    return got
m.mav.param_request_list_send(1, 1)
listed = values(8)
m.mav.param_set_send(1, 1, b"COM_STATE_LOSS", 0.7, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
ok = values(2, "COM_STATE_LOSS")
m.mav.param_set_send(1, 1, b"COM_STATE_LOSS", 1e9, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
refused = values(2, "COM_STATE_LOSS")
m.write(bytes(range(256)) * 8)
m.mav.param_request_read_send(1, 1, b"COM_STATE_LOSS", -1)
after = values(3, "COM_STATE_LOSS")
print(json.dumps({
    "count": listed[0].param_count if listed else None,
    "indices": sorted({v.param_index for v in listed}),
    "ok": [v.param_value for v in ok],
    "refused": [v.param_value for v in refused],
    "after": [v.param_value for v in after],
}))
"#;

#[test]
fn pymavlink_speaks_the_parameter_protocol_over_the_uart() {
    let (child, ptys) =
        cbfly_sim::sitl::qemu::start(image(), &QemuOptions::default(), false).expect("QEMU starts");
    let pty = ptys.sim;
    // Killed and reaped at the end, whatever happens.
    let _running = cbfly_sim::sitl::process::Running::Process(child);
    let o = Command::new(python())
        .args(["-c", PARAM_SCRIPT, &pty])
        .stdin(Stdio::null())
        .output()
        .expect("python runs");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let count = r["count"].as_u64().expect("the list came");
    assert_eq!(count as usize, cbfly_runtime::params::COUNT);
    let indices: Vec<u64> = r["indices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(indices, (0..count).collect::<Vec<_>>(), "every index");
    let close = |v: &serde_json::Value| (v.as_f64().unwrap() - 0.7).abs() < 1e-6;
    assert!(r["ok"].as_array().unwrap().iter().any(close), "{r}");
    assert!(
        !r["refused"].as_array().unwrap().is_empty()
            && r["refused"].as_array().unwrap().iter().all(close),
        "{r}"
    );
    assert!(r["after"].as_array().unwrap().iter().any(close), "{r}");
}

/// The image in real-time mode (`-append realtime`): with no simulator traffic at all, it ticks
/// on SysTick at `COM_RATE_HZ` (1 kHz) and answers each tick on the UART.
#[test]
fn in_real_time_the_image_ticks_on_systick_with_no_simulator_traffic() {
    use cbfly_link::transport::{open, Role, TransportSpec};
    let realtime = QemuOptions {
        realtime: true,
        ..QemuOptions::default()
    };
    let (child, ptys) =
        cbfly_sim::sitl::qemu::start(image(), &realtime, false).expect("QEMU starts");
    let pty = ptys.sim;
    let _running = cbfly_sim::sitl::process::Running::Process(child);
    let mut link = open(
        &TransportSpec::Serial {
            path: pty,
            baud: 115_200,
        },
        Role::Simulator,
    )
    .expect("the UART opens");
    let mut parser = FrameParser::new();
    let mut commands: Vec<HilActuatorControls> = Vec::new();
    let mut buf = [0u8; 4096];
    // Read until 300 actuator messages came (QEMU's start and the UART's pace aside, about
    // 0.3 s of the image's time); the bound only keeps a broken image from hanging the test.
    let give_up = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while commands.len() < 300 && std::time::Instant::now() < give_up {
        let _ = link.wait_readable(std::time::Duration::from_millis(100));
        let n = link.recv(&mut buf).expect("the UART reads");
        parser.push(&buf[..n], |f| {
            if f.message_id == HilActuatorControls::ID {
                commands.push(f.decode().unwrap());
            }
        });
    }
    assert!(
        commands.len() >= 300,
        "{} actuator messages",
        commands.len()
    );
    // Real time: no lockstep flag, stamped with the board's clock, always forward.
    assert!(commands.iter().all(|c| c.flags == 0));
    assert!(commands.windows(2).all(|w| w[1].time_usec > w[0].time_usec));
    // One tick per SysTick period: on the image's own clock the ticks are 1,000 µs apart (the
    // median spacing; a period missed when the host is loaded makes a longer one).
    let mut gaps: Vec<u64> = commands
        .windows(2)
        .map(|w| w[1].time_usec - w[0].time_usec)
        .collect();
    gaps.sort_unstable();
    let median = gaps[gaps.len() / 2];
    assert!(
        (900..=1_100).contains(&median),
        "median spacing {median} µs"
    );
}

/// Fence circles reach the MCU over the mission protocol on its UART, as from a ground station:
/// the fenced square (four cylinders) flies on the MCU as on the host, to the bit.
#[test]
fn the_fence_protocol_works_over_the_uart_and_the_fenced_flight_matches_the_host() {
    let square = "soak-fenced-square.toml";
    let image = image().display().to_string();
    let (mcu, _) = fly_scenario(
        "fence-qemu",
        square,
        "0.4",
        &["--firmware", "qemu", "--firmware-image", image.as_str()],
    );
    let (host, _) = fly_scenario("fence-host", square, "0.4", &["--transport", "iceoryx2"]);
    let (a, b) = (
        actuator_commands(&mcu.join("flight.tlog")),
        actuator_commands(&host.join("flight.tlog")),
    );
    assert!(a.len() >= 400, "{} commands", a.len());
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(bits(x), bits(y), "at {} us", x.time_usec);
    }
    // The fence was uploaded: the MCU answered the mission protocol with MISSION_ACK accepted.
    let acks = mission_acks(&mcu.join("flight.tlog"));
    assert!(acks.contains(&0), "MISSION_ACK results {acks:?}");
}

/// The results of the firmware's MISSION_ACKs in a flight log.
fn mission_acks(tlog: &Path) -> Vec<u8> {
    use cbfly_link::messages::MissionAck;
    firmware_frames(tlog)
        .iter()
        .filter(|f| f.message_id == MissionAck::ID)
        .map(|f| f.decode::<MissionAck>().unwrap().type_)
        .collect()
}
