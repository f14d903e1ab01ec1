//! AVX2 + FMA + F16C convolution, with `ymm` or `zmm` (AVX-512F) register
//! blocks, bit-identical to [`super::super::reference::conv2d`].
//!
//! An implicit GEMM with the reduction `(ci, ky, kx)` kept in registers:
//! - a chunk of output channels has its weights converted to f32 once per
//!   call (`wbuf[channel·taps + tap]`, eight at a time, or tap-major for
//!   channel lanes);
//! - for each output row, the `kh` input rows of as many input channels as
//!   the stage buffer holds (usually all) are staged as f32 with zeros in the
//!   padding (at stride 2 split into even and odd columns, so that 8 output
//!   columns read 8 consecutive values). Input row `iy` goes to slot
//!   `iy % kh` of its channel, so where all channels fit, only the rows not
//!   staged for the previous output row are converted (one of three for a
//!   3×3 stride-1 layer);
//! - a register block ([`super::block`]) loads its partial sums once,
//!   adds every staged channel's taps with one fused multiply-add each, and
//!   stores them. Rows of up to 128 columns with 16 or more channels use
//!   channel lanes: each vector holds 8 or 16 output channels of one pixel,
//!   the weights are packed tap-major (`pack_lanes`) and input values are
//!   broadcast, so no column is padded (a 26-column row used to be computed
//!   as 32); the partial sums are kept pixel-major and turned back into
//!   channel rows before the epilogue. Wider rows use column blocks of `CO`
//!   channels × `V` vectors of columns, the shape chosen per layer for the
//!   least padded work, rows padded to 8 columns.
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
//! padding are skipped, as in the reference. The residual add, the
//! activations (ELU: [`super::elu`]; sigmoid and softplus:
//! [`super::exp`]) and the f16 rounding run eight lanes at a time
//! (the same IEEE operations). Layers whose one-channel buffers would exceed
//! the stack caps below use the reference routine.
//!
//! The buffers live on the stack (336 KiB per call): this module is
//! built for x86-64 hosts only, where threads have megabytes of stack.
//! Everything here runs only on a CPU with AVX2, FMA and F16C: the module
//! is reached only through the backends of [`super`], which CPUID chose.

#![allow(unsafe_code)]

use core::arch::x86_64::{
    __m128i, __m256, __m256i, _mm256_add_ps, _mm256_and_si256, _mm256_andnot_ps, _mm256_castpd_ps, _mm256_castps_pd, _mm256_cmp_ps,
    _mm256_cmpeq_epi16, _mm256_cvtph_ps, _mm256_cvtps_ph, _mm256_loadu_ps, _mm256_loadu_si256, _mm256_max_ps, _mm256_movemask_epi8,
    _mm256_movemask_ps, _mm256_or_ps, _mm256_permute2f128_ps, _mm256_permute4x64_pd, _mm256_set1_epi16, _mm256_set1_ps,
    _mm256_setzero_si256, _mm256_shuffle_ps, _mm256_storeu_ps, _mm256_unpackhi_ps, _mm256_unpacklo_ps, _mm_cvtss_f32, _mm_fmadd_ss,
    _mm_loadu_si128, _mm_set_ss, _mm_storeu_si128, _CMP_NLT_UQ, _MM_FROUND_TO_NEAREST_INT,
};
use core::ops::Range;

use half::f16;

use super::super::reference::{self, conv_point_with};
use super::super::{Activation, Conv2d};
use super::block::{BlockShape, Layout, Reduction, RegisterBlocks, LANE_BLOCK, MAX_K};
use super::elu::elu8;
use super::exp::activate8;

/// f32 weights of one channel chunk (the chunk shrinks to fit; 144 KiB).
const W_CAP: usize = 36864;
/// f32 partial sums of one output row of a channel chunk (32 KiB).
const ACC_CAP: usize = 8192;
/// f32 staged rows of a group of input channels (128 KiB).
const STAGE_CAP: usize = 32768;

/// Row geometry of a vectorisable convolution in the register blocks `B`.
struct Geometry<B: RegisterBlocks> {
    /// Register-block shape.
    shape: B::Shape,
    /// What the register blocks read and write.
    l: Layout,
    /// Horizontal stride (1 or 2).
    s: usize,
    /// Staged values per phase of a row (`s` phases per row).
    half: usize,
    /// Input channels staged at once.
    group: usize,
    /// Channel-lane blocks ([`add_lanes`]) instead of column blocks.
    lanes: bool,
}

