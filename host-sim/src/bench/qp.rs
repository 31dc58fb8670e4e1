//! TODO(bench): this section is being written.

use super::{Ctx, SectionReport};

/// The figures this section reports.
pub const FIGURES: &[&str] = &["filter_vs_clarabel_ratio_8", "filter_vs_osqp_ratio_8"];

/// Runs the section.
pub fn run(_ctx: &mut Ctx) -> Result<SectionReport, String> {
    Err("not written yet".into())
}
