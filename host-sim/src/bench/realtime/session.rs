//! One configuration of the real-time section, run: the firmware in real time with its
//! latency log, cyclictest at the same interval, and the simulator flying Example 4 against
//! the firmware in real time, all three at once; then SIGTERM to the firmware and SIGINT to
//! cyclictest, which write their histograms and exit.
//!
//! The firmware is started by the bench (`cbfly-sim firmware --realtime --latency-out …`)
//! and the simulator connects to it as an external firmware (`cbfly-sim run --firmware
//! external`) over iceoryx2 under a name of this run's own, so the bench, not the simulator,
//! stops it (with a signal, so it writes its log). cyclictest is started from a thread that
//! first sets its own timer slack to the firmware's: the slack is inherited across fork and
//! exec, so cyclictest's thread sleeps with the same slack as the firmware's loop.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cbfly_runtime::executive::realtime::clock;

use super::cyclictest;

/// What one configuration runs.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The tick rate \[Hz\] (`COM_RATE_HZ` and the scenario's control rate).
    pub rate_hz: u32,
    /// SCHED_FIFO at this priority and mlockall for both (`--rt`, cyclictest `-m -p`).
    pub fifo_priority: Option<i32>,
    /// The timer slack of both \[ns\].
    pub timer_slack_ns: u64,
    /// Histogram bins \[µs\].
    pub range_us: usize,
    /// How long the simulator flies \[s\].
    pub duration_s: f64,
    /// The scenario flown (at `rate_hz`).
    pub scenario: PathBuf,
    /// cyclictest, when installed.
    pub cyclictest: Option<PathBuf>,
    /// Scratch directory of this configuration.
    pub dir: PathBuf,
    /// The scenario's firmware parameters, given to the firmware at start-up (`--param`), as a
    /// vehicle boots with its stored parameters: the simulator's upload then finds every value
    /// in place, and the configuration is certified once, before the loop starts.
    pub startup_params: Vec<(String, f32)>,
}

/// Where a run's results are.
#[derive(Debug, Clone)]
pub struct Outputs {
    /// The firmware's `--latency-out` file.
    pub fw_log: PathBuf,
    /// cyclictest's histogram file (when it ran).
    pub histfile: Option<PathBuf>,
    /// cyclictest's threads' timer slack as read from /proc at the end \[ns\] (its
    /// measurement thread's: the last thread).
    pub cyclictest_slack_ns: Option<u64>,
    /// The wall time from starting the firmware to stopping it \[s\].
    pub wall_s: f64,
    /// When the simulator was started, after the firmware \[s\].
    pub sim_started_s: f64,
    /// When the simulator was seen to have exited, after the firmware started \[s\].
    pub sim_ended_s: f64,
}

/// A child process killed (if still running) and reaped on drop.
struct Guard(Option<Child>);

impl Guard {
    fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("child taken")
    }

    /// Sends `signal` (a `kill` name: TERM, INT) and waits up to `grace` for the exit.
    fn stop(mut self, signal: &str, grace: Duration) -> Result<(), String> {
        let mut child = self.0.take().expect("child taken");
        let pid = child.id().to_string();
        let sent = Command::new("kill")
            .args([format!("-{signal}"), pid])
            .status()
            .is_ok_and(|s| s.success());
        let until = Instant::now() + grace;
        while sent && Instant::now() < until {
            if let Ok(Some(_)) = child.try_wait() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
        Err(format!(
            "process {} did not exit within {grace:?} of SIG{signal}",
            child.id()
        ))
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The firmware's arguments after `firmware` for `plan` on link `sim`, writing `log`.
pub fn firmware_args(plan: &Plan, sim: &str, log: &Path) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--sim".into(),
        sim.into(),
        "--realtime".into(),
        "--no-clients".into(),
        "--quiet".into(),
        "--param".into(),
        format!("COM_RATE_HZ={}", plan.rate_hz),
    ];
    for (name, value) in plan
        .startup_params
        .iter()
        .filter(|(n, _)| n != "COM_RATE_HZ")
    {
        v.extend(["--param".into(), format!("{name}={value}")]);
    }
    v.extend([
        "--timer-slack-ns".into(),
        plan.timer_slack_ns.to_string(),
        "--latency-out".into(),
        log.display().to_string(),
    ]);
    if let Some(p) = plan.fifo_priority {
        v.extend(["--rt".into(), "--rt-priority".into(), p.to_string()]);
    }
    v
}

