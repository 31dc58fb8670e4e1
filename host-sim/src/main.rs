//! `cbfly-sim`: runs a scenario and writes its outputs.
//!
//! ```text
//! cbfly-sim run [SCENARIO.toml] [--transport inproc] [--out DIR] [--quiet]
//! ```
//!
//! Without a scenario it runs `host-sim/scenarios/example4-quadrotor-dfl.toml`. It writes
//! `DIR` (default `out/<scenario name>/`): summary.json, trajectory.csv, run.png, run.svg.
//! Exit status: 0 on success, 1 when the run failed, 2 on a usage or scenario error.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use cbfly_sim::scenario::Scenario;
use cbfly_sim::{closed_loop, output, summary};

const USAGE: &str =
    "usage: cbfly-sim run [SCENARIO.toml] [--transport inproc] [--out DIR] [--quiet]

Runs SCENARIO (default: the paper's Example 4, host-sim/scenarios/example4-quadrotor-dfl.toml)
and writes DIR (default out/<scenario name>/): summary.json, trajectory.csv, run.png, run.svg.

  --transport inproc   the firmware's controller in this process (the only transport so far)
  --out DIR            where to write the outputs
  --quiet              no progress on stderr";

/// Where the bundled scenarios live (the crate's directory at build time).
const SCENARIO_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios");

struct Args {
    scenario: PathBuf,
    out: Option<PathBuf>,
    quiet: bool,
}

fn parse_args(args: &[String]) -> Result<Args, String> {
    let mut it = args.iter();
    match it.next().map(String::as_str) {
        Some("run") => {}
        Some("-h" | "--help" | "help") => return Err(String::new()),
        Some(other) => return Err(format!("unknown command {other:?}")),
        None => return Err("missing command".into()),
    }
    let mut scenario = None;
    let mut out = None;
    let mut quiet = false;
    while let Some(a) = it.next() {
        match a.as_str() {
            "--transport" => match it.next().map(String::as_str) {
                Some("inproc") => {}
                Some(t) => {
                    return Err(format!(
                        "--transport {t}: not available yet; this build flies in process only \
                         (--transport inproc)"
                    ))
                }
                None => return Err("--transport needs a value".into()),
            },
            "--out" => out = Some(PathBuf::from(it.next().ok_or("--out needs a directory")?)),
            "--quiet" | "-q" => quiet = true,
            "-h" | "--help" => return Err(String::new()),
            s if s.starts_with('-') => return Err(format!("unknown option {s:?}")),
            s => {
                if scenario.replace(PathBuf::from(s)).is_some() {
                    return Err("more than one scenario given".into());
                }
            }
        }
    }
    Ok(Args {
        scenario: scenario
            .unwrap_or_else(|| Path::new(SCENARIO_DIR).join("example4-quadrotor-dfl.toml")),
        out,
        quiet,
    })
}

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let args = match parse_args(&argv) {
        Ok(a) => a,
        Err(e) if e.is_empty() => {
            let _ = writeln!(std::io::stdout(), "{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("cbfly-sim: {e}\n\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let scenario = match Scenario::load(&args.scenario) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cbfly-sim: scenario refused: {e}");
            return ExitCode::from(2);
        }
    };
    for w in &scenario.warnings {
        eprintln!("cbfly-sim: warning: {w}");
    }
    let out = args
        .out
        .unwrap_or_else(|| Path::new("out").join(scenario.name()));
    let show = !args.quiet;
    let tty = std::io::stderr().is_terminal();
    let mut last_shown = -1i64;
    let started = Instant::now();
    let mut progress = |fraction: f64| {
        if !show {
            return;
        }
        // On a terminal: one updating line per percent; otherwise a line every 25%.
        let pct = (fraction * 100.0).floor() as i64;
        let step = if tty { 1 } else { 25 };
        if pct / step != last_shown / step {
            last_shown = pct;
            let mut err = std::io::stderr().lock();
            if tty {
                let _ = write!(
                    err,
                    "\r{}: {pct:3}% of {:.0} s simulated",
                    scenario.name(),
                    scenario.file.run.duration_s
                );
            } else {
                let _ = writeln!(
                    err,
                    "{}: {pct}% of {:.0} s simulated",
                    scenario.name(),
                    scenario.file.run.duration_s
                );
            }
        }
    };
    let records = match closed_loop::run(&scenario, &mut progress) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("\ncbfly-sim: {}: {}", e.path, e.message);
            return ExitCode::from(1);
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    if show && tty {
        eprintln!();
    }
    let summary = summary::summarize(&scenario, &records, wall_s);
    match output::write_run(&out, &scenario, &records, &summary) {
        Ok(files) => {
            // A closed stdout (e.g. `| head`) is not an error of the run.
            let _ = writeln!(
                std::io::stdout(),
                "{}: {} ticks, {:.1} s simulated in {:.2} s ({:.0}x real time)\n  \
                 min distance to an obstacle {:.3} m, min h - delta {:.4} m^2, {} collisions, \
                 tracking error where clear {:.2e} m (max)\n  wrote {}, {}, {}",
                summary.scenario,
                summary.ticks,
                summary.duration_s,
                summary.wall_time_s,
                summary.realtime_factor,
                summary.min_obstacle_distance_m,
                summary.min_barrier_value,
                summary.collisions,
                summary.tracking_error_clear_max_m,
                files.summary.display(),
                files.trajectory.display(),
                files.picture_png.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("cbfly-sim: cannot write {}: {e}", out.display());
            ExitCode::from(1)
        }
    }
}
