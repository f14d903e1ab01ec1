//! The aarch64 backend: NEON (every aarch64 Linux target has it), chosen at
//! build time by `cfg(target_feature = "neon")`. The convolution in NEON
//! register blocks, its ELU, sigmoid and softplus in NEON lanes, the DE
//! module's per-pixel kernels and PoseNet's sigmoid plane four lanes at a
//! time; pooling, upsampling and the channel-attention MLP portable or the
//! reference.

use super::backend::{Backend, PORTABLE};
use super::Activation;

mod activation;
mod attention;
mod conv;

/// Applies `act` to every value of `x` in place with the NEON activations
/// that end the convolution's interior columns ([`Activation::apply`]'s
/// bits). For tests and benchmarks of the activations alone.
pub fn activate_in_place(act: Activation, x: &mut [f32]) {
    activation::activate_in_place(act, x)
}

/// NEON: the [`PORTABLE`] kernels but for the convolution and the DE
/// module's per-pixel kernels.
pub const NEON: Backend = Backend {
    name: "aarch64 NEON",
    conv2d_channels: conv::conv2d_channels,
    global_avg_max_pool: attention::global_avg_max_pool,
    channel_mean_max: attention::channel_mean_max,
    scale_channels: attention::scale_channels,
    scale_pixels: attention::scale_pixels,
    sigmoid_f16_into: activation::sigmoid_f16_into,
    ..PORTABLE
};
