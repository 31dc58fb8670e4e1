//! The short fuzz pass of the test command: the fuzz targets (`cbfly_tests::fuzz`) on stable
//! Rust, without libFuzzer. Each target replays the whole kept corpus
//! (`tests/fuzz/corpus/<target>/`, crash regressions included), then runs a seeded
//! pseudo-random pass with a fixed iteration count, so the pass is deterministic. A target
//! panics on an invariant violation; the test reports which input did it. The long,
//! coverage-guided runs are `scripts/fuzz` (cargo-fuzz, nightly).

use std::path::{Path, PathBuf};

use cbfly_tests::alloc_counter::CountingAllocator;
use cbfly_tests::fuzz::input::Rng;
use cbfly_tests::fuzz::{autopilot, frame_parser, mission, scenario};

// The autopilot target counts the allocations of a simulator step (zero allowed).
#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

fn corpus_dir(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz/corpus")
        .join(target)
}

/// Runs `body` on every file of the target's corpus; returns how many ran.
fn replay(target: &str, body: fn(&[u8])) -> usize {
    let dir = corpus_dir(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    for f in &files {
        let data = std::fs::read(f).unwrap();
        let r = std::panic::catch_unwind(|| body(&data));
        assert!(
            r.is_ok(),
            "{target}: corpus input {} broke an invariant",
            f.display()
        );
    }
    files.len()
}

/// Runs `body` on `iterations` inputs from `generate` and as many raw random ones.
fn seeded(seed: u64, iterations: usize, body: fn(&[u8]), generate: fn(&mut Rng) -> Vec<u8>) {
    let mut rng = Rng::new(seed);
    for i in 0..iterations {
        let data = if i % 2 == 0 {
            generate(&mut rng)
        } else {
            let n = rng.below(512);
            rng.bytes(n)
        };
        let r = std::panic::catch_unwind(|| body(&data));
        if r.is_err() {
            let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-short-failures");
            std::fs::create_dir_all(&dir).unwrap();
            let file = dir.join(format!("seed-{seed:x}-input-{i}"));
            std::fs::write(&file, &data).unwrap();
            panic!(
                "seeded input {i} (seed {seed:#x}) broke an invariant; saved as {}",
                file.display()
            );
        }
    }
}

/// The frame parser's invariants hold on the corpus and on 2000 seeded inputs.
#[test]
fn frame_parser_short_pass() {
    let n = replay("frame_parser", frame_parser::frame_parser);
    assert!(n > 0, "the frame_parser corpus is empty");
    // The seeds cut from a flight's telemetry log deliver frames, so the per-frame checks ran.
    let seed = std::fs::read(corpus_dir("frame_parser").join("tlog-flight-stream")).unwrap();
    assert!(frame_parser::checked_frames(&seed) > 50);
    seeded(
        0xF4A3_E001,
        2000,
        frame_parser::frame_parser,
        frame_parser::generate,
    );
}

/// The fence server's invariants hold on the corpus and on 2000 seeded inputs.
#[test]
fn mission_short_pass() {
    let n = replay("mission", mission::mission);
    assert!(n > 0, "the mission corpus is empty");
    seeded(0x3155_1011, 2000, mission::mission, mission::generate);
}

/// The autopilot's invariants (no panic, no allocation in a simulator step, refusals change
/// nothing) hold on the corpus and on 60 seeded inputs.
#[test]
fn autopilot_short_pass() {
    let n = replay("autopilot", autopilot::autopilot);
    assert!(n > 0, "the autopilot corpus is empty");
    seeded(0xA070_9110, 60, autopilot::autopilot, autopilot::generate);
}

/// The scenario loader's invariants hold on the corpus and on 200 seeded inputs.
#[test]
fn scenario_short_pass() {
    let n = replay("scenario", scenario::scenario);
    assert!(n > 0, "the scenario corpus is empty");
    seeded(0x5CE7_A210, 200, scenario::scenario, scenario::generate);
}
