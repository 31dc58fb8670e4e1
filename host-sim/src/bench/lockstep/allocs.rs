//! Heap allocations per send in the firmware process, over iceoryx2 and (for contrast) UDP,
//! counted by valgrind's callgrind (issue 11, item 8), and what iceoryx2 0.10 offers instead.
//!
//! Method. The firmware (`EXE firmware --sim SPEC --no-clients --quiet`) runs under
//! `valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*as
//! cbfly_link::transport::Transport>::send'`, so callgrind collects inside the transport's
//! `send` only, while this process flies Example 4 against it (`Firmware::External`) for
//! [`TICKS`] ticks. Callgrind still records the calls INTO `send` (from whatever called it),
//! so its call counts give the sends, and the calls to `malloc`, `calloc`, `realloc`,
//! `posix_memalign` and `aligned_alloc` are the allocations made inside them, start-up
//! included (there is none: the first send allocates as the last). The firmware is stopped
//! with SIGTERM, on which it returns and callgrind writes its counts.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cbfly_link::transport::TransportSpec;
use serde::Serialize;

use crate::bench::stats::fmt;
use crate::scenario::Scenario;
use crate::sitl::bridge::{self, Firmware, SitlOptions};

/// Ticks flown against the firmware under callgrind.
pub const TICKS: usize = 2_000;
/// How long callgrind may take to write its counts after SIGTERM.
const EXIT_TIMEOUT: Duration = Duration::from_secs(60);

/// Calls counted in one firmware run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Calls {
    /// Ticks the simulator flew.
    pub ticks: usize,
    /// Calls of the transport's `send`.
    pub sends: u64,
    /// Calls of the C heap's allocation functions inside them.
    pub allocs: u64,
}

impl Calls {
    /// Allocations per send; `None` without sends.
    pub fn per_send(&self) -> Option<f64> {
        (self.sends > 0).then(|| self.allocs as f64 / self.sends as f64)
    }
}

/// Both transports' counts.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Counts {
    /// Over iceoryx2.
    pub iceoryx2: Calls,
    /// Over UDP.
    pub udp: Calls,
}

impl Counts {
    /// Allocations per iceoryx2 send.
    pub fn iceoryx2_per_send(&self) -> Option<f64> {
        self.iceoryx2.per_send()
    }
}

/// The heap's allocation functions, as callgrind names them.
const ALLOC_FNS: &[&str] = &[
    "malloc",
    "calloc",
    "realloc",
    "posix_memalign",
    "aligned_alloc",
];

/// Sums callgrind's `calls=` lines by callee: (calls of a transport's `send`, calls of the
/// heap's allocation functions). Needs `--compress-strings=no` (every `cfn=` line carries its
/// name).
pub fn parse_callgrind(text: &str) -> (u64, u64) {
    let mut by_callee: HashMap<&str, u64> = HashMap::new();
    let mut callee = "";
    for line in text.lines() {
        if let Some(name) = line.strip_prefix("cfn=") {
            callee = name.trim();
        } else if let Some(rest) = line.strip_prefix("calls=") {
            let n = rest
                .split_whitespace()
                .next()
                .and_then(|n| n.parse::<u64>().ok())
                .unwrap_or(0);
            *by_callee.entry(callee).or_default() += n;
        }
    }
    let mut sends = 0;
    let mut allocs = 0;
    for (name, n) in by_callee {
        if name.ends_with("as cbfly_link::transport::Transport>::send") {
            sends += n;
        }
        if ALLOC_FNS.contains(&name) {
            allocs += n;
        }
    }
    (sends, allocs)
}

fn valgrind_firmware(exe: &Path, spec: &TransportSpec, out: &Path) -> Result<Child, String> {
    Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg("--collect-atstart=no")
        .arg("--toggle-collect=*as cbfly_link::transport::Transport>::send")
        .arg("--compress-strings=no")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(exe)
        .args([
            "firmware",
            "--sim",
            &spec.to_string(),
            "--no-clients",
            "--quiet",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => "valgrind is not installed".to_string(),
            _ => format!("cannot start valgrind: {e}"),
        })
}

