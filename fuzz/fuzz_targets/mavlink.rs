//! cargo-fuzz target `mavlink`: see [`yopo_fuzz::mavlink`] for the input layout and the
//! invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::mavlink::check(data));
