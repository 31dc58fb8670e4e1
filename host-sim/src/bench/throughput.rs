//! In-process simulator throughput, and the control step's cost against the number of
//! obstacles (issue 11, item 6).
//!
//! - **Closed loops, simulated seconds per wall second**, for the four example scenarios, each
//!   on one thread with no MAVLink: the f64 reference loop (`closed_loop::run`, what
//!   `--transport reference` runs: reference, the core's controller in f64, mixer, the plant's
//!   RK4 step and one record per tick) and the firmware's f32 loop
//!   ([`firmware_loop::FirmwareLoop`]: the runtime's flight controller in f32 around the same
//!   plant, no record). Each runs once untimed (which also checks the f32 loop against the f64
//!   one), then several times; the figure is the median wall time.
//! - **Cost against obstacle count**: the DFL quadrotor's control step
//!   ([`dfl_step::DflStep`]: the core's DFL controller with the order-4 filter, then the
//!   mixer) in f32 and in f64, with N = 1 … 256 obstacles, replaying 2,048 consecutive ticks
//!   of Example 4 as the f32 loop flew them (around the first obstacle, where the filter
//!   engages), batch-timed ([`super::batch`]); a least-squares line through the medians gives
//!   the cost per obstacle and the intercept.

pub mod dfl_step;
pub mod firmware_loop;

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use cbfly_core::barrier::Obstacle;
use cbfly_core::reference::ReferenceSample;
use cbfly_core::vehicle::RigidBodyState;
use cbfly_core::Real;
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::json;

use super::stats::{fit_line, fmt, summarize, Summary};
use super::{batch, Chart, Ctx, SectionReport};
use crate::closed_loop;
use crate::scenario::Scenario;
use dfl_step::{cast_inputs, obstacle_set, DflStep};
use firmware_loop::{FirmwareLoop, TickInputs};

/// The figures this section reports; the unsuffixed loop figures are Example 4's.
pub const FIGURES: &[&str] = &[
    "inproc_reference_f64_sim_s_per_s",
    "inproc_firmware_f32_sim_s_per_s",
    "inproc_reference_f64_ticks_per_s",
    "inproc_firmware_f32_ticks_per_s",
    "inproc_reference_f64_sim_s_per_s_example1",
    "inproc_reference_f64_sim_s_per_s_example2",
    "inproc_reference_f64_sim_s_per_s_example3",
    "inproc_reference_f64_sim_s_per_s_example4",
    "inproc_firmware_f32_sim_s_per_s_example1",
    "inproc_firmware_f32_sim_s_per_s_example2",
    "inproc_firmware_f32_sim_s_per_s_example3",
    "inproc_firmware_f32_sim_s_per_s_example4",
    "tick_ns_per_obstacle_slope",
    "tick_ns_per_obstacle_intercept",
    "tick_ns_per_obstacle_slope_f64",
    "tick_ns_per_obstacle_intercept_f64",
    "dfl_step_ns_median_f32_1",
    "dfl_step_ns_median_f32_32",
    "dfl_step_ns_median_f32_256",
    "dfl_step_ns_median_f64_1",
    "dfl_step_ns_median_f64_32",
    "dfl_step_ns_median_f64_256",
];

/// The example scenarios, in order.
const EXAMPLES: [&str; 4] = [
    "example1-point-mass",
    "example2-unicycle",
    "example3-quadrotor-hierarchical",
    "example4-quadrotor-dfl",
];
/// Obstacle counts of the cost curve.
const OBSTACLE_COUNTS: [usize; 9] = [1, 2, 4, 8, 16, 32, 64, 128, 256];
/// Consecutive ticks replayed for the cost curve.
const REPLAY_TICKS: usize = 2048;
/// The replay starts this many ticks before the filter first engages.
const REPLAY_LEAD_TICKS: usize = 500;
/// Passes over the obstacle counts; each takes a share of every point's samples.
const PASSES: usize = 5;

/// One example's loop timings.
#[derive(Debug, Clone, Serialize)]
struct LoopReport {
    scenario: String,
    control_rate_hz: f64,
    ticks: usize,
    simulated_s: f64,
    /// Wall time of a whole run \[s\].
    reference_f64_wall_s: Walls,
    firmware_f32_wall_s: Walls,
    /// Where the f32 loop ended relative to the f64 loop \[m\].
    f32_final_offset_m: f64,
    /// The f32 loop's smallest distance to an obstacle's surface \[m\] (∞ without obstacles).
    f32_min_surface_m: f64,
}

