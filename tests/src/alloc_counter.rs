//! A counting global allocator: proves that a piece of code performs no heap allocation.
//!
//! Each test binary that uses it installs it with
//! `#[global_allocator] static ALLOC: CountingAllocator = CountingAllocator;` and measures with
//! [`allocations_during`]. Counting is per thread: the test harness's other threads (and its
//! output capture) allocate concurrently, so a global count would be polluted. The thread-local
//! counter is const-initialised and has no destructor, so touching it never allocates.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    static THREAD_ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    // `try_with`: the slot may already be gone while the thread is being torn down.
    let _ = THREAD_ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

/// The system allocator, counting `alloc`, `alloc_zeroed` and `realloc` calls per thread.
pub struct CountingAllocator;

// SAFETY: every call is forwarded unchanged to `System`, which upholds the GlobalAlloc
// contract; the counter update does not allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made by the current thread so far (only meaningful with [`CountingAllocator`]
/// installed as the global allocator).
pub fn thread_allocations() -> usize {
    THREAD_ALLOCATIONS.with(|n| n.get())
}

/// Runs `f` and returns its result with the number of allocations this thread made inside it.
pub fn allocations_during<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = thread_allocations();
    let result = f();
    (result, thread_allocations() - before)
}
