//! MAVLink 2 signing end to end: `cbfly-sim sitl --signing-key FILE --instance 230` (the
//! firmware as its own process, started with the key) against pymavlink's signing
//! (`tests/interop/signing.py`, from `CBFLY_PYTHON`, default `.venv`): a signed client is
//! answered and changes a parameter; unsigned, wrong-key and replayed frames get nothing and
//! change nothing; the firmware's frames verify with the key and fail with another;
//! SETUP_SIGNING is refused unsigned, rotates the key and turns signing off when signed.
//! Also: key files that are missing, short or not hexadecimal are refused, naming the file.
//!
//! The sitl is `cbfly-sim-under-test`, built by `cargo test` with the test
//! (`cbfly_tests::cbfly_sim!`, as the interop tests use). Logs are kept under the test's temporary directory (`signing_sitl/`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use cbfly_tests::harness::{self, python, run_client, wait_ready, workspace_root};
use serde_json::Value;

/// How long the sitl may take to print `ready`.
const READY_TIMEOUT: Duration = Duration::from_secs(90);
/// What the client is told (`--timeout`); it is killed after a margin more.
const CLIENT_TIMEOUT_S: u64 = 60;
/// How long the sitl may take to exit after SIGTERM.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);
/// The instance (ports 14810, 18800; signing's range is 230..239).
const INSTANCE: u16 = 230;
/// The test key.
const KEY_HEX: &str = "8f1e2d3c4b5a69788796a5b4c3d2e1f00f1e2d3c4b5a69788796a5b4c3d2e1f0";

fn tmp_dir() -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("signing_sitl");
    std::fs::create_dir_all(&d).expect("temporary dir");
    d
}

/// A running sitl; on drop (a failed test) SIGTERMed so that it stops the firmware it
/// started, SIGKILLed if still running after 5 s.
struct Sitl(Child);

impl Drop for Sitl {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            let pid = self.0.id().to_string();
            let _ = Command::new("kill").args(["-TERM", &pid]).status();
            let until = Instant::now() + Duration::from_secs(5);
            while Instant::now() < until && matches!(self.0.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

fn tail(path: &Path, n: usize) -> String {
    let s = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

#[test]
fn pymavlink_signing_against_a_signed_sitl() {
    let exe = cbfly_tests::cbfly_sim!();
    let dir = tmp_dir();
    let key = dir.join("key.hex");
    std::fs::write(&key, format!("{KEY_HEX}\n")).expect("key file");
    let sitl_log = dir.join("sitl.log");
    let mut child = Command::new(&exe)
        .args(["sitl", "--instance", &INSTANCE.to_string(), "--speed", "2"])
        .arg("--signing-key")
        .arg(&key)
        .arg("--out")
        .arg(dir.join("out"))
        .current_dir(workspace_root())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&sitl_log).expect("sitl log"))
        .spawn()
        .expect("cbfly-sim sitl starts");
    let stdout = child.stdout.take().expect("stdout");
    let mut sitl = Sitl(child);
    if let Err(e) = wait_ready(stdout, &sitl_log, READY_TIMEOUT) {
        panic!("cbfly-sim sitl: {e}");
    }

    let mut cmd = Command::new(python("CBFLY_PYTHON", ".venv"));
    cmd.arg(workspace_root().join("tests/interop/signing.py"))
        .args(["--instance", &INSTANCE.to_string()])
        .args(["--timeout", &CLIENT_TIMEOUT_S.to_string()])
        .arg("--key-file")
        .arg(&key)
        .current_dir(workspace_root());
    let run = run_client(
        cmd,
        "signing.py",
        Duration::from_secs(CLIENT_TIMEOUT_S + 30),
    );
    std::fs::write(dir.join("client.log"), &run.stderr).ok();
    let json = run.json();
    // Every check of the module header held, by the client's own account.
    assert!(
        run.ok(),
        "signing.py: exit {:?}\nresult: {json}\nclient stderr:\n{}\nsitl stderr:\n{}",
        run.status,
        harness::tail(&run.stderr, 40),
        tail(&sitl_log, 40)
    );
    eprintln!("signing.py: {json}");

    let pid = sitl.0.id().to_string();
    let _ = Command::new("kill").args(["-TERM", &pid]).status();
    let until = Instant::now() + STOP_TIMEOUT;
    while sitl.0.try_wait().expect("wait sitl").is_none() {
        assert!(
            Instant::now() < until,
            "the sitl did not exit within {STOP_TIMEOUT:?} of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // The firmware's exit line counts exactly what the client sent that had to be refused:
    // 3 unsigned frames and an unsigned SETUP_SIGNING, 3 wrong-key frames and 1 on the
    // replaced key, the replay on two links; one rotation, one turning off, one refusal.
    let log = std::fs::read_to_string(&sitl_log).unwrap_or_default();
    let line = log
        .lines()
        .find(|l| l.starts_with("cbfly-fw: signing "))
        .unwrap_or_else(|| {
            panic!(
                "no signing line in the sitl's stderr: {}",
                tail(&sitl_log, 20)
            )
        });
    assert!(
        line.contains(
            "refused: 4 unsigned, 4 bad signature, 2 replayed, 0 stale stream, 0 replay table \
             full; SETUP_SIGNING: 1 key replaced, 1 turned off, 1 refused"
        ),
        "{line}"
    );
    // The same counters in the firmware's counters document, folded into summary.json.
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("out/summary.json")).expect("summary.json"),
    )
    .expect("summary.json parses");
    let signing = &summary["sitl"]["firmware_counters"]["signing"];
    for (name, want) in [
        ("on", Value::Bool(false)),
        ("unsigned_refused", 4.into()),
        ("bad_signature", 4.into()),
        ("replayed", 2.into()),
        ("setup_key_replaced", 1.into()),
        ("setup_turned_off", 1.into()),
        ("setup_refused_unsigned", 1.into()),
    ] {
        assert_eq!(signing[name], want, "{name}: {signing}");
    }
}

#[test]
fn bad_key_files_are_refused_naming_the_file() {
    let exe = cbfly_tests::cbfly_sim!();
    let dir = tmp_dir();
    let short = dir.join("short.hex");
    std::fs::write(&short, "0123abcd\n").expect("write");
    let not_hex = dir.join("not-hex.hex");
    std::fs::write(&not_hex, KEY_HEX.replacen('8', "x", 1)).expect("write");
    let missing = dir.join("missing.hex");
    let _ = std::fs::remove_file(&missing);
    let cases = [
        (&missing, "cannot read it"),
        (
            &short,
            "holds 8 characters, expected 64 hexadecimal characters",
        ),
        (&not_hex, "character 0 ('x') is not a hexadecimal digit"),
    ];
    for (file, why) in cases {
        // Both the sitl and the firmware it would start (`cbfly-sim firmware` is cbfly-fw).
        for args in [
            vec!["sitl", "--instance", "231"],
            vec!["firmware", "--no-clients"],
        ] {
            let o = Command::new(&exe)
                .args(&args)
                .arg("--signing-key")
                .arg(file)
                .stdin(Stdio::null())
                .output()
                .expect("runs");
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(
                o.status.code(),
                Some(2),
                "{args:?} {}: {err}",
                file.display()
            );
            assert!(
                err.contains(&format!("--signing-key {}: {why}", file.display())),
                "{args:?}: {err}"
            );
        }
    }
}
