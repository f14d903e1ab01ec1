//! Kernels faster than the reference on every target, in portable Rust
//! (no intrinsics), bit-identical to it: pooling and upsampling, which every
//! backend but the reference runs, and the convolution of targets without
//! an instruction-set backend.

mod conv;
mod pool_max;
mod upsample_nearest;

pub(crate) use conv::conv2d_channels;
pub use pool_max::pool2d;
pub use upsample_nearest::upsample;
