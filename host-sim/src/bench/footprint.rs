//! Footprint on thumbv7em-none-eabihf (docs/benchmarks.md): the firmware's flash, static RAM
//! and worst-case stack on the Cortex-M4F, and the instructions its cycle executes there.
//!
//! Method. `firmware/bench-mcu` links the firmware's lockstep cycle over the simulator link
//! (every MAVLink frame decoded, the autopilot, the tick, the replies encoded, the
//! housekeeping) into two bare-metal images with cortex-m-rt and no heap:
//!
//! - `cbfly-footprint` holds only the cycle, fed from an opaque receive buffer; its ELF
//!   section headers ([`elf`]) give flash (allocated sections with contents: the vector
//!   table, `.text`, `.rodata`, `.data`'s load image) and static RAM (allocated writable
//!   sections: `.data`, `.bss`, `.uninit`; the stack is not a section). Its symbol table
//!   splits the flash by crate ([`symbols`]).
//! - `cbfly-stack` runs the DFL quadrotor's set-up and 600 ticks with 8 obstacles under QEMU
//!   (`mps2-an386`, a Cortex-M4 with FPU), paints the stack before each cycle and finds the
//!   deepest overwritten word after it, and counts instructions with SysTick under
//!   `-icount shift=0` ([`qemu`]).
//!
//! `cbfly-link-check`, the control core alone, is sized beside it. The images are built with
//! cargo from the checkout first ([`image`]; a no-op when up to date). No figure depends on
//! the machine: the sizes are the linker's and QEMU's count is deterministic.

use std::fmt::Write as _;
use std::time::Duration;

use serde_json::json;

use super::stats::fmt;
use super::{Chart, Ctx, SectionReport};

pub mod elf;
pub mod image;
pub mod qemu;
pub mod symbols;

use elf::Elf;
use qemu::{McuRun, QemuError};

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "flash_bytes",
    "ram_bytes",
    "tick_stack_bytes",
    "flying_tick_stack_bytes",
    "setup_stack_bytes",
    "core_flash_bytes",
    "m4_tick_instructions_8",
    "m4_engage_instructions_8",
];

