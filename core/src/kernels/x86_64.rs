//! AVX2 + FMA + F16C convolution, bit-identical to [`super::reference::conv2d`].
//!
//! Work is done one output row at a time, for a chunk of output channels:
//! - the chunk's weights are converted to f32 once (`wbuf[channel·taps + tap]`);
//! - for each input channel, its `kh` input rows are staged once as f32 with
//!   zeros in the padding (at stride 2 split into even and odd columns, so
//!   that 8 output columns read 8 consecutive values);
//! - register blocks of 4 channels × 16 columns (8 `__m256` accumulators)
//!   load their partial sums from an f32 row buffer, add this input
//!   channel's `kh·kw` taps with one fused multiply-add each, and store them.
//!
//! Every output element therefore accumulates `bias`, then `ci`, `ky`, `kx`
//! ascending with one FMA per tap (`vfmadd` rounds once, like `libm::fmaf`),
//! as the reference does, except that a tap in the left or right padding adds
//! `w · (+0)` where the reference skips it. For a finite `w` that product is
//! a zero, which leaves any nonzero sum unchanged, so the sums can differ only
//! in the sign of a zero: `−0 + (+0) = +0`. ReLU, sigmoid and softplus map
//! both zeros to the same value; for an identity or ELU layer the kernel
//! recomputes every zero output with the reference routine. A chunk with a
//! non-finite weight (`∞ · 0 = NaN`) runs the reference routine. Rows in the
//! padding are skipped, as in the reference. The residual add, ReLU, ELU's
//! positive side and the f16 rounding run eight lanes at a time (the same
//! IEEE operations); other activation values go through the reference's
//! scalar code. Layers whose buffers would exceed the stack caps below use
//! the reference routine.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, _mm256_add_ps, _mm256_broadcast_ss, _mm256_castpd_ps, _mm256_castps_pd, _mm256_cmp_ps, _mm256_cvtph_ps,
    _mm256_cvtps_ph, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_max_ps, _mm256_movemask_ps, _mm256_permute4x64_pd, _mm256_set1_ps,
    _mm256_shuffle_ps, _mm256_storeu_ps, _mm_cvtss_f32, _mm_fmadd_ss, _mm_loadu_si128, _mm_set_ss, _mm_storeu_si128, _CMP_GT_OQ,
    _MM_FROUND_TO_NEAREST_INT,
};
use core::ops::Range;

use half::f16;

use super::reference::{self, check_conv, conv_point_with};
use super::{Activation, Conv2d};
use crate::error::Result;

/// Output channels per register block.
const CO_BLOCK: usize = 4;
/// Output columns per register block (two vectors of 8).
const PX_BLOCK: usize = 16;
/// f32 weights of one channel chunk (the chunk shrinks to fit; 72 KiB).
const W_CAP: usize = 18432;
/// f32 partial sums of one output row of a channel chunk (32 KiB).
const ACC_CAP: usize = 8192;
/// f32 values of one input channel's staged rows (16 KiB).
const STAGE_CAP: usize = 4096;
/// Widest kernel (the per-tap offset table).
const MAX_KW: usize = 11;
/// Tallest kernel.
const MAX_KH: usize = 16;

/// 2-D convolution, same contract and bits as the reference.
pub fn conv2d(p: &Conv2d, x0: &[f16], x1: &[f16], w: &[f16], b: &[f16], residual: Option<&[f16]>, y: &mut [f16]) -> Result<()> {
    check_conv(p, x0, x1, w, b, residual, y)?;
    conv2d_channels(p, x0, x1, w, b, residual, 0..p.cout as usize, y);
    Ok(())
}

/// Row geometry of a vectorisable convolution.
#[derive(Clone, Copy)]
struct Geometry {
    /// Horizontal stride (1 or 2).
    s: usize,
    /// Output columns rounded up to [`PX_BLOCK`].
    cols: usize,
    /// Staged values per phase of a row (`s` phases per row).
    half: usize,
    /// `cin · kh · kw`.
    taps: usize,
    /// Per tap column `kx`: where column 0 reads it in a staged row, phase
    /// `kx % s` then index `kx / s` (precomputed: no division per tap).
    offs: [usize; MAX_KW],
}

