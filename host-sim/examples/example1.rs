//! Runs the paper's Example 1 in process and writes what came out:
//! `DIR/trajectory.csv` (one row per 10 ms) and `DIR/example1.svg` (the trajectory against the
//! reference with the obstacles, and the distance to the nearest obstacle over time with the
//! clearance marked, as in the paper's Fig. 1).
//!
//! `cargo run -p cbfly-sim --example example1 -- [--out DIR] [--band B]` (default
//! `out/example1`, B = 0.5 m²).

use std::path::PathBuf;
use std::process::ExitCode;

use cbfly_sim::example1::{self, Config, DELTA_M2};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("example1: {message}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), String> {
    let mut out = PathBuf::from("out/example1");
    let mut config = Config::default();
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--out" => out = args.next().ok_or("--out needs a directory")?.into(),
            "--band" => {
                let b = args.next().ok_or("--band needs a value in m²")?;
                config.blend_band_m2 = b
                    .parse()
                    .map_err(|_| format!("--band: not a number: {b}"))?;
            }
            other => {
                return Err(format!(
                    "unknown argument {other} (use --out DIR, --band B)"
                ))
            }
        }
    }
    let samples = example1::run(&config).map_err(|e| format!("invalid parameter: {e}"))?;

    let (csv_path, svg_path) =
        example1::write_outputs(&samples, &config, &out).map_err(|e| e.to_string())?;

    let min_distance = samples
        .iter()
        .map(|s| s.min_distance_m)
        .fold(f64::INFINITY, f64::min);
    let min_margin = samples
        .iter()
        .map(|s| s.min_h_m2 - DELTA_M2)
        .fold(f64::INFINITY, f64::min);
    println!(
        "example1: {} steps of {} ms; min distance to an obstacle {:.3} m (clearance √δ = {:.3} m), min h − δ = {:.3} m²",
        samples.len(),
        config.dt_s * 1e3,
        min_distance,
        DELTA_M2.sqrt(),
        min_margin
    );
    println!("wrote {} and {}", csv_path.display(), svg_path.display());
    Ok(())
}
