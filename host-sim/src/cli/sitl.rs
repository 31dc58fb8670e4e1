//! `cbfly-sim sitl`: the live SITL session ([`crate::sitl::live`]) on the command line. It
//! starts the firmware and the simulator, prints one `ready` line on stdout once the firmware
//! is set up, and runs until SIGINT or SIGTERM (a second signal while stopping ends the
//! process at once, exit 1). On stop it stops and reaps the firmware and writes DIR:
//! summary.json (with the firmware's own counters, `sitl.firmware_counters`, from the
//! firmware_counters.json it wrote at exit), trajectory.csv, flight.tlog, run.png, run.svg, as
//! `cbfly-sim run` does. Exit
//! status 0 when stopped (or after `--duration`), 1 when the firmware failed (outputs written)
//! or could not be started, 2 on a usage or scenario error.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use cbfly_link::transport::TransportSpec;
use signal_hook::consts::{SIGINT, SIGTERM};

use super::{default_scenario, firmware_summary, usage_error, FirmwareMode, SitlArgs};
use crate::output;
use crate::scenario::Scenario;
use crate::sitl::bridge::Firmware;
use crate::sitl::live::{self, ClientPorts, End, LiveOptions};

/// The simulator link `--transport` asks for (instance `n` picks the default name or port).
pub fn sim_link(transport: Option<&str>, n: u16, external: bool) -> Result<TransportSpec, String> {
    let t = transport.unwrap_or("iceoryx2");
    let spec = match t {
        "iceoryx2" => TransportSpec::Iceoryx2(live::default_iceoryx2_name(n)),
        "udp" => format!("udp:127.0.0.1:{}", live::default_udp_port(n))
            .parse()
            .map_err(|e| format!("--transport udp: {e}"))?,
        "inproc" | "reference" => {
            return Err(format!(
                "--transport {t}: sitl runs the firmware as a process with its client links; \
                 use iceoryx2, udp or serial"
            ))
        }
        _ => t.parse().map_err(|e| format!("--transport {t}: {e}"))?,
    };
    if matches!(spec, TransportSpec::Serial { .. }) && !external {
        return Err(
            "--transport serial:PATH needs the firmware's end of the line: \
                    --firmware-link serial:OTHER, or --firmware external"
                .into(),
        );
    }
    Ok(spec)
}

/// The output directory by default: `out/<scenario>-sitl/` (instance 0) or
/// `out/<scenario>-sitl-N/`.
pub fn default_out(scenario: &str, n: u16) -> PathBuf {
    let dir = if n == 0 {
        format!("{scenario}-sitl")
    } else {
        format!("{scenario}-sitl-{n}")
    };
    Path::new("out").join(dir)
}

/// SIGINT and SIGTERM set `stop` and record which signal came in `which`; a second one ends
/// the process (exit 1).
fn watch_signals(stop: &Arc<AtomicBool>, which: &Arc<AtomicUsize>) -> std::io::Result<()> {
    use signal_hook::flag;
    for sig in [SIGINT, SIGTERM] {
        // In this order: the shutdown fires only when the flag was already set.
        flag::register_conditional_shutdown(sig, 1, Arc::clone(stop))?;
        flag::register(sig, Arc::clone(stop))?;
        flag::register_usize(sig, Arc::clone(which), sig as usize)?;
    }
    Ok(())
}

