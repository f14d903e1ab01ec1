//! One table of kernel functions per instruction set ([`Backend`]), and the
//! choice of the fastest one the CPU runs.
//!
//! Every backend gives the reference's bits for every kernel (the numerics
//! contract, [`super`]): a backend is a choice of speed, never of results.
//! A backend names every field of the table, so one missing a kernel does
//! not compile. The nets take their backend once, at `new`
//! ([`Backend::fastest`]), and call through the table from then on.

use core::ops::Range;

use half::f16;

use super::{portable, reference, Conv2d, Pool2d, Upsample};
use crate::error::{Error, Result};

/// Output channels `cos` of a convolution into their planes (`y_part`,
/// `cos.len() · out_h · out_w` values): arguments `p, x0, x1, w, b,
/// residual, cos, y_part`, which must have passed [`reference::check_conv`].
pub(crate) type ConvChannels = fn(&Conv2d, &[f16], &[f16], &[f16], &[f16], Option<&[f16]>, Range<usize>, &mut [f16]);
/// `c, hw, x, a, b`: two vectors from `c × hw` planes
/// ([`reference::global_avg_max_pool`], [`reference::channel_mean_max`]).
pub(crate) type PlanePair = fn(usize, usize, &[f16], &mut [f16], &mut [f16]) -> Result<()>;
/// [`reference::channel_attention`]'s arguments.
pub(crate) type ChannelAttention = fn(&[f16], &[f16], &[f16], &[f16], &[f16], &[f16], &mut [f16], &mut [f16]) -> Result<()>;

/// The kernels the two nets run, one implementation each. Obtained from
/// [`Backend::reference`], [`Backend::fastest`] or [`Backend::available`].
#[derive(Debug)]
pub struct Backend {
    pub(crate) name: &'static str,
    pub(crate) conv2d_channels: ConvChannels,
    pub(crate) pool2d: fn(&Pool2d, &[f16], &mut [f16]) -> Result<()>,
    pub(crate) upsample: fn(&Upsample, &[f16], &mut [f16]) -> Result<()>,
    pub(crate) global_avg_max_pool: PlanePair,
    pub(crate) channel_attention: ChannelAttention,
    pub(crate) channel_mean_max: PlanePair,
    pub(crate) scale_channels: fn(usize, &[f16], &mut [f16]) -> Result<()>,
    pub(crate) scale_pixels: fn(&[f16], &mut [f16]) -> Result<()>,
    pub(crate) sigmoid_f16_into: fn(&[f16], &mut [f32]),
}

/// The scalar reference kernels ([`reference`]).
const REFERENCE: Backend = Backend {
    name: "reference",
    conv2d_channels: reference::conv2d_channels,
    pool2d: reference::pool2d,
    upsample: reference::upsample,
    global_avg_max_pool: reference::global_avg_max_pool,
    channel_attention: reference::channel_attention,
    channel_mean_max: reference::channel_mean_max,
    scale_channels: reference::scale_channels,
    scale_pixels: reference::scale_pixels,
    sigmoid_f16_into: reference::sigmoid_f16_into,
};

/// The reference with the [`portable`] convolution, pooling and
/// upsampling: the fastest backend of a target without an instruction-set
/// module (a Cortex-M, for one), and what the others start from.
pub(crate) const PORTABLE: Backend = Backend {
    name: "portable",
    conv2d_channels: portable::conv2d_channels,
    pool2d: portable::pool2d,
    upsample: portable::upsample,
    ..REFERENCE
};

/// This target's instruction-set backends the CPU runs, fastest first.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
fn instruction_set_backends() -> [Option<&'static Backend>; 2] {
    [super::x86_64::avx512(), super::x86_64::avx2()]
}

/// This target's instruction-set backends the CPU runs, fastest first.
#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
fn instruction_set_backends() -> [Option<&'static Backend>; 2] {
    [Some(&super::aarch64::NEON), None]
}

/// This target's instruction-set backends the CPU runs (none: no module).
#[cfg(not(any(all(target_arch = "x86_64", target_feature = "sse2"), all(target_arch = "aarch64", target_feature = "neon"))))]
fn instruction_set_backends() -> [Option<&'static Backend>; 2] {
    [None, None]
}

