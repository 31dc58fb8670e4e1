//! The `cbfly-sim` command line (clap), shared by the binary (`src/main.rs`) and its tests.
//!
//! ```text
//! cbfly-sim run [SCENARIO.toml] [--transport iceoryx2[:NAME]|udp[:HOST:PORT]|serial:PATH[:BAUD]|inproc|inline|reference]
//!               [--firmware spawn|external] [--firmware-link SPEC] [--realtime] [--duration S]
//!               [--inject-faults N] [--out DIR] [--quiet]
//! cbfly-sim sweep [--quick] [--out DIR] [--jobs N] [--quiet]
//! cbfly-sim campaign FILE.toml [--shard I/N] [--jobs J] [--out DIR] [--quiet]
//! cbfly-sim campaign merge DIR... --out DIR [--quiet]
//! cbfly-sim sitl [SCENARIO.toml] [--instance N] [--speed F] [--transport T]
//!                [--firmware spawn|external] [--firmware-link SPEC] [--duration S] [--out DIR]
//!                [--quiet | --verbose]
//! cbfly-sim firmware ARGS...   (the firmware itself, as cbfly-fw ARGS...)
//! ```
//!
//! - `run` ([`run`]): flies a scenario from its initial state to its end against the firmware
//!   and writes `DIR` (default `out/<scenario name>/`).
//! - `sweep` ([`sweep`]): the speed sweep of docs/safety.md, in process.
//! - `campaign` ([`campaign`]): a Monte-Carlo campaign, a slice of one, or a merge of slices.
//! - `sitl` ([`sitl`]): the counterpart of PX4's `make px4_sitl`: the firmware and the
//!   simulator, the vehicle landed at home, until SIGINT or SIGTERM.
//! - `firmware`: every argument after it goes to `cbfly_runtime::cli::main`, the `cbfly-fw`
//!   command line (this is how the simulator starts the firmware built from its own source).
//!
//! Exit status: 0 on success, 1 when the run failed (outputs so far written) or the outputs
//! could not be written, 2 on a usage or scenario error.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, CommandFactory, Parser, Subcommand, ValueEnum};

use crate::sitl::live::MAX_INSTANCE;
use crate::sitl::step::FirmwareReport;
use crate::summary::FirmwareSummary;

pub mod bench;
pub mod campaign;
pub mod progress;
pub mod run;
pub mod sitl;
pub mod sweep;

/// Where the bundled scenarios live (the crate's directory at build time).
pub const SCENARIO_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios");

/// The scenario flown when none is given: the paper's Example 4 (the DFL quadrotor).
pub fn default_scenario() -> PathBuf {
    Path::new(SCENARIO_DIR).join("example4-quadrotor-dfl.toml")
}

/// `cbfly-sim`: the cbfly host simulator.
#[derive(Debug, Parser)]
#[command(
    name = "cbfly-sim",
    version,
    about = "cbfly host simulator: flies scenarios against the cbfly firmware over MAVLink (SITL), \
             the speed sweep, and a live SITL session for a ground station or an offboard API"
)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly a scenario against the cbfly firmware and write DIR (default out/<scenario name>/):
    /// summary.json, trajectory.csv, flight.tlog, run.png, run.svg.
    Run(RunArgs),
    /// Fly the speed sweep of docs/safety.md (airframe x design x speed x lateral offset x
    /// obstacle count) in process and write DIR (default out/sweep): sweep.json, sweep.md,
    /// sweep.svg, sweep.png.
    Sweep(SweepArgs),
    /// Fly a Monte-Carlo campaign (docs/campaign.md): FILE.toml's randomized scenarios, each
    /// through the firmware's f32 code path, judged on the plant's true state; or a slice of
    /// it (--shard I/N), or `merge` the slices' directories. Writes DIR (default
    /// out/campaign-<name>/): flights.json, and for a whole campaign results.json, worst/,
    /// histograms.png. Exit status 3 when a flight collided, diverged, or was refused by the
    /// firmware.
    Campaign(CampaignArgs),
    /// Start the firmware and the simulator, the vehicle landed at PX4 SITL's home, and run
    /// until SIGINT or SIGTERM (PX4's `make px4_sitl`). Prints one `ready` line with the
    /// firmware's client ports; on stop writes DIR (default out/<scenario name>-sitl/).
    Sitl(SitlArgs),
    /// Measure every timing figure of docs/benchmarks.md in one run: the firmware tick by
    /// stage, the filter against QP solvers, real-time loop quality against cyclictest,
    /// lockstep throughput per transport, in-process throughput, the Cortex-M4F footprint.
    /// Writes DIR (default out/bench/): bench.json, benchmarks.md and its charts.
    Bench(BenchArgs),
    /// The firmware itself, as cbfly-fw ARGS... (`cbfly-sim firmware --help` for its options).
    #[command(disable_help_flag = true)]
    Firmware {
        /// Handed to the firmware's command line unchanged.
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, num_args = 0..)]
        args: Vec<String>,
    },
}

