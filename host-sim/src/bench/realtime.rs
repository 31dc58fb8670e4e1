//! TODO(bench): this section is being written.

use super::{Ctx, SectionReport};

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "rt_wakeup_p99_us_cbfly_1khz",
    "rt_wakeup_p99_us_cyclictest_1khz",
];

/// Runs the section.
pub fn run(_ctx: &mut Ctx) -> Result<SectionReport, String> {
    Err("not written yet".into())
}