/// The wall times of a loop's runs \[s\].
#[derive(Debug, Clone, Copy, Serialize)]
struct Walls {
    summary: Summary,
    /// The fastest run.
    best_s: Option<f64>,
}

impl Walls {
    fn of(walls: &[f64]) -> Self {
        Self {
            summary: summarize(walls),
            best_s: walls.iter().copied().reduce(f64::min),
        }
    }
}

impl LoopReport {
    fn sim_s_per_s(&self, wall: &Walls) -> Option<f64> {
        wall.summary.median.map(|w| self.simulated_s / w)
    }
    fn best_sim_s_per_s(&self, wall: &Walls) -> Option<f64> {
        wall.best_s.map(|w| self.simulated_s / w)
    }
    fn ns_per_tick(&self, wall: &Walls) -> Option<f64> {
        wall.summary
            .median
            .map(|w| w / (self.ticks + 1) as f64 * 1e9)
    }
    fn ticks_per_s(&self, wall: &Walls) -> Option<f64> {
        wall.summary.median.map(|w| (self.ticks + 1) as f64 / w)
    }
}

/// One point of the cost curve.
#[derive(Debug, Clone, Copy, Serialize)]
struct CostPoint {
    obstacles: usize,
    f32_ns: Summary,
    f64_ns: Summary,
}

/// The fitted line, ns = intercept + slope·N.
#[derive(Debug, Clone, Copy, Serialize)]
struct Fit {
    intercept_ns: f64,
    slope_ns_per_obstacle: f64,
}

fn load(dir: &Path, name: &str) -> Result<Scenario, String> {
    Scenario::load(&dir.join(format!("{name}.toml"))).map_err(|e| e.to_string())
}

/// Times the f64 reference loop's runs of `s`.
fn time_reference(s: &Scenario, runs: usize) -> Result<Walls, String> {
    let mut walls = Vec::with_capacity(runs);
    for _ in 0..runs {
        let t0 = Instant::now();
        let records = closed_loop::run(s, &mut |_| {}).map_err(|e| e.message)?;
        walls.push(t0.elapsed().as_secs_f64());
        black_box(records.last().map(|r| r.pos_ned_m));
    }
    Ok(Walls::of(&walls))
}

/// Times the f32 loop's runs of `s` (ticks only, not building the controller).
fn time_firmware(s: &Scenario, runs: usize) -> Result<Walls, String> {
    let mut walls = Vec::with_capacity(runs);
    for _ in 0..runs {
        let mut lp = FirmwareLoop::new(s)?;
        let t0 = Instant::now();
        for k in 0..=s.ticks as u64 {
            black_box(lp.tick(k));
        }
        walls.push(t0.elapsed().as_secs_f64());
        black_box(lp.pos_ned_m());
    }
    Ok(Walls::of(&walls))
}

/// The untimed first runs: the f32 loop against the f64 one, and (for Example 4) the ticks
/// to replay.
fn check_run(s: &Scenario, keep_inputs: bool) -> Result<(f64, f64, Vec<TickInputs>), String> {
    let records = closed_loop::run(s, &mut |_| {}).map_err(|e| e.message)?;
    let end_f64 = Vector3::from(records.last().ok_or("no records")?.pos_ned_m);
    let mut lp = FirmwareLoop::new(s)?;
    let mut min_surface_m = f64::INFINITY;
    let mut inputs = Vec::new();
    for k in 0..=s.ticks as u64 {
        let t = lp.tick(k);
        let pos = t.state.pos_ned_m.cast::<f64>();
        min_surface_m = min_surface_m.min(closed_loop::nearest_obstacle(&s.obstacles, &pos).2);
        if keep_inputs {
            inputs.push(t);
        }
    }
    Ok(((lp.pos_ned_m() - end_f64).norm(), min_surface_m, inputs))
}

/// The replay window: [`REPLAY_TICKS`] ticks from a little before the filter first engages.
fn replay_window(inputs: &[TickInputs]) -> &[TickInputs] {
    let first = inputs.iter().position(|t| t.filter_active).unwrap_or(0);
    let start = first
        .saturating_sub(REPLAY_LEAD_TICKS)
        .min(inputs.len().saturating_sub(REPLAY_TICKS));
    &inputs[start..(start + REPLAY_TICKS).min(inputs.len())]
}

