//! AVX2 + FMA + F16C convolution, bit-identical to [`super::reference::conv2d`].
//!
//! Register blocking: 4 output channels × 16 output columns (8 `__m256`
//! accumulators) per block; weights of the 4 channels converted to f32 once
//! per channel block into a stack buffer; input rows converted from f16 with
//! `vcvtph2ps` as they are loaded. Each output element still accumulates
//! `bias`, then `ci`, `ky`, `kx` ascending with one fused multiply-add per tap
//! (`vfmadd` rounds once, like `libm::fmaf`), then the residual add, the
//! activation and the f16 rounding in scalar code shared with the reference.
//! Border columns, where some taps fall in the padding, and leftover columns
//! are computed by the reference's per-element routine, so skipping padded
//! taps stays exactly as in the reference.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, _mm256_broadcast_ss, _mm256_castpd_ps, _mm256_castps_pd, _mm256_cvtph_ps, _mm256_fmadd_ps, _mm256_permute4x64_pd,
    _mm256_set1_ps, _mm256_shuffle_ps, _mm256_storeu_ps, _mm_cvtss_f32, _mm_fmadd_ss, _mm_loadu_si128, _mm_set_ss,
};
use core::ops::Range;

use half::f16;

use super::reference::{check_conv, conv_point_with};
use super::Conv2d;
use crate::error::Result;

/// Output channels per register block.
const CO_BLOCK: usize = 4;
/// Output columns per register block (two vectors of 8).
const PX_BLOCK: usize = 16;
/// Largest `cin · kh · kw` the stack weight buffer holds; larger layers use the reference.
const MAX_TAPS: usize = 4608;

/// 2-D convolution, same contract and bits as the reference.
pub fn conv2d(p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], residual: Option<&[f16]>, y: &mut [f16]) -> Result<()> {
    check_conv(p, x0, x1, w, b, residual, y)?;
    conv2d_channels(p, x0, x1, w, b, residual, 0..p.cout as usize, y);
    Ok(())
}

/// Output channels `cos` of the convolution into `y_part` (those channels'
/// planes, contiguous). Lengths must have passed [`check_conv`]; `y_part`
/// must hold `cos.len() · out_h · out_w` values. Disjoint channel ranges can
/// run on different cores with identical results.
#[allow(clippy::too_many_arguments)]
pub(crate) fn conv2d_channels(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    cos: Range<usize>,
    y_part: &mut [f16],
) {
    let taps = p.cin_total() * p.kh as usize * p.kw as usize;
    let out_plane = p.out_h as usize * p.out_w as usize;
    let vector_ok = p.sh == p.sw && (p.sw == 1 || p.sw == 2) && taps <= MAX_TAPS;
    let (lo, hi) = if vector_ok { vector_columns(p) } else { (0, 0) };
    let mut co = cos.start;
    while co < cos.end {
        let n = if vector_ok && cos.end - co >= CO_BLOCK { CO_BLOCK } else { 1 };
        let base = (co - cos.start) * out_plane;
        let out = &mut y_part[base..base + n * out_plane];
        if vector_ok && n == CO_BLOCK {
            // SAFETY: this module is compiled only where avx2, fma and f16c are
            // enabled for the whole build (`cfg(target_feature)` in `kernels`).
            unsafe { channel_block::<CO_BLOCK>(p, x0, x1, w, b, residual, co, out, lo, hi) };
        } else if vector_ok {
            // SAFETY: as above.
            unsafe { channel_block::<1>(p, x0, x1, w, b, residual, co, out, lo, hi) };
        } else {
            for oy in 0..p.out_h as usize {
                for ox in 0..p.out_w as usize {
                    out[oy * p.out_w as usize + ox] = conv_point_with(fma_hw, p, x0, x1, w, b, residual, co, oy, ox);
                }
            }
        }
        co += n;
    }
}

/// `a · b + c` rounded once: the hardware FMA, the same IEEE operation as `libm::fmaf`.
#[inline]
fn fma_hw(a: f32, b: f32, c: f32) -> f32 {
    // SAFETY: this module is compiled only where fma is enabled for the whole build.
    unsafe { _mm_cvtss_f32(_mm_fmadd_ss(_mm_set_ss(a), _mm_set_ss(b), _mm_set_ss(c))) }
}

/// Columns `[lo, hi)` where a 16-column block may start and read only inside
/// the input row: every tap of every column (and, at stride 2, the odd
/// neighbour loaded with it) lies in `[0, in_w)`.
fn vector_columns(p: &Conv2d) -> (usize, usize) {
    let (s, pl, kw, in_w) = (p.sw as isize, p.pad_left as isize, p.kw as isize, p.in_w as isize);
    let lo = (pl + s - 1) / s;
    // last column c of a block: c·s + (kw − 1) − pl + (s − 1) ≤ in_w − 1
    let last = (in_w - kw + pl - s + 1).div_euclid(s).min(p.out_w as isize - 1);
    let hi = last - PX_BLOCK as isize + 2; // block start ≤ last − 15
    if hi <= lo {
        (0, 0)
    } else {
        (lo as usize, hi as usize)
    }
}

