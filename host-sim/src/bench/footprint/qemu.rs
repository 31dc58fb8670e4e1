//! Running the `cbfly-stack` image under QEMU and reading what it prints.
//!
//! `qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic
//! -semihosting-config enable=on,target=native -icount shift=0 -kernel ELF`: the image
//! prints `cbfly-stack KEY=VALUE` lines over semihosting and exits through semihosting
//! (QEMU's exit status is the image's). It flies the scenario once per obstacle count N; the
//! figures of that run are keyed `nN.KEY`, the calibration and the painted size are common.
//! `-icount shift=0` makes QEMU's virtual clock advance 1 ns per instruction, so the image's
//! SysTick counts are instruction counts, and the run is deterministic.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The emulator.
pub const QEMU: &str = "qemu-system-arm";

/// The arguments before `-kernel ELF`.
pub const QEMU_ARGS: &[&str] = &[
    "-cpu",
    "cortex-m4",
    "-machine",
    "mps2-an386",
    "-nographic",
    "-semihosting-config",
    "enable=on,target=native",
    "-icount",
    "shift=0",
];

/// Why the run gave nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum QemuError {
    /// `qemu-system-arm` is not installed.
    Missing,
    /// It ran and failed (the message says how).
    Failed(String),
}

/// What the image reported.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct McuRun {
    /// Stack painted below the measuring function \[bytes\].
    pub paint_bytes: u64,
    /// Instructions per SysTick count (calibrated on a loop of known length, rounded to a
    /// whole number when within 0.1 % of one).
    pub instructions_per_count: f64,
    /// One run per obstacle count, in the image's order.
    pub runs: Vec<ObstacleRun>,
}

/// The scenario flown with one obstacle count, from a fresh firmware (the image's `nN.KEY`
/// lines).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ObstacleRun {
    /// Spheres reported each tick.
    pub obstacles: u64,
    /// Deepest stack of the set-up cycles (pre-arm check, arming) \[bytes\]; `None`: beyond
    /// the painted region.
    pub setup_stack_bytes: Option<u64>,
    /// Deepest stack of the first tick, which engages the controller \[bytes\].
    pub engage_stack_bytes: Option<u64>,
    /// Deepest stack of the ticks after it \[bytes\].
    pub flying_stack_bytes: Option<u64>,
    /// Instructions of the longest set-up cycle.
    pub setup_instructions_max: f64,
    /// Instructions of the first tick's cycle.
    pub engage_instructions: f64,
    /// Instructions per cycle in flight: min, median, p99, max.
    pub flying_instructions: [f64; 4],
    /// Median instructions in flight of framing the datagram (parser and CRC only).
    pub decode_instructions_median: f64,
    /// Median instructions in flight of encoding the tick's two replies.
    pub encode_instructions_median: f64,
    /// Ticks run.
    pub ticks: u64,
    /// HIL_ACTUATOR_CONTROLS answered for their tick.
    pub actuator_frames: u64,
    /// Ticks with the barrier filter active.
    pub filter_active_ticks: u64,
    /// The fewest obstacles in the firmware's table on a tick in flight.
    pub table_obstacles_min: u64,
    /// The last tick's datagram (the obstacle reports, ODOMETRY, HIL_SENSOR) \[bytes\].
    pub datagram_bytes: u64,
    /// Armed after the set-up.
    pub armed: bool,
}

impl ObstacleRun {
    /// Median instructions of a tick in flight.
    pub fn median_instructions(&self) -> f64 {
        self.flying_instructions[1]
    }

    /// The most instructions of a tick in flight.
    pub fn max_instructions(&self) -> f64 {
        self.flying_instructions[3]
    }

    /// The median tick in flight less its framing and encoding: messages read, autopilot,
    /// control step, housekeeping (the medians need not be of one tick, so this is a split,
    /// not a measurement).
    pub fn rest_instructions_median(&self) -> f64 {
        self.median_instructions()
            - self.decode_instructions_median
            - self.encode_instructions_median
    }

    /// The deepest stack of any of its ticks (the engaging one and those in flight); `None`
    /// when one went beyond the painted region.
    pub fn tick_stack_bytes(&self) -> Option<u64> {
        Some(self.engage_stack_bytes?.max(self.flying_stack_bytes?))
    }
}

