//! Puts `memory.x` (the budgets as linker regions) where cortex-m-rt's `link.x` finds it, and
//! the co-processor image's model (`YOPO_FW_BLOB`, default `weights/compact.blob`) where
//! `src/bin/coprocessor.rs` includes it.
use std::{env, fs, path::PathBuf};

fn main() {
    let out = PathBuf::from(env::var_os("OUT_DIR").expect("OUT_DIR"));
    fs::write(out.join("memory.x"), include_bytes!("memory.x")).expect("write memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    println!("cargo:rerun-if-changed=memory.x");
    let blob = env::var_os("YOPO_FW_BLOB")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("../../weights/compact.blob"));
    fs::copy(&blob, out.join("coprocessor.blob"))
        .unwrap_or_else(|e| panic!("YOPO_FW_BLOB {}: {e}", blob.display()));
    println!("cargo:rerun-if-env-changed=YOPO_FW_BLOB");
    println!("cargo:rerun-if-changed={}", blob.display());
    println!("cargo:rerun-if-changed=build.rs");
}
