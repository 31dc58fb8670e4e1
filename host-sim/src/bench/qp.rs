//! The closed-form safety filter against QP solvers on the same CBF-QP (issue 11, item 3).
//!
//! For barrier orders r = 2 (the paper's (9), μ = 0.05) and r = 4 (Remark 4's (20), μ = 0.05,
//! q = 8) and N = 1, 8, 32 sphere obstacles, every measurement cycles through the same fixed
//! pool of 256 random scenes ([`scenes`]), in f64 on the host:
//!
//! - **filter**: `BarrierFilter::apply` (nearest selection, closed-form projection, all its
//!   diagnostics), blend band 0 (the paper's hard switch), so that where h ≤ δ₁ the filter is
//!   exactly the QP's solution;
//! - **selection**: the nearest selection alone, which a QP controller needs too;
//! - **clarabel, set up once**: selection, then the QP's data updated in place and solved
//!   ([`solvers::ClarabelOnce`]) — the QP side's best case, as the issue asks;
//! - **clarabel, set up per solve**: selection, `DefaultSolver::new` and `solve()` (what a
//!   controller that builds its QP every tick does);
//! - **OSQP, set up once, warm-started** (feature `osqp`): selection, `update_lin_cost`,
//!   `update_A`, `update_bounds`, `solve()` ([`solvers::OsqpOnce`]).
//!
//! Before timing, each QP solution is compared with the filter's command wherever the two are
//! the same problem (h ≤ δ₁, or c(u*) ≥ 0): clarabel must agree to 1e-6 relative (1e-4 within
//! 0.5 of the constraint's boundary, where an interior-point method at default tolerances
//! resolves u only to about the square root of its gap tolerance; there a re-solve at 1e-13
//! must agree to 1e-6); OSQP's worst and median differences are reported. Timing: [`batch::time_calls_ns`], batches of back-to-back calls, the median over
//! the samples. Ratio: the QP's median over the filter's.

pub mod scenes;
pub mod solvers;

use std::fmt::Write as _;
use std::hint::black_box;

use cbfly_core::barrier::{BarrierFilter, BarrierGains};
use nalgebra::Vector3;
use serde::Serialize;
use serde_json::json;

use super::stats::{fmt, ratio, summarize, Summary};
use super::{batch, Chart, Ctx, SectionReport};
use scenes::{nearest_terms, Scene, DELTA1_M2, POOL};
use solvers::{clarabel_settings, clarabel_setup_solve, clarabel_tight_settings, ClarabelOnce};

/// The figures this section reports: the headline at r = 4 (the DFL quadrotor's barrier
/// order), and the ratios at r = 2.
pub const FIGURES: &[&str] = &[
    "filter_vs_clarabel_ratio_8",
    "filter_vs_osqp_ratio_8",
    "filter_vs_clarabel_ratio_1",
    "filter_vs_clarabel_ratio_32",
    "filter_vs_osqp_ratio_1",
    "filter_vs_osqp_ratio_32",
    "filter_vs_clarabel_setup_ratio_8",
    "filter_ns_median_1",
    "filter_ns_median_8",
    "filter_ns_median_32",
    "clarabel_ns_median_1",
    "clarabel_ns_median_8",
    "clarabel_ns_median_32",
    "clarabel_setup_ns_median_8",
    "osqp_ns_median_1",
    "osqp_ns_median_8",
    "osqp_ns_median_32",
    "filter_vs_clarabel_ratio_r2_1",
    "filter_vs_clarabel_ratio_r2_8",
    "filter_vs_clarabel_ratio_r2_32",
    "filter_vs_osqp_ratio_r2_1",
    "filter_vs_osqp_ratio_r2_8",
    "filter_vs_osqp_ratio_r2_32",
];

