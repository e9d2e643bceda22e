//! # yopo-host
//!
//! The std host harness around [`yopo_core`]: everything that runs on a workstation rather
//! than on the flight co-processor (simulator, recordings, float reference, quantization).
pub mod camera;
pub mod decode_cmd;
pub mod sim;
pub mod sim_cmd;
pub mod world;