/// The `cbfly-stack KEY=VALUE` lines of `output`; an error when the image panicked or did not
/// finish (`done=1`).
pub fn parse_lines(output: &str) -> Result<BTreeMap<String, String>, String> {
    let mut map = BTreeMap::new();
    for line in output.lines() {
        let Some(rest) = line.trim_end().strip_prefix("cbfly-stack ") else {
            continue;
        };
        if let Some(msg) = rest.strip_prefix("panic: ") {
            return Err(format!("the image panicked: {msg}"));
        }
        if let Some((k, v)) = rest.split_once('=') {
            map.insert(k.to_string(), v.to_string());
        }
    }
    if map.get("done").map(String::as_str) != Some("1") {
        return Err("the image did not finish (no done=1)".into());
    }
    Ok(map)
}

/// The obstacle counts the image ran, from its `nN.KEY` keys, ascending.
pub fn obstacle_counts(map: &BTreeMap<String, String>) -> Result<Vec<u64>, String> {
    let mut counts: Vec<u64> = Vec::new();
    for k in map.keys() {
        let Some((n, _)) = k.strip_prefix('n').and_then(|r| r.split_once('.')) else {
            continue;
        };
        let n = n.parse::<u64>().map_err(|e| format!("key {k}: {e}"))?;
        if !counts.contains(&n) {
            counts.push(n);
        }
    }
    counts.sort_unstable();
    Ok(counts)
}

/// Largest of the depths, `None` when any is `None` (beyond the painted region); `Some(0)`
/// for no depths.
fn deepest(v: impl IntoIterator<Item = Option<u64>>) -> Option<u64> {
    v.into_iter().try_fold(0, |a, b| Some(a.max(b?)))
}

impl McuRun {
    /// From the image's lines.
    pub fn from_lines(map: &BTreeMap<String, String>) -> Result<Self, String> {
        let int = |k: &str| -> Result<u64, String> {
            map.get(k)
                .ok_or_else(|| format!("no {k}"))?
                .parse::<u64>()
                .map_err(|e| format!("{k}: {e}"))
        };
        let counts = int("calibration_counts")?;
        if counts == 0 {
            return Err("SysTick did not count (calibration_counts=0)".into());
        }
        // The SysTick clock is QEMU's 1 ns-per-instruction clock divided by a whole number;
        // the loop's few instructions of entry and exit are below one count.
        let measured = int("calibration_instructions")? as f64 / counts as f64;
        let per = if (measured - measured.round()).abs() < 1e-3 * measured {
            measured.round()
        } else {
            measured
        };
        let obstacles = obstacle_counts(map)?;
        if obstacles.is_empty() {
            return Err("the image reported no run (no nN.KEY lines)".into());
        }
        let runs = obstacles
            .into_iter()
            .map(|n| {
                let int = |k: &str| int(&format!("n{n}.{k}"));
                let stack = |k: &str| -> Result<Option<u64>, String> {
                    match map.get(&format!("n{n}.{k}")).map(String::as_str) {
                        Some("overflow") => Ok(None),
                        _ => int(k).map(Some),
                    }
                };
                let insns = |k: &str| int(k).map(|c| c as f64 * per);
                Ok(ObstacleRun {
                    obstacles: n,
                    setup_stack_bytes: stack("setup_stack_bytes")?,
                    engage_stack_bytes: stack("engage_stack_bytes")?,
                    flying_stack_bytes: stack("flying_stack_bytes")?,
                    setup_instructions_max: insns("setup_counts_max")?,
                    engage_instructions: insns("engage_counts")?,
                    flying_instructions: [
                        insns("flying_counts_min")?,
                        insns("flying_counts_median")?,
                        insns("flying_counts_p99")?,
                        insns("flying_counts_max")?,
                    ],
                    decode_instructions_median: insns("flying_decode_counts_median")?,
                    encode_instructions_median: insns("flying_encode_counts_median")?,
                    ticks: int("ticks")?,
                    actuator_frames: int("actuator_frames")?,
                    filter_active_ticks: int("filter_active_ticks")?,
                    table_obstacles_min: int("table_obstacles_min")?,
                    datagram_bytes: int("datagram_bytes")?,
                    armed: int("armed")? == 1,
                })
            })
            .collect::<Result<Vec<_>, String>>()?;
        Ok(Self {
            paint_bytes: int("paint_bytes")?,
            instructions_per_count: per,
            runs,
        })
    }

    /// The run with `n` obstacles, if the image ran it.
    pub fn with_obstacles(&self, n: u64) -> Option<&ObstacleRun> {
        self.runs.iter().find(|r| r.obstacles == n)
    }