fn stop(mut child: Child) -> Result<(), String> {
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let start = Instant::now();
    while start.elapsed() < EXIT_TIMEOUT {
        if child.try_wait().map_err(|e| e.to_string())?.is_some() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    Err("the firmware under valgrind did not stop on SIGTERM".into())
}

/// One firmware run under callgrind over `spec`, `ticks` ticks long.
fn calls(
    exe: &Path,
    s: &Scenario,
    spec: TransportSpec,
    ticks: usize,
    dir: &Path,
    tag: &str,
) -> Result<Calls, String> {
    let out = dir.join(format!("callgrind.{tag}.out"));
    let child = valgrind_firmware(exe, &spec, &out)?;
    let mut s = s.clone();
    s.ticks = ticks.saturating_sub(1);
    let opts = SitlOptions {
        link: Some(spec),
        firmware: Firmware::External,
        realtime: false,
        verbose: false,
        inject_faults_every: None,
    };
    let flown = bridge::run(&s, &opts, &dir.join(format!("{tag}.tlog")), &mut |_| {});
    stop(child)?;
    let run = flown?;
    if let Some(e) = run.error {
        return Err(format!("the run under valgrind failed: {e}"));
    }
    let text = std::fs::read_to_string(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    let (sends, allocs) = parse_callgrind(&text);
    if sends == 0 {
        return Err(format!(
            "callgrind saw no call of a transport's send in {}",
            out.display()
        ));
    }
    Ok(Calls {
        ticks: run.records.len(),
        sends,
        allocs,
    })
}

fn free_udp_port() -> Result<u16, String> {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .map_err(|e| format!("no free UDP port: {e}"))
}

/// Counts the allocations per send over iceoryx2 and UDP (the module header).
pub fn count(exe: &Path, s: &Scenario, dir: &Path) -> Result<Counts, String> {
    let name = format!("cbfly-bench-allocs-{}", std::process::id());
    let iceoryx2 = calls(
        exe,
        s,
        TransportSpec::Iceoryx2(name),
        TICKS,
        dir,
        "iceoryx2",
    )?;
    let udp = TransportSpec::Udp(([127, 0, 0, 1], free_udp_port()?).into());
    let udp = calls(exe, s, udp, TICKS, dir, "udp")?;
    Ok(Counts { iceoryx2, udp })
}

/// The page's paragraph on item 8: the counts, and why iceoryx2 0.10 cannot send without one.
pub fn markdown(md: &mut String, counts: &Result<Counts, String>) {
    md.push_str("**Allocations over iceoryx2 (item 8).** ");
    match counts {
        Ok(c) => {
            let line = |c: &Calls| {
                format!(
                    "{} allocations in {} sends ({} ticks): {} per send",
                    c.allocs,
                    c.sends,
                    c.ticks,
                    fmt(c.per_send(), 3)
                )
            };
            let _ = write!(
                md,
                "Counted by callgrind inside the firmware process's transport `send` (the \
                 sends and the heap calls they make): over iceoryx2 {}; over UDP {}. ",
                line(&c.iceoryx2),
                line(&c.udp)
            );
        }
        Err(e) => {
            let _ = write!(md, "Not counted in this run: {e}. ");
        }
    }
    md.push_str(
        "The conformance suite (`cargo test -p cbfly-link --features std --test transport_conformance`) holds \
         every transport to its budget with a counting allocator: zero for UDP and serial, one \
         per send for iceoryx2 (`shm::ALLOCS_PER_SEND`).\n\n\
         No configuration or API of iceoryx2 0.10 publishes a queued message without that \
         allocation (sources in `~/.cargo/registry/src/*/`):\n\n\
         - Every publish–subscribe send loans a sample: `send_copy` calls `loan_uninit` \
         (`iceoryx2-0.10.0/src/port/publisher.rs:719`), `loan` and the slice loans too, and \
         `loan_uninit` (`publisher.rs:754`) builds a `SampleMutUninit` whose `new` \
         (`src/sample_mut_uninit.rs:322`, and `:177` for flatbuffers) creates a \
         `ChunkMutSharedState` (`src/port/details/chunk_mut_shared_state.rs:102`), i.e. \
         `Service::ArcThreadSafetyPolicy::new`. A sample is consumed by `send`, so it cannot be \
         kept across ticks.\n\
         - That policy allocates for every service type: `ipc_threadsafe` and \
         `local_threadsafe` use `MutexProtected::new`, which does \
         `Arc::new(MutexHandle::new())` (`iceoryx2-cal-0.10.0/src/arc_sync_policy/\
         mutex_protected.rs:84`); `ipc` and `local` use `SingleThreaded::new`, \
         `Rc::new(value)` (`single_threaded.rs:69`). The publisher's configuration \
         (allocation strategy, loaned-sample limit, back-pressure) changes none of this.\n\
         - Request–response loans the same way (`src/request_mut_uninit.rs:155`, \
         `src/response_mut_uninit.rs:150`).\n\
         - A service type of one's own with a non-allocating policy would have to implement \
         the hidden `service::internal::ServiceInternal` (`src/service/mod.rs:575`, \
         `#[doc(hidden)]`), and a generic shared-ownership `ArcSyncPolicy<T>` cannot be built \
         without a heap or unsafe code.\n\
         - The blackboard pattern does update without allocating \
         (`EntryHandleMut::update_with_copy`, `src/port/writer.rs:452`, a store into an \
         `UnrestrictedAtomic`), but it is a set of latest values, not a queue, with exactly one \
         writer (`src/service/static_config/blackboard.rs:56`), created by one side and opened \
         by the other (no `open_or_create`). Above all, a writer killed with SIGKILL never \
         gives its entries back: an entry's producer is taken by a compare-and-swap \
         (`iceoryx2-bb-lock-free-0.10.0/src/spmc/unrestricted_atomic.rs:122`) and released \
         only by the producer's `Drop` (`:141`), and the dead-node clean-up does nothing for \
         writers (`iceoryx2-0.10.0/src/service/mod.rs:904`), so a firmware restarted after a \
         crash could never write again under the same name (the conformance suite's \
         kill -9 case).\n\n\
         So the transport keeps publish–subscribe and its one small allocation (and free) \
         per send.\n\n",
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn callgrind_calls_are_summed_by_callee() {
        let text = "\
events: Ir
fn=cbfly_runtime::executive::Executive::lockstep_once
cfn=<cbfly_link::transport::shm::ShmTransport as cbfly_link::transport::Transport>::send
calls=7 0x1234
3 100
cfn=malloc
calls=2 0
4 50
fn=<cbfly_link::transport::shm::ShmTransport as cbfly_link::transport::Transport>::send
cfn=malloc
calls=7 0
5 300
cfn=free
calls=7 0
5 30
cfn=<alloc::vec::Vec<T> as core::clone::Clone>::clone
calls=1 0
1 1
fn=cbfly_runtime::executive::Executive::housekeeping
cfn=<cbfly_link::transport::udp::UdpTransport as cbfly_link::transport::Transport>::send
calls=3 0
1 1
cfn=realloc
calls=1 0
1 1
";
        assert_eq!(parse_callgrind(text), (10, 10));
        assert_eq!(parse_callgrind("events: Ir\n"), (0, 0));
    }

    #[test]
    fn allocations_per_send_need_a_send() {
        let c = Calls {
            ticks: 2000,
            sends: 2050,
            allocs: 4100,
        };
        assert_eq!(c.per_send(), Some(2.0));
        let none = Calls { sends: 0, ..c };
        assert_eq!(none.per_send(), None);
    }
}
