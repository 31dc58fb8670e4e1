//! iceoryx2 shared-memory transport (`iceoryx2:NAME`): zero-copy publish–subscribe of byte
//! slices (`[u8]`, up to [`MAX_CHUNK`] per sample; a sample holds exactly the bytes sent, and
//! only those are copied) over two services, `cbfly/NAME/to_fw` and `cbfly/NAME/to_sim`, plus
//! an event service of the same name per direction so the receiver can sleep in the OS: `send`
//! publishes and then notifies; `wait_readable` checks for a sample, spins (the adaptive spin
//! of [`super::spin`], at most [`super::SPIN`]), then blocks in the listener's timed wait
//! (consuming the activations) until a sample is there. The spin leaves the activations alone:
//! while one is pending, iceoryx2's notifier sees the listener as notified already and skips
//! its socket write (`iceoryx2-cal` `event/common.rs`, `Notifier::notify`), so when each side
//! answers within the other's spin, neither makes a system call. Both sides `open_or_create`
//! everything, so either may start first; bytes published while the other side
//! has no subscriber yet are dropped (no history). Each subscriber buffers [`BUFFER_SAMPLES`]
//! samples and the services use SAFE OVERFLOW: when a reader falls that far behind, the OLDEST
//! sample is overwritten (silently lost) and the publisher never blocks; the MAVLink parser
//! downstream resynchronises on the next whole frame. `recv` copies the received sample out into
//! the caller's buffer and releases it at once. A peer that died (`kill -9`) leaves its node and
//! ports registered; iceoryx2 removes such dead nodes whenever a node is created (its default
//! `cleanup_dead_nodes_on_creation`), so a restarted peer under the same NAME cleans up after
//! its predecessor and the survivor's ports connect to the new ones on their next
//! send/receive/notify. The node is created with signal handling disabled, so the transport
//! installs no SIGINT/SIGTERM handlers in the host program. Ports use `ipc_threadsafe` so that
//! the transport is `Send`. Heap: `recv` and `wait_readable` allocate nothing in steady state,
//! but every `send` makes exactly [`ALLOCS_PER_SEND`] small allocation, inside iceoryx2 0.10
//! itself: `Publisher::loan_slice_uninit` (like `loan_uninit`) boxes a per-sample shared state
//! (`ChunkMutSharedState::new` → `ArcThreadSafetyPolicy::new`, an `Arc` for `ipc_threadsafe`,
//! an `Rc` for `ipc`), and every pub/sub or request-response loan goes through it; no
//! publisher setting or other API of 0.10 avoids it (docs/benchmarks.md, "Allocations over
//! iceoryx2", gives the upstream lines, and why the blackboard pattern, which does not
//! allocate, cannot carry this link). The conformance suite holds this transport to that
//! budget; UDP and serial allocate nothing.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::spin::Spin;
use super::{Role, Transport, TransportError, MAX_CHUNK};

/// How many samples each subscriber buffers before the oldest is overwritten.
pub const BUFFER_SAMPLES: usize = 256;
/// Heap allocations one `send` (of at most MAX_CHUNK bytes) makes in steady state: the
/// per-sample shared state iceoryx2 0.10 allocates in every loan (see the module docs). Nothing else on the send, receive or wait paths allocates.
pub const ALLOCS_PER_SEND: usize = 1;
/// Publishers and subscribers a service admits: one per side plus room for a restarted peer
/// whose dead predecessor has not been cleaned up yet.
const MAX_PORTS: usize = 4;

type Svc = ipc_threadsafe::Service;
type ChunkService = publish_subscribe::PortFactory<Svc, [u8], ()>;
type EventService = event::PortFactory<Svc>;

fn ipc_err(what: &str, e: impl core::fmt::Debug) -> TransportError {
    TransportError::Ipc(format!("{what}: {e:?}"))
}

/// An iceoryx2 link to the peer under one NAME. See the module docs.
pub struct ShmTransport {
    // Field order is drop order: ports first, then the services, then the node.
    publisher: Publisher<Svc, [u8], ()>,
    subscriber: Subscriber<Svc, [u8], ()>,
    notifier: Notifier<Svc>,
    listener: Listener<Svc>,
    _services: (ChunkService, ChunkService, EventService, EventService),
    _node: Node<Svc>,
    spin: Spin,
    description: String,
}

impl core::fmt::Debug for ShmTransport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ShmTransport")
            .field("description", &self.description)
            .finish_non_exhaustive()
    }
}

/// The service names for `name`: (simulator → firmware, firmware → simulator).
pub fn service_names(name: &str) -> (String, String) {
    (
        format!("cbfly/{name}/to_fw"),
        format!("cbfly/{name}/to_sim"),
    )
}

