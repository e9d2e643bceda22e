//! cargo-fuzz target `head`: see [`yopo_fuzz::head`] for the input layout and the invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::head::check(data));
