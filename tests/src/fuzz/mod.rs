//! Fuzz target bodies: one function per input surface, each taking the fuzzer's bytes and
//! panicking when an invariant breaks.
//!
//! The same functions run under libFuzzer (the cargo-fuzz crate in `tests/fuzz/`, nightly, for
//! the long runs) and under stable Rust (`tests/tests/fuzz_short.rs`, which replays the kept
//! corpus and a seeded pseudo-random pass in `cargo test`). Each one decides everything from its
//! input (chunk sizes, field values, interleaving), so a finding replays exactly.
//!
//! - [`frame_parser`]: `cbfly_link::FrameParser` on arbitrary bytes in arbitrary chunks.
//! - [`autopilot`]: `Autopilot::handle` on well-formed frames of every handled message, with
//!   fuzzer-chosen fields, interleaved with simulator ticks, on every link kind.
//! - [`mission`]: the fence/mission protocol server with two peers and time advancing.
//! - [`scenario`]: the host-sim scenario loader on arbitrary and mutated TOML.

pub mod autopilot;
pub mod frame_parser;
pub mod input;
pub mod mission;
pub mod scenario;