/// `cbfly-sim bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Shorter runs: the whole bench in under a minute (figures noisier; the page goes to DIR
    /// only).
    #[arg(long)]
    pub quick: bool,
    /// Where bench.json, benchmarks.md and the charts go.
    #[arg(long, value_name = "DIR", default_value = "out/bench")]
    pub out: PathBuf,
    /// The page to regenerate as well [default: docs/benchmarks.md of the checkout this binary
    /// was built from, in a full run; none with --quick].
    #[arg(long, value_name = "FILE")]
    pub doc: Option<PathBuf>,
    /// Do not regenerate any page but DIR/benchmarks.md.
    #[arg(long, conflicts_with = "doc")]
    pub no_doc: bool,
    /// Run only the sections whose id contains ID (tick, qp, realtime, lockstep, throughput,
    /// footprint); may be repeated.
    #[arg(long, value_name = "ID")]
    pub only: Vec<String>,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// (Internal: the tick section's child under callgrind.) Replay the simulator's frames of
    /// this flight log into a fresh autopilot, print the kept cycles and exit.
    #[arg(long, value_name = "TLOG", hide = true)]
    pub replay_tlog: Option<PathBuf>,
}

/// Where the firmware runs (`--firmware`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FirmwareMode {
    /// Start it: this executable's `firmware` subcommand, built from the same source.
    Spawn,
    /// Connect to a firmware started by hand (`cbfly-fw --sim SPEC`).
    External,
    /// Start QEMU's mps2-an386 (a Cortex-M4F) with the firmware image `cbfly-mcu` and fly over
    /// its UART (a pseudo-terminal; --transport is not used).
    Qemu,
}

/// The QEMU firmware for `--firmware qemu` (the image given, or the one beside this build).
pub fn qemu_firmware(
    image: Option<&std::path::Path>,
) -> Result<crate::sitl::bridge::Firmware, String> {
    let image = match image {
        Some(p) => p.to_path_buf(),
        None => crate::sitl::qemu::default_image().ok_or_else(|| {
            format!(
                "--firmware qemu: no cbfly-mcu image beside this build (build it: {}; or give \
                 --firmware-image ELF)",
                crate::sitl::qemu::build_command()
            )
        })?,
    };
    Ok(crate::sitl::bridge::Firmware::Qemu { image })
}

const RUN_TRANSPORT_HELP: &str = "The simulator link:
  iceoryx2[:NAME]      shared memory (NAME default cbfly-<pid>, or cbfly with --firmware external)
  udp[:HOST:PORT]      UDP; the simulator binds HOST:PORT (default 127.0.0.1:4560, port 0 picks
                       a free one)
  serial:PATH[:BAUD]   a serial line (give the firmware's end with --firmware-link serial:OTHER,
                       or run it external)
  inproc               the firmware in a thread of this process, same frames
  inline               the firmware run by the simulator's own thread, same frames (lockstep;
                       what a campaign flies, one flight per CPU)
  reference            no firmware: the paper's loop in f64 on the exact state";

