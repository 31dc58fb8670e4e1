//! cyclictest (Debian's rt-tests) as the bench runs it beside the firmware: where it is, its
//! command line, and its histogram file (`--histfile`) read back into the firmware's own
//! [`LatencyHistogram`], so both distributions go through the same quantiles.
//!
//! cyclictest's measurement thread sleeps with `clock_nanosleep(CLOCK_MONOTONIC,
//! TIMER_ABSTIME)` to deadlines one interval apart (its default mode) and records
//! `now − deadline` truncated to whole microseconds. With `-h US` it keeps a histogram of 1 µs
//! bins below US and counts the rest as overflows; the histogram file has one `BIN COUNT`
//! line per bin (a count column per thread; we run one), then `# Total:`, `# Min Latencies:`,
//! `# Avg Latencies:`, `# Max Latencies:` and `# Histogram Overflows:` lines.
//!
//! cyclictest sets no timer slack of its own: its thread runs with the slack it inherits
//! (Linux's 50 µs for a normal thread) unless it runs SCHED_FIFO (`-p`), which has none. It
//! also holds `/dev/cpu_dma_latency` at 0 while it runs (machine-wide: no deep C-states), so
//! the firmware beside it runs under the same power management.

use std::path::{Path, PathBuf};

use cbfly_runtime::executive::realtime::LatencyHistogram;

/// The cyclictest executable on `PATH`, if installed.
pub fn find() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("cyclictest"))
        .find(|p| p.is_file())
}

/// cyclictest's arguments: one thread sleeping `interval_us` apart until SIGINT, a
/// histogram of `range_us` 1 µs bins written to `histfile`, quiet; with `fifo_priority`,
/// SCHED_FIFO at that priority and mlockall (`-p`, `-m`), else the default scheduler.
pub fn args(
    interval_us: u32,
    fifo_priority: Option<i32>,
    histfile: &Path,
    range_us: usize,
) -> Vec<String> {
    let mut v = vec![
        "-q".to_string(),
        "-i".into(),
        interval_us.to_string(),
        "-h".into(),
        range_us.to_string(),
        format!("--histfile={}", histfile.display()),
    ];
    if let Some(p) = fifo_priority {
        v.extend(["-m".into(), "-p".into(), p.to_string()]);
    }
    v
}

/// What a cyclictest histogram file says (thread 0's column).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Histfile {
    /// Non-empty bins: (µs, count).
    pub bins: Vec<(usize, u64)>,
    /// Samples past the histogram's range.
    pub overflow: u64,
    /// The largest sample \[µs\].
    pub max_us: u64,
    /// The smallest sample \[µs\], if given.
    pub min_us: Option<u64>,
    /// The mean \[µs\], if given.
    pub avg_us: Option<u64>,
}

impl Histfile {
    /// As the firmware's histogram type, with bins up to `range_us`.
    pub fn histogram(&self, range_us: usize) -> LatencyHistogram {
        LatencyHistogram::from_counts(
            range_us,
            self.bins.iter().copied(),
            self.overflow,
            self.max_us * 1_000,
        )
    }

    /// Samples in all.
    pub fn count(&self) -> u64 {
        self.bins.iter().map(|b| b.1).sum::<u64>() + self.overflow
    }
}

/// Reads a cyclictest `--histfile` (module header).
pub fn parse_histfile(text: &str) -> Result<Histfile, String> {
    let mut bins = Vec::new();
    let (mut overflow, mut max_us, mut min_us, mut avg_us, mut total) = (0, None, None, None, None);
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if let Some(comment) = line.strip_prefix('#') {
            let Some((key, value)) = comment.split_once(':') else {
                continue;
            };
            let first = value.split_whitespace().next().map(str::parse::<u64>);
            let bad = || format!("cyclictest histogram line {}: {line:?}", i + 1);
            match (key.trim(), first) {
                ("Total", Some(v)) => total = Some(v.map_err(|_| bad())?),
                ("Min Latencies", Some(v)) => min_us = Some(v.map_err(|_| bad())?),
                ("Avg Latencies", Some(v)) => avg_us = Some(v.map_err(|_| bad())?),
                ("Max Latencies", Some(v)) => max_us = Some(v.map_err(|_| bad())?),
                ("Histogram Overflows", Some(v)) => overflow = v.map_err(|_| bad())?,
                _ => {}
            }
            continue;
        }
        let mut cols = line.split_whitespace().map(str::parse::<u64>);
        match (cols.next(), cols.next()) {
            (Some(Ok(bin)), Some(Ok(count))) => {
                if count > 0 {
                    bins.push((bin as usize, count));
                }
            }
            _ => return Err(format!("cyclictest histogram line {}: {line:?}", i + 1)),
        }
    }
    let max_us = max_us.ok_or("cyclictest histogram: no '# Max Latencies' line")?;
    let binned: u64 = bins.iter().map(|b| b.1).sum();
    if let Some(t) = total {
        if t != binned {
            return Err(format!(
                "cyclictest histogram: '# Total: {t}' but the bins hold {binned}"
            ));
        }
    }
    Ok(Histfile {
        bins,
        overflow,
        max_us,
        min_us,
        avg_us,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file as cyclictest 2.x writes it with `-h 8` and one thread: 10 samples, one of
    /// them past the range.
    const FILE: &str = "# Histogram\n\
        000000 000000\n000001 000000\n000002 000003\n000003 000004\n\
        000004 000001\n000005 000000\n000006 000000\n000007 000001\n\
        # Total: 000000009\n# Min Latencies: 00002\n# Avg Latencies: 00004\n\
        # Max Latencies: 00031\n# Histogram Overflows: 00001\n\
        # Histogram Overflow at cycle number:\n# Thread 0: 00007\n";

    #[test]
    fn the_histogram_file_is_read_bin_by_bin_with_its_overflow_and_max() {
        let h = parse_histfile(FILE).unwrap();
        assert_eq!(h.bins, [(2, 3), (3, 4), (4, 1), (7, 1)]);
        assert_eq!((h.overflow, h.max_us, h.count()), (1, 31, 10));
        assert_eq!((h.min_us, h.avg_us), (Some(2), Some(4)));
        let lat = h.histogram(8);
        assert_eq!(lat.quantile_us(0.5), Some(3));
        assert_eq!(lat.quantile_us(0.9), Some(7));
        // The 10th sample is the overflow: the max stands for it.
        assert_eq!(lat.quantile_us(0.99), Some(31));
        assert_eq!(lat.max_us(), Some(31));
    }

    #[test]
    fn a_truncated_or_inconsistent_file_is_refused() {
        assert!(parse_histfile("000001 000002\n").is_err(), "no max");
        let wrong_total = FILE.replace("Total: 000000009", "Total: 000000012");
        assert!(parse_histfile(&wrong_total).unwrap_err().contains("Total"));
        let garbage = FILE.replace("000004 000001", "000004 x");
        assert!(parse_histfile(&garbage).unwrap_err().contains("line"));
    }

    #[test]
    fn the_command_line_asks_fifo_and_mlockall_only_for_the_rt_runs() {
        let p = Path::new("/tmp/h.txt");
        assert_eq!(
            args(250, None, p, 5000),
            ["-q", "-i", "250", "-h", "5000", "--histfile=/tmp/h.txt"]
        );
        assert_eq!(args(1000, Some(80), p, 5000)[6..], ["-m", "-p", "80"]);
    }
}
