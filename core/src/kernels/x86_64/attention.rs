//! AVX2 + F16C versions of the DE module's per-pixel kernels, bit-identical
//! to [`super::reference`]: eight pixels per vector, each lane doing the
//! reference's operations for its pixel in the reference's order (channel sums
//! in channel order, one division; products rounded once to f16 with
//! `vcvtps2ph`, nearest-even like `f16::from_f32`). Tails use the reference.
//! Each kernel is compiled for AVX2 + FMA + F16C and called only through the
//! backends of [`super`], which CPUID chose.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, _mm256_add_ps, _mm256_cvtps_ph, _mm256_div_ps, _mm256_max_ps, _mm256_mul_ps, _mm256_permute2f128_ps, _mm256_set1_ps,
    _mm256_shuffle_ps, _mm256_storeu_ps, _mm256_unpackhi_ps, _mm256_unpacklo_ps, _mm_storeu_si128, _MM_FROUND_TO_NEAREST_INT,
};

use half::f16;

use super::super::reference;
use super::conv::load8;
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
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn channel_mean_max(c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()> {
    if c == 0 || x.len() != c * hw || mean.len() != hw || max.len() != hw {
        return reference::channel_mean_max(c, hw, x, mean, max);
    }
    let vec_px = hw / 8 * 8;
    mean_max_vec(c, hw, vec_px, x, mean, max);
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

/// [`reference::global_avg_max_pool`], same contract and bits. Eight
/// channels at a time, one per lane: an 8×8 transpose turns eight pixels of
/// eight channels into eight vectors, added (and maxed) into the lanes in
/// pixel order, so every channel's sum runs in the reference's order; the
/// reference's one dependent add per pixel becomes one per eight channels.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn global_avg_max_pool(c: usize, hw: usize, x: &[f16], avg: &mut [f16], max: &mut [f16]) -> Result<()> {
    if hw == 0 || x.len() != c * hw || avg.len() != c || max.len() != c {
        return reference::global_avg_max_pool(c, hw, x, avg, max);
    }
    let groups = c / 8;
    for g in 0..groups {
        let planes = &x[8 * g * hw..8 * (g + 1) * hw];
        let (sums, maxes) = pool8(hw, planes);
        for k in 0..8 {
            let (mut s, mut m) = (sums[k], maxes[k]);
            for &v in &planes[k * hw + hw / 8 * 8..(k + 1) * hw] {
                let v = v.to_f32();
                s += v;
                m = if v > m { v } else { m };
            }
            avg[8 * g + k] = f16::from_f32(s / hw as f32);
            max[8 * g + k] = f16::from_f32(m);
        }
    }
    let done = 8 * groups;
    reference::global_avg_max_pool(c - done, hw, &x[done * hw..], &mut avg[done..], &mut max[done..])
}

/// Sums and maxima of pixels `0 .. hw/8·8` of the eight planes in `planes`.
#[target_feature(enable = "avx2,fma,f16c")]
fn pool8(hw: usize, planes: &[f16]) -> ([f32; 8], [f32; 8]) {
    let (mut s, mut m) = (_mm256_set1_ps(0.0), _mm256_set1_ps(f32::NEG_INFINITY));
    for i in (0..hw / 8 * 8).step_by(8) {
        let rows: [__m256; 8] = core::array::from_fn(|k| load8(planes, k * hw + i));
        for v in transpose8(rows) {
            s = _mm256_add_ps(s, v);
            m = _mm256_max_ps(v, m);
        }
    }
    let (mut sums, mut maxes) = ([0f32; 8], [0f32; 8]);
    // SAFETY: both arrays hold 8 f32.
    unsafe {
        _mm256_storeu_ps(sums.as_mut_ptr(), s);
        _mm256_storeu_ps(maxes.as_mut_ptr(), m);
    }
    (sums, maxes)
}

/// `out[j][k] = rows[k][j]`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let a = [
        _mm256_unpacklo_ps(r[0], r[1]),
        _mm256_unpackhi_ps(r[0], r[1]),
        _mm256_unpacklo_ps(r[2], r[3]),
        _mm256_unpackhi_ps(r[2], r[3]),
        _mm256_unpacklo_ps(r[4], r[5]),
        _mm256_unpackhi_ps(r[4], r[5]),
        _mm256_unpacklo_ps(r[6], r[7]),
        _mm256_unpackhi_ps(r[6], r[7]),
    ];
    let b = [
        _mm256_shuffle_ps::<0b01_00_01_00>(a[0], a[2]),
        _mm256_shuffle_ps::<0b11_10_11_10>(a[0], a[2]),
        _mm256_shuffle_ps::<0b01_00_01_00>(a[1], a[3]),
        _mm256_shuffle_ps::<0b11_10_11_10>(a[1], a[3]),
        _mm256_shuffle_ps::<0b01_00_01_00>(a[4], a[6]),
        _mm256_shuffle_ps::<0b11_10_11_10>(a[4], a[6]),
        _mm256_shuffle_ps::<0b01_00_01_00>(a[5], a[7]),
        _mm256_shuffle_ps::<0b11_10_11_10>(a[5], a[7]),
    ];
    [
        _mm256_permute2f128_ps::<0x20>(b[0], b[4]),
        _mm256_permute2f128_ps::<0x20>(b[1], b[5]),
        _mm256_permute2f128_ps::<0x20>(b[2], b[6]),
        _mm256_permute2f128_ps::<0x20>(b[3], b[7]),
        _mm256_permute2f128_ps::<0x31>(b[0], b[4]),
        _mm256_permute2f128_ps::<0x31>(b[1], b[5]),
        _mm256_permute2f128_ps::<0x31>(b[2], b[6]),
        _mm256_permute2f128_ps::<0x31>(b[3], b[7]),
    ]
}

/// [`reference::scale_channels`], same contract and bits.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn scale_channels(hw: usize, s: &[f16], x: &mut [f16]) -> Result<()> {
    if hw == 0 || x.len() != s.len() * hw {
        return reference::scale_channels(hw, s, x);
    }
    for (xc, &sv) in x.chunks_exact_mut(hw).zip(s) {
        scale_row(xc, Scale::One(sv.to_f32()));
    }
    Ok(())
}

/// [`reference::scale_pixels`], same contract and bits.
#[target_feature(enable = "avx2,fma,f16c")]
pub(super) fn scale_pixels(s: &[f16], x: &mut [f16]) -> Result<()> {
    if s.is_empty() || x.len() % s.len() != 0 {
        return reference::scale_pixels(s, x);
    }
    for xc in x.chunks_exact_mut(s.len()) {
        scale_row(xc, Scale::Each(s));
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
