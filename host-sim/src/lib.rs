//! # yopo-host
//!
//! The std host harness around [`yopo_core`]: everything that runs on a workstation rather
//! than on the flight co-processor (simulator, recordings, float reference, quantization).

pub mod arch;
pub mod arch_cmd;
pub mod bench_nn;
pub mod calib;
pub mod camera;
pub mod decode_cmd;
pub mod float_ref;
pub mod init;
pub mod link_peer;
pub mod planners;
pub mod quant_compare;
pub mod quantize;
pub mod recording;
pub mod sim;
pub mod sim_cmd;
pub mod train;
pub mod world;
