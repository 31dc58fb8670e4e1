//! `cbfly-sim run`: flies one scenario (the reference loop, or the firmware over SITL) and
//! writes its directory: summary.json, trajectory.csv, flight.tlog, run.png, run.svg.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use cbfly_link::transport::TransportSpec;

use super::{default_scenario, firmware_summary, usage_error, FirmwareMode, RunArgs};
use crate::scenario::Scenario;
use crate::sitl::bridge::{self, Firmware, SitlOptions};
use crate::{closed_loop, output, summary};

/// The SITL options for `--transport`, `--firmware`; `None` for the reference loop.
pub fn sitl_options(a: &RunArgs) -> Result<Option<SitlOptions>, String> {
    let external = a.firmware == FirmwareMode::External;
    if a.firmware == FirmwareMode::Qemu {
        if a.realtime {
            return Err("--firmware qemu flies in lockstep only: QEMU's model of the board's \
                        UART moves about 18 KB/s (one byte per pass of its main loop), and a \
                        simulator at 1 kHz in real time sends about 480 KB/s (docs/architecture.md)"
                .into());
        }
        if a.transport != "iceoryx2" && !a.transport.starts_with("serial") {
            return Err(format!(
                "--firmware qemu flies over QEMU's UART; --transport {} does not apply",
                a.transport
            ));
        }
        return Ok(Some(SitlOptions {
            link: None,
            firmware: super::qemu_firmware(a.firmware_image.as_deref())?,
            realtime: a.realtime,
            verbose: !a.quiet,
            inject_faults_every: a.inject_faults,
        }));
    }
    let firmware = if external {
        Firmware::External
    } else {
        Firmware::Spawn {
            link: a.firmware_link.clone(),
        }
    };
    let t = a.transport.as_str();
    let link = match t {
        "reference" => return Ok(None),
        "inproc" | "inline" => {
            return Ok(Some(SitlOptions {
                link: None,
                firmware: if t == "inline" {
                    Firmware::Inline
                } else {
                    Firmware::InProcess
                },
                realtime: a.realtime,
                verbose: !a.quiet,
                inject_faults_every: a.inject_faults,
            }))
        }
        "iceoryx2" => {
            let name = if external {
                "cbfly".to_string()
            } else {
                format!("cbfly-{}", std::process::id())
            };
            TransportSpec::Iceoryx2(name)
        }
        "udp" => "udp:127.0.0.1:4560".parse().map_err(|e| format!("{e}"))?,
        _ => t.parse().map_err(|e| format!("--transport {t}: {e}"))?,
    };
    if matches!(link, TransportSpec::Serial { .. }) && !external && a.firmware_link.is_none() {
        return Err(
            "--transport serial:PATH needs the firmware's end of the line: \
                    --firmware-link serial:OTHER, or --firmware external"
                .into(),
        );
    }
    Ok(Some(SitlOptions {
        link: Some(link),
        firmware,
        realtime: a.realtime,
        verbose: !a.quiet,
        inject_faults_every: a.inject_faults,
    }))
}

/// Runs `cbfly-sim run` with `args`.
pub fn main(args: RunArgs) -> ExitCode {
    let sitl = match sitl_options(&args) {
        Ok(o) => o,
        Err(e) => return usage_error("run", &e),
    };
    let path = args.scenario.clone().unwrap_or_else(default_scenario);
    let scenario = match Scenario::load(&path) {
        Ok(mut s) => {
            if let Some(d) = args.duration {
                s.ticks = s.ticks.min((d / s.dt_s).round() as usize);
            }
            s
        }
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
        .clone()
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
            let (name, total) = (scenario.name(), scenario.file.run.duration_s);
            if tty {
                let _ = write!(err, "\r{name}: {pct:3}% of {total:.0} s simulated");
            } else {
                let _ = writeln!(err, "{name}: {pct}% of {total:.0} s simulated");
            }
        }
    };
    let (records, firmware, error) = match &sitl {
        None => match closed_loop::run(&scenario, &mut progress) {
            Ok(r) => (r, None, None),
            Err(e) => {
                eprintln!("\ncbfly-sim: {}: {}", e.path, e.message);
                return ExitCode::from(1);
            }
        },
        Some(opts) => {
            if let Err(e) = std::fs::create_dir_all(&out) {
                eprintln!("cbfly-sim: cannot create {}: {e}", out.display());
                return ExitCode::from(1);
            }
            match bridge::run(&scenario, opts, &out.join("flight.tlog"), &mut progress) {
                Ok(run) => {
                    let timing = if opts.realtime {
                        "realtime"
                    } else {
                        "lockstep"
                    };
                    let fw = firmware_summary(&run.report, timing, opts.firmware.runs_on());
                    (run.records, Some(fw), run.error)
                }
                Err(e) => {
                    eprintln!("\ncbfly-sim: {e}");
                    return ExitCode::from(1);
                }
            }
        }
    };
    let wall_s = started.elapsed().as_secs_f64();
    if show && tty {
        eprintln!();
    }
    let mut summary = summary::summarize(&scenario, &records, wall_s);
    summary.transport = if args.firmware == FirmwareMode::Qemu {
        crate::sitl::qemu::SIM_LINK.to_string()
    } else {
        args.transport.clone()
    };
    if let Some(fw) = &firmware {
        summary.deadline_misses = fw.deadline_misses;
        summary.link_errors = fw.link_errors;
    }
    summary.firmware = firmware;
    summary.error = error.clone();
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
            match error {
                None => ExitCode::SUCCESS,
                Some(e) => {
                    eprintln!("cbfly-sim: the run stopped early: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Err(e) => {
            eprintln!("cbfly-sim: cannot write {}: {e}", out.display());
            ExitCode::from(1)
        }
    }
}
