//! dpvo host side: synthetic sequences and the KITTI-layout reader (`data`),
//! the community-compatible evaluation (`eval`), and the pieces of the `dpvo` CLI.

pub mod average;
pub mod bench;
pub mod check;
pub mod configure;
pub mod data;
pub mod eval;
pub mod export;
pub mod flash_file;
pub mod flex_ops;
pub mod layer_check;
pub mod loss;
pub mod model;
pub mod onnx_export;
pub mod quantize;
pub mod run;
pub mod train;
pub mod warp;

/// Atomic file writes, shared with `dpvo-fw`.
pub use dpvo_firmware_sim::atomic_write;
/// The command-line error type and its exit codes, shared with `dpvo-fw`.
pub use dpvo_firmware_sim::cli_error;
