//! `cbfly-sim bench`: every timing figure of docs/benchmarks.md in one run.
//!
//! Each section measures one thing and returns a [`SectionReport`]: figures under stable names
//! (`bench.json`'s `figures`, `null` when not measured), a Markdown block for the page, chart
//! specifications ([`Chart`]) and any raw data worth keeping. The orchestrator ([`run`]) runs
//! the sections in order, shows progress on stderr, and writes `DIR/bench.json`,
//! `DIR/benchmarks.md` and the charts' PNGs; a full run (not `--quick`) also regenerates
//! `docs/benchmarks.md` and `docs/img/bench-*.png` when run from the repository.
//!
//! Benchmarks are never pass/fail: a section that cannot measure (a tool missing, a permission
//! refused) reports `null` figures and says why. A section that fails outright (an error) is
//! reported too, and makes the command exit with 1, so a broken benchmark shows in the test
//! command, which runs `bench --quick` once.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde_json::Value;

pub mod batch;
pub mod chart;
pub mod footprint;
pub mod lockstep;
pub mod machine;
pub mod qp;
pub mod realtime;
pub mod report;
pub mod stats;
pub mod throughput;
pub mod tick;

/// What `cbfly-sim bench` was asked to do.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Shorter runs (the whole bench in under a minute).
    pub quick: bool,
    /// Where bench.json, benchmarks.md and the PNGs go.
    pub out_dir: PathBuf,
    /// The page to regenerate besides `DIR/benchmarks.md` (with its images in `img/` beside
    /// it), or none.
    pub doc: Option<PathBuf>,
    /// Only the sections whose id contains one of these (all when empty).
    pub only: Vec<String>,
    /// No progress lines.
    pub quiet: bool,
}

/// A chart a section wants drawn; the orchestrator renders it to `DIR/<file>` (PNG).
#[derive(Debug, Clone)]
pub enum Chart {
    /// Horizontal bars, one per label.
    Bars {
        /// File name, `bench-<what>.png`.
        file: String,
        /// Title.
        title: String,
        /// Axis label (with the unit).
        value_label: String,
        /// (label, value); a value that is `None` is drawn as "not measured".
        bars: Vec<(String, Option<f64>)>,
        /// Logarithmic value axis.
        log: bool,
    },
    /// Histograms of raw samples, one per series, overlaid.
    Histogram {
        /// File name.
        file: String,
        /// Title.
        title: String,
        /// Axis label of the samples (with the unit).
        x_label: String,
        /// (series name, samples).
        series: Vec<(String, Vec<f64>)>,
        /// Logarithmic count axis.
        log_count: bool,
    },
    /// Lines through points, one per series.
    Lines {
        /// File name.
        file: String,
        /// Title.
        title: String,
        /// Horizontal axis label.
        x_label: String,
        /// Vertical axis label.
        y_label: String,
        /// (series name, points).
        series: Vec<(String, Vec<(f64, f64)>)>,
    },
}

impl Chart {
    /// The chart's file name.
    pub fn file(&self) -> &str {
        match self {
            Chart::Bars { file, .. }
            | Chart::Histogram { file, .. }
            | Chart::Lines { file, .. } => file,
        }
    }
}

/// What one section measured.
#[derive(Debug, Clone, Default)]
pub struct SectionReport {
    /// Stable figure names and values (`None`: not measured, `null` in bench.json).
    pub figures: Vec<(String, Option<f64>)>,
    /// The section's Markdown block for the page (tables, what was measured, how; without its
    /// title, which the orchestrator writes).
    pub markdown: String,
    /// Charts, shown after the Markdown block.
    pub charts: Vec<Chart>,
    /// Anything else worth keeping in bench.json under `sections.<id>`.
    pub data: Value,
    /// The exact commands that reproduce the section by itself.
    pub commands: Vec<String>,
}

impl SectionReport {
    /// Adds a figure.
    pub fn figure(&mut self, name: impl Into<String>, value: Option<f64>) {
        self.figures
            .push((name.into(), value.filter(|v| v.is_finite())));
    }
}

/// A section of the bench.
pub struct Section {
    /// Stable id (`bench.json`'s `sections` key, `--only`).
    pub id: &'static str,
    /// The title on the page.
    pub title: &'static str,
    /// The stable names of the figures it reports (all present in bench.json, `null` when
    /// not measured).
    pub figure_names: &'static [&'static str],
    /// Runs it.
    pub run: fn(&mut Ctx) -> Result<SectionReport, String>,
}

