//! Where the firmware runs, and starting and stopping it: a process the simulator starts, one
//! started by hand, or a thread of this process over the in-memory link.
//!
//! A started firmware is always **this very executable** (`std::env::current_exe()`) run as
//! `cbfly-sim firmware --sim SPEC …`, which is `cbfly-fw` built from the same source
//! (`cbfly_runtime::cli::main`). No `cbfly-fw` binary is looked up, so a stale one in the
//! target directory can never be flown. The process is killed and reaped when the run ends
//! ([`Running`]'s `Drop`).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use cbfly_link::transport::{open, Role, Transport, TransportSpec, UdpTransport};

/// Where the firmware runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Firmware {
    /// Started by cbfly-sim as a process (`cbfly-sim firmware --sim SPEC …`, the module
    /// header); `link` overrides the link it is given (needed for serial: the other end of the
    /// pair).
    Spawn {
        /// The firmware's `--sim` argument, when not the simulator's own spec.
        link: Option<String>,
    },
    /// Started by hand; cbfly-sim only connects.
    External,
    /// In a thread of this process, over an in-memory link.
    InProcess,
    /// Inline: run by the simulator's own thread at each send ([`super::inline`]; lockstep
    /// only).
    Inline,
    /// The Cortex-M4F image on QEMU's mps2-an386, over its UART0 on a pseudo-terminal
    /// ([`super::qemu`]); the simulator's link is that serial line.
    Qemu {
        /// The image (an ELF for thumbv7em-none-eabihf).
        image: PathBuf,
    },
}

impl Firmware {
    /// What the summary says flew: the host firmware, or the MCU image on QEMU.
    pub fn runs_on(&self) -> &'static str {
        match self {
            Firmware::Qemu { .. } => super::qemu::RUNS_ON,
            _ => "cbfly-fw (host)",
        }
    }
}

/// The client links a started firmware opens (the offboard/API and ground-station ports).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientLinks {
    /// None (`--no-clients`): what `cbfly-sim run` asks for, since tests fly many at once.
    None,
    /// PX4's ports for instance N (`--instance N`; see [`super::live::ClientPorts`]).
    Instance(u16),
}

/// How to start the firmware process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SpawnArgs {
    /// `--realtime` (ticks on the wall clock).
    pub realtime: bool,
    /// Let the firmware print its messages (else `--quiet`).
    pub verbose: bool,
    /// Which client links it opens.
    pub clients: ClientLinks,
    /// The key file it requires MAVLink 2 signing with on its client links (`--signing-key`).
    pub signing_key: Option<std::path::PathBuf>,
    /// Where it writes its counters when it stops (`--counters-out`; see
    /// [`Running::stop`]).
    pub counters_out: Option<PathBuf>,
}

/// The command line a started firmware gets after `firmware` (the module header).
pub fn firmware_args(sim_arg: &str, a: &SpawnArgs) -> Vec<String> {
    let mut v = vec!["--sim".to_string(), sim_arg.to_string()];
    if a.realtime {
        v.push("--realtime".into());
    }
    match a.clients {
        ClientLinks::None => v.push("--no-clients".into()),
        ClientLinks::Instance(n) => {
            v.push("--instance".into());
            v.push(n.to_string());
        }
    }
    if let Some(p) = &a.counters_out {
        v.push("--counters-out".into());
        v.push(p.display().to_string());
        // The counters then tell overrun ticks from preempted ones (lockstep).
        if !a.realtime {
            v.push("--tick-cpu-time".into());
        }
    }
    if let Some(p) = &a.signing_key {
        v.push("--signing-key".into());
        v.push(p.display().to_string());
    }
    if !a.verbose {
        v.push("--quiet".into());
    }
    v
}

