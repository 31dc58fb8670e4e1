//! A fixed single-producer, single-consumer byte ring: how a UART's interrupt handler and the
//! main loop share bytes without a lock and without a heap.
//!
//! One context only pushes (the receive interrupt, or the main loop queueing bytes to send)
//! and one only pops (the main loop, or the transmit interrupt). The indices count bytes ever
//! pushed and popped and wrap at `usize::MAX`; `N` is a power of two, so `index % N` stays
//! continuous across that wrap. The producer publishes a byte with a release store of the
//! head after writing it, and the consumer reads it after an acquire load of the head (and
//! the mirror for the tail), which is all a single-core Cortex-M and a host thread pair need.
//! A byte pushed into a full ring is dropped and counted: the caller's link statistics say so.

#![allow(unsafe_code)]

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicU32, AtomicUsize, Ordering};

/// The ring: `N` bytes, `N` a power of two.
pub struct ByteRing<const N: usize> {
    buf: UnsafeCell<[u8; N]>,
    /// Bytes ever pushed (written by the producer only).
    head: AtomicUsize,
    /// Bytes ever popped (written by the consumer only).
    tail: AtomicUsize,
    /// Bytes dropped because the ring was full.
    dropped: AtomicU32,
}

// SAFETY: the producer writes only the slot at `head`, which the consumer does not read until
// the release store of `head` publishes it; the consumer frees a slot only by the release
// store of `tail`, after reading it. With one producer and one consumer no slot is accessed by
// both at once.
unsafe impl<const N: usize> Sync for ByteRing<N> {}

impl<const N: usize> Default for ByteRing<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> ByteRing<N> {
    const POWER_OF_TWO: () = assert!(N.is_power_of_two(), "a ring's size is a power of two");

    /// An empty ring (const, for a `static`).
    pub const fn new() -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::POWER_OF_TWO;
        Self {
            buf: UnsafeCell::new([0; N]),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
            dropped: AtomicU32::new(0),
        }
    }

    /// Bytes waiting.
    pub fn len(&self) -> usize {
        self.head
            .load(Ordering::Acquire)
            .wrapping_sub(self.tail.load(Ordering::Acquire))
    }

    /// Nothing waiting.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Room left.
    pub fn free(&self) -> usize {
        N - self.len()
    }

    /// Bytes dropped so far because the ring was full.
    pub fn dropped(&self) -> u32 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Producer: appends `byte`, or drops and counts it when the ring is full.
    pub fn push(&self, byte: u8) -> bool {
        let head = self.head.load(Ordering::Relaxed);
        let tail = self.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) >= N {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: the slot at `head` is free (above) and only this producer writes it.
        unsafe { (*self.buf.get())[head % N] = byte };
        self.head.store(head.wrapping_add(1), Ordering::Release);
        true
    }

    /// Producer: appends as much of `bytes` as fits; returns how many. The rest are dropped
    /// and counted.
    pub fn push_slice(&self, bytes: &[u8]) -> usize {
        let room = self.free().min(bytes.len());
        for &b in &bytes[..room] {
            self.push(b);
        }
        let lost = bytes.len() - room;
        if lost > 0 {
            self.dropped
                .fetch_add(u32::try_from(lost).unwrap_or(u32::MAX), Ordering::Relaxed);
        }
        room
    }

    /// Consumer: the oldest byte, if any.
    pub fn pop(&self) -> Option<u8> {
        let tail = self.tail.load(Ordering::Relaxed);
        let head = self.head.load(Ordering::Acquire);
        if head == tail {
            return None;
        }
        // SAFETY: the slot at `tail` was published by the producer's release store of `head`
        // (acquired above), and the producer does not reuse it until `tail` moves past it.
        let byte = unsafe { (*self.buf.get())[tail % N] };
        self.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(byte)
    }

    /// Consumer: moves up to `out.len()` bytes into `out`; returns how many.
    pub fn pop_into(&self, out: &mut [u8]) -> usize {
        let mut n = 0;
        while n < out.len() {
            match self.pop() {
                Some(b) => {
                    out[n] = b;
                    n += 1;
                }
                None => break,
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytes_come_out_in_order_across_many_wraps_of_the_slots() {
        let ring = ByteRing::<8>::new();
        let mut next_in = 0u8;
        let mut next_out = 0u8;
        for round in 0..1000 {
            let k = 1 + round % 8;
            for _ in 0..k {
                assert!(ring.push(next_in));
                next_in = next_in.wrapping_add(1);
            }
            let mut out = [0u8; 8];
            let n = ring.pop_into(&mut out[..k]);
            assert_eq!(n, k);
            for &b in &out[..n] {
                assert_eq!(b, next_out);
                next_out = next_out.wrapping_add(1);
            }
        }
        assert!(ring.is_empty());
        assert_eq!(ring.dropped(), 0);
    }

    #[test]
    fn a_full_ring_drops_and_counts_what_does_not_fit() {
        let ring = ByteRing::<4>::new();
        assert_eq!(ring.push_slice(&[1, 2, 3, 4, 5, 6]), 4);
        assert_eq!(ring.dropped(), 2);
        assert!(!ring.push(7));
        assert_eq!(ring.dropped(), 3);
        // The first four are kept, in order.
        let mut out = [0u8; 8];
        assert_eq!(ring.pop_into(&mut out), 4);
        assert_eq!(&out[..4], &[1, 2, 3, 4]);
    }

    #[test]
    fn a_producer_thread_and_a_consumer_thread_agree_on_every_byte() {
        extern crate std;
        static RING: ByteRing<64> = ByteRing::new();
        const COUNT: u32 = 200_000;
        let producer = std::thread::spawn(|| {
            let mut i = 0u32;
            while i < COUNT {
                if RING.push((i % 251) as u8) {
                    i += 1;
                }
            }
        });
        let mut i = 0u32;
        while i < COUNT {
            if let Some(b) = RING.pop() {
                assert_eq!(u32::from(b), i % 251);
                i += 1;
            }
        }
        producer.join().unwrap();
        // Failed pushes are counted as drops and retried here; none was lost from the order.
        assert!(RING.is_empty());
    }
}