/// Obstacle counts.
const COUNTS: [usize; 3] = [1, 8, 32];
/// Relative agreement required of clarabel away from the constraint's boundary.
const AGREE_REL: f64 = 1e-6;
/// Within this distance of u* from the boundary, |c(u*)|/(μ_r‖e‖) \[m/sʳ\], clarabel at its
/// default tolerances is checked to [`AGREE_REL_LOOSE`], and at tight ones to [`AGREE_REL`].
const NEAR_BOUNDARY: f64 = 0.5;
/// Relative agreement required of clarabel near the boundary at default tolerances.
const AGREE_REL_LOOSE: f64 = 1e-4;
/// OSQP's ideal warm start: each scene solved this many times in a row.
const REPEATS: usize = 64;

/// Timing plan: the budget of one measurement \[s\] and its samples.
#[derive(Debug, Clone, Copy)]
struct Plan {
    budget_s: f64,
    samples: usize,
}

/// The agreement check of one pool (module header).
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct Agreement {
    /// Scenes where the nearest obstacle has h ≤ δ₁.
    below_delta1: usize,
    /// Scenes where the filter changed u*.
    engaged: usize,
    /// Scenes compared (same problem), away from the boundary / near it.
    compared: usize,
    compared_near: usize,
    /// Worst ‖u_qp − u‖ / max(1, ‖u‖) of clarabel (set up once): away / near the boundary, and
    /// near the boundary at tight tolerances.
    clarabel_worst_rel: f64,
    clarabel_worst_rel_near: f64,
    clarabel_worst_rel_near_tight: f64,
    /// Mean interior-point iterations.
    clarabel_iterations_mean: f64,
    /// OSQP: scenes compared, worst and median relative difference, scenes beyond
    /// 10 × eps, mean ADMM iterations (all `None` without the feature).
    osqp_compared: Option<usize>,
    osqp_worst_rel: Option<f64>,
    osqp_median_rel: Option<f64>,
    osqp_beyond_tolerance: Option<usize>,
    osqp_iterations_mean: Option<f64>,
}

/// One (r, N): the timings (ns per call) and the check.
#[derive(Debug, Clone, Serialize)]
struct PoolReport {
    r: usize,
    n: usize,
    filter_ns: Summary,
    selection_ns: Summary,
    clarabel_ns: Summary,
    clarabel_setup_ns: Summary,
    osqp_ns: Option<Summary>,
    /// OSQP with each scene solved [`REPEATS`] times in a row (warm start at the solution).
    osqp_repeat_ns: Option<Summary>,
    agreement: Agreement,
}

impl PoolReport {
    fn clarabel_ratio(&self) -> Option<f64> {
        ratio(self.clarabel_ns.median, self.filter_ns.median)
    }
    fn clarabel_setup_ratio(&self) -> Option<f64> {
        ratio(self.clarabel_setup_ns.median, self.filter_ns.median)
    }
    fn osqp_ratio(&self) -> Option<f64> {
        ratio(self.osqp_ns.and_then(|s| s.median), self.filter_ns.median)
    }
}

/// ‖a − b‖ / max(1, ‖b‖).
fn rel_diff(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a - b).norm() / b.norm().max(1.0)
}

