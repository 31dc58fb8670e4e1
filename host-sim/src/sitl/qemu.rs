//! The firmware on an emulated microcontroller: QEMU's `mps2-an386` (a Cortex-M4 with FPU)
//! running the `cbfly-mcu` image (`firmware/mcu`), its UART0 on a pseudo-terminal that the
//! simulator opens as its serial link (docs/architecture.md, "The firmware on a
//! microcontroller"), and for `cbfly-sim sitl` its client UARTs (UART1, the offboard API;
//! UART2, the ground station) on two more, which [`super::client_bridge`] joins to PX4's UDP
//! ports.
//!
//! QEMU is started as
//!
//! ```text
//! qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor none
//!   -semihosting-config enable=on,target=native -chardev pty,id=sim -serial chardev:sim
//!   [-chardev pty,id=api -serial chardev:api -chardev pty,id=gcs -serial chardev:gcs]
//!   -kernel IMAGE [-append "[realtime] [key_file=PATH]"]
//! ```
//!
//! and announces each terminal on its standard error ("char device redirected to /dev/pts/N
//! (label sim)"). What the image prints over semihosting (its boot line, a panic) arrives on
//! QEMU's standard output; both are passed on to this process's standard error when verbose.
//! The signing key stays in its file: the image reads it over semihosting, so it is never on a
//! command line.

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
/// What the summary calls the simulator link.
pub const SIM_LINK: &str = "serial (QEMU mps2-an386 UART0)";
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

/// What QEMU and the image are started with.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct QemuOptions {
    /// Tick on SysTick (`-append realtime`), not on each HIL_SENSOR.
    pub realtime: bool,
    /// Put the client UARTs (UART1, UART2) on terminals too.
    pub client_links: bool,
    /// The key file the image requires MAVLink 2 signing with on its client links.
    pub signing_key: Option<PathBuf>,
}

/// The terminals QEMU put the image's UARTs on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Terminals {
    /// UART0, the simulator link.
    pub sim: String,
    /// UART1, the offboard API link (with [`QemuOptions::client_links`]).
    pub api: Option<String>,
    /// UART2, the ground-station link (with [`QemuOptions::client_links`]).
    pub gcs: Option<String>,
}

/// QEMU's arguments for `image`. `Err` names what cannot be passed (a key file path with a
/// space: the image's command line splits at spaces).
pub fn qemu_args(image: &Path, o: &QemuOptions) -> Result<Vec<String>, String> {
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
    ]
    .iter()
    .map(|s| (*s).to_string())
    .collect();
    if o.client_links {
        for label in ["api", "gcs"] {
            v.push("-chardev".into());
            v.push(format!("pty,id={label}"));
            v.push("-serial".into());
            v.push(format!("chardev:{label}"));
        }
    }
    v.push("-kernel".into());
    v.push(image.display().to_string());
    let mut append = Vec::new();
    if o.realtime {
        append.push("realtime".to_string());
    }
    if let Some(key) = &o.signing_key {
        // The image opens the file itself (over semihosting, from QEMU's working directory).
        let key = std::path::absolute(key)
            .map_err(|e| format!("--signing-key {}: {e}", key.display()))?;
        let path = key.display().to_string();
        if path.contains(' ') || path.len() > 199 {
            return Err(format!(
                "--signing-key {path}: the QEMU image takes a key file path of at most 199 \
                 bytes without spaces"
            ));
        }
        append.push(format!("key_file={path}"));
    }
    if !append.is_empty() {
        v.push("-append".into());
        v.push(append.join(" "));
    }
    Ok(v)
}

/// The label and terminal of QEMU's announcement of a character device, if `line` is one.
pub fn parse_pty(line: &str) -> Option<(&str, &str)> {
    let rest = line.strip_prefix("char device redirected to ")?;
    let (path, label) = rest.split_once(' ')?;
    let label = label.trim().strip_prefix("(label ")?.strip_suffix(')')?;
    Some((label, path))
}

