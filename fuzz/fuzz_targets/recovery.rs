//! cargo-fuzz target `recovery`: see [`yopo_fuzz::recovery`] for the input layout and the
//! invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::recovery::check(data));
