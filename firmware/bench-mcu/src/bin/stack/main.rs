//! # cbfly-stack
//!
//! Runs the measured scenario ([`cbfly_bench_mcu::scenario`]) on the Cortex-M4F under QEMU,
//! once for each obstacle count of [`OBSTACLE_COUNTS`] (1, 8, 32), each time from a fresh
//! firmware, and prints, over semihosting, one `cbfly-stack KEY=VALUE` line per figure, then
//! exits. The figures of the run with `n` obstacles are keyed `nN.KEY` (`n8.ticks=600`); the
//! calibration and the painted size are common:
//!
//! - the stack of each cycle ([`Firmware::cycle`]: decode, tick, encode, housekeeping),
//!   measured by painting ([`paint`]) before it and finding the deepest overwritten word
//!   after it; the maximum per phase: the set-up (its first poll runs the pre-arm check, ARM
//!   re-checks), the first tick (it engages: builds and certifies the controller) and the
//!   ticks in flight after it;
//! - SysTick counts per cycle and the calibration of counts to instructions ([`clock`]); in
//!   flight also the counts of two parts of it done again apart: framing the datagram (the
//!   parser's scan and CRC checks, no message decoded) and encoding the tick's two replies
//!   (DEBUG_FLOAT_ARRAY and HIL_ACTUATOR_CONTROLS);
//! - what the run did: actuator messages answered, ticks with the filter active, the fewest
//!   obstacles a tick in flight had in its table, the last tick's datagram length.
//!
//! ```sh
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
//!   -semihosting-config enable=on,target=native -icount shift=0 -kernel ELF
//! ```
//!
//! On the host it is an empty program.
#![cfg_attr(target_os = "none", no_std, no_main)]

#[cfg(target_os = "none")]
mod clock;
#[cfg(target_os = "none")]
mod paint;

#[cfg(target_os = "none")]
mod image {
    use super::{clock, paint};
    use cbfly_bench_mcu::firmware::{Cycle, Firmware};
    use cbfly_bench_mcu::scenario::{Scenario, OBSTACLE_COUNTS, SETUP_STEPS};
    use cbfly_link::diag::TickDiagnostics;
    use cbfly_link::messages::HilActuatorControls;
    use cbfly_link::FrameParser;
    use cbfly_runtime::outbox::Outbox;
    use core::hint::black_box;
    use core::panic::PanicInfo;
    use cortex_m_rt::entry;
    use cortex_m_semihosting::{debug, hprintln};

    /// Ticks run after the set-up (0.6 s of flight at 1 kHz).
    const TICKS: usize = 600;

    #[panic_handler]
    fn panic(info: &PanicInfo) -> ! {
        hprintln!("cbfly-stack panic: {}", info);
        debug::exit(debug::EXIT_FAILURE);
        loop {
            cortex_m::asm::wfi();
        }
    }

    /// One cycle's measurements.
    struct Measured {
        cycle: Cycle,
        /// Deepest stack below the caller's stack pointer \[bytes\]; `None`: it reached the
        /// bottom of the painted region.
        stack_bytes: Option<u32>,
        /// SysTick counts.
        counts: u32,
    }

    /// The cycle as a function pointer, called through `black_box` so it is never inlined
    /// into [`measure`] (whose stack pointer is the reference).
    type CycleFn = fn(&mut Firmware, &[u8], u64) -> Cycle;

    fn cycle(fw: &mut Firmware, datagram: &[u8], now_us: u64) -> Cycle {
        fw.cycle(datagram, now_us)
    }

    #[inline(never)]
    fn measure(fw: &mut Firmware, datagram: &[u8], now_us: u64) -> Measured {
        let run: CycleFn = black_box(cycle as CycleFn);
        let painted = paint::paint();
        let sp = cortex_m::register::msp::read() as usize;
        let (cycle, counts) = clock::counted(|| run(fw, datagram, now_us));
        let stack_bytes = match painted.lowest_written() {
            Some(a) if a > painted.bottom() => Some((sp - a) as u32),
            Some(_) => None,
            None => Some(0),
        };
        Measured {
            cycle,
            stack_bytes,
            counts,
        }
    }

    /// The largest of the stack depths (`None` wins: an overflow of the measurement).
    fn deepest(a: Option<Option<u32>>, b: Option<u32>) -> Option<Option<u32>> {
        Some(match (a, b) {
            (None, b) => b,
            (Some(None), _) | (_, None) => None,
            (Some(Some(x)), Some(y)) => Some(x.max(y)),
        })
    }

    /// Prints the run's figure `key`: `cbfly-stack nN.KEY=VALUE`.
    fn put(n: usize, key: &str, value: impl core::fmt::Display) {
        hprintln!("cbfly-stack n{}.{}={}", n, key, value);
    }

    fn put_stack(n: usize, key: &str, v: Option<Option<u32>>) {
        match v.flatten() {
            Some(b) => put(n, key, b),
            None => put(n, key, "overflow"),
        }
    }

    /// Frames `datagram` and checks each frame's CRC, reading no message (the part of the
    /// link decode before the autopilot's); returns the payload bytes seen.
    #[inline(never)]
    fn frame_count(datagram: &[u8]) -> u32 {
        let mut parser = FrameParser::new();
        let mut n = 0;
        parser.push(black_box(datagram), |f| {
            n += black_box(f).payload().len() as u32
        });
        parser.end_of_datagram(|_| n += 1);
        n
    }

