//! # The planner network on the host
//!
//! Everything about the network that is not flying it: [`arch`] describes an architecture
//! (layers, shapes, MACs, the compact network's budgets; `weights/arch/*.json`), [`float_ref`]
//! runs it in `f32` (batch norm folded, the same layer order as the int8 engine), [`init`] makes
//! deterministic random weights, [`import`] reads upstream checkpoints, [`calib`] the
//! calibration frames and range estimators, [`quantize`] the int8 blob the core runs, [`onnx`]
//! the float network as an ONNX model, and [`compare`] how float and int8 outputs agree after
//! decoding.

pub mod arch;
pub mod calib;
pub mod compare;
pub mod float_ref;
pub mod import;
pub mod init;
pub mod onnx;
pub mod quantize;