/// The agreement check of one pool; an error names the scene that disagrees.
fn check<const R: usize>(
    filter: &BarrierFilter<f64, R>,
    pool: &[Scene<R>],
) -> Result<Agreement, String> {
    let gains = filter.gains();
    let settings = clarabel_settings();
    let tight = clarabel_tight_settings();
    let first = nearest_terms(gains, &pool[0].z, &pool[0].obstacles);
    let mut clarabel = ClarabelOnce::new(&settings, &pool[0].u_star, &first);
    let mut a = Agreement::default();
    let mut iterations = 0u64;
    #[cfg(feature = "osqp")]
    let mut osqp = solvers::OsqpOnce::new(&pool[0].u_star, &first)?;
    #[cfg(feature = "osqp")]
    let (mut o_rel, mut o_beyond, mut o_iterations) = (Vec::new(), 0usize, 0u64);
    for (k, scene) in pool.iter().enumerate() {
        let where_ = || format!("r = {R}, N = {}, scene {k}", scene.obstacles.len());
        let out = filter.apply(&scene.z, scene.u_star, &scene.obstacles);
        let active = out
            .diagnostics
            .active
            .ok_or_else(|| format!("{}: the filter has no active obstacle", where_()))?;
        let terms = nearest_terms(gains, &scene.z, &scene.obstacles);
        if terms.h_m2 != active.h_m2 {
            return Err(format!("{}: not the filter's nearest obstacle", where_()));
        }
        let in_d1 = terms.h_m2 <= DELTA1_M2;
        let c_neg = terms.constraint(&scene.u_star) < 0.0;
        a.below_delta1 += usize::from(in_d1);
        a.engaged += usize::from(out.diagnostics.filter_active);
        let (u_qp, it) = clarabel.solve(&scene.u_star, &terms);
        iterations += u64::from(it);
        #[cfg(feature = "osqp")]
        let o = osqp.solve(&scene.u_star, &terms);
        #[cfg(feature = "osqp")]
        {
            o_iterations += u64::from(o.iterations);
        }
        // Above δ₁ with c(u*) < 0 the filter passes u* through by design while the QP still
        // enforces c ≥ 0: a different problem, timed but not compared.
        if !in_d1 && c_neg {
            continue;
        }
        let u_qp = u_qp.ok_or_else(|| format!("{}: clarabel did not solve", where_()))?;
        let rel = rel_diff(&u_qp, &out.command);
        let boundary_m =
            terms.constraint(&scene.u_star).abs() / (terms.input_gain * terms.offset_m.norm());
        if boundary_m >= NEAR_BOUNDARY {
            if rel > AGREE_REL {
                return Err(format!("{}: clarabel differs by {rel:e}", where_()));
            }
            a.compared += 1;
            a.clarabel_worst_rel = a.clarabel_worst_rel.max(rel);
        } else {
            let (u_tight, _) = clarabel_setup_solve(&tight, &scene.u_star, &terms);
            let u_tight =
                u_tight.ok_or_else(|| format!("{}: clarabel (tight) did not solve", where_()))?;
            let rel_tight = rel_diff(&u_tight, &out.command);
            if rel > AGREE_REL_LOOSE || rel_tight > AGREE_REL {
                return Err(format!(
                    "{}: clarabel differs by {rel:e} ({rel_tight:e} at tight tolerances)",
                    where_()
                ));
            }
            a.compared_near += 1;
            a.clarabel_worst_rel_near = a.clarabel_worst_rel_near.max(rel);
            a.clarabel_worst_rel_near_tight = a.clarabel_worst_rel_near_tight.max(rel_tight);
        }
        #[cfg(feature = "osqp")]
        {
            let rel = o.u.map_or(f64::INFINITY, |u| rel_diff(&u, &out.command));
            o_rel.push(rel);
            o_beyond += usize::from(rel > 10.0 * solvers::OSQP_EPS);
        }
    }
    a.clarabel_iterations_mean = iterations as f64 / pool.len() as f64;
    #[cfg(feature = "osqp")]
    {
        let rel = summarize(&o_rel);
        a.osqp_compared = Some(rel.n);
        a.osqp_worst_rel = rel.max;
        a.osqp_median_rel = rel.median;
        a.osqp_beyond_tolerance = Some(o_beyond);
        a.osqp_iterations_mean = Some(o_iterations as f64 / pool.len() as f64);
    }
    Ok(a)
}

