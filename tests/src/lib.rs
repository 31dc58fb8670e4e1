//! # cbfly-tests
//!
//! Test support shared by cbfly's end-to-end tests, and the tests themselves under `tests/`.
//!
//! - [`alloc_counter`]: a counting global allocator, to prove that a control tick allocates
//!   nothing.
//! - [`fields`]: a generated message's fields read back from its `Debug`, and a seeded
//!   generator, for the codec cross-checks against pymavlink and the `mavlink` crate.
//! - [`fuzz`]: the fuzz target bodies, run by cargo-fuzz (`tests/fuzz/`) and by the stable
//!   short pass (`tests/fuzz_short.rs`).
//! - [`harness`]: what the tests that start real processes share (the workspace, the release
//!   `cbfly-sim`, the clients' Python).

pub mod alloc_counter;
pub mod fields;
pub mod fuzz;
pub mod harness;
