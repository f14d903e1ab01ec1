//! aarch64 NEON versions of the DE module's per-pixel kernels, bit-identical
//! to [`super::super::reference`]: four values per vector, each lane doing
//! the reference's operations for its pixel or channel in the reference's
//! order (sums in channel or pixel order, one division; products rounded
//! once to f16). f16 is widened with `FCVTL` (exact) and narrowed with
//! `FCVTN`, which rounds to nearest-even and quiets a NaN keeping its top
//! payload bits, as `f16::from_f32` does. Maxima are `v > m ? v : m` as a
//! compare and a bit select (`FMAX` would return NaN where the reference
//! keeps `m`). Tails use the reference.
//!
//! Every function here is compiled with NEON, which the module's `cfg`
//! requires of the whole build.

#![allow(unsafe_code)]

use core::arch::aarch64::{
    float32x4_t, float64x2_t, uint16x4_t, vaddq_f32, vbslq_f32, vcgtq_f32, vdivq_f32, vdupq_n_f32, vld1_u16, vmulq_f32,
    vreinterpretq_f32_f64, vreinterpretq_f64_f32, vst1_u16, vst1q_f32, vtrn1q_f32, vtrn1q_f64, vtrn2q_f32, vtrn2q_f64,
};
use core::arch::asm;

use half::f16;

use super::super::reference;
use crate::error::Result;

/// Values in a vector.
const LANES: usize = 4;

