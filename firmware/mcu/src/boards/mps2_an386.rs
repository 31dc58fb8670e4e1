//! The board file for QEMU's `mps2-an386` (Arm's AN386 FPGA image: a Cortex-M4 with FPU, the
//! CMSDK peripherals at 25 MHz): the board seam ([`crate::board`]) on its UART0 and SysTick.
//! Porting the firmware to another microcontroller is writing a file like this one (an
//! STM32F405's would wrap its HAL crate's USART and SysTick), and selecting it in the image's
//! `main`.
//!
//! **UART0** (CMSDK APB UART at 0x4000_4000, receive interrupt IRQ 0, transmit IRQ 1; Arm DDI
//! 0479 and the AN385/AN386 interrupt map): a register-level driver, interrupt-driven both
//! ways through fixed rings ([`crate::ring::ByteRing`]): the receive interrupt moves each byte
//! into [`RX`] (and counts an overrun), the transmit interrupt refills the data register from
//! [`TX`] whenever it empties. The main loop only copies bytes in and out of the rings; it
//! starts a transmission ("kick") inside a critical section, so the ring's consumer side never
//! runs in two contexts at once. The baud divisor is set for 115,200 Bd, which QEMU ignores (it
//! moves bytes as fast as the host side of the character device takes them).
//!
//! **SysTick**, on the 25 MHz core clock, is both the clock and the tick source: it interrupts
//! once per tick period (1 kHz until the tick source is started at another rate), the
//! interrupt adds the period to a microsecond base and counts the tick, and the clock reads the
//! base plus the counter's progress into the current period. Under `-icount shift=0` QEMU
//! clocks it by the instructions executed instead of the host's time.
//!
//! Nothing here allocates; the rings and counters are statics.

#![allow(unsafe_code)]

use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::interrupt::{InterruptNumber, Mutex};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{NVIC, SCB, SYST};
use cortex_m_rt::exception;

use crate::board::{Clock, TickSource, Uart};
use crate::ring::ByteRing;

/// The core (and peripheral) clock \[Hz\].
pub const CORE_CLOCK_HZ: u32 = 25_000_000;
/// UART0's registers.
const UART0: usize = 0x4000_4000;
const DATA: usize = UART0;
const STATE: usize = UART0 + 0x04;
const CTRL: usize = UART0 + 0x08;
const INTSTATUS: usize = UART0 + 0x0C;
const BAUDDIV: usize = UART0 + 0x10;
/// STATE bits.
const TX_FULL: u32 = 1 << 0;
const RX_FULL: u32 = 1 << 1;
const RX_OVERRUN: u32 = 1 << 3;
/// CTRL bits: transmit and receive enabled, both interrupts enabled.
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_RX_EN: u32 = 1 << 1;
const CTRL_TX_INTEN: u32 = 1 << 2;
const CTRL_RX_INTEN: u32 = 1 << 3;
/// INTSTATUS bits (write 1 to clear).
const INT_TX: u32 = 1 << 0;
const INT_RX: u32 = 1 << 1;
/// 115,200 Bd at the peripheral clock.
const BAUD: u32 = 115_200;

/// Bytes received, waiting for the main loop: a tick's simulator traffic with 32 obstacle
/// reports (about 1.6 KB) fits.
pub static RX: ByteRing<2048> = ByteRing::new();
/// Bytes being sent; the main loop keeps what does not fit in its outbox and offers it again.
pub static TX: ByteRing<1024> = ByteRing::new();
/// Receive overruns the UART reported.
static RX_OVERRUNS: AtomicU32 = AtomicU32::new(0);

/// The board's interrupt lines the image uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u16)]
enum Irq {
    Uart0Rx = 0,
    Uart0Tx = 1,
}

// SAFETY: the numbers are the AN385/AN386 interrupt lines of UART0, which exist on the board.
unsafe impl InterruptNumber for Irq {
    fn number(self) -> u16 {
        self as u16
    }
}

fn read_reg(addr: usize) -> u32 {
    // SAFETY: `addr` is one of UART0's registers (the constants above), a valid MMIO word.
    unsafe { core::ptr::read_volatile(addr as *const u32) }
}

fn write_reg(addr: usize, value: u32) {
    // SAFETY: as in `read_reg`.
    unsafe { core::ptr::write_volatile(addr as *mut u32, value) }
}

/// Receive interrupt: every byte waiting into [`RX`].
fn on_uart0_rx() {
    write_reg(INTSTATUS, INT_RX);
    let state = read_reg(STATE);
    if state & RX_OVERRUN != 0 {
        RX_OVERRUNS.fetch_add(1, Ordering::Relaxed);
        write_reg(STATE, RX_OVERRUN);
    }
    while read_reg(STATE) & RX_FULL != 0 {
        RX.push(read_reg(DATA) as u8);
    }
}

/// Moves bytes from [`TX`] into the data register while it has room. Called by the transmit
/// interrupt and, in a critical section, by the main loop: never in two contexts at once.
fn feed_tx() {
    while read_reg(STATE) & TX_FULL == 0 {
        match TX.pop() {
            Some(b) => write_reg(DATA, u32::from(b)),
            None => return,
        }
    }
}

/// Transmit interrupt: the data register emptied.
fn on_uart0_tx() {
    write_reg(INTSTATUS, INT_TX);
    feed_tx();
}

