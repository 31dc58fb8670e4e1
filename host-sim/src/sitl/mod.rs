//! Software in the loop: the simulator's side of the MAVLink link to a real firmware.
//!
//! - [`bridge`]: `cbfly-sim run` over SITL, a scenario from its initial state to its end;
//! - [`live`]: `cbfly-sim sitl`, landed at home and flown by a ground station until stopped;
//! - [`step`]: the stepping core both share (sensors, the firmware's answer, the record, the
//!   plant step), with the sensor messages of [`sensors`] and the plant of [`plant`];
//! - [`setup`]: the handshake, the parameters ([`params`]), the fence, arming;
//! - [`faults`]: duplicated, reordered and delayed state messages, on purpose;
//! - [`process`]: where the firmware runs, starting and stopping it; [`link`]: the MAVLink
//!   link and flight.tlog; [`memory`]: the in-process link; [`inline`]: the firmware run by
//!   the simulator's own thread; [`history`]: the bounded
//!   trajectory of a live flight;
//! - [`qemu`]: the firmware on QEMU's Cortex-M4F board; [`client_bridge`]: PX4's UDP client
//!   ports bridged to its client UARTs.

pub mod bridge;
pub mod client_bridge;
pub mod faults;
pub mod history;
pub mod inline;
pub mod link;
pub mod live;
pub mod memory;
pub mod params;
pub mod plant;
pub mod process;
pub mod qemu;
pub mod sensors;
pub mod setup;
pub mod step;