/// Starts QEMU on `image`; returns the process and the terminals its UARTs are on.
pub fn start(image: &Path, o: &QemuOptions, verbose: bool) -> Result<(Child, Terminals), String> {
    if !image.exists() {
        return Err(format!(
            "no firmware image at {} (build it: {})",
            image.display(),
            build_command()
        ));
    }
    let mut child = Command::new(QEMU)
        .args(qemu_args(image, o)?)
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
    let until = std::time::Instant::now() + START_TIMEOUT;
    let wanted = if o.client_links { 3 } else { 1 };
    let mut found: Vec<(String, String)> = Vec::new();
    while found.len() < wanted {
        let left = until.saturating_duration_since(std::time::Instant::now());
        match rx.recv_timeout(left) {
            Ok(labelled) => found.push(labelled),
            Err(_) => {
                let _ = child.kill();
                let status = child.wait().ok();
                return Err(format!(
                    "{QEMU} did not announce its {wanted} serial terminal(s) within {} s \
                     (exit: {status:?})",
                    START_TIMEOUT.as_secs()
                ));
            }
        }
    }
    let of = |label: &str| {
        found
            .iter()
            .find(|(l, _)| l == label)
            .map(|(_, p)| p.clone())
    };
    let Some(sim) = of("sim") else {
        let _ = child.kill();
        let _ = child.wait();
        return Err(format!("{QEMU} announced no terminal for the sim device"));
    };
    Ok((
        child,
        Terminals {
            sim,
            api: of("api"),
            gcs: of("gcs"),
        },
    ))
}

/// Reads QEMU's output: sends each terminal's label and path on `tx` when announced, and
/// passes every other line (QEMU's warnings, the image's semihosting output) on to standard
/// error when verbose, prefixed with `prefix`; drains it otherwise, so QEMU never blocks on a
/// full pipe. The image's own failures (a panic, a key file it could not read) are always
/// passed on.
fn watch(out: impl Read, tx: mpsc::Sender<(String, String)>, verbose: bool, prefix: &str) {
    for line in BufReader::new(out).lines().map_while(Result::ok) {
        if let Some((label, path)) = parse_pty(&line) {
            let _ = tx.send((label.to_string(), path.to_string()));
        } else if verbose || line.contains("stopping") || line.contains("panic") {
            eprintln!("{prefix}{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_terminal_is_read_from_qemus_announcement_with_its_label() {
        assert_eq!(
            parse_pty("char device redirected to /dev/pts/7 (label sim)"),
            Some(("sim", "/dev/pts/7"))
        );
        assert_eq!(
            parse_pty("char device redirected to /dev/pts/8 (label api)"),
            Some(("api", "/dev/pts/8"))
        );
        assert_eq!(parse_pty("qemu-system-arm: warning: something"), None);
    }

    #[test]
    fn qemu_gets_the_board_the_uart_on_a_terminal_and_the_timing() {
        let image = Path::new("/x/cbfly-mcu");
        let joined = qemu_args(image, &QemuOptions::default()).unwrap().join(" ");
        assert!(joined.contains("-machine mps2-an386"), "{joined}");
        assert!(
            joined.contains("-chardev pty,id=sim -serial chardev:sim -kernel"),
            "{joined}"
        );
        assert!(joined.ends_with("-kernel /x/cbfly-mcu"), "{joined}");
        let rt = QemuOptions {
            realtime: true,
            ..QemuOptions::default()
        };
        let rt = qemu_args(image, &rt).unwrap().join(" ");
        assert!(rt.ends_with("-append realtime"), "{rt}");
        // The client UARTs in order (UART1, then UART2) and the key file by its absolute path.
        let sitl = QemuOptions {
            realtime: false,
            client_links: true,
            signing_key: Some(PathBuf::from("/k/key.hex")),
        };
        let a = qemu_args(image, &sitl).unwrap().join(" ");
        assert!(
            a.contains(
                "-serial chardev:sim -chardev pty,id=api -serial chardev:api -chardev \
                 pty,id=gcs -serial chardev:gcs -kernel"
            ),
            "{a}"
        );
        assert!(a.ends_with("-append key_file=/k/key.hex"), "{a}");
        let spaced = QemuOptions {
            signing_key: Some(PathBuf::from("/k/my key.hex")),
            ..sitl
        };
        let e = qemu_args(image, &spaced).unwrap_err();
        assert!(e.contains("--signing-key /k/my key.hex"), "{e}");
    }
}
