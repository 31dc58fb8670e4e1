//! # cbfly-mcu
//!
//! The firmware image for QEMU's `mps2-an386` (a Cortex-M4 with FPU): the autopilot of
//! `cbfly-fw` in [`cbfly_mcu::firmware::Mcu`]'s loop, the simulator link on UART0. There is no
//! heap; the firmware's state is a static. The timing comes from QEMU's command line over
//! semihosting: `-append realtime` ticks on SysTick at `COM_RATE_HZ`, anything else (the
//! default) ticks on each HIL_SENSOR (lockstep). A panic sends HIL_ACTUATOR_CONTROLS with the
//! motors stopped, reports over semihosting and exits QEMU with status 1.
//!
//! ```sh
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor none \
//!   -semihosting-config enable=on,target=native -chardev pty,id=sim -serial chardev:sim \
//!   -kernel target/thumbv7em-none-eabihf/release/cbfly-mcu
//! ```
//!
//! (`cbfly-sim run SCENARIO --firmware qemu` runs this and flies over the pseudo-terminal.)
//! On the host it is an empty program.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod image {
    use cbfly_link::MAX_FRAME_LEN;
    use cbfly_mcu::firmware::{stop_motors_frame, Mcu, Timing};
    use cbfly_mcu::mps2_an386;
    use core::panic::PanicInfo;
    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hprintln};

    #[panic_handler]
    fn panic(info: &PanicInfo) -> ! {
        cortex_m::interrupt::disable();
        let mut frame = [0u8; MAX_FRAME_LEN];
        let n = stop_motors_frame(0, &mut frame);
        mps2_an386::write_blocking(&frame[..n]);
        hprintln!("cbfly-mcu panic: {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// The timing QEMU's `-append` asks for (semihosting SYS_GET_CMDLINE).
    fn timing_from_command_line() -> Timing {
        let mut buf = [0u8; 128];
        let block = [buf.as_mut_ptr() as usize, buf.len() - 1];
        // SAFETY: SYS_GET_CMDLINE writes at most `block[1]` bytes (and a NUL) into `buf`, which
        // lives until the call returns; the buffer is read only after it.
        #[allow(unsafe_code)]
        let status =
            unsafe { cortex_m_semihosting::syscall(cortex_m_semihosting::nr::GET_CMDLINE, &block) };
        // The buffer was zeroed, so whatever the length written back, the line ends at a NUL.
        let line = core::hint::black_box(&buf);
        let realtime = status == 0 && line.windows(8).any(|w| w == b"realtime");
        if realtime {
            Timing::RealTime
        } else {
            Timing::Lockstep
        }
    }

    #[entry]
    fn main() -> ! {
        let timing = timing_from_command_line();
        let (mut uart, clock, mut ticks) = mps2_an386::take();
        let fw = cortex_m::singleton!(: Mcu = Mcu::new(timing)).expect("taken once");
        hprintln!(
            "cbfly-mcu: mps2-an386, {} ticks, simulator link on UART0",
            match timing {
                Timing::Lockstep => "lockstep",
                Timing::RealTime => "real-time",
            }
        );
        loop {
            if !fw.poll(&mut uart, &clock, &mut ticks) {
                mps2_an386::wait_for_interrupt();
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {}
