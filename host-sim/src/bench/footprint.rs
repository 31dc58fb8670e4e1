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
//! - `cbfly-stack` runs the DFL quadrotor's set-up and 600 ticks under QEMU (`mps2-an386`, a
//!   Cortex-M4 with FPU) three times, with 1, 8 and 32 obstacles, each from a fresh firmware;
//!   it paints the stack before each cycle and finds the deepest overwritten word after it,
//!   and counts instructions with SysTick under `-icount shift=0` ([`qemu`]).
//!
//! From these: the worst-case stack (the deepest cycle of any run) and the RAM with it, the
//! instructions per tick in flight by obstacle count, split into framing, encoding and the
//! rest, the loop rate a 168 MHz Cortex-M4F would sustain at one instruction a cycle (an
//! upper bound), and the goals with their gaps ([`goals`]). `cbfly-link-check`, the control
//! core alone, is sized beside it. The images are built with cargo from the checkout first
//! ([`image`]; a no-op when up to date). No figure depends on the machine: the sizes are the
//! linker's and QEMU's count is deterministic.

use std::fmt::Write as _;
use std::time::Duration;

use serde_json::json;

use super::stats::fmt;
use super::{Chart, Ctx, SectionReport};

pub mod elf;
pub mod goals;
pub mod image;
pub mod qemu;
pub mod symbols;

use elf::Elf;
use goals::GoalRow;
use qemu::{McuRun, ObstacleRun, QemuError};

/// The figures this section reports. `…_N`: with N obstacles.
pub const FIGURES: &[&str] = &[
    "flash_bytes",
    "ram_bytes",
    "worst_stack_bytes",
    "ram_with_stack_bytes",
    "tick_stack_bytes",
    "flying_tick_stack_bytes",
    "setup_stack_bytes",
    "core_flash_bytes",
    "mcu_flash_bytes",
    "mcu_ram_bytes",
    "mcu_ram_with_stack_bytes",
    "m4_tick_instructions_1",
    "m4_tick_instructions_8",
    "m4_tick_instructions_32",
    "m4_tick_instructions_max_1",
    "m4_tick_instructions_max_8",
    "m4_tick_instructions_max_32",
    "m4_loop_rate_hz_168mhz_1",
    "m4_loop_rate_hz_168mhz_8",
    "m4_loop_rate_hz_168mhz_32",
    "m4_engage_instructions_8",
];

/// The obstacle counts `cbfly-stack` runs (firmware/bench-mcu's `scenario::OBSTACLE_COUNTS`).
pub const OBSTACLE_COUNTS: [u64; 3] = [1, 8, 32];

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
    let flying = read(image::FLYING)?;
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

    r.figures = figures(&firmware, core.as_ref(), flying.as_ref(), run_ref);
    let goal_rows = goals::evaluate(&r.figures);
    for line in goals::lines(&goal_rows) {
        ctx.progress(&line);
    }
    for line in run_ref.map(rate_lines).unwrap_or_default() {
        ctx.progress(&line);
    }

    r.markdown = markdown(
        &Images {
            firmware: &firmware,
            core: core.as_ref(),
            measuring: measuring.as_ref(),
            flying: flying.as_ref(),
        },
        &components,
        mcu.as_ref().map(|(m, _)| m),
        &goal_rows,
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
        "goals": goal_rows.iter().map(|g| json!({
            "figure": g.goal.figure,
            "limit": g.goal.limit,
            "gap": g.gap,
            "met": g.gap.map(|g| g.met()),
        })).collect::<Vec<_>>(),
        "mcu": match &mcu {
            Ok((m, lines)) => json!({ "run": m, "lines": lines }),
            Err(e) => json!({ "not_measured": e }),
        },
    });
    Ok(r)
}