impl Geometry {
    fn new(p: &Conv2d) -> Option<Geometry> {
        let (kh, kw) = (p.kh as usize, p.kw as usize);
        let s = p.sw as usize;
        let taps = p.cin_total() * kh * kw;
        let cols = (p.out_w as usize).div_ceil(PX_BLOCK) * PX_BLOCK;
        // Phase index read by column `c`, tap `kx`: `c + kx / s` (< cols + kw).
        let half = cols + kw;
        let fits = (s == 1 || s == 2)
            && taps > 0
            && kw <= MAX_KW
            && kh <= MAX_KH
            && taps * CO_BLOCK <= W_CAP
            && cols * CO_BLOCK <= ACC_CAP
            && kh * s * half <= STAGE_CAP
            && p.out_w > 0
            && p.out_h > 0;
        let mut offs = [0; MAX_KW];
        for (kx, o) in offs.iter_mut().enumerate().take(kw.min(MAX_KW)) {
            *o = (kx % s.max(1)) * half + kx / s.max(1);
        }
        fits.then_some(Geometry { s, cols, half, taps, offs })
    }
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
    let out_plane = p.out_h as usize * p.out_w as usize;
    let Some(g) = Geometry::new(p) else {
        return reference::conv2d_channels(p, x0, x1, w, b, residual, cos, y_part);
    };
    // Channels per chunk: as many as the weight and row buffers hold, in whole blocks.
    let fit = (W_CAP / (g.taps * CO_BLOCK)).min(ACC_CAP / (g.cols * CO_BLOCK)) * CO_BLOCK;
    let mut bufs = Buffers { w: [0.0; W_CAP], acc: [0.0; ACC_CAP], stage: [0.0; STAGE_CAP] };
    let mut co = cos.start;
    while co < cos.end {
        let n = fit.min(cos.end - co);
        let base = (co - cos.start) * out_plane;
        // SAFETY: this module is compiled only where avx2, fma and f16c are
        // enabled for the whole build (`cfg(target_feature)` in `kernels`).
        unsafe { chunk(p, &g, x0, x1, w, b, residual, co..co + n, &mut y_part[base..base + n * out_plane], &mut bufs) };
        co += n;
    }
}

/// The stack buffers of one call, zeroed once and reused by every chunk.
struct Buffers {
    /// f32 weights of a chunk.
    w: [f32; W_CAP],
    /// Partial sums of a chunk's output row.
    acc: [f32; ACC_CAP],
    /// One input channel's staged rows.
    stage: [f32; STAGE_CAP],
}

/// `a · b + c` rounded once: the hardware FMA, the same IEEE operation as `libm::fmaf`.
#[inline]
fn fma_hw(a: f32, b: f32, c: f32) -> f32 {
    // SAFETY: this module is compiled only where fma is enabled for the whole build.
    unsafe { _mm_cvtss_f32(_mm_fmadd_ss(_mm_set_ss(a), _mm_set_ss(b), _mm_set_ss(c))) }
}

/// Channels `cos` (at most what the buffers hold) into `out` (their planes).
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma,f16c")]
fn chunk(
    p: &Conv2d,
    g: &Geometry,
    x0: &[f16],
    x1: &[f16],
    w: &[f16],
    b: &[f16],
    residual: Option<&[f16]>,
    cos: Range<usize>,
    out: &mut [f16],
    bufs: &mut Buffers,
) {
    let (kh, kw) = (p.kh as usize, p.kw as usize);
    let (in_h, in_w) = (p.in_h as usize, p.in_w as usize);
    let (out_h, out_w) = (p.out_h as usize, p.out_w as usize);
    let plane = in_h * in_w;
    let n = cos.len();
    let blocks = n.div_ceil(CO_BLOCK);
    let ktaps = kh * kw;
    // Weights as f32, channel after channel (`wbuf[k·taps + t]`); a short last
    // block's missing channels are zero (their lanes are never stored).
    let Buffers { w: wbuf, acc, stage } = bufs;
    convert(&w[cos.start * g.taps..cos.end * g.taps], &mut wbuf[..n * g.taps]);
    wbuf[n * g.taps..blocks * CO_BLOCK * g.taps].fill(0.0);
    if !wbuf[..n * g.taps].iter().all(|v| v.is_finite()) {
        // A padded tap adds `w · 0`, which is NaN for a non-finite weight where
        // the reference skips the tap: such a chunk runs the reference routine.
        return reference::conv2d_channels(p, x0, x1, w, b, residual, cos, out);
    }
    let row_len = g.s * g.half;
    for oy in 0..out_h {
        for k in 0..blocks * CO_BLOCK {
            let bias = if k < n { b[cos.start + k].to_f32() } else { 0.0 };
            acc[k * g.cols..(k + 1) * g.cols].fill(bias);
        }
        let cin0 = p.cin[0] as usize;
        for ci in 0..p.cin_total() {
            let xc = if ci < cin0 { &x0[ci * plane..(ci + 1) * plane] } else { &x1[(ci - cin0) * plane..(ci - cin0 + 1) * plane] };
            // Rows of this output row inside the image (the reference skips the others).
            let mut live = [false; MAX_KH];
            for ky in 0..kh {
                let iy = (oy * p.sh as usize + ky) as isize - p.pad_top as isize;
                if iy >= 0 && (iy as usize) < in_h {
                    live[ky] = true;
                    let row = &xc[iy as usize * in_w..(iy as usize + 1) * in_w];
                    stage_row(row, p.pad_left as usize, g, &mut stage[ky * row_len..(ky + 1) * row_len]);
                }
            }
            for blk in 0..blocks {
                let wb = &wbuf[blk * CO_BLOCK * g.taps + ci * ktaps..];
                let accb = &mut acc[blk * CO_BLOCK * g.cols..(blk + 1) * CO_BLOCK * g.cols];
                for c0 in (0..g.cols).step_by(PX_BLOCK) {
                    taps_block(g, kh, kw, &live, &stage[..], wb, accb, c0);
                }
            }
        }
        for k in 0..n {
            let co = cos.start + k;
            let res = residual.map(|r| &r[(co * out_h + oy) * out_w..(co * out_h + oy + 1) * out_w]);
            let row = &mut out[(k * out_h + oy) * out_w..(k * out_h + oy + 1) * out_w];
            epilogue(p.act, &acc[k * g.cols..k * g.cols + out_w], res, row);
            // Padded taps added `w · (+0)`: the sums differ from the reference's
            // at most in the sign of a zero, which only an identity or ELU
            // output keeps. Those zero outputs are recomputed exactly.
            if matches!(p.act, Activation::None | Activation::Elu(_)) {
                for (ox, v) in row.iter_mut().enumerate() {
                    if v.to_bits() & 0x7fff == 0 {
                        *v = conv_point_with(fma_hw, p, x0, x1, w, b, residual, co, oy, ox);
                    }
                }
            }
        }
    }
}

