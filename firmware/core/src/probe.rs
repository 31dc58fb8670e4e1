//! Stage marks for timing one control step from outside (docs/benchmarks.md, "One firmware
//! tick, by stage"). The core has no clock: a caller that wants the cost of each stage passes
//! a [`StageProbe`] that reads its own clock in [`StageProbe::enter`]; everyone else passes
//! [`NoProbe`], whose empty, inlined mark compiles to nothing, so the controllers' ordinary
//! entry points are unchanged in code and cost.

/// The stages of one firmware tick, in the order a tick runs them (docs/architecture.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Stage {
    /// Frames parsed and handled (simulator state, obstacle reports, the tick's HIL_SENSOR).
    Decode,
    /// Arming, modes and failsafes.
    Commander,
    /// The active reference sampled with its derivatives (trajectory and governor, or the
    /// offboard guidance and prefilter).
    Reference,
    /// The airframe's law outside the filter: the state map (e.g. DFL's flat state), the
    /// nominal tracking command, the linearizing or attitude law.
    Law,
    /// The barrier filter over the obstacle table.
    Filter,
    /// The mixer: thrust and torques to motor commands.
    Mixer,
    /// The land detector, flight events and the tick's diagnostics.
    Monitor,
    /// The tick's outgoing frames encoded (actuator controls, diagnostics).
    Encode,
}

impl Stage {
    /// Every stage, in tick order.
    pub const ALL: [Stage; 8] = [
        Stage::Decode,
        Stage::Commander,
        Stage::Reference,
        Stage::Law,
        Stage::Filter,
        Stage::Mixer,
        Stage::Monitor,
        Stage::Encode,
    ];

    /// A short lowercase name (`bench.json`, tables).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Decode => "decode",
            Stage::Commander => "commander",
            Stage::Reference => "reference",
            Stage::Law => "law",
            Stage::Filter => "filter",
            Stage::Mixer => "mixer",
            Stage::Monitor => "monitor",
            Stage::Encode => "encode",
        }
    }
}

/// Receives a mark when a stage begins; the time until the next mark belongs to that stage.
pub trait StageProbe {
    /// `stage` begins now.
    fn enter(&mut self, stage: Stage);
}

/// The probe that does nothing (the controllers' ordinary entry points use it).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProbe;

impl StageProbe for NoProbe {
    #[inline(always)]
    fn enter(&mut self, _stage: Stage) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_are_listed_once_in_tick_order() {
        let mut sorted = Stage::ALL;
        sorted.sort();
        assert_eq!(sorted, Stage::ALL);
        for (i, a) in Stage::ALL.iter().enumerate() {
            for b in &Stage::ALL[i + 1..] {
                assert_ne!(a.name(), b.name());
            }
        }
    }
}
