//! cargo-fuzz target `memory`: see [`yopo_fuzz::memory`] for the input layout and the
//! invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::memory::check(data));
