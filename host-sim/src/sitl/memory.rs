//! An in-memory [`Transport`] pair for `--transport inproc`: the firmware's executive runs in a
//! thread of the simulator's process and the two exchange the same MAVLink bytes as over
//! UDP or shared memory, through two byte queues (mutex + condition variable). The queues
//! are allocated once with room for a second of traffic, so steady-state calls do not touch
//! the heap.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use cbfly_link::transport::{Transport, TransportError};

#[derive(Default)]
struct Queue {
    bytes: Mutex<VecDeque<u8>>,
    ready: Condvar,
}

/// One end of an in-memory link.
pub struct MemoryTransport {
    rx: Arc<Queue>,
    tx: Arc<Queue>,
    name: &'static str,
}

const CAPACITY: usize = 1 << 20;

/// A connected pair: (simulator end, firmware end).
pub fn pair() -> (MemoryTransport, MemoryTransport) {
    let a = Arc::new(Queue {
        bytes: Mutex::new(VecDeque::with_capacity(CAPACITY)),
        ready: Condvar::new(),
    });
    let b = Arc::new(Queue {
        bytes: Mutex::new(VecDeque::with_capacity(CAPACITY)),
        ready: Condvar::new(),
    });
    (
        MemoryTransport {
            rx: a.clone(),
            tx: b.clone(),
            name: "inproc (simulator end)",
        },
        MemoryTransport {
            rx: b,
            tx: a,
            name: "inproc (firmware end)",
        },
    )
}

fn poisoned() -> TransportError {
    TransportError::Config("in-process link: the other side panicked".into())
}

impl Transport for MemoryTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let mut q = self.tx.bytes.lock().map_err(|_| poisoned())?;
        if q.len() + bytes.len() <= CAPACITY {
            q.extend(bytes.iter().copied());
        }
        self.tx.ready.notify_one();
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        let mut q = self.rx.bytes.lock().map_err(|_| poisoned())?;
        let n = q.len().min(buf.len());
        for (d, s) in buf.iter_mut().zip(q.drain(..n)) {
            *d = s;
        }
        Ok(n)
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        let q = self.rx.bytes.lock().map_err(|_| poisoned())?;
        if !q.is_empty() {
            return Ok(true);
        }
        let (q, _) = self
            .rx
            .ready
            .wait_timeout(q, timeout)
            .map_err(|_| poisoned())?;
        Ok(!q.is_empty())
    }

    fn describe(&self) -> &str {
        self.name
    }
}