/// One output row: `f16(act(acc + residual))`, the reference's operations.
/// Eight lanes at a time: the residual add, ReLU (`max(v, 0)` is `v > 0 ? v :
/// 0`, NaN included) and ELU's positive lanes in vector code, every other
/// activation lane with the reference's scalar `apply`; f16 rounding with
/// `vcvtps2ph` (nearest-even, what `f16::from_f32` computes).
#[target_feature(enable = "avx2,fma,f16c")]
fn epilogue(act: Activation, acc: &[f32], residual: Option<&[f16]>, out: &mut [f16]) {
    let n = out.len();
    let zero = _mm256_set1_ps(0.0);
    let mut ox = 0;
    while ox + 8 <= n {
        // SAFETY: `acc[ox..ox + 8]` is in bounds (acc.len() = n).
        let mut v = unsafe { _mm256_loadu_ps(acc.as_ptr().add(ox)) };
        if let Some(r) = residual {
            v = _mm256_add_ps(v, load8(r, ox));
        }
        v = match act {
            Activation::None => v,
            Activation::Relu => _mm256_max_ps(v, zero),
            Activation::Elu(_) if _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(v, zero)) == 0xff => v,
            _ => {
                let mut lanes = [0f32; 8];
                // SAFETY: `lanes` holds 8 f32.
                unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), v) };
                for l in &mut lanes {
                    *l = act.apply(*l);
                }
                // SAFETY: as above.
                unsafe { _mm256_loadu_ps(lanes.as_ptr()) }
            }
        };
        let h = _mm256_cvtps_ph::<_MM_FROUND_TO_NEAREST_INT>(v);
        // SAFETY: `out[ox..ox + 8]` is 8 f16 = 16 bytes in bounds.
        unsafe { _mm_storeu_si128(out.as_mut_ptr().add(ox) as *mut __m128i, h) };
        ox += 8;
    }
    for i in ox..n {
        let mut v = acc[i];
        if let Some(r) = residual {
            v += r[i].to_f32();
        }
        out[i] = f16::from_f32(act.apply(v));
    }
}

/// Stages one input row as f32 with zero padding: staged position `q` holds
/// input column `q − pl`; at stride 2, phase 0 (`dst[..half]`) holds the even
/// positions and phase 1 the odd ones.
#[target_feature(enable = "avx2,fma,f16c")]
fn stage_row(row: &[f16], pl: usize, g: &Geometry, dst: &mut [f32]) {
    let value = |q: usize| if q >= pl && q - pl < row.len() { row[q - pl].to_f32() } else { 0.0 };
    if g.s == 1 {
        let len = g.half;
        let (lo, hi) = (pl.min(len), (pl + row.len()).min(len));
        dst[..lo].fill(0.0);
        dst[hi..len].fill(0.0);
        let mut q = lo;
        while q + 8 <= hi {
            // SAFETY: `dst[q..q + 8]` is in bounds (q + 8 ≤ hi ≤ len) and 8 f32 wide.
            unsafe { _mm256_storeu_ps(dst.as_mut_ptr().add(q), load8(row, q - pl)) };
            q += 8;
        }
        for (q, d) in dst.iter_mut().enumerate().take(hi).skip(q) {
            *d = value(q);
        }
    } else {
        let (even, odd) = dst.split_at_mut(g.half);
        let mut i = 0;
        while i < g.half {
            let q = 2 * i;
            if q >= pl && q + 16 <= pl + row.len() && i + 8 <= g.half {
                let (a, b) = (load8(row, q - pl), load8(row, q - pl + 8));
                // SAFETY: `even[i..i + 8]` and `odd[i..i + 8]` are in bounds (i + 8 ≤ half).
                unsafe {
                    _mm256_storeu_ps(even.as_mut_ptr().add(i), evens(a, b));
                    _mm256_storeu_ps(odd.as_mut_ptr().add(i), odds(a, b));
                }
                i += 8;
            } else {
                even[i] = value(q);
                odd[i] = value(q + 1);
                i += 1;
            }
        }
    }
}

