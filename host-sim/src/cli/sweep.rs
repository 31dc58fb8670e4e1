//! `cbfly-sim sweep`: the speed sweep of docs/safety.md ([`crate::sweep`]), every case flown
//! in process on `N` threads (default: the available parallelism). It writes `DIR` (default
//! `out/sweep/`): sweep.json (every outcome), sweep.md (the worst case per airframe, design
//! and speed), sweep.svg and sweep.png (the same against speed).

use std::io::Write;
use std::process::ExitCode;

use super::progress::Progress;
use super::SweepArgs;
use crate::sweep;

/// A duration \[s\] as `4.2 s`, `42 s` or `4 min 02 s`.
pub fn format_duration(s: f64) -> String {
    let s = s.max(0.0);
    if s < 9.95 {
        return format!("{s:.1} s");
    }
    let whole = s.round() as u64;
    if whole < 60 {
        format!("{whole} s")
    } else {
        format!("{} min {:02} s", whole / 60, whole % 60)
    }
}

/// The sweep's progress line after `done` of `total` cases in `elapsed_s`.
fn sweep_progress_line(done: usize, total: usize, elapsed_s: f64) -> String {
    let rate = done as f64 / elapsed_s.max(1e-9);
    let left_s = (total - done.min(total)) as f64 / rate.max(1e-9);
    format!(
        "sweep: {done}/{total} cases, {rate:.1} cases/s, {} left",
        format_duration(left_s)
    )
}

/// Runs `cbfly-sim sweep` with `args`: flies the grid, writes the outputs, prints a line per
/// airframe.
pub fn main(args: &SweepArgs) -> ExitCode {
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        eprintln!("cbfly-sim: cannot create {}: {e}", args.out.display());
        return ExitCode::from(1);
    }
    let cases = sweep::grid(args.quick);
    let show = !args.quiet;
    let bar = Progress::new(args.quiet, sweep_progress_line);
    let progress = |done: usize, total: usize| bar.report(done, total);
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get),
        |n| n as usize,
    );
    if show {
        eprintln!(
            "sweep: {} cases on {jobs} thread{}",
            cases.len(),
            if jobs == 1 { "" } else { "s" }
        );
    }
    let outcomes = sweep::run_all(&cases, jobs, &progress);
    let studies = sweep::Studies {
        helix: sweep::run_helix(jobs),
        wind: sweep::run_wind(jobs),
    };
    let wall_s = bar.elapsed_s();
    bar.finish();
    match sweep::write_outputs(&args.out, args.quick, &outcomes, &studies) {
        Ok(files) => {
            let mut out = std::io::stdout().lock();
            for line in sweep::airframe_lines(&outcomes) {
                let _ = writeln!(out, "{line}");
            }
            let _ = writeln!(
                out,
                "sweep: {} cases in {}; wrote {}, {}, {}, {}",
                outcomes.len(),
                format_duration(wall_s),
                files.json.display(),
                files.markdown.display(),
                files.picture_svg.display(),
                files.picture_png.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("cbfly-sim: cannot write {}: {e}", args.out.display());
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_has_the_count_the_rate_and_the_time_left() {
        assert_eq!(
            sweep_progress_line(50, 200, 10.0),
            "sweep: 50/200 cases, 5.0 cases/s, 30 s left"
        );
        assert_eq!(
            sweep_progress_line(10, 1000, 10.0),
            "sweep: 10/1000 cases, 1.0 cases/s, 16 min 30 s left"
        );
        assert_eq!(format_duration(0.42), "0.4 s");
    }
}
