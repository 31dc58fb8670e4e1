//! The board support seam: the three things the firmware needs from a microcontroller, as
//! small traits in the manner of embedded-hal (docs/architecture.md, "The firmware on a
//! microcontroller"). A board is one file that implements them (`boards/mps2_an386.rs` for
//! QEMU's Cortex-M4F board); [`crate::firmware::Mcu`] is written against the traits only, and
//! the host tests drive it through mocks.
//!
//! - [`Uart`]: the simulator link, a byte stream, never blocking: what arrived since the last
//!   call, and room to queue what to send (interrupt-driven rings on the MCU).
//! - [`Clock`]: monotonic microseconds since boot.
//! - [`TickSource`]: the periodic tick of real-time mode (SysTick on a Cortex-M), with the
//!   periods it missed. In lockstep the tick is the arrival of the simulator's HIL_SENSOR
//!   instead, and the tick source is not used.

/// A non-blocking byte link (a UART with receive and transmit buffers).
pub trait Uart {
    /// Moves the bytes received so far into `buf` (up to its length); returns how many, 0 when
    /// none arrived.
    fn read(&mut self, buf: &mut [u8]) -> usize;
    /// Queues as much of `bytes` for sending as there is room for; returns how many. The
    /// caller keeps the rest and offers it again.
    fn write(&mut self, bytes: &[u8]) -> usize;
    /// Bytes lost on receive since boot (the receive buffer was full, or the hardware
    /// overran).
    fn rx_dropped(&self) -> u32;
}

/// A monotonic clock.
pub trait Clock {
    /// Microseconds since boot; never goes back.
    fn now_us(&self) -> u64;
}

/// A periodic tick (real-time mode).
pub trait TickSource {
    /// Starts (or restarts) ticking at `rate_hz`.
    fn start(&mut self, rate_hz: u32);
    /// Once per elapsed period: `Some(missed)`, the number of periods that elapsed before this
    /// one was taken (0 when on time); `None` when no period elapsed since the last call.
    fn take_tick(&mut self) -> Option<u32>;
}
