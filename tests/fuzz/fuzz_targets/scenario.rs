//! libFuzzer entry for `cbfly_tests::fuzz::scenario` (the body and its invariants live there).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| cbfly_tests::fuzz::scenario::scenario(data));
