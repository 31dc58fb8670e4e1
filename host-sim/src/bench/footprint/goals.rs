//! The microcontroller goals (issue 14): flash ≤ 128 KiB, RAM (static RAM and the worst-case
//! stack) ≤ 32 KiB, a tick in flight with 8 obstacles under 10,000 instructions. For each,
//! the measured figure against its limit and the gap: how far over (or under) as a number
//! and as a factor of the limit, and the share that would have to go to meet it. Also the
//! loop rate a clock sustains when every instruction takes one cycle (an upper bound: QEMU
//! counts instructions, not cycles). Pure.

use std::fmt::Write as _;

use super::super::stats::fmt;

/// The flash goal \[bytes\]: 128 KiB.
pub const FLASH_GOAL_BYTES: f64 = 128.0 * 1024.0;
/// The RAM goal, static RAM and stack together \[bytes\]: 32 KiB.
pub const RAM_GOAL_BYTES: f64 = 32.0 * 1024.0;
/// The goal for a tick in flight with 8 obstacles \[instructions\].
pub const TICK_GOAL_INSTRUCTIONS: f64 = 10_000.0;

/// An upper limit a figure is held to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// What is measured, for the table.
    pub what: &'static str,
    /// The figure (bench.json's name).
    pub figure: &'static str,
    /// The limit, in the figure's unit.
    pub limit: f64,
    /// The limit in the issue's unit, when it is not the figure's.
    pub limit_text: Option<&'static str>,
    /// The figure's unit, after a number.
    pub unit: &'static str,
}

/// The goals, in the issue's order.
pub const GOALS: [Goal; 5] = [
    Goal {
        what: "flash of the firmware cycle",
        figure: "flash_bytes",
        limit: FLASH_GOAL_BYTES,
        limit_text: Some("128 KiB"),
        unit: "B",
    },
    Goal {
        what: "RAM: static RAM and the worst-case stack",
        figure: "ram_with_stack_bytes",
        limit: RAM_GOAL_BYTES,
        limit_text: Some("32 KiB"),
        unit: "B",
    },
    Goal {
        what: "a tick in flight with 8 obstacles, median",
        figure: "m4_tick_instructions_8",
        limit: TICK_GOAL_INSTRUCTIONS,
        limit_text: None,
        unit: "instructions",
    },
    Goal {
        what: "flash of the flying image (cbfly-mcu)",
        figure: "mcu_flash_bytes",
        limit: FLASH_GOAL_BYTES,
        limit_text: Some("128 KiB"),
        unit: "B",
    },
    Goal {
        what: "RAM of the flying image: static RAM and the worst-case stack",
        figure: "mcu_ram_with_stack_bytes",
        limit: RAM_GOAL_BYTES,
        limit_text: Some("32 KiB"),
        unit: "B",
    },
];

/// A measured figure against an upper limit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Gap {
    /// The figure.
    pub measured: f64,
    /// The limit.
    pub limit: f64,
}

impl Gap {
    /// `measured` against `limit`; `None` unless both are finite and the limit positive.
    pub fn new(measured: f64, limit: f64) -> Option<Self> {
        (measured.is_finite() && limit.is_finite() && limit > 0.0)
            .then_some(Self { measured, limit })
    }

    /// Within the limit.
    pub fn met(&self) -> bool {
        self.measured <= self.limit
    }

    /// How far over the limit, in the figure's unit (negative: under it).
    pub fn over(&self) -> f64 {
        self.measured - self.limit
    }

    /// The figure as a multiple of the limit.
    pub fn factor(&self) -> f64 {
        self.measured / self.limit
    }

    /// The share of the figure that would have to go to meet the limit (0 when met).
    pub fn cut_needed(&self) -> f64 {
        if self.met() {
            0.0
        } else {
            1.0 - self.limit / self.measured
        }
    }

    /// "87,536 B over (1.67× the goal; 40 % of it to cut)" or "5,472 B under (0.83× the
    /// goal)", with `unit` after the number.
    pub fn describe(&self, unit: &str) -> String {
        let n = fmt(Some(self.over().abs()), 0);
        if self.met() {
            format!("{n} {unit} under ({:.2}× the goal)", self.factor())
        } else {
            format!(
                "{n} {unit} over ({:.2}× the goal; {:.0} % of it to cut)",
                self.factor(),
                100.0 * self.cut_needed()
            )
        }
    }
}

/// The rate \[Hz\] at which a `clock_hz` core fits a cycle of `instructions` each period when
/// every instruction takes one cycle: an upper bound (a Cortex-M4 takes more than one for
/// loads, branches, divides; flash adds wait states). `None` for no instructions.
pub fn loop_rate_hz(clock_hz: f64, instructions: f64) -> Option<f64> {
    (instructions > 0.0 && clock_hz.is_finite()).then(|| clock_hz / instructions)
}

/// One goal with its figure of this run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalRow {
    /// The goal.
    pub goal: Goal,
    /// Its gap; `None` when the figure was not measured.
    pub gap: Option<Gap>,
}

/// Every goal against `figures` (name, value; `None`: not measured).
pub fn evaluate(figures: &[(String, Option<f64>)]) -> Vec<GoalRow> {
    GOALS
        .iter()
        .map(|g| GoalRow {
            goal: *g,
            gap: figures
                .iter()
                .find(|(n, _)| n == g.figure)
                .and_then(|(_, v)| *v)
                .and_then(|v| Gap::new(v, g.limit)),
        })
        .collect()
}

