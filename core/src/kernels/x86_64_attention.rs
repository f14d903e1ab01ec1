//! AVX2 + F16C versions of the DE module's per-pixel kernels, bit-identical
//! to [`super::reference`]: eight pixels per vector, each lane doing the
//! reference's operations for its pixel in the reference's order (channel sums
//! in channel order, one division; products rounded once to f16 with
//! `vcvtps2ph`, nearest-even like `f16::from_f32`). Tails use the reference.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, _mm256_add_ps, _mm256_cvtps_ph, _mm256_div_ps, _mm256_max_ps, _mm256_mul_ps, _mm256_set1_ps, _mm_storeu_si128,
    _MM_FROUND_TO_NEAREST_INT,
};

use half::f16;

use super::reference;
use super::x86_64::load8;
use crate::error::Result;

/// `d[k..k + 8] = f16(v)`, nearest-even.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn store8(d: &mut [f16], k: usize, v: __m256) {
    let part = &mut d[k..k + 8];
    // SAFETY: `part` holds 8 f16 = 16 bytes, one unaligned 128-bit store.
    unsafe { _mm_storeu_si128(part.as_mut_ptr() as *mut __m128i, _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(v)) }
}

/// [`reference::channel_mean_max`], same contract and bits. The maximum is
/// `v > m ? v : m`, which `vmaxps(v, m)` computes (NaN `v` keeps `m`).
pub fn channel_mean_max(c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()> {
    if c == 0 || x.len() != c * hw || mean.len() != hw || max.len() != hw {
        return reference::channel_mean_max(c, hw, x, mean, max);
    }
    let vec_px = hw / 8 * 8;
    // SAFETY: this module is compiled only where avx2, fma and f16c are
    // enabled for the whole build (`cfg(target_feature)` in `kernels`).
    unsafe { mean_max_vec(c, hw, vec_px, x, mean, max) };
    for i in vec_px..hw {
        (mean[i], max[i]) = reference::mean_max_at(c, hw, x, i);
    }
    Ok(())
}

#[target_feature(enable = "avx2,fma,f16c")]
fn mean_max_vec(c: usize, hw: usize, vec_px: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) {
    let div = _mm256_set1_ps(c as f32);
    for i in (0..vec_px).step_by(8) {
        let (mut s, mut m) = (_mm256_set1_ps(0.0), _mm256_set1_ps(f32::NEG_INFINITY));
        for ch in 0..c {
            let v = load8(x, ch * hw + i);
            s = _mm256_add_ps(s, v);
            m = _mm256_max_ps(v, m);
        }
        store8(mean, i, _mm256_div_ps(s, div));
        store8(max, i, m);
    }
}

/// [`reference::scale_channels`], same contract and bits.
pub fn scale_channels(hw: usize, s: &[f16], x: &mut [f16]) -> Result<()> {
    if hw == 0 || x.len() != s.len() * hw {
        return reference::scale_channels(hw, s, x);
    }
    for (xc, &sv) in x.chunks_exact_mut(hw).zip(s) {
        // SAFETY: as in `channel_mean_max`.
        unsafe { scale_row(xc, Scale::One(sv.to_f32())) };
    }
    Ok(())
}

/// [`reference::scale_pixels`], same contract and bits.
pub fn scale_pixels(s: &[f16], x: &mut [f16]) -> Result<()> {
    if s.is_empty() || x.len() % s.len() != 0 {
        return reference::scale_pixels(s, x);
    }
    for xc in x.chunks_exact_mut(s.len()) {
        // SAFETY: as in `channel_mean_max`.
        unsafe { scale_row(xc, Scale::Each(s)) };
    }
    Ok(())
}

/// The factor of [`scale_row`]: one for the row, or one per element.
#[derive(Clone, Copy)]
enum Scale<'a> {
    One(f32),
    Each(&'a [f16]),
}

/// `x[i] = f16(x[i] · s_i)`.
#[target_feature(enable = "avx2,fma,f16c")]
fn scale_row(x: &mut [f16], s: Scale<'_>) {
    let n = x.len();
    let mut i = 0;
    while i + 8 <= n {
        let f = match s {
            Scale::One(v) => _mm256_set1_ps(v),
            Scale::Each(v) => load8(v, i),
        };
        let v = _mm256_mul_ps(load8(x, i), f);
        store8(x, i, v);
        i += 8;
    }
    for k in i..n {
        let f = match s {
            Scale::One(v) => v,
            Scale::Each(v) => v[k].to_f32(),
        };
        x[k] = f16::from_f32(x[k].to_f32() * f);
    }
}