/// The core-only image's `.text` when it was first measured (docs/benchmarks.md before this
/// section) \[bytes\].
const CORE_TEXT_FIRST_BYTES: u64 = 37_548;
/// A clock for scale: instructions at one per cycle at this rate \[Hz\] (STM32F405/F407).
const SCALE_CLOCK_HZ: f64 = 168e6;
/// The tick period of the default `COM_RATE_HZ` \[µs\].
const TICK_PERIOD_US: f64 = 1_000.0;
/// QEMU is given this long \[s\].
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let mut r = SectionReport {
        commands: commands(),
        ..Default::default()
    };
    let Some(repo) = ctx.repo_root() else {
        return Ok(not_measured(
            r,
            "not run from a checkout: no images to build",
        ));
    };
    ctx.progress(&format!("building the images: {}", image::command_line()));
    let (elfs, note) = match image::build(&repo) {
        Ok(v) => v,
        Err(e) => return Ok(not_measured(r, &e)),
    };
    let read = |name: &str| -> Result<Option<Elf>, String> {
        match elfs.get(name) {
            None => Ok(None),
            Some(p) => {
                let bytes =
                    std::fs::read(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
                Elf::parse(&bytes)
                    .map(Some)
                    .map_err(|e| format!("{}: {e}", p.display()))
            }
        }
    };
    let firmware = read(image::FOOTPRINT)?.ok_or("no cbfly-footprint image")?;
    let core = read(image::CORE)?;
    let measuring = read(image::STACK)?;
    let components = symbols::flash_by_component(&firmware);

    let mcu = match elfs.get(image::STACK) {
        Some(p) => {
            ctx.progress(&format!(
                "running {} under {} (mps2-an386, -icount shift=0)",
                image::STACK,
                qemu::QEMU
            ));
            match qemu::run(p, QEMU_TIMEOUT) {
                Ok(lines) => Ok((McuRun::from_lines(&lines)?, lines)),
                Err(QemuError::Missing) => Err(format!(
                    "{} is not installed (Debian: `apt-get install qemu-system-arm`)",
                    qemu::QEMU
                )),
                Err(QemuError::Failed(e)) => return Err(e),
            }
        }
        None => Err("no cbfly-stack image".into()),
    };
    let run_ref = mcu.as_ref().ok().map(|(m, _)| m);
    if let Some(m) = run_ref {
        check_run(m)?;
    }

    r.figure("flash_bytes", Some(firmware.flash_bytes() as f64));
    r.figure("ram_bytes", Some(firmware.ram_bytes() as f64));
    r.figure(
        "tick_stack_bytes",
        run_ref.and_then(McuRun::tick_stack_bytes).map(|b| b as f64),
    );
    r.figure(
        "flying_tick_stack_bytes",
        run_ref.and_then(|m| m.flying_stack_bytes).map(|b| b as f64),
    );
    r.figure(
        "setup_stack_bytes",
        run_ref.and_then(|m| m.setup_stack_bytes).map(|b| b as f64),
    );
    r.figure(
        "core_flash_bytes",
        core.as_ref().map(|c| c.flash_bytes() as f64),
    );
    r.figure(
        "m4_tick_instructions_8",
        run_ref.map(|m| m.flying_instructions[1]),
    );
    r.figure(
        "m4_engage_instructions_8",
        run_ref.map(|m| m.engage_instructions),
    );

    r.markdown = markdown(
        &firmware,
        core.as_ref(),
        measuring.as_ref(),
        &components,
        mcu.as_ref().map(|(m, _)| m),
        note.as_deref(),
    );
    r.charts.push(Chart::Bars {
        file: "bench-flash-by-component.png".into(),
        title: "Firmware flash on thumbv7em-none-eabihf, by crate".into(),
        value_label: "flash [bytes]".into(),
        bars: components
            .iter()
            .map(|(c, b)| (c.clone(), Some(*b as f64)))
            .collect(),
        log: false,
    });
    r.data = json!({
        "images": elfs.iter().map(|(n, p)| (n.clone(), json!(p))).collect::<serde_json::Map<_, _>>(),
        "build_note": note,
        "sections": {
            image::FOOTPRINT: firmware.memory_sections(),
            image::CORE: core.as_ref().map(Elf::memory_sections),
            image::STACK: measuring.as_ref().map(Elf::memory_sections),
        },
        "flash_by_component": components,
        "mcu": match &mcu {
            Ok((m, lines)) => json!({ "run": m, "lines": lines }),
            Err(e) => json!({ "not_measured": e }),
        },
    });
    Ok(r)
}

/// A run that did not do what it measures is a broken benchmark.
fn check_run(m: &McuRun) -> Result<(), String> {
    if !m.armed || m.ticks == 0 || m.actuator_frames != m.ticks {
        return Err(format!(
            "the measured run did not fly: armed {}, {} ticks, {} actuator messages",
            m.armed, m.ticks, m.actuator_frames
        ));
    }
    Ok(())
}

fn not_measured(mut r: SectionReport, why: &str) -> SectionReport {
    for f in FIGURES {
        r.figure(*f, None);
    }
    r.markdown = format!(
        "**Not measured in this run**: {why}.\n\n{}",
        method_paragraphs(None)
    );
    r.data = json!({ "not_measured": why });
    r
}

fn commands() -> Vec<String> {
    let release = format!("target/{}/release", image::TARGET);
    vec![
        image::command_line(),
        format!(
            "size -A {release}/{} {release}/{}",
            image::FOOTPRINT,
            image::CORE
        ),
        format!(
            "{} {} -kernel {release}/{}",
            qemu::QEMU,
            qemu::QEMU_ARGS.join(" "),
            image::STACK
        ),
        "cargo run --release -p cbfly-sim -- bench --only footprint".into(),
    ]
}

