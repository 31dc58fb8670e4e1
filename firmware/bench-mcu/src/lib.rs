//! # cbfly-bench-mcu
//!
//! The firmware's lockstep cycle as a bare-metal program for the Cortex-M4F
//! (`thumbv7em-none-eabihf`), to measure what it costs on a microcontroller
//! (docs/benchmarks.md, "Footprint on thumbv7em-none-eabihf"):
//!
//! - [`firmware`]: the firmware side of one cycle, what the host executive does with one
//!   datagram from the simulator: decode every MAVLink frame, hand it to the
//!   [`cbfly_runtime::autopilot::Autopilot`], run the tick when the HIL_SENSOR arrives
//!   (commander, reference and governor, barrier filter, DFL, mixer), encode the diagnostics
//!   and HIL_ACTUATOR_CONTROLS, then the housekeeping (heartbeat, protocol poll, events).
//! - [`scenario`]: the simulator side: the frames of the set-up (a state, ARM, AUTO.MISSION)
//!   and of each tick (1, 8 or 32 obstacle reports, ODOMETRY, HIL_SENSOR) for the DFL
//!   quadrotor flying its default helix towards obstacles, so the filter acts.
//!
//! Two images use them (cortex-m-rt; on the host both are empty programs):
//!
//! - `cbfly-footprint`: only [`firmware::Firmware`], fed from a receive buffer the optimiser
//!   cannot see through; its ELF sections are the flash and static-RAM figures.
//! - `cbfly-stack`: runs the [`scenario`] under QEMU (`mps2-an386`) once per obstacle count,
//!   paints the stack before each cycle and finds the deepest word the cycle overwrote;
//!   counts instructions with SysTick under `-icount shift=0`; prints `key=value` lines over
//!   semihosting and exits.
//!
//! Build with `cargo build --release --target thumbv7em-none-eabihf -p cbfly-bench-mcu`.
#![cfg_attr(not(test), no_std)]

pub mod firmware;
pub mod scenario;