#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma,f16c")]
fn channel_block<const CO: usize>(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    co0: usize,
    out: &mut [f16],
    lo: usize,
    hi: usize,
) {
    let (kh, kw) = (p.kh as usize, p.kw as usize);
    let taps = p.cin_total() * kh * kw;
    let s = p.sw as usize;
    let (in_w, plane) = (p.in_w as usize, p.in_h as usize * p.in_w as usize);
    let (out_w, out_h) = (p.out_w as usize, p.out_h as usize);
    let mut wbuf = [0f32; MAX_TAPS * CO_BLOCK];
    for t in 0..taps {
        for j in 0..CO {
            wbuf[t * CO + j] = w[(co0 + j) * taps + t].to_f32();
        }
    }
    for oy in 0..out_h {
        let mut ox = 0;
        while ox < out_w {
            if ox >= lo && ox < hi {
                let acc = block::<CO>(p, x0, x1, &wbuf, b, co0, oy, ox, in_w, plane, s);
                for (j, lanes) in acc.iter().enumerate() {
                    let co = co0 + j;
                    for (e, &a) in lanes.iter().enumerate() {
                        let i = (co * out_h + oy) * out_w + ox + e;
                        let mut v = a;
                        if let Some(r) = residual {
                            v += r[i].to_f32();
                        }
                        out[(j * out_h + oy) * out_w + ox + e] = f16::from_f32(p.act.apply(v));
                    }
                }
                ox += PX_BLOCK;
            } else {
                for j in 0..CO {
                    out[(j * out_h + oy) * out_w + ox] = conv_point_with(fma_hw, p, x0, x1, w, b, residual, co0 + j, oy, ox);
                }
                ox += 1;
            }
        }
    }
}

/// Accumulators of one block: `CO` channels × 16 columns starting at `ox0`.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn block<const CO: usize>(
    p: &Conv2d,
    x0: &[f16],
    x1: &[f16],
    wbuf: &[f32],
    b: &[f16],
    co0: usize,
    oy: usize,
    ox0: usize,
    in_w: usize,
    plane: usize,
    s: usize,
) -> [[f32; PX_BLOCK]; CO] {
    let (kh, kw) = (p.kh as usize, p.kw as usize);
    let mut acc: [[__m256; 2]; CO] = [[_mm256_set1_ps(0.0); 2]; CO];
    for (j, a) in acc.iter_mut().enumerate() {
        let bias = _mm256_set1_ps(b[co0 + j].to_f32());
        *a = [bias, bias];
    }
    let cin0 = p.cin[0] as usize;
    for ci in 0..p.cin_total() {
        let xc = if ci < cin0 { &x0[ci * plane..(ci + 1) * plane] } else { &x1[(ci - cin0) * plane..(ci - cin0 + 1) * plane] };
        for ky in 0..kh {
            let iy = (oy * p.sh as usize + ky) as isize - p.pad_top as isize;
            if iy < 0 || iy >= p.in_h as isize {
                continue;
            }
            let row = &xc[iy as usize * in_w..(iy as usize + 1) * in_w];
            for kx in 0..kw {
                let start = ox0 * s + kx - p.pad_left as usize;
                let seg = &row[start..start + PX_BLOCK * s];
                let (xa, xb) = load_columns(seg, s);
                let t = ((ci * kh + ky) * kw + kx) * CO;
                for (j, a) in acc.iter_mut().enumerate() {
                    // SAFETY: `t + j < taps · CO ≤ wbuf.len()`, a valid f32 to broadcast.
                    let wv = unsafe { _mm256_broadcast_ss(&*wbuf.as_ptr().add(t + j)) };
                    a[0] = _mm256_fmadd_ps(wv, xa, a[0]);
                    a[1] = _mm256_fmadd_ps(wv, xb, a[1]);
                }
            }
        }
    }
    let mut out = [[0f32; PX_BLOCK]; CO];
    for (o, a) in out.iter_mut().zip(&acc) {
        let (lo, hi) = o.split_at_mut(8);
        // SAFETY: each half is 8 f32s, the width of one unaligned store.
        unsafe {
            _mm256_storeu_ps(lo.as_mut_ptr(), a[0]);
            _mm256_storeu_ps(hi.as_mut_ptr(), a[1]);
        }
    }
    out
}

/// Eight f16 values from `seg[k..k + 8]` as f32.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn load8(seg: &[f16], k: usize) -> __m256 {
    let part = &seg[k..k + 8];
    // SAFETY: `part` holds 8 f16 = 16 bytes, one unaligned 128-bit load.
    _mm256_cvtph_ps(unsafe { _mm_loadu_si128(part.as_ptr() as *const __m128i) })
}

/// The even lanes of `a` then `b` (stride-2 columns).
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn evens(a: __m256, b: __m256) -> __m256 {
    let e = _mm256_shuffle_ps::<0b10_00_10_00>(a, b);
    _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(e)))
}

/// 16 columns of one input row as f32: `seg[0], seg[s], …, seg[15·s]`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn load_columns(seg: &[f16], s: usize) -> (__m256, __m256) {
    if s == 1 {
        (load8(seg, 0), load8(seg, 8))
    } else {
        (evens(load8(seg, 0), load8(seg, 8)), evens(load8(seg, 16), load8(seg, 24)))
    }
}
