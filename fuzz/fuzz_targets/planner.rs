//! cargo-fuzz target `planner`: see [`yopo_fuzz::planner`] for the input layout and the invariants.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| yopo_fuzz::planner::check(data));