/// Times every side on one pool.
fn measure<const R: usize>(
    ctx: &Ctx,
    gains: BarrierGains<f64, R>,
    n: usize,
    plan: Plan,
) -> Result<PoolReport, String> {
    let filter = BarrierFilter::new(gains, 0.0).map_err(|e| format!("filter: {e}"))?;
    let pool = scenes::pool::<R>(n);
    let agreement = check(&filter, &pool)?;
    let scene = |i: usize| &pool[i & (POOL - 1)];
    let time =
        |f: &mut dyn FnMut(usize)| summarize(&batch::time_calls_ns(plan.budget_s, plan.samples, f));
    ctx.progress(&format!("r = {R}, N = {n}: filter, selection, clarabel"));

    let filter_ns = time(&mut |i| {
        let s = scene(i);
        black_box(filter.apply(
            black_box(&s.z),
            black_box(s.u_star),
            black_box(&s.obstacles),
        ));
    });
    let selection_ns = time(&mut |i| {
        let s = scene(i);
        black_box(nearest_terms(
            &gains,
            black_box(&s.z),
            black_box(&s.obstacles),
        ));
    });
    let settings = clarabel_settings();
    let first = nearest_terms(&gains, &pool[0].z, &pool[0].obstacles);
    let mut once = ClarabelOnce::new(&settings, &pool[0].u_star, &first);
    let clarabel_ns = time(&mut |i| {
        let s = scene(i);
        let terms = nearest_terms(&gains, black_box(&s.z), black_box(&s.obstacles));
        black_box(once.solve(black_box(&s.u_star), &terms));
    });
    let clarabel_setup_ns = time(&mut |i| {
        let s = scene(i);
        let terms = nearest_terms(&gains, black_box(&s.z), black_box(&s.obstacles));
        black_box(clarabel_setup_solve(
            &settings,
            black_box(&s.u_star),
            &terms,
        ));
    });
    #[cfg(feature = "osqp")]
    let (osqp_ns, osqp_repeat_ns) = {
        ctx.progress(&format!("r = {R}, N = {n}: OSQP"));
        let mut osqp = solvers::OsqpOnce::new(&pool[0].u_star, &first)?;
        let mut solve = |s: &Scene<R>| {
            let terms = nearest_terms(&gains, black_box(&s.z), black_box(&s.obstacles));
            black_box(osqp.solve(black_box(&s.u_star), &terms));
        };
        let unrelated = time(&mut |i| solve(scene(i)));
        let repeated = time(&mut |i| solve(scene(i / REPEATS)));
        (Some(unrelated), Some(repeated))
    };
    #[cfg(not(feature = "osqp"))]
    let (osqp_ns, osqp_repeat_ns) = (None, None);
    Ok(PoolReport {
        r: R,
        n,
        filter_ns,
        selection_ns,
        clarabel_ns,
        clarabel_setup_ns,
        osqp_ns,
        osqp_repeat_ns,
        agreement,
    })
}

/// Runs the section.
pub fn run(ctx: &mut Ctx) -> Result<SectionReport, String> {
    let pools = 2 * COUNTS.len();
    let measurements_per_pool = if cfg!(feature = "osqp") { 6 } else { 4 };
    let total_s = if ctx.quick() { 5.0 } else { 80.0 };
    let plan = Plan {
        budget_s: total_s / (pools * measurements_per_pool) as f64,
        samples: if ctx.quick() { 25 } else { 200 },
    };
    let r2 = BarrierGains::order2(0.05).map_err(|e| format!("gains: {e}"))?;
    let r4 = BarrierGains::remark4(0.05, 8.0).map_err(|e| format!("gains: {e}"))?;
    let mut reports = Vec::new();
    for n in COUNTS {
        reports.push(measure::<2>(ctx, r2, n, plan)?);
    }
    for n in COUNTS {
        reports.push(measure::<4>(ctx, r4, n, plan)?);
    }
    Ok(report(&reports, plan))
}

fn find(reports: &[PoolReport], r: usize, n: usize) -> Option<&PoolReport> {
    reports.iter().find(|p| p.r == r && p.n == n)
}

