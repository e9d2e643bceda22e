//! cargo-fuzz target `blob`: see [`yopo_fuzz::blob`] for the input layout and the invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::blob::check(data));