    /// The tick's two replies encoded into `out`, as the tick encodes them.
    #[inline(never)]
    fn encode_replies(out: &mut Outbox, diag: &TickDiagnostics, controls: &[f32; 16], t_us: u64) {
        out.push(&diag.to_message(t_us));
        out.push(&HilActuatorControls {
            time_usec: t_us,
            flags: 1,
            controls: *controls,
            mode: 0x81,
        });
    }

    /// The median of `v` (sorted in place).
    fn median(v: &mut [u32]) -> u32 {
        v.sort_unstable();
        v[(v.len() - 1) / 2]
    }

    /// Actuator messages for `t_us` in `bytes`.
    fn actuators_at(bytes: &[u8], t_us: u64) -> u32 {
        let mut n = 0;
        FrameParser::new().push(bytes, |f| {
            if f.decode::<HilActuatorControls>()
                .is_some_and(|a| a.time_usec == t_us)
            {
                n += 1;
            }
        });
        n
    }

    /// Per-tick SysTick counts of one run: the cycle, the framing, the encoding.
    struct Samples {
        cycle: [u32; TICKS],
        decode: [u32; TICKS],
        encode: [u32; TICKS],
    }

    /// The set-up and [`TICKS`] ticks of the scenario with `n` obstacles, from a fresh
    /// firmware, printing the run's figures.
    fn fly(fw: &mut Firmware, sim: &mut Scenario, s: &mut Samples, scratch: &mut Outbox, n: usize) {
        *fw = Firmware::new();
        *sim = Scenario::new(n);

        let mut setup_stack = None;
        let mut setup_counts = 0u32;
        for step in 0..SETUP_STEPS {
            let (d, now_us) = sim.setup(step);
            let m = measure(fw, d, now_us);
            setup_stack = deepest(setup_stack, m.stack_bytes);
            setup_counts = setup_counts.max(m.counts);
            fw.clear_sent();
        }
        put_stack(n, "setup_stack_bytes", setup_stack);
        put(n, "setup_counts_max", setup_counts);
        put(n, "armed", u8::from(fw.autopilot().commander().armed));

        let mut flying_stack = None;
        let (mut actuators, mut filter_active, mut ticks) = (0u32, 0u32, 0u32);
        let mut table_min = u32::MAX;
        let mut datagram_bytes = 0;
        for k in 0..TICKS {
            let (d, t_us) = sim.tick(k as u32);
            datagram_bytes = d.len();
            let m = measure(fw, d, t_us);
            ticks += m.cycle.ticks;
            filter_active += u32::from(m.cycle.diag.is_some_and(|d| d.filter_active));
            actuators += actuators_at(fw.sent(), t_us);
            fw.clear_sent();
            s.cycle[k] = m.counts;
            s.decode[k] = clock::counted(|| frame_count(d)).1;
            let diag = m.cycle.diag.unwrap_or_default();
            s.encode[k] = clock::counted(|| encode_replies(scratch, &diag, &[0.5; 16], t_us)).1;
            scratch.clear();
            if k == 0 {
                put_stack(n, "engage_stack_bytes", Some(m.stack_bytes));
                put(n, "engage_counts", m.counts);
            } else {
                flying_stack = deepest(flying_stack, m.stack_bytes);
                table_min = table_min.min(m.cycle.diag.map_or(0, |d| d.obstacles));
            }
        }
        put_stack(n, "flying_stack_bytes", flying_stack);
        put(n, "ticks", ticks);
        put(n, "actuator_frames", actuators);
        put(n, "filter_active_ticks", filter_active);
        put(n, "table_obstacles_min", table_min);
        put(n, "datagram_bytes", datagram_bytes);
        let flying = &mut s.cycle[1..];
        flying.sort_unstable();
        let q = |p: usize| flying[(flying.len() - 1) * p / 100];
        put(n, "flying_counts_min", q(0));
        put(n, "flying_counts_median", q(50));
        put(n, "flying_counts_p99", q(99));
        put(n, "flying_counts_max", q(100));
        put(n, "flying_decode_counts_median", median(&mut s.decode[1..]));
        put(n, "flying_encode_counts_median", median(&mut s.encode[1..]));
    }

    #[entry]
    fn main() -> ! {
        let cp = cortex_m::Peripherals::take().expect("taken once");
        clock::start(cp.SYST);
        let fw = cortex_m::singleton!(: Firmware = Firmware::new()).expect("taken once");
        let sim = cortex_m::singleton!(: Scenario = Scenario::new(0)).expect("taken once");
        let samples = cortex_m::singleton!(: Samples = Samples {
            cycle: [0; TICKS],
            decode: [0; TICKS],
            encode: [0; TICKS],
        })
        .expect("taken once");
        let scratch = cortex_m::singleton!(: Outbox = Outbox::default()).expect("taken once");

        hprintln!("cbfly-stack paint_bytes={}", paint::PAINT_BYTES);
        hprintln!(
            "cbfly-stack calibration_instructions={}",
            clock::CALIBRATION_INSTRUCTIONS
        );
        hprintln!("cbfly-stack calibration_counts={}", clock::calibrate());
        for n in OBSTACLE_COUNTS {
            fly(fw, sim, samples, scratch, n);
        }
        hprintln!("cbfly-stack done=1");
        debug::exit(debug::EXIT_SUCCESS);
        loop {
            cortex_m::asm::wfi();
        }
    }
}

#[cfg(not(target_os = "none"))]
fn main() {}