impl<B: RegisterBlocks> Geometry<B> {
    /// Output channels per register block.
    fn co_blk(&self) -> usize {
        if self.lanes {
            LANE_BLOCK
        } else {
            self.shape.co()
        }
    }

    /// The geometry for output channels `n` of `p`, or `None` where the
    /// reference routine must run.
    fn new(p: &Conv2d, n: usize) -> Option<Geometry<B>> {
        let (kh, kw) = (p.kh as usize, p.kw as usize);
        let s = p.sw as usize;
        let taps = p.cin_total() * kh * kw;
        // Rows are padded to 8 columns (see `block::add_block_ymm`).
        let cols = (p.out_w as usize).div_ceil(8) * 8;
        let shape = B::Shape::best(n, cols);
        // Phase index read by column `c`, tap `kx`: `c + kx / s` (< cols + kw).
        let half = cols + kw;
        let channel = kh * s * half;
        let fits = (s == 1 || s == 2)
            && taps > 0
            && kw <= MAX_K
            && kh <= MAX_K
            && taps * shape.co() <= W_CAP
            && cols * shape.co() <= ACC_CAP
            && channel <= STAGE_CAP
            && p.out_w > 0
            && p.out_h > 0;
        let mut offs = [0; MAX_K];
        for (kx, o) in offs.iter_mut().enumerate().take(kw.min(MAX_K)) {
            *o = (kx % s.max(1)) * half + kx / s.max(1);
        }
        let group = (STAGE_CAP / channel.max(1)).min(p.cin_total());
        let l = Layout { cols, row_len: s * half, taps, offs };
        // Channel lanes for rows of up to 128 columns, where padding the
        // channels to 16 costs at most 15 % (wider rows with few channels keep
        // column blocks: measured as fast or faster there).
        let lanes = p.out_w <= 128
            && n >= LANE_BLOCK
            && n.next_multiple_of(LANE_BLOCK) * 100 <= n * 115
            && taps * LANE_BLOCK <= W_CAP
            && cols * LANE_BLOCK <= ACC_CAP;
        fits.then_some(Geometry { shape, l, s, half, group, lanes })
    }
}

/// Output channels `cos` of the convolution into `y_part` (those channels'
/// planes, contiguous), in the register blocks `B`. Lengths must have passed
/// [`reference::check_conv`]; `y_part` must hold `cos.len() · out_h · out_w`
/// values. Disjoint channel ranges can run on different cores with
/// identical results.
///
/// # Safety
/// The CPU has AVX2, FMA, F16C and the features of `B`.
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn conv2d_channels<B: RegisterBlocks>(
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
    let Some(g) = Geometry::<B>::new(p, cos.len()) else {
        return reference::conv2d_channels(p, x0, x1, w, b, residual, cos, y_part);
    };
    let co_blk = g.co_blk();
    // Channels per chunk: as many as the weight and row buffers hold, in whole blocks.
    let fit = (W_CAP / (g.l.taps * co_blk)).min(ACC_CAP / (g.l.cols * co_blk)) * co_blk;
    let mut bufs = Buffers { w: [0.0; W_CAP], acc: [0.0; ACC_CAP], acct: [0.0; ACC_CAP], stage: [0.0; STAGE_CAP] };
    let mut co = cos.start;
    while co < cos.end {
        let n = fit.min(cos.end - co);
        let base = (co - cos.start) * out_plane;
        // SAFETY: the caller's CPU has the features of `chunk` and of `B`.
        unsafe { chunk(p, &g, x0, x1, w, b, residual, co..co + n, &mut y_part[base..base + n * out_plane], &mut bufs) };
        co += n;
    }
}

/// The stack buffers of one call, zeroed once and reused by every chunk.
struct Buffers {
    /// f32 weights of a chunk.
    w: [f32; W_CAP],
    /// Partial sums of a chunk's output row (`acc[k·cols + c]`).
    acc: [f32; ACC_CAP],
    /// The same, pixel-major in blocks of 16 channels, for channel lanes
    /// (`acct[(blk·out_w + c)·16 + j]`).
    acct: [f32; ACC_CAP],
    /// A group of input channels' staged rows.
    stage: [f32; STAGE_CAP],
}

