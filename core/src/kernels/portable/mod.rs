//! Kernels faster than the reference on every target, in portable Rust
//! (no intrinsics), bit-identical to it; every backend but the reference
//! runs them.

mod pool_max;
mod upsample_nearest;

pub use pool_max::pool2d;
pub use upsample_nearest::upsample;
