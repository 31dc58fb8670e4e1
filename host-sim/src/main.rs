//! `cbfly-sim`: runs a scenario end to end and writes its outputs, flies the speed sweep, or
//! runs a live SITL session; see [`cbfly_sim::cli`] for the command line.

use std::process::ExitCode;

fn main() -> ExitCode {
    cbfly_sim::cli::main(std::env::args_os())
}
