//! Software in the loop: the simulator's side of the MAVLink link to a real firmware
//! ([`bridge`]), the sensor messages it sends ([`sensors`]), the plant it steps ([`plant`]),
//! the parameters it uploads ([`params`]) and the in-process link ([`memory`]).

pub mod bridge;
pub mod memory;
pub mod params;
pub mod plant;
pub mod sensors;
