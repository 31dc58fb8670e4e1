//! An in-memory [`Transport`] pair for `--transport inproc`: the firmware's executive runs in a
//! thread of the simulator's process and the two exchange the same MAVLink bytes as over
//! UDP or shared memory, through two byte queues.
//!
//! Each queue is a mutex-protected byte ring with its length mirrored in an atomic, so that the
//! reader can spin on it without taking the lock: `wait_readable` spins first (the adaptive
//! spin of [`cbfly_link::transport::spin`], up to the time a lockstep peer takes to answer),
//! and only then sleeps on a condition variable. The writer signals the condition
//! variable only when the reader said, under the lock, that it is going to sleep, so a send
//! to a spinning (or busy) reader makes no system call. The rings are allocated once with room
//! for a second of traffic (bytes beyond that are dropped), so steady-state calls do not touch
//! the heap.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use cbfly_link::transport::spin::Spin;
use cbfly_link::transport::{Transport, TransportError};

/// A queue's contents and whether its reader sleeps on `Queue::ready`.
struct Ring {
    bytes: VecDeque<u8>,
    reader_sleeps: bool,
}

struct Queue {
    ring: Mutex<Ring>,
    /// `ring.bytes.len()`, written under the lock, read without it.
    len: AtomicUsize,
    ready: Condvar,
}

impl Queue {
    fn new() -> Self {
        Self {
            ring: Mutex::new(Ring {
                bytes: VecDeque::with_capacity(CAPACITY),
                reader_sleeps: false,
            }),
            len: AtomicUsize::new(0),
            ready: Condvar::new(),
        }
    }

    fn lock(&self) -> Result<MutexGuard<'_, Ring>, TransportError> {
        self.ring.lock().map_err(|_| poisoned())
    }

    fn has_bytes(&self) -> bool {
        self.len.load(Ordering::Acquire) > 0
    }
}

/// One end of an in-memory link.
pub struct MemoryTransport {
    rx: Arc<Queue>,
    tx: Arc<Queue>,
    spin: Spin,
    name: &'static str,
}

const CAPACITY: usize = 1 << 20;

/// A connected pair: (simulator end, firmware end).
pub fn pair() -> (MemoryTransport, MemoryTransport) {
    let a = Arc::new(Queue::new());
    let b = Arc::new(Queue::new());
    (
        MemoryTransport {
            rx: a.clone(),
            tx: b.clone(),
            spin: Spin::new(),
            name: "inproc (simulator end)",
        },
        MemoryTransport {
            rx: b,
            tx: a,
            spin: Spin::new(),
            name: "inproc (firmware end)",
        },
    )
}

fn poisoned() -> TransportError {
    TransportError::Config("in-process link: the other side panicked".into())
}

impl Transport for MemoryTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut ring = self.tx.lock()?;
        if ring.bytes.len() + bytes.len() <= CAPACITY {
            ring.bytes.extend(bytes);
            self.tx.len.store(ring.bytes.len(), Ordering::Release);
        }
        let wake = ring.reader_sleeps;
        drop(ring);
        if wake {
            self.tx.ready.notify_one();
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        if !self.rx.has_bytes() {
            return Ok(0);
        }
        let mut ring = self.rx.lock()?;
        let n = ring.bytes.len().min(buf.len());
        let (front, back) = ring.bytes.as_slices();
        let from_front = n.min(front.len());
        buf[..from_front].copy_from_slice(&front[..from_front]);
        buf[from_front..n].copy_from_slice(&back[..n - from_front]);
        ring.bytes.drain(..n);
        self.rx.len.store(ring.bytes.len(), Ordering::Release);
        Ok(n)
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let start = Instant::now();
        let rx = &*self.rx;
        if self
            .spin
            .until(start, timeout, || Ok::<_, TransportError>(rx.has_bytes()))?
        {
            return Ok(true);
        }
        let mut ring = rx.lock()?;
        loop {
            if !ring.bytes.is_empty() {
                return Ok(true);
            }
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Ok(false);
            }
            ring.reader_sleeps = true;
            let (woken, _) = rx.ready.wait_timeout(ring, left).map_err(|_| poisoned())?;
            ring = woken;
            ring.reader_sleeps = false;
        }
    }

    fn describe(&self) -> &str {
        self.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_all(t: &mut MemoryTransport) -> Vec<u8> {
        let mut out = Vec::new();
        let mut buf = [0u8; 7];
        loop {
            let n = t.recv(&mut buf).unwrap();
            if n == 0 {
                return out;
            }
            out.extend_from_slice(&buf[..n]);
        }
    }

    #[test]
    fn bytes_cross_in_order_both_ways_through_a_small_buffer() {
        let (mut sim, mut fw) = pair();
        assert!(!fw.wait_readable(Duration::ZERO).unwrap());
        sim.send(b"hello, ").unwrap();
        sim.send(b"firmware").unwrap();
        assert!(fw.wait_readable(Duration::ZERO).unwrap());
        assert_eq!(read_all(&mut fw), b"hello, firmware");
        assert!(!fw.wait_readable(Duration::from_millis(1)).unwrap());
        fw.send(b"hello, simulator").unwrap();
        assert_eq!(read_all(&mut sim), b"hello, simulator");
        assert_eq!(read_all(&mut fw), b"");
    }

    #[test]
    fn a_sleeping_reader_is_woken_by_a_send_from_another_thread() {
        let (mut sim, mut fw) = pair();
        let th = std::thread::spawn(move || {
            // Long after fw's spin, so that it sleeps on the condition variable.
            std::thread::sleep(Duration::from_millis(20));
            sim.send(b"wake").unwrap();
            sim
        });
        assert!(fw.wait_readable(Duration::from_secs(30)).unwrap());
        th.join().unwrap();
        assert_eq!(read_all(&mut fw), b"wake");
    }

    #[test]
    fn a_full_queue_drops_what_does_not_fit() {
        let (mut sim, mut fw) = pair();
        let big = vec![7u8; CAPACITY - 3];
        sim.send(&big).unwrap();
        sim.send(b"four").unwrap();
        sim.send(b"abc").unwrap();
        let got = read_all(&mut fw);
        assert_eq!(got.len(), CAPACITY);
        assert_eq!(&got[CAPACITY - 3..], b"abc");
    }
}