impl Goal {
    /// "≤ 131,072 B (128 KiB)".
    pub fn limit_cell(&self) -> String {
        let mut s = format!("≤ {} {}", fmt(Some(self.limit), 0), self.unit);
        if let Some(t) = self.limit_text {
            let _ = write!(s, " ({t})");
        }
        s
    }
}

/// The verdict of a row: "met: …", "missed: …" or "not measured".
fn verdict(r: &GoalRow) -> String {
    match r.gap {
        None => "not measured".into(),
        Some(g) if g.met() => format!("met: {}", g.describe(r.goal.unit)),
        Some(g) => format!("**missed**: {}", g.describe(r.goal.unit)),
    }
}

/// The goals as a Markdown table.
pub fn markdown(rows: &[GoalRow]) -> String {
    let mut md = String::from(
        "| goal | measured | limit | gap |\n\
         |---|--:|--:|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} (`{}`) | {} | {} | {} |",
            r.goal.what,
            r.goal.figure,
            r.gap.map_or("—".into(), |g| format!(
                "{} {}",
                fmt(Some(g.measured), 0),
                r.goal.unit
            )),
            r.goal.limit_cell(),
            verdict(r)
        );
    }
    md
}

/// The goals as plain lines, for the bench's progress output.
pub fn lines(rows: &[GoalRow]) -> Vec<String> {
    rows.iter()
        .map(|r| {
            format!(
                "goal {} {}: {}",
                r.goal.what,
                r.goal.limit_cell(),
                match r.gap {
                    None => "not measured".into(),
                    Some(g) => format!(
                        "{} {}, {} {}",
                        fmt(Some(g.measured), 0),
                        r.goal.unit,
                        if g.met() { "met," } else { "MISSED," },
                        g.describe(r.goal.unit)
                    ),
                }
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_over_the_limit_is_missed_with_its_excess_factor_and_cut() {
        let g = Gap::new(218_608.0, FLASH_GOAL_BYTES).unwrap();
        assert!(!g.met());
        assert_eq!(g.over(), 218_608.0 - 131_072.0);
        assert!((g.factor() - 1.668).abs() < 1e-3);
        // Cutting that share of the figure lands on the limit.
        assert!((g.measured * (1.0 - g.cut_needed()) - g.limit).abs() < 1e-9);
        assert_eq!(
            g.describe("B"),
            "87,536 B over (1.67× the goal; 40 % of it to cut)"
        );
    }

    #[test]
    fn a_gap_under_the_limit_is_met_with_the_room_left() {
        let g = Gap::new(27_296.0, RAM_GOAL_BYTES).unwrap();
        assert!(g.met());
        assert_eq!(g.over(), -5_472.0);
        assert_eq!(g.cut_needed(), 0.0);
        assert_eq!(g.describe("B"), "5,472 B under (0.83× the goal)");
        // On the limit is met.
        assert!(Gap::new(10_000.0, TICK_GOAL_INSTRUCTIONS).unwrap().met());
    }

    #[test]
    fn no_gap_without_a_finite_figure_and_a_positive_limit() {
        assert_eq!(Gap::new(f64::NAN, 1.0), None);
        assert_eq!(Gap::new(1.0, 0.0), None);
        assert_eq!(Gap::new(1.0, f64::INFINITY), None);
    }

    #[test]
    fn the_loop_rate_is_the_clock_over_the_instructions() {
        assert_eq!(loop_rate_hz(168e6, 42_000.0), Some(4_000.0));
        assert_eq!(loop_rate_hz(168e6, 0.0), None);
        assert_eq!(loop_rate_hz(168e6, f64::NAN), None);
    }

    #[test]
    fn the_goals_are_the_issue_s_limits() {
        assert_eq!(GOALS[0].limit, 131_072.0);
        assert_eq!(GOALS[1].limit, 32_768.0);
        assert_eq!(GOALS[2].limit, 10_000.0);
        // The flying image is held to the same flash and RAM.
        assert_eq!(GOALS[3].limit, 131_072.0);
        assert_eq!(GOALS[4].limit, 32_768.0);
    }

    #[test]
    fn every_goal_is_evaluated_and_an_unmeasured_one_says_so() {
        let figures = vec![
            ("flash_bytes".to_string(), Some(218_608.0)),
            ("ram_with_stack_bytes".to_string(), Some(27_296.0)),
            ("m4_tick_instructions_8".to_string(), None),
        ];
        let rows = evaluate(&figures);
        // The flying image's two goals are not in these figures: unmeasured.
        assert_eq!(rows.len(), 5);
        assert_eq!((rows[3].gap, rows[4].gap), (None, None));
        assert!(rows[0].gap.is_some_and(|g| !g.met()));
        assert!(rows[1].gap.is_some_and(|g| g.met()));
        assert_eq!(rows[2].gap, None);

        let md = markdown(&rows);
        let row = |figure: &str| {
            md.lines()
                .find(|l| l.contains(&format!("(`{figure}`)")))
                .unwrap_or_else(|| panic!("no row for {figure} in {md}"))
                .to_string()
        };
        assert!(
            row("flash_bytes")
                .contains("| 218,608 B | ≤ 131,072 B (128 KiB) | **missed**: 87,536 B over"),
            "{md}"
        );
        assert!(row("ram_with_stack_bytes").ends_with("| met: 5,472 B under (0.83× the goal) |"));
        assert!(
            row("m4_tick_instructions_8").ends_with("| — | ≤ 10,000 instructions | not measured |")
        );

        let text = lines(&rows);
        assert_eq!(text.len(), 5);
        assert!(text[0].contains("MISSED"), "{}", text[0]);
        assert!(text[1].contains("met"), "{}", text[1]);
        assert!(text[2].ends_with("not measured"), "{}", text[2]);
    }
}