/// `cbfly-sim run`.
#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The scenario file [default: host-sim/scenarios/example4-quadrotor-dfl.toml, the paper's
    /// Example 4].
    #[arg(value_name = "SCENARIO.toml")]
    pub scenario: Option<PathBuf>,
    /// The simulator link: iceoryx2[:NAME], udp[:HOST:PORT], serial:PATH[:BAUD], inproc,
    /// inline or reference.
    #[arg(long, value_name = "T", default_value = "iceoryx2", long_help = RUN_TRANSPORT_HELP)]
    pub transport: String,
    /// Where the firmware runs.
    #[arg(long, value_enum, value_name = "WHERE", default_value_t = FirmwareMode::Spawn)]
    pub firmware: FirmwareMode,
    /// The --sim argument for the started firmware [default: the simulator's own link].
    #[arg(long, value_name = "SPEC")]
    pub firmware_link: Option<String>,
    /// With --firmware qemu: the Cortex-M4F image [default:
    /// target/thumbv7em-none-eabihf/release/cbfly-mcu beside this executable's build].
    #[arg(long, value_name = "ELF")]
    pub firmware_image: Option<PathBuf>,
    /// Simulator and firmware both on the wall clock [default: lockstep].
    #[arg(long)]
    pub realtime: bool,
    /// Fly only the first S seconds of the scenario.
    #[arg(long, value_name = "S", value_parser = positive_seconds,
          allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Testing aid: every N ticks send the firmware four malformed frames.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub inject_faults: Option<u64>,
    /// Where to write the outputs [default: out/<scenario name>/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `cbfly-sim sweep`.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// Three speeds, one offset and obstacle count, the quadrotors only.
    #[arg(long)]
    pub quick: bool,
    /// Where to write the outputs.
    #[arg(long, value_name = "DIR", default_value = "out/sweep")]
    pub out: PathBuf,
    /// Cases flown at once [default: the available parallelism].
    #[arg(long, short, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `cbfly-sim campaign`.
#[derive(Debug, Clone, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct CampaignArgs {
    /// `merge DIR... --out DIR`.
    #[command(subcommand)]
    pub merge: Option<CampaignCommand>,
    /// The campaign file (host-sim/campaigns/smoke.toml, safety-10k.toml).
    #[arg(value_name = "FILE.toml", required = true)]
    pub file: Option<PathBuf>,
    /// Fly only slice I of N (0 <= I < N): scenarios [I*count/N, (I+1)*count/N).
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Fly nothing: print scenario K's file (rebuilt from the seed and K alone) on stdout,
    /// for `cbfly-sim run`.
    #[arg(long, value_name = "K", conflicts_with_all = ["shard", "jobs", "out"])]
    pub scenario: Option<u64>,
    /// Flights at once [default: the available parallelism].
    #[arg(long, short, value_name = "J", value_parser = clap::value_parser!(u64).range(1..))]
    pub jobs: Option<u64>,
    /// Where to write [default: out/campaign-<name>/, or out/campaign-<name>/shard-I-of-N/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short)]
    pub quiet: bool,
}

/// `cbfly-sim campaign merge`.
#[derive(Debug, Clone, Subcommand)]
pub enum CampaignCommand {
    /// Merge the shards' directories (each with its flights.json) into one whole campaign's
    /// outputs, byte for byte what the unsharded run writes.
    Merge {
        /// The shards' directories.
        #[arg(value_name = "DIR", required = true, num_args = 1..)]
        dirs: Vec<PathBuf>,
        /// Where to write the merged outputs.
        #[arg(long, value_name = "DIR", required = true)]
        out: PathBuf,
        /// No summary on stdout.
        #[arg(long, short)]
        quiet: bool,
    },
}