/// Every figure of [`FIGURES`], in its order: the sizes from the ELF files, the rest from
/// the run when there is one (`None` otherwise).
fn figures(
    firmware: &Elf,
    core: Option<&Elf>,
    flying: Option<&Elf>,
    m: Option<&McuRun>,
) -> Vec<(String, Option<f64>)> {
    let b = |v: Option<u64>| v.map(|b| b as f64);
    let worst = m.and_then(McuRun::worst_stack_bytes);
    let by_count = |name: &str, f: &dyn Fn(&ObstacleRun) -> Option<f64>| {
        OBSTACLE_COUNTS.map(|n| {
            (
                format!("{name}_{n}"),
                m.and_then(|m| m.with_obstacles(n)).and_then(f),
            )
        })
    };
    let mut out = vec![
        ("flash_bytes".into(), Some(firmware.flash_bytes() as f64)),
        ("ram_bytes".into(), Some(firmware.ram_bytes() as f64)),
        ("worst_stack_bytes".into(), b(worst)),
        (
            "ram_with_stack_bytes".into(),
            b(worst.map(|s| firmware.ram_bytes() + s)),
        ),
        (
            "tick_stack_bytes".into(),
            b(m.and_then(McuRun::tick_stack_bytes)),
        ),
        (
            "flying_tick_stack_bytes".into(),
            b(m.and_then(McuRun::flying_stack_bytes)),
        ),
        (
            "setup_stack_bytes".into(),
            b(m.and_then(McuRun::setup_stack_bytes)),
        ),
        ("core_flash_bytes".into(), b(core.map(Elf::flash_bytes))),
        ("mcu_flash_bytes".into(), b(flying.map(Elf::flash_bytes))),
        ("mcu_ram_bytes".into(), b(flying.map(Elf::ram_bytes))),
        (
            "mcu_ram_with_stack_bytes".into(),
            b(flying.zip(worst).map(|(f, s)| f.ram_bytes() + s)),
        ),
    ];
    out.extend(by_count("m4_tick_instructions", &|r| {
        Some(r.median_instructions())
    }));
    out.extend(by_count("m4_tick_instructions_max", &|r| {
        Some(r.max_instructions())
    }));
    out.extend(by_count("m4_loop_rate_hz_168mhz", &|r| {
        goals::loop_rate_hz(SCALE_CLOCK_HZ, r.max_instructions())
    }));
    out.push((
        "m4_engage_instructions_8".into(),
        m.and_then(|m| m.with_obstacles(8))
            .map(|r| r.engage_instructions),
    ));
    out.into_iter()
        .map(|(k, v)| (k, v.filter(|v| v.is_finite())))
        .collect()
}

/// The instructions and the loop rate per obstacle count, for the progress output.
fn rate_lines(m: &McuRun) -> Vec<String> {
    m.runs
        .iter()
        .map(|r| {
            format!(
                "{} obstacle{}: a tick in flight {} instructions (median; max {}), at most {} Hz \
                 at {:.0} MHz (one instruction a cycle, the longest tick)",
                r.obstacles,
                if r.obstacles == 1 { "" } else { "s" },
                fmt(Some(r.median_instructions()), 0),
                fmt(Some(r.max_instructions()), 0),
                fmt(goals::loop_rate_hz(SCALE_CLOCK_HZ, r.max_instructions()), 0),
                SCALE_CLOCK_HZ / 1e6
            )
        })
        .collect()
}

/// A run that did not do what it measures is a broken benchmark: every count of
/// [`OBSTACLE_COUNTS`] run, armed, every tick answered, every sphere in the table.
fn check_run(m: &McuRun) -> Result<(), String> {
    let counts: Vec<u64> = m.runs.iter().map(|r| r.obstacles).collect();
    if counts != OBSTACLE_COUNTS {
        return Err(format!(
            "the image ran obstacle counts {counts:?}, the bench reports {OBSTACLE_COUNTS:?}"
        ));
    }
    for r in &m.runs {
        if !r.armed
            || r.ticks == 0
            || r.actuator_frames != r.ticks
            || r.table_obstacles_min != r.obstacles
        {
            return Err(format!(
                "the measured run with {} obstacles did not fly: armed {}, {} ticks, {} \
                 actuator messages, at least {} obstacles in the table",
                r.obstacles, r.armed, r.ticks, r.actuator_frames, r.table_obstacles_min
            ));
        }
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
        // --no-doc: a run of one section would otherwise rewrite docs/benchmarks.md with it
        // alone.
        "cargo run --release -p cbfly-sim -- bench --only footprint --no-doc".into(),
    ]
}