/// The replayed ticks through one control step with one obstacle set.
struct Replay<T: Real> {
    step: DflStep<T>,
    obstacles: Vec<Obstacle<T>>,
    inputs: Vec<(RigidBodyState<T>, ReferenceSample<T>)>,
}

impl<T: Real> Replay<T> {
    fn new(s: &Scenario, window: &[TickInputs], n: usize) -> Result<Self, String> {
        Ok(Self {
            step: DflStep::<T>::from_scenario(s)?,
            obstacles: obstacle_set(s, n)?,
            inputs: window
                .iter()
                .map(|t| cast_inputs(&t.state, &t.reference))
                .collect(),
        })
    }

    /// ns per control step, one figure per sample.
    fn time(&self, budget_s: f64, samples: usize) -> Vec<f64> {
        let inputs = &self.inputs;
        let mut compensator = self.step.engage(&inputs[0].0);
        batch::time_calls_ns(budget_s, samples, |i| {
            let k = i % inputs.len();
            if k == 0 {
                // Back to the window's start: the compensator as it engaged there.
                compensator = self.step.engage(&inputs[0].0);
            }
            let (state, r) = &inputs[k];
            black_box(self.step.step(
                &mut compensator,
                black_box(state),
                black_box(r),
                black_box(&self.obstacles),
            ));
        })
    }
}

fn fit(points: &[CostPoint], f: impl Fn(&CostPoint) -> Option<f64>) -> Option<Fit> {
    let xy: Vec<(f64, f64)> = points
        .iter()
        .filter_map(|p| f(p).map(|y| (p.obstacles as f64, y)))
        .collect();
    fit_line(&xy).map(|(intercept_ns, slope_ns_per_obstacle)| Fit {
        intercept_ns,
        slope_ns_per_obstacle,
    })
}

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let root = ctx
        .repo_root()
        .ok_or("the example scenarios are not here (run from the repository)")?;
    let dir = root.join("host-sim/scenarios");
    let runs = if ctx.quick() { 3 } else { 15 };
    let mut loops = Vec::new();
    let mut replay: Vec<TickInputs> = Vec::new();
    for name in EXAMPLES {
        ctx.progress(&format!("{name}: f64 reference loop and f32 firmware loop"));
        let s = load(&dir, name)?;
        let dfl = s.airframe == crate::scenario::Airframe::QuadrotorDfl;
        let (offset_m, min_surface_m, inputs) = check_run(&s, dfl)?;
        if dfl {
            replay = replay_window(&inputs).to_vec();
        }
        loops.push(LoopReport {
            scenario: name.into(),
            control_rate_hz: s.file.run.control_rate_hz,
            ticks: s.ticks,
            simulated_s: s.ticks as f64 * s.dt_s,
            reference_f64_wall_s: time_reference(&s, runs)?,
            firmware_f32_wall_s: time_firmware(&s, runs)?,
            f32_final_offset_m: offset_m,
            f32_min_surface_m: min_surface_m,
        });
    }
    let dfl = load(&dir, EXAMPLES[3])?;
    if replay.is_empty() {
        return Err("no ticks of Example 4 to replay".into());
    }
    let (budget_s, samples) = if ctx.quick() { (0.25, 25) } else { (2.5, 200) };
    let mut replays = Vec::new();
    for n in OBSTACLE_COUNTS {
        replays.push((
            Replay::<f32>::new(&dfl, &replay, n)?,
            Replay::<f64>::new(&dfl, &replay, n)?,
        ));
    }
    // Every count in each pass, so that a burst of load from another process spreads over
    // the curve instead of bending one point.
    let mut ns = vec![(Vec::new(), Vec::new()); OBSTACLE_COUNTS.len()];
    for pass in 0..PASSES {
        ctx.progress(&format!(
            "DFL control step, 1..256 obstacles, f32 and f64: pass {} of {PASSES}",
            pass + 1
        ));
        for ((r32, r64), (a, b)) in replays.iter().zip(ns.iter_mut()) {
            a.extend(r32.time(budget_s / PASSES as f64, samples / PASSES));
            b.extend(r64.time(budget_s / PASSES as f64, samples / PASSES));
        }
    }
    let points: Vec<CostPoint> = OBSTACLE_COUNTS
        .iter()
        .zip(&ns)
        .map(|(&n, (a, b))| CostPoint {
            obstacles: n,
            f32_ns: summarize(a),
            f64_ns: summarize(b),
        })
        .collect();
    Ok(report(&loops, &points, runs, budget_s, samples))
}