const SITL_TRANSPORT_HELP: &str = "The simulator link:
  iceoryx2[:NAME]      shared memory (NAME default cbfly-sitl-N, N the instance) [default]
  udp[:HOST:PORT]      UDP; the simulator binds HOST:PORT (default 127.0.0.1:4560+N)
  serial:PATH[:BAUD]   a serial line (give the firmware's end with --firmware-link serial:OTHER,
                       or run it external)";

/// `cbfly-sim sitl`.
#[derive(Debug, Clone, Args)]
pub struct SitlArgs {
    /// The scenario whose quadrotor, parameters and obstacles are flown (its reference and
    /// initial state are not) [default: host-sim/scenarios/example4-quadrotor-dfl.toml].
    #[arg(value_name = "SCENARIO.toml")]
    pub scenario: Option<PathBuf>,
    /// The instance N: the firmware's client links are PX4's for instance N (offboard/API udp
    /// 14580+N -> 14540+N, ground station udp 18570+N -> 14550), and the default simulator
    /// link is iceoryx2 cbfly-sitl-N or udp 4560+N, so several can run at once.
    #[arg(long, short, value_name = "N", default_value_t = 0,
          value_parser = clap::value_parser!(u16).range(0..=i64::from(MAX_INSTANCE)))]
    pub instance: u16,
    /// Simulated seconds per wall-clock second (as PX4_SIM_SPEED_FACTOR); > 0.
    #[arg(long, value_name = "F", default_value_t = 1.0, value_parser = positive_speed,
          allow_negative_numbers = true)]
    pub speed: f64,
    /// The simulator link: iceoryx2[:NAME], udp[:HOST:PORT] or serial:PATH[:BAUD]
    /// [default: iceoryx2:cbfly-sitl-N].
    #[arg(long, value_name = "T", long_help = SITL_TRANSPORT_HELP)]
    pub transport: Option<String>,
    /// Where the firmware runs.
    #[arg(long, value_enum, value_name = "WHERE", default_value_t = FirmwareMode::Spawn)]
    pub firmware: FirmwareMode,
    /// The --sim argument for the started firmware [default: the simulator's own link].
    #[arg(long, value_name = "SPEC")]
    pub firmware_link: Option<String>,
    /// With --firmware qemu: the Cortex-M4F image [default:
    /// target/thumbv7em-none-eabihf/release/cbfly-mcu beside this executable's build].
    #[arg(long, value_name = "ELF")]
    pub firmware_image: Option<PathBuf>,
    /// Stop after S simulated seconds (testing) [default: run until SIGINT or SIGTERM].
    #[arg(long, value_name = "S", value_parser = positive_seconds,
          allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Where to write the outputs on stop [default: out/<scenario name>-sitl/, or
    /// out/<scenario name>-sitl-N/ for instance N > 0].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress on stderr.
    #[arg(long, short, conflicts_with = "verbose")]
    pub quiet: bool,
    /// Let the firmware print its messages on stderr.
    #[arg(long, short)]
    pub verbose: bool,
    /// Require MAVLink 2 signing on the started firmware's client links with the key in FILE
    /// (64 hexadecimal characters; passed on as `cbfly-fw --signing-key FILE`).
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Do not write flight.tlog (for long sessions such as a soak: it logs every frame, about
    /// 0.7 MB per simulated second).
    #[arg(long)]
    pub no_tlog: bool,
    /// End with exit 1 when the firmware dies or goes silent, instead of starting it again
    /// (or, external, waiting for it) and going on.
    #[arg(long)]
    pub exit_on_firmware_loss: bool,
    /// Inject a fault into the state messages: duplicate:EVERY, reorder:EVERY or
    /// delay:EVERY[:PERIODS] (control periods; docs/reliability.md §4).
    #[arg(long, value_name = "KIND:EVERY[:PERIODS]")]
    pub state_fault: Option<crate::sitl::faults::StateFault>,
}

fn positive_seconds(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(d) if d.is_finite() && d > 0.0 => Ok(d),
        Ok(_) => Err("must be a positive number of seconds".into()),
        Err(_) => Err("not a number".into()),
    }
}

