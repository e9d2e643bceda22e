//! # yopo-host
//!
//! The std host harness around [`yopo_core`]: everything that runs on a workstation rather
//! than on the flight co-processor. One directory per role, each depending only on the ones
//! above it in this list:
//!
//! | module | role |
//! |---|---|
//! | [`progress`] | the one progress-bar style of long jobs |
//! | [`figure`] | text, scale bars, legends and titles on PNG figures |
//! | [`world`] | seeded worlds with exact signed distance (analytic solids; Perlin noise and PLY maps as voxel boxes), the depth camera, world pictures |
//! | [`model`] | the network: architecture files, float reference, random weights, calibration, quantization |
//! | [`sim`] | quadrotor, controller, planners that fly (baseline, int8 core, float), episodes, the benchmark suite |
//! | [`recording`] | ROS 2 MCAP / ROS 1 bag / PCL TIFF readers, the MCAP writer, recorded flights, replay state |
//! | [`train`] | training data, differentiable decode and costs, the trainer, export calibration |
//! | [`cli`] | the `yopo` command line: one module per subcommand, the only clap user |

pub mod cli;
pub mod figure;
pub mod model;
pub mod progress;
pub mod recording;
pub mod sim;
pub mod train;
pub mod world;