fn signal_name(sig: usize) -> &'static str {
    match sig as i32 {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// Runs `cbfly-sim sitl` with `args`.
pub fn main(args: SitlArgs) -> ExitCode {
    let external = args.firmware == FirmwareMode::External;
    let qemu = args.firmware == FirmwareMode::Qemu;
    if qemu && (args.transport.is_some() || args.firmware_link.is_some()) {
        return usage_error(
            "sitl",
            "--firmware qemu: the simulator link is QEMU's UART0 (a pseudo-terminal); \
             --transport and --firmware-link do not apply",
        );
    }
    if !qemu && args.firmware_image.is_some() {
        return usage_error("sitl", "--firmware-image is for --firmware qemu");
    }
    if let Some(file) = &args.signing_key {
        if external {
            return usage_error(
                "sitl",
                "--signing-key is for the firmware cbfly-sim starts; give an external \
                 firmware its own (cbfly-fw --signing-key FILE)",
            );
        }
        // Refused here, naming the file, rather than by the firmware after start-up.
        if let Err(e) = cbfly_runtime::cli::read_signing_key(file) {
            return usage_error("sitl", &e);
        }
    }
    let link = match sim_link(
        args.transport.as_deref(),
        args.instance,
        external || args.firmware_link.is_some(),
    ) {
        Ok(l) => l,
        Err(e) => return usage_error("sitl", &e),
    };
    let firmware = if qemu {
        match super::qemu_firmware(args.firmware_image.as_deref()) {
            Ok(f) => f,
            Err(e) => return usage_error("sitl", &e),
        }
    } else if external {
        Firmware::External
    } else {
        Firmware::Spawn {
            link: args.firmware_link.clone(),
        }
    };
    // What the summary and the banner call the simulator link.
    let link_name = if qemu {
        crate::sitl::qemu::SIM_LINK.to_string()
    } else {
        link.to_string()
    };
    let path = args.scenario.clone().unwrap_or_else(default_scenario);
    let mut scenario = match Scenario::load(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cbfly-sim: scenario refused: {e}");
            return ExitCode::from(2);
        }
    };
    if !scenario.airframe.is_quadrotor() {
        eprintln!(
            "cbfly-sim: scenario refused: {}: airframe = \"{}\": sitl flies a quadrotor only \
             (airframe = \"quadrotor-dfl\" or \"quadrotor-hierarchical\")",
            path.display(),
            scenario.airframe.name()
        );
        return ExitCode::from(2);
    }
    for w in &scenario.warnings {
        eprintln!("cbfly-sim: warning: {w}");
    }
    let opts = LiveOptions {
        link: link.clone(),
        firmware,
        instance: args.instance,
        speed: args.speed,
        verbose: args.verbose,
        signing_key: args.signing_key.clone(),
        duration_s: args.duration,
        exit_on_firmware_loss: args.exit_on_firmware_loss,
        state_fault: args.state_fault,
        counters_out: None,
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(scenario.name(), args.instance));
    // A started firmware's counters, read back into summary.json.
    let opts = LiveOptions {
        counters_out: (!external).then(|| out.join("firmware_counters.json")),
        ..opts
    };
    if let Err(e) = std::fs::create_dir_all(&out) {
        eprintln!("cbfly-sim: cannot create {}: {e}", out.display());
        return ExitCode::from(1);
    }
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    if let Err(e) = watch_signals(&stop, &which) {
        eprintln!("cbfly-sim: cannot watch SIGINT/SIGTERM: {e}");
        return ExitCode::from(1);
    }
    let show = !args.quiet;
    if show {
        let h = cbfly_link::geo::LocalFrame::px4_sitl().home();
        let firmware = if external {
            format!(
                "external (start it: cbfly-fw --sim {link} --instance {})",
                args.instance
            )
        } else if qemu {
            format!("{} started by cbfly-sim", crate::sitl::qemu::RUNS_ON)
        } else {
            "started by cbfly-sim".to_string()
        };
        eprintln!(
            "cbfly-sim sitl: {} landed at home ({:.6}°, {:.6}°, {:.0} m), simulator link \
             {link_name}, firmware {firmware}, speed {}x",
            scenario.name(),
            h.lat_deg,
            h.lon_deg,
            h.alt_m,
            args.speed
        );
    }
    let ports = ClientPorts::of(args.instance);
    let mut on_ready = || {
        let mut o = std::io::stdout().lock();
        let _ = writeln!(o, "{}", ports.ready_line());
        let _ = o.flush();
    };
    let tty = std::io::stderr().is_terminal();
    let started = Instant::now();
    let mut shown_at = 0.0f64;
    let mut progress = |t_s: f64| {
        // On a terminal: an updating line twice a second; otherwise a line a minute.
        let wall = started.elapsed().as_secs_f64();
        if !show || wall - shown_at < if tty { 0.5 } else { 60.0 } {
            return;
        }
        shown_at = wall;
        let mut err = std::io::stderr().lock();
        let line = format!(
            "cbfly-sim sitl: {t_s:.1} s simulated ({:.2}x real time)",
            t_s / wall.max(1e-9)
        );
        if tty {
            let _ = write!(err, "\r{line}");
        } else {
            let _ = writeln!(err, "{line}");
        }
    };
    let tlog = if args.no_tlog {
        PathBuf::from("/dev/null")
    } else {
        out.join("flight.tlog")
    };
    let result = live::run(
        &scenario,
        &opts,
        &tlog,
        Arc::clone(&stop),
        &mut on_ready,
        &mut progress,
    );
    if show && tty {
        eprintln!();
    }
    let mut run = match result {
        Ok(r) => r,
        Err(e) => {
            eprintln!("cbfly-sim: {e}");
            return ExitCode::from(1);
        }
    };
    run.summary.transport = link_name;
    run.summary.link_errors = u64::from(run.report.link_errors);
    run.summary.firmware = Some(firmware_summary(
        &run.report,
        "lockstep",
        opts.firmware.runs_on(),
    ));
    let json = run.summary_json(&opts, &scenario);
    // The history is already at the trajectory's rate.
    scenario.csv_every = 1;
    let written = output::write_run(&out, &scenario, run.history.records(), &json);
    let how = match &run.end {
        End::Stopped => format!("stopped by {}", signal_name(which.load(Ordering::Relaxed))),
        End::Duration => "the --duration was flown".to_string(),
        End::Failed(e) => format!("failed: {e}"),
    };
    match written {
        Ok(files) => {
            let _ = writeln!(
                std::io::stdout(),
                "cbfly-sim sitl: {:.1} s simulated in {:.1} s, {how}; wrote {}, {}{}",
                run.summary.duration_s,
                run.summary.wall_time_s,
                files.summary.display(),
                files.trajectory.display(),
                if args.no_tlog {
                    String::new()
                } else {
                    format!(", {}", tlog.display())
                }
            );
        }
        Err(e) => {
            eprintln!("cbfly-sim: cannot write {}: {e}", out.display());
            return ExitCode::from(1);
        }
    }
    match run.end {
        End::Failed(e) => {
            eprintln!("cbfly-sim: the SITL session stopped: {e}");
            ExitCode::from(1)
        }
        _ => ExitCode::SUCCESS,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_instance_picks_the_default_link_and_directory() {
        assert_eq!(
            sim_link(None, 2, false).unwrap(),
            TransportSpec::Iceoryx2("cbfly-sitl-2".into())
        );
        assert_eq!(
            sim_link(Some("udp"), 3, false).unwrap().to_string(),
            "udp:127.0.0.1:4563"
        );
        assert_eq!(
            sim_link(Some("iceoryx2:mine"), 3, false).unwrap(),
            TransportSpec::Iceoryx2("mine".into())
        );
        for bad in ["inproc", "reference", "carrier-pigeon", "serial:/dev/null"] {
            let e = sim_link(Some(bad), 0, false).unwrap_err();
            assert!(e.contains("--transport"), "{bad}: {e}");
        }
        assert!(sim_link(Some("serial:/dev/null"), 0, true).is_ok());
        assert_eq!(default_out("ex4", 0), Path::new("out").join("ex4-sitl"));
        assert_eq!(default_out("ex4", 7), Path::new("out").join("ex4-sitl-7"));
    }
}