fn positive_speed(v: &str) -> Result<f64, String> {
    match v.parse::<f64>() {
        Ok(f) if f.is_finite() && f > 0.0 => Ok(f),
        Ok(_) => Err("must be a positive, finite speed factor".into()),
        Err(_) => Err("not a number".into()),
    }
}

/// The firmware's counters as summary.json's `firmware` section.
pub fn firmware_summary(r: &FirmwareReport, timing: &str, runs_on: &str) -> FirmwareSummary {
    FirmwareSummary {
        runs_on: runs_on.into(),
        timing: timing.into(),
        ticks: u64::from(r.ticks),
        deadline_misses: u64::from(r.deadline_misses),
        max_compute_us: r.max_compute_us,
        mean_compute_us: r.mean_compute_us,
        compute_overruns: u64::from(r.compute_overruns),
        link_errors: u64::from(r.link_errors),
        sim_link_errors: u64::from(r.sim_link_errors),
        sim_late_steps: u64::from(r.sim_late_steps),
        sim_max_late_us: r.sim_max_late_us,
    }
}

/// Parses `argv` (the program name first); `Err` is clap's error or help text.
pub fn parse<I, T>(argv: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    Cli::try_parse_from(argv)
}

/// Runs the command line `argv` (the program name first).
pub fn main<I, T>(argv: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match parse(argv) {
        Ok(c) => c,
        Err(e) => {
            // Help and version go to stdout with 0, usage errors to stderr with 2.
            let _ = e.print();
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(2));
        }
    };
    match cli.command {
        Some(Command::Run(a)) => run::main(a),
        Some(Command::Sweep(a)) => sweep::main(&a),
        Some(Command::Campaign(a)) => campaign::main(&a),
        Some(Command::Sitl(a)) => sitl::main(a),
        Some(Command::Bench(a)) => bench::main(&a),
        Some(Command::Firmware { args }) => cbfly_runtime::cli::main(args),
        None => {
            let _ = Cli::command().print_help();
            ExitCode::SUCCESS
        }
    }
}

