//! dpvo host side, by what each part is:
//! - [`datasets`]: the synthetic sequence generator and the KITTI-layout reader;
//! - [`learn`]: the Burn networks, the losses, view synthesis and training;
//! - [`deploy`]: what goes to the device: fp16 quantisation, flash images
//!   read from disk, the ONNX export;
//! - [`eval`]: the community-compatible evaluation;
//! - [`commands`]: the `dpvo` commands built from them.

pub mod commands;
pub mod datasets;
pub mod deploy;
pub mod eval;
pub mod learn;

/// Atomic file writes, shared with `dpvo-fw`.
pub use dpvo_firmware_sim::atomic_write;
/// The command-line error type and its exit codes, shared with `dpvo-fw`.
pub use dpvo_firmware_sim::cli_error;
