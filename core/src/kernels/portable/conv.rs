//! The reference convolution with each tap's `fmaf(w, x, acc)` computed as
//! `acc + w * x`, an f32 multiply and an f32 add: the same bits, faster
//! wherever `libm::fmaf` is not one instruction.
//!
//! Why the bits agree: `w` and `x` are f16 values (11-bit significands,
//! magnitudes from 2⁻²⁴ to 65504), so `w · x` has at most 22 significant
//! bits and a magnitude from 2⁻⁴⁸ to 2³² — inside f32's normal range. The
//! f32 multiply is therefore exact (zeros keep their signs, `∞ · 0` is NaN
//! either way), and `acc + w·x` rounds once, as the fused operation does.
//!
//! Where it matters: on a Cortex-M4F or M7, stable Rust cannot reach the
//! FPU's `VFMA.F32`, and `libm::fmaf` emulates an f64 sum in software; this
//! kernel is one `VMUL.F32` and one `VADD.F32` per tap
//! (`bench/arm_instructions.sh` counts both).

use core::ops::Range;

use half::f16;

use super::super::reference;
use super::super::Conv2d;

/// `acc + w·x`, exactly `fmaf(w, x, acc)` for f16-valued `w` and `x`.
#[inline(always)]
fn mul_add_exact_product(w: f32, x: f32, acc: f32) -> f32 {
    acc + w * x
}

/// [`reference::conv2d_channels`]'s contract and bits.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv2d_channels(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    r: Option<&[f16]>,
    cos: Range<usize>,
    y: &mut [f16],
) {
    reference::conv2d_channels_with(mul_add_exact_product, p, x0, x1, w, b, r, cos, y)
}
