//! `cbfly-sim` as the end-to-end tests run it: the same entry point as host-sim's `cbfly-sim`
//! binary, built by `cargo test` in the tests' own profile and with their features, so a test
//! finds it at `CARGO_BIN_EXE_cbfly-sim-under-test` without building anything (see
//! `cbfly_tests::harness::cbfly_sim`). Its name starts with `cbfly-sim`, which is what lets it
//! start itself as the firmware (`cbfly-sim firmware …`).

use std::process::ExitCode;

fn main() -> ExitCode {
    cbfly_sim::cli::main(std::env::args_os())
}
