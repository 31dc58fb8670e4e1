//! What the end-to-end tests that start real processes share: the workspace's root, a
//! workspace binary built for the test (the release `cbfly-sim` that a sitl test runs, paced by
//! the wall clock, which a debug firmware cannot keep up with), the Python that runs the
//! client scripts, and the tail of a log for a failure message.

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

/// The release `cbfly-sim` ([`cargo_bin`]).
pub fn release_cbfly_sim() -> PathBuf {
    cargo_bin("cbfly-sim", "cbfly-sim", true)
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
