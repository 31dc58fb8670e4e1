//! libFuzzer entry for `cbfly_tests::fuzz::autopilot` (the body and its invariants live there),
//! with the counting allocator installed so that a simulator step's allocations are counted.
#![no_main]

#[global_allocator]
static ALLOC: cbfly_tests::alloc_counter::CountingAllocator =
    cbfly_tests::alloc_counter::CountingAllocator;

libfuzzer_sys::fuzz_target!(|data: &[u8]| cbfly_tests::fuzz::autopilot::autopilot(data));
