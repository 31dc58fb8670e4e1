//! # cbfly-core
//!
//! The control core of cbfly: pure math, no I/O, no clock, no heap (`#![no_std]`, no `alloc`).
//! It builds for `thumbv7em-none-eabihf` (Cortex-M4F) and for the host, and every law is generic
//! over the scalar ([`real::Real`]: `f32` on the MCU, `f64` in reference checks).
//!
//! - [`barrier`]: the closed-form control-barrier-function safety filter of order r — the
//!   paper's (9) for r = 2 and its higher-order form (19)/(20) — over a fixed-capacity obstacle
//!   table, with parameter validation (Theorem 1, Remark 4, spacing (16)).
//! - [`tracking`]: the second- and fourth-order tracking laws and the yaw law.
//! - [`reference`]: references with exact derivatives up to snap, and the setpoint prefilter.
//! - [`vehicle`]: the rigid-body state and quadrotor parameters.
//! - [`control`]: the airframe controllers (point mass, unicycle, hierarchical and DFL
//!   quadrotor) and the X-quad mixer.
//!
//! Equation numbers refer to "Safe trajectory tracking using closed-form controllers based on
//! control barrier functions"; `docs/math.md` in the repository maps each one to its code.
#![no_std]
#![forbid(unsafe_code)]

pub mod barrier;
pub mod control;
pub mod error;
mod flags;
pub mod probe;
pub mod real;
pub mod reference;
pub mod tracking;
pub mod vehicle;

pub use nalgebra::Vector3;
pub use real::Real;
