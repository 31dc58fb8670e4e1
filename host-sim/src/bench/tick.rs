//! One firmware tick, by stage (docs/benchmarks.md): the firmware's own work per lockstep
//! cycle — decode the simulator's frames, commander, reference, the airframe's law, the
//! barrier filter, the mixer, the land detector and diagnostics ("monitor"), encode the
//! replies — timed stage by stage and in total, with no transport and no simulator in the
//! way.
//!
//! Method. A scenario is flown once over `--transport inproc`; its `flight.tlog` holds every
//! frame the simulator sent. Those frames are replayed into a fresh [`Autopilot`] (booted with
//! the parameters the simulator uploads, see [`boot_params`]) exactly as
//! the executive feeds it (parser → `handle` on the simulator link → `tick` on each
//! HIL_SENSOR), one *cycle* per HIL_SENSOR. The firmware is deterministic, so the replay
//! flies the same flight: the filter engages where it did. Only steady cycles are kept: the
//! controller ran in this cycle and in the one before, which leaves out the set-up (parameters,
//! fences, arming: one cycle, since the simulator sends them all before its first HIL_SENSOR)
//! and the cycle that engages the controller (its certification costs milliseconds once). Each replay pass is timed two ways:
//!
//! - *total*: two clock reads around the cycle, nothing in between ([`NoProbe`]: the code the
//!   firmware runs);
//! - *by stage*: a [`TimingProbe`] reads the clock at each stage mark ([`StageProbe`]).
//!
//! Both subtract the clock's own cost (the median of back-to-back reads, calibrated in the
//! same run). The stage figures carry the probe's small disturbance; the total is the figure
//! to quote. Passes alternate (stage, total, stage, total, …) so both see the same machine.
//!
//! Instructions per tick come from valgrind's callgrind on the same replay in a child process
//! (`cbfly-sim bench --replay-tlog FILE`, a hidden option): it collects only inside the
//! function that runs one kept cycle, so the count is the cycle's own, repeatable on any
//! machine whatever its load.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use cbfly_core::probe::{NoProbe, Stage, StageProbe};
use cbfly_link::messages::{HilSensor, ParamSet};
use cbfly_link::{FrameParser, Message};
use cbfly_runtime::autopilot::Autopilot;
use cbfly_runtime::outbox::Outbox;
use cbfly_runtime::params::Params;
use cbfly_runtime::streams::LinkKind;
use serde_json::json;

use super::stats::{fmt, summarize, Summary};
use super::{Chart, Ctx, SectionReport};
use crate::sitl::link::SIM_HEADER;
use crate::tlog::TlogReader;

/// The figures this section reports.
pub const FIGURES: &[&str] = &[
    "tick_ns_median_1",
    "tick_ns_median_8",
    "tick_ns_median_32",
    "tick_ns_p99_8",
    "tick_ns_max_8",
    "control_step_ns_median_8",
    "tick_instructions_1",
    "tick_instructions_8",
    "tick_instructions_32",
    "tick_ns_median_point_mass",
    "tick_ns_median_unicycle",
    "tick_ns_median_hierarchical",
];

/// The goal for the whole tick with 8 obstacles \[ns\] (median).
const GOAL_TICK_NS: f64 = 250.0;
/// The goal for the control step alone (reference + law + filter + mixer) \[ns\] (median).
const GOAL_CONTROL_NS: f64 = 150.0;

/// The stages of the control step proper.
const CONTROL_STAGES: [Stage; 4] = [Stage::Reference, Stage::Law, Stage::Filter, Stage::Mixer];

/// One lockstep cycle of simulator frames: every frame up to and including a HIL_SENSOR.
#[derive(Debug, Clone)]
pub struct Cycle {
    /// The frames' bytes, concatenated as they arrived.
    pub bytes: Vec<u8>,
    /// The wall-clock time of the cycle's HIL_SENSOR in the log, from the log's start \[µs\]
    /// (what the executive's monotonic clock read).
    pub mono_us: u64,
}