/// The method, with the painted region's size when a run reported it.
fn method_paragraphs(paint_bytes: Option<u64>) -> String {
    let paint = paint_bytes.map_or("a region".into(), |b| format!("{} KiB", b / 1024));
    format!(
        "**What is linked.** `firmware/bench-mcu` links the firmware's lockstep cycle over the \
         simulator link, as `cbfly-fw` runs it in lockstep without client links \
         (`--no-clients`, as `cbfly-sim run` starts it): the datagram's MAVLink frames framed \
         and decoded, each handed to the autopilot (parameters, commands, mission protocol, \
         obstacle table, commander), the tick on each HIL_SENSOR (reference and governor, \
         barrier filter, DFL, mixer, land detector), the diagnostics and HIL_ACTUATOR_CONTROLS \
         encoded, then the heartbeat, the protocol poll and the events. It runs on cortex-m-rt \
         with no heap; the firmware's state is a static. The client links' telemetry streams \
         are not linked.\n\n\
         **Flash and static RAM** are read from the ELF section headers of `{fp}`, which holds \
         the cycle alone, fed from a receive buffer the optimiser cannot see through \
         (`black_box`), so no path is folded away. Flash is every allocated section with \
         contents: the vector table, `.text`, `.rodata` and `.data`'s load image. Static RAM \
         is every allocated writable section: `.data`, `.bss`, `.uninit`. The stack is not a \
         section (cortex-m-rt starts it at the top of RAM): it is measured apart.\n\n\
         **Stack and instructions** come from `{st}`, the same cycle plus the measurement, run \
         under QEMU's `mps2-an386` (a Cortex-M4 with FPU). The scenario has no plant: the \
         DFL quadrotor of the default parameters (`CBF_AIRFRAME` 3) is armed in AUTO.MISSION \
         and its reported state moves along the default helix (radius 2 m, 0.5 rad/s, \
         climbing 0.5 m/s), level, whatever the firmware commands, towards 8 obstacle spheres \
         placed on its path, reported every tick with ODOMETRY and HIL_SENSOR. So the run is \
         the same everywhere and the vehicle keeps closing on the first sphere: the filter \
         acts on part of the run. Before each cycle the image fills {paint} of stack \
         below the stack pointer with a pattern; after it, the lowest word no longer holding \
         the pattern gives the cycle's deepest stack, from the stack pointer at the call \
         (to a word). Under `-icount shift=0` QEMU's virtual clock advances 1 ns per \
         instruction and SysTick counts on it, so SysTick intervals are instruction counts \
         (the image calibrates counts to instructions on a loop of known length). In flight the image also times apart, on the same datagram and replies, \
         the framing (the parser's scan and CRC checks, no message read) and the encoding of \
         the tick's two replies.",
        fp = image::FOOTPRINT,
        st = image::STACK,
    )
}

fn bytes(v: u64) -> String {
    fmt(Some(v as f64), 0)
}

fn opt_bytes(v: Option<u64>) -> String {
    v.map_or("beyond the painted region".into(), |b| {
        format!("{} B", bytes(b))
    })
}

/// `n` instructions as time at [`SCALE_CLOCK_HZ`] \[µs\].
fn at_scale_us(n: f64) -> f64 {
    n / SCALE_CLOCK_HZ * 1e6
}

