//! Puts the board's memory map where cortex-m-rt's `link.x` finds it as `memory.x`:
//! `memory-an500.x` (the budgets as linker regions, Cortex-M7) or `memory-an547.x` (the
//! Cortex-M55 board); no `memory.x` may sit in the crate root, which the linker would search
//! first. It also puts
//! the co-processor image's model (`YOPO_FW_BLOB`, default `weights/compact.blob`) where
//! `src/bin/coprocessor.rs` includes it, and the model whose layers `src/bin/kernels.rs`
//! measures (`YOPO_KERNELS_BLOB`, default `weights/compact-random.blob`).
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    // The Cortex-M55 board (AN547) has its own memory map; every other target is the M7's.
    let memory: &[u8] = if env::var("TARGET").is_ok_and(|t| t.starts_with("thumbv8m.main")) {
        include_bytes!("memory-an547.x")
    } else {
        include_bytes!("memory-an500.x")
    };
    fs::write(out.join("memory.x"), memory).expect("write memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory-an500.x");
    println!("cargo:rerun-if-changed=memory-an547.x");
    let blob = env::var_os("YOPO_FW_BLOB")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../weights/compact.blob"));
    fs::copy(&blob, out.join("coprocessor.blob"))
        .unwrap_or_else(|e| panic!("YOPO_FW_BLOB {}: {e}", blob.display()));
    println!("cargo:rerun-if-env-changed=YOPO_FW_BLOB");
    println!("cargo:rerun-if-changed={}", blob.display());
    let kernels = env::var_os("YOPO_KERNELS_BLOB")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../weights/compact-random.blob"));
    fs::copy(&kernels, out.join("kernels.blob"))
        .unwrap_or_else(|e| panic!("YOPO_KERNELS_BLOB {}: {e}", kernels.display()));
    println!("cargo:rerun-if-env-changed=YOPO_KERNELS_BLOB");
    println!("cargo:rerun-if-changed={}", kernels.display());
    println!("cargo:rerun-if-changed=build.rs");
}