/// The simulator's frames of `tlog`, grouped into cycles (frames after the last HIL_SENSOR
/// are dropped).
pub fn cycles_from_tlog(tlog: &Path) -> Result<Vec<Cycle>, String> {
    let mut reader =
        TlogReader::open(tlog).map_err(|e| format!("cannot open {}: {e}", tlog.display()))?;
    let mut cycles = Vec::new();
    let mut bytes = Vec::new();
    let mut first_us = None;
    let mut parser = FrameParser::new();
    for record in reader.by_ref() {
        let record = record.map_err(|e| format!("{}: {e}", tlog.display()))?;
        let (time_us, frame) = (record.unix_time_us, record.frame);
        let t0 = *first_us.get_or_insert(time_us);
        let mut is_sim = false;
        let mut is_sensor = false;
        parser.push(&frame, |f| {
            is_sim = (f.header.system_id, f.header.component_id) == SIM_HEADER;
            is_sensor = f.message_id == HilSensor::ID;
        });
        if !is_sim {
            continue;
        }
        bytes.extend_from_slice(&frame);
        if is_sensor {
            cycles.push(Cycle {
                bytes: std::mem::take(&mut bytes),
                mono_us: time_us.saturating_sub(t0),
            });
        }
    }
    if cycles.is_empty() {
        return Err(format!(
            "{}: no HIL_SENSOR from the simulator",
            tlog.display()
        ));
    }
    Ok(cycles)
}

/// The parameters the simulator set (PARAM_SET, the last value of each), for booting the
/// replayed autopilot with them: as a vehicle boots with its stored parameters, it then
/// certifies its configuration once instead of at every set of the upload (whose values it
/// then already holds), which keeps the uncounted set-up short under callgrind. The flight is
/// the same: the same parameters are in force when it starts.
fn boot_params(cycles: &[Cycle]) -> Vec<(usize, f32)> {
    let mut set: Vec<(usize, f32)> = Vec::new();
    let mut parser = FrameParser::new();
    for c in cycles {
        parser.push(&c.bytes, |f| {
            if let Some(m) = f.decode::<ParamSet>() {
                if let Some(i) = Params::index_of(&m.param_id) {
                    set.retain(|(j, _)| *j != i);
                    set.push((i, m.param_value));
                }
            }
        });
    }
    set
}

/// A probe that reads the monotonic clock at every mark.
#[derive(Debug)]
pub struct TimingProbe {
    origin: Instant,
    marks: [(Stage, u64); 24],
    n: usize,
}

impl Default for TimingProbe {
    fn default() -> Self {
        Self {
            origin: Instant::now(),
            marks: [(Stage::Decode, 0); 24],
            n: 0,
        }
    }
}

impl TimingProbe {
    fn now_ns(&self) -> u64 {
        self.origin.elapsed().as_nanos() as u64
    }

    fn start(&mut self) {
        self.n = 0;
        self.enter(Stage::Decode);
    }

    /// Closes the cycle: each stage's time \[ns\] (summed over its marks; the clock's cost
    /// `clock_ns` taken off each interval), in [`Stage::ALL`] order; `None` for a stage never
    /// entered.
    fn finish(&mut self, clock_ns: f64) -> [Option<f64>; 8] {
        let end = self.now_ns();
        let mut out = [None; 8];
        for i in 0..self.n {
            let (stage, t) = self.marks[i];
            let next = if i + 1 < self.n {
                self.marks[i + 1].1
            } else {
                end
            };
            let k = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(0);
            let dt = ((next - t) as f64 - clock_ns).max(0.0);
            *out[k].get_or_insert(0.0) += dt;
        }
        out
    }
}

impl StageProbe for TimingProbe {
    fn enter(&mut self, stage: Stage) {
        if self.n < self.marks.len() {
            let t = self.now_ns();
            self.marks[self.n] = (stage, t);
            self.n += 1;
        }
    }
}

/// The replayed firmware: an autopilot fed as the executive feeds it.
struct Replay {
    autopilot: Autopilot,
    parser: FrameParser,
    out: Outbox,
}

impl Replay {
    /// A fresh autopilot booted with `boot` (see [`boot_params`]); with the defaults if that
    /// configuration is refused, so that the replay still flies what was recorded.
    fn new(boot: &[(usize, f32)]) -> Self {
        let mut autopilot = Autopilot::new();
        if autopilot.set_params_at_startup(boot).is_err() {
            autopilot = Autopilot::new();
        }
        Self {
            autopilot,
            parser: FrameParser::new(),
            out: Outbox::default(),
        }
    }