/// Starts this executable's `firmware` subcommand with `--sim sim_arg`.
pub fn spawn_firmware(sim_arg: &str, a: &SpawnArgs) -> Result<Child, String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find cbfly-sim itself: {e}"))?;
    // A test binary's `firmware ...` would run its own tests: only cbfly-sim has the
    // subcommand.
    let is_sim = exe
        .file_stem()
        .and_then(|s| s.to_str())
        .is_some_and(|s| s.starts_with("cbfly-sim"));
    if !is_sim {
        return Err(format!(
            "cannot start the firmware from {}: only the cbfly-sim executable has the firmware \
             subcommand (use the external or in-process firmware)",
            exe.display()
        ));
    }
    Command::new(exe)
        .arg("firmware")
        .args(firmware_args(sim_arg, a))
        .stdin(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start the firmware: {e}"))
}

/// The firmware process or thread, stopped (killed and reaped, or joined) when dropped.
pub enum Running {
    /// A process this simulator started.
    Process(Child),
    /// The executive in a thread of this process.
    Thread {
        /// Asks it to return.
        stop: Arc<AtomicBool>,
        /// Joined on drop.
        handle: Option<std::thread::JoinHandle<()>>,
    },
    /// Started by hand: not ours to stop.
    External,
}

impl Running {
    /// Why the firmware is gone, if it is (always `None` for an external one).
    pub fn dead(&mut self) -> Option<String> {
        match self {
            Self::Process(c) => match c.try_wait() {
                Ok(Some(status)) => Some(format!("the firmware process exited ({status})")),
                _ => None,
            },
            Self::Thread { handle, .. } => handle
                .as_ref()
                .filter(|h| h.is_finished())
                .map(|_| "the in-process firmware stopped".to_string()),
            Self::External => None,
        }
    }

    /// Pins the firmware and the calling thread to two different CPUs (see
    /// `cbfly_runtime::executive::affinity` for why), when this process may use two and the
    /// firmware is ours (a started process or the in-process thread); `None` when not pinned.
    /// The calling thread gets its CPUs back when the result is dropped.
    pub fn pin_apart(&self) -> Option<Pinned> {
        use cbfly_runtime::executive::affinity;
        use std::os::unix::thread::JoinHandleExt;
        let (mine, theirs) = affinity::pair()?;
        let previous = affinity::allowed(0).ok()?;
        let pinned = match self {
            Self::Process(c) => affinity::set(c.id(), &[theirs]),
            Self::Thread {
                handle: Some(h), ..
            } => affinity::set_thread(h.as_pthread_t(), &[theirs]),
            _ => return None,
        };
        pinned.ok()?;
        affinity::set(0, &[mine]).ok()?;
        Some(Pinned { previous })
    }

