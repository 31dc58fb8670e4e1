//! # cbfly-mcu
//!
//! The firmware image for QEMU's `mps2-an386` (a Cortex-M4 with FPU): the autopilot of
//! `cbfly-fw` in [`cbfly_mcu::firmware::Mcu`]'s loop, the simulator link on UART0, the offboard
//! API link on UART1 and the ground-station link on UART2. There is no heap; the firmware's
//! state is a static. The options come from QEMU's command line over semihosting (`-append`,
//! words separated by spaces):
//!
//! - `realtime`: tick on SysTick at `COM_RATE_HZ`; without it (the default) tick on each
//!   HIL_SENSOR (lockstep);
//! - `key_file=PATH`: require MAVLink 2 signing on the client links with the key in the host
//!   file PATH, read over semihosting (64 hexadecimal characters, as `cbfly-fw --signing-key`
//!   reads; the key never appears on a command line). A file that cannot be read or holds no
//!   key stops the image with a message: it never starts unsigned.
//!
//! A panic sends HIL_ACTUATOR_CONTROLS with the motors stopped, reports over semihosting and
//! exits QEMU with status 1.
//!
//! ```sh
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor none \
//!   -semihosting-config enable=on,target=native -chardev pty,id=sim -serial chardev:sim \
//!   -chardev pty,id=api -serial chardev:api -chardev pty,id=gcs -serial chardev:gcs \
//!   -kernel target/thumbv7em-none-eabihf/release/cbfly-mcu
//! ```
//!
//! (`cbfly-sim run SCENARIO --firmware qemu` runs this and flies over the pseudo-terminal;
//! `cbfly-sim sitl --firmware qemu` also bridges PX4's UDP client ports to UART1 and UART2.)
//! On the host it is an empty program.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod image {
    use cbfly_link::signing::SecretKey;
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

    /// The options QEMU's `-append` gives (semihosting SYS_GET_CMDLINE), module header.
    struct Options {
        timing: Timing,
        key: Option<SecretKey>,
    }

    fn options_from_command_line() -> Options {
        let mut buf = [0u8; 256];
        let block = [buf.as_mut_ptr() as usize, buf.len() - 1];
        // SAFETY: SYS_GET_CMDLINE writes at most `block[1]` bytes (and a NUL) into `buf`, which
        // lives until the call returns; the buffer is read only after it.
        #[allow(unsafe_code)]
        let status =
            unsafe { cortex_m_semihosting::syscall(cortex_m_semihosting::nr::GET_CMDLINE, &block) };
        // The buffer was zeroed, so whatever the length written back, the line ends at a NUL.
        let line = core::hint::black_box(&buf);
        let end = line.iter().position(|&b| b == 0).unwrap_or(line.len());
        let mut options = Options {
            timing: Timing::Lockstep,
            key: None,
        };
        if status != 0 {
            return options;
        }
        for word in line[..end].split(|&b| b == b' ') {
            if word == b"realtime" {
                options.timing = Timing::RealTime;
            } else if let Some(path) = word.strip_prefix(b"key_file=") {
                match read_key_file(path) {
                    Ok(key) => options.key = Some(key),
                    Err(why) => {
                        hprintln!("cbfly-mcu: key_file=: {}; stopping", why);
                        debug::exit(debug::EXIT_FAILURE);
                    }
                }
            }
        }
        options
    }

    /// Reads the signing key from the host file `path` over semihosting (SYS_OPEN, SYS_READ,
    /// SYS_CLOSE).
    fn read_key_file(path: &[u8]) -> Result<SecretKey, &'static str> {
        use cortex_m_semihosting::{nr, syscall};
        let mut name = [0u8; 200];
        if path.is_empty() || path.len() >= name.len() {
            return Err("the path is empty or longer than 199 bytes");
        }
        name[..path.len()].copy_from_slice(path);
        // Mode 0: "r". The name is NUL-terminated and its length is given without the NUL.
        let open = [name.as_ptr() as usize, 0, path.len()];
        // SAFETY: SYS_OPEN reads the NUL-terminated name from `name`, alive during the call.
        #[allow(unsafe_code)]
        let handle = unsafe { syscall(nr::OPEN, &open) };
        if handle == usize::MAX {
            return Err("cannot open the file");
        }
        let mut text = [0u8; 128];
        let read = [handle, text.as_mut_ptr() as usize, text.len()];
        // SAFETY: SYS_READ writes at most `text.len()` bytes into `text`, alive during the call;
        // it returns how many of them it did not fill.
        #[allow(unsafe_code)]
        let unread = unsafe { syscall(nr::READ, &read) };
        let close = [handle];
        // SAFETY: SYS_CLOSE takes the handle SYS_OPEN returned.
        #[allow(unsafe_code)]
        unsafe {
            syscall(nr::CLOSE, &close);
        }
        let len = text.len().saturating_sub(unread);
        let text = core::hint::black_box(&text);
        SecretKey::from_hex(&text[..len]).map_err(|_| "not 64 hexadecimal characters")
    }

    #[entry]
    fn main() -> ! {
        let options = options_from_command_line();
        let mut board = mps2_an386::take();
        let fw = cortex_m::singleton!(: Mcu = Mcu::new(options.timing)).expect("taken once");
        fw.set_signing_key(options.key);
        // Read now, while the clock is near 0: the board's uptime counts from here.
        fw.set_unix_time_at_boot(mps2_an386::unix_time_s());
        hprintln!(
            "cbfly-mcu: mps2-an386, {} ticks, simulator link on UART0, offboard API on UART1, \
             ground station on UART2{}",
            match options.timing {
                Timing::Lockstep => "lockstep",
                Timing::RealTime => "real-time",
            },
            if options.key.is_some() {
                ", client links signed"
            } else {
                ""
            }
        );
        loop {
            let b = &mut board;
            if !fw.poll_with_clients(&mut b.sim, &mut b.api, &mut b.gcs, &b.clock, &mut b.ticks) {
                mps2_an386::wait_for_interrupt();
            }
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {}
