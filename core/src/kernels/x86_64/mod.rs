//! The x86-64 backends, chosen at run time from CPUID:
//! - [`avx2`]: AVX2 + FMA + F16C (x86-64-v3): the convolution in `ymm`
//!   register blocks, the DE module's pixel kernels and the activations
//!   eight lanes at a time;
//! - [`avx512`]: the same with the convolution's register blocks in `zmm`
//!   (AVX-512F), the rest as in [`avx2`].
//!
//! The kernels are compiled for their instruction sets whatever the build's
//! target features, so one binary runs the widest kernels of the CPU it
//! meets. Every function of the submodules runs only on a CPU with AVX2, FMA
//! and F16C (and AVX-512F for the `zmm` blocks): they are reached only
//! through the two tables here, which [`avx2`] and [`avx512`] hand out only
//! where CPUID (and the OS's saved register state, XGETBV) reports those
//! features.

#![allow(unsafe_code)]

use core::ops::Range;

use half::f16;

use super::backend::{Backend, PORTABLE};
use super::{Activation, Conv2d};
use crate::error::Result;

mod attention;
mod block;
mod conv;
mod elu;
mod exp;

cpufeatures::new!(cpu_avx2, "avx2", "fma", "f16c");
cpufeatures::new!(cpu_avx512, "avx512f", "avx2", "fma", "f16c");

/// The AVX2 backend where the CPU has AVX2, FMA and F16C.
pub fn avx2() -> Option<&'static Backend> {
    cpu_avx2::init().get().then_some(&AVX2)
}

/// The AVX-512 backend where the CPU also has AVX-512F.
pub fn avx512() -> Option<&'static Backend> {
    cpu_avx512::init().get().then_some(&AVX512)
}

/// Applies `act` to every value of `x` in place with the AVX2 activations
/// that end every convolution ([`Activation::apply`]'s bits), or returns
/// `false` and leaves `x` alone where the CPU lacks AVX2, FMA or F16C. For
/// tests and benchmarks of the activations alone.
pub fn activate_in_place(act: Activation, x: &mut [f32]) -> bool {
    if avx2().is_none() {
        return false;
    }
    // SAFETY: `avx2()` found the CPU's avx2, fma and f16c.
    unsafe { exp::activate_in_place(act, x) };
    true
}

/// Safe entry points of the submodules' kernels for the tables below.
macro_rules! entry {
    ($(#[$doc:meta])* $name:ident = $path:path, ($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {
        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        fn $name($($arg: $ty),*) $(-> $ret)? {
            // SAFETY: this function is reached only through `AVX2` or
            // `AVX512`, handed out only where CPUID reports the features
            // of the kernel called (module documentation).
            unsafe { $path($($arg),*) }
        }
    };
}

entry!(
    /// [`conv::conv2d_channels`] in `ymm` blocks.
    conv_avx2 = conv::conv2d_channels::<block::Avx2Blocks>,
    (p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], r: Option<&[f16]>, cos: Range<usize>, y: &mut [f16])
);
entry!(
    /// [`conv::conv2d_channels`] in `zmm` blocks.
    conv_avx512 = conv::conv2d_channels::<block::Avx512Blocks>,
    (p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], r: Option<&[f16]>, cos: Range<usize>, y: &mut [f16])
);
entry!(
    /// [`attention::global_avg_max_pool`].
    global_avg_max_pool = attention::global_avg_max_pool,
    (c: usize, hw: usize, x: &[f16], avg: &mut [f16], max: &mut [f16]) -> Result<()>
);
entry!(
    /// [`attention::channel_mean_max`].
    channel_mean_max = attention::channel_mean_max,
    (c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()>
);
entry!(
    /// [`attention::scale_channels`].
    scale_channels = attention::scale_channels,
    (hw: usize, s: &[f16], x: &mut [f16]) -> Result<()>
);
entry!(
    /// [`attention::scale_pixels`].
    scale_pixels = attention::scale_pixels,
    (s: &[f16], x: &mut [f16]) -> Result<()>
);
entry!(
    /// [`exp::sigmoid_f16_into`].
    sigmoid_f16_into = exp::sigmoid_f16_into,
    (src: &[f16], dst: &mut [f32])
);

/// AVX2 + FMA + F16C (the [`PORTABLE`] pooling, upsampling and channel attention).
const AVX2: Backend = Backend {
    name: "x86-64 AVX2",
    conv2d_channels: conv_avx2,
    global_avg_max_pool,
    channel_mean_max,
    scale_channels,
    scale_pixels,
    sigmoid_f16_into,
    ..PORTABLE
};

/// [`AVX2`] with the convolution in AVX-512F register blocks.
const AVX512: Backend = Backend { name: "x86-64 AVX-512", conv2d_channels: conv_avx512, ..AVX2 };