    /// Stops a started firmware process the way a terminal would (SIGTERM), so that it ends
    /// its loop and writes what it writes at exit (`--counters-out`), and reaps it; SIGKILL
    /// when it has not exited within `grace`. Returns whether it exited by itself. Other
    /// kinds are stopped by `Drop` as usual.
    pub fn stop(&mut self, grace: std::time::Duration) -> bool {
        let Self::Process(c) = self else {
            return false;
        };
        if let Ok(Some(_)) = c.try_wait() {
            return true;
        }
        let Ok(pid) = libc::pid_t::try_from(c.id()) else {
            return false;
        };
        // SAFETY: kill(2) takes a pid and a signal number and touches no memory of ours; the
        // pid is our own child's, not yet reaped (try_wait above), so it cannot be reused.
        #[allow(unsafe_code)]
        let sent = unsafe { libc::kill(pid, libc::SIGTERM) } == 0;
        let until = std::time::Instant::now() + grace;
        while sent && std::time::Instant::now() < until {
            if let Ok(Some(_)) = c.try_wait() {
                return true;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        let _ = c.kill();
        let _ = c.wait();
        false
    }

    /// The process id of a started firmware process.
    pub fn pid(&self) -> Option<u32> {
        match self {
            Self::Process(c) => Some(c.id()),
            _ => None,
        }
    }
}

/// The calling thread pinned by [`Running::pin_apart`]; its CPUs are given back on drop.
#[derive(Debug)]
pub struct Pinned {
    previous: Vec<usize>,
}

impl Drop for Pinned {
    fn drop(&mut self) {
        let _ = cbfly_runtime::executive::affinity::set(0, &self.previous);
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        match self {
            Self::Process(c) => {
                let _ = c.kill();
                let _ = c.wait();
            }
            Self::Thread { stop, handle } => {
                stop.store(true, Ordering::Relaxed);
                if let Some(h) = handle.take() {
                    let _ = h.join();
                }
            }
            Self::External => {}
        }
    }
}

/// An open simulator link and the firmware at its other end.
pub struct Connection {
    /// The simulator's transport.
    pub transport: Box<dyn Transport + Send>,
    /// Whether it delivers whole datagrams (UDP, iceoryx2, in-memory), not a byte stream.
    pub datagram: bool,
    /// The firmware.
    pub running: Running,
    /// The link as the firmware was (or should be) given it with `--sim`.
    pub firmware_link: String,
    /// The firmware on QEMU's client links: PX4's UDP ports bridged to its UARTs (stopped when
    /// dropped); empty for every other firmware, which opens its client ports itself.
    pub client_bridges: Vec<super::client_bridge::ClientBridge>,
}

/// Opens the simulator's side of `link` and starts the firmware `firmware` says (for
/// [`Firmware::InProcess`], `link` is ignored: an in-memory pair joins the executive's thread).
pub fn connect(
    link: Option<&TransportSpec>,
    firmware: &Firmware,
    spawn: &SpawnArgs,
) -> Result<Connection, String> {
    match firmware {
        Firmware::InProcess => return in_process(spawn.realtime),
        Firmware::Inline if spawn.realtime => {
            return Err("the inline firmware runs in lockstep only".into())
        }
        Firmware::Inline => return super::inline::connection(&[]),
        Firmware::Qemu { image } => return qemu(image, spawn),
        _ => {}
    }
    let spec = link.ok_or("no simulator link given")?;
    let (transport, fw_arg): (Box<dyn Transport + Send>, String) = match spec {
        TransportSpec::Udp(addr) => {
            let (t, bound) = UdpTransport::bind_sim(*addr)
                .map_err(|e| format!("cannot bind udp:{addr}: {e}"))?;
            (Box::new(t), format!("udp:{bound}"))
        }
        other => (
            open(other, Role::Simulator).map_err(|e| format!("cannot open {other}: {e}"))?,
            other.to_string(),
        ),
    };
    let datagram = !matches!(spec, TransportSpec::Serial { .. });
    let (running, firmware_link) = match firmware {
        Firmware::Spawn { link } => {
            let arg = link.clone().unwrap_or(fw_arg);
            (Running::Process(spawn_firmware(&arg, spawn)?), arg)
        }
        _ => (Running::External, fw_arg),
    };
    Ok(Connection {
        transport,
        datagram,
        running,
        firmware_link,
        client_bridges: Vec::new(),
    })
}

/// QEMU with the image, and the simulator's end of its UART; with client links, PX4's UDP
/// ports of the instance bridged to its UART1 (offboard API) and UART2 (ground station).
fn qemu(image: &std::path::Path, spawn: &SpawnArgs) -> Result<Connection, String> {
    let options = super::qemu::QemuOptions {
        realtime: spawn.realtime,
        client_links: spawn.clients != ClientLinks::None,
        signing_key: spawn.signing_key.clone(),
    };
    let (child, terminals) = super::qemu::start(image, &options, spawn.verbose)?;
    // Killed and reaped when dropped, on an error too.
    let running = Running::Process(child);
    let pty = terminals.sim;
    let spec = TransportSpec::Serial {
        path: pty.clone(),
        baud: 115_200,
    };
    let transport = match open(&spec, Role::Simulator) {
        Ok(t) => t,
        Err(e) => return Err(format!("cannot open QEMU's UART at {pty}: {e}")),
    };
    let mut client_bridges = Vec::new();
    if let ClientLinks::Instance(n) = spawn.clients {
        let ports = super::live::ClientPorts::of(n);
        let local = |port: u16| std::net::SocketAddr::from(([0, 0, 0, 0], port));
        let remote = |port: u16| std::net::SocketAddr::from(([127, 0, 0, 1], port));
        let links = [
            (terminals.api, ports.api_local, ports.api_remote),
            (terminals.gcs, ports.gcs_local, ports.gcs_remote),
        ];
        for (pty, local_port, remote_port) in links {
            let pty = pty.ok_or("QEMU announced no terminal for a client UART")?;
            client_bridges.push(super::client_bridge::ClientBridge::start(
                &pty,
                local(local_port),
                remote(remote_port),
            )?);
        }
    }
    Ok(Connection {
        transport,
        datagram: false,
        running,
        firmware_link: format!("qemu mps2-an386 UART0 on {pty}"),
        client_bridges,
    })
}

fn in_process(realtime: bool) -> Result<Connection, String> {
    let (sim, mut fw) = super::memory::pair();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let handle = std::thread::Builder::new()
        .name("cbfly-fw".into())
        .spawn(move || {
            use cbfly_runtime::executive::{Executive, Timing};
            let timing = if realtime {
                Timing::RealTime
            } else {
                Timing::Lockstep
            };
            let mut exec =
                Executive::new(cbfly_runtime::autopilot::Autopilot::new(), timing, false);
            let _ = match timing {
                Timing::Lockstep => exec.run_lockstep(&mut fw, &stop2),
                Timing::RealTime => exec.run_realtime(&mut fw, &stop2),
            };
        })
        .map_err(|e| format!("cannot start the firmware thread: {e}"))?;
    Ok(Connection {
        transport: Box::new(sim),
        datagram: false,
        running: Running::Thread {
            stop,
            handle: Some(handle),
        },
        firmware_link: "inproc".into(),
        client_bridges: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_started_firmware_is_told_its_link_clients_and_verbosity() {
        let run = SpawnArgs {
            realtime: false,
            verbose: false,
            clients: ClientLinks::None,
            signing_key: None,
            counters_out: None,
        };
        assert_eq!(
            firmware_args("udp:127.0.0.1:4560", &run),
            ["--sim", "udp:127.0.0.1:4560", "--no-clients", "--quiet"]
        );
        let sitl = SpawnArgs {
            realtime: true,
            verbose: true,
            clients: ClientLinks::Instance(3),
            signing_key: None,
            counters_out: Some(PathBuf::from("out/c.json")),
        };
        assert_eq!(
            firmware_args("iceoryx2:cbfly-sitl-3", &sitl),
            [
                "--sim",
                "iceoryx2:cbfly-sitl-3",
                "--realtime",
                "--instance",
                "3",
                "--counters-out",
                "out/c.json"
            ]
        );
        // In lockstep the counters come with the ticks' CPU timing.
        let lockstep = SpawnArgs {
            realtime: false,
            ..sitl
        };
        assert!(firmware_args("iceoryx2:cbfly-sitl-3", &lockstep)
            .iter()
            .any(|a| a == "--tick-cpu-time"));
    }

    #[test]
    fn only_cbfly_sim_itself_starts_a_firmware() {
        // This test binary is not cbfly-sim: its `firmware ...` would run its own tests.
        let args = SpawnArgs {
            realtime: false,
            verbose: false,
            clients: ClientLinks::None,
            signing_key: None,
            counters_out: None,
        };
        let e = spawn_firmware("udp:127.0.0.1:9", &args).unwrap_err();
        assert!(e.contains("only the cbfly-sim executable"), "{e}");
    }
}
