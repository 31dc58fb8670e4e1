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