/// The simulator's arguments: Example 4 (at the plan's rate) in real time against the
/// external firmware on `sim`.
pub fn sim_args(plan: &Plan, sim: &str) -> Vec<String> {
    vec![
        "run".into(),
        plan.scenario.display().to_string(),
        "--realtime".into(),
        "--firmware".into(),
        "external".into(),
        "--transport".into(),
        sim.into(),
        "--duration".into(),
        plan.duration_s.to_string(),
        "--out".into(),
        plan.dir.join("run").display().to_string(),
        "--quiet".into(),
    ]
}

fn log_file(dir: &Path, name: &str) -> Result<File, String> {
    let p = dir.join(name);
    File::create(&p).map_err(|e| format!("cannot create {}: {e}", p.display()))
}

/// Spawns `cmd` from a thread whose timer slack is `slack_ns`, so the child inherits it.
fn spawn_with_timer_slack(mut cmd: Command, slack_ns: u64) -> Result<Child, String> {
    std::thread::scope(|s| {
        s.spawn(move || {
            clock::set_timer_slack_ns(slack_ns)
                .map_err(|e| format!("cannot set the timer slack: {e}"))?;
            cmd.spawn()
                .map_err(|e| format!("cannot start cyclictest: {e}"))
        })
        .join()
        .unwrap_or_else(|_| Err("the spawning thread panicked".into()))
    })
}

/// The timer slack of `pid`'s last thread (cyclictest's measurement thread) \[ns\].
fn last_thread_slack_ns(pid: u32) -> Option<u64> {
    let mut tids: Vec<u32> = std::fs::read_dir(format!("/proc/{pid}/task"))
        .ok()?
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
        .collect();
    tids.sort_unstable();
    let text = std::fs::read_to_string(format!("/proc/{}/timerslack_ns", tids.last()?)).ok()?;
    text.trim().parse().ok()
}