    /// One cycle: decode and handle the frames, tick on the HIL_SENSOR. True when the
    /// controller ran (the probe heard the law).
    #[inline(always)]
    fn cycle<P: StageProbe>(&mut self, c: &Cycle, probe: &mut P) -> bool {
        let Self {
            autopilot,
            parser,
            out,
        } = self;
        parser.push(&c.bytes, |f| {
            autopilot.handle(f, LinkKind::Sim, c.mono_us, out)
        });
        match autopilot.take_tick_due() {
            Some(t) => {
                let o = autopilot.tick_probed(t, true, 0, 0, &|| 0.0, out, probe);
                let _ = o;
                autopilot.commander().flying()
            }
            None => false,
        }
    }

    /// What the executive does after a cycle, untimed: housekeeping, then the replies are
    /// dropped.
    fn after(&mut self, c: &Cycle) {
        self.autopilot.poll(c.mono_us, &mut self.out);
        self.autopilot.drain_events(LinkKind::Sim, &mut self.out);
        self.out.clear();
    }
}

/// The clock's own cost \[ns\]: the median of back-to-back `Instant` reads.
fn clock_cost_ns() -> f64 {
    let mut d: Vec<f64> = (0..20_000)
        .map(|_| {
            let a = Instant::now();
            let b = Instant::now();
            (b - a).as_nanos() as f64
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

/// Per-tick samples of one configuration: totals and stages, over the kept cycles.
#[derive(Debug, Default)]
struct Samples {
    total_ns: Vec<f64>,
    stage_ns: [Vec<f64>; 8],
    control_ns: Vec<f64>,
    kept: usize,
    /// Bytes of simulator frames in each kept cycle.
    bytes_in: Vec<f64>,
}

fn measure(cycles: &[Cycle], passes: usize, clock_ns: f64) -> Samples {
    let mut s = Samples::default();
    let boot = boot_params(cycles);
    for pass in 0..passes {
        // By stage.
        let mut r = Replay::new(&boot);
        let mut probe = TimingProbe::default();
        let mut was_flying = false;
        for c in cycles {
            probe.start();
            let flying = r.cycle(c, &mut probe);
            let stages = probe.finish(clock_ns);
            r.after(c);
            let steady = flying && std::mem::replace(&mut was_flying, flying);
            if steady {
                for (k, v) in stages.iter().enumerate() {
                    s.stage_ns[k].push(v.unwrap_or(0.0));
                }
                let control: f64 = CONTROL_STAGES
                    .iter()
                    .filter_map(|st| stages[Stage::ALL.iter().position(|x| x == st).unwrap_or(0)])
                    .sum();
                s.control_ns.push(control);
                if pass == 0 {
                    s.kept += 1;
                    s.bytes_in.push(c.bytes.len() as f64);
                }
            }
        }
        // In total, unprobed.
        let mut r = Replay::new(&boot);
        let mut was_flying = false;
        for c in cycles {
            let t0 = Instant::now();
            let flying = r.cycle(c, &mut NoProbe);
            let dt = (t0.elapsed().as_nanos() as f64 - clock_ns).max(0.0);
            r.after(c);
            if flying && std::mem::replace(&mut was_flying, flying) {
                s.total_ns.push(dt);
            }
        }
    }
    s
}

/// The scenarios timed: (label, airframe id, bundled scenario, obstacle count for the DFL
/// variants).
struct Config {
    label: String,
    key: &'static str,
    scenario: PathBuf,
    obstacles: usize,
}

/// Example 4 with `n` obstacles: the first (on the path) for n = 1; otherwise its two and
/// n − 2 more on a cylinder of radius 8 m about the helix's axis, 5 m apart (well outside
/// each other's and the path's barrier basins), so the flight is Example 4's and the filter
/// scans a table of `n`. `duration_s` shortens the run.
fn dfl_variant(dir: &Path, n: usize, duration_s: f64) -> Result<PathBuf, String> {
    let src = Path::new(crate::cli::SCENARIO_DIR).join("example4-quadrotor-dfl.toml");
    let text = std::fs::read_to_string(&src).map_err(|e| format!("{}: {e}", src.display()))?;
    let mut doc: toml::Table = toml::from_str(&text).map_err(|e| e.to_string())?;
    let obstacles = doc
        .get_mut("obstacles")
        .and_then(|o| o.as_array_mut())
        .ok_or("example 4 has no [[obstacles]]")?;
    obstacles.truncate(n.min(2));
    let per_ring = 10;
    for i in 0..n.saturating_sub(2) {
        let a = (i % per_ring) as f64 * std::f64::consts::TAU / per_ring as f64;
        let ring = (i / per_ring) as f64;
        let mut t = toml::Table::new();
        t.insert(
            "center_ned_m".into(),
            toml::Value::Array(
                [8.0 * a.cos(), 8.0 * a.sin(), -1.0 - 5.0 * ring]
                    .iter()
                    .map(|v| toml::Value::Float((v * 1e4).round() / 1e4))
                    .collect(),
            ),
        );
        t.insert("radius_m".into(), toml::Value::Float(0.5));
        obstacles.push(toml::Value::Table(t));
    }
    set_duration(&mut doc, duration_s);
    doc.insert(
        "name".into(),
        toml::Value::String(format!("bench-dfl-{n}-obstacles")),
    );
    let path = dir.join(format!("bench-dfl-{n}.toml"));
    std::fs::write(&path, toml::to_string(&doc).map_err(|e| e.to_string())?)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

fn set_duration(doc: &mut toml::Table, duration_s: f64) {
    if let Some(run) = doc.get_mut("run").and_then(|r| r.as_table_mut()) {
        let d = run
            .get("duration_s")
            .and_then(toml::Value::as_float)
            .unwrap_or(duration_s);
        run.insert("duration_s".into(), toml::Value::Float(d.min(duration_s)));
    }
}

fn shortened(dir: &Path, name: &str, duration_s: f64) -> Result<PathBuf, String> {
    let src = Path::new(crate::cli::SCENARIO_DIR).join(format!("{name}.toml"));
    let text = std::fs::read_to_string(&src).map_err(|e| format!("{}: {e}", src.display()))?;
    let mut doc: toml::Table = toml::from_str(&text).map_err(|e| e.to_string())?;
    set_duration(&mut doc, duration_s);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&doc).map_err(|e| e.to_string())?)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// Flies `scenario` over inproc into `dir` and returns its tlog.
fn record(exe: &Path, scenario: &Path, dir: &Path) -> Result<PathBuf, String> {
    let out = Command::new(exe)
        .arg("run")
        .arg(scenario)
        .args(["--transport", "inproc", "--quiet", "--out"])
        .arg(dir)
        .output()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    if !out.status.success() {
        return Err(format!(
            "cbfly-sim run {} failed: {}",
            scenario.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(dir.join("flight.tlog"))
}

/// The child process under callgrind: replays `tlog` and runs each kept cycle through
/// [`kept_cycle`], the only function callgrind collects in. Prints the number of kept
/// cycles.
pub fn callgrind_child(tlog: &Path) -> Result<usize, String> {
    let cycles = cycles_from_tlog(tlog)?;
    let boot = boot_params(&cycles);
    // Which cycles the controller runs in (a first, uncounted pass).
    let mut r = Replay::new(&boot);
    let mut was_flying = false;
    let flying: Vec<bool> = cycles
        .iter()
        .map(|c| {
            let f = r.cycle(c, &mut NoProbe);
            r.after(c);
            f && std::mem::replace(&mut was_flying, f)
        })
        .collect();
    let mut r = Replay::new(&boot);
    let mut kept = 0;
    for (c, &f) in cycles.iter().zip(&flying) {
        if f {
            kept_cycle(&mut r, c);
            kept += 1;
        } else {
            // Inline here, outside the collected function.
            r.cycle(c, &mut NoProbe);
        }
        r.after(c);
    }
    Ok(kept)
}

/// One kept cycle (callgrind collects here only).
#[inline(never)]
fn kept_cycle(r: &mut Replay, c: &Cycle) {
    std::hint::black_box(r.cycle(c, &mut NoProbe));
}

/// The "Collected" / "totals" count of a callgrind output file.
pub fn callgrind_total(text: &str) -> Option<u64> {
    text.lines()
        .find_map(|l| {
            l.strip_prefix("totals:")
                .or_else(|| l.strip_prefix("summary:"))
        })
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// Instructions per kept cycle of `tlog` under callgrind; `Err` with the reason when valgrind
/// is missing or fails.
fn instructions_per_tick(
    exe: &Path,
    tlog: &Path,
    work: &Path,
) -> Result<(f64, Vec<(String, f64)>), String> {
    let out_file = work.join(format!(
        "callgrind.{}.out",
        tlog.parent()
            .and_then(|p| p.file_name())
            .and_then(|s| s.to_str())
            .unwrap_or("x")
    ));
    let out = Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg(format!("--callgrind-out-file={}", out_file.display()))
        .arg("--toggle-collect=*kept_cycle*")
        .arg(exe)
        .args(["bench", "--replay-tlog"])
        .arg(tlog)
        .output()
        .map_err(|e| format!("valgrind not available ({e}); apt-get install valgrind"))?;
    if !out.status.success() {
        return Err(format!(
            "valgrind failed: {}",
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ));
    }
    let kept: f64 = String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("kept cycles: "))
        .and_then(|v| v.trim().parse().ok())
        .ok_or("the replay child did not report its cycles")?;
    let text = std::fs::read_to_string(&out_file).map_err(|e| e.to_string())?;
    let total = callgrind_total(&text).ok_or("no totals in callgrind's output")?;
    if kept == 0.0 {
        return Err("no kept cycles".into());
    }
    // The functions' own (exclusive) counts, from callgrind_annotate when it is there.
    let top = Command::new("callgrind_annotate")
        .arg(&out_file)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| top_functions(&String::from_utf8_lossy(&o.stdout), 12))
        .unwrap_or_default()
        .into_iter()
        .map(|(f, n)| (f, n as f64 / kept))
        .collect();
    Ok((total as f64 / kept, top))
}

/// The first `n` functions of `callgrind_annotate`'s table (exclusive counts, largest
/// first): (function without its file and binary, instructions).
pub fn top_functions(annotate: &str, n: usize) -> Vec<(String, u64)> {
    annotate
        .lines()
        .filter_map(|l| {
            let l = l.trim();
            let (count, rest) = l.split_once(' ')?;
            let count: u64 = count.replace(',', "").parse().ok()?;
            let rest = rest.trim_start();
            let rest = rest.strip_prefix('(')?.split_once(')')?.1.trim();
            if rest.starts_with("PROGRAM TOTALS") {
                return None;
            }
            let func = rest.split_once(':').map_or(rest, |(_, f)| f);
            let func = func.split(" [").next().unwrap_or(func).trim().to_string();
            Some((func, count))
        })
        .take(n)
        .collect()
}

struct Measured {
    config: Config,
    samples: Samples,
    total: Summary,
    control: Summary,
    stages: Vec<Summary>,
    instructions: Option<f64>,
    instructions_error: Option<String>,
    top_functions: Vec<(String, f64)>,
}

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let exe = ctx.exe()?;
    let quick = ctx.quick();
    // Quick: the first 8 s (the vehicle meets the first obstacle at 5 s); full: whole runs.
    let duration_s = if quick { 8.0 } else { 35.0 };
    let passes = if quick { 2 } else { 5 };
    let dir = ctx.work_dir.clone();
    let mut configs = Vec::new();
    for n in [1usize, 8, 32] {
        configs.push(Config {
            label: format!(
                "DFL quadrotor, {n} obstacle{}",
                if n == 1 { "" } else { "s" }
            ),
            key: "dfl",
            scenario: dfl_variant(&dir, n, duration_s)?,
            obstacles: n,
        });
    }
    for (key, name, label, n) in [
        (
            "point_mass",
            "example1-point-mass",
            "point mass (Example 1)",
            5,
        ),
        ("unicycle", "example2-unicycle", "unicycle (Example 2)", 0),
        (
            "hierarchical",
            "example3-quadrotor-hierarchical",
            "hierarchical quadrotor (Example 3)",
            2,
        ),
    ] {
        configs.push(Config {
            label: label.into(),
            key,
            scenario: shortened(&dir, name, duration_s)?,
            obstacles: n,
        });
    }
    let clock_ns = clock_cost_ns();
    ctx.progress(&format!("clock read costs {clock_ns:.0} ns (subtracted)"));
    let mut measured = Vec::new();
    for config in configs {
        let stem = config
            .scenario
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("x")
            .to_string();
        let run_dir = dir.join(&stem);
        ctx.progress(&format!("{}: recording the flight", config.label));
        let tlog = record(&exe, &config.scenario, &run_dir)?;
        let cycles = cycles_from_tlog(&tlog)?;
        ctx.progress(&format!(
            "{}: replaying {} cycles × {passes} passes",
            config.label,
            cycles.len()
        ));
        let samples = measure(&cycles, passes, clock_ns);
        let counted = config.key == "dfl" && (!quick || config.obstacles == 8);
        let (instructions, instructions_error, top_functions) = if counted {
            ctx.progress(&format!("{}: callgrind", config.label));
            match instructions_per_tick(&exe, &tlog, &dir) {
                Ok((v, top)) => (Some(v), None, top),
                Err(e) => (None, Some(e), Vec::new()),
            }
        } else {
            (None, None, Vec::new())
        };
        let obstacles = config.obstacles;
        let config = Config {
            obstacles: if config.key == "dfl" {
                obstacles
            } else {
                count_obstacles(&config.scenario).unwrap_or(obstacles)
            },
            ..config
        };
        measured.push(Measured {
            total: summarize(&samples.total_ns),
            control: summarize(&samples.control_ns),
            stages: samples.stage_ns.iter().map(|v| summarize(v)).collect(),
            config,
            samples,
            instructions,
            instructions_error,
            top_functions,
        });
    }
    Ok(report(&measured, clock_ns, passes, duration_s, quick))
}

fn count_obstacles(scenario: &Path) -> Option<usize> {
    let text = std::fs::read_to_string(scenario).ok()?;
    let doc: toml::Table = toml::from_str(&text).ok()?;
    Some(doc.get("obstacles")?.as_array()?.len())
}

fn report(
    m: &[Measured],
    clock_ns: f64,
    passes: usize,
    duration_s: f64,
    quick: bool,
) -> SectionReport {
    let mut r = SectionReport::default();
    let dfl = |n: usize| {
        m.iter()
            .find(|x| x.config.key == "dfl" && x.config.obstacles == n)
    };
    let other = |k: &str| m.iter().find(|x| x.config.key == k);
    for n in [1, 8, 32] {
        r.figure(
            format!("tick_ns_median_{n}"),
            dfl(n).and_then(|x| x.total.median),
        );
        r.figure(
            format!("tick_instructions_{n}"),
            dfl(n).and_then(|x| x.instructions),
        );
    }
    let d8 = dfl(8);
    r.figure("tick_ns_p99_8", d8.and_then(|x| x.total.p99));
    r.figure("tick_ns_max_8", d8.and_then(|x| x.total.max));
    r.figure(
        "control_step_ns_median_8",
        d8.and_then(|x| x.control.median),
    );
    for k in ["point_mass", "unicycle", "hierarchical"] {
        r.figure(
            format!("tick_ns_median_{k}"),
            other(k).and_then(|x| x.total.median),
        );
    }

    let mut md = String::new();
    md.push_str(&format!(
        "The firmware's own work per lockstep cycle, with no transport in the way: the \
         simulator's frames of a recorded flight (`--transport inproc`, the first {duration_s:.0} s \
         of each scenario) are replayed into a fresh autopilot (booted with the parameters the \
         simulator uploads, as a vehicle boots with its stored ones) exactly as the executive feeds it, \
         one cycle per HIL_SENSOR: decode and handle the frames, then the tick (commander, \
         reference, law, filter, mixer, monitor, encode). Only steady cycles count: the \
         controller ran in that cycle and the one before (the set-up and the one cycle that \
         engages and certifies the controller are left out). {passes} passes per scenario, each timed in total (two \
         clock reads around the unchanged code) and by stage (a probe reads the clock at each \
         stage mark); the clock's own cost, {clock_ns:.0} ns per read here, is subtracted from \
         every interval. Stage medians do not add up to the total's median exactly (medians \
         of parts, and the probe's own disturbance); the total is the figure to quote.\n\n"
    ));
    md.push_str("| scenario | obstacles | frame bytes in per cycle | ticks timed | total median | p99 | max | control step median | instructions per tick (callgrind) |\n|---|--:|--:|--:|--:|--:|--:|--:|--:|\n");
    for x in m {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} ns | {} ns | {} ns | {} ns | {} |\n",
            x.config.label,
            x.config.obstacles,
            fmt(summarize(&x.samples.bytes_in).mean, 0),
            fmt(Some(x.samples.total_ns.len() as f64), 0),
            fmt(x.total.median, 0),
            fmt(x.total.p99, 0),
            fmt(x.total.max, 0),
            fmt(x.control.median, 0),
            match (&x.instructions, &x.instructions_error) {
                (Some(v), _) => fmt(Some(*v), 0),
                (None, Some(e)) => format!("— ({e})"),
                (None, None) =>
                    if quick {
                        "— (full run)".into()
                    } else {
                        "—".into()
                    },
            }
        ));
    }
    md.push_str("\nBy stage (median and p99 per tick, ns):\n\n| scenario |");
    for s in Stage::ALL {
        md.push_str(&format!(" {} |", s.name()));
    }
    md.push_str("\n|---|");
    for _ in Stage::ALL {
        md.push_str("--:|");
    }
    md.push('\n');
    for x in m {
        md.push_str(&format!("| {} |", x.config.label));
        for s in &x.stages {
            md.push_str(&format!(" {} / {} |", fmt(s.median, 0), fmt(s.p99, 0)));
        }
        md.push('\n');
    }
    md.push_str(
        "\nStages: *decode* parses and handles the cycle's frames (ODOMETRY, one \
         OBSTACLE_DISTANCE_3D per known obstacle, HIL_STATE_QUATERNION, HIL_GPS at 5 Hz, \
         HIL_SENSOR); *commander* includes the tick's bookkeeping before it (dt, obstacle \
         expiry); *reference* samples the trajectory through the reference governor; *law* is \
         the airframe's law outside the filter (for DFL: the flat-state map, the 4th-order \
         tracking command, the linearizing input and the thrust compensator); *filter* is the \
         barrier filter over the obstacle table; *mixer* the X mixer; *monitor* the land \
         detector, flight events and diagnostics; *encode* the actuator and diagnostics frames.\n\n",
    );
    // Goals.
    let t8 = d8.and_then(|x| x.total.median);
    let c8 = d8.and_then(|x| x.control.median);
    md.push_str("| goal (DFL quadrotor, 8 obstacles) | target | measured | |\n|---|--:|--:|---|\n");
    for (what, goal, v) in [
        ("whole tick, median", GOAL_TICK_NS, t8),
        (
            "control step alone (reference + law + filter + mixer), median",
            GOAL_CONTROL_NS,
            c8,
        ),
    ] {
        md.push_str(&format!(
            "| {what} | ≤ {goal:.0} ns | {} ns | {} |\n",
            fmt(v, 0),
            verdict(v, goal)
        ));
    }
    if let Some(x) = d8 {
        let mut parts: Vec<(Stage, f64)> = Stage::ALL
            .iter()
            .zip(&x.stages)
            .filter_map(|(s, v)| v.median.map(|m| (*s, m)))
            .collect();
        let sum: f64 = parts.iter().map(|p| p.1).sum();
        let link: f64 = parts
            .iter()
            .filter(|p| matches!(p.0, Stage::Decode | Stage::Encode))
            .map(|p| p.1)
            .sum();
        parts.sort_by(|a, b| b.1.total_cmp(&a.1));
        md.push_str(&format!(
            "\nWhere the time goes with 8 obstacles (stage medians, largest first): {}.\n",
            parts
                .iter()
                .map(|(s, v)| format!("{} {v:.0} ns", s.name()))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if sum > 0.0 {
            md.push_str(&format!(
                "The link is most of it: decode and encode are {:.0} % of the stage medians' sum. \
                 Every cycle the firmware parses about {} bytes of MAVLink frames (ODOMETRY, one \
                 OBSTACLE_DISTANCE_3D per obstacle, HIL_STATE_QUATERNION, HIL_SENSOR), each byte \
                 through the CRC, and decodes the ones it uses; it encodes the diagnostics \
                 (DEBUG_FLOAT_ARRAY) and HIL_ACTUATOR_CONTROLS. The tick's goal of 250 ns leaves \
                 no room for that: the control step alone is {} ns.\n",
                100.0 * link / sum,
                fmt(summarize(&x.samples.bytes_in).mean, 0),
                fmt(x.control.median, 0),
            ));
        }
    }
    if let Some(x) = d8.filter(|x| !x.top_functions.is_empty()) {
        md.push_str(
            "\nInstructions per tick by function with 8 obstacles (callgrind, each function's own \
             count, inlined callees included; the largest first):\n\n| function | instructions per tick |\n|---|--:|\n",
        );
        for (f, n) in &x.top_functions {
            md.push_str(&format!(
                "| `{}` | {} |\n",
                f.replace('|', "\\|"),
                fmt(Some(*n), 0)
            ));
        }
    }
    r.markdown = md;
    if let Some(x) = d8 {
        r.charts.push(Chart::Histogram {
            file: "bench-tick-8.png".into(),
            title: "One firmware tick, DFL quadrotor, 8 obstacles".into(),
            x_label: "ns per tick".into(),
            series: vec![
                ("total".into(), x.samples.total_ns.clone()),
                ("control step".into(), x.samples.control_ns.clone()),
            ],
            log_count: true,
        });
        r.charts.push(Chart::Bars {
            file: "bench-tick-stages.png".into(),
            title: "Tick stages, DFL quadrotor, 8 obstacles (median)".into(),
            value_label: "ns".into(),
            bars: Stage::ALL
                .iter()
                .zip(&x.stages)
                .map(|(s, v)| (s.name().to_string(), v.median))
                .collect(),
            log: false,
        });
    }
    r.data = json!({
        "clock_read_ns": clock_ns,
        "passes": passes,
        "duration_s": duration_s,
        "configs": m.iter().map(|x| json!({
            "label": x.config.label,
            "airframe": x.config.key,
            "obstacles": x.config.obstacles,
            "ticks_timed": x.samples.total_ns.len(),
            "total_ns": x.total,
            "control_step_ns": x.control,
            "stages_ns": Stage::ALL.iter().zip(&x.stages).map(|(s, v)| (s.name().to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
            "instructions_per_tick": x.instructions,
            "instructions_error": x.instructions_error,
            "instructions_by_function": x.top_functions,
        })).collect::<Vec<_>>(),
    });
    r.commands = vec!["cargo run --release -p cbfly-sim -- bench --only tick".into()];
    r
}

/// "met" or by how much the goal is missed.
pub fn verdict(v: Option<f64>, goal: f64) -> String {
    match v {
        None => "not measured".into(),
        Some(v) if v <= goal => "met".into(),
        Some(v) => format!("missed by {:.0} ns ({:.1}×)", v - goal, v / goal),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn callgrind_totals_are_read() {
        let text = "version: 1\ncreator: callgrind-3.19.0\nevents: Ir\nfn=x\n1 2\ntotals: 123456\n";
        assert_eq!(callgrind_total(text), Some(123456));
        assert_eq!(callgrind_total("summary: 42\n"), Some(42));
        assert_eq!(callgrind_total("nothing"), None);
    }

    #[test]
    fn callgrind_annotate_functions_are_read() {
        let text = "--------\n127,513,572 (100.0%)  PROGRAM TOTALS\n--------\nIr  file:function\n\
                    32,557,200 (25.53%)  ???:cbfly_link::frame::scan [/x/cbfly-sim]\n\
                    10,732,195 ( 8.42%)  ./string/memmove.S:__memcpy_avx [/lib/libc.so.6]\n";
        let top = top_functions(text, 5);
        assert_eq!(
            top,
            vec![
                ("cbfly_link::frame::scan".to_string(), 32_557_200),
                ("__memcpy_avx".to_string(), 10_732_195)
            ]
        );
    }

    #[test]
    fn verdict_says_met_or_by_how_much() {
        assert_eq!(verdict(Some(200.0), 250.0), "met");
        assert_eq!(verdict(Some(500.0), 250.0), "missed by 250 ns (2.0×)");
        assert_eq!(verdict(None, 250.0), "not measured");
    }

    #[test]
    fn the_probe_charges_each_interval_to_the_stage_entered() {
        let mut p = TimingProbe::default();
        p.start();
        p.enter(Stage::Law);
        p.enter(Stage::Filter);
        p.enter(Stage::Law);
        let s = p.finish(0.0);
        // Entered stages have a time, the others none; Law's two intervals are summed.
        assert!(s[0].is_some() && s[3].is_some() && s[4].is_some());
        assert!(s[1].is_none() && s[2].is_none() && s[5].is_none());
    }
}
