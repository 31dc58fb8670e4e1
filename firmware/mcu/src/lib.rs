//! # cbfly-mcu
//!
//! The cbfly firmware on a microcontroller (docs/architecture.md, "The firmware on a
//! microcontroller"; docs/benchmarks.md for what it costs there). The same autopilot, control
//! core and MAVLink link layer as `cbfly-fw`, driven by a fixed-size main loop over a small
//! board seam instead of the host executive's sockets and clocks:
//!
//! - [`board`]: the seam — [`board::Uart`], [`board::Clock`], [`board::TickSource`];
//! - [`firmware`]: the loop ([`firmware::Mcu`]), written against the seam only, lockstep
//!   (a tick per simulator HIL_SENSOR) or real time (a tick per period of the tick source);
//! - [`ring`]: the interrupt-safe byte rings a UART driver keeps its bytes in;
//! - `boards/mps2_an386.rs` (bare metal only): QEMU's Cortex-M4F board — its CMSDK UART0,
//!   interrupt-driven, and SysTick. Porting to another board is writing one such file.
//!
//! The image `cbfly-mcu` (src/bin) runs it on QEMU's `mps2-an386` with the simulator link on
//! UART0; `cbfly-sim run SCENARIO --firmware qemu` starts QEMU and flies over that UART.
//! Build with `cargo build --release --target thumbv7em-none-eabihf -p cbfly-mcu`.
#![cfg_attr(not(test), no_std)]

pub mod board;
pub mod firmware;
#[cfg(target_os = "none")]
#[path = "boards/mps2_an386.rs"]
pub mod mps2_an386;
pub mod ring;
