//! Transport conformance suite: ONE set of cases, generic over a factory that makes a connected
//! (simulator, firmware) pair, instantiated for UDP, iceoryx2 and serial (a socat PTY pair) by
//! the `conformance_suite!` macro at the bottom. Every pair gets its own port / service name /
//! temporary directory, so the cases run in parallel. Each case starts with a short handshake
//! (the firmware speaks first, so the UDP simulator learns its peer) that leaves both directions
//! empty. No case asserts a wall-clock duration; the time limits here only turn a hang into a
//! failure ("no progress for 30 s").
//!
//! The binary has a counting `#[global_allocator]` (per-thread counts, so that the test
//! harness's own threads do not count) for the steady-state zero-allocation case, and re-runs
//! itself as a child process (the ignored `child_peer` test) for the kill -9 case.
//!
//! The serial cases need `socat`; without it they FAIL and say so.
#![cfg(feature = "std")]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use cbfly_link::transport::{open, Role, Transport, TransportSpec, UdpTransport, MAX_CHUNK};

// ---------------------------------------------------------------------------------------------
// Counting allocator (per thread).

struct CountingAlloc;

thread_local! {
    // Const init and no Drop: touching it never allocates or registers a destructor.
    static THREAD_ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    // `try_with`: safe during thread teardown, when the slot may be gone.
    let _ = THREAD_ALLOCS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged (so the
// GlobalAlloc contract is `System`'s); the counting touches only a const-initialised Cell.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn thread_allocs() -> usize {
    THREAD_ALLOCS.with(|c| c.get())
}

// ---------------------------------------------------------------------------------------------
// Pairs and factories.

type Boxed = Box<dyn Transport + Send>;

/// How long a loop may go without progress before the case fails (a hang, not a timing check).
const GIVE_UP: Duration = Duration::from_secs(30);

/// A connected pair's specs, and whatever keeps the link alive (the socat process).
struct Link {
    sim_spec: TransportSpec,
    fw_spec: TransportSpec,
    /// Heap allocations one `send` makes in steady state (0, but 1 for iceoryx2 0.10).
    allocs_per_send: usize,
    /// Checked after a killed firmware process was replaced (iceoryx2: no dead node is left).
    after_replacement: Option<fn(&TransportSpec)>,
    _socat: Option<Socat>,
}

impl Link {
    fn open_sim(&self) -> Boxed {
        open(&self.sim_spec, Role::Simulator)
            .unwrap_or_else(|e| panic!("open {} as simulator: {e}", self.sim_spec))
    }
    fn open_fw(&self) -> Boxed {
        open(&self.fw_spec, Role::Firmware)
            .unwrap_or_else(|e| panic!("open {} as firmware: {e}", self.fw_spec))
    }
}

type Factory = fn() -> (Link, Boxed, Boxed);

fn unique(tag: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    format!(
        "{tag}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

mod factories {
    use super::*;

    pub fn udp() -> (Link, Boxed, Boxed) {
        let (sim, addr) = UdpTransport::bind_sim("127.0.0.1:0".parse().unwrap()).unwrap();
        assert_ne!(addr.port(), 0, "bind_sim must report the port it bound");
        let spec = TransportSpec::Udp(addr);
        let link = Link {
            sim_spec: spec.clone(),
            fw_spec: spec,
            allocs_per_send: 0,
            after_replacement: None,
            _socat: None,
        };
        let fw = link.open_fw();
        (link, Box::new(sim), fw)
    }

    pub fn shm() -> (Link, Boxed, Boxed) {
        let spec = TransportSpec::Iceoryx2(unique("conformance"));
        let link = Link {
            sim_spec: spec.clone(),
            fw_spec: spec,
            allocs_per_send: cbfly_link::transport::shm::ALLOCS_PER_SEND,
            after_replacement: Some(no_dead_fw_node),
            _socat: None,
        };
        let sim = link.open_sim();
        let fw = link.open_fw();
        (link, sim, fw)
    }

    /// The replaced firmware's node was cleaned up: exactly one firmware node under this NAME,
    /// and it is alive (ShmTransport names its node `cbfly-fw-NAME`).
    fn no_dead_fw_node(spec: &TransportSpec) {
        use ::iceoryx2::node::NodeView;
        use ::iceoryx2::prelude::{ipc_threadsafe, CallbackProgression, Config, Node, NodeState};
        let TransportSpec::Iceoryx2(name) = spec else {
            panic!("{spec} is not an iceoryx2 spec")
        };
        let wanted = format!("cbfly-fw-{name}");
        let (mut alive, mut dead) = (0, 0);
        Node::<ipc_threadsafe::Service>::list(Config::global_config(), |state| {
            let named = |d: &Option<::iceoryx2::node::NodeDetails>| {
                d.as_ref().is_some_and(|d| d.name().as_str() == wanted)
            };
            match &state {
                NodeState::Alive(v) if named(v.details()) => alive += 1,
                NodeState::Dead(v) if named(v.details()) => dead += 1,
                _ => {}
            }
            CallbackProgression::Continue
        })
        .unwrap();
        assert_eq!(
            (alive, dead),
            (1, 0),
            "{wanted}: (alive, dead) firmware nodes after the replacement"
        );
    }

    pub fn serial() -> (Link, Boxed, Boxed) {
        let socat = Socat::start();
        let link = Link {
            sim_spec: TransportSpec::Serial {
                path: socat.a.display().to_string(),
                baud: 921_600,
            },
            fw_spec: TransportSpec::Serial {
                path: socat.b.display().to_string(),
                baud: 921_600,
            },
            allocs_per_send: 0,
            after_replacement: None,
            _socat: Some(socat),
        };
        let sim = link.open_sim();
        let fw = link.open_fw();
        (link, sim, fw)
    }
}

/// A socat PTY pair in its own temporary directory; killed and removed on drop.
struct Socat {
    child: Child,
    dir: PathBuf,
    a: PathBuf,
    b: PathBuf,
}

impl Socat {
    fn start() -> Socat {
        let dir = std::env::temp_dir().join(unique("cbfly-serial"));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("ttyA"), dir.join("ttyB"));
        let pty = |p: &Path| format!("pty,raw,echo=0,link={}", p.display());
        let mut child = match Command::new("socat")
            .args(["-d", "-d", &pty(&a), &pty(&b)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
        {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => panic!(
                "socat is not installed, and the serial transport tests need it: install socat \
                 (e.g. `apt-get install socat`; CI installs it)"
            ),
            Err(e) => panic!("cannot start socat: {e}"),
        };
        let start = Instant::now();
        // Both links, and the PTYs they point to, must exist before anyone opens them.
        while !(a.exists() && b.exists()) {
            if let Some(status) = child.try_wait().unwrap() {
                panic!(
                    "socat exited ({status}) before creating {} and {}",
                    a.display(),
                    b.display()
                );
            }
            assert!(
                start.elapsed() < GIVE_UP,
                "socat did not create its PTY links"
            );
            thread::sleep(Duration::from_millis(5));
        }
        Socat { child, dir, a, b }
    }
}

impl Drop for Socat {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

// ---------------------------------------------------------------------------------------------
// Handshake: firmware HELLO (repeated) → simulator ACK per HELLO → firmware END (once, after the
// first ACK) → simulator FIN. Every HELLO precedes END and every ACK precedes FIN in stream
// order, so once each side has seen the other's last token both directions are empty. Bytes
// that are not tokens are ignored (stale bytes after a restart).

const HELLO: u8 = 0xF1;
const ACK: u8 = 0xF2;
const END: u8 = 0xF3;
const FIN: u8 = 0xF4;
const STEP_WAIT: Duration = Duration::from_millis(2);

#[derive(Default)]
struct SimHalf {
    done: bool,
}

impl SimHalf {
    fn step(&mut self, sim: &mut Boxed) {
        if self.done || !sim.wait_readable(STEP_WAIT).unwrap() {
            return;
        }
        let mut buf = [0u8; MAX_CHUNK];
        let n = sim.recv(&mut buf).unwrap();
        for &b in &buf[..n] {
            match b {
                HELLO => sim.send(&[ACK]).unwrap(),
                END => {
                    sim.send(&[FIN]).unwrap();
                    self.done = true;
                    return;
                }
                _ => {}
            }
        }
    }
}

#[derive(Default)]
struct FwHalf {
    sent_end: bool,
    done: bool,
    /// Bytes that followed FIN in the same read (only a child peer can see any).
    leftover: Vec<u8>,
}

impl FwHalf {
    fn step(&mut self, fw: &mut Boxed) {
        if self.done {
            return;
        }
        if !self.sent_end {
            fw.send(&[HELLO]).unwrap();
        }
        if !fw.wait_readable(STEP_WAIT).unwrap() {
            return;
        }
        let mut buf = [0u8; MAX_CHUNK];
        let n = fw.recv(&mut buf).unwrap();
        for (i, &b) in buf[..n].iter().enumerate() {
            match b {
                ACK if !self.sent_end => {
                    fw.send(&[END]).unwrap();
                    self.sent_end = true;
                }
                FIN if self.sent_end => {
                    self.done = true;
                    self.leftover.extend_from_slice(&buf[i + 1..n]);
                    return;
                }
                _ => {}
            }
        }
    }
}

fn handshake(sim: &mut Boxed, fw: &mut Boxed) {
    let (mut s, mut f) = (SimHalf::default(), FwHalf::default());
    let start = Instant::now();
    while !(s.done && f.done) {
        assert!(
            start.elapsed() < GIVE_UP,
            "handshake between {} and {} did not complete (sim done {}, fw sent END {}, fw done {})",
            sim.describe(),
            fw.describe(),
            s.done,
            f.sent_end,
            f.done
        );
        f.step(fw);
        s.step(sim);
    }
    assert!(f.leftover.is_empty(), "bytes after FIN: {:?}", f.leftover);
}

fn connected(make: Factory) -> (Link, Boxed, Boxed) {
    let (link, mut sim, mut fw) = make();
    handshake(&mut sim, &mut fw);
    (link, sim, fw)
}

// ---------------------------------------------------------------------------------------------
// Stream helpers.

/// Everything `rx` has waiting, appended to `out`.
fn drain(rx: &mut Boxed, out: &mut Vec<u8>) {
    let mut buf = [0u8; MAX_CHUNK];
    loop {
        let n = rx.recv(&mut buf).unwrap();
        if n == 0 {
            return;
        }
        assert!(n <= MAX_CHUNK);
        out.extend_from_slice(&buf[..n]);
    }
}

/// Reads until `out` holds `len` bytes (fails on a stall or on more bytes than expected).
fn read_until(rx: &mut Boxed, out: &mut Vec<u8>, len: usize) {
    let mut last_progress = Instant::now();
    let mut had = out.len();
    while out.len() < len {
        if rx.wait_readable(Duration::from_millis(50)).unwrap() {
            drain(rx, out);
        }
        if out.len() > had {
            had = out.len();
            last_progress = Instant::now();
        }
        assert!(
            last_progress.elapsed() < GIVE_UP,
            "{}: stalled at {} of {len} bytes",
            rx.describe(),
            out.len()
        );
    }
    assert_eq!(
        out.len(),
        len,
        "{}: more bytes than were sent",
        rx.describe()
    );
}

fn assert_same_stream(got: &[u8], want: &[u8], ends: &[usize], what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: stream length");
    if let Some(i) = got.iter().zip(want).position(|(a, b)| a != b) {
        let chunk = ends.partition_point(|&e| e <= i);
        panic!(
            "{what}: byte {i} (in chunk {chunk}) is {:#04x}, expected {:#04x}",
            got[i], want[i]
        );
    }
}

/// A small deterministic PRNG (xorshift64*).
fn next(state: &mut u64) -> u64 {
    *state ^= *state >> 12;
    *state ^= *state << 25;
    *state ^= *state >> 27;
    state.wrapping_mul(0x2545_F491_4F6C_DD1D)
}

/// Chunk `seq` of a test stream: length 1..=max_len, starting with (up to) the 4 little-endian
/// bytes of `seq`, then pseudo-random bytes seeded by `seq` and `salt`.
fn chunk(seq: u32, salt: u64, max_len: usize, out: &mut Vec<u8>) {
    let mut state = (u64::from(seq) << 20) ^ salt ^ 0x9E37_79B9_7F4A_7C15;
    next(&mut state);
    let len = 1 + (next(&mut state) % max_len as u64) as usize;
    out.clear();
    out.extend(seq.to_le_bytes().iter().take(len));
    while out.len() < len {
        out.push((next(&mut state) >> 56) as u8);
    }
}

/// Sends `count` chunks tx → rx, keeping at most 64 chunks / 16 KiB in flight (the receiver is
/// drained in between, in this thread), and compares the reassembled stream byte for byte.
fn stream(tx: &mut Boxed, rx: &mut Boxed, count: u32, salt: u64) {
    const WINDOW_CHUNKS: usize = 64;
    const WINDOW_BYTES: usize = 16 * 1024;
    let what = format!("{} → {}", tx.describe(), rx.describe());
    let mut want = Vec::new();
    let mut ends = Vec::new();
    let mut got = Vec::new();
    let mut c = Vec::new();
    for seq in 0..count {
        chunk(seq, salt, 300, &mut c);
        tx.send(&c).unwrap();
        want.extend_from_slice(&c);
        ends.push(want.len());
        drain(rx, &mut got);
        let mut last_progress = Instant::now();
        loop {
            let in_flight = ends.len() - ends.partition_point(|&e| e <= got.len());
            if in_flight <= WINDOW_CHUNKS && want.len() - got.len().min(want.len()) <= WINDOW_BYTES
            {
                break;
            }
            let had = got.len();
            if rx.wait_readable(Duration::from_millis(50)).unwrap() {
                drain(rx, &mut got);
            }
            if got.len() > had {
                last_progress = Instant::now();
            }
            assert!(
                last_progress.elapsed() < GIVE_UP,
                "{what}: stalled at {} of {} bytes after chunk {seq}",
                got.len(),
                want.len()
            );
        }
    }
    read_until(rx, &mut got, want.len());
    assert_same_stream(&got, &want, &ends, &what);
    assert_eq!(
        rx.recv(&mut [0u8; MAX_CHUNK]).unwrap(),
        0,
        "{what}: extra bytes"
    );
}

// ---------------------------------------------------------------------------------------------
// The cases.

mod cases {
    use super::*;

    /// Case 1: Bytes sim → fw and fw → sim arrive intact (every byte value, and a full MAX_CHUNK).
    pub fn intact_both_ways(make: Factory) {
        let (_link, mut sim, mut fw) = connected(make);
        let all: Vec<u8> = (0..=255u8).collect();
        let full: Vec<u8> = (0..MAX_CHUNK).map(|i| (i * 31 % 251) as u8).collect();
        for payload in [&b"to the firmware"[..], &all, &full] {
            sim.send(payload).unwrap();
            let mut got = Vec::new();
            read_until(&mut fw, &mut got, payload.len());
            assert_eq!(got, payload, "sim → fw");
        }
        for payload in [&b"to the simulator"[..], &all, &full] {
            fw.send(payload).unwrap();
            let mut got = Vec::new();
            read_until(&mut sim, &mut got, payload.len());
            assert_eq!(got, payload, "fw → sim");
        }
    }

    /// Case 2: Order and integrity over 5,000 chunks of 1..=300 bytes, each way.
    pub fn ordered_and_intact(make: Factory) {
        let (_link, mut sim, mut fw) = connected(make);
        stream(&mut sim, &mut fw, 5_000, 1);
        stream(&mut fw, &mut sim, 5_000, 2);
    }

    /// Case 3: An idle link: recv gives Ok(0), a short wait gives Ok(false).
    pub fn idle_link_is_quiet(make: Factory) {
        let (_link, mut sim, mut fw) = connected(make);
        let mut buf = [0u8; MAX_CHUNK];
        for t in [&mut sim, &mut fw] {
            assert_eq!(
                t.recv(&mut buf).unwrap(),
                0,
                "{}: recv on an idle link",
                t.describe()
            );
            assert!(
                !t.wait_readable(Duration::from_millis(20)).unwrap(),
                "{}: wait_readable on an idle link said readable",
                t.describe()
            );
            assert!(!t.wait_readable(Duration::ZERO).unwrap());
            assert_eq!(t.recv(&mut buf).unwrap(), 0);
        }
    }

    /// Case 4: wait_readable returns Ok(true) once the peer (on another thread) has sent.
    pub fn wait_wakes_when_peer_sends(make: Factory) {
        let (_link, sim, fw) = connected(make);
        let (mut waiter, mut sender) = (fw, sim);
        for dir in 0..2 {
            let payload = format!("wake up, direction {dir}").into_bytes();
            let p = payload.clone();
            let th = thread::spawn(move || {
                thread::sleep(Duration::from_millis(30));
                sender.send(&p).unwrap();
                sender
            });
            let woke = waiter.wait_readable(GIVE_UP).unwrap();
            sender = th.join().unwrap();
            assert!(
                woke,
                "{}: wait_readable timed out although the peer sent",
                waiter.describe()
            );
            let mut got = Vec::new();
            read_until(&mut waiter, &mut got, payload.len());
            assert_eq!(got, payload);
            core::mem::swap(&mut waiter, &mut sender);
        }
    }

    /// Case 5: A burst of 200 chunks sent while the receiver does not read arrives complete.
    pub fn burst_is_buffered(make: Factory) {
        let (_link, mut sim, mut fw) = connected(make);
        burst(&mut sim, &mut fw, 5);
        burst(&mut fw, &mut sim, 6);
    }

    fn burst(tx: &mut Boxed, rx: &mut Boxed, salt: u64) {
        let mut want = Vec::new();
        let mut ends = Vec::new();
        let mut c = Vec::new();
        for seq in 0..200 {
            chunk(seq, salt, 120, &mut c);
            tx.send(&c).unwrap();
            want.extend_from_slice(&c);
            ends.push(want.len());
        }
        let mut got = Vec::new();
        read_until(rx, &mut got, want.len());
        assert_same_stream(&got, &want, &ends, "burst");
    }

    /// Case 6: The peer going away (dropped) does not make send panic or fail, and the survivor
    /// reads an idle link. (Serial over socat too: socat keeps both PTYs and discards what the
    /// closed side does not read; on other ttys serial.rs allows a clear Err.)
    pub fn peer_gone_is_not_fatal(make: Factory) {
        for drop_fw in [true, false] {
            let (_link, sim, fw) = connected(make);
            let (mut survivor, gone) = if drop_fw { (sim, fw) } else { (fw, sim) };
            let gone_name = gone.describe().to_owned();
            drop(gone);
            let who = survivor.describe().to_owned();
            let mut buf = [0u8; MAX_CHUNK];
            for i in 0..100u32 {
                survivor
                    .send(&i.to_le_bytes())
                    .unwrap_or_else(|e| panic!("{who}: send after {gone_name} went away: {e}"));
                let n = survivor.recv(&mut buf);
                assert_eq!(n.unwrap(), 0, "{who}: recv with the peer gone");
            }
            assert!(!survivor.wait_readable(Duration::from_millis(5)).unwrap());
        }
    }

    /// Case 7: No heap allocation in steady state: 10,000 ping-pong round trips (send, wait_readable
    /// and recv on both ends, all in this thread) allocate nothing on this thread — except, over
    /// iceoryx2, the one allocation per published sample that iceoryx2 0.10 makes inside
    /// `Publisher::loan_uninit` (see shm.rs; no API of 0.10 avoids it): the receive side
    /// (wait_readable + recv) must allocate nothing, and the send side exactly
    /// `allocs_per_send` per send.
    pub fn steady_state_does_not_allocate(make: Factory) {
        let (link, mut sim, mut fw) = connected(make);
        let mut ping = [0u8; 64];
        let mut buf = [0u8; MAX_CHUNK];
        let mut rtt_ns: Vec<u32> = Vec::with_capacity(10_000);

        // Reads exactly 64 bytes (a reply may come in pieces: serial) through `buf`, the
        // MAX_CHUNK recv buffer the trait asks for; returns the allocations made while doing so.
        fn receive_exactly(
            rx: &mut Boxed,
            buf: &mut [u8; MAX_CHUNK],
            out: &mut [u8; 64],
            i: u32,
        ) -> usize {
            let before = thread_allocs();
            let mut have = 0;
            while have < out.len() {
                assert!(rx.wait_readable(GIVE_UP).unwrap(), "round trip {i} lost");
                let n = rx.recv(buf).unwrap();
                assert!(have + n <= out.len(), "round trip {i}: too many bytes");
                out[have..have + n].copy_from_slice(&buf[..n]);
                have += n;
            }
            thread_allocs() - before
        }
        // One round trip, sim → fw → (echo) → sim, checking every byte; returns the
        // allocations made on the receive side.
        fn round_trip(
            sim: &mut Boxed,
            fw: &mut Boxed,
            ping: &mut [u8; 64],
            buf: &mut [u8; MAX_CHUNK],
            i: u32,
        ) -> usize {
            let mut got = [0u8; 64];
            ping[..4].copy_from_slice(&i.to_le_bytes());
            ping[4..8].copy_from_slice(&(!i).to_le_bytes());
            sim.send(&ping[..]).unwrap();
            let mut recv_allocs = receive_exactly(fw, buf, &mut got, i);
            assert!(got == *ping, "ping {i} corrupted");
            fw.send(&got).unwrap();
            recv_allocs += receive_exactly(sim, buf, &mut got, i);
            assert!(got == *ping, "pong {i} corrupted");
            recv_allocs
        }

        for i in 0..100 {
            round_trip(&mut sim, &mut fw, &mut ping, &mut buf, i);
        }
        const ROUND_TRIPS: u32 = 10_000;
        let before = thread_allocs();
        let mut recv_allocs = 0;
        for i in 0..ROUND_TRIPS {
            let t0 = Instant::now();
            recv_allocs += round_trip(&mut sim, &mut fw, &mut ping, &mut buf, 100 + i);
            rtt_ns.push(t0.elapsed().as_nanos().min(u128::from(u32::MAX)) as u32);
        }
        let allocs = thread_allocs() - before;
        let (sim_name, fw_name) = (sim.describe(), fw.describe());
        assert_eq!(
            recv_allocs, 0,
            "{sim_name} ↔ {fw_name}: wait_readable + recv allocated {recv_allocs} times in \
             {ROUND_TRIPS} round trips"
        );
        let sends = 2 * ROUND_TRIPS as usize;
        let send_allocs = allocs - recv_allocs;
        // Exactly the budget: a transport that allocates less than its documented figure
        // fails too, so the figure (docs/benchmarks.md quotes it) stays true.
        assert_eq!(
            send_allocs,
            link.allocs_per_send * sends,
            "{sim_name} ↔ {fw_name}: {sends} sends allocated {send_allocs} times (budget {} \
             per send)",
            link.allocs_per_send
        );
        rtt_ns.sort_unstable();
        eprintln!(
            "round trip {sim_name}: median {:.1} µs, p99 {:.1} µs; {send_allocs} allocations \
             in {sends} sends",
            f64::from(rtt_ns[rtt_ns.len() / 2]) / 1e3,
            f64::from(rtt_ns[rtt_ns.len() * 99 / 100]) / 1e3
        );
    }

    fn exchange(sim: &mut Boxed, fw: &mut Boxed, tag: &str) {
        let down = format!("{tag}: sim → fw").into_bytes();
        sim.send(&down).unwrap();
        let mut got = Vec::new();
        read_until(fw, &mut got, down.len());
        assert_eq!(got, down);
        let up = format!("{tag}: fw → sim").into_bytes();
        fw.send(&up).unwrap();
        let mut got = Vec::new();
        read_until(sim, &mut got, up.len());
        assert_eq!(got, up);
    }

    /// Case 8: A side that restarts (dropped, then opened afresh with the same spec) talks again.
    pub fn restarted_peer_reconnects(make: Factory) {
        let (link, mut sim, mut fw) = connected(make);
        exchange(&mut sim, &mut fw, "before");
        for round in 0..2 {
            drop(fw);
            fw = link.open_fw();
            handshake(&mut sim, &mut fw);
            exchange(&mut sim, &mut fw, &format!("firmware restart {round}"));
        }
        for round in 0..2 {
            drop(sim);
            sim = link.open_sim();
            handshake(&mut sim, &mut fw);
            exchange(&mut sim, &mut fw, &format!("simulator restart {round}"));
        }
    }

    /// Case 9: A firmware process killed with SIGKILL (no clean-up) is replaced by a new one under
    /// the same spec, and traffic flows again (iceoryx2: its dead node is cleaned up).
    pub fn killed_peer_is_replaced(make: Factory) {
        let (link, mut sim, fw) = make();
        drop(fw);
        for round in 0..3 {
            let mut child = spawn_child_peer(&link.fw_spec);
            let mut s = SimHalf::default();
            let start = Instant::now();
            while !s.done {
                if let Some(status) = child.try_wait().unwrap() {
                    panic!("child peer (round {round}) exited early: {status}");
                }
                assert!(
                    start.elapsed() < GIVE_UP,
                    "no handshake with child peer {round}"
                );
                s.step(&mut sim);
            }
            if round > 0 {
                if let Some(check) = link.after_replacement {
                    check(&link.fw_spec);
                }
            }
            for k in 0..20 {
                let msg = format!("round {round} message {k}: echo me").into_bytes();
                sim.send(&msg).unwrap();
                let mut got = Vec::new();
                read_until(&mut sim, &mut got, msg.len());
                assert_eq!(got, msg, "echo from child peer {round}");
            }
            child.kill().unwrap(); // SIGKILL
            let status = child.wait().unwrap();
            assert!(
                !status.success(),
                "the child was killed, not finished: {status}"
            );
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The child peer process for case 9.

const CHILD_ENV: &str = "CBFLY_TRANSPORT_CHILD_SPEC";

fn spawn_child_peer(spec: &TransportSpec) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args([
            "child_peer",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, spec.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// Not a test: the firmware-side echo peer that `killed_peer_is_replaced` runs in a child process
/// (it does nothing unless the environment variable is set) and kills with SIGKILL.
#[test]
#[ignore = "helper process for the kill -9 cases"]
fn child_peer() {
    let Ok(spec) = std::env::var(CHILD_ENV) else {
        return;
    };
    let spec: TransportSpec = spec.parse().unwrap();
    let mut fw = open(&spec, Role::Firmware).unwrap();
    let mut f = FwHalf::default();
    while !f.done {
        f.step(&mut fw);
    }
    if !f.leftover.is_empty() {
        fw.send(&f.leftover).unwrap();
    }
    // Echo until killed (or, should the parent vanish, for at most two minutes).
    let start = Instant::now();
    let mut buf = [0u8; MAX_CHUNK];
    while start.elapsed() < Duration::from_secs(120) {
        if fw.wait_readable(Duration::from_millis(100)).unwrap() {
            let n = fw.recv(&mut buf).unwrap();
            fw.send(&buf[..n]).unwrap();
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The suite, once per transport.

macro_rules! conformance_suite {
    ($($kind:ident => $make:path;)*) => {$(
        mod $kind {
            use super::*;

            #[test]
            fn bytes_arrive_intact_both_ways() {
                cases::intact_both_ways($make)
            }
            #[test]
            fn order_and_integrity_over_5000_chunks() {
                cases::ordered_and_intact($make)
            }
            #[test]
            fn idle_link_is_quiet() {
                cases::idle_link_is_quiet($make)
            }
            #[test]
            fn wait_wakes_when_peer_sends() {
                cases::wait_wakes_when_peer_sends($make)
            }
            #[test]
            fn burst_of_200_chunks_is_buffered() {
                cases::burst_is_buffered($make)
            }
            #[test]
            fn peer_gone_is_not_fatal() {
                cases::peer_gone_is_not_fatal($make)
            }
            #[test]
            fn steady_state_does_not_allocate() {
                cases::steady_state_does_not_allocate($make)
            }
            #[test]
            fn restarted_peer_reconnects() {
                cases::restarted_peer_reconnects($make)
            }
            #[test]
            fn killed_peer_is_replaced() {
                cases::killed_peer_is_replaced($make)
            }
        }
    )*};
}

conformance_suite! {
    udp => factories::udp;
    iceoryx2 => factories::shm;
    serial => factories::serial;
}

/// The allocator really counts (so a 0 in case 7 means something).
#[test]
fn counting_allocator_sees_this_thread() {
    let before = thread_allocs();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(thread_allocs() > before, "a Vec allocation was not counted");
    drop(v);
}

/// Serial only: when the tty itself goes away (socat killed, like an unplugged adapter), recv
/// and send report an I/O error instead of hanging or pretending all is well.
#[test]
fn serial_tty_gone_is_an_io_error() {
    let (link, mut sim, fw) = connected(factories::serial);
    drop(fw);
    drop(link); // kills socat: the PTY master behind `sim` closes
    let mut buf = [0u8; MAX_CHUNK];
    // The hang-up may show as "readable" (the error then comes from recv) or as an error.
    let waited = sim.wait_readable(GIVE_UP);
    assert!(
        matches!(
            waited,
            Ok(true) | Err(cbfly_link::transport::TransportError::Io(_))
        ),
        "wait_readable on a vanished tty gave {waited:?}"
    );
    let got = sim.recv(&mut buf);
    assert!(
        matches!(got, Err(cbfly_link::transport::TransportError::Io(_))),
        "recv on a vanished tty gave {got:?}"
    );
    let sent = sim.send(b"anyone?");
    assert!(
        matches!(sent, Err(cbfly_link::transport::TransportError::Io(_))),
        "send on a vanished tty gave {sent:?}"
    );
}
