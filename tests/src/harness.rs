//! What the end-to-end tests that start real processes share: the workspace's root, a
//! workspace binary built for the test, the `cbfly-sim` the sitl tests run, the Python that
//! runs the client scripts, and the tail of a log for a failure message.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace's root directory.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// Builds `bin` of `package` (in the release profile when `release`, else in the running
/// test's profile) in the running test's target directory, and returns its path.
pub fn cargo_bin(package: &str, bin: &str, release: bool) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    // target/<profile>/deps/<test>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>")
        .to_path_buf();
    let target_dir = profile_dir.parent().expect("target/").to_path_buf();
    let release = release || profile_dir.file_name().is_some_and(|n| n == "release");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "--quiet", "-p", package, "--bin", bin])
        .current_dir(workspace_root())
        .env("CARGO_TARGET_DIR", &target_dir);
    if release {
        cmd.arg("--release");
    }
    let status = cmd.status().expect("cargo build runs");
    assert!(
        status.success(),
        "cargo build -p {package} --bin {bin} failed"
    );
    let dir = if release {
        target_dir.join("release")
    } else {
        profile_dir
    };
    let path = dir.join(bin);
    assert!(path.exists(), "{} missing after the build", path.display());
    path
}

/// The `cbfly-sim` the sitl tests run (a `PathBuf`): this package's `cbfly-sim-under-test`,
/// the same entry point as host-sim's binary, which `cargo test` built with the very test that
/// expands this macro (`CARGO_BIN_EXE_*` exists for integration tests only), in its profile
/// (dependencies at opt-level 2, the workspace at 1: a lockstep sitl keeps twice real time with
/// both cores loaded) and with its features. Nothing is built at run time, so nothing is built
/// twice, and no other build can replace it mid-run.
#[macro_export]
macro_rules! cbfly_sim {
    () => {
        std::path::PathBuf::from(env!("CARGO_BIN_EXE_cbfly-sim-under-test"))
    };
}

/// The Python named by the environment variable `var`, else the one in the workspace's
/// virtual environment `venv` (`scripts/setup-python` makes both of cbfly's).
pub fn python(var: &str, venv: &str) -> PathBuf {
    let py = std::env::var_os(var)
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(venv).join("bin/python"));
    assert!(
        py.exists(),
        "no Python at {} ({var} unset or wrong): run scripts/setup-python",
        py.display()
    );
    py
}

/// The last `n` lines of `s`.
pub fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// What a client script left: its exit status (`None`: killed at its deadline), its standard
/// output and its standard error.
pub struct ClientRun {
    /// The exit status; `None` when it was killed after `kill_after`.
    pub status: Option<std::process::ExitStatus>,
    /// Everything it printed on standard output.
    pub stdout: String,
    /// Everything it printed on standard error.
    pub stderr: String,
}

impl ClientRun {
    /// The last line of standard output that parses as JSON (the interop scripts' result
    /// line), or null.
    pub fn json(&self) -> serde_json::Value {
        self.stdout
            .lines()
            .rev()
            .find_map(|l| serde_json::from_str(l.trim()).ok())
            .unwrap_or(serde_json::Value::Null)
    }

    /// Whether it exited 0 and its result line says `"ok": true`.
    pub fn ok(&self) -> bool {
        self.status.is_some_and(|s| s.success()) && self.json()["ok"] == true
    }
}

/// Reads `r` to its end on a thread of its own.
fn drain(mut r: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        let _ = r.read_to_string(&mut s);
        s
    })
}

/// Runs `cmd` (stdin closed, both outputs captured) to its end, killing it after `kill_after`.
pub fn run_client(mut cmd: Command, name: &str, kill_after: std::time::Duration) -> ClientRun {
    use std::process::Stdio;
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
    let out_t = drain(child.stdout.take().expect("stdout"));
    let err_t = drain(child.stderr.take().expect("stderr"));
    let until = std::time::Instant::now() + kill_after;
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait client") {
            break Some(s);
        }
        if std::time::Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    ClientRun {
        status,
        stdout: out_t.join().unwrap_or_default(),
        stderr: err_t.join().unwrap_or_default(),
    }
}

/// Waits until a started sitl prints its `ready` line on `stdout`, then keeps draining it;
/// `Err` says why not (it ended first, or `timeout` passed), with the tail of its `log`.
pub fn wait_ready(
    stdout: std::process::ChildStdout,
    log: &Path,
    timeout: std::time::Duration,
) -> Result<(), String> {
    use std::io::{BufRead, BufReader};
    use std::sync::mpsc;
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let log_tail = || tail(&std::fs::read_to_string(log).unwrap_or_default(), 40);
    let until = std::time::Instant::now() + timeout;
    loop {
        match rx.recv_timeout(std::time::Duration::from_millis(200)) {
            Ok(line) if line.contains("ready") => break,
            Ok(_) | Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                return Err(format!("the sitl ended before `ready`: {}", log_tail()))
            }
        }
        if std::time::Instant::now() > until {
            return Err(format!("no `ready` within {timeout:?}: {}", log_tail()));
        }
    }
    std::thread::spawn(move || for _ in rx {});
    Ok(())
}
