//! The firmware on an emulated microcontroller: QEMU's `mps2-an386` (a Cortex-M4 with FPU)
//! running the `cbfly-mcu` image (`firmware/mcu`), its UART0 on a pseudo-terminal that the
//! simulator opens as its serial link (docs/architecture.md, "The firmware on a
//! microcontroller").
//!
//! QEMU is started as
//!
//! ```text
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor none
//!   -semihosting-config enable=on,target=native -chardev pty,id=sim -serial chardev:sim
//!   -kernel IMAGE [-append realtime]
//! ```
//!
//! and announces the terminal on its standard error ("char device redirected to /dev/pts/N
//! (label sim)"). What the image prints over semihosting (its boot line, a panic) arrives on
//! QEMU's standard output; both are passed on to this process's standard error when verbose.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The emulator.
pub const QEMU: &str = "qemu-system-arm";
/// The image's name in cargo's target directory.
pub const IMAGE_NAME: &str = "cbfly-mcu";
/// The bare-metal target the image is built for.
pub const TARGET: &str = "thumbv7em-none-eabihf";
/// How long QEMU may take to announce its terminal.
pub const START_TIMEOUT: Duration = Duration::from_secs(10);
/// What the summary says flew.
pub const RUNS_ON: &str = "cbfly-mcu on QEMU mps2-an386 (Cortex-M4F)";

/// The image next to this executable's build: `<target>/thumbv7em-none-eabihf/release/cbfly-mcu`
/// for `<target>/{debug,release}/cbfly-sim` (or a test binary in `<target>/*/deps/`).
pub fn default_image() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    exe.ancestors()
        .skip(1)
        .map(|dir| dir.join(TARGET).join("release").join(IMAGE_NAME))
        .find(|p| p.exists())
}

/// The command that builds the image.
pub fn build_command() -> String {
    format!("cargo build --release --target {TARGET} -p cbfly-mcu")
}

/// QEMU's arguments for `image`.
pub fn qemu_args(image: &Path, realtime: bool) -> Vec<String> {
    let mut v: Vec<String> = [
        "-cpu",
        "cortex-m4",
        "-machine",
        "mps2-an386",
        "-nographic",
        "-monitor",
        "none",
        "-semihosting-config",
        "enable=on,target=native",
        "-chardev",
        "pty,id=sim",
        "-serial",
        "chardev:sim",
        "-kernel",
    ]
    .iter()
    .map(|s| (*s).to_string())
    .collect();
    v.push(image.display().to_string());
    if realtime {
        v.push("-append".into());
        v.push("realtime".into());
    }
    v
}

/// The terminal in QEMU's announcement of the `sim` character device, if `line` is it.
pub fn parse_pty(line: &str) -> Option<&str> {
    let rest = line.strip_prefix("char device redirected to ")?;
    let (path, label) = rest.split_once(' ')?;
    (label.trim() == "(label sim)").then_some(path)
}

/// Starts QEMU on `image`; returns the process and the terminal its UART0 is on.
pub fn start(image: &Path, realtime: bool, verbose: bool) -> Result<(Child, String), String> {
    if !image.exists() {
        return Err(format!(
            "no firmware image at {} (build it: {})",
            image.display(),
            build_command()
        ));
    }
    let mut child = Command::new(QEMU)
        .args(qemu_args(image, realtime))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            format!("cannot start {QEMU}: {e} (on Debian: apt-get install qemu-system-arm)")
        })?;
    let stderr = child.stderr.take().expect("piped");
    let stdout = child.stdout.take().expect("piped");
    // QEMU announces the terminal on standard error or output, depending on its version and
    // options: watch both.
    let (tx, rx) = mpsc::channel();
    let tx2 = tx.clone();
    std::thread::spawn(move || watch(stderr, tx, verbose, "qemu: "));
    std::thread::spawn(move || watch(stdout, tx2, verbose, ""));
    match rx.recv_timeout(START_TIMEOUT) {
        Ok(pty) => Ok((child, pty)),
        Err(_) => {
            let _ = child.kill();
            let status = child.wait().ok();
            Err(format!(
                "{QEMU} did not announce its serial terminal within {} s (exit: {status:?})",
                START_TIMEOUT.as_secs()
            ))
        }
    }
}

/// Reads QEMU's output: sends the terminal's path on `tx` when announced, and passes every
/// other line (QEMU's warnings, the image's semihosting output) on to standard error when
/// verbose, prefixed with `prefix`; drains it otherwise, so QEMU never blocks on a full pipe.
fn watch(out: impl Read, tx: mpsc::Sender<String>, verbose: bool, prefix: &str) {
    let mut tx = Some(tx);
    for line in BufReader::new(out).lines().map_while(Result::ok) {
        if let Some(path) = parse_pty(&line) {
            if let Some(tx) = tx.take() {
                let _ = tx.send(path.to_string());
            }
        } else if verbose {
            eprintln!("{prefix}{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_terminal_is_read_from_qemus_announcement_of_the_sim_device_only() {
        assert_eq!(
            parse_pty("char device redirected to /dev/pts/7 (label sim)"),
            Some("/dev/pts/7")
        );
        assert_eq!(
            parse_pty("char device redirected to /dev/pts/8 (label other)"),
            None
        );
        assert_eq!(parse_pty("qemu-system-arm: warning: something"), None);
    }

    #[test]
    fn qemu_gets_the_board_the_uart_on_a_terminal_and_the_timing() {
        let a = qemu_args(Path::new("/x/cbfly-mcu"), false);
        let joined = a.join(" ");
        assert!(joined.contains("-machine mps2-an386"), "{joined}");
        assert!(
            joined.contains("-chardev pty,id=sim -serial chardev:sim"),
            "{joined}"
        );
        assert!(joined.ends_with("-kernel /x/cbfly-mcu"), "{joined}");
        let rt = qemu_args(Path::new("/x/cbfly-mcu"), true).join(" ");
        assert!(rt.ends_with("-append realtime"), "{rt}");
    }
}
