//! A fault-injecting stage for the state messages the simulator sends (`cbfly-sim sitl
//! --state-fault KIND:EVERY[:PERIODS]`, docs/reliability.md §4): what a lossy or reordering
//! link between a simulator and its firmware would deliver, made reproducible. Every `EVERY`-th
//! control period (k ≡ 0 mod EVERY, k ≥ EVERY) is touched:
//!
//! - **duplicate**: the period's ODOMETRY and HIL_SENSOR are sent a second time right after
//!   the sensor set (the same `time_usec`);
//! - **reorder**: the previous period's ODOMETRY and HIL_SENSOR follow this period's, as if
//!   they had been overtaken;
//! - **delay**: this period's ODOMETRY and the next `PERIODS − 1` ones are held back (the
//!   firmware ticks on its last state, up to `PERIODS` periods old) and then delivered, late,
//!   after the first ODOMETRY that is sent again.
//!
//! HIL_SENSOR itself is never held back: in lockstep the simulator waits for the answer to
//! the period's HIL_SENSOR, so withholding it would stop the loop, not delay a state. The
//! stage only chooses what goes out and in which order; the messages are the ones
//! [`super::sensors`] built for each period.

use std::collections::VecDeque;
use std::str::FromStr;

use cbfly_link::messages::{HilSensor, Odometry};

/// Which fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateFaultKind {
    /// The period's ODOMETRY and HIL_SENSOR twice.
    Duplicate,
    /// The previous period's ODOMETRY and HIL_SENSOR after this period's.
    Reorder,
    /// ODOMETRY held back for some periods, then delivered late.
    Delay,
}

/// A fault and how often it strikes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateFault {
    /// Which fault.
    pub kind: StateFaultKind,
    /// Every how many control periods (≥ 2).
    pub every: u64,
    /// For delay: for how many periods ODOMETRY is held back (1..EVERY).
    pub periods: u64,
}

impl FromStr for StateFault {
    type Err = String;

    /// `duplicate:EVERY`, `reorder:EVERY` or `delay:EVERY[:PERIODS]` (PERIODS default 10).
    fn from_str(s: &str) -> Result<Self, String> {
        let mut it = s.split(':');
        let kind = match it.next() {
            Some("duplicate") => StateFaultKind::Duplicate,
            Some("reorder") => StateFaultKind::Reorder,
            Some("delay") => StateFaultKind::Delay,
            other => {
                return Err(format!(
                    "{}: the fault is duplicate, reorder or delay",
                    other.unwrap_or("")
                ))
            }
        };
        let every: u64 = it
            .next()
            .ok_or("EVERY missing (KIND:EVERY[:PERIODS])")?
            .parse()
            .map_err(|_| "EVERY: not a whole number of periods")?;
        if every < 2 {
            return Err(format!("EVERY {every}: at least 2 periods"));
        }
        let periods = match (kind, it.next()) {
            (StateFaultKind::Delay, Some(p)) => p
                .parse()
                .map_err(|_| "PERIODS: not a whole number of periods")?,
            (StateFaultKind::Delay, None) => 10.min(every - 1),
            (_, Some(_)) => return Err("PERIODS is for delay only".into()),
            (_, None) => 1,
        };
        if kind == StateFaultKind::Delay && !(1..every).contains(&periods) {
            return Err(format!(
                "PERIODS {periods}: from 1 to EVERY − 1 = {}",
                every - 1
            ));
        }
        if it.next().is_some() {
            return Err("too many fields (KIND:EVERY[:PERIODS])".into());
        }
        Ok(Self {
            kind,
            every,
            periods,
        })
    }
}

/// One message the stage lets out, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// An ODOMETRY.
    Odometry(Odometry),
    /// A HIL_SENSOR.
    Sensor(HilSensor),
}

/// The stage (module header), with what it holds between periods.
#[derive(Debug, Clone)]
pub struct FaultStage {
    fault: StateFault,
    previous: Option<(Odometry, HilSensor)>,
    held: VecDeque<Odometry>,
    holding_until: Option<u64>,
    /// Periods the fault touched.
    pub injected: u64,
}

impl FaultStage {
    /// A stage injecting `fault`.
    pub fn new(fault: StateFault) -> Self {
        Self {
            fault,
            previous: None,
            held: VecDeque::new(),
            holding_until: None,
            injected: 0,
        }
    }

