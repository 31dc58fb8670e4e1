//! The `cbfly-fw` command line (feature `std`), shared by the `cbfly-fw` binary and by
//! `cbfly-sim firmware`, which is how cbfly-sim starts the firmware built from its own source.
//!
//! ```text
//! cbfly-fw [--sim udp:HOST:PORT | iceoryx2:NAME | serial:PATH[:BAUD]]
//!          [--realtime] [--rt] [--cpu N] [--param NAME=VALUE]... [--instance N]
//!          [--no-clients] [--quiet]
//! ```
//! Default: `--sim udp:127.0.0.1:4560`, lockstep (one tick per HIL_SENSOR), and PX4 SITL's
//! client links: the offboard API binds UDP 14580 + N and sends to 14540 + N, the ground
//! station binds 18570 + N and sends to 14550 (N = `--instance`, default 0). The firmware
//! runs until it is killed; a transport error ends it with exit code 1, bad usage with 2.

use std::net::SocketAddr;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;

use cbfly_link::transport::{open, ClientSocket, Role, TransportSpec};
use clap::Parser;

use crate::autopilot::Autopilot;
use crate::executive::{request_realtime, ClientLink, Executive, Timing};
use crate::params::{Params, DEFS};
use crate::streams::LinkKind;

/// The cbfly firmware on the host (SITL): the autopilot, its simulator link and PX4 SITL's
/// client links.
#[derive(Debug, Parser)]
#[command(name = "cbfly-fw", version, about)]
pub struct Args {
    /// The simulator link: udp:HOST:PORT, iceoryx2:NAME or serial:PATH[:BAUD].
    #[arg(long, default_value = "udp:127.0.0.1:4560")]
    pub sim: String,
    /// Tick at COM_RATE_HZ on the monotonic clock instead of once per HIL_SENSOR.
    #[arg(long, conflicts_with = "lockstep")]
    pub realtime: bool,
    /// One tick per HIL_SENSOR, on simulator time (the default).
    #[arg(long)]
    pub lockstep: bool,
    /// Ask for SCHED_FIFO, mlockall and (with --cpu) pinning.
    #[arg(long)]
    pub rt: bool,
    /// The CPU to pin to with --rt.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// Set a parameter at start-up (repeatable); the final set is validated as a whole.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// PX4's instance number: offsets the client ports (14580+N -> 14540+N, 18570+N -> 14550).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub instance: u16,
    /// Open no client links (only the simulator link).
    #[arg(long)]
    pub no_clients: bool,
    /// No start-up messages.
    #[arg(long)]
    pub quiet: bool,
}

fn usage(msg: &str) -> ExitCode {
    eprintln!("cbfly-fw: {msg}");
    ExitCode::from(2)
}

fn loopback(port: u16) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], port))
}

/// The client links of instance `n`: (kind, local port, remote port).
pub fn client_ports(n: u16) -> [(LinkKind, u16, u16); 2] {
    [
        (LinkKind::Api, 14580 + n, 14540 + n),
        (LinkKind::Gcs, 18570 + n, 14550),
    ]
}

/// Runs the firmware with command-line `args` (without the program name).
pub fn main(args: impl IntoIterator<Item = String>) -> ExitCode {
    let args = match Args::try_parse_from(std::iter::once("cbfly-fw".to_string()).chain(args)) {
        Ok(a) => a,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    run(&args)
}

fn parse_params(args: &Args) -> Result<Vec<(usize, f32)>, String> {
    args.params
        .iter()
        .map(|kv| {
            let (name, value) = kv
                .split_once('=')
                .ok_or_else(|| format!("--param {kv}: expected NAME=VALUE"))?;
            let index = Params::index_of(name.as_bytes())
                .ok_or_else(|| format!("--param {name}: unknown parameter"))?;
            let v = value
                .parse::<f32>()
                .map_err(|_| format!("--param {name}: {value:?} is not a number"))?;
            Ok((index, v))
        })
        .collect()
}

/// Runs the firmware with parsed `args`.
pub fn run(args: &Args) -> ExitCode {
    let timing = if args.realtime {
        Timing::RealTime
    } else {
        Timing::Lockstep
    };
    let mut ap = Autopilot::new();
    let set = match parse_params(args) {
        Ok(s) => s,
        Err(e) => return usage(&e),
    };
    if let Err((index, e)) = ap.set_params_at_startup(&set) {
        let d = &DEFS[index];
        return usage(&format!(
            "--param {}: {e} (valid range [{}, {}])",
            d.name, d.min, d.max
        ));
    }
    let spec: TransportSpec = match args.sim.parse() {
        Ok(s) => s,
        Err(e) => return usage(&format!("--sim {}: {e}", args.sim)),
    };
    if args.rt {
        let r = request_realtime(50, args.cpu);
        for m in &r.messages {
            eprintln!("cbfly-fw: --rt: {m}");
        }
    }
    let mut clients = Vec::new();
    if !args.no_clients {
        for (kind, local, remote) in client_ports(args.instance) {
            match ClientSocket::bind(SocketAddr::from(([0, 0, 0, 0], local)), loopback(remote)) {
                Ok(s) => clients.push(ClientLink::new(kind, s)),
                Err(e) => {
                    eprintln!("cbfly-fw: {e}");
                    return ExitCode::from(1);
                }
            }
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
    if !args.quiet {
        eprintln!(
            "cbfly-fw: simulator link {} ({:?})",
            link.describe(),
            timing
        );
        for c in &clients {
            eprintln!("cbfly-fw: {:?} link {}", c.kind, c.describe());
        }
    }
    ap.unix_offset_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .ok()
        .map(|d| d.as_micros() as u64);
    let mut exec = Executive::new(ap, timing, datagram);
    for c in clients {
        exec.add_client_link(c);
    }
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