/// The board's default handler: its device interrupts (cortex-m-rt without a device crate
/// routes every one here, with its number).
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    match irqn {
        0 => on_uart0_rx(),
        1 => on_uart0_tx(),
        _ => {}
    }
}

/// µs at the start of the current SysTick period.
static BASE_US: Mutex<Cell<u64>> = Mutex::new(Cell::new(0));
/// The SysTick period \[µs\] and its reload value.
static PERIOD_US: AtomicU32 = AtomicU32::new(1_000);
/// Periods elapsed and not yet taken by the tick source.
static TICKS_PENDING: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    let period = u64::from(PERIOD_US.load(Ordering::Relaxed));
    cortex_m::interrupt::free(|cs| {
        let base = BASE_US.borrow(cs);
        base.set(base.get() + period);
    });
    TICKS_PENDING.fetch_add(1, Ordering::Relaxed);
}

/// The SysTick period for `rate_hz` \[µs\] (10 µs at least).
fn period_us(rate_hz: u32) -> u32 {
    (1_000_000 / rate_hz.clamp(1, 100_000)).max(10)
}

fn start_systick(syst: &mut SYST, rate_hz: u32) {
    let period_us = period_us(rate_hz);
    let reload = CORE_CLOCK_HZ / 1_000_000 * period_us - 1;
    cortex_m::interrupt::free(|cs| {
        syst.disable_counter();
        // Carry the time of the period cut short into the base.
        let base = BASE_US.borrow(cs);
        base.set(base.get() + u64::from(elapsed_in_period_us()));
        PERIOD_US.store(period_us, Ordering::Relaxed);
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(reload);
        syst.clear_current();
        syst.enable_interrupt();
        syst.enable_counter();
    });
}

/// µs since the current SysTick period began (the counter counts down from the reload).
fn elapsed_in_period_us() -> u32 {
    let reload = SYST::get_reload();
    let current = SYST::get_current();
    (reload - current.min(reload)) / (CORE_CLOCK_HZ / 1_000_000)
}

/// UART0, the simulator link.
pub struct Uart0 {
    _taken: (),
}

/// The clock, from SysTick.
#[derive(Clone, Copy)]
pub struct SysTickClock {
    _taken: (),
}

/// The tick source, SysTick itself.
pub struct SysTickTicks {
    syst: SYST,
}

/// Takes the board at boot: starts SysTick at 1 kHz and UART0 with both interrupts.
pub fn take() -> (Uart0, SysTickClock, SysTickTicks) {
    let cp = cortex_m::Peripherals::take().expect("the board is taken once");
    let mut syst = cp.SYST;
    start_systick(&mut syst, 1_000);
    write_reg(BAUDDIV, CORE_CLOCK_HZ / BAUD);
    write_reg(
        CTRL,
        CTRL_TX_EN | CTRL_RX_EN | CTRL_TX_INTEN | CTRL_RX_INTEN,
    );
    // SAFETY: the handlers above are ready for both lines; no critical section is open.
    unsafe {
        NVIC::unmask(Irq::Uart0Rx);
        NVIC::unmask(Irq::Uart0Tx);
    }
    (
        Uart0 { _taken: () },
        SysTickClock { _taken: () },
        SysTickTicks { syst },
    )
}

/// Sleeps until the next interrupt (a byte, the end of a transmission, SysTick).
pub fn wait_for_interrupt() {
    cortex_m::asm::wfi();
}

impl Uart for Uart0 {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        RX.pop_into(buf)
    }

    fn write(&mut self, bytes: &[u8]) -> usize {
        let n = TX.push_slice(&bytes[..bytes.len().min(TX.free())]);
        cortex_m::interrupt::free(|_| feed_tx());
        n
    }

    fn rx_dropped(&self) -> u32 {
        RX.dropped() + RX_OVERRUNS.load(Ordering::Relaxed)
    }
}

impl Clock for SysTickClock {
    fn now_us(&self) -> u64 {
        cortex_m::interrupt::free(|cs| {
            let base = BASE_US.borrow(cs).get();
            let into = u64::from(elapsed_in_period_us());
            // A period that ended while interrupts are off is not in the base yet: the counter
            // has reloaded, so read it again, past that period.
            if SCB::is_pendst_pending() {
                base + u64::from(PERIOD_US.load(Ordering::Relaxed))
                    + u64::from(elapsed_in_period_us())
            } else {
                base + into
            }
        })
    }
}

impl TickSource for SysTickTicks {
    fn start(&mut self, rate_hz: u32) {
        if period_us(rate_hz) != PERIOD_US.load(Ordering::Relaxed) {
            start_systick(&mut self.syst, rate_hz);
        }
        TICKS_PENDING.store(0, Ordering::Relaxed);
    }

    fn take_tick(&mut self) -> Option<u32> {
        let n = TICKS_PENDING.swap(0, Ordering::Relaxed);
        n.checked_sub(1)
    }
}

/// Sends `bytes` with the UART polled and interrupts off: for the panic handler, when the
/// rings and interrupts can no longer be trusted.
pub fn write_blocking(bytes: &[u8]) {
    for &b in bytes {
        while read_reg(STATE) & TX_FULL != 0 {}
        write_reg(DATA, u32::from(b));
    }
}
