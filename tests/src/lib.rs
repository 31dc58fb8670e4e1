//! # cbfly-tests
//!
//! Test support shared by cbfly's end-to-end tests, and the tests themselves under `tests/`.
//!
//! - [`alloc_counter`]: a counting global allocator, to prove that a control tick allocates
//!   nothing.

pub mod alloc_counter;