/// `a · b + c` rounded once: the hardware FMA, the same IEEE operation as `libm::fmaf`.
#[inline(always)]
fn fma_hw(a: f32, b: f32, c: f32) -> f32 {
    // SAFETY: this module runs only on CPUs with fma (module documentation).
    unsafe { _mm_cvtss_f32(_mm_fmadd_ss(_mm_set_ss(a), _mm_set_ss(b), _mm_set_ss(c))) }
}

/// Channels `cos` (at most what the buffers hold) into `out` (their planes).
///
/// # Safety
/// The CPU has the features of `B` (this function's own are enabled).
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma,f16c")]
unsafe fn chunk<B: RegisterBlocks>(
    p: &Conv2d,
    g: &Geometry<B>,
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
    let cin = p.cin_total();
    let cin0 = p.cin[0] as usize;
    let n = cos.len();
    let co_blk = g.co_blk();
    let blocks = n.div_ceil(co_blk);
    let Buffers { w: wbuf, acc, acct, stage } = bufs;
    let src = &w[cos.start * g.l.taps..cos.end * g.l.taps];
    let finite = if g.lanes {
        // Tap-major in blocks of 16 channels (`wbuf[blk·16·taps + t·16 + j]`).
        pack_lanes(src, g.l.taps, &mut wbuf[..blocks * LANE_BLOCK * g.l.taps])
    } else {
        // Channel after channel (`wbuf[k·taps + t]`); a short last block's
        // missing channels are zero (their lanes are never stored).
        wbuf[n * g.l.taps..blocks * co_blk * g.l.taps].fill(0.0);
        convert(src, &mut wbuf[..n * g.l.taps])
    };
    if !finite {
        // A padded tap adds `w · 0`, which is NaN for a non-finite weight where
        // the reference skips the tap: such a chunk runs the reference routine.
        return reference::conv2d_channels(p, x0, x1, w, b, residual, cos, out);
    }
    let row_len = g.l.row_len;
    let channel = kh * row_len;
    // Input row `iy` is staged in slot `iy % kh` of its channel, so the rows
    // shared with the previous output row stay staged when every channel fits
    // the stage at once (`staged`: the input rows held; else nothing is kept).
    let mut staged = 0..0;
    for oy in 0..out_h {
        if g.lanes {
            for blk in 0..blocks {
                let mut bias = [0f32; LANE_BLOCK];
                for (j, v) in bias.iter_mut().enumerate().filter(|(j, _)| blk * LANE_BLOCK + j < n) {
                    *v = b[cos.start + blk * LANE_BLOCK + j].to_f32();
                }
                for px in acct[blk * out_w * LANE_BLOCK..(blk + 1) * out_w * LANE_BLOCK].chunks_exact_mut(LANE_BLOCK) {
                    px.copy_from_slice(&bias);
                }
            }
        } else {
            for k in 0..blocks * co_blk {
                let bias = if k < n { b[cos.start + k].to_f32() } else { 0.0 };
                acc[k * g.l.cols..(k + 1) * g.l.cols].fill(bias);
            }
        }
        // Rows of this output row inside the image (the reference skips the others).
        let top = oy * p.sh as usize;
        let ky0 = (p.pad_top as usize).saturating_sub(top).min(kh);
        let ky1 = (in_h + p.pad_top as usize).saturating_sub(top).clamp(ky0, kh);
        // Input rows `iy0 .. iy1` feed this output row; kernel row `ky` reads `iy0 + ky − ky0`.
        let (iy0, iy1) = ((top + ky0).saturating_sub(p.pad_top as usize), (top + ky1).saturating_sub(p.pad_top as usize));
        let mut rows = [0; MAX_K];
        for (ky, r) in rows.iter_mut().enumerate().take(ky1).skip(ky0) {
            *r = ((iy0 + ky - ky0) % kh) * row_len;
        }
        let single = g.group >= cin;
        let fresh = if single && staged.start <= iy0 && iy0 <= staged.end { staged.end.max(iy0)..iy1 } else { iy0..iy1 };
        let mut ci0 = 0;
        while ci0 < cin {
            let gn = g.group.min(cin - ci0);
            for c in 0..gn {
                let ci = ci0 + c;
                let xc = if ci < cin0 { &x0[ci * plane..(ci + 1) * plane] } else { &x1[(ci - cin0) * plane..(ci - cin0 + 1) * plane] };
                for iy in fresh.clone() {
                    let at = c * channel + (iy % kh) * row_len;
                    stage_row(&xc[iy * in_w..(iy + 1) * in_w], p.pad_left as usize, g, &mut stage[at..at + row_len]);
                }
            }
            let k = Reduction { ci0, gn, ky: ky0..ky1, rows, kh, kw };
            if g.lanes {
                for blk in 0..blocks {
                    let wp = &wbuf[blk * LANE_BLOCK * g.l.taps..(blk + 1) * LANE_BLOCK * g.l.taps];
                    let at = &mut acct[blk * out_w * LANE_BLOCK..(blk + 1) * out_w * LANE_BLOCK];
                    // SAFETY: the caller's CPU has `B`'s features.
                    unsafe { B::add_lanes(&g.l, &k, &stage[..], wp, at, out_w) };
                }
            } else {
                for c0 in (0..g.l.cols).step_by(g.shape.px()) {
                    for blk in 0..blocks {
                        let wb = &wbuf[blk * co_blk * g.l.taps..(blk + 1) * co_blk * g.l.taps];
                        let accb = &mut acc[blk * co_blk * g.l.cols..(blk + 1) * co_blk * g.l.cols];
                        // SAFETY: the caller's CPU has `B`'s features.
                        unsafe { B::add_block(g.shape, &g.l, &k, &stage[..], wb, accb, c0) };
                    }
                }
            }
            ci0 += gn;
        }
        staged = if single { iy0..iy1 } else { 0..0 };
        if g.lanes {
            // Back to channel rows for the epilogue.
            for (k, row) in acc.chunks_exact_mut(g.l.cols).take(n).enumerate() {
                let (blk, j) = (k / LANE_BLOCK, k % LANE_BLOCK);
                let at = &acct[blk * out_w * LANE_BLOCK..(blk + 1) * out_w * LANE_BLOCK];
                for (v, px) in row[..out_w].iter_mut().zip(at.chunks_exact(LANE_BLOCK)) {
                    *v = px[j];
                }
            }
        }
        for k in 0..n {
            let co = cos.start + k;
            let res = residual.map(|r| &r[(co * out_h + oy) * out_w..(co * out_h + oy + 1) * out_w]);
            let row = &mut out[(k * out_h + oy) * out_w..(k * out_h + oy + 1) * out_w];
            epilogue(p.act, &acc[k * g.l.cols..k * g.l.cols + out_w], res, row);
            // Padded taps added `w · (+0)`: the sums differ from the reference's
            // at most in the sign of a zero, which only an identity or ELU
            // output keeps. Those zero outputs are recomputed exactly.
            if matches!(p.act, Activation::None | Activation::Elu(_)) {
                for (i, part) in row.chunks_mut(16).enumerate().filter(|(_, c)| any_zero(c)) {
                    for (j, v) in part.iter_mut().enumerate().filter(|(_, v)| v.to_bits() & 0x7fff == 0) {
                        *v = conv_point_with(fma_hw, p, x0, x1, w, b, residual, co, oy, 16 * i + j);
                    }
                }
            }
        }
    }
}