fn report(
    loops: &[LoopReport],
    points: &[CostPoint],
    runs: usize,
    budget_s: f64,
    samples: usize,
) -> SectionReport {
    let mut out = SectionReport::default();
    let ex4 = loops.last();
    out.figure(
        "inproc_reference_f64_sim_s_per_s",
        ex4.and_then(|l| l.sim_s_per_s(&l.reference_f64_wall_s)),
    );
    out.figure(
        "inproc_firmware_f32_sim_s_per_s",
        ex4.and_then(|l| l.sim_s_per_s(&l.firmware_f32_wall_s)),
    );
    out.figure(
        "inproc_reference_f64_ticks_per_s",
        ex4.and_then(|l| l.ticks_per_s(&l.reference_f64_wall_s)),
    );
    out.figure(
        "inproc_firmware_f32_ticks_per_s",
        ex4.and_then(|l| l.ticks_per_s(&l.firmware_f32_wall_s)),
    );
    for (i, l) in loops.iter().enumerate() {
        out.figure(
            format!("inproc_reference_f64_sim_s_per_s_example{}", i + 1),
            l.sim_s_per_s(&l.reference_f64_wall_s),
        );
    }
    for (i, l) in loops.iter().enumerate() {
        out.figure(
            format!("inproc_firmware_f32_sim_s_per_s_example{}", i + 1),
            l.sim_s_per_s(&l.firmware_f32_wall_s),
        );
    }
    let f32_fit = fit(points, |p| p.f32_ns.median);
    let f64_fit = fit(points, |p| p.f64_ns.median);
    out.figure(
        "tick_ns_per_obstacle_slope",
        f32_fit.map(|f| f.slope_ns_per_obstacle),
    );
    out.figure(
        "tick_ns_per_obstacle_intercept",
        f32_fit.map(|f| f.intercept_ns),
    );
    out.figure(
        "tick_ns_per_obstacle_slope_f64",
        f64_fit.map(|f| f.slope_ns_per_obstacle),
    );
    out.figure(
        "tick_ns_per_obstacle_intercept_f64",
        f64_fit.map(|f| f.intercept_ns),
    );
    let at = |n: usize| points.iter().find(|p| p.obstacles == n);
    for n in [1, 32, 256] {
        out.figure(
            format!("dfl_step_ns_median_f32_{n}"),
            at(n).and_then(|p| p.f32_ns.median),
        );
        out.figure(
            format!("dfl_step_ns_median_f64_{n}"),
            at(n).and_then(|p| p.f64_ns.median),
        );
    }
    out.markdown = markdown(loops, points, f32_fit, f64_fit, runs, budget_s, samples);
    let series = |name: &str, f: &dyn Fn(&CostPoint) -> Option<f64>| {
        (
            name.to_string(),
            points
                .iter()
                .filter_map(|p| f(p).map(|y| (p.obstacles as f64, y)))
                .collect(),
        )
    };
    out.charts.push(Chart::Lines {
        file: "bench-obstacles.png".into(),
        title: "DFL quadrotor control step (filter + DFL + mixer) against obstacle count".into(),
        x_label: "obstacles".into(),
        y_label: "ns per control step (median)".into(),
        series: vec![
            series("f32 (firmware)", &|p| p.f32_ns.median),
            series("f64 (reference loop)", &|p| p.f64_ns.median),
        ],
    });
    out.data = json!({
        "loops": loops,
        "cost_against_obstacles": points,
        "fit_f32": f32_fit,
        "fit_f64": f64_fit,
        "runs_per_loop": runs,
        "budget_s_per_point": budget_s,
        "samples_per_point": samples,
    });
    out.commands = vec!["cargo run --release -p cbfly-sim -- bench --only throughput".into()];
    out
}

