//! # cbfly-sim
//!
//! The host side of cbfly: the plants the firmware flies (in `f64`), the scenarios, and the
//! closed loops that run them and write their outputs. The simulator uses the firmware's core
//! controllers as the firmware would (state in, command out); the plants are its own,
//! independent models of the physics.
//!
//! - [`plant`]: the plants (point mass, unicycle, 6-DoF quadrotor), each a pure step.
//! - [`scenario`]: TOML scenario files, validated with errors that name the field and line.
//! - [`closed_loop`]: the in-process loops (`--transport inproc`), one record per tick.
//! - [`summary`]: summary.json from the records.
//! - [`output`]: trajectory.csv and the picture; [`svg`] and [`png`] draw it.
//!
//! - [`sitl`]: software in the loop, the simulator's side of the link to a real firmware.
//! - [`cli`]: the `cbfly-sim` command line; the binary (`src/main.rs`) only calls it.

pub mod bench;
pub mod campaign;
pub mod cli;
pub mod closed_loop;
pub mod output;
pub mod plant;
pub mod png;
pub mod scenario;
pub mod sitl;
pub mod summary;
pub mod svg;
pub mod sweep;
pub mod tlog;
