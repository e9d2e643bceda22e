//! cargo-fuzz target `preprocess`: see [`yopo_fuzz::preprocess`] for the input layout and the invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::preprocess::check(data));