fn markdown(
    firmware: &Elf,
    core: Option<&Elf>,
    measuring: Option<&Elf>,
    components: &[(String, u64)],
    mcu: Result<&McuRun, &String>,
    note: Option<&str>,
) -> String {
    let mut md = String::new();
    if let Some(n) = note {
        let _ = writeln!(md, "**Note**: {n}.\n");
    }
    let flash = firmware.flash_bytes();
    let ram = firmware.ram_bytes();
    let _ = writeln!(
        md,
        "The firmware's cycle takes **{} B of flash** (`flash_bytes`) and **{} B of static \
         RAM** (`ram_bytes`, the stack not included) on thumbv7em-none-eabihf, release \
         profile (`opt-level = 3`, fat LTO, one codegen unit). `.data` is {} B, so flash holds \
         no load image beyond the code and constants.\n",
        bytes(flash),
        bytes(ram),
        bytes(u64::from(firmware.section_size(".data"))),
    );
    let _ = writeln!(
        md,
        "| image | vector table | .text | .rodata | .data | .bss | flash | static RAM |\n\
         |---|--:|--:|--:|--:|--:|--:|--:|"
    );
    let mut row = |label: &str, e: &Elf| {
        let s = |n: &str| bytes(u64::from(e.section_size(n)));
        let _ = writeln!(
            md,
            "| {label} | {} | {} | {} | {} | {} | {} | {} |",
            s(".vector_table"),
            s(".text"),
            s(".rodata"),
            s(".data"),
            s(".bss"),
            bytes(e.flash_bytes()),
            bytes(e.ram_bytes())
        );
    };
    row(
        &format!("firmware cycle (`{}`)", image::FOOTPRINT),
        firmware,
    );
    if let Some(c) = core {
        row(&format!("control core alone (`{}`)", image::CORE), c);
    }
    if let Some(m) = measuring {
        row(&format!("measuring image (`{}`)", image::STACK), m);
    }
    md.push('\n');
    if let Some(c) = core {
        let core_flash = c.flash_bytes();
        let _ = writeln!(
            md,
            "The control core alone (`{}`: every `f32` path of cbfly-core, no runtime, no \
             link) is {} B of flash (`core_flash_bytes`; its `.text` was {} B when first \
             measured, and is {} B now). The firmware is {:.1}× that: the rest is the \
             autopilot, the MAVLink codec and what they pull in. By the crate of each linked \
             symbol (fat LTO inlines across crates: a function counts for the crate of the \
             function it was inlined into):\n",
            image::CORE,
            bytes(core_flash),
            bytes(CORE_TEXT_FIRST_BYTES),
            bytes(u64::from(c.section_size(".text"))),
            flash as f64 / core_flash.max(1) as f64,
        );
    }
    let _ = writeln!(md, "| component | flash | share |\n|---|--:|--:|");
    for (c, b) in components {
        let _ = writeln!(
            md,
            "| {c} | {} B | {:.1} % |",
            bytes(*b),
            100.0 * *b as f64 / flash.max(1) as f64
        );
    }
    md.push('\n');

    match mcu {
        Ok(m) => mcu_markdown(&mut md, m),
        Err(e) => {
            let _ = writeln!(
                md,
                "**Stack and instructions not measured in this run**: {e}.\n"
            );
        }
    }
    md.push_str(&method_paragraphs(mcu.ok().map(|m| m.paint_bytes)));
    md.push('\n');
    md
}

