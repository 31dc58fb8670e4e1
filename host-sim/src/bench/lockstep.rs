//! TODO(bench): this section is being written.

use super::{Ctx, SectionReport};

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "lockstep_ticks_per_s_iceoryx2",
    "lockstep_ticks_per_s_udp",
    "lockstep_ticks_per_s_serial",
    "lockstep_ticks_per_s_inproc",
];

/// Runs the section.
pub fn run(_ctx: &mut Ctx) -> Result<SectionReport, String> {
    Err("not written yet".into())
}
