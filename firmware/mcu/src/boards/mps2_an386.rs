//! The board file for QEMU's `mps2-an386` (Arm's AN386 FPGA image: a Cortex-M4 with FPU, the
//! CMSDK peripherals at 25 MHz): the board seam ([`crate::board`]) on three of its UARTs and
//! SysTick. Porting the firmware to another microcontroller is writing a file like this one (an
//! STM32F405's would wrap its HAL crate's USARTs and SysTick), and selecting it in the image's
//! `main`.
//!
//! **The UARTs** (CMSDK APB UART, Arm DDI 0479; addresses and interrupt lines from the AN385/
//! AN386 memory and interrupt maps, as QEMU's model wires them): UART0 at 0x4000_4000 (receive
//! IRQ 0, transmit IRQ 1) carries the simulator link; UART1 at 0x4000_5000 (IRQ 2/3) the
//! offboard API link and UART2 at 0x4000_6000 (IRQ 4/5) the ground-station link, as a
//! Pixhawk's TELEM2 and TELEM1 do. One register-level driver ([`Port`]) serves all three,
//! interrupt-driven both ways through fixed rings ([`crate::ring::ByteRing`]): the receive
//! interrupt moves each byte into the port's receive ring (and counts an overrun), the
//! transmit interrupt refills the data register from its transmit ring whenever it empties.
//! The main loop only copies bytes in and out of the rings; it starts a transmission ("kick")
//! inside a critical section, so a ring's consumer side never runs in two contexts at once.
//! The baud divisor is set for 115,200 Bd, which QEMU ignores (it moves bytes as fast as the
//! host side of the character device takes them).
//!
//! **SysTick**, on the 25 MHz core clock, is both the clock and the tick source: it interrupts
//! once per tick period (1 kHz until the tick source is started at another rate), the
//! interrupt adds the period to a microsecond base and counts the tick, and the clock reads the
//! base plus the counter's progress into the current period. Under `-icount shift=0` QEMU
//! clocks it by the instructions executed instead of the host's time.
//!
//! **The calendar** ([`unix_time_s`], for MAVLink signing's timestamps) is the host's clock over
//! semihosting: the AN386 image has no real-time clock.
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
/// Register offsets of a CMSDK APB UART.
const DATA: usize = 0x00;
const STATE: usize = 0x04;
const CTRL: usize = 0x08;
const INTSTATUS: usize = 0x0C;
const BAUDDIV: usize = 0x10;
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

/// One CMSDK APB UART: its registers, its receive interrupt line (transmit is the next one),
/// its rings and its overrun count. The rings are statics of their own: all zeros, they stay
/// in `.bss` instead of taking their size in flash for `.data`'s initial image.
pub struct Port<const RX_N: usize, const TX_N: usize> {
    base: usize,
    rx_irq: u16,
    rx: &'static ByteRing<RX_N>,
    tx: &'static ByteRing<TX_N>,
    overruns: AtomicU32,
}

/// UART0's rings: a tick's simulator traffic with 32 obstacle reports (about 1.6 KB) fits the
/// receive ring.
static SIM_RX: ByteRing<2048> = ByteRing::new();
static SIM_TX: ByteRing<512> = ByteRing::new();
/// UART1's and UART2's: clients send little (setpoints, commands, parameters).
static API_RX: ByteRing<512> = ByteRing::new();
static API_TX: ByteRing<512> = ByteRing::new();
static GCS_RX: ByteRing<512> = ByteRing::new();
static GCS_TX: ByteRing<512> = ByteRing::new();

/// UART0, the simulator link.
pub static SIM: Port<2048, 512> = Port::new(0x4000_4000, 0, &SIM_RX, &SIM_TX);
/// UART1, the offboard API link.
pub static API: Port<512, 512> = Port::new(0x4000_5000, 2, &API_RX, &API_TX);
/// UART2, the ground-station link.
pub static GCS: Port<512, 512> = Port::new(0x4000_6000, 4, &GCS_RX, &GCS_TX);

/// An interrupt line of the board.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Irq(u16);

// SAFETY: the numbers used are the AN385/AN386 interrupt lines of UART0..2 (0..5), which exist
// on the board.
unsafe impl InterruptNumber for Irq {
    fn number(self) -> u16 {
        self.0
    }
}

impl<const RX_N: usize, const TX_N: usize> Port<RX_N, TX_N> {
    const fn new(
        base: usize,
        rx_irq: u16,
        rx: &'static ByteRing<RX_N>,
        tx: &'static ByteRing<TX_N>,
    ) -> Self {
        Self {
            base,
            rx_irq,
            rx,
            tx,
            overruns: AtomicU32::new(0),
        }
    }

    fn read_reg(&self, offset: usize) -> u32 {
        // SAFETY: `base + offset` is one of this UART's registers (the offsets above), a valid
        // MMIO word.
        unsafe { core::ptr::read_volatile((self.base + offset) as *const u32) }
    }

    fn write_reg(&self, offset: usize, value: u32) {
        // SAFETY: as in `read_reg`.
        unsafe { core::ptr::write_volatile((self.base + offset) as *mut u32, value) }
    }

