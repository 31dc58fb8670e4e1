//! `cbfly-sim campaign`: shards merge to exactly what one run writes; a worst case written to
//! worst/ flies under `cbfly-sim run`'s code path as it flew in the campaign; the command line
//! refuses a bad campaign file naming the key, and a merge with a shard missing; one scenario
//! is rebuilt alone (`--scenario K`).
//!
//! The campaign here is the bundled smoke campaign cut to a few short flights (the debug
//! build flies slowly); the full smoke campaign runs through Slurm in
//! tests/tests/campaign_slurm.rs.

use std::path::{Path, PathBuf};
use std::process::Command;

use cbfly_sim::campaign::results::{self, Shard};
use cbfly_sim::campaign::{self, Campaign};
use cbfly_sim::scenario::Scenario;
use cbfly_sim::sitl::bridge::{self, Firmware, SitlOptions};
use cbfly_sim::summary::summarize;

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cbfly-campaign-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SMOKE: &str = include_str!("../campaigns/smoke.toml");

/// The smoke campaign with `count` flights of `seconds`.
fn small(count: u64, seconds: f64) -> Campaign {
    let text = SMOKE
        .replace("count = 40", &format!("count = {count}"))
        .replace("duration_s = 8.0", &format!("duration_s = {seconds:?}"));
    assert_ne!(text, SMOKE);
    Campaign::from_toml(&text, "small.toml").unwrap()
}

fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn three_shards_merge_to_the_bytes_of_one_run() {
    let c = small(9, 2.0);
    let dir = temp_dir("merge");
    let whole = campaign::run(&c, Shard::WHOLE, 2, &|_, _| {});
    campaign::write(&dir.join("whole"), &whole).unwrap();
    let mut shard_dirs = Vec::new();
    // Shards out of order, one thread each: neither may change a byte.
    for i in [2, 0, 1] {
        let shard = Shard { index: i, count: 3 };
        let f = campaign::run(&c, shard, 1, &|_, _| {});
        let d = dir.join(format!("shard-{i}"));
        let w = campaign::write(&d, &f).unwrap();
        // A shard writes its flights only.
        assert!(w.results.is_none() && !d.join("results.json").exists());
        shard_dirs.push(d);
    }
    let shards = shard_dirs
        .iter()
        .map(|d| campaign::read_flights(d).unwrap())
        .collect();
    let merged = results::merge(shards).unwrap();
    campaign::write(&dir.join("merged"), &merged).unwrap();
    for file in ["results.json", "flights.json"] {
        assert_eq!(
            read(&dir.join("merged").join(file)),
            read(&dir.join("whole").join(file)),
            "{file} differs"
        );
    }
    let r = results::results(&whole);
    assert_eq!(r.all.scenarios, 9);
    for w in &r.worst {
        assert_eq!(
            read(&dir.join("merged").join(&w.file)),
            read(&dir.join("whole").join(&w.file)),
            "{} differs",
            w.file
        );
    }
}

#[test]
fn a_worst_case_file_flies_over_another_transport_as_it_flew_in_the_campaign() {
    let c = small(4, 2.0);
    let dir = temp_dir("replay");
    let whole = campaign::run(&c, Shard::WHOLE, 2, &|_, _| {});
    let written = campaign::write(&dir, &whole).unwrap();
    let r = results::results(&whole);
    let worst = r
        .worst
        .first()
        .expect("a flown flight is among the worst cases");
    let record = &whole.flights[worst.k as usize];
    let flown = record.flight.expect("the worst case was flown");
    assert!(written.worst.contains(&dir.join(&worst.file)));
    // The file as written (comment header included) is a scenario `cbfly-sim run` accepts.
    let scenario = Scenario::load(&dir.join(&worst.file)).unwrap();
    let opts = SitlOptions {
        link: None,
        firmware: Firmware::InProcess,
        realtime: false,
        verbose: false,
        inject_faults_every: None,
    };
    let run = bridge::run(&scenario, &opts, &dir.join("replay.tlog"), &mut |_| {}).unwrap();
    assert!(run.error.is_none(), "{:?}", run.error);
    let s = summarize(&scenario, &run.records, 0.0);
    // The same plant truth, to the bit, over the in-process thread's link.
    assert_eq!(Some(s.min_surface_distance_m), flown.min_clearance_m);
    assert_eq!(
        Some(s.min_true_barrier_value),
        flown.min_true_h_minus_delta_m2
    );
    assert_eq!(s.collisions, flown.collision_samples);
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cbfly-sim"))
}

#[test]
fn a_bad_campaign_file_is_refused_naming_its_key() {
    let dir = temp_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        SMOKE.replace("tilt_deg = [0.0, 10.0]", "tilt_deg = [0.0, 80.0]"),
    )
    .unwrap();
    let out = bin()
        .args(["campaign", path.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // Exit status 2, the key and its line named, nothing written.
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bad.toml:24: initial.tilt_deg"), "{err}");
    assert!(!dir.join("out").exists());
    let out = bin()
        .args(["campaign", "x.toml", "--shard", "4/4"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn a_merge_with_a_shard_missing_fails_and_writes_nothing() {
    let c = small(4, 2.0);
    let dir = temp_dir("missing");
    for i in [0, 2] {
        let shard = Shard { index: i, count: 3 };
        let f = campaign::run(&c, shard, 1, &|_, _| {});
        campaign::write(&dir.join(format!("s{i}")), &f).unwrap();
    }
    let out = bin()
        .args(["campaign", "merge"])
        .arg(dir.join("s0"))
        .arg(dir.join("s2"))
        .arg("--out")
        .arg(dir.join("merged"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("missing shard(s) 1 of 3"), "{err}");
    assert!(!dir.join("merged").exists());
}

#[test]
fn one_scenario_is_rebuilt_alone_from_the_seed_and_its_index() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/campaigns/smoke.toml");
    let out = bin()
        .args(["campaign", path, "--scenario", "7"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Stdout is scenario 7's file, the text the campaign flew.
    let campaign = Campaign::load(Path::new(path)).unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text, campaign::generate::scenario(&campaign, 7).text);
    // An index past the count is a usage error naming the range.
    let out = bin()
        .args(["campaign", path, "--scenario", "40"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("scenarios 0..40"), "{err}");
}