#[allow(clippy::too_many_arguments)]
fn markdown(
    loops: &[LoopReport],
    points: &[CostPoint],
    f32_fit: Option<Fit>,
    f64_fit: Option<Fit>,
    runs: usize,
    budget_s: f64,
    samples: usize,
) -> String {
    let mut m = String::new();
    let _ = writeln!(
        m,
        "**Closed loops in process.** Each example scenario flies on one thread with no \
         MAVLink and no transport, in two loops measured apart:\n\n\
         - *f64 reference loop* (`closed_loop::run`, `--transport reference`): the reference, \
           the core's controller in f64, the mixer, the plant's RK4 step and one record per \
           tick (which also evaluates the barrier on the plant's true state). Building the \
           loop and the records' vector are inside the timing; writing outputs is not.\n\
         - *f32 firmware loop*: the runtime's flight controller (`cbfly_runtime::flight::\
           Flight`, what the firmware's tick runs in Mission mode: the on-board reference \
           through the governor, the airframe's law and barrier filter, the mixer) in f32, \
           built from the scenario's firmware parameters as the SITL set-up uploads them and \
           certified as before arming, around the same plant (`sitl::plant::SitlPlant`), the \
           state rounded to f32 as ODOMETRY carries it, every obstacle known from the start. \
           No record; building the controller is outside the timing. The lockstep section \
           measures the firmware through its transports.\n\n\
         Each loop runs once untimed (the check columns below: where the f32 loop ends \
         against the f64 loop, and its closest approach to an obstacle's surface), then {runs} \
         times; the table gives the median run (ns per tick = wall time / ticks) and the best \
         run.\n"
    );
    let _ = writeln!(
        m,
        "| scenario | rate | simulated | f64: ns per tick | f64: sim s per s | f64: best | \
         f32: ns per tick | f32: sim s per s | f32: best | f32 end vs f64 | f32 min surface \
         distance |\n|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
    );
    for l in loops {
        let (a, b) = (&l.reference_f64_wall_s, &l.firmware_f32_wall_s);
        let _ = writeln!(
            m,
            "| {} | {} Hz | {} s | {} | {}× | {}× | {} | {}× | {}× | {} m | {} m |",
            l.scenario,
            fmt(Some(l.control_rate_hz), 0),
            fmt(Some(l.simulated_s), 0),
            fmt(l.ns_per_tick(a), 0),
            fmt(l.sim_s_per_s(a), 0),
            fmt(l.best_sim_s_per_s(a), 0),
            fmt(l.ns_per_tick(b), 0),
            fmt(l.sim_s_per_s(b), 0),
            fmt(l.best_sim_s_per_s(b), 0),
            fmt(Some(l.f32_final_offset_m), 3),
            fmt(Some(l.f32_min_surface_m).filter(|v| v.is_finite()), 2),
        );
    }
    if let Some(l) = loops.last() {
        let f64_x = l.sim_s_per_s(&l.reference_f64_wall_s);
        let f32_x = l.sim_s_per_s(&l.firmware_f32_wall_s);
        let _ = writeln!(
            m,
            "\nFor the DFL quadrotor (Example 4, {} Hz) the f64 reference loop runs at {}× real \
             time and the f32 firmware loop at {}×; the project's earlier target for the \
             reference loop was at least 1,000× at 1 kHz{}. The f32 loop does without the \
             record and its true-state barrier, and its controller is the firmware's, with the \
             governor and certification the firmware runs; the plant (four evaluations of the \
             17-state rigid-body ODE per tick) is the same f64 code in both and a large share \
             of each tick.\n",
            fmt(Some(l.control_rate_hz), 0),
            fmt(f64_x, 0),
            fmt(f32_x, 0),
            match f64_x {
                Some(x) if x >= 1000.0 => " (met)".to_string(),
                Some(x) => format!(" (missed by {}×)", fmt(Some(1000.0 / x), 2)),
                None => String::new(),
            },
        );
    }
    let _ = writeln!(
        m,
        "**Cost against obstacle count.** The DFL quadrotor's control step — the core's \
         `DflController::step` (4th-order tracking, the order-4 barrier filter over every \
         obstacle in the slice, DFL, the thrust compensator) and the X-quad `Mixer`, the \
         applied thrust fed back — built from Example 4's parameters, in f32 (the firmware's \
         precision) and in f64 (the reference loop's). It replays {REPLAY_TICKS} consecutive \
         ticks (state and governed reference) of Example 4 as the f32 loop flew them, from \
         {REPLAY_LEAD_TICKS} ticks before the filter first engages, the compensator re-engaged \
         at the window's start. The obstacles are Example 4's (the first N of its two) and then \
         spheres 25–60 m from the flight, which the filter evaluates every tick but which never \
         become active. The core takes a slice, so N reaches 256; the firmware's own obstacle \
         table holds 32. Batch timing: {samples} samples in {budget_s} s per point, taken in \
         {PASSES} passes over all the counts, the median ns per step.\n"
    );
    let _ = writeln!(
        m,
        "| obstacles | f32 ns per step | f64 ns per step |\n|--:|--:|--:|"
    );
    for p in points {
        let _ = writeln!(
            m,
            "| {} | {} | {} |",
            p.obstacles,
            fmt(p.f32_ns.median, 1),
            fmt(p.f64_ns.median, 1)
        );
    }
    let line = |f: Option<Fit>| {
        f.map_or("not measured".to_string(), |f| {
            format!(
                "{} ns + {} ns per obstacle",
                fmt(Some(f.intercept_ns), 1),
                fmt(Some(f.slope_ns_per_obstacle), 2)
            )
        })
    };
    let _ = writeln!(
        m,
        "\nLeast-squares lines through the medians (N = 1 … 256): f32 {}; f64 {}. The \
         intercept is the obstacle-independent work (tracking law, the projection onto the \
         active obstacle's constraint, DFL's flat-state algebra, the thrust compensator, the \
         mixer's 4×4 solve); the slope is the filter's loop, which evaluates e, ‖e‖ (a square \
         root), h (with the braking term when it is on, as in Example 4) and c(u*) for every \
         obstacle to select the active one and report min h. The issue sets no goal for this item.\n",
        line(f32_fit),
        line(f64_fit),
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(active: &[usize], len: usize) -> Vec<TickInputs> {
        (0..len)
            .map(|k| TickInputs {
                state: RigidBodyState::at_rest(Vector3::new(k as f32, 0.0, 0.0), 0.0),
                reference: ReferenceSample::at_rest(Vector3::zeros(), 0.0),
                filter_active: active.contains(&k),
            })
            .collect()
    }

    #[test]
    fn the_replay_window_leads_the_first_engagement() {
        let all = inputs(&[3000, 3001], 10_000);
        let w = replay_window(&all);
        assert_eq!(w.len(), REPLAY_TICKS);
        assert_eq!(w[0].state.pos_ned_m.x, (3000 - REPLAY_LEAD_TICKS) as f32);
        // Engaged near the end: the window ends with the run.
        let late = inputs(&[9990], 10_000);
        assert_eq!(
            replay_window(&late).last().unwrap().state.pos_ned_m.x,
            9999.0
        );
        // Never engaged: from the start; a short run: all of it.
        assert_eq!(
            replay_window(&inputs(&[], 10_000))[0].state.pos_ned_m.x,
            0.0
        );
        assert_eq!(replay_window(&inputs(&[], 100)).len(), 100);
    }

    #[test]
    fn the_fit_recovers_a_linear_cost() {
        let points: Vec<CostPoint> = OBSTACLE_COUNTS
            .iter()
            .map(|&n| {
                let s = Summary {
                    n: 1,
                    median: Some(200.0 + 3.5 * n as f64),
                    ..Summary::default()
                };
                CostPoint {
                    obstacles: n,
                    f32_ns: s,
                    f64_ns: Summary::default(),
                }
            })
            .collect();
        let f = fit(&points, |p| p.f32_ns.median).unwrap();
        assert!(
            (f.intercept_ns - 200.0).abs() < 1e-9 && (f.slope_ns_per_obstacle - 3.5).abs() < 1e-9
        );
        assert!(fit(&points, |p| p.f64_ns.median).is_none());
    }

    #[test]
    fn the_firmware_loop_flies_example4_like_the_reference_loop() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let mut s = load(&path, EXAMPLES[3]).unwrap();
        s.ticks = 3000; // 3 s: off the path to the helix, before the first obstacle
        let (offset_m, min_surface_m, inputs) = check_run(&s, true).unwrap();
        assert_eq!(inputs.len(), s.ticks + 1);
        assert!(
            offset_m < 0.05,
            "f32 loop ended {offset_m} m from the f64 loop"
        );
        assert!(min_surface_m > 0.0);
    }
}
