//! The `cbfly-sim` command line: `run SCENARIO --out DIR` writes summary.json with the keys of
//! docs/outputs.md, a trajectory.csv whose header matches its rows, and a PNG picture; bad usage
//! and bad scenarios exit with status 2 and a message, writing nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cbfly-sim"))
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cbfly-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A short version of a bundled scenario (the first `seconds` of it).
fn short_scenario(name: &str, seconds: f64, dir: &Path) -> PathBuf {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(format!("{name}.toml"));
    let text = std::fs::read_to_string(src).unwrap();
    let line = text.lines().find(|l| l.starts_with("duration_s")).unwrap();
    let short = text.replace(line, &format!("duration_s = {seconds}"));
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(format!("{name}-short.toml"));
    std::fs::write(&path, short).unwrap();
    path
}

#[test]
fn run_writes_summary_csv_and_picture() {
    let dir = temp_dir("run");
    let scenario = short_scenario("example3-quadrotor-hierarchical", 2.0, &dir);
    let out = dir.join("out");
    let status = bin()
        .args([
            "run",
            scenario.to_str().unwrap(),
            "--transport",
            "inproc",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "scenario",
        "duration_s",
        "ticks",
        "min_obstacle_distance_m",
        "min_barrier_value",
        "collisions",
        "tracking_rmse_m",
        "filter_active_s",
        "deadline_misses",
        "link_errors",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["scenario"], "example3-quadrotor-hierarchical");
    assert_eq!(summary["ticks"], 2001);
    assert_eq!(summary["duration_s"], 2.0);

    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        cbfly_sim::output::CSV_HEADER.split(',').collect::<Vec<_>>()
    );
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 201); // 100 rows per second, both ends
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert!((rows[200][0] - 2.0).abs() < 1e-9);

    let png = std::fs::read(out.join("run.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    // The width and height of the IHDR chunk: three panels side by side.
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(png[20..24].try_into().unwrap());
    assert!(width > 2 * height, "{width} x {height}");
    let svg = std::fs::read_to_string(out.join("run.svg")).unwrap();
    assert!(svg.contains(">reference<") && svg.contains(">clearance √δ<"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn without_a_scenario_it_runs_example4() {
    let dir = temp_dir("default");
    let out = dir.join("out");
    let output = bin()
        .args(["run", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["scenario"], "example4-quadrotor-dfl");
    assert_eq!(summary["collisions"], 0);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn progress_is_shown_for_a_run() {
    let dir = temp_dir("progress");
    let scenario = short_scenario("example1-point-mass", 1.0, &dir);
    let output = bin()
        .args(["run", scenario.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert!(output.status.success());
    let err = String::from_utf8_lossy(&output.stderr);
    assert!(err.contains("50%") && err.contains("100%"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_usage_and_bad_scenarios_exit_2_and_write_nothing() {
    let dir = temp_dir("bad");
    let out = dir.join("out");
    let bad = bin()
        .args(["run", "--transport", "carrier-pigeon"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--transport"));

    let scenario = short_scenario("example1-point-mass", 1.0, &dir);
    let text = std::fs::read_to_string(&scenario).unwrap();
    std::fs::write(&scenario, text.replace("kp = 100.0", "kp = -100.0")).unwrap();
    let refused = bin()
        .args(["run", scenario.to_str().unwrap(), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(2));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("tracking.kp") && err.contains(":29:"), "{err}");
    assert!(!out.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn sitl_options_that_do_not_apply_to_the_firmware_on_qemu_are_refused_by_name() {
    // QEMU's UART0 is the simulator link: --transport and --firmware-link do not apply.
    for (flag, value) in [
        ("--transport", "udp"),
        ("--firmware-link", "udp:127.0.0.1:9"),
    ] {
        let o = bin()
            .args([
                "sitl",
                "--firmware",
                "qemu",
                "--instance",
                "251",
                flag,
                value,
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag}: {err}");
        assert!(
            err.contains("--firmware qemu") && err.contains(flag),
            "{err}"
        );
    }
    // An image for a firmware that is not the QEMU one.
    let o = bin()
        .args([
            "sitl",
            "--instance",
            "251",
            "--firmware-image",
            "/x/cbfly-mcu",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--firmware-image is for --firmware qemu"),
        "{err}"
    );
}