fn report(reports: &[PoolReport], plan: Plan) -> SectionReport {
    let mut out = SectionReport::default();
    for n in COUNTS {
        let p = find(reports, 4, n);
        out.figure(
            format!("filter_vs_clarabel_ratio_{n}"),
            p.and_then(PoolReport::clarabel_ratio),
        );
        out.figure(
            format!("filter_vs_osqp_ratio_{n}"),
            p.and_then(PoolReport::osqp_ratio),
        );
        out.figure(
            format!("filter_ns_median_{n}"),
            p.and_then(|p| p.filter_ns.median),
        );
        out.figure(
            format!("clarabel_ns_median_{n}"),
            p.and_then(|p| p.clarabel_ns.median),
        );
        out.figure(
            format!("osqp_ns_median_{n}"),
            p.and_then(|p| p.osqp_ns.and_then(|s| s.median)),
        );
        let p2 = find(reports, 2, n);
        out.figure(
            format!("filter_vs_clarabel_ratio_r2_{n}"),
            p2.and_then(PoolReport::clarabel_ratio),
        );
        out.figure(
            format!("filter_vs_osqp_ratio_r2_{n}"),
            p2.and_then(PoolReport::osqp_ratio),
        );
    }
    let p8 = find(reports, 4, 8);
    out.figure(
        "filter_vs_clarabel_setup_ratio_8",
        p8.and_then(PoolReport::clarabel_setup_ratio),
    );
    out.figure(
        "clarabel_setup_ns_median_8",
        p8.and_then(|p| p.clarabel_setup_ns.median),
    );
    out.markdown = markdown(reports, plan);
    out.charts.push(Chart::Bars {
        file: "bench-qp.png".into(),
        title: "How many times longer a QP solve takes than the closed-form filter".into(),
        value_label: "QP time / filter time (same CBF-QP)".into(),
        bars: reports
            .iter()
            .flat_map(|p| {
                let label = |what: &str| format!("{what} r={} N={}", p.r, p.n);
                [
                    (label("clarabel"), p.clarabel_ratio()),
                    (label("clarabel per-solve setup"), p.clarabel_setup_ratio()),
                    (label("OSQP"), p.osqp_ratio()),
                ]
            })
            .collect(),
        log: true,
    });
    out.data = json!({ "pools": reports, "budget_s_per_measurement": plan.budget_s, "samples": plan.samples });
    out.commands = vec![
        "./scripts/fetch-qdldl  # QDLDL's source for building OSQP offline (needs cmake)".into(),
        "cargo run --release -p cbfly-sim --features osqp -- bench --only qp".into(),
    ];
    out
}

/// A duration in ns as the table shows it: ns below 1 µs, else µs.
fn dur(ns: Option<f64>) -> String {
    match ns {
        Some(v) if v < 1000.0 => format!("{} ns", fmt(Some(v), 1)),
        Some(v) => format!("{} µs", fmt(Some(v / 1000.0), 2)),
        None => "—".into(),
    }
}

fn times(v: Option<f64>) -> String {
    match v {
        Some(_) => format!("{}×", fmt(v, 0)),
        None => "—".into(),
    }
}

