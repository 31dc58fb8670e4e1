//! The `cbfly-fw` command line (feature `std`), shared by the `cbfly-fw` binary and by
//! `cbfly-sim firmware`, which is how cbfly-sim starts the firmware built from its own source.
//!
//! ```text
//! cbfly-fw [--sim udp:HOST:PORT | iceoryx2:NAME | serial:PATH[:BAUD]]
//!          [--realtime [--timer-slack-ns N] [--latency-out FILE]]
//!          [--rt [--rt-priority P] [--cpu N]] [--param NAME=VALUE]... [--instance N]
//!          [--no-clients] [--counters-out FILE] [--quiet]
//! ```
//! Default: `--sim udp:127.0.0.1:4560`, lockstep (one tick per HIL_SENSOR), and PX4 SITL's
//! client links: the offboard API binds UDP 14580 + N and sends to 14540 + N, the ground
//! station binds 18570 + N and sends to 14550 (N = `--instance`, default 0). In real time the
//! loop's thread runs with a timer slack of `--timer-slack-ns` (default 1 ns; Linux's default
//! for a normal thread is 50 µs, see [`crate::executive::realtime::clock`]).
//!
//! `--signing-key FILE` requires MAVLink 2 signing on the client links with the 32-byte key
//! FILE holds as 64 hexadecimal characters ([`read_signing_key`]; docs/reliability.md §3).
//!
//! The firmware runs until SIGTERM or SIGINT, which end it with exit code 0 (after writing
//! `--latency-out`: the real-time loop's wake-up and compute histograms, its deadline misses
//! by cause, the timer slack and what `--rt` was granted, as JSON, and printing the signing
//! counters when `--signing-key` was given); a transport error ends it
//! with exit code 1, bad usage with 2. Either way `--counters-out` gets the firmware's
//! counters (every link's dropped frames, the autopilot's refusals, the ticks; see
//! [`crate::executive::counters`]) as JSON when the loop ends.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use cbfly_link::signing::SecretKey;
use cbfly_link::transport::{open, ClientSocket, Role, TransportSpec};
use clap::Parser;

use crate::autopilot::Autopilot;
use crate::executive::realtime::{clock, RealtimeLog, RealtimeSetup};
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
    /// The real-time loop's timer slack [ns]: how late the kernel may wake it (0: the slack the
    /// process was started with, Linux's 50 µs by default; ignored under SCHED_FIFO, which has
    /// none).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub timer_slack_ns: u64,
    /// Write the real-time loop's timing at exit to FILE (JSON: wake-up latency and compute
    /// histograms in 1 µs bins, p50/p99/max, deadline misses by cause, timer slack, what --rt
    /// was granted).
    #[arg(long, value_name = "FILE", requires = "realtime")]
    pub latency_out: Option<PathBuf>,
    /// Ask for SCHED_FIFO, mlockall and (with --cpu) pinning.
    #[arg(long)]
    pub rt: bool,
    /// The SCHED_FIFO priority asked for with --rt.
    #[arg(long, value_name = "P", default_value_t = 50,
          value_parser = clap::value_parser!(i32).range(1..=99))]
    pub rt_priority: i32,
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
    /// Write the firmware's counters to FILE when it stops (JSON: each link's parser
    /// counters, the autopilot's refusals, the executive's ticks).
    #[arg(long, value_name = "FILE")]
    pub counters_out: Option<PathBuf>,
    /// Require MAVLink 2 signing on the client links with the key in FILE (64 hexadecimal
    /// characters, a 32-byte key); outgoing client frames are signed.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Lockstep: time every tick on the thread's CPU clock as well as the wall clock, to
    /// count the ticks whose own work exceeded the period apart from those the OS preempted
    /// (in --counters-out); two more clock reads per tick.
    #[arg(long)]
    pub tick_cpu_time: bool,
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

/// Reads a signing key file: 64 hexadecimal characters (surrounding whitespace allowed). The
/// error names the file and what is wrong with it.
pub fn read_signing_key(path: &std::path::Path) -> Result<SecretKey, String> {
    let text = std::fs::read(path)
        .map_err(|e| format!("--signing-key {}: cannot read it: {e}", path.display()))?;
    SecretKey::from_hex(&text).map_err(|e| format!("--signing-key {}: {e}", path.display()))
}