impl Backend {
    /// The scalar reference, which defines every kernel's bits.
    pub fn reference() -> &'static Backend {
        &REFERENCE
    }

    /// The fastest backend this CPU runs: on x86-64 the widest of AVX-512
    /// and AVX2 that CPUID reports (detected once, then cached), on aarch64
    /// NEON, elsewhere the portable kernels.
    pub fn fastest() -> &'static Backend {
        instruction_set_backends().into_iter().flatten().next().unwrap_or(&PORTABLE)
    }

    /// Every backend this CPU runs, fastest first, the portable kernels and
    /// the reference last.
    pub fn available() -> impl Iterator<Item = &'static Backend> {
        instruction_set_backends().into_iter().flatten().chain([&PORTABLE, &REFERENCE])
    }

    /// The available backend called `name` (see [`Backend::name`]).
    pub fn by_name(name: &str) -> Option<&'static Backend> {
        Backend::available().find(|b| b.name == name)
    }

    /// What the backend is: `"reference"`, `"portable"`, `"x86-64 AVX2"`,
    /// `"x86-64 AVX-512"` or `"aarch64 NEON"`.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// A 2-D convolution ([`Conv2d`], [`reference::conv2d`]'s contract).
    #[allow(clippy::too_many_arguments)]
    pub fn conv2d(&self, p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], residual: Option<&[f16]>, y: &mut [f16]) -> Result<()> {
        reference::check_conv(p, x0, x1, w, b, residual, y)?;
        (self.conv2d_channels)(p, x0, x1, w, b, residual, 0..p.cout as usize, y);
        Ok(())
    }

    /// 2-D pooling ([`reference::pool2d`]).
    pub fn pool2d(&self, p: &Pool2d, x: &[f16], y: &mut [f16]) -> Result<()> {
        (self.pool2d)(p, x, y)
    }

    /// Upsampling ([`reference::upsample`]).
    pub fn upsample(&self, p: &Upsample, x: &[f16], y: &mut [f16]) -> Result<()> {
        (self.upsample)(p, x, y)
    }

    /// Per-channel mean and maximum of `c × hw` planes ([`reference::global_avg_max_pool`]).
    pub fn global_avg_max_pool(&self, c: usize, hw: usize, x: &[f16], avg: &mut [f16], max: &mut [f16]) -> Result<()> {
        (self.global_avg_max_pool)(c, hw, x, avg, max)
    }

    /// The DE module's channel attention ([`reference::channel_attention`]).
    #[allow(clippy::too_many_arguments)]
    pub fn channel_attention(
        &self,
        avg: &[f16],
        max: &[f16],
        w1: &[f16],
        b1: &[f16],
        w2: &[f16],
        b2: &[f16],
        hidden: &mut [f16],
        a_c: &mut [f16],
    ) -> Result<()> {
        (self.channel_attention)(avg, max, w1, b1, w2, b2, hidden, a_c)
    }

    /// Per-pixel mean and maximum over the channels of `c × hw` planes ([`reference::channel_mean_max`]).
    pub fn channel_mean_max(&self, c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()> {
        (self.channel_mean_max)(c, hw, x, mean, max)
    }

    /// Scales each channel in place ([`reference::scale_channels`]).
    pub fn scale_channels(&self, hw: usize, s: &[f16], x: &mut [f16]) -> Result<()> {
        (self.scale_channels)(hw, s, x)
    }

    /// Scales each pixel in place ([`reference::scale_pixels`]).
    pub fn scale_pixels(&self, s: &[f16], x: &mut [f16]) -> Result<()> {
        (self.scale_pixels)(s, x)
    }

    /// `dst[i] = sigmoid(src[i])` as f32 ([`reference::sigmoid_f16_into`]);
    /// `src` and `dst` of equal length.
    pub fn sigmoid_f16_into(&self, src: &[f16], dst: &mut [f32]) -> Result<()> {
        if src.len() != dst.len() {
            return Err(Error::BadLength("sigmoid_f16_into"));
        }
        (self.sigmoid_f16_into)(src, dst);
        Ok(())
    }
}
