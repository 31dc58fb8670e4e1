//! The parameter protocol (PARAM_SET, PARAM_REQUEST_READ, PARAM_REQUEST_LIST) over the table
//! of [`crate::params`], on any link, armed or not (docs/interop.md §6).
//!
//! A PARAM_SET is validated against the whole configuration it would produce, not only its
//! own range: the clearances (0 < δ < δ₁, fence margins m < m₁, so no obstacle can drop out
//! of the table), and then the flight controller is built and certified as arming would
//! build it (Theorem 1's bound, gains, limits, the certified approach, docs/math.md §18), and
//! the obstacles now in the table must not get overlapping basins (the paper's spacing (16),
//! with the blend band) where they had none. A
//! refused set keeps the old value; the PARAM_VALUE echo then carries the old value, and a
//! STATUSTEXT says why. At start-up (`--param`) the same check runs once on the final set.

use core::fmt::Write;

use cbfly_link::consts::mav_severity as severity;
use cbfly_link::messages::{ParamRequestRead, ParamSet, ParamValue};
use cbfly_link::Frame;

use cbfly_link::MAX_FRAME_LEN;

use crate::autopilot::{link_index, Autopilot};
use crate::flight::ConfigError;
use crate::outbox::{Outbox, OUTBOX_BYTES};
use crate::params::{self, Params, SetError};
use crate::streams::LinkKind;

/// The part of a link's outbox a parameter list may fill \[bytes\]: the rest stays free for
/// the tick's traffic and the other replies. A list that does not fit (about 3.2 KB
/// unsigned, 4.3 KB signed) goes out over several passes of the loop, as room frees up, the
/// way PX4 paces its list to the link.
pub const PARAM_LIST_SHARE_BYTES: usize = OUTBOX_BYTES / 2;

/// Why a parameter set was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamRefusal {
    /// The value itself (unknown name, not finite, out of range, not an integer).
    Value(SetError),
    /// The configuration it would produce.
    Configuration(ConfigError),
}

impl core::fmt::Display for ParamRefusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Value(e) => f.write_str(e.reason()),
            Self::Configuration(e) => write!(f, "{e}"),
        }
    }
}

impl Autopilot {
    /// Sets the parameter at `index` if the configuration it produces is valid; otherwise the
    /// old value stays and the reason is returned.
    pub fn set_param(&mut self, index: usize, value: f32) -> Result<(), ParamRefusal> {
        let before = self
            .params
            .at(index)
            .ok_or(ParamRefusal::Value(SetError::Unknown))?;
        let band = |ap: &Self| ap.params.get(crate::params::Id::CBF_BAND);
        let (overlaps_before, _) = self.obstacles.spacing_violations(band(self));
        self.params.set(index, value).map_err(ParamRefusal::Value)?;
        self.apply_clearance();
        let check = if before != value && params::affects_flight(index) {
            self.check_configuration()
        } else {
            self.check_clearances()
        };
        // The basin spacing of the obstacles in the table (the paper's (16), with the blend
        // band): a set may not make basins overlap that were apart.
        let check = check.and_then(|()| match self.obstacles.spacing_violations(band(self)) {
            (n, Some(_)) if n > overlaps_before => Err(ConfigError::reason(
                params::DEFS[index].name,
                "basins overlap",
            )),
            _ => Ok(()),
        });
        check.map_err(|e| {
            let _ = self.params.set(index, before);
            self.apply_clearance();
            ParamRefusal::Configuration(e)
        })
    }

    /// Sets parameters at start-up, all at once: each value must be valid, and the whole
    /// configuration is checked once at the end (so the order does not matter). On an
    /// error nothing is changed.
    pub fn set_params_at_startup(
        &mut self,
        set: &[(usize, f32)],
    ) -> Result<(), (usize, ParamRefusal)> {
        let saved = self.params.clone();
        for &(i, v) in set {
            if let Err(e) = self.params.set(i, v) {
                self.params = saved;
                return Err((i, ParamRefusal::Value(e)));
            }
        }
        self.apply_clearance();
        if let Err(e) = self.check_configuration() {
            self.params = saved;
            self.apply_clearance();
            let at = set
                .iter()
                .find(|(i, _)| params::DEFS[*i].name == e.param)
                .map_or(set.first().map_or(0, |s| s.0), |s| s.0);
            return Err((at, ParamRefusal::Configuration(e)));
        }
        Ok(())
    }

    pub(crate) fn param_value(&self, index: usize, out: &mut Outbox) {
        out.push(&ParamValue {
            param_value: self.params.at(index).unwrap_or(f32::NAN),
            param_count: params::COUNT as u16,
            param_index: index as u16,
            param_id: params::param_id(index),
            param_type: params::param_type(index),
        });
    }

    /// Starts the whole parameter list on `link` (from index 0, again if one was under way)
    /// and sends what fits now.
    pub(crate) fn start_param_list(&mut self, link: LinkKind, out: &mut Outbox) {
        self.param_list_next[link_index(link)] = Some(0);
        self.continue_param_list(link, out);
    }

    /// Sends the next parameters of the list under way on `link` while the outbox stays
    /// within [`PARAM_LIST_SHARE_BYTES`]; the rest follows on later calls, in index order.
    pub(crate) fn continue_param_list(&mut self, link: LinkKind, out: &mut Outbox) {
        let k = link_index(link);
        while let Some(i) = self.param_list_next[k] {
            if i >= params::COUNT {
                self.param_list_next[k] = None;
                break;
            }
            if out.len() + MAX_FRAME_LEN > PARAM_LIST_SHARE_BYTES {
                break;
            }
            self.param_value(i, out);
            self.param_list_next[k] = Some(i + 1);
        }
    }

    pub(crate) fn on_param_read(&mut self, m: &ParamRequestRead, out: &mut Outbox) {
        if !self.stats.addressed(m.target_system, m.target_component) {
            return;
        }
        let index = if m.param_index >= 0 {
            Some(m.param_index as usize).filter(|&i| i < params::COUNT)
        } else {
            Params::index_of(&m.param_id)
        };
        if let Some(i) = index {
            self.param_value(i, out);
        }
    }

    pub(crate) fn on_param_set(&mut self, frame: &Frame, out: &mut Outbox) {
        let Some(m) = frame.decode::<ParamSet>() else {
            return;
        };
        if !self.stats.addressed(m.target_system, m.target_component) {
            return;
        }
        let mut s: heapless::String<50> = heapless::String::new();
        let Some(index) = Params::index_of(&m.param_id) else {
            let end = m.param_id.iter().position(|&b| b == 0).unwrap_or(16);
            let name = core::str::from_utf8(&m.param_id[..end]).unwrap_or("?");
            let _ = write!(s, "PARAM_SET {name}: unknown parameter");
            self.event(severity::WARNING, &s);
            return;
        };
        match self.set_param(index, m.param_value) {
            Ok(()) => {}
            Err(ParamRefusal::Value(e)) => {
                let d = &params::DEFS[index];
                let _ = write!(s, "{}: {} [{}, {}]", d.name, e.reason(), d.min, d.max);
                self.event(severity::WARNING, &s);
            }
            Err(ParamRefusal::Configuration(e)) => {
                let _ = write!(s, "param refused: {e}");
                self.event(severity::WARNING, &s);
            }
        }
        // Echo the value now held, accepted or not (as PX4 does).
        self.param_value(index, out);
    }
}