fn pubsub(node: &Node<Svc>, name: &str) -> Result<ChunkService, TransportError> {
    let service_name =
        ServiceName::new(name).map_err(|e| ipc_err(&format!("service name '{name}'"), e))?;
    node.service_builder(&service_name)
        .publish_subscribe::<[u8]>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(BUFFER_SAMPLES)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .max_publishers(MAX_PORTS)
        .max_subscribers(MAX_PORTS)
        .open_or_create()
        .map_err(|e| {
            ipc_err(
                &format!("open or create publish-subscribe service '{name}'"),
                e,
            )
        })
}

fn event_service(node: &Node<Svc>, name: &str) -> Result<EventService, TransportError> {
    let service_name =
        ServiceName::new(name).map_err(|e| ipc_err(&format!("service name '{name}'"), e))?;
    node.service_builder(&service_name)
        .event()
        .max_notifiers(MAX_PORTS)
        .max_listeners(MAX_PORTS)
        .open_or_create()
        .map_err(|e| ipc_err(&format!("open or create event service '{name}'"), e))
}

impl ShmTransport {
    /// Joins (creating if needed) the services under `name` as `role`.
    pub fn open(name: &str, role: Role) -> Result<Self, TransportError> {
        let (to_fw, to_sim) = service_names(name);
        let (out_name, in_name, who) = match role {
            Role::Simulator => (to_fw, to_sim, "sim"),
            Role::Firmware => (to_sim, to_fw, "fw"),
        };
        let node_name = format!("cbfly-{who}-{name}");
        let node_name = NodeName::new(&node_name)
            .map_err(|e| ipc_err(&format!("node name '{node_name}'"), e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| ipc_err("create node", e))?;

        let out_ps = pubsub(&node, &out_name)?;
        let in_ps = pubsub(&node, &in_name)?;
        let out_ev = event_service(&node, &out_name)?;
        let in_ev = event_service(&node, &in_name)?;

        let publisher = out_ps
            .publisher_builder()
            .initial_max_slice_len(MAX_CHUNK)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| ipc_err(&format!("create publisher on '{out_name}'"), e))?;
        let subscriber = in_ps
            .subscriber_builder()
            .buffer_size(BUFFER_SAMPLES)
            .create()
            .map_err(|e| ipc_err(&format!("create subscriber on '{in_name}'"), e))?;
        let notifier = out_ev
            .notifier_builder()
            .create()
            .map_err(|e| ipc_err(&format!("create notifier on '{out_name}'"), e))?;
        let listener = in_ev
            .listener_builder()
            .create()
            .map_err(|e| ipc_err(&format!("create listener on '{in_name}'"), e))?;

        Ok(ShmTransport {
            publisher,
            subscriber,
            notifier,
            listener,
            _services: (out_ps, in_ps, out_ev, in_ev),
            _node: node,
            spin: Spin::new(),
            description: format!("iceoryx2 {name} ({who}: sends {out_name}, receives {in_name})"),
        })
    }

    fn has_samples(&self) -> Result<bool, TransportError> {
        self.subscriber
            .has_samples()
            .map_err(|e| ipc_err("check for samples", e))
    }

    fn publish(&mut self, chunk: &[u8]) -> Result<(), TransportError> {
        let sample = self
            .publisher
            .loan_slice_uninit(chunk.len())
            .map_err(|e| ipc_err("loan a sample", e))?;
        // Ok(0 subscribers) is fine: nobody is listening yet, the bytes are dropped.
        sample
            .write_from_slice(chunk)
            .send()
            .map_err(|e| ipc_err("send a sample", e))?;
        Ok(())
    }
}

impl Transport for ShmTransport {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        if bytes.is_empty() {
            return Ok(());
        }
        for chunk in bytes.chunks(MAX_CHUNK) {
            self.publish(chunk)?;
        }
        self.notifier
            .notify()
            .map_err(|e| ipc_err("notify the peer", e))?;
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        loop {
            let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| ipc_err("receive a sample", e))?
            else {
                return Ok(0);
            };
            let payload = sample.payload();
            let n = payload.len().min(buf.len());
            if n == 0 {
                continue;
            }
            buf[..n].copy_from_slice(&payload[..n]);
            return Ok(n);
        }
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        // Spin first, WITHOUT collecting the event service's activations: while an activation
        // is pending, iceoryx2's notifier sees the listener as already notified and skips its
        // socket write, so a peer that answers within the spin costs neither side a syscall.
        let start = Instant::now();
        let Self {
            spin, subscriber, ..
        } = self;
        let has_samples = || {
            subscriber
                .has_samples()
                .map_err(|e| ipc_err("check for samples", e))
        };
        if spin.until(start, timeout, has_samples)? {
            return Ok(true);
        }
        loop {
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return self.has_samples();
            }
            // Collects the activations and returns at once if one was pending (most likely
            // left over from samples already read, in which case the next turn blocks);
            // otherwise sleeps on the event until the peer notifies or `left` passes.
            match self.listener.timed_wait(|_| {}, left) {
                // A signal cut the wait short (a socket timeout is never restarted): look again.
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(ipc_err("wait for an event", e)),
            }
            if self.has_samples()? {
                return Ok(true);
            }
        }
    }

    fn describe(&self) -> &str {
        &self.description
    }
}
