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
//! FPU's `VFMA.F32`, and `libm::fmaf` emulates an f64 sum in software; here
//! a tap is one `VMUL.F32` and one `VADD.F32`, and every input and weight
//! is converted from f16 once per output row instead of once per tap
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

/// f32 staged input rows (16 KiB on the stack).
const STAGE_CAP: usize = 4096;
/// f32 partial sums of one output row of a chunk of output channels (8 KiB).
const ACC_CAP: usize = 2048;
/// Widest kernel the column table holds.
const MAX_KW: usize = 16;

/// [`reference::conv2d_channels`]'s contract and bits.
///
/// For each output row, the input rows its taps read are converted to f32
/// once (as many input channels at a time as [`STAGE_CAP`] holds) and
/// shared by a chunk of output channels, whose partial sums for the whole
/// row stay in [`ACC_CAP`]; each tap's weight is converted once per output
/// row and added to the row's partial sums over the columns where the tap
/// lies inside the input. Per output element that is the reference's
/// order: bias, then `ci`, `ky`, `kx` ascending, padded taps skipped. A
/// layer whose rows exceed the buffers (or kernel wider than [`MAX_KW`])
/// runs the reference's loop. 27 KiB of stack.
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
    let (kh, kw, in_w, out_w) = (p.kh as usize, p.kw as usize, p.in_w as usize, p.out_w as usize);
    if kh == 0 || kw == 0 || kw > MAX_KW || out_w == 0 || kh * in_w > STAGE_CAP || out_w > ACC_CAP {
        return reference::conv2d_channels_with(mul_add_exact_product, p, x0, x1, w, b, r, cos, y);
    }
    let mut stage = [0f32; STAGE_CAP];
    let mut acc = [0f32; ACC_CAP];
    let chunk = (ACC_CAP / out_w).min(cos.len()).max(1);
    let mut co0 = cos.start;
    while co0 < cos.end {
        let n = chunk.min(cos.end - co0);
        let out_plane = p.out_h as usize * out_w;
        let at = (co0 - cos.start) * out_plane;
        for oy in 0..p.out_h as usize {
            channel_chunk_row(p, x0, x1, w, b, r, co0..co0 + n, oy, &mut stage, &mut acc, &mut y[at..at + n * out_plane]);
        }
        co0 += n;
    }
}

/// Output row `oy` of output channels `cos` into `out` (those channels'
/// planes).
#[allow(clippy::too_many_arguments)]
fn channel_chunk_row(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    cos: Range<usize>,
    oy: usize,
    stage: &mut [f32; STAGE_CAP],
    acc: &mut [f32; ACC_CAP],
    out: &mut [f16],
) {
    let (kh, kw, in_h, in_w) = (p.kh as usize, p.kw as usize, p.in_h as usize, p.in_w as usize);
    let (out_h, out_w, sw) = (p.out_h as usize, p.out_w as usize, p.sw as usize);
    let (cin, cin0, plane) = (p.cin_total(), p.cin[0] as usize, in_h * in_w);
    let n = cos.len();
    for (k, row) in acc[..n * out_w].chunks_exact_mut(out_w).enumerate() {
        row.fill(b[cos.start + k].to_f32());
    }
    // Kernel rows inside the input (the reference skips the others).
    let top = (oy * p.sh as usize) as isize - p.pad_top as isize;
    let ky0 = (-top).clamp(0, kh as isize) as usize;
    let ky1 = (in_h as isize - top).clamp(ky0 as isize, kh as isize) as usize;
    // For each tap column: its first output column and how many lie inside the input.
    let mut cols = [(0usize, 0usize, 0usize); MAX_KW];
    for (kx, c) in cols.iter_mut().enumerate().take(kw) {
        *c = tap_columns(kx as isize - p.pad_left as isize, sw, in_w, out_w);
    }
    let group = (STAGE_CAP / (kh * in_w)).min(cin);
    let mut ci0 = 0;
    while ci0 < cin {
        let gn = group.min(cin - ci0);
        for c in 0..gn {
            let ci = ci0 + c;
            let xc = if ci < cin0 { &x0[ci * plane..(ci + 1) * plane] } else { &x1[(ci - cin0) * plane..(ci - cin0 + 1) * plane] };
            for ky in ky0..ky1 {
                let iy = (top + ky as isize) as usize;
                let dst = &mut stage[(c * kh + ky) * in_w..(c * kh + ky + 1) * in_w];
                for (d, v) in dst.iter_mut().zip(&xc[iy * in_w..(iy + 1) * in_w]) {
                    *d = v.to_f32();
                }
            }
        }
        for (k, a) in acc[..n * out_w].chunks_exact_mut(out_w).enumerate() {
            let wo = &w[(cos.start + k) * cin * kh * kw..(cos.start + k + 1) * cin * kh * kw];
            for c in 0..gn {
                for ky in ky0..ky1 {
                    let row = &stage[(c * kh + ky) * in_w..(c * kh + ky + 1) * in_w];
                    let taps = &wo[((ci0 + c) * kh + ky) * kw..((ci0 + c) * kh + ky + 1) * kw];
                    for (&(ox0, count, ix0), wv) in cols[..kw].iter().zip(taps) {
                        let (wv, a) = (wv.to_f32(), &mut a[ox0..ox0 + count]);
                        // Stride 1 as plain slices, which the compiler unrolls.
                        if sw == 1 {
                            for (av, &xv) in a.iter_mut().zip(&row[ix0..ix0 + count]) {
                                *av = mul_add_exact_product(wv, xv, *av);
                            }
                        } else {
                            for (av, &xv) in a.iter_mut().zip(row[ix0..].iter().step_by(sw)) {
                                *av = mul_add_exact_product(wv, xv, *av);
                            }
                        }
                    }
                }
            }
        }
        ci0 += gn;
    }
    for (k, a) in acc[..n * out_w].chunks_exact(out_w).enumerate() {
        let co = cos.start + k;
        let row = &mut out[(k * out_h + oy) * out_w..(k * out_h + oy + 1) * out_w];
        for (ox, (o, &v)) in row.iter_mut().zip(a).enumerate() {
            let v = match residual {
                Some(r) => v + r[(co * out_h + oy) * out_w + ox].to_f32(),
                None => v,
            };
            *o = f16::from_f32(p.act.apply(v));
        }
    }
}

/// The output columns whose tap at input offset `off` (`kx − pad_left`)
/// lies inside the input (`0 ≤ ox·sw + off < in_w`): the first, how many,
/// and the input column of the first.
fn tap_columns(off: isize, sw: usize, in_w: usize, out_w: usize) -> (usize, usize, usize) {
    let sw = sw as isize;
    let first = if off < 0 { (-off + sw - 1) / sw } else { 0 };
    let last = (in_w as isize - 1 - off).div_euclid(sw);
    let end = (last + 1).min(out_w as isize).max(0);
    let first = first.min(end);
    // The input column is clamped for an empty range (never read).
    (first as usize, (end - first) as usize, (first * sw + off).clamp(0, in_w as isize) as usize)
}