fn mcu_markdown(md: &mut String, m: &McuRun) {
    let flying_ticks = m.ticks.saturating_sub(1);
    let _ = writeln!(
        md,
        "**Stack.** The deepest tick needs **{}** of stack (`tick_stack_bytes`): the first \
         tick, which engages the controller (builds it and certifies the filter over the \
         obstacle classes). Once engaged, a tick needs {} (`flying_tick_stack_bytes`), over \
         {} ticks of which {} had the filter active; every tick answered with its \
         HIL_ACTUATOR_CONTROLS ({} of {}). The set-up cycles, whose poll runs the pre-arm \
         check and which handle ARM, need {} (`setup_stack_bytes`). The firmware's RAM is \
         therefore its static RAM plus the largest of these.\n",
        opt_bytes(m.tick_stack_bytes()),
        opt_bytes(m.flying_stack_bytes),
        flying_ticks,
        m.filter_active_ticks,
        m.actuator_frames,
        m.ticks,
        opt_bytes(m.setup_stack_bytes),
    );
    let _ = writeln!(
        md,
        "| cycle | deepest stack | instructions | at {:.0} MHz, 1 instruction a cycle |\n\
         |---|--:|--:|--:|",
        SCALE_CLOCK_HZ / 1e6
    );
    let ins = |n: f64| fmt(Some(n), 0);
    let us = |n: f64| {
        let t = at_scale_us(n);
        if t >= 10_000.0 {
            format!("{} ms", fmt(Some(t / 1e3), 0))
        } else {
            format!("{} µs", fmt(Some(t), 1))
        }
    };
    let stack_cell = |v: Option<u64>| v.map_or("—".into(), |b| format!("{} B", bytes(b)));
    let _ = writeln!(
        md,
        "| set-up (pre-arm check; ARM, AUTO.MISSION), the longest | {} | {} | {} |",
        stack_cell(m.setup_stack_bytes),
        ins(m.setup_instructions_max),
        us(m.setup_instructions_max)
    );
    let _ = writeln!(
        md,
        "| first tick (engages the controller) | {} | {} | {} |",
        stack_cell(m.engage_stack_bytes),
        ins(m.engage_instructions),
        us(m.engage_instructions)
    );
    let [min, median, p99, max] = m.flying_instructions;
    let _ = writeln!(
        md,
        "| tick in flight, median (`m4_tick_instructions_8`) | {} | {} | {} |",
        stack_cell(m.flying_stack_bytes),
        ins(median),
        us(median)
    );
    let _ = writeln!(
        md,
        "| tick in flight, min / p99 / max | | {} / {} / {} | {} |",
        ins(min),
        ins(p99),
        ins(max),
        us(max)
    );
    let rest = median - m.decode_instructions_median - m.encode_instructions_median;
    let _ = writeln!(
        md,
        "| — of which framing the datagram (parser, CRC) | | {} | {} |",
        ins(m.decode_instructions_median),
        us(m.decode_instructions_median)
    );
    let _ = writeln!(
        md,
        "| — of which encoding the two replies | | {} | {} |",
        ins(m.encode_instructions_median),
        us(m.encode_instructions_median)
    );
    let _ = writeln!(
        md,
        "| — the rest: messages read, autopilot, control step, housekeeping | | {} | {} |\n",
        ins(rest),
        us(rest)
    );
    let share = |n: f64| 100.0 * n / median.max(1.0);
    let _ = writeln!(
        md,
        "**Instructions.** A tick in flight with 8 obstacles executes {} instructions \
         (median; SysTick resolution {:.0} instructions): at least {} at {:.0} MHz, {:.0} % of \
         the 1 kHz period even at one instruction a cycle (the Cortex-M4 takes more: loads, \
         branches, FPU divides and square roots take 2–14 cycles, and flash adds wait \
         states). Framing the datagram takes {:.0} % of it and encoding the replies {:.0} %; \
         the rest ({:.0} %) is the autopilot and the control step. The first tick costs \
         {} instructions, {}× a tick in flight: the certification that engaging runs \
         inside the tick would take {} at {:.0} MHz, {:.0} periods of 1 kHz. The set-up's \
         pre-arm check is larger still. On a microcontroller both belong outside the \
         periodic tick.\n",
        ins(median),
        m.instructions_per_count,
        us(median),
        SCALE_CLOCK_HZ / 1e6,
        at_scale_us(median) / TICK_PERIOD_US * 100.0,
        share(m.decode_instructions_median),
        share(m.encode_instructions_median),
        share(rest),
        ins(m.engage_instructions),
        fmt(Some(m.engage_instructions / median.max(1.0)), 0),
        us(m.engage_instructions),
        SCALE_CLOCK_HZ / 1e6,
        at_scale_us(m.engage_instructions) / TICK_PERIOD_US,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_figure_is_reported_when_nothing_could_be_measured() {
        let r = not_measured(SectionReport::default(), "no cargo");
        let names: Vec<&str> = r.figures.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, FIGURES);
        assert!(r.figures.iter().all(|(_, v)| v.is_none()));
        assert!(r.markdown.contains("no cargo"));
    }

    #[test]
    fn a_run_that_did_not_fly_is_an_error() {
        let good = McuRun {
            armed: true,
            ticks: 600,
            actuator_frames: 600,
            ..Default::default()
        };
        assert!(check_run(&good).is_ok());
        assert!(check_run(&McuRun {
            actuator_frames: 599,
            ..good.clone()
        })
        .is_err());
        assert!(check_run(&McuRun {
            armed: false,
            ..good
        })
        .is_err());
    }

    #[test]
    fn the_page_tells_the_sizes_and_the_missing_stack() {
        let elf = Elf::parse(&elf::tests::tiny_elf()).unwrap();
        let comps = symbols::flash_by_component(&elf);
        let why = "qemu-system-arm is not installed".to_string();
        let md = markdown(&elf, Some(&elf), None, &comps, Err(&why), None);
        assert!(md.contains("**112 B of flash**"), "{md}");
        assert!(md.contains("**312 B of static RAM**"));
        assert!(md.contains("| cbfly-core | 40 B | 35.7 % |"));
        assert!(md.contains("not measured in this run**: qemu-system-arm is not installed"));
    }
}
