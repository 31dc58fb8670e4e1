//! Stack painting: fill the unused stack below the stack pointer with a pattern, run the code
//! to measure, then find the lowest word that no longer holds the pattern. The distance from
//! the stack pointer at the call to that word is the deepest the call's stack reached (to a
//! word; a pushed value that happens to equal the pattern would hide a word, which the
//! 32-bit pattern makes unlikely).
//!
//! This needs raw reads and writes of memory that is no Rust object (the stack below the
//! stack pointer), so the module allows `unsafe` for exactly those two accesses.
#![allow(unsafe_code)]

use core::ptr::{read_volatile, write_volatile};

/// The paint.
pub const PATTERN: u32 = 0xCBF1_5A5A;
/// How much stack is painted \[bytes\]; a call that reaches the bottom overflowed the
/// measurement (reported as such, not as a depth).
pub const PAINT_BYTES: usize = 48 * 1024;
/// Bytes left unpainted right below the painting function's own stack pointer.
const GAP_BYTES: usize = 16;

extern "C" {
    /// cortex-m-rt's end of the static RAM (`.data`, `.bss`, `.uninit`): the heap would start
    /// there; this image has none.
    static __sheap: u32;
}

/// A painted region, `[bottom, top)`.
pub struct Painted {
    bottom: usize,
    top: usize,
}

/// Paints [`PAINT_BYTES`] below the caller's stack (below this function's stack pointer,
/// less a small gap). The unpainted window between the caller's stack pointer and the
/// region's top is this function's frame and the gap, a few dozen bytes.
///
/// # Panics
/// When the region would reach down into the static RAM.
#[inline(never)]
pub fn paint() -> Painted {
    let sp = cortex_m::register::msp::read() as usize;
    let top = (sp - GAP_BYTES) & !3;
    let bottom = top - PAINT_BYTES;
    let floor = core::ptr::addr_of!(__sheap) as usize;
    assert!(
        bottom >= floor,
        "the painted stack would overlap the static RAM"
    );
    let mut a = bottom;
    while a < top {
        // SAFETY: `a` is word-aligned and in [bottom, top), which lies in RAM (the stack
        // region, above the static RAM's end checked above) and below this function's stack
        // pointer: no live object is there, and no interrupt handler runs in this image.
        unsafe { write_volatile(a as *mut u32, PATTERN) };
        a += 4;
    }
    Painted { bottom, top }
}

impl Painted {
    /// The lowest address in the region that no longer holds the pattern, if any.
    #[inline(never)]
    pub fn lowest_written(&self) -> Option<usize> {
        let mut a = self.bottom;
        while a < self.top {
            // SAFETY: as in `paint`: an aligned word of the stack region below the caller's
            // stack pointer, read only.
            if unsafe { read_volatile(a as *const u32) } != PATTERN {
                return Some(a);
            }
            a += 4;
        }
        None
    }

    /// The region's lowest address.
    pub fn bottom(&self) -> usize {
        self.bottom
    }
}
