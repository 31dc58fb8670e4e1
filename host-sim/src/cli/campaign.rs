//! `cbfly-sim campaign`: flies a campaign ([`crate::campaign`]) or a slice of it on `J`
//! threads with a progress line (rate and time left), or merges slices; writes the outputs
//! and prints one line per airframe.
//!
//! Exit status: 0; 1 when flying, merging or writing failed; 2 on a usage or campaign-file
//! error; 3 when the campaign found something (a collision, a non-finite state, a firmware
//! refusal, an early stop), with every output written.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::progress::Progress;
use super::sweep::format_duration;
use super::{usage_error, CampaignArgs, CampaignCommand};
use crate::campaign::results::{self, FlightsFile, Shard};
use crate::campaign::{self, Campaign};

/// The progress line after `done` of `total` flights in `elapsed_s`.
fn progress_line(name: &str, done: usize, total: usize, elapsed_s: f64) -> String {
    let rate = done as f64 / elapsed_s.max(1e-9);
    let left_s = (total - done.min(total)) as f64 / rate.max(1e-9);
    let width = 24;
    let filled = (done * width / total.max(1)).min(width);
    format!(
        "campaign {name}: [{}{}] {done}/{total} flights, {rate:.1}/s, {} left",
        "#".repeat(filled),
        ".".repeat(width - filled),
        format_duration(left_s)
    )
}

/// Runs `cbfly-sim campaign` with `args`.
pub fn main(args: &CampaignArgs) -> ExitCode {
    if let Some(CampaignCommand::Merge { dirs, out, quiet }) = &args.merge {
        return merge(dirs, out, *quiet);
    }
    let Some(path) = &args.file else {
        return usage_error(
            "campaign",
            "give a campaign file, or merge DIR... --out DIR",
        );
    };
    let campaign = match Campaign::load(path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("cbfly-sim: campaign refused: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(k) = args.scenario {
        if k >= campaign.file.count {
            return usage_error(
                "campaign",
                &format!(
                    "--scenario {k}: the campaign has scenarios 0..{}",
                    campaign.file.count
                ),
            );
        }
        let g = campaign::generate::scenario(&campaign, k);
        let _ = std::io::stdout().write_all(g.text.as_bytes());
        return ExitCode::SUCCESS;
    }
    let shard = match args.shard.as_deref().map(Shard::parse).transpose() {
        Ok(s) => s.unwrap_or(Shard::WHOLE),
        Err(e) => return usage_error("campaign", &e),
    };
    let name = campaign.file.name.clone();
    let out = args.out.clone().unwrap_or_else(|| {
        let base = Path::new("out").join(format!("campaign-{name}"));
        if shard == Shard::WHOLE {
            base
        } else {
            base.join(format!("shard-{}-of-{}", shard.index, shard.count))
        }
    });
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get),
        |n| n as usize,
    );
    let range = shard.range(campaign.file.count);
    if !args.quiet {
        eprintln!(
            "campaign {name}: scenarios {}..{} of {} (shard {}/{}) on {jobs} thread{}",
            range.start,
            range.end,
            campaign.file.count,
            shard.index,
            shard.count,
            if jobs == 1 { "" } else { "s" }
        );
    }
    let bar = Progress::new(args.quiet, |done, total, elapsed_s| {
        progress_line(&name, done, total, elapsed_s)
    });
    let progress = |done: usize, total: usize| bar.report(done, total);
    let file = campaign::run(&campaign, shard, jobs, &progress);
    let wall_s = bar.elapsed_s();
    bar.finish();
    let status = finish(&out, &file, false);
    let _ = writeln!(
        std::io::stdout(),
        "campaign {name}: {} flights in {} on {jobs} thread{} ({:.2} flights/s)",
        file.flights.len(),
        format_duration(wall_s),
        if jobs == 1 { "" } else { "s" },
        file.flights.len() as f64 / wall_s.max(1e-9)
    );
    status
}

/// Writes `file` into `out`, prints its lines (unless `quiet`), and gives the exit status.
fn finish(out: &Path, file: &FlightsFile, quiet: bool) -> ExitCode {
    let written = match campaign::write(out, file) {
        Ok(w) => w,
        Err(e) => {
            eprintln!("cbfly-sim: {e}");
            return ExitCode::from(1);
        }
    };
    let findings = file.flights.iter().filter(|f| f.is_finding()).count();
    if !quiet {
        let mut o = std::io::stdout().lock();
        if file.shard == Shard::WHOLE {
            let r = results::results(file);
            for (airframe, g) in r.airframes.iter().chain([(&"all".to_string(), &r.all)]) {
                let q = &g.quantiles["min_clearance_m"];
                let _ = writeln!(
                    o,
                    "{airframe}: {} scenarios, {} flown, {} refused, {} firmware-refused, {} \
                     collisions, {} below sqrt(delta), {} non-finite; min true clearance {} m \
                     (p01 {} m)",
                    g.scenarios,
                    g.flown,
                    g.refused,
                    g.firmware_refused,
                    g.collisions,
                    g.below_sqrt_delta,
                    g.non_finite,
                    show(q.min),
                    show(q.p01),
                );
            }
        }
        let _ = writeln!(o, "wrote {}", written.flights.display());
        if let Some(r) = &written.results {
            let _ = writeln!(
                o,
                "wrote {}, {} worst cases in {}, {}",
                r.display(),
                written.worst.len(),
                out.join("worst").display(),
                written
                    .histograms_png
                    .as_ref()
                    .map_or_else(String::new, |p| p.display().to_string())
            );
        }
    }
    if findings > 0 {
        eprintln!("cbfly-sim: the campaign found {findings} flight(s) to look at (see worst/)");
        return ExitCode::from(3);
    }
    ExitCode::SUCCESS
}

fn show(x: Option<f64>) -> String {
    x.map_or_else(|| "null".into(), |x| format!("{x:.3}"))
}

fn merge(dirs: &[PathBuf], out: &Path, quiet: bool) -> ExitCode {
    let mut shards = Vec::new();
    for d in dirs {
        match campaign::read_flights(d) {
            Ok(f) => shards.push(f),
            Err(e) => {
                eprintln!("cbfly-sim: campaign merge: {e}");
                return ExitCode::from(1);
            }
        }
    }
    match results::merge(shards) {
        Ok(file) => finish(out, &file, quiet),
        Err(e) => {
            eprintln!("cbfly-sim: campaign merge: {e}");
            ExitCode::from(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_has_a_bar_the_rate_and_the_time_left() {
        assert_eq!(
            progress_line("smoke", 10, 40, 5.0),
            "campaign smoke: [######..................] 10/40 flights, 2.0/s, 15 s left"
        );
    }
}