/// One register block: 4 channels × 16 columns from `c0`, this input
/// channel's taps added to the partial sums in `accb` (`4 × cols`).
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn taps_block(g: &Geometry, kh: usize, kw: usize, live: &[bool; MAX_KH], stage: &[f32], wb: &[f32], accb: &mut [f32], c0: usize) {
    let row_len = g.s * g.half;
    assert!(kh <= MAX_KH && kw <= MAX_KW && stage.len() >= kh * row_len && wb.len() >= (CO_BLOCK - 1) * g.taps + kh * kw);
    assert!(c0 + PX_BLOCK <= g.cols && accb.len() >= CO_BLOCK * g.cols);
    let mut a = [[_mm256_set1_ps(0.0); 2]; CO_BLOCK];
    for (j, aj) in a.iter_mut().enumerate() {
        let base = j * g.cols + c0;
        // SAFETY: `base + 16 ≤ 4 · cols ≤ accb.len()` (asserted); two 8-wide loads.
        unsafe { *aj = [_mm256_loadu_ps(accb.as_ptr().add(base)), _mm256_loadu_ps(accb.as_ptr().add(base + 8))] };
    }
    let wp = wb.as_ptr();
    for ky in 0..kh {
        if !live[ky] {
            continue;
        }
        // SAFETY: `ky · row_len + c0 < stage.len()` (asserted above and c0 < cols ≤ half).
        let row = unsafe { stage.as_ptr().add(ky * row_len + c0) };
        for kx in 0..kw {
            // SAFETY: staged values `c0 + offs[kx] .. + 16` lie inside row `ky`:
            // offs[kx] + c0 + 16 ≤ (s − 1)·half + (kw − 1)/s + cols ≤ s·half = row_len.
            let (xa, xb) = unsafe { (_mm256_loadu_ps(row.add(g.offs[kx])), _mm256_loadu_ps(row.add(g.offs[kx] + 8))) };
            let t = ky * kw + kx;
            for (j, aj) in a.iter_mut().enumerate() {
                // SAFETY: `j·taps + t < 3·taps + kh·kw ≤ wb.len()` (asserted), one f32 to broadcast.
                let wv = unsafe { _mm256_broadcast_ss(&*wp.add(j * g.taps + t)) };
                aj[0] = _mm256_fmadd_ps(wv, xa, aj[0]);
                aj[1] = _mm256_fmadd_ps(wv, xb, aj[1]);
            }
        }
    }
    for (j, aj) in a.iter().enumerate() {
        let base = j * g.cols + c0;
        // SAFETY: as for the loads.
        unsafe {
            _mm256_storeu_ps(accb.as_mut_ptr().add(base), aj[0]);
            _mm256_storeu_ps(accb.as_mut_ptr().add(base + 8), aj[1]);
        }
    }
}

/// `dst[i] = src[i]` as f32, eight at a time with `vcvtph2ps`.
#[target_feature(enable = "avx2,fma,f16c")]
fn convert(src: &[f16], dst: &mut [f32]) {
    let n = src.len().min(dst.len());
    let mut i = 0;
    while i + 8 <= n {
        // SAFETY: `dst[i..i + 8]` is in bounds (i + 8 ≤ n ≤ dst.len()).
        unsafe { _mm256_storeu_ps(dst.as_mut_ptr().add(i), load8(src, i)) };
        i += 8;
    }
    for (d, s) in dst[i..n].iter_mut().zip(&src[i..n]) {
        *d = s.to_f32();
    }
}

/// Eight f16 values from `seg[k..k + 8]` as f32.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
pub(crate) fn load8(seg: &[f16], k: usize) -> __m256 {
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

/// The odd lanes of `a` then `b`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn odds(a: __m256, b: __m256) -> __m256 {
    let o = _mm256_shuffle_ps::<0b11_01_11_01>(a, b);
    _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(o)))
}
