//! fp16 kernels: shapes and parameters here, the portable scalar reference in
//! [`reference`](mod@reference).
//!
//! # Numerics contract (docs/design.md §5)
//! Inputs, weights and outputs are IEEE binary16 ([`f16`](struct@f16)); arithmetic is f32;
//! every stored value is rounded to nearest-even by `f16::from_f32`. Layout is
//! CHW (one image, channels outermost). Each kernel documents its per-element
//! accumulation order; an optimized kernel must reproduce that order and the
//! same fused multiply-add (`libm::fmaf`, a single rounding; for two f16
//! operands the same as an f32 multiply then add, [`portable`]) bit for bit.
//!
//! # Backends
//! [`Backend`] is one table of these kernels per instruction set, chosen
//! once per net at run time: [`reference`](mod@reference) (the definition), the
//! [`portable`] kernels, [`x86_64`] (AVX2, AVX-512; CPUID) and `aarch64`
//! (NEON). Every backend gives the reference's bits.

#[cfg(all(target_arch = "aarch64", target_feature = "neon"))]
pub mod aarch64;
mod backend;
pub mod portable;
pub mod reference;
// Every x86-64 OS target has SSE2; the soft-float `x86_64-unknown-none`,
// whose code may not touch vector registers, has not.
#[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
pub mod x86_64;

pub use backend::Backend;

use half::f16;

/// Activation applied in f32 to the accumulator before rounding to f16.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// Identity.
    None,
    /// `max(x, 0)`.
    Relu,
    /// `x > 0 ? x : alpha · (e^x − 1)`.
    Elu(f32),
    /// `1 / (1 + e^−x)`.
    Sigmoid,
    /// `softplus(x) · scale + offset`, softplus(x) = ln(1 + e^x): the depth head.
    Softplus {
        /// Multiplies softplus(x).
        scale: f32,
        /// Added last.
        offset: f32,
    },
}

impl Activation {
    /// Applies the activation to one f32 value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Activation::None => x,
            Activation::Relu => {
                if x > 0.0 {
                    x
                } else {
                    0.0
                }
            }
            Activation::Elu(alpha) => {
                if x > 0.0 {
                    x
                } else {
                    alpha * libm::expm1f(x)
                }
            }
            Activation::Sigmoid => sigmoid(x),
            Activation::Softplus { scale, offset } => softplus(x) * scale + offset,
        }
    }
}

/// `1 / (1 + e^−x)` in f32.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + libm::expf(-x))
}

/// `ln(1 + e^x)` in f32; for x > 20 the result is x to f32 precision, which
/// also keeps e^x from overflowing.
#[inline]
pub fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        libm::log1pf(libm::expf(x))
    }
}

/// Rounds an f32 to the nearest-even f16.
#[inline]
pub fn round(x: f32) -> f16 {
    f16::from_f32(x)
}

/// A 2-D convolution over up to two channel-concatenated inputs.
///
/// Input `k` is `cin[k] × in_h × in_w`; the conv sees their channel
/// concatenation (input 0 first) without a copy. Weights `cout × (cin[0] +
/// cin[1]) × kh × kw` (OIHW), bias `cout`, output `cout × out_h × out_w`.
/// Input pixel of output (oy, ox), tap (ky, kx): `(oy·sh + ky − pad_top,
/// ox·sw + kx − pad_left)`; taps outside the input are skipped (zero padding).
/// An optional residual (`cout × out_h × out_w`) is added after the taps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conv2d {
    /// Channels of the two inputs (the second may be 0).
    pub cin: [u16; 2],
    /// Output channels.
    pub cout: u16,
    /// Input height.
    pub in_h: u16,
    /// Input width.
    pub in_w: u16,
    /// Output height.
    pub out_h: u16,
    /// Output width.
    pub out_w: u16,
    /// Kernel height.
    pub kh: u8,
    /// Kernel width.
    pub kw: u8,
    /// Vertical stride.
    pub sh: u8,
    /// Horizontal stride.
    pub sw: u8,
    /// Zero rows above the input.
    pub pad_top: u8,
    /// Zero columns left of the input.
    pub pad_left: u8,
    /// Activation after bias, taps and residual.
    pub act: Activation,
}

impl Conv2d {
    /// A square `k×k` conv with stride `s` and "same" padding `k/2`, output
    /// `ceil(in/s)`: the form every layer of the two nets uses.
    pub fn same(cin: [u16; 2], cout: u16, in_h: u16, in_w: u16, k: u8, s: u8, act: Activation) -> Conv2d {
        let out = |n: u16| (n + s as u16 - 1) / s as u16;
        Conv2d {
            cin,
            cout,
            in_h,
            in_w,
            out_h: out(in_h),
            out_w: out(in_w),
            kh: k,
            kw: k,
            sh: s,
            sw: s,
            pad_top: k / 2,
            pad_left: k / 2,
            act,
        }
    }

