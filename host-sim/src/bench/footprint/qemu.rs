//! Running the `cbfly-stack` image under QEMU and reading what it prints.
//!
//! `qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic
//! -semihosting-config enable=on,target=native -icount shift=0 -kernel ELF`: the image
//! prints `cbfly-stack KEY=VALUE` lines over semihosting and exits through semihosting
//! (QEMU's exit status is the image's). `-icount shift=0` makes QEMU's virtual clock advance
//! 1 ns per instruction, so the image's SysTick counts are instruction counts, and the run is
//! deterministic.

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
    /// Armed after the set-up.
    pub armed: bool,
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

impl McuRun {
    /// From the image's lines.
    pub fn from_lines(map: &BTreeMap<String, String>) -> Result<Self, String> {
        let int = |k: &str| -> Result<u64, String> {
            map.get(k)
                .ok_or_else(|| format!("no {k}"))?
                .parse::<u64>()
                .map_err(|e| format!("{k}: {e}"))
        };
        let stack = |k: &str| -> Result<Option<u64>, String> {
            match map.get(k).map(String::as_str) {
                Some("overflow") => Ok(None),
                _ => int(k).map(Some),
            }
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
        let insns = |k: &str| int(k).map(|c| c as f64 * per);
        Ok(Self {
            paint_bytes: int("paint_bytes")?,
            instructions_per_count: per,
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
            armed: int("armed")? == 1,
        })
    }

    /// The deepest stack of any tick (the engaging one and those in flight); `None` when
    /// one went beyond the painted region.
    pub fn tick_stack_bytes(&self) -> Option<u64> {
        Some(self.engage_stack_bytes?.max(self.flying_stack_bytes?))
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

    const OUTPUT: &str = "\
cbfly-stack paint_bytes=49152
cbfly-stack calibration_instructions=4000002
cbfly-stack calibration_counts=100000
cbfly-stack setup_stack_bytes=7944
cbfly-stack setup_counts_max=6484944
cbfly-stack armed=1
cbfly-stack engage_stack_bytes=8184
cbfly-stack engage_counts=1621736
cbfly-stack flying_stack_bytes=5240
cbfly-stack ticks=600
cbfly-stack actuator_frames=600
cbfly-stack filter_active_ticks=385
cbfly-stack flying_counts_min=1079
cbfly-stack flying_counts_median=1087
cbfly-stack flying_counts_p99=1089
cbfly-stack flying_counts_max=1145
cbfly-stack flying_decode_counts_median=635
cbfly-stack flying_encode_counts_median=141
cbfly-stack done=1
";

    #[test]
    fn the_image_s_lines_become_figures_with_calibrated_instructions() {
        let run = McuRun::from_lines(&parse_lines(OUTPUT).unwrap()).unwrap();
        assert_eq!(run.paint_bytes, 49_152);
        assert_eq!(run.instructions_per_count, 40.0);
        assert_eq!(run.setup_stack_bytes, Some(7944));
        assert_eq!(run.tick_stack_bytes(), Some(8184));
        assert_eq!(run.flying_instructions[1], 1087.0 * 40.0);
        assert_eq!(
            (run.ticks, run.actuator_frames, run.filter_active_ticks),
            (600, 600, 385)
        );
        assert!(run.armed);
    }

    #[test]
    fn an_overflowed_measurement_is_no_depth() {
        let out = OUTPUT.replace("flying_stack_bytes=5240", "flying_stack_bytes=overflow");
        let run = McuRun::from_lines(&parse_lines(&out).unwrap()).unwrap();
        assert_eq!(run.flying_stack_bytes, None);
        assert_eq!(run.tick_stack_bytes(), None);
        assert_eq!(run.engage_stack_bytes, Some(8184));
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
        let stopped = OUTPUT.replace("calibration_counts=100000", "calibration_counts=0");
        assert!(McuRun::from_lines(&parse_lines(&stopped).unwrap()).is_err());
        // A ratio far from a whole number is kept as measured.
        let odd = OUTPUT.replace("calibration_counts=100000", "calibration_counts=150000");
        let run = McuRun::from_lines(&parse_lines(&odd).unwrap()).unwrap();
        assert!((run.instructions_per_count - 4_000_002.0 / 150_000.0).abs() < 1e-9);
    }
}
