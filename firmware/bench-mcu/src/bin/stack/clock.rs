//! Instruction counting with SysTick. Under QEMU's `-icount shift=0` the virtual clock
//! advances 1 ns per instruction executed, and SysTick (clocked by the core clock, 25 MHz on
//! `mps2-an386`) counts on that clock, so a SysTick interval is a count of instructions,
//! with a resolution of one SysTick count (40 instructions there). [`calibrate`] measures
//! the ratio on a loop of known length instead of assuming it.

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;

/// SysTick's counter is 24 bits wide.
const MASK: u32 = 0x00FF_FFFF;

/// Starts SysTick free-running on the core clock, its interrupt off.
pub fn start(mut syst: SYST) {
    syst.disable_interrupt();
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(MASK);
    syst.clear_current();
    syst.enable_counter();
}

/// The counter now (it counts down).
pub fn now() -> u32 {
    SYST::get_current()
}

/// Counts from `start` to `end` (one wrap at most: under 2²⁴ counts).
pub fn elapsed(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & MASK
}

/// Runs `f`, returning its result and the SysTick counts it took.
#[inline(always)]
pub fn counted<R>(f: impl FnOnce() -> R) -> (R, u32) {
    let t0 = now();
    let r = f();
    (r, elapsed(t0, now()))
}

/// Instructions in the calibration loop below: `cortex_m::asm::delay(n)` (cortex-m 0.7.10)
/// runs `n + 1` iterations of `subs; bne`, 2 instructions each (inlined: no call).
pub const CALIBRATION_INSTRUCTIONS: u32 = 2 * (CALIBRATION_DELAY + 1);
const CALIBRATION_DELAY: u32 = 2_000_000;

/// SysTick counts over [`CALIBRATION_INSTRUCTIONS`] instructions.
pub fn calibrate() -> u32 {
    let t0 = now();
    cortex_m::asm::delay(CALIBRATION_DELAY);
    elapsed(t0, now())
}