    /// Period `k`'s ODOMETRY as it goes out: `out` gets it now, later or not at all.
    pub fn odometry(&mut self, k: u64, odo: Odometry, out: &mut Vec<Out>) {
        let f = self.fault;
        if f.kind == StateFaultKind::Delay {
            if self.holding_until.is_none() && self.strikes(k) {
                self.holding_until = Some(k + f.periods);
                self.injected += 1;
            }
            if let Some(until) = self.holding_until {
                if k < until {
                    self.held.push_back(odo);
                    return;
                }
                // The first state sent again, then the late ones behind it.
                self.holding_until = None;
                out.push(Out::Odometry(odo));
                out.extend(self.held.drain(..).map(Out::Odometry));
                return;
            }
        }
        out.push(Out::Odometry(odo));
    }

    /// What follows period `k`'s HIL_SENSOR (sent before this, last of the sensor set), given
    /// the period's ODOMETRY and HIL_SENSOR.
    pub fn after_sensor(&mut self, k: u64, odo: &Odometry, sensor: &HilSensor, out: &mut Vec<Out>) {
        match self.fault.kind {
            StateFaultKind::Duplicate if self.strikes(k) => {
                out.push(Out::Odometry(*odo));
                out.push(Out::Sensor(*sensor));
                self.injected += 1;
            }
            StateFaultKind::Reorder if self.strikes(k) => {
                if let Some((o, s)) = self.previous.take() {
                    out.push(Out::Odometry(o));
                    out.push(Out::Sensor(s));
                    self.injected += 1;
                }
            }
            _ => {}
        }
        if self.fault.kind == StateFaultKind::Reorder {
            self.previous = Some((*odo, *sensor));
        }
    }

    fn strikes(&self, k: u64) -> bool {
        k >= self.fault.every && k.is_multiple_of(self.fault.every)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odo(k: u64) -> Odometry {
        Odometry {
            time_usec: k,
            ..Default::default()
        }
    }

    fn sensor(k: u64) -> HilSensor {
        HilSensor {
            time_usec: k,
            ..Default::default()
        }
    }

    /// The `time_usec`s a stage lets out over periods 0..n, tagged o (ODOMETRY) or s
    /// (HIL_SENSOR), HIL_SENSOR of each period in its place.
    fn run(fault: &str, n: u64) -> (Vec<String>, u64) {
        let mut st = FaultStage::new(fault.parse().unwrap());
        let mut v = Vec::new();
        for k in 0..n {
            let mut out = Vec::new();
            st.odometry(k, odo(k), &mut out);
            out.push(Out::Sensor(sensor(k)));
            st.after_sensor(k, &odo(k), &sensor(k), &mut out);
            v.extend(out.iter().map(|o| match o {
                Out::Odometry(o) => format!("o{}", o.time_usec),
                Out::Sensor(s) => format!("s{}", s.time_usec),
            }));
        }
        (v, st.injected)
    }

    #[test]
    fn duplicate_sends_the_state_and_the_tick_twice() {
        let (v, n) = run("duplicate:3", 7);
        assert_eq!(
            v.join(" "),
            "o0 s0 o1 s1 o2 s2 o3 s3 o3 s3 o4 s4 o5 s5 o6 s6 o6 s6"
        );
        assert_eq!(n, 2);
    }

    #[test]
    fn reorder_sends_the_previous_period_after_this_one() {
        let (v, n) = run("reorder:3", 5);
        assert_eq!(v.join(" "), "o0 s0 o1 s1 o2 s2 o3 s3 o2 s2 o4 s4");
        assert_eq!(n, 1);
    }

    #[test]
    fn delay_holds_the_states_back_and_delivers_them_late() {
        let (v, n) = run("delay:4:2", 8);
        assert_eq!(
            v.join(" "),
            "o0 s0 o1 s1 o2 s2 o3 s3 s4 s5 o6 o4 o5 s6 o7 s7"
        );
        assert_eq!(n, 1);
    }

    #[test]
    fn bad_specs_are_refused_with_the_field() {
        for (s, field) in [
            ("drop:5", "duplicate, reorder or delay"),
            ("duplicate", "EVERY missing"),
            ("reorder:1", "at least 2"),
            ("reorder:x", "EVERY"),
            ("duplicate:5:2", "delay only"),
            ("delay:5:5", "PERIODS 5"),
            ("delay:5:0", "PERIODS 0"),
            ("delay:5:2:1", "too many"),
        ] {
            let e = s.parse::<StateFault>().unwrap_err();
            assert!(e.contains(field), "{s}: {e}");
        }
        assert_eq!(
            "delay:50".parse::<StateFault>().unwrap().periods,
            10,
            "default PERIODS"
        );
    }
}
