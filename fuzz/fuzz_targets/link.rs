//! cargo-fuzz target `link`: see [`yopo_fuzz::link`] for the input layout and the invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::link::check(data));
