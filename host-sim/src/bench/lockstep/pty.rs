//! A socat PTY pair for the serial runs: two pseudo-terminals joined back to back, reached
//! through symbolic links in a scratch directory; socat is killed when the pair is dropped.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long socat may take to create its links.
const START_TIMEOUT: Duration = Duration::from_secs(10);

/// A running `socat pty pty` and the paths of its two ends.
pub struct PtyPair {
    child: Child,
    /// The simulator's end.
    pub sim: PathBuf,
    /// The firmware's end.
    pub firmware: PathBuf,
}

impl PtyPair {
    /// Starts socat with both ends linked under `dir`; `Err` says why not (e.g. no socat).
    pub fn start(dir: &Path) -> Result<Self, String> {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        let (sim, firmware) = (dir.join("ttySim"), dir.join("ttyFw"));
        for p in [&sim, &firmware] {
            let _ = std::fs::remove_file(p);
        }
        let pty = |p: &Path| format!("pty,raw,echo=0,link={}", p.display());
        let mut child = Command::new("socat")
            .args([pty(&sim), pty(&firmware)])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => "socat is not installed".to_string(),
                _ => format!("cannot start socat: {e}"),
            })?;
        let start = Instant::now();
        while !(sim.exists() && firmware.exists()) {
            if let Ok(Some(status)) = child.try_wait() {
                return Err(format!("socat exited ({status}) before creating its PTYs"));
            }
            if start.elapsed() > START_TIMEOUT {
                let _ = child.kill();
                let _ = child.wait();
                return Err("socat did not create its PTYs".into());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(Self {
            child,
            sim,
            firmware,
        })
    }
}

impl Drop for PtyPair {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