/// The sections, in the page's order.
pub fn sections() -> Vec<Section> {
    vec![
        Section {
            id: "tick",
            title: "One firmware tick, by stage",
            figure_names: tick::FIGURES,
            run: tick::run,
        },
        Section {
            id: "qp",
            title: "The closed-form filter against QP solvers",
            figure_names: qp::FIGURES,
            run: qp::run,
        },
        Section {
            id: "realtime",
            title: "Real-time loop quality against cyclictest",
            figure_names: realtime::FIGURES,
            run: realtime::run,
        },
        Section {
            id: "lockstep",
            title: "Lockstep SITL throughput by transport",
            figure_names: lockstep::FIGURES,
            run: lockstep::run,
        },
        Section {
            id: "throughput",
            title: "In-process simulator throughput, and cost against obstacle count",
            figure_names: throughput::FIGURES,
            run: throughput::run,
        },
        Section {
            id: "footprint",
            title: "Footprint on thumbv7em-none-eabihf",
            figure_names: footprint::FIGURES,
            run: footprint::run,
        },
    ]
}

/// What a section gets: the options, a scratch directory and the progress line.
pub struct Ctx {
    /// The options.
    pub options: BenchOptions,
    /// A scratch directory for this section (under `DIR/work/<id>`), created empty.
    pub work_dir: PathBuf,
    section: String,
    started: Instant,
}

impl Ctx {
    /// Shorter runs.
    pub fn quick(&self) -> bool {
        self.options.quick
    }

    /// Prints a progress line for the running section (stderr).
    pub fn progress(&self, what: &str) {
        if !self.options.quiet {
            eprintln!(
                "bench [{:6.1} s] {}: {what}",
                self.started.elapsed().as_secs_f64(),
                self.section
            );
        }
    }

    /// This executable: `cbfly-sim`, whose `firmware` subcommand is the firmware.
    pub fn exe(&self) -> Result<PathBuf, String> {
        std::env::current_exe().map_err(|e| format!("cannot find this executable: {e}"))
    }

    /// The repository root, when the bench runs from a checkout (the crate's parent directory
    /// at build time, if it still exists).
    pub fn repo_root(&self) -> Option<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()?
            .to_path_buf();
        root.join("Cargo.toml").exists().then_some(root)
    }
}

/// One section's outcome.
pub struct Outcome {
    /// The section.
    pub id: &'static str,
    /// Its title.
    pub title: &'static str,
    /// What it measured, or why it failed.
    pub result: Result<SectionReport, String>,
    /// Wall time of the section \[s\].
    pub wall_s: f64,
}

/// Runs the bench: every selected section, then the outputs. Returns the outcomes (the caller
/// decides the exit status).
pub fn run(options: &BenchOptions) -> Result<Vec<Outcome>, String> {
    std::fs::create_dir_all(&options.out_dir)
        .map_err(|e| format!("cannot create {}: {e}", options.out_dir.display()))?;
    let started = Instant::now();
    let all = sections();
    let selected: Vec<&Section> = all
        .iter()
        .filter(|s| {
            options.only.is_empty() || options.only.iter().any(|o| s.id.contains(o.as_str()))
        })
        .collect();
    let mut outcomes = Vec::new();
    for (i, s) in selected.iter().enumerate() {
        let work_dir = options.out_dir.join("work").join(s.id);
        let _ = std::fs::remove_dir_all(&work_dir);
        std::fs::create_dir_all(&work_dir)
            .map_err(|e| format!("cannot create {}: {e}", work_dir.display()))?;
        let mut ctx = Ctx {
            options: options.clone(),
            work_dir,
            section: format!("[{}/{}] {}", i + 1, selected.len(), s.id),
            started,
        };
        ctx.progress("start");
        let t0 = Instant::now();
        let result = (s.run)(&mut ctx);
        let wall_s = t0.elapsed().as_secs_f64();
        match &result {
            Ok(_) => ctx.progress(&format!("done in {wall_s:.1} s")),
            Err(e) => ctx.progress(&format!("FAILED after {wall_s:.1} s: {e}")),
        }
        outcomes.push(Outcome {
            id: s.id,
            title: s.title,
            result,
            wall_s,
        });
    }
    report::write(options, &outcomes, started.elapsed().as_secs_f64())?;
    Ok(outcomes)
}
