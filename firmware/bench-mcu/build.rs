//! On the bare-metal target, hands cortex-m-rt the building crate's memory map (its memory.x,
//! found on the linker's search path) and links the images with cortex-m-rt's link.x. Shared
//! by firmware/bench-mcu and firmware/mcu (`build = "../bench-mcu/build.rs"`); cargo rebuilds
//! when this script changes, and it asks to rerun when memory.x does.
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=memory.x");
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() != Ok("none") {
        return;
    }
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x copied to OUT_DIR");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
}
