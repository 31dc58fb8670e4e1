//! libFuzzer entry for `cbfly_tests::fuzz::frame_parser` (the body and its invariants live there).
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| cbfly_tests::fuzz::frame_parser::frame_parser(data));