fn markdown(reports: &[PoolReport], plan: Plan) -> String {
    let mut m = String::new();
    let osqp_built = cfg!(feature = "osqp");
    let _ = writeln!(
        m,
        "The closed-form filter (`BarrierFilter::apply`) against two QP solvers, [clarabel] \
         0.11 (interior point) and [OSQP] 1.0 (ADMM, the solver of most CBF papers and of \
         cbfkit), solving the same CBF-QP: min ½‖u − u*‖² s.t. c(u) = c_drift + μ_r eᵀu ≥ 0 \
         for the nearest obstacle (the paper activates only the nearest, Sect. III-C). All in \
         f64 on the host, release profile.\n\n\
         [clarabel]: https://clarabel.org\n[OSQP]: https://osqp.org\n"
    );
    let _ = writeln!(
        m,
        "**What is timed.** For r = 2 (the paper's (9), μ = 0.05) and r = 4 (Remark 4's (20), \
         μ = 0.05, q = 8) and N = 1, 8, 32 sphere obstacles, each measurement cycles through \
         a pool of {POOL} fixed-seed scenes (position ±6 m, higher derivatives ±3·2^(j−2), \
         u* ±60, the nearest obstacle 0.9–1.9 m away at a random index, the others 0.5–8 m \
         farther; δ = 0.5 m², δ₁ = 3 m²):\n\n\
         - *filter*: nearest selection, closed-form projection and every diagnostic; blend \
           band 0 (the paper's hard switch), so that where h ≤ δ₁ it is exactly the QP's \
           solution;\n\
         - *selection*: the nearest selection alone (`ChainSums`, `BarrierTerms` per \
           obstacle), which every QP variant below also runs before its solve;\n\
         - *clarabel, set up once*: the solver is built once; per scene its q, A and b are \
           updated in place (`update_q`, `update_A`, `update_b`, presolve off as updating \
           requires) and `solve()` runs. This is the QP side's best case: an interior-point \
           method cannot be warm-started, and clarabel 0.11 offers no warm start;\n\
         - *clarabel, set up per solve*: `DefaultSolver::new` + `solve()` per scene, what a \
           controller that builds its QP every tick does;\n\
         - *OSQP, set up once, warm-started*: the problem is built once; per scene \
           `update_lin_cost`, `update_A` (same sparsity) and `update_bounds`, then `solve()` \
           warm-started from the previous solution; eps_abs = eps_rel = {eps:e} (cvxpy's \
           defaults for OSQP, as CBF-QP controllers set it; OSQP's own default is 1e-3), \
           polishing off (OSQP's default; OSQP 1.0 also prints a line on stdout, whatever \
           `verbose` says, whenever polishing finds no active constraint), other settings \
           OSQP's defaults. OSQP is C, built by `osqp-sys` with \
           cmake, with its profiling timers on (the crate's build);\n\
         - *OSQP, warm at the solution*: the same, but each scene solved {REPEATS} times in a \
           row, so that all but the first solve start at their own solution — a lower bound \
           for OSQP along a trajectory whose consecutive ticks are close, where the scenes \
           above are unrelated random draws.\n",
        eps = solvers::OSQP_EPS
    );
    let _ = writeln!(
        m,
        "**How.** `std::time::Instant` around batches of back-to-back calls (the batch sized \
         from a calibration run so that {} samples fill {:.2} s per measurement), inputs and \
         outputs through `std::hint::black_box`; the figure is the median of the samples' ns \
         per call, the ratio the QP's median over the filter's. bench.json's headline figures \
         (`filter_vs_clarabel_ratio_8`, `filter_vs_osqp_ratio_8`, …) are at r = 4, the order \
         the DFL quadrotor flies; the r = 2 ratios carry `_r2_`.\n",
        plan.samples, plan.budget_s
    );
    if !osqp_built {
        let _ = writeln!(
            m,
            "**OSQP was not measured in this run**: this `cbfly-sim` was built without the \
             `osqp` feature (OSQP is C; building it needs cmake and QDLDL's source, which \
             `scripts/fetch-qdldl` fetches). Its figures are null.\n"
        );
    }
    for r in [2, 4] {
        let _ = writeln!(m, "Order r = {r}:\n");
        let _ = writeln!(
            m,
            "| N | filter | selection | clarabel, set up once | ratio | clarabel, set up per \
             solve | ratio | OSQP, set up once, warm | ratio | OSQP, warm at the solution |\n\
             |--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
        );
        for p in reports.iter().filter(|p| p.r == r) {
            let _ = writeln!(
                m,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                p.n,
                dur(p.filter_ns.median),
                dur(p.selection_ns.median),
                dur(p.clarabel_ns.median),
                times(p.clarabel_ratio()),
                dur(p.clarabel_setup_ns.median),
                times(p.clarabel_setup_ratio()),
                dur(p.osqp_ns.and_then(|s| s.median)),
                times(p.osqp_ratio()),
                dur(p.osqp_repeat_ns.and_then(|s| s.median)),
            );
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(
        m,
        "**Agreement** (before timing, outside it): ‖u_qp − u‖ / max(1, ‖u‖) in every scene \
         where the QP and the filter are the same problem (h ≤ δ₁, or c(u*) ≥ 0; in the other \
         scenes the filter passes u* through above δ₁ by design while the QP still enforces \
         c ≥ 0 — they are timed, not compared). clarabel (set up once, updated) must agree to \
         {AGREE_REL:e} where u* is at least {NEAR_BOUNDARY} from the constraint's boundary, \
         |c(u*)|/(μ_r‖e‖); closer to it an interior-point method at default tolerances \
         resolves u only to about the square root of its gap tolerance, so there it must agree \
         to {AGREE_REL_LOOSE:e}, and a re-solve at tolerances 1e-13 to {AGREE_REL:e}. The \
         section fails otherwise. OSQP's worst and median differences are reported, with the \
         scenes beyond 10 × eps (a failed solve counts there).\n"
    );
    let _ = writeln!(
        m,
        "| r | N | h ≤ δ₁ | filter engaged | compared (far / near boundary) | clarabel worst \
         (far / near / near at 1e-13) | clarabel iterations | OSQP worst / median | OSQP \
         beyond 10 × eps | OSQP iterations |\n\
         |--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|"
    );
    let sci = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.1e}"));
    for p in reports {
        let a = &p.agreement;
        let _ = writeln!(
            m,
            "| {} | {} | {} / {POOL} | {} / {POOL} | {} / {} | {} / {} / {} | {:.1} | {} / {} \
             | {} | {} |",
            p.r,
            p.n,
            a.below_delta1,
            a.engaged,
            a.compared,
            a.compared_near,
            sci(Some(a.clarabel_worst_rel)),
            sci((a.compared_near > 0).then_some(a.clarabel_worst_rel_near)),
            sci((a.compared_near > 0).then_some(a.clarabel_worst_rel_near_tight)),
            a.clarabel_iterations_mean,
            sci(a.osqp_worst_rel),
            sci(a.osqp_median_rel),
            a.osqp_beyond_tolerance
                .map_or("—".into(), |v| v.to_string()),
            fmt(a.osqp_iterations_mean, 1),
        );
    }
    let _ = writeln!(m);
    m.push_str(&where_the_time_goes(reports));
    m
}

/// The prose under the tables, from the measured figures.
fn where_the_time_goes(reports: &[PoolReport]) -> String {
    let mut m = String::new();
    let range = |f: &dyn Fn(&PoolReport) -> Option<f64>| {
        let v: Vec<f64> = reports.iter().filter_map(f).collect();
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (!v.is_empty()).then_some((lo, hi))
    };
    let span = |r: Option<(f64, f64)>, f: &dyn Fn(Option<f64>) -> String| {
        r.map_or("—".to_string(), |(lo, hi)| {
            format!("{}–{}", f(Some(lo)), f(Some(hi)))
        })
    };
    let _ = writeln!(m, "**Where the time goes.**\n");
    let once = range(&|p| p.clarabel_ns.median);
    let setup = range(
        &|p| match (p.clarabel_setup_ns.median, p.clarabel_ns.median) {
            (Some(a), Some(b)) => Some(a - b),
            _ => None,
        },
    );
    let iters = range(&|p| Some(p.agreement.clarabel_iterations_mean));
    let _ = writeln!(
        m,
        "- clarabel's cost hardly depends on N or r: the QP has 3 variables and 1 constraint \
         whatever the scene. Set up once it takes {} per solve, {:.1}–{:.1} interior-point \
         iterations on average (each a numeric LDLᵀ factorisation of the KKT system, solves \
         with iterative refinement, a line search, residuals and termination checks, and its \
         always-on internal timers). Building the solver every tick adds {} (copying and \
         equilibrating the data, assembling the KKT matrix, the symbolic factorisation, \
         allocating every work vector).",
        span(once, &dur),
        iters.map_or(f64::NAN, |r| r.0),
        iters.map_or(f64::NAN, |r| r.1),
        span(setup, &dur),
    );
    if cfg!(feature = "osqp") {
        let o = range(&|p| p.osqp_ns.and_then(|s| s.median));
        let oi = range(&|p| p.agreement.osqp_iterations_mean);
        let _ = writeln!(
            m,
            "- OSQP set up once and warm-started takes {} per solve on unrelated scenes, {} \
             ADMM iterations on average. Warm-started at the solution itself (the ideal warm \
             start) it still takes {}: changing the constraint row (`update_A`) makes it \
             refactor its KKT matrix on every solve, and each solve runs its residual and \
             termination checks and its profiling timers whatever the start.",
            span(o, &dur),
            span(oi, &|v| fmt(v, 1)),
            span(range(&|p| p.osqp_repeat_ns.and_then(|s| s.median)), &dur),
        );
    }
    let f1 = range(&|p| (p.n == 1).then_some(p.filter_ns.median).flatten());
    let f_32 = range(&|p| (p.n == 32).then_some(p.filter_ns.median).flatten());
    let s32 = range(&|p| (p.n == 32).then_some(p.selection_ns.median).flatten());
    let _ = writeln!(
        m,
        "- The filter takes {} with one obstacle and {} with 32: the projection itself is the \
         one-obstacle cost; the rest is the O(N) loop over the obstacles (e, ‖e‖, h, c for \
         each, for the selection and the min-h diagnostic). A QP controller needs the \
         selection too ({} at N = 32, included in every QP time above), so the end-to-end \
         ratio falls as N grows while the ratio of the solves alone stays near the N = 1 \
         one.",
        span(f1, &dur),
        span(f_32, &dur),
        span(s32, &dur),
    );
    let _ = writeln!(
        m,
        "- The issue sets no numeric goal for this item; the ratios above are the result. The \
         multi-obstacle CBF-QP with one row per obstacle is a different problem (at r = 4 it \
         can be infeasible when the obstacles surround the vehicle, which the nearest-only \
         activation avoids) and is not timed here.\n"
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clarabel_set_up_once_agrees_with_the_filter_on_a_pool() {
        let filter = BarrierFilter::new(BarrierGains::order2(0.05).unwrap(), 0.0).unwrap();
        let pool = scenes::pool::<2>(8);
        let a = check(&filter, &pool).expect("clarabel agrees");
        assert!(a.compared > POOL / 2, "{a:?}");
        assert!(a.clarabel_worst_rel <= AGREE_REL);
        assert!(a.engaged > 0 && a.engaged <= a.below_delta1);
    }

    #[cfg(feature = "osqp")]
    #[test]
    fn osqp_set_up_once_solves_every_compared_scene_near_the_filter() {
        let filter = BarrierFilter::new(BarrierGains::remark4(0.05, 8.0).unwrap(), 0.0).unwrap();
        let a = check(&filter, &scenes::pool::<4>(8)).expect("clarabel agrees");
        assert_eq!(a.osqp_compared, Some(a.compared + a.compared_near));
        assert!(
            a.osqp_median_rel.unwrap() <= 10.0 * solvers::OSQP_EPS,
            "{a:?}"
        );
        assert!(a.osqp_iterations_mean.unwrap() >= 1.0);
    }

    #[test]
    fn durations_and_ratios_format_for_the_tables() {
        assert_eq!(dur(Some(51.44)), "51.4 ns");
        assert_eq!(dur(Some(13_730.0)), "13.73 µs");
        assert_eq!(dur(None), "—");
        assert_eq!(times(Some(266.6)), "267×");
        assert_eq!(times(None), "—");
    }
}
