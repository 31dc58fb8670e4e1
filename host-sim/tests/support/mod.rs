//! What several of host-sim's end-to-end tests share.

use std::path::{Path, PathBuf};

/// The Python with pymavlink: `CBFLY_PYTHON`, or the `.venv` scripts/setup-python makes.
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("CBFLY_PYTHON") {
        return p.into();
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        venv.exists(),
        "no Python with pymavlink: run scripts/setup-python (or set CBFLY_PYTHON)"
    );
    venv
}
