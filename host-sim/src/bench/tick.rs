//! TODO(bench): this section is being written.

use super::{Ctx, SectionReport};

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "tick_ns_median_1",
    "tick_ns_median_8",
    "tick_ns_median_32",
    "tick_ns_p99_8",
    "tick_instructions_8",
];

/// Runs the section.
pub fn run(_ctx: &mut Ctx) -> Result<SectionReport, String> {
    Err("not written yet".into())
}