/// Runs `plan`; `progress` is told how far the flight is.
pub fn run(exe: &Path, plan: &Plan, progress: &dyn Fn(&str)) -> Result<Outputs, String> {
    std::fs::create_dir_all(&plan.dir)
        .map_err(|e| format!("cannot create {}: {e}", plan.dir.display()))?;
    let sim = format!(
        "iceoryx2:cbfly-rt-bench-{}-{}-{}",
        std::process::id(),
        plan.rate_hz,
        if plan.fifo_priority.is_some() {
            "rt"
        } else {
            "other"
        }
    );
    let fw_log = plan.dir.join("cbfly-fw-latency.json");
    let started = Instant::now();
    let mut fw = Guard(Some(
        Command::new(exe)
            .arg("firmware")
            .args(firmware_args(plan, &sim, &fw_log))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log_file(&plan.dir, "firmware.log")?)
            .spawn()
            .map_err(|e| format!("cannot start the firmware: {e}"))?,
    ));
    let (mut ct, histfile) = match &plan.cyclictest {
        Some(path) => {
            let hist = plan.dir.join("cyclictest-hist.txt");
            let mut cmd = Command::new(path);
            cmd.args(cyclictest::args(
                1_000_000 / plan.rate_hz,
                plan.fifo_priority,
                &hist,
                plan.range_us,
            ))
            .stdin(Stdio::null())
            .stdout(log_file(&plan.dir, "cyclictest.log")?)
            .stderr(Stdio::inherit());
            (
                Some(Guard(Some(spawn_with_timer_slack(
                    cmd,
                    plan.timer_slack_ns,
                )?))),
                Some(hist),
            )
        }
        None => (None, None),
    };

    let sim_started_s = started.elapsed().as_secs_f64();
    let mut sim_child = Guard(Some(
        Command::new(exe)
            .args(sim_args(plan, &sim))
            .stdin(Stdio::null())
            .stdout(log_file(&plan.dir, "run.out")?)
            .stderr(log_file(&plan.dir, "run.err")?)
            .spawn()
            .map_err(|e| format!("cannot start the simulator: {e}"))?,
    ));
    let flight = Instant::now();
    let mut next_note = 5.0;
    let status = loop {
        if let Some(s) = sim_child.child().try_wait().map_err(|e| e.to_string())? {
            break s;
        }
        if let Ok(Some(s)) = fw.child().try_wait() {
            return Err(format!(
                "the firmware exited ({s}) during the run; see {}",
                plan.dir.join("firmware.log").display()
            ));
        }
        let t = flight.elapsed().as_secs_f64();
        if t >= next_note {
            progress(&format!("{t:.0} s of about {:.0} s", plan.duration_s));
            next_note += 5.0;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let sim_ended_s = started.elapsed().as_secs_f64();
    let cyclictest_slack_ns = ct
        .as_mut()
        .and_then(|g| last_thread_slack_ns(g.child().id()));
    let fw_stopped = fw.stop("TERM", Duration::from_secs(5));
    let ct_stopped = ct.map(|g| g.stop("INT", Duration::from_secs(5)));
    let wall_s = started.elapsed().as_secs_f64();
    if !status.success() {
        let err = std::fs::read_to_string(plan.dir.join("run.err")).unwrap_or_default();
        return Err(format!(
            "the simulator's real-time run failed ({status}): {}",
            err.lines().last().unwrap_or("no message")
        ));
    }
    fw_stopped.map_err(|e| format!("the firmware: {e}"))?;
    if let Some(r) = ct_stopped {
        r.map_err(|e| format!("cyclictest: {e}"))?;
    }
    Ok(Outputs {
        fw_log,
        histfile,
        cyclictest_slack_ns,
        wall_s,
        sim_started_s,
        sim_ended_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_sides_are_told_the_rate_slack_and_policy_of_the_plan() {
        let mut plan = Plan {
            rate_hz: 4000,
            fifo_priority: None,
            timer_slack_ns: 1,
            range_us: 5000,
            duration_s: 10.0,
            startup_params: vec![("COM_RATE_HZ".into(), 1000.0), ("CBF_MU".into(), 0.05)],
            scenario: "s.toml".into(),
            cyclictest: None,
            dir: "/w".into(),
        };
        let fw = firmware_args(&plan, "iceoryx2:x", Path::new("/w/l.json"));
        assert!(fw.windows(2).any(|w| w == ["--param", "COM_RATE_HZ=4000"]));
        // The scenario's parameters go too, the rate only once (the plan's).
        assert!(fw.windows(2).any(|w| w == ["--param", "CBF_MU=0.05"]));
        assert_eq!(
            fw.iter().filter(|a| a.starts_with("COM_RATE_HZ=")).count(),
            1
        );
        assert!(fw.windows(2).any(|w| w == ["--timer-slack-ns", "1"]));
        assert!(fw.windows(2).any(|w| w == ["--latency-out", "/w/l.json"]));
        assert!(!fw.contains(&"--rt".to_string()));
        plan.fifo_priority = Some(80);
        let fw = firmware_args(&plan, "iceoryx2:x", Path::new("/w/l.json"));
        assert!(fw.ends_with(&["--rt".into(), "--rt-priority".into(), "80".into()]));
        let sim = sim_args(&plan, "iceoryx2:x");
        assert!(sim.windows(2).any(|w| w == ["--firmware", "external"]));
        assert!(sim.windows(2).any(|w| w == ["--transport", "iceoryx2:x"]));
        assert!(sim.windows(2).any(|w| w == ["--duration", "10"]));
    }
}