    /// Total input channels.
    pub fn cin_total(&self) -> usize {
        self.cin[0] as usize + self.cin[1] as usize
    }

    /// Weight elements.
    pub fn weight_len(&self) -> usize {
        self.cout as usize * self.cin_total() * self.kh as usize * self.kw as usize
    }

    /// Output elements.
    pub fn out_len(&self) -> usize {
        self.cout as usize * self.out_h as usize * self.out_w as usize
    }

    /// Elements of input `k`.
    pub fn in_len(&self, k: usize) -> usize {
        self.cin[k] as usize * self.in_h as usize * self.in_w as usize
    }

    /// Multiply-accumulates per run, counting padded taps (the usual FLOP convention / 2).
    pub fn macs(&self) -> u64 {
        self.out_len() as u64 * (self.cin_total() * self.kh as usize * self.kw as usize) as u64
    }
}

/// Pooling reduction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoolKind {
    /// Maximum over the window (padded taps ignored).
    Max,
    /// Mean over the window.
    Avg {
        /// Divide by the window size including padded taps (ONNX `count_include_pad`).
        count_include_pad: bool,
    },
}

/// A 2-D pooling window with ONNX semantics (explicit pads, strides,
/// dilations; output size chosen by the caller, e.g. with [`pool_out_size`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pool2d {
    /// Max or average.
    pub kind: PoolKind,
    /// Channels.
    pub c: u16,
    /// Input height.
    pub in_h: u16,
    /// Input width.
    pub in_w: u16,
    /// Output height.
    pub out_h: u16,
    /// Output width.
    pub out_w: u16,
    /// Window height.
    pub kh: u8,
    /// Window width.
    pub kw: u8,
    /// Vertical stride.
    pub sh: u8,
    /// Horizontal stride.
    pub sw: u8,
    /// Vertical dilation.
    pub dh: u8,
    /// Horizontal dilation.
    pub dw: u8,
    /// Padding: top, left, bottom, right.
    pub pads: [u8; 4],
}

impl Pool2d {
    /// 3×3 max pooling, stride 2, padding 1 on every side (ResNet's stem
    /// pool) of `c × in_h × in_w`: output `ceil(in/2)`.
    pub fn max_3x3_s2(c: u16, in_h: u16, in_w: u16) -> Pool2d {
        Pool2d {
            kind: PoolKind::Max,
            c,
            in_h,
            in_w,
            out_h: pool_out_size(in_h, 3, 2, 1, 1, 1, false),
            out_w: pool_out_size(in_w, 3, 2, 1, 1, 1, false),
            kh: 3,
            kw: 3,
            sh: 2,
            sw: 2,
            dh: 1,
            dw: 1,
            pads: [1, 1, 1, 1],
        }
    }
}

/// Output length of a pooling axis (ONNX rule; in ceil mode a last window that
/// would start inside the end padding is dropped, as ONNX Runtime and PyTorch do).
pub fn pool_out_size(n: u16, k: u8, s: u8, d: u8, pad_begin: u8, pad_end: u8, ceil: bool) -> u16 {
    let eff = (k as i32 - 1) * d as i32 + 1;
    let span = n as i32 + pad_begin as i32 + pad_end as i32 - eff;
    if span < 0 || s == 0 {
        return 0;
    }
    let s = s as i32;
    let mut out = if ceil { (span + s - 1) / s + 1 } else { span / s + 1 };
    if ceil && (out - 1) * s >= n as i32 + pad_begin as i32 {
        out -= 1;
    }
    out as u16
}

/// Resize interpolation for integer upsampling factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResizeMode {
    /// Output (y, x) reads input (floor(y/fy), floor(x/fx)).
    Nearest,
    /// Bilinear, source coordinate `(o + 0.5)/f − 0.5` clamped to the image.
    BilinearHalfPixel,
    /// Bilinear, source coordinate `o · (in − 1)/(out − 1)`.
    BilinearAlignCorners,
}

/// Upsampling of a `c × in_h × in_w` tensor by integer factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Upsample {
    /// Interpolation.
    pub mode: ResizeMode,
    /// Channels.
    pub c: u16,
    /// Input height.
    pub in_h: u16,
    /// Input width.
    pub in_w: u16,
    /// Vertical factor.
    pub fy: u8,
    /// Horizontal factor.
    pub fx: u8,
}

impl Upsample {
    /// Output height.
    pub fn out_h(&self) -> u16 {
        self.in_h * self.fy as u16
    }
    /// Output width.
    pub fn out_w(&self) -> u16 {
        self.in_w * self.fx as u16
    }
}

pub use reference::{
    channel_attention, channel_mean_max, conv2d, global_avg_max_pool, linear, pool2d, scale_channels, scale_pixels, sigmoid_f16_into,
    upsample,
};
