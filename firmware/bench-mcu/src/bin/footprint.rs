//! # cbfly-footprint
//!
//! The image whose sections are the firmware's flash and static-RAM figures: cortex-m-rt's
//! vector table and reset handler, and a loop that runs [`Firmware::cycle`] on a receive
//! buffer and hands the encoded replies on — everything the firmware does with the
//! simulator link (every message it decodes, the tick, every message it encodes), and
//! nothing that measures it. The buffers are opaque to the optimiser (`black_box`), as a
//! DMA buffer would be, so no path is folded away. The firmware's state is a static
//! (`.bss`), not on the stack. It is linked and sized, not run. On the host it is an empty
//! program.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod image {
    use cbfly_bench_mcu::firmware::{Firmware, RX_BUFFER_BYTES};
    use core::hint::black_box;
    use core::panic::PanicInfo;
    use cortex_m_rt::entry;

    #[panic_handler]
    fn panic(_: &PanicInfo) -> ! {
        loop {
            cortex_m::asm::wfi();
        }
    }

    #[entry]
    fn main() -> ! {
        let fw = cortex_m::singleton!(: Firmware = Firmware::new()).expect("taken once");
        let rx = cortex_m::singleton!(: [u8; RX_BUFFER_BYTES] = [0; RX_BUFFER_BYTES])
            .expect("taken once");
        let mut now_us = 0u64;
        loop {
            // A datagram arrived: any bytes, any length.
            let bytes = black_box(&mut rx[..]);
            let len = black_box(bytes.len());
            now_us = black_box(now_us + 1_000);
            black_box(fw.cycle(&bytes[..len], now_us));
            // Sent.
            black_box(fw.sent());
            fw.clear_sent();
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {}
