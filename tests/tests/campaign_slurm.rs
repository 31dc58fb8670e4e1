//! The campaign sharded onto a real Slurm cluster gives the unsharded run's results, byte for
//! byte (docs/scale-out.md).
//!
//! It brings up a one-node cluster in a temporary directory (`scripts/slurm-local up`: munged,
//! slurmctld and slurmd, needing root and the Debian packages slurm-wlm and munge), submits the
//! bundled smoke campaign as a job array of 4 shards and a merge job with
//! `scripts/campaign-slurm.sh ... 4 --wait`, flies the same campaign unsharded with
//! `cbfly-sim campaign`, and compares. The cluster is taken down (`scripts/slurm-local down`)
//! by a guard's `Drop`, so also when an assert fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Instant;

use cbfly_tests::harness::{tail, workspace_root};

/// Shards the campaign is split into: the array's task count.
const SHARDS: usize = 4;

/// A local cluster under `dir`; dropping it runs `scripts/slurm-local down dir`, which cancels
/// the cluster's jobs and stops the three daemons by the pids in their pid files.
struct LocalCluster {
    dir: PathBuf,
}

impl LocalCluster {
    /// Makes the guard first, so that a cluster half started by a failed `up` is stopped too.
    fn up(dir: &Path) -> LocalCluster {
        let cluster = LocalCluster {
            dir: dir.to_path_buf(),
        };
        let out = slurm_local("up", dir);
        assert!(
            out.status.success(),
            "scripts/slurm-local up {} failed ({}); it needs root and the Debian packages \
             slurm-wlm and munge:\n{}\n{}",
            dir.display(),
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        cluster
    }

    /// The cluster's slurm.conf, for the SLURM_CONF of every Slurm command.
    fn conf(&self) -> PathBuf {
        self.dir.join("slurm.conf")
    }
}

impl Drop for LocalCluster {
    fn drop(&mut self) {
        let out = slurm_local("down", &self.dir);
        if !out.status.success() {
            eprintln!(
                "scripts/slurm-local down {} failed ({}):\n{}",
                self.dir.display(),
                out.status,
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

fn slurm_local(action: &str, dir: &Path) -> Output {
    Command::new(workspace_root().join("scripts/slurm-local"))
        .arg(action)
        .arg(dir)
        .output()
        .expect("scripts/slurm-local runs")
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

fn read_text(path: &Path) -> String {
    String::from_utf8(read(path)).unwrap_or_else(|e| panic!("{} is not UTF-8: {e}", path.display()))
}

/// The value of `key=` in the script's stdout (`shards_job_id=12`).
fn job_id(stdout: &str, key: &str) -> String {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no {key}= in campaign-slurm.sh's stdout:\n{stdout}"))
        .trim()
        .to_string()
}

#[test]
fn smoke_campaign_on_slurm_equals_the_unsharded_run() {
    let sim = cbfly_tests::cbfly_sim!();
    let root = workspace_root();
    let campaign = root.join("host-sim/campaigns/smoke.toml");
    // Under /tmp: munged, running as user munge, must be able to enter the cluster's directory.
    let tmp = std::env::temp_dir().join(format!("cbfly-campaign-slurm-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).expect("temporary directory");
    let slurm_out = tmp.join("slurm");
    let single_out = tmp.join("single");

    let cluster = LocalCluster::up(&tmp.join("cluster"));

    let started = Instant::now();
    let sharded = Command::new(root.join("scripts/campaign-slurm.sh"))
        .arg(&campaign)
        .arg(SHARDS.to_string())
        .arg("--out")
        .arg(&slurm_out)
        .arg("--wait")
        .arg("--sim")
        .arg(&sim)
        .env("SLURM_CONF", cluster.conf())
        .output()
        .expect("scripts/campaign-slurm.sh runs");
    let sharded_s = started.elapsed().as_secs_f64();
    let sharded_stdout = String::from_utf8_lossy(&sharded.stdout).into_owned();
    let sharded_stderr = String::from_utf8_lossy(&sharded.stderr).into_owned();
    eprintln!("campaign-slurm.sh ({SHARDS} shards, --wait): {sharded_s:.1} s\n{sharded_stdout}{sharded_stderr}");

    let started = Instant::now();
    let single = Command::new(&sim)
        .arg("campaign")
        .arg(&campaign)
        .arg("--out")
        .arg(&single_out)
        .output()
        .expect("cbfly-sim campaign runs");
    eprintln!(
        "cbfly-sim campaign (unsharded): {:.1} s",
        started.elapsed().as_secs_f64()
    );

    // The unsharded run worked: 0 (nothing found) or 3 (found something, outputs written).
    let single_code = single.status.code();
    assert!(
        matches!(single_code, Some(0 | 3)),
        "the unsharded campaign failed ({}):\n{}",
        single.status,
        tail(&String::from_utf8_lossy(&single.stderr), 30)
    );
    // The Slurm run ended the way the unsharded run did: finished (0), or finished with
    // findings (3), not failed; a failure's message lists the shards that failed.
    assert_eq!(
        sharded.status.code(),
        single_code,
        "campaign-slurm.sh --wait exited {} where the unsharded run exited {}:\n{}",
        sharded.status,
        single.status,
        tail(&sharded_stderr, 30)
    );

    // Slurm ran the shards as one array of 4 tasks: each task's log names the array job and
    // its own task id, and flew the matching shard.
    let shards_job = job_id(&sharded_stdout, "shards_job_id");
    let merge_job = job_id(&sharded_stdout, "merge_job_id");
    assert_ne!(
        shards_job, merge_job,
        "the array and the merge are two jobs"
    );
    for i in 0..SHARDS {
        let log = read_text(&slurm_out.join(format!("logs/shard-{i}.log")));
        let header = format!("SLURM_ARRAY_JOB_ID={shards_job} SLURM_ARRAY_TASK_ID={i} ");
        assert!(
            log.contains(&header) && log.contains(&format!("shard {i}/{SHARDS}")),
            "logs/shard-{i}.log does not show array task {i} of job {shards_job} flying shard \
             {i}/{SHARDS}:\n{}",
            tail(&log, 20)
        );
        assert!(
            slurm_out.join(format!("shards/{i}/flights.json")).is_file(),
            "shard {i} wrote no flights.json"
        );
    }
    // The controller still holds the finished array (MinJobAge is 10 minutes): exactly 4
    // tasks, each COMPLETED.
    let show = Command::new("scontrol")
        .args(["show", "job", "-o", &shards_job])
        .env("SLURM_CONF", cluster.conf())
        .output()
        .expect("scontrol runs");
    let show = String::from_utf8_lossy(&show.stdout).into_owned();
    let tasks: Vec<&str> = show
        .lines()
        .filter(|l| l.contains("ArrayTaskId="))
        .collect();
    assert_eq!(
        tasks.len(),
        SHARDS,
        "scontrol shows {} array tasks of job {shards_job}, not {SHARDS}:\n{show}",
        tasks.len()
    );
    assert!(
        tasks.iter().all(|t| t.contains("JobState=COMPLETED")),
        "not every array task of job {shards_job} completed:\n{show}"
    );
    // The merge ran as its own job, after the shards.
    let merge_log = read_text(&slurm_out.join("logs/merge.log"));
    assert!(
        merge_log.contains(&format!("SLURM_JOB_ID={merge_job} ")),
        "logs/merge.log is not job {merge_job}'s:\n{}",
        tail(&merge_log, 20)
    );

    // The merged outputs are the unsharded run's, byte for byte.
    for file in ["results.json", "flights.json"] {
        let merged = read(&slurm_out.join(file));
        let unsharded = read(&single_out.join(file));
        assert!(
            merged == unsharded,
            "{file}: the Slurm run's ({} bytes) differs from the unsharded run's ({} bytes)",
            merged.len(),
            unsharded.len()
        );
    }

    // Only a passing run removes its directory: a failure leaves the logs to read.
    drop(cluster);
    let _ = std::fs::remove_dir_all(&tmp);
}