/// The method, with the painted region's size when a run reported it.
fn method_paragraphs(paint_bytes: Option<u64>) -> String {
    let paint = paint_bytes.map_or("a region".into(), |b| format!("{} KiB", b / 1024));
    let counts = OBSTACLE_COUNTS.map(|n| n.to_string()).join(", ");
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
         climbing 0.5 m/s), level, whatever the firmware commands, towards obstacle spheres \
         reported every tick with ODOMETRY and HIL_SENSOR: {counts} of them, one run each \
         from a fresh firmware. They lie in layers of 8 on the helix's circle ahead of it, \
         the layers 3 m apart upwards; every count has the first sphere, the one the vehicle \
         closes on, and the filter acts on the same part of each run, so the counts differ in \
         the reports decoded and the barriers evaluated, not in what the filter does. The run \
         is the same everywhere. Before each cycle the image fills {paint} of stack below the \
         stack pointer with a pattern; after it, the lowest word no longer holding the \
         pattern gives the cycle's deepest stack, from the stack pointer at the call (to a \
         word). Under `-icount shift=0` QEMU's virtual clock advances 1 ns per instruction \
         and SysTick counts on it, so SysTick intervals are instruction counts (the image \
         calibrates counts to instructions on a loop of known length). In flight the image \
         also times apart, on the same datagram and replies, the framing (the parser's scan \
         and CRC checks, no message read) and the encoding of the tick's two replies.\n\n\
         **Loop rates** are the {clock:.0} MHz clock over the longest tick in flight's \
         instructions: the rate at which every measured tick fits its period if each \
         instruction took one cycle. That is an upper bound: QEMU counts instructions, not \
         cycles, and a Cortex-M4 takes 2–14 cycles for loads, branches, divides and square \
         roots, and more with flash wait states; nor is the link's driver (UART, DMA \
         interrupts) counted.",
        fp = image::FOOTPRINT,
        st = image::STACK,
        clock = SCALE_CLOCK_HZ / 1e6,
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

/// `n` instructions as time at [`SCALE_CLOCK_HZ`], in µs or ms.
fn at_scale(n: f64) -> String {
    let t = at_scale_us(n);
    if t >= 10_000.0 {
        format!("{} ms", fmt(Some(t / 1e3), 0))
    } else {
        format!("{} µs", fmt(Some(t), 1))
    }
}

fn ins(n: f64) -> String {
    fmt(Some(n), 0)
}

/// The ELF files sized: the firmware cycle, and those that were built.
struct Images<'a> {
    firmware: &'a Elf,
    core: Option<&'a Elf>,
    measuring: Option<&'a Elf>,
    flying: Option<&'a Elf>,
}