/// `x[k..k + 4]` widened to f32 (`FCVTL`, exact).
#[inline(always)]
fn load4(x: &[f16], k: usize) -> float32x4_t {
    let part = &x[k..k + LANES];
    let r: float32x4_t;
    // SAFETY: `part` holds 4 f16 = 8 bytes for the load; FCVTL reads and
    // writes registers only. NEON, which includes the half-precision
    // conversions, is enabled for the whole build.
    unsafe {
        let h: uint16x4_t = vld1_u16(part.as_ptr().cast());
        asm!("fcvtl {r:v}.4s, {h:v}.4h", h = in(vreg) h, r = lateout(vreg) r, options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// `d[k..k + 4] = f16(v)` (`FCVTN`: nearest-even, as `f16::from_f32`).
#[inline(always)]
fn store4(d: &mut [f16], k: usize, v: float32x4_t) {
    let part = &mut d[k..k + LANES];
    let h: uint16x4_t;
    // SAFETY: FCVTN reads and writes registers only; `part` holds 4 f16 =
    // 8 bytes for the store. NEON is enabled for the whole build.
    unsafe {
        asm!("fcvtn {h:v}.4h, {v:v}.4s", v = in(vreg) v, h = lateout(vreg) h, options(pure, nomem, nostack, preserves_flags));
        vst1_u16(part.as_mut_ptr().cast(), h);
    }
}

/// `v > m ? v : m` in each lane (the reference's maximum, NaN `v` keeps `m`).
#[inline(always)]
fn max_keep(v: float32x4_t, m: float32x4_t) -> float32x4_t {
    // SAFETY: register-only NEON operations; NEON is enabled for the build.
    unsafe { vbslq_f32(vcgtq_f32(v, m), v, m) }
}

/// `a + b` in each lane.
#[inline(always)]
fn add(a: float32x4_t, b: float32x4_t) -> float32x4_t {
    // SAFETY: a register-only NEON operation; NEON is enabled for the build.
    unsafe { vaddq_f32(a, b) }
}

/// `v` in every lane.
#[inline(always)]
fn splat(v: f32) -> float32x4_t {
    // SAFETY: a register-only NEON operation; NEON is enabled for the build.
    unsafe { vdupq_n_f32(v) }
}

/// [`reference::channel_mean_max`], same contract and bits.
pub(super) fn channel_mean_max(c: usize, hw: usize, x: &[f16], mean: &mut [f16], max: &mut [f16]) -> Result<()> {
    if c == 0 || x.len() != c * hw || mean.len() != hw || max.len() != hw {
        return reference::channel_mean_max(c, hw, x, mean, max);
    }
    let vec_px = hw / LANES * LANES;
    let div = splat(c as f32);
    for i in (0..vec_px).step_by(LANES) {
        let (mut s, mut m) = (splat(0.0), splat(f32::NEG_INFINITY));
        for ch in 0..c {
            let v = load4(x, ch * hw + i);
            s = add(s, v);
            m = max_keep(v, m);
        }
        // SAFETY: a register-only NEON operation; NEON is enabled for the build.
        store4(mean, i, unsafe { vdivq_f32(s, div) });
        store4(max, i, m);
    }
    for i in vec_px..hw {
        (mean[i], max[i]) = reference::mean_max_at(c, hw, x, i);
    }
    Ok(())
}

/// [`reference::global_avg_max_pool`], same contract and bits. Four
/// channels at a time, one per lane: a 4×4 transpose turns four pixels of
/// four channels into four vectors, added (and maxed) into the lanes in
/// pixel order, so every channel's sum runs in the reference's order.
pub(super) fn global_avg_max_pool(c: usize, hw: usize, x: &[f16], avg: &mut [f16], max: &mut [f16]) -> Result<()> {
    if hw == 0 || x.len() != c * hw || avg.len() != c || max.len() != c {
        return reference::global_avg_max_pool(c, hw, x, avg, max);
    }
    let groups = c / LANES;
    let vec_px = hw / LANES * LANES;
    for g in 0..groups {
        let planes = &x[LANES * g * hw..LANES * (g + 1) * hw];
        let (mut s, mut m) = (splat(0.0), splat(f32::NEG_INFINITY));
        for i in (0..vec_px).step_by(LANES) {
            let rows: [float32x4_t; LANES] = core::array::from_fn(|k| load4(planes, k * hw + i));
            for v in transpose4(rows) {
                s = add(s, v);
                m = max_keep(v, m);
            }
        }
        let (mut sums, mut maxes) = ([0f32; LANES], [0f32; LANES]);
        // SAFETY: both arrays hold 4 f32; NEON is enabled for the build.
        unsafe {
            vst1q_f32(sums.as_mut_ptr(), s);
            vst1q_f32(maxes.as_mut_ptr(), m);
        }
        for k in 0..LANES {
            let (mut s, mut m) = (sums[k], maxes[k]);
            for &v in &planes[k * hw + vec_px..(k + 1) * hw] {
                let v = v.to_f32();
                s += v;
                m = if v > m { v } else { m };
            }
            avg[LANES * g + k] = f16::from_f32(s / hw as f32);
            max[LANES * g + k] = f16::from_f32(m);
        }
    }
    let done = LANES * groups;
    reference::global_avg_max_pool(c - done, hw, &x[done * hw..], &mut avg[done..], &mut max[done..])
}

/// `out[j][k] = rows[k][j]`.
#[inline(always)]
fn transpose4(r: [float32x4_t; LANES]) -> [float32x4_t; LANES] {
    // SAFETY: register-only NEON permutes; NEON is enabled for the build.
    unsafe {
        let t: [float64x2_t; LANES] = [
            vreinterpretq_f64_f32(vtrn1q_f32(r[0], r[1])),
            vreinterpretq_f64_f32(vtrn2q_f32(r[0], r[1])),
            vreinterpretq_f64_f32(vtrn1q_f32(r[2], r[3])),
            vreinterpretq_f64_f32(vtrn2q_f32(r[2], r[3])),
        ];
        [
            vreinterpretq_f32_f64(vtrn1q_f64(t[0], t[2])),
            vreinterpretq_f32_f64(vtrn1q_f64(t[1], t[3])),
            vreinterpretq_f32_f64(vtrn2q_f64(t[0], t[2])),
            vreinterpretq_f32_f64(vtrn2q_f64(t[1], t[3])),
        ]
    }
}

/// [`reference::scale_channels`], same contract and bits.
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
fn scale_row(x: &mut [f16], s: Scale<'_>) {
    let n = x.len();
    let mut i = 0;
    while i + LANES <= n {
        let f = match s {
            Scale::One(v) => splat(v),
            Scale::Each(v) => load4(v, i),
        };
        // SAFETY: a register-only NEON operation; NEON is enabled for the build.
        let v = unsafe { vmulq_f32(load4(x, i), f) };
        store4(x, i, v);
        i += LANES;
    }
    for k in i..n {
        let f = match s {
            Scale::One(v) => v,
            Scale::Each(v) => v[k].to_f32(),
        };
        x[k] = f16::from_f32(x[k].to_f32() * f);
    }
}
