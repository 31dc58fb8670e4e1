//! Which machine and which commit produced the figures: read from /proc, `uname`, `rustc` and
//! `git` when they are there, `null` when not.

use std::process::Command;

use serde::Serialize;

/// The machine, the build and the commit.
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `/proc/cpuinfo`'s first `model name`.
    pub cpu_model: Option<String>,
    /// Logical CPUs available to this process.
    pub cpus: Option<usize>,
    /// Total memory \[GiB\] (`/proc/meminfo`).
    pub memory_gib: Option<f64>,
    /// `uname -sr`.
    pub kernel: Option<String>,
    /// A hypervisor flag in `/proc/cpuinfo` (a virtual machine).
    pub virtualized: Option<bool>,
    /// The kernel's clocksource (`/sys/devices/system/clocksource/clocksource0`).
    pub clocksource: Option<String>,
    /// `rustc --version` (the compiler on PATH now, which built this binary if nothing changed).
    pub rustc: Option<String>,
    /// The build profile of this binary.
    pub profile: &'static str,
    /// `git rev-parse HEAD` of the repository the bench ran from.
    pub commit: Option<String>,
    /// Uncommitted changes in the tracked files at that commit.
    pub dirty: Option<bool>,
    /// When the bench ran (UTC, `date -u +%FT%TZ`).
    pub date_utc: Option<String>,
}

fn output(cmd: &str, args: &[&str], dir: Option<&std::path::Path>) -> Option<String> {
    let mut c = Command::new(cmd);
    c.args(args);
    if let Some(d) = dir {
        c.current_dir(d);
    }
    let out = c.output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

/// Reads the machine's facts; `repo` is the checkout for the commit.
pub fn detect(repo: Option<&std::path::Path>) -> Machine {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok();
    let cpu_model = cpuinfo.as_deref().and_then(|c| {
        c.lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    });
    let virtualized = cpuinfo.as_deref().map(|c| {
        c.lines()
            .filter(|l| l.starts_with("flags"))
            .any(|l| l.split_whitespace().any(|f| f == "hypervisor"))
    });
    let memory_gib = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        let kb: f64 = m
            .lines()
            .find(|l| l.starts_with("MemTotal:"))?
            .split_whitespace()
            .nth(1)?
            .parse()
            .ok()?;
        Some((kb / 1024.0 / 1024.0 * 10.0).round() / 10.0)
    });
    let clocksource =
        std::fs::read_to_string("/sys/devices/system/clocksource/clocksource0/current_clocksource")
            .ok()
            .map(|s| s.trim().to_string());
    let dirty = repo.and_then(|r| {
        output(
            "git",
            &["status", "--porcelain", "--untracked-files=no"],
            Some(r),
        )
        .map(|s| !s.is_empty())
        .or_else(|| output("git", &["rev-parse", "HEAD"], Some(r)).map(|_| false))
    });
    Machine {
        cpu_model,
        cpus: std::thread::available_parallelism().ok().map(usize::from),
        memory_gib,
        kernel: output("uname", &["-sr"], None),
        virtualized,
        clocksource,
        rustc: output("rustc", &["--version"], None),
        profile: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        commit: repo.and_then(|r| output("git", &["rev-parse", "HEAD"], Some(r))),
        dirty,
        date_utc: output("date", &["-u", "+%FT%TZ"], None),
    }
}
