//! Offboard clients fly the firmware on the emulated microcontroller: `cbfly-sim sitl
//! --firmware qemu` (the Cortex-M4F image on QEMU's mps2-an386, its simulator link on UART0,
//! its offboard API and ground-station links on UART1 and UART2, bridged to PX4's UDP ports of
//! the instance) against the interop scripts, the pymavlink ones unchanged from the host
//! firmware's tests:
//!
//! - `pymavlink_gcs_startup.py` (MAVProxy's and QGroundControl's start-up: AUTOPILOT_VERSION,
//!   the full parameter list, mission/fence/rally downloads) and `pymavlink_params.py` (a set
//!   and a refused one) on the ground-station link, then `mcu_takeoff.py` on the offboard API
//!   link (health, home, arm, take-off, a climb), then `mcu_mavsdk4.py` (MAVSDK 4 finds the
//!   autopilot, reads the parameter set before, sees health and the armed state), all against
//!   one sitl; the climb is then checked on the plant's true state (summary.json);
//! - `signing.py --shared-link` against a sitl started with `--signing-key`: the image verifies
//!   and signs on its client UARTs.
//!
//! The sitl is `cbfly_tests::cbfly_sim!`, the image the release build for thumbv7em-none-eabihf. The
//! sitl runs as fast as QEMU's UART model moves the simulator's bytes (about 1/30 of real
//! time), so these tests are slow; they run one at a time. Logs are kept under the test's
//! temporary directory (`mcu_sitl/`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use cbfly_tests::harness::{python, run_client, tail, wait_ready, workspace_root};
use serde_json::Value;

/// How long the sitl may take to print `ready` (QEMU re-certifies after each parameter the
/// set-up changes, for seconds each).
const READY_TIMEOUT: Duration = Duration::from_secs(180);
/// What a client is told (`--timeout`); it is killed after a margin more.
const CLIENT_TIMEOUT_S: u64 = 240;
/// How long the sitl may take to exit after SIGTERM.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);
/// The key of the signed sitl.
const KEY_HEX: &str = "5a1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f7";

/// One QEMU sitl at a time (each keeps a core busy).
static SERIAL: Mutex<()> = Mutex::new(());

fn tmp_dir(tag: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("mcu_sitl")
        .join(tag);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temporary dir");
    d
}

fn log_tail(path: &Path) -> String {
    tail(&std::fs::read_to_string(path).unwrap_or_default(), 40)
}

/// The image, built for the MCU (a no-op when up to date).
fn image() -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let status = Command::new(cargo)
        .current_dir(workspace_root())
        .args(["build", "--quiet", "--release", "--target"])
        .args(["thumbv7em-none-eabihf", "-p", "cbfly-mcu"])
        .status()
        .expect("cargo runs");
    assert!(status.success(), "the cbfly-mcu image builds");
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map_or_else(|| workspace_root().join("target"), PathBuf::from);
    let elf = target.join("thumbv7em-none-eabihf/release/cbfly-mcu");
    assert!(elf.exists(), "{}", elf.display());
    elf
}

/// A running `cbfly-sim sitl --firmware qemu`; on drop (a failed test) SIGTERMed, so that it
/// stops QEMU, and SIGKILLed if still running after 5 s.
struct Sitl {
    child: Child,
    log: PathBuf,
    instance: u16,
}