/// Whether `c` (at most 16 values) holds a `±0`.
#[target_feature(enable = "avx2,fma,f16c")]
fn any_zero(c: &[f16]) -> bool {
    if c.len() < 16 {
        return c.iter().any(|v| v.to_bits() & 0x7fff == 0);
    }
    // SAFETY: `c` holds 16 f16 = 32 bytes for the unaligned load.
    unsafe {
        let v = _mm256_and_si256(_mm256_loadu_si256(c.as_ptr() as *const __m256i), _mm256_set1_epi16(0x7fff));
        _mm256_movemask_epi8(_mm256_cmpeq_epi16(v, _mm256_setzero_si256())) != 0
    }
}

/// `dst[i] = src[i]` as f32, eight at a time with `vcvtph2ps`; returns
/// whether every value is finite.
#[target_feature(enable = "avx2,fma,f16c")]
fn convert(src: &[f16], dst: &mut [f32]) -> bool {
    let n = src.len().min(dst.len());
    let inf = _mm256_set1_ps(f32::INFINITY);
    // |v| < ∞ is false for ±∞ and NaN; `bad` collects such lanes.
    let mut bad = _mm256_set1_ps(0.0);
    let mut i = 0;
    while i + 8 <= n {
        let v = load8(src, i);
        bad = _mm256_or_ps(bad, _mm256_cmp_ps::<_CMP_NLT_UQ>(_mm256_andnot_ps(_mm256_set1_ps(-0.0), v), inf));
        // SAFETY: `dst[i..i + 8]` is in bounds (i + 8 ≤ n ≤ dst.len()).
        unsafe { _mm256_storeu_ps(dst.as_mut_ptr().add(i), v) };
        i += 8;
    }
    let mut finite = _mm256_movemask_ps(bad) == 0;
    for (d, s) in dst[i..n].iter_mut().zip(&src[i..n]) {
        *d = s.to_f32();
        finite &= d.is_finite();
    }
    finite
}