    /// The deepest stack of any tick of any run; `None` when one went beyond the painted
    /// region.
    pub fn tick_stack_bytes(&self) -> Option<u64> {
        deepest(self.runs.iter().map(ObstacleRun::tick_stack_bytes))
    }

    /// The deepest stack of any tick in flight of any run.
    pub fn flying_stack_bytes(&self) -> Option<u64> {
        deepest(self.runs.iter().map(|r| r.flying_stack_bytes))
    }

    /// The deepest stack of any set-up cycle of any run.
    pub fn setup_stack_bytes(&self) -> Option<u64> {
        deepest(self.runs.iter().map(|r| r.setup_stack_bytes))
    }

    /// The worst-case stack: the deepest of every measured cycle (set-up, engaging, in
    /// flight) of every run.
    pub fn worst_stack_bytes(&self) -> Option<u64> {
        Some(self.tick_stack_bytes()?.max(self.setup_stack_bytes()?))
    }
}

/// Runs `elf` under QEMU (at most `timeout`) and returns its lines.
pub fn run(elf: &Path, timeout: Duration) -> Result<BTreeMap<String, String>, QemuError> {
    let mut child = match Command::new(QEMU)
        .args(QEMU_ARGS)
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(QemuError::Missing),
        Err(e) => return Err(QemuError::Failed(format!("cannot start {QEMU}: {e}"))),
    };
    let started = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if started.elapsed() > timeout => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(QemuError::Failed(format!(
                    "{QEMU} did not exit within {} s",
                    timeout.as_secs()
                )));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => return Err(QemuError::Failed(format!("waiting for {QEMU}: {e}"))),
        }
    }
    let out = child
        .wait_with_output()
        .map_err(|e| QemuError::Failed(format!("reading {QEMU}'s output: {e}")))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = stdout.lines().chain(stderr.lines()).last().unwrap_or("");
        return Err(QemuError::Failed(format!(
            "{QEMU} exited with {}: {last}",
            out.status
        )));
    }
    parse_lines(&stdout).map_err(QemuError::Failed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One run's lines, as the image prints them.
    fn run_lines(n: u64, flying_stack: &str, median: u64) -> String {
        format!(
            "\
cbfly-stack n{n}.setup_stack_bytes=7688
cbfly-stack n{n}.setup_counts_max=6485081
cbfly-stack n{n}.armed=1
cbfly-stack n{n}.engage_stack_bytes=7416
cbfly-stack n{n}.engage_counts=1232
cbfly-stack n{n}.flying_stack_bytes={flying_stack}
cbfly-stack n{n}.ticks=600
cbfly-stack n{n}.actuator_frames=600
cbfly-stack n{n}.filter_active_ticks=385
cbfly-stack n{n}.table_obstacles_min={n}
cbfly-stack n{n}.datagram_bytes={}
cbfly-stack n{n}.flying_counts_min={}
cbfly-stack n{n}.flying_counts_median={median}
cbfly-stack n{n}.flying_counts_p99={}
cbfly-stack n{n}.flying_counts_max={}
cbfly-stack n{n}.flying_decode_counts_median=531
cbfly-stack n{n}.flying_encode_counts_median=142
",
            360 + 40 * n,
            median - 8,
            median + 2,
            median + 59,
        )
    }

    fn output() -> String {
        format!(
            "\
cbfly-stack paint_bytes=49152
cbfly-stack calibration_instructions=4000002
cbfly-stack calibration_counts=100000
{}{}{}cbfly-stack done=1
",
            run_lines(1, "5208", 574),
            run_lines(8, "5304", 984),
            run_lines(32, "9000", 2430),
        )
    }

    #[test]
    fn the_image_s_lines_become_one_run_per_count_with_calibrated_instructions() {
        let run = McuRun::from_lines(&parse_lines(&output()).unwrap()).unwrap();
        assert_eq!(run.paint_bytes, 49_152);
        assert_eq!(run.instructions_per_count, 40.0);
        let counts: Vec<u64> = run.runs.iter().map(|r| r.obstacles).collect();
        assert_eq!(counts, [1, 8, 32]);
        let eight = run.with_obstacles(8).unwrap();
        assert_eq!(eight.setup_stack_bytes, Some(7688));
        assert_eq!(eight.tick_stack_bytes(), Some(7416));
        assert_eq!(eight.median_instructions(), 984.0 * 40.0);
        assert_eq!(eight.max_instructions(), 1043.0 * 40.0);
        assert_eq!(eight.flying_instructions[2], 986.0 * 40.0);
        assert_eq!(
            eight.rest_instructions_median(),
            (984.0 - 531.0 - 142.0) * 40.0
        );
        assert_eq!(
            (
                eight.ticks,
                eight.actuator_frames,
                eight.filter_active_ticks
            ),
            (600, 600, 385)
        );
        assert_eq!(eight.table_obstacles_min, 8);
        assert_eq!(eight.datagram_bytes, 680);
        assert!(eight.armed);
        assert_eq!(
            run.with_obstacles(32).unwrap().median_instructions(),
            2430.0 * 40.0
        );
        assert!(run.with_obstacles(2).is_none());
        // The worst over the runs: 32's flight is the deepest tick here, the set-up deeper
        // than any tick but that one.
        assert_eq!(run.tick_stack_bytes(), Some(9000));
        assert_eq!(run.flying_stack_bytes(), Some(9000));
        assert_eq!(run.setup_stack_bytes(), Some(7688));
        assert_eq!(run.worst_stack_bytes(), Some(9000));
    }

    #[test]
    fn an_overflowed_measurement_is_no_depth() {
        let out = output().replace(
            "n8.flying_stack_bytes=5304",
            "n8.flying_stack_bytes=overflow",
        );
        let run = McuRun::from_lines(&parse_lines(&out).unwrap()).unwrap();
        let eight = run.with_obstacles(8).unwrap();
        assert_eq!(eight.flying_stack_bytes, None);
        assert_eq!(eight.tick_stack_bytes(), None);
        assert_eq!(eight.engage_stack_bytes, Some(7416));
        assert_eq!(run.tick_stack_bytes(), None);
        assert_eq!(run.worst_stack_bytes(), None);
        assert_eq!(run.setup_stack_bytes(), Some(7688));
        assert_eq!(
            run.with_obstacles(1).unwrap().tick_stack_bytes(),
            Some(7416)
        );
    }

    #[test]
    fn the_counts_come_from_the_keys_prefixes() {
        let map = parse_lines(&output()).unwrap();
        assert_eq!(obstacle_counts(&map).unwrap(), [1, 8, 32]);
        let bad = parse_lines("cbfly-stack nx.ticks=3\ncbfly-stack done=1\n").unwrap();
        assert!(obstacle_counts(&bad).is_err());
        let none = parse_lines("cbfly-stack ticks=3\ncbfly-stack done=1\n").unwrap();
        assert_eq!(obstacle_counts(&none).unwrap(), Vec::<u64>::new());
    }

    #[test]
    fn a_panic_an_unfinished_run_or_a_missing_figure_is_an_error() {
        let panicked = "cbfly-stack paint_bytes=1\ncbfly-stack panic: assertion failed\n";
        assert!(parse_lines(panicked)
            .unwrap_err()
            .contains("assertion failed"));
        assert!(parse_lines("cbfly-stack ticks=3\n").is_err());
        let partial = parse_lines("QEMU noise\ncbfly-stack ticks=3\ncbfly-stack done=1\n").unwrap();
        assert_eq!(partial.len(), 2);
        assert!(McuRun::from_lines(&partial).is_err());
        let stopped = output().replace("calibration_counts=100000", "calibration_counts=0");
        assert!(McuRun::from_lines(&parse_lines(&stopped).unwrap()).is_err());
        // No run at all, and a run with a figure missing.
        let calibration_only: String = output()
            .lines()
            .filter(|l| !l.starts_with("cbfly-stack n"))
            .map(|l| format!("{l}\n"))
            .collect();
        let err = McuRun::from_lines(&parse_lines(&calibration_only).unwrap()).unwrap_err();
        assert!(err.contains("no run"), "{err}");
        let missing = output().replace("cbfly-stack n32.ticks=600\n", "");
        let err = McuRun::from_lines(&parse_lines(&missing).unwrap()).unwrap_err();
        assert!(err.contains("n32.ticks"), "{err}");
        // A ratio far from a whole number is kept as measured.
        let odd = output().replace("calibration_counts=100000", "calibration_counts=150000");
        let run = McuRun::from_lines(&parse_lines(&odd).unwrap()).unwrap();
        assert!((run.instructions_per_count - 4_000_002.0 / 150_000.0).abs() < 1e-9);
    }
}