impl Sitl {
    fn start(dir: &Path, instance: u16, extra: &[&std::ffi::OsStr]) -> Sitl {
        let log = dir.join("sitl.log");
        let mut child = Command::new(cbfly_tests::cbfly_sim!())
            .args([
                "sitl",
                "--firmware",
                "qemu",
                "--instance",
                &instance.to_string(),
            ])
            .arg("--firmware-image")
            .arg(image())
            .args(extra)
            .arg("--out")
            .arg(dir.join("out"))
            .current_dir(workspace_root())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&log).expect("sitl log"))
            .spawn()
            .expect("cbfly-sim sitl starts");
        let stdout = child.stdout.take().expect("stdout");
        let sitl = Sitl {
            child,
            log,
            instance,
        };
        if let Err(e) = wait_ready(stdout, &sitl.log, READY_TIMEOUT) {
            panic!("cbfly-sim sitl --firmware qemu: {e}");
        }
        sitl
    }

    /// Runs the interop script `name` with `args` against this sitl; returns its JSON line
    /// after asserting that it exited 0 with `"ok": true`.
    fn client(&self, dir: &Path, name: &str, args: &[&std::ffi::OsStr]) -> Value {
        let mut cmd = Command::new(python("CBFLY_PYTHON", ".venv"));
        cmd.arg(workspace_root().join("tests/interop").join(name))
            .args(["--instance", &self.instance.to_string()])
            .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()])
            .args(args)
            .current_dir(workspace_root());
        let run = run_client(cmd, name, Duration::from_secs(CLIENT_TIMEOUT_S + 30));
        std::fs::write(dir.join(format!("{name}.log")), &run.stderr).ok();
        let json = run.json();
        // Every check of the script's header held, by the client's own account.
        assert!(
            run.ok(),
            "{name}: exit {:?}\nresult: {json}\nclient stderr:\n{}\nsitl stderr:\n{}",
            run.status,
            tail(&run.stderr, 40),
            log_tail(&self.log)
        );
        eprintln!("{name}: {json}");
        json
    }

    /// SIGTERM, and the exit within [`STOP_TIMEOUT`].
    fn stop(mut self) {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let until = Instant::now() + STOP_TIMEOUT;
        while self.child.try_wait().expect("wait sitl").is_none() {
            assert!(
                Instant::now() < until,
                "the sitl did not exit within {STOP_TIMEOUT:?} of SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Sitl {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pid = self.child.id().to_string();
            let _ = Command::new("kill").args(["-TERM", &pid]).status();
            let until = Instant::now() + Duration::from_secs(5);
            while Instant::now() < until && matches!(self.child.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

#[test]
fn pymavlink_and_mavsdk_set_up_and_take_off_with_the_mcu_on_qemu() {
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tmp_dir("clients");
    let sitl = Sitl::start(&dir, 41, &[]);
    let startup = sitl.client(&dir, "pymavlink_gcs_startup.py", &[]);
    let params = sitl.client(&dir, "pymavlink_params.py", &[]);
    let takeoff = sitl.client(&dir, "mcu_takeoff.py", &[]);
    sitl.client(&dir, "mcu_mavsdk4.py", &[]);
    sitl.stop();
    // The full parameter list came over the ground-station UART, and the set was echoed.
    let p = &startup["params"];
    assert!(
        p["count"].as_u64().unwrap_or(0) > 0 && p["received"] == p["count"],
        "{startup}"
    );
    assert_eq!(params["MIS_TAKEOFF_ALT"]["echo"], 3.0, "{params}");
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("out/summary.json")).expect("summary.json"),
    )
    .expect("summary.json parses");
    assert_eq!(
        summary["firmware"]["runs_on"], "cbfly-mcu on QEMU mps2-an386 (Cortex-M4F)",
        "{summary}"
    );
    assert_eq!(summary["transport"], "serial (QEMU mps2-an386 UART0)");
    assert_eq!(summary["sitl"]["end"], "stopped", "{summary}");
    // The climb the client saw in its telemetry happened to the plant: its true height.
    let reported = takeoff["height_m"].as_f64().expect("height_m");
    let true_max = summary["sitl"]["max_height_m"]
        .as_f64()
        .expect("max_height_m");
    assert!(
        true_max >= 0.3 && true_max + 0.05 >= reported,
        "true height {true_max} m, reported {reported} m: {summary}"
    );
    assert!(summary["sitl"]["armed_s"].as_f64().unwrap_or(0.0) > 0.0);
}

#[test]
fn the_mcu_on_qemu_verifies_and_signs_on_its_client_uarts() {
    let _one = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = tmp_dir("signing");
    let key = dir.join("key.hex");
    std::fs::write(&key, format!("{KEY_HEX}\n")).expect("key file");
    let sitl = Sitl::start(&dir, 232, &["--signing-key".as_ref(), key.as_os_str()]);
    sitl.client(
        &dir,
        "signing.py",
        &[
            "--shared-link".as_ref(),
            "--key-file".as_ref(),
            key.as_os_str(),
        ],
    );
    sitl.stop();
    // The firmware that verified and signed was the image on QEMU.
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("out/summary.json")).expect("summary.json"),
    )
    .expect("summary.json parses");
    assert_eq!(
        summary["firmware"]["runs_on"],
        "cbfly-mcu on QEMU mps2-an386 (Cortex-M4F)"
    );
}
