//! The firmware inline: its executive, the same one `cbfly-fw` and `--transport inproc` run,
//! driven from the simulator's own thread. Each [`Transport::send`] of the simulator is one
//! datagram to the firmware, which runs its lockstep cycle on it at once (decode, tick on
//! HIL_SENSOR, reply); the replies wait in a queue for the simulator's next
//! [`Transport::recv`]. The same MAVLink bytes cross as over any other link, so a lockstep run
//! flies exactly as it does over iceoryx2, UDP or the in-process thread, but one flight takes
//! one CPU and no thread switch: what a campaign running one flight per core needs.
//!
//! The firmware boots with the scenario's parameters already set
//! ([`InlineFirmware::booted_with`]), as a vehicle boots with its stored parameters (and as
//! `cbfly-fw --param` does): the configuration is then certified once, at boot, rather than
//! once for each PARAM_SET of the set-up (which still runs, and finds every value already
//! held). The parameters it ends up with, and so the flight, are the same.
//!
//! A wait for bytes when none are queued runs one firmware cycle without input (its
//! housekeeping: the HEARTBEAT the handshake waits for, events) and, if that gave nothing,
//! sleeps a millisecond before saying so, so that a wait with a timeout does not spin.

use std::collections::VecDeque;
use std::time::Duration;

use cbfly_link::transport::{Transport, TransportError, MAX_CHUNK};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::executive::{Executive, Timing};
use cbfly_runtime::params::DEFS;

use super::process::{Connection, Running};

/// The firmware's end: the datagram it has not read yet and the replies it wrote.
#[derive(Default)]
struct FirmwareEnd {
    inbox: VecDeque<u8>,
    outbox: VecDeque<u8>,
}

impl Transport for FirmwareEnd {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        self.outbox.extend(bytes);
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        let n = self.inbox.len().min(buf.len());
        for (slot, byte) in buf.iter_mut().zip(self.inbox.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }

    fn wait_readable(&mut self, _timeout: Duration) -> Result<bool, TransportError> {
        Ok(!self.inbox.is_empty())
    }

    fn describe(&self) -> &str {
        "inline (firmware end)"
    }
}

/// The simulator's end of a link whose other end is the firmware itself (the module header).
pub struct InlineFirmware {
    executive: Executive,
    end: FirmwareEnd,
}

impl InlineFirmware {
    /// A freshly booted firmware in lockstep, with its default parameters.
    pub fn new() -> Self {
        Self::with_autopilot(Autopilot::new())
    }

    /// A firmware booted with `params` (name, value) set, checked as a whole as at start-up;
    /// `Err` names the parameter refused and why.
    pub fn booted_with(params: &[(&str, f32)]) -> Result<Self, String> {
        let mut set = Vec::with_capacity(params.len());
        for &(name, value) in params {
            let index = DEFS
                .iter()
                .position(|d| d.name == name)
                .ok_or_else(|| format!("the firmware has no parameter {name}"))?;
            set.push((index, value));
        }
        let mut autopilot = Autopilot::new();
        autopilot
            .set_params_at_startup(&set)
            .map_err(|(i, e)| format!("the firmware refused {} at boot: {e}", DEFS[i].name))?;
        Ok(Self::with_autopilot(autopilot))
    }

    fn with_autopilot(autopilot: Autopilot) -> Self {
        Self {
            // Datagram semantics: each send is one datagram, decoded whole at once.
            executive: Executive::new(autopilot, Timing::Lockstep, true),
            end: FirmwareEnd {
                inbox: VecDeque::with_capacity(MAX_CHUNK),
                outbox: VecDeque::with_capacity(1 << 16),
            },
        }
    }

    /// One firmware cycle on what it has been sent (nothing: its housekeeping alone).
    fn cycle(&mut self) -> Result<(), TransportError> {
        self.executive
            .lockstep_once(&mut self.end, Duration::ZERO)
            .map(|_| ())
    }

    /// The firmware's own counters.
    pub fn executive(&self) -> &Executive {
        &self.executive
    }
}

impl Default for InlineFirmware {
    fn default() -> Self {
        Self::new()
    }
}

impl Transport for InlineFirmware {
    fn send(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        for chunk in bytes.chunks(MAX_CHUNK) {
            self.end.inbox.extend(chunk);
            self.cycle()?;
        }
        Ok(())
    }

    fn recv(&mut self, buf: &mut [u8]) -> Result<usize, TransportError> {
        let out = &mut self.end.outbox;
        let n = out.len().min(buf.len());
        for (slot, byte) in buf.iter_mut().zip(out.drain(..n)) {
            *slot = byte;
        }
        Ok(n)
    }

    fn wait_readable(&mut self, timeout: Duration) -> Result<bool, TransportError> {
        if !self.end.outbox.is_empty() {
            return Ok(true);
        }
        self.cycle()?;
        if self.end.outbox.is_empty() && !timeout.is_zero() {
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
            self.cycle()?;
        }
        Ok(!self.end.outbox.is_empty())
    }

    fn describe(&self) -> &str {
        "inline (simulator end)"
    }
}

/// A connection to an inline firmware booted with `params` ([`InlineFirmware::booted_with`]).
pub fn connection(params: &[(&str, f32)]) -> Result<Connection, String> {
    Ok(Connection {
        transport: Box::new(InlineFirmware::booted_with(params)?),
        datagram: true,
        running: Running::External,
        firmware_link: "inline".into(),
        client_bridges: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_waiting_simulator_hears_the_firmware_heartbeat() {
        let mut fw = InlineFirmware::new();
        // The housekeeping cycle a wait runs sends the first HEARTBEAT (message id 0).
        assert!(fw.wait_readable(Duration::from_millis(5)).unwrap());
        let mut buf = [0u8; MAX_CHUNK];
        let n = fw.recv(&mut buf).unwrap();
        assert!(n > 0);
        let mut ids = Vec::new();
        cbfly_link::FrameParser::new().push(&buf[..n], |f| ids.push(f.message_id));
        assert!(ids.contains(&0), "frames {ids:?}");
    }
}