/// `src` (channels of `taps` f16 weights each, channel after channel) as f32
/// in blocks of 16 channels, tap-major: `dst[blk·16·taps + t·16 + j]` is
/// channel `16·blk + j`'s tap `t` (zero past the last channel). Eight taps
/// of eight channels at a time go through an 8×8 transpose. Returns whether
/// every weight is finite.
#[target_feature(enable = "avx2,fma,f16c")]
fn pack_lanes(src: &[f16], taps: usize, dst: &mut [f32]) -> bool {
    let n = src.len() / taps.max(1);
    let inf = _mm256_set1_ps(f32::INFINITY);
    let mut bad = _mm256_set1_ps(0.0);
    let mut finite = true;
    for (blk, out) in dst.chunks_exact_mut(LANE_BLOCK * taps).enumerate() {
        for half in 0..2 {
            let k0 = blk * LANE_BLOCK + 8 * half;
            let mut t = 0;
            while t + 8 <= taps {
                let mut r = [_mm256_set1_ps(0.0); 8];
                for (j, rj) in r.iter_mut().enumerate().filter(|(j, _)| k0 + j < n) {
                    *rj = load8(src, (k0 + j) * taps + t);
                    bad = _mm256_or_ps(bad, _mm256_cmp_ps::<_CMP_NLT_UQ>(_mm256_andnot_ps(_mm256_set1_ps(-0.0), *rj), inf));
                }
                for (i, col) in transpose8(r).iter().enumerate() {
                    let at = (t + i) * LANE_BLOCK + 8 * half;
                    // SAFETY: `out[at..at + 8]` is in bounds: `(t + i)·16 + 16 ≤ taps·16 = out.len()`.
                    unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(at), *col) };
                }
                t += 8;
            }
            for tt in t..taps {
                for j in 0..8 {
                    let v = if k0 + j < n { src[(k0 + j) * taps + tt].to_f32() } else { 0.0 };
                    finite &= v.is_finite();
                    out[tt * LANE_BLOCK + 8 * half + j] = v;
                }
            }
        }
    }
    finite && _mm256_movemask_ps(bad) == 0
}

/// Rows of `r` become columns: `out[i]` lane `j` is `r[j]` lane `i`.
#[target_feature(enable = "avx2,fma,f16c")]
#[inline]
fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xee>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xee>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xee>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xee>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

/// One output row: `f16(act(acc + residual))`, the reference's operations.
/// Eight lanes at a time: the residual add, ReLU (`max(v, 0)` is `v > 0 ? v :
/// 0`, NaN included), ELU ([`elu8`]), sigmoid and softplus ([`activate8`]);
/// f16 rounding with `vcvtps2ph` (nearest-even, what `f16::from_f32`
/// computes). The last `n % 8` values use the scalar `apply`.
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
            Activation::Elu(alpha) => elu8(alpha, v),
            Activation::Sigmoid | Activation::Softplus { .. } => activate8(act, v),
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
fn stage_row<B: RegisterBlocks>(row: &[f16], pl: usize, g: &Geometry<B>, dst: &mut [f32]) {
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
