//! The `cbfly-fw` command line (feature `std`), shared by the `cbfly-fw` binary and by
//! `cbfly-sim`, which can start its own copy of the firmware when no `cbfly-fw` binary was
//! built next to it.
//!
//! ```text
//! cbfly-fw [--sim udp:HOST:PORT | iceoryx2:NAME | serial:PATH[:BAUD]]
//!          [--realtime] [--rt] [--cpu N] [--param NAME=VALUE]... [--quiet]
//! ```
//! Default: `--sim udp:127.0.0.1:4560`, lockstep (one tick per HIL_SENSOR). `--realtime`
//! ticks at `COM_RATE_HZ` on the monotonic clock instead; `--rt` asks for SCHED_FIFO,
//! mlockall and (with `--cpu`) pinning. The firmware runs until it is killed; a transport error
//! ends it with exit code 1, bad usage with 2.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use cbfly_link::transport::{open, Role, TransportSpec};

use crate::autopilot::Autopilot;
use crate::executive::{request_realtime, Executive, Timing};
use crate::params::{Params, DEFS};

/// The usage line.
pub const USAGE: &str = "usage: cbfly-fw [--sim udp:HOST:PORT|iceoryx2:NAME|serial:PATH[:BAUD]] \
[--realtime] [--rt] [--cpu N] [--param NAME=VALUE]... [--quiet]";

fn usage(msg: &str) -> ExitCode {
    eprintln!("cbfly-fw: {msg}\n{USAGE}");
    ExitCode::from(2)
}

/// Runs the firmware with command-line `args` (without the program name).
pub fn main(args: impl IntoIterator<Item = String>) -> ExitCode {
    let mut spec = "udp:127.0.0.1:4560".to_string();
    let mut timing = Timing::Lockstep;
    let mut rt = false;
    let mut cpu = None;
    let mut quiet = false;
    let mut ap = Autopilot::new();
    let mut args = args.into_iter();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--sim" => match args.next() {
                Some(s) => spec = s,
                None => return usage("--sim needs a link"),
            },
            "--realtime" => timing = Timing::RealTime,
            "--lockstep" => timing = Timing::Lockstep,
            "--rt" => rt = true,
            "--quiet" => quiet = true,
            "--cpu" => match args.next().and_then(|s| s.parse().ok()) {
                Some(c) => cpu = Some(c),
                None => return usage("--cpu needs a CPU number"),
            },
            "--param" => {
                let Some(kv) = args.next() else {
                    return usage("--param needs NAME=VALUE");
                };
                let Some((name, value)) = kv.split_once('=') else {
                    return usage(&format!("--param {kv}: expected NAME=VALUE"));
                };
                let Some(index) = Params::index_of(name.as_bytes()) else {
                    return usage(&format!("--param {name}: unknown parameter"));
                };
                let Ok(v) = value.parse::<f32>() else {
                    return usage(&format!("--param {name}: {value:?} is not a number"));
                };
                if let Err(e) = ap.set_param(index, v) {
                    let d = &DEFS[index];
                    return usage(&format!(
                        "--param {name}: {} [{}, {}] (got {v})",
                        e.reason(),
                        d.min,
                        d.max
                    ));
                }
            }
            "-h" | "--help" => {
                println!("{USAGE}");
                return ExitCode::SUCCESS;
            }
            other => return usage(&format!("unknown argument {other:?}")),
        }
    }
    let spec: TransportSpec = match spec.parse() {
        Ok(s) => s,
        Err(e) => return usage(&format!("--sim {spec}: {e}")),
    };
    if rt {
        let r = request_realtime(50, cpu);
        for m in &r.messages {
            eprintln!("cbfly-fw: --rt: {m}");
        }
    }
    let mut link = match open(&spec, Role::Firmware) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("cbfly-fw: cannot open the simulator link {spec}: {e}");
            return ExitCode::from(1);
        }
    };
    let datagram = !matches!(spec, TransportSpec::Serial { .. });
    if !quiet {
        eprintln!(
            "cbfly-fw: simulator link {} ({:?})",
            link.describe(),
            timing
        );
    }
    let mut exec = Executive::new(ap, timing, datagram);
    let stop = AtomicBool::new(false);
    let result = match timing {
        Timing::Lockstep => exec.run_lockstep(link.as_mut(), &stop),
        Timing::RealTime => exec.run_realtime(link.as_mut(), &stop),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cbfly-fw: simulator link failed: {e}");
            ExitCode::from(1)
        }
    }
}
