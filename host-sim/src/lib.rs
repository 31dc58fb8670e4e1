//! # cbfly-sim
//!
//! The host side of cbfly: the plants the firmware flies (in `f64`), and the closed loops that
//! run them. The simulator depends on the firmware's core only for the shared types it speaks
//! (chain states, references); it never uses the controllers' insides to move a plant.
//!
//! - [`plant`]: the plants, each a pure `step(state, input, dt)`.
//! - [`example1`]: the paper's Example 1 as a pure closed loop returning its samples.
//! - [`svg`]: a small SVG plotter for the pictures of a run.

pub mod example1;
pub mod plant;
pub mod svg;
