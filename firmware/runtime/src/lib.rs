//! cbfly's firmware runtime: the autopilot around the control core — parameters, commander,
//! obstacle table, mission (fence) protocol, the flight controller and the tick — as pure
//! computation ([`autopilot`]), and (feature `std`) the executive that runs it against a
//! transport on the monotonic clock, in lockstep or in real time ([`executive`]).
#![cfg_attr(not(feature = "std"), no_std)]

pub mod autopilot;
#[cfg(feature = "std")]
pub mod cli;
pub mod client_signing;
pub mod commander;
pub mod commands;
pub mod events;
#[cfg(feature = "std")]
pub mod executive;
pub mod flight;
pub mod guidance;
pub mod mission;
pub mod obstacles;
pub mod offboard;
pub mod outbox;
pub mod param_protocol;
pub mod params;
pub mod sim_time;
pub mod streams;
pub mod telemetry;
