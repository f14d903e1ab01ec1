//! What goes to the device: the trained weights quantised to fp16
//! ([`quantize`]), flash images read from disk ([`flash_file`]) and the
//! folded networks as ONNX ([`onnx_export`]).

pub mod flash_file;
pub mod onnx_export;
pub mod quantize;
