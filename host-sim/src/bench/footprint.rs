//! TODO(bench): this section is being written.

use super::{Ctx, SectionReport};

/// The figures this section reports.
pub const FIGURES: &[&str] = &["flash_bytes", "ram_bytes", "tick_stack_bytes"];

/// Runs the section.
pub fn run(_ctx: &mut Ctx) -> Result<SectionReport, String> {
    Err("not written yet".into())
}
