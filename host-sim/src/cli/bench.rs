//! `cbfly-sim bench` ([`crate::bench`]): runs the sections, writes the outputs, prints where
//! they went and which sections failed.

use std::path::Path;
use std::process::ExitCode;

use super::BenchArgs;
use crate::bench::{self, BenchOptions};

/// Runs `cbfly-sim bench` with `args`. Exit status 1 when a section failed or the outputs
/// could not be written.
pub fn main(args: &BenchArgs) -> ExitCode {
    if let Some(tlog) = &args.replay_tlog {
        return match bench::tick::callgrind_child(tlog) {
            Ok(kept) => {
                println!("kept cycles: {kept}");
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("cbfly-sim bench --replay-tlog: {e}");
                ExitCode::from(1)
            }
        };
    }
    let default_doc = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(|r| r.join("docs").join("benchmarks.md"))
        .filter(|p| p.exists());
    let doc = match (&args.doc, args.no_doc || args.quick) {
        (Some(d), _) => Some(d.clone()),
        (None, true) => None,
        (None, false) => default_doc,
    };
    if cfg!(debug_assertions) {
        eprintln!(
            "cbfly-sim bench: warning: this is a debug build; the figures will not be \
             representative (cargo run --release -p cbfly-sim -- bench)"
        );
    }
    let options = BenchOptions {
        quick: args.quick,
        out_dir: args.out.clone(),
        doc,
        only: args.only.clone(),
        quiet: args.quiet,
    };
    match bench::run(&options) {
        Ok(outcomes) => {
            let failed: Vec<&str> = outcomes
                .iter()
                .filter(|o| o.result.is_err())
                .map(|o| o.id)
                .collect();
            println!(
                "bench: wrote {}",
                options.out_dir.join("bench.json").display()
            );
            if let Some(d) = &options.doc {
                println!("bench: regenerated {}", d.display());
            }
            if failed.is_empty() {
                ExitCode::SUCCESS
            } else {
                eprintln!("bench: sections failed: {}", failed.join(", "));
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("cbfly-sim bench: {e}");
            ExitCode::from(1)
        }
    }
}