/// A usage error found after parsing, as clap words them: the message, then a pointer to
/// `--help`; exit status 2.
pub fn usage_error(command: &str, msg: &str) -> ExitCode {
    eprintln!("error: {msg}\n\nFor more information, try 'cbfly-sim {command} --help'.");
    ExitCode::from(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_ok(args: &[&str]) -> Command {
        let argv = std::iter::once("cbfly-sim").chain(args.iter().copied());
        parse(argv).expect("parses").command.expect("a command")
    }

    fn parse_err(args: &[&str]) -> String {
        let argv = std::iter::once("cbfly-sim").chain(args.iter().copied());
        parse(argv).expect_err("refused").to_string()
    }

    #[test]
    fn run_takes_its_flags() {
        let Command::Run(a) = parse_ok(&[
            "run",
            "x.toml",
            "--transport",
            "udp:127.0.0.1:0",
            "--firmware",
            "external",
            "--realtime",
            "--duration",
            "2.5",
            "--inject-faults",
            "30",
            "--out",
            "/tmp/o",
            "-q",
        ]) else {
            panic!("not run")
        };
        assert_eq!(a.scenario.as_deref(), Some(Path::new("x.toml")));
        assert_eq!(a.transport, "udp:127.0.0.1:0");
        assert_eq!(a.firmware, FirmwareMode::External);
        assert!(a.realtime && a.quiet);
        assert_eq!((a.duration, a.inject_faults), (Some(2.5), Some(30)));
        let Command::Run(a) = parse_ok(&["run"]) else {
            panic!("not run")
        };
        assert_eq!(a.transport, "iceoryx2");
        assert_eq!(a.firmware, FirmwareMode::Spawn);
        assert!(a.scenario.is_none() && a.out.is_none() && !a.quiet);
    }

    #[test]
    fn bad_values_name_their_flag() {
        for (args, flag) in [
            (&["run", "--duration", "-1"][..], "--duration"),
            (&["run", "--duration", "x"][..], "--duration"),
            (&["run", "--firmware", "pigeon"][..], "--firmware"),
            (&["run", "--inject-faults", "0"][..], "--inject-faults"),
            (&["run", "--bogus"][..], "--bogus"),
            (&["sweep", "--jobs", "0"][..], "--jobs"),
            (&["sweep", "--jobs"][..], "--jobs"),
            (&["sweep", "--out"][..], "--out"),
            (&["sweep", "--transport", "udp"][..], "--transport"),
            (&["sitl", "--speed", "0"][..], "--speed"),
            (&["sitl", "--speed", "-2"][..], "--speed"),
            (&["sitl", "--speed", "inf"][..], "--speed"),
            (&["sitl", "--speed", "NaN"][..], "--speed"),
            (&["sitl", "--instance", "70000"][..], "--instance"),
            (&["sitl", "--quiet", "--verbose"][..], "--verbose"),
        ] {
            let e = parse_err(args);
            assert!(e.contains(flag), "{args:?}: {e}");
        }
        assert!(parse_err(&["sweep", "scenario.toml"]).contains("scenario.toml"));
        assert!(parse_err(&["run", "a.toml", "b.toml"]).contains("b.toml"));
        assert!(parse_err(&["fly"]).contains("fly"));
    }

    #[test]
    fn sweep_takes_its_options() {
        let Command::Sweep(a) = parse_ok(&["sweep"]) else {
            panic!("not sweep")
        };
        assert!(!a.quick && !a.quiet && a.jobs.is_none());
        assert_eq!(a.out, Path::new("out").join("sweep"));
        let Command::Sweep(a) = parse_ok(&["sweep", "--quick", "--out", "/tmp/x", "-j", "3", "-q"])
        else {
            panic!("not sweep")
        };
        assert!(a.quick && a.quiet);
        assert_eq!((a.out, a.jobs), (PathBuf::from("/tmp/x"), Some(3)));
    }

    #[test]
    fn sitl_takes_its_options() {
        let Command::Sitl(a) = parse_ok(&["sitl"]) else {
            panic!("not sitl")
        };
        assert_eq!((a.instance, a.speed), (0, 1.0));
        assert!(a.transport.is_none() && a.duration.is_none() && !a.quiet && !a.verbose);
        let Command::Sitl(a) = parse_ok(&[
            "sitl",
            "s.toml",
            "--instance",
            "3",
            "--speed",
            "2.5",
            "--transport",
            "udp",
            "--firmware",
            "external",
            "--duration",
            "4",
            "--out",
            "o",
            "--verbose",
        ]) else {
            panic!("not sitl")
        };
        assert_eq!((a.instance, a.speed, a.duration), (3, 2.5, Some(4.0)));
        assert_eq!(a.transport.as_deref(), Some("udp"));
        assert_eq!(a.firmware, FirmwareMode::External);
        assert!(a.verbose);
    }

    #[test]
    fn firmware_takes_everything_after_it() {
        let Command::Firmware { args } = parse_ok(&[
            "firmware",
            "--sim",
            "udp:127.0.0.1:4560",
            "--quiet",
            "--help",
        ]) else {
            panic!("not firmware")
        };
        assert_eq!(args, ["--sim", "udp:127.0.0.1:4560", "--quiet", "--help"]);
        let Command::Firmware { args } = parse_ok(&["firmware"]) else {
            panic!("not firmware")
        };
        assert!(args.is_empty());
    }

    #[test]
    fn help_documents_every_flag() {
        let mut cmd = Cli::command();
        cmd.build();
        for sub in cmd.get_subcommands() {
            for arg in sub.get_arguments() {
                assert!(
                    arg.get_help().is_some(),
                    "{} {}: no help",
                    sub.get_name(),
                    arg.get_id()
                );
            }
        }
        Cli::command().debug_assert();
    }
}
