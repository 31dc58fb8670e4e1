//! Building the bare-metal images with cargo and finding their ELF files: `cargo build
//! --release --target thumbv7em-none-eabihf -p cbfly-bench-mcu -p cbfly-link-check -p
//! cbfly-mcu` from the
//! repository (a no-op when they are up to date), with cargo's JSON messages naming each
//! executable it produced.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The target.
pub const TARGET: &str = "thumbv7em-none-eabihf";
/// The packages built.
pub const PACKAGES: &[&str] = &["cbfly-bench-mcu", "cbfly-link-check", "cbfly-mcu"];
/// The image whose sections are the firmware's footprint.
pub const FOOTPRINT: &str = "cbfly-footprint";
/// The image that measures stack and instructions under QEMU.
pub const STACK: &str = "cbfly-stack";
/// The control core alone (every `f32` path, no runtime).
pub const CORE: &str = "cbfly-link-check";
/// The flying image: the cycle with the board's UART driver, rings and SysTick
/// (`firmware/mcu`, what `cbfly-sim run --firmware qemu` flies).
pub const FLYING: &str = "cbfly-mcu";

/// The command line, as the page shows it.
pub fn command_line() -> String {
    let mut s = format!("cargo build --release --target {TARGET}");
    for p in PACKAGES {
        s.push_str(" -p ");
        s.push_str(p);
    }
    s
}

/// The executables in cargo's `--message-format=json` output, by target name.
pub fn executables(json_lines: &str) -> BTreeMap<String, PathBuf> {
    let mut out = BTreeMap::new();
    for line in json_lines.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if v["reason"] != "compiler-artifact" {
            continue;
        }
        if let (Some(name), Some(exe)) = (v["target"]["name"].as_str(), v["executable"].as_str()) {
            out.insert(name.to_string(), PathBuf::from(exe));
        }
    }
    out
}

/// Builds the images from `repo` and returns their ELF paths by name. When cargo fails, the
/// images already in `repo/target` are used if they exist (with the failure as a note), else
/// the failure is the error.
pub fn build(repo: &Path) -> Result<(BTreeMap<String, PathBuf>, Option<String>), String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(repo)
        .args(["build", "--release", "--target", TARGET])
        .arg("--message-format=json-render-diagnostics");
    for p in PACKAGES {
        cmd.args(["-p", p]);
    }
    let failure = match cmd.output() {
        Ok(out) if out.status.success() => {
            let found = executables(&String::from_utf8_lossy(&out.stdout));
            return match [FOOTPRINT, STACK, CORE, FLYING]
                .iter()
                .find(|n| !found.contains_key(**n))
            {
                None => Ok((found, None)),
                Some(n) => Err(format!("cargo built no {n}")),
            };
        }
        Ok(out) => {
            let stderr = String::from_utf8_lossy(&out.stderr);
            let last = stderr
                .lines()
                .rfind(|l| l.contains("error"))
                .unwrap_or("")
                .trim()
                .to_string();
            format!(
                "`{}` failed ({}){}",
                command_line(),
                out.status,
                if last.is_empty() {
                    String::new()
                } else {
                    format!(": {last}")
                }
            )
        }
        Err(e) => format!("cannot run {}: {e}", Path::new(&cargo).display()),
    };
    let dir = repo.join("target").join(TARGET).join("release");
    let found: BTreeMap<String, PathBuf> = [FOOTPRINT, STACK, CORE]
        .iter()
        .map(|n| (n.to_string(), dir.join(n)))
        .filter(|(_, p)| p.is_file())
        .collect();
    if found.contains_key(FOOTPRINT) {
        Ok((
            found,
            Some(format!(
                "{failure}; the images already in {} were used and may be out of date",
                dir.display()
            )),
        ))
    } else {
        Err(format!(
            "{failure} (is the target installed? `rustup target add {TARGET}`)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn executables_come_from_compiler_artifacts_only() {
        let lines = r#"{"reason":"compiler-artifact","target":{"name":"cbfly_link","kind":["lib"]},"executable":null}
{"reason":"compiler-artifact","target":{"name":"cbfly-stack","kind":["bin"]},"executable":"/t/release/cbfly-stack"}
not json
{"reason":"build-finished","success":true}
{"reason":"compiler-artifact","target":{"name":"cbfly-footprint","kind":["bin"]},"executable":"/t/release/cbfly-footprint"}"#;
        let found = executables(lines);
        assert_eq!(found.len(), 2);
        assert_eq!(
            found["cbfly-stack"],
            PathBuf::from("/t/release/cbfly-stack")
        );
        assert_eq!(
            found["cbfly-footprint"],
            PathBuf::from("/t/release/cbfly-footprint")
        );
    }

    #[test]
    fn the_command_line_names_the_target_and_every_package() {
        assert_eq!(
            command_line(),
            "cargo build --release --target thumbv7em-none-eabihf -p cbfly-bench-mcu -p cbfly-link-check -p cbfly-mcu"
        );
    }
}