fn markdown(
    images: &Images,
    components: &[(String, u64)],
    mcu: Result<&McuRun, &String>,
    goal_rows: &[GoalRow],
    note: Option<&str>,
) -> String {
    let Images {
        firmware,
        core,
        measuring,
        flying,
    } = *images;
    let mut md = String::new();
    if let Some(n) = note {
        let _ = writeln!(md, "**Note**: {n}.\n");
    }
    let flash = firmware.flash_bytes();
    let ram = firmware.ram_bytes();
    let _ = writeln!(
        md,
        "**Goals.** The firmware on a microcontroller is held to flash ≤ 128 KiB, RAM (static \
         RAM and the worst-case stack) ≤ 32 KiB, and a tick in flight with 8 obstacles under \
         10,000 instructions. Against this run (the gap: over or under the limit, and the \
         figure as a multiple of it):\n"
    );
    md.push_str(&goals::markdown(goal_rows));
    md.push('\n');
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
    if let Some(f) = flying {
        row(
            &format!(
                "flying image (`{}`: the cycle, the client links and signing, the UART driver and the \
                 rings of its three UARTs, SysTick)",
                image::FLYING
            ),
            f,
        );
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
        Ok(m) => mcu_markdown(&mut md, m, ram),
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

/// A cycle's deepest stack in a run \[bytes\].
type StackOf = fn(&ObstacleRun) -> Option<u64>;
/// A cycle's instructions in a run.
type InstructionsOf = fn(&ObstacleRun) -> f64;

fn mcu_markdown(md: &mut String, m: &McuRun, static_ram: u64) {
    let counts = m
        .runs
        .iter()
        .map(|r| r.obstacles.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let flying_ticks: u64 = m.runs.iter().map(|r| r.ticks.saturating_sub(1)).sum();
    let active: Vec<String> = m
        .runs
        .iter()
        .map(|r| r.filter_active_ticks.to_string())
        .collect();
    let answered: u64 = m.runs.iter().map(|r| r.actuator_frames).sum();
    let ticks: u64 = m.runs.iter().map(|r| r.ticks).sum();
    let worst = m.worst_stack_bytes();
    let _ = writeln!(
        md,
        "**Stack.** Over the runs with {counts} obstacles, the deepest tick needs **{}** of \
         stack (`tick_stack_bytes`): the first tick, which engages the controller (builds it \
         and certifies the filter over the obstacle classes). Once engaged, a tick needs {} \
         (`flying_tick_stack_bytes`), over {} ticks in flight, of which {} (by count) had the \
         filter active; every tick answered with its HIL_ACTUATOR_CONTROLS ({} of {}). The \
         set-up cycles, whose poll runs the pre-arm check and which handle ARM, need {} \
         (`setup_stack_bytes`). The worst-case stack is the largest of these, {} \
         (`worst_stack_bytes`), and the firmware's RAM its static RAM plus that: {} \
         (`ram_with_stack_bytes`). No interrupt handler is linked: on a board each interrupt \
         (the link's UART or DMA) adds an exception frame of 104 B with the FPU's registers, \
         and its handler's own frame, below the deepest cycle's.\n",
        opt_bytes(m.tick_stack_bytes()),
        opt_bytes(m.flying_stack_bytes()),
        fmt(Some(flying_ticks as f64), 0),
        active.join(" / "),
        fmt(Some(answered as f64), 0),
        fmt(Some(ticks as f64), 0),
        opt_bytes(m.setup_stack_bytes()),
        opt_bytes(worst),
        opt_bytes(worst.map(|w| w + static_ram)),
    );
    // One row per cycle, each cell the runs' figures in order ("7,688 / 7,688 / 7,688").
    let per_run =
        |f: &dyn Fn(&ObstacleRun) -> String| m.runs.iter().map(f).collect::<Vec<_>>().join(" / ");
    let stack_cell = |v: Option<u64>| v.map_or("—".into(), bytes);
    let slashed = per_run(&|r| r.obstacles.to_string());
    let eight = m.with_obstacles(8);
    let _ = writeln!(
        md,
        "| cycle | deepest stack [B], {slashed} obstacles | instructions, {slashed} obstacles \
         | at {:.0} MHz, 1 instruction a cycle, 8 obstacles |\n\
         |---|--:|--:|--:|",
        SCALE_CLOCK_HZ / 1e6
    );
    let rows: [(&str, StackOf, InstructionsOf); 3] = [
        (
            "set-up (pre-arm check; ARM, AUTO.MISSION), the longest",
            |r| r.setup_stack_bytes,
            |r| r.setup_instructions_max,
        ),
        (
            "first tick (engages the controller)",
            |r| r.engage_stack_bytes,
            |r| r.engage_instructions,
        ),
        (
            "tick in flight: the deepest stack, the median instructions",
            |r| r.flying_stack_bytes,
            ObstacleRun::median_instructions,
        ),
    ];
    for (label, stack, instructions) in rows {
        let _ = writeln!(
            md,
            "| {label} | {} | {} | {} |",
            per_run(&|r| stack_cell(stack(r))),
            per_run(&|r| ins(instructions(r))),
            eight.map_or("—".into(), |r| at_scale(instructions(r))),
        );
    }
    md.push('\n');

    let _ = writeln!(
        md,
        "**Instructions per tick in flight**, by obstacle count (SysTick resolution {:.0} \
         instructions; the split is of the medians, which need not be of one tick):\n",
        m.instructions_per_count
    );
    let _ = writeln!(
        md,
        "| obstacles | median (`m4_tick_instructions_N`) | p99 \
         | max (`m4_tick_instructions_max_N`) | framing (parser, CRC) | encoding the two replies | the rest: messages read, \
         autopilot, control step | at {clock:.0} MHz, median | loop rate at {clock:.0} MHz, \
         upper bound (`m4_loop_rate_hz_168mhz_N`) |\n\
         |--:|--:|--:|--:|--:|--:|--:|--:|--:|",
        clock = SCALE_CLOCK_HZ / 1e6
    );
    for r in &m.runs {
        let share = |n: f64| 100.0 * n / r.median_instructions().max(1.0);
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} ({:.0} %) | {} ({:.0} %) | {} ({:.0} %) | {} | {} Hz |",
            r.obstacles,
            ins(r.median_instructions()),
            ins(r.flying_instructions[2]),
            ins(r.max_instructions()),
            ins(r.decode_instructions_median),
            share(r.decode_instructions_median),
            ins(r.encode_instructions_median),
            share(r.encode_instructions_median),
            ins(r.rest_instructions_median()),
            share(r.rest_instructions_median()),
            at_scale(r.median_instructions()),
            fmt(goals::loop_rate_hz(SCALE_CLOCK_HZ, r.max_instructions()), 0),
        );
    }
    md.push('\n');

    let (Some(eight), Some(first), Some(last)) = (eight, m.runs.first(), m.runs.last()) else {
        return;
    };
    let median = eight.median_instructions();
    let goal = goals::TICK_GOAL_INSTRUCTIONS;
    let mut text = format!(
        "**Instructions.** A tick in flight with 8 obstacles executes {} instructions \
         (median; the longest {}): at least {} at {:.0} MHz, {:.0} % of the 1 kHz period \
         even at one instruction a cycle, so at most {} Hz with every tick fitting. Framing \
         the datagram takes {:.0} % of it and encoding the replies {:.0} %; the rest \
         ({:.0} %) is the messages read, the autopilot and the control step.",
        ins(median),
        ins(eight.max_instructions()),
        at_scale(median),
        SCALE_CLOCK_HZ / 1e6,
        at_scale_us(median) / TICK_PERIOD_US * 100.0,
        fmt(
            goals::loop_rate_hz(SCALE_CLOCK_HZ, eight.max_instructions()),
            0
        ),
        100.0 * eight.decode_instructions_median / median.max(1.0),
        100.0 * eight.encode_instructions_median / median.max(1.0),
        100.0 * eight.rest_instructions_median() / median.max(1.0),
    );
    if last.obstacles > first.obstacles {
        let per = |f: &dyn Fn(&ObstacleRun) -> f64| {
            (f(last) - f(first)) / (last.obstacles - first.obstacles) as f64
        };
        let per_tick = per(&|r| r.median_instructions());
        let per_framing = per(&|r| r.decode_instructions_median);
        let per_bytes = per(&|r| r.datagram_bytes as f64);
        let _ = write!(
            text,
            " From {} to {} obstacles each sphere adds {} instructions to the median tick, {} \
             of them ({:.0} %) framing its report ({:.0} B of MAVLink: {:.0} instructions a \
             byte for the scan and the CRC) and the rest reading it and evaluating its \
             barrier. With {} obstacle{} a tick already takes {} instructions, {:.2}× the {} \
             of the goal for 8.",
            first.obstacles,
            last.obstacles,
            ins(per_tick),
            ins(per_framing),
            100.0 * per_framing / per_tick.max(1.0),
            per_bytes,
            per_framing / per_bytes.max(1.0),
            first.obstacles,
            if first.obstacles == 1 { "" } else { "s" },
            ins(first.median_instructions()),
            first.median_instructions() / goal,
            ins(goal),
        );
    }
    let _ = write!(
        text,
        " The first tick costs {} instructions, {:.1}× a tick in flight ({} at {:.0} MHz, \
         {:.2} periods of 1 kHz). The set-up's pre-arm check is far larger, {} instructions \
         ({}): on a microcontroller it belongs outside the periodic tick.",
        ins(eight.engage_instructions),
        eight.engage_instructions / median.max(1.0),
        at_scale(eight.engage_instructions),
        SCALE_CLOCK_HZ / 1e6,
        at_scale_us(eight.engage_instructions) / TICK_PERIOD_US,
        ins(eight.setup_instructions_max),
        at_scale(eight.setup_instructions_max),
    );
    let _ = writeln!(md, "{text}\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obstacle_run(n: u64, median: f64) -> ObstacleRun {
        ObstacleRun {
            obstacles: n,
            setup_stack_bytes: Some(7_688),
            engage_stack_bytes: Some(7_416),
            flying_stack_bytes: Some(5_200 + n),
            setup_instructions_max: 259_403_240.0,
            engage_instructions: median + 10_000.0,
            flying_instructions: [median - 320.0, median, median + 80.0, median + 2_400.0],
            decode_instructions_median: 6_000.0 + 2_000.0 * n as f64,
            encode_instructions_median: 5_680.0,
            ticks: 600,
            actuator_frames: 600,
            filter_active_ticks: 385,
            table_obstacles_min: n,
            datagram_bytes: 360 + 40 * n,
            armed: true,
        }
    }

    fn mcu_run() -> McuRun {
        McuRun {
            paint_bytes: 49_152,
            instructions_per_count: 40.0,
            runs: OBSTACLE_COUNTS
                .iter()
                .map(|&n| obstacle_run(n, 20_000.0 + 2_400.0 * n as f64))
                .collect(),
        }
    }

    fn tiny() -> Elf {
        Elf::parse(&elf::tests::tiny_elf()).unwrap()
    }

    #[test]
    fn every_figure_is_reported_when_nothing_could_be_measured() {
        let r = not_measured(SectionReport::default(), "no cargo");
        let names: Vec<&str> = r.figures.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, FIGURES);
        assert!(r.figures.iter().all(|(_, v)| v.is_none()));
        assert!(r.markdown.contains("no cargo"));
    }

    #[test]
    fn the_figures_are_the_declared_names_in_order_from_the_run() {
        let elf = tiny();
        let m = mcu_run();
        let figs = figures(&elf, Some(&elf), Some(&elf), Some(&m));
        let names: Vec<&str> = figs.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, FIGURES);
        let get = |n: &str| figs.iter().find(|(k, _)| k == n).unwrap().1;
        assert_eq!(get("ram_bytes"), Some(312.0));
        // The worst stack is the set-up's here (7,688 B), deeper than any tick.
        assert_eq!(get("worst_stack_bytes"), Some(7_688.0));
        assert_eq!(get("ram_with_stack_bytes"), Some(312.0 + 7_688.0));
        assert_eq!(get("tick_stack_bytes"), Some(7_416.0));
        assert_eq!(get("flying_tick_stack_bytes"), Some(5_232.0));
        assert_eq!(get("m4_tick_instructions_1"), Some(22_400.0));
        assert_eq!(get("m4_tick_instructions_8"), Some(39_200.0));
        assert_eq!(get("m4_tick_instructions_32"), Some(96_800.0));
        assert_eq!(get("m4_tick_instructions_max_8"), Some(41_600.0));
        // 168 MHz over the longest tick.
        assert_eq!(get("m4_loop_rate_hz_168mhz_8"), Some(168e6 / 41_600.0));
        assert_eq!(get("m4_loop_rate_hz_168mhz_32"), Some(168e6 / 99_200.0));
        assert_eq!(get("m4_engage_instructions_8"), Some(49_200.0));
    }

    #[test]
    fn a_figure_not_measured_is_none_never_zero() {
        let elf = tiny();
        // No run: only the sizes.
        let figs = figures(&elf, None, None, None);
        for (k, v) in &figs {
            match k.as_str() {
                "flash_bytes" | "ram_bytes" => assert!(v.is_some(), "{k}"),
                _ => assert_eq!(*v, None, "{k}"),
            }
        }
        // A run without the 32-obstacle count, and one whose stack overflowed the paint.
        let mut m = mcu_run();
        m.runs.pop();
        m.runs[0].setup_stack_bytes = None;
        let figs = figures(&elf, Some(&elf), Some(&elf), Some(&m));
        let get = |n: &str| figs.iter().find(|(k, _)| k == n).unwrap().1;
        assert_eq!(get("m4_tick_instructions_32"), None);
        assert_eq!(get("m4_loop_rate_hz_168mhz_32"), None);
        assert_eq!(get("m4_tick_instructions_8"), Some(39_200.0));
        assert_eq!(get("worst_stack_bytes"), None);
        assert_eq!(get("ram_with_stack_bytes"), None);
        assert_eq!(get("setup_stack_bytes"), None);
        assert_eq!(get("tick_stack_bytes"), Some(7_416.0));
    }

    #[test]
    fn a_run_that_did_not_fly_or_missed_a_count_is_an_error() {
        let good = mcu_run();
        assert!(check_run(&good).is_ok());
        let broken = |f: &dyn Fn(&mut ObstacleRun)| {
            let mut m = good.clone();
            f(&mut m.runs[1]);
            check_run(&m).unwrap_err()
        };
        assert!(broken(&|r| r.actuator_frames = 599).contains("with 8 obstacles"));
        assert!(broken(&|r| r.armed = false).contains("did not fly"));
        assert!(broken(&|r| r.table_obstacles_min = 7).contains("7 obstacles in the table"));
        let mut missing = good.clone();
        missing.runs.remove(2);
        assert!(check_run(&missing).unwrap_err().contains("[1, 8]"));
    }

    #[test]
    fn the_page_tells_the_goals_the_sizes_and_the_missing_stack() {
        let elf = tiny();
        let comps = symbols::flash_by_component(&elf);
        let why = "qemu-system-arm is not installed".to_string();
        let rows = goals::evaluate(&figures(&elf, Some(&elf), Some(&elf), None));
        let images = Images {
            firmware: &elf,
            core: Some(&elf),
            measuring: None,
            flying: Some(&elf),
        };
        let md = markdown(&images, &comps, Err(&why), &rows, None);
        assert!(md.contains("**112 B of flash**"), "{md}");
        assert!(md.contains("**312 B of static RAM**"));
        assert!(md.contains("| cbfly-core | 40 B | 35.7 % |"));
        assert!(md.contains("not measured in this run**: qemu-system-arm is not installed"));
        // Flash is measured without QEMU, RAM with the stack and the tick are not.
        assert!(md.contains("| 112 B | ≤ 131,072 B (128 KiB) | met: 130,960 B under"));
        assert!(md.contains("(`ram_with_stack_bytes`) | — | ≤ 32,768 B (32 KiB) | not measured |"));
    }

    #[test]
    fn the_page_tells_each_count_its_split_and_rate_and_the_cost_per_sphere() {
        let elf = tiny();
        let comps = symbols::flash_by_component(&elf);
        let m = mcu_run();
        let rows = goals::evaluate(&figures(&elf, Some(&elf), Some(&elf), Some(&m)));
        let images = Images {
            firmware: &elf,
            core: Some(&elf),
            measuring: None,
            flying: Some(&elf),
        };
        let md = markdown(&images, &comps, Ok(&m), &rows, None);
        // 8 obstacles: 39,200 = 22,000 framing + 5,680 encoding + 11,520 rest; the longest
        // 41,600, so 168e6 / 41,600 = 4,038 Hz.
        assert!(
            md.contains(
                "| 8 | 39,200 | 39,280 | 41,600 | 22,000 (56 %) | 5,680 (14 %) | 11,520 (29 %) \
                 | 233.3 µs | 4,038 Hz |"
            ),
            "{md}"
        );
        assert!(md.contains("| 1 | 22,400 |"));
        assert!(md.contains("| 32 | 96,800 |"));
        // The goal row for the tick: 3.92× the 10,000.
        assert!(md.contains("**missed**: 29,200 instructions over (3.92× the goal"));
        // RAM: 312 B static + 7,688 B set-up stack.
        assert!(md.contains("met: 24,768 B under (0.24× the goal)"));
        // 2,400 instructions and 40 B per sphere, 2,000 of them framing: 50 a byte.
        assert!(md.contains("each sphere adds 2,400 instructions to the median tick, 2,000"));
        assert!(md.contains("(40 B of MAVLink: 50 instructions a byte"));
        assert!(md.contains("With 1 obstacle a tick already takes 22,400 instructions, 2.24×"));
        assert!(md.contains("`worst_stack_bytes`"));
        // The cycles, each with the three runs' figures.
        assert!(md.contains(
            "| first tick (engages the controller) | 7,416 / 7,416 / 7,416 | 32,400 / 49,200 / \
             106,800 | 292.9 µs |"
        ), "{md}");
        assert!(md.contains("| 5,201 / 5,208 / 5,232 | 22,400 / 39,200 / 96,800 | 233.3 µs |"));
    }
}