    /// Sets the baud divisor, enables both directions and both interrupts, and unmasks them.
    fn enable(&self) {
        self.write_reg(BAUDDIV, CORE_CLOCK_HZ / BAUD);
        self.write_reg(
            CTRL,
            CTRL_TX_EN | CTRL_RX_EN | CTRL_TX_INTEN | CTRL_RX_INTEN,
        );
        // SAFETY: the default handler below serves both lines; no critical section is open.
        unsafe {
            NVIC::unmask(Irq(self.rx_irq));
            NVIC::unmask(Irq(self.rx_irq + 1));
        }
    }

    /// Receive interrupt: every byte waiting into the receive ring.
    fn on_rx(&self) {
        self.write_reg(INTSTATUS, INT_RX);
        if self.read_reg(STATE) & RX_OVERRUN != 0 {
            self.overruns.fetch_add(1, Ordering::Relaxed);
            self.write_reg(STATE, RX_OVERRUN);
        }
        while self.read_reg(STATE) & RX_FULL != 0 {
            self.rx.push(self.read_reg(DATA) as u8);
        }
    }

    /// Moves bytes from the transmit ring into the data register while it has room. Called by
    /// the transmit interrupt and, in a critical section, by the main loop: never in two
    /// contexts at once.
    fn feed_tx(&self) {
        while self.read_reg(STATE) & TX_FULL == 0 {
            match self.tx.pop() {
                Some(b) => self.write_reg(DATA, u32::from(b)),
                None => return,
            }
        }
    }

    /// Transmit interrupt: the data register emptied.
    fn on_tx(&self) {
        self.write_reg(INTSTATUS, INT_TX);
        self.feed_tx();
    }

    /// Sends `bytes` with the UART polled: for the panic handler, when the rings and
    /// interrupts can no longer be trusted.
    fn write_blocking(&self, bytes: &[u8]) {
        for &b in bytes {
            while self.read_reg(STATE) & TX_FULL != 0 {}
            self.write_reg(DATA, u32::from(b));
        }
    }
}

/// The board's default handler: its device interrupts (cortex-m-rt without a device crate
/// routes every one here, with its number).
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    match irqn {
        0 => SIM.on_rx(),
        1 => SIM.on_tx(),
        2 => API.on_rx(),
        3 => API.on_tx(),
        4 => GCS.on_rx(),
        5 => GCS.on_tx(),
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

/// One of the board's UARTs as the seam's [`Uart`].
pub struct BoardUart<const RX_N: usize, const TX_N: usize> {
    port: &'static Port<RX_N, TX_N>,
}

/// The simulator link's UART (UART0).
pub type SimUart = BoardUart<2048, 512>;
/// A client link's UART (UART1, UART2).
pub type ClientUart = BoardUart<512, 512>;

/// The board, taken at boot.
pub struct Board {
    /// UART0, the simulator link.
    pub sim: SimUart,
    /// UART1, the offboard API link.
    pub api: ClientUart,
    /// UART2, the ground-station link.
    pub gcs: ClientUart,
    /// The clock.
    pub clock: SysTickClock,
    /// The tick source.
    pub ticks: SysTickTicks,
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

/// Takes the board at boot: starts SysTick at 1 kHz and the three UARTs with both
/// interrupts.
pub fn take() -> Board {
    let cp = cortex_m::Peripherals::take().expect("the board is taken once");
    let mut syst = cp.SYST;
    start_systick(&mut syst, 1_000);
    SIM.enable();
    API.enable();
    GCS.enable();
    Board {
        sim: BoardUart { port: &SIM },
        api: BoardUart { port: &API },
        gcs: BoardUart { port: &GCS },
        clock: SysTickClock { _taken: () },
        ticks: SysTickTicks { syst },
    }
}

/// Sleeps until the next interrupt (a byte, the end of a transmission, SysTick).
pub fn wait_for_interrupt() {
    cortex_m::asm::wfi();
}

impl<const RX_N: usize, const TX_N: usize> Uart for BoardUart<RX_N, TX_N> {
    fn read(&mut self, buf: &mut [u8]) -> usize {
        self.port.rx.pop_into(buf)
    }

    fn write(&mut self, bytes: &[u8]) -> usize {
        let tx = self.port.tx;
        let n = tx.push_slice(&bytes[..bytes.len().min(tx.free())]);
        cortex_m::interrupt::free(|_| self.port.feed_tx());
        n
    }

    fn rx_dropped(&self) -> u32 {
        self.port.rx.dropped() + self.port.overruns.load(Ordering::Relaxed)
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

/// The calendar: Unix time \[s\] now, from the host through semihosting (SYS_TIME), which
/// stands in for this emulated board's missing real-time clock (an STM32F405 board would read
/// its RTC, or take GPS time). `None` when the call fails.
pub fn unix_time_s() -> Option<u64> {
    // SAFETY: SYS_TIME takes no parameter block (0) and touches no memory of ours.
    let t = unsafe { cortex_m_semihosting::syscall1(cortex_m_semihosting::nr::TIME, 0) };
    (t != usize::MAX && t != 0).then_some(t as u64)
}

/// Sends `bytes` on the simulator link's UART with it polled and interrupts off: for the panic
/// handler, when the rings and interrupts can no longer be trusted.
pub fn write_blocking(bytes: &[u8]) {
    SIM.write_blocking(bytes);
}