/// One line on the client links' signing: the verifier's and SETUP_SIGNING's counters.
pub fn signing_line(s: &crate::client_signing::ClientSigning) -> String {
    let v = s.stats();
    let u = s.setup_stats();
    format!(
        "signing {}: {} signed frames accepted, {} unsigned accepted (allowed ids); refused: {} \
         unsigned, {} bad signature, {} replayed, {} stale stream, {} replay table full; \
         SETUP_SIGNING: {} key replaced, {} turned off, {} refused",
        if s.key().is_some() { "on" } else { "off" },
        v.accepted_signed,
        v.accepted_unsigned,
        v.unsigned_refused,
        v.bad_signature,
        v.replayed,
        v.stale_stream,
        v.table_full,
        u.key_replaced,
        u.turned_off,
        u.refused_no_key
            .saturating_add(u.refused_unsigned)
            .saturating_add(u.refused_invalid)
    )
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
    let signing_key = match args.signing_key.as_deref().map(read_signing_key) {
        None => None,
        Some(Ok(k)) => Some(k),
        Some(Err(e)) => return usage(&e),
    };
    let spec: TransportSpec = match args.sim.parse() {
        Ok(s) => s,
        Err(e) => return usage(&format!("--sim {}: {e}", args.sim)),
    };
    let mut setup = RealtimeSetup::default();
    if timing == Timing::RealTime {
        // Before --rt: a SCHED_FIFO thread's slack can no longer be set (it has none).
        match clock::set_timer_slack_ns(args.timer_slack_ns) {
            Ok(()) => setup.timer_slack_requested_ns = Some(args.timer_slack_ns),
            Err(e) => eprintln!(
                "cbfly-fw: cannot set the timer slack to {} ns ({e}); running with {:?} ns",
                args.timer_slack_ns,
                clock::timer_slack_ns()
            ),
        }
    }
    if args.rt {
        let r = request_realtime(args.rt_priority, args.cpu);
        for m in &r.messages {
            eprintln!("cbfly-fw: --rt: {m}");
        }
        setup.rt_requested = true;
        setup.sched_fifo = r.fifo;
        setup.priority = r.fifo.then_some(args.rt_priority);
        setup.mlockall = r.mlock;
        setup.pinned_cpu = r.pinned;
        setup.rt_messages = r.messages;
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
        if signing_key.is_some() {
            eprintln!(
                "cbfly-fw: MAVLink 2 signing required on the client links (outgoing link ids: \
                 Api {}, Gcs {})",
                crate::client_signing::link_id(LinkKind::Api),
                crate::client_signing::link_id(LinkKind::Gcs)
            );
        }
    }
    ap.unix_offset_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .ok()
        .map(|d| d.as_micros() as u64);
    let mut exec = Executive::new(ap, timing, datagram);
    exec.measure_tick_cpu(args.tick_cpu_time && timing == Timing::Lockstep);
    for c in clients {
        exec.add_client_link(c);
    }
    exec.set_signing_key(signing_key);
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&stop)) {
            eprintln!("cbfly-fw: cannot handle signal {signal} ({e}); it will kill the firmware");
        }
    }
    let mut log = RealtimeLog::new(crate::executive::realtime::log::DEFAULT_RANGE_US);
    let result = match timing {
        Timing::Lockstep => exec.run_lockstep(link.as_mut(), &stop),
        Timing::RealTime => exec.run_realtime_logged(link.as_mut(), &stop, &mut log),
    };
    let mut code = match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("cbfly-fw: simulator link failed: {e}");
            ExitCode::from(1)
        }
    };
    if let Some(path) = &args.counters_out {
        if let Err(e) = std::fs::write(path, exec.counters().to_json()) {
            eprintln!("cbfly-fw: cannot write {}: {e}", path.display());
            code = ExitCode::from(1);
        }
    }
    if signing_key.is_some() {
        eprintln!("cbfly-fw: {}", signing_line(exec.signing()));
    }
    if timing == Timing::RealTime {
        if !args.quiet {
            eprintln!("cbfly-fw: {}", summary_line(&log));
        }
        if let Some(path) = &args.latency_out {
            if let Err(e) = std::fs::write(path, log.to_json(&setup)) {
                eprintln!("cbfly-fw: cannot write {}: {e}", path.display());
                code = ExitCode::from(1);
            }
        }
    }
    code
}

/// One line on the real-time run: ticks, wake-up latency, compute, misses by cause.
fn summary_line(log: &RealtimeLog) -> String {
    let us = |v: Option<u64>| v.map_or_else(|| "-".to_string(), |v| v.to_string());
    let m = &log.misses;
    format!(
        "{} ticks every {} µs (timer slack {} ns): wake-up p50 {} µs, p99 {} µs, max {} µs; \
         compute p99 {} µs, max {} µs; {} deadline misses ({} by compute, {} preempted, {} by a \
         late wake-up)",
        log.ticks(),
        log.period_ns() as f64 / 1e3,
        log.timer_slack_ns()
            .map_or_else(|| "?".to_string(), |v| v.to_string()),
        us(log.wakeup.quantile_us(0.5)),
        us(log.wakeup.quantile_us(0.99)),
        us(log.wakeup.max_us()),
        us(log.compute.quantile_us(0.99)),
        us(log.compute.max_us()),
        m.total(),
        m.compute,
        m.preempted,
        m.wakeup
    )
}
