//! aarch64 NEON convolution, bit-identical to [`super::super::reference::conv2d`].
//!
//! Output channels are computed four at a time, their weights widened to f32
//! once per call and packed tap-major (`w4[tap·4 + j]`, zeros past the last
//! channel), so one vector load gives a tap's four weights. For each output
//! row:
//! - the interior columns (every tap inside the input) run eight at a time:
//!   eight f16 inputs widened with `FCVTL`, one `FMLA` by lane per channel
//!   and vector of four columns (eight accumulators);
//! - every other column (borders, narrow rows) runs as one pixel with the
//!   four channels in the lanes of one accumulator: each tap inside the
//!   input is one scalar `FCVT` and one `FMLA`; taps outside are skipped, as
//!   the reference skips them.
//!
//! Per output element the accumulation is the reference's: `bias`, then
//! `ci`, `ky`, `kx` ascending, one fused multiply-add per tap (`FMLA` rounds
//! once, like `libm::fmaf`), taps in the padding skipped, so even the sign of
//! a zero sum agrees. f16 → f32 widening is exact. The residual add, the
//! activation ([`Activation::apply`](super::super::Activation::apply), libm) and the
//! rounding to f16 run per element as in the reference. Strides other than 1
//! and 2, and layers with more than 2048 taps per channel (the 32 KiB stack
//! buffer), use the reference.

#![allow(unsafe_code)]

use core::arch::aarch64::{
    float32x4_t, uint16x8_t, vdupq_n_f32, vfmaq_laneq_f32, vfmaq_n_f32, vld1q_f32, vld1q_u16, vld2q_u16, vsetq_lane_f32, vst1q_f32,
};
use core::arch::asm;
use core::ops::Range;

use half::f16;

use super::super::reference;
use super::super::Conv2d;
use super::activation;

/// Output channels computed together (the lanes of a vector).
const LANES: usize = 4;
/// f32 weights of one block of [`LANES`] channels (32 KiB).
const W_CAP: usize = 8192;
/// Output columns of one interior register block (two vectors of four).
const COLS: usize = 8;

/// Output channels `cos` of the convolution into `y_part` (those channels'
/// planes, contiguous). Lengths must have passed [`reference::check_conv`]; `y_part`
/// must hold `cos.len() · out_h · out_w` values. Disjoint channel ranges can
/// run on different cores with identical results.
#[allow(clippy::too_many_arguments)]
pub(super) fn conv2d_channels(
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
    if taps == 0 || taps * LANES > W_CAP || !(1..=2).contains(&p.sw) {
        return reference::conv2d_channels(p, x0, x1, w, b, residual, cos, y_part);
    }
    let out_plane = p.out_h as usize * p.out_w as usize;
    let mut w4 = [0f32; W_CAP];
    let mut co = cos.start;
    while co < cos.end {
        let m = LANES.min(cos.end - co);
        pack(&w[co * taps..(co + m) * taps], taps, m, &mut w4[..taps * LANES]);
        let mut bias = [0f32; LANES];
        for (dst, v) in bias.iter_mut().zip(&b[co..co + m]) {
            *dst = widen1(*v);
        }
        let base = (co - cos.start) * out_plane;
        let block = Block { p, x0, x1, w4: &w4[..taps * LANES], bias, residual, co, m };
        block.run(&mut y_part[base..base + m * out_plane]);
        co += m;
    }
}

/// `m` channels' OIHW weights (`m · taps`) to f32, tap-major in four lanes.
fn pack(w: &[f16], taps: usize, m: usize, w4: &mut [f32]) {
    w4.fill(0.0);
    for j in 0..m {
        for (t, v) in w[j * taps..(j + 1) * taps].iter().enumerate() {
            w4[t * LANES + j] = widen1(*v);
        }
    }
}

/// One f16 as f32 (`FCVT`, exact; `f16::to_f32` is a software routine in a
/// `no_std` build).
#[inline(always)]
fn widen1(h: f16) -> f32 {
    let r: f32;
    // SAFETY: FCVT reads and writes registers only; half-precision conversion
    // is part of the base aarch64 FPU.
    unsafe {
        asm!("fcvt {r:s}, {h:h}", h = in(vreg) u32::from(h.to_bits()), r = lateout(vreg) r, options(pure, nomem, nostack, preserves_flags));
    }
    r
}

/// The eight f16 lanes of `h` as two f32 vectors (`FCVTL`, `FCVTL2`; exact).
#[inline(always)]
unsafe fn widen8(h: uint16x8_t) -> (float32x4_t, float32x4_t) {
    let (lo, hi): (float32x4_t, float32x4_t);
    // SAFETY: FCVTL/FCVTL2 read only their register operand; NEON (which
    // includes the half-precision conversions) is enabled for the build.
    unsafe {
        asm!(
            "fcvtl {lo:v}.4s, {h:v}.4h",
            "fcvtl2 {hi:v}.4s, {h:v}.8h",
            h = in(vreg) h,
            lo = out(vreg) lo,
            hi = out(vreg) hi,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    (lo, hi)
}

/// Up to four output channels of one convolution, their weights packed.
struct Block<'a> {
    p: &'a Conv2d,
    x0: &'a [f16],
    x1: &'a [f16],
    /// `taps · 4` f32 weights, tap-major (see [`pack`]).
    w4: &'a [f32],
    /// The channels' biases as f32 (zeros past `m`).
    bias: [f32; LANES],
    residual: Option<&'a [f16]>,
    /// First output channel.
    co: usize,
    /// Channels (1 to 4).
    m: usize,
}

impl Block<'_> {
    /// All rows of the block's channels into `ys` (their `m` planes).
    fn run(&self, ys: &mut [f16]) {
        let p = self.p;
        let (in_h, in_w) = (p.in_h as usize, p.in_w as usize);
        let (out_h, out_w) = (p.out_h as usize, p.out_w as usize);
        let (kh, kw, sh, sw) = (p.kh as usize, p.kw as usize, p.sh as usize, p.sw as usize);
        let (pt, pl) = (p.pad_top as usize, p.pad_left as usize);
        let out_plane = out_h * out_w;
        // Interior columns: every tap inside the input row, and at stride 2
        // the sixteen values a deinterleaving load reads too.
        let lo = pl.div_ceil(sw);
        let span = if sw == 1 { kw - 1 } else { kw };
        let hi = if in_w + pl > span { ((in_w + pl - span - 1) / sw + 1).min(out_w) } else { 0 };
        for oy in 0..out_h {
            let top = oy * sh;
            let rows = (pt.saturating_sub(top), kh.min((in_h + pt).saturating_sub(top)));
            let mut ox = 0;
            while ox < out_w {
                if ox >= lo && ox + COLS <= hi {
                    // SAFETY: NEON is enabled for the whole build (`cfg` in `kernels`).
                    let acc = unsafe { self.interior(top, ox * sw - pl, rows) };
                    for (j, a) in acc.into_iter().enumerate().take(self.m) {
                        let at = j * out_plane + oy * out_w + ox;
                        ys[at..at + COLS].copy_from_slice(&self.finish_columns(a, j, oy, ox));
                    }
                    ox += COLS;
                } else {
                    // SAFETY: as above.
                    let acc = unsafe { self.pixel(top, ox * sw, rows) };
                    for (j, &v) in acc.iter().enumerate().take(self.m) {
                        ys[j * out_plane + oy * out_w + ox] = self.finish(v, j, oy, ox);
                    }
                    ox += 1;
                }
            }
        }
    }

    /// Residual, activation and rounding of channel `j`'s sum at (oy, ox), as the reference.
    #[inline]
    fn finish(&self, mut acc: f32, j: usize, oy: usize, ox: usize) -> f16 {
        let p = self.p;
        if let Some(r) = self.residual {
            acc += r[((self.co + j) * p.out_h as usize + oy) * p.out_w as usize + ox].to_f32();
        }
        f16::from_f32(p.act.apply(acc))
    }

    /// [`Block::finish`] of channel `j`'s sums at columns `ox .. ox + COLS`,
    /// the activation in NEON ([`activation`]).
    #[inline]
    fn finish_columns(&self, mut acc: [f32; COLS], j: usize, oy: usize, ox: usize) -> [f16; COLS] {
        let p = self.p;
        if let Some(r) = self.residual {
            let at = ((self.co + j) * p.out_h as usize + oy) * p.out_w as usize + ox;
            for (a, v) in acc.iter_mut().zip(&r[at..at + COLS]) {
                *a += v.to_f32();
            }
        }
        activation::activate_in_place(p.act, &mut acc);
        acc.map(f16::from_f32)
    }

    /// The input plane of channel `ci` of the concatenation.
    #[inline]
    fn plane(&self, ci: usize) -> &[f16] {
        let p = self.p;
        let plane = p.in_h as usize * p.in_w as usize;
        let (src, c) = if ci < p.cin[0] as usize { (self.x0, ci) } else { (self.x1, ci - p.cin[0] as usize) };
        &src[c * plane..(c + 1) * plane]
    }

    /// The sums of the four channels at eight interior columns whose first
    /// taps read input columns `left, left + sw, …`, over kernel rows
    /// `ky0 .. ky1` of input rows from `top − pad_top`: `acc[j][c]`.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn interior(&self, top: usize, left: usize, (ky0, ky1): (usize, usize)) -> [[f32; COLS]; LANES] {
        let p = self.p;
        let (in_w, kh, kw) = (p.in_w as usize, p.kh as usize, p.kw as usize);
        let mut v = [[vdupq_n_f32(0.0); 2]; LANES];
        for (j, vj) in v.iter_mut().enumerate() {
            *vj = [vdupq_n_f32(self.bias[j]); 2];
        }
        for ci in 0..p.cin_total() {
            let xc = self.plane(ci);
            for ky in ky0..ky1 {
                let row = &xc[(top + ky - p.pad_top as usize) * in_w..][..in_w];
                let t0 = (ci * kh + ky) * kw;
                for kx in 0..kw {
                    let at = left + kx;
                    // SAFETY: the slices bound the reads (eight values, or
                    // sixteen to deinterleave at stride 2, and four weights).
                    let ((lo, hi), wv) = unsafe {
                        let x = if p.sw == 1 {
                            vld1q_u16(row[at..at + 8].as_ptr().cast())
                        } else {
                            vld2q_u16(row[at..at + 16].as_ptr().cast()).0
                        };
                        (widen8(x), vld1q_f32(self.w4[(t0 + kx) * LANES..][..LANES].as_ptr()))
                    };
                    v[0] = [vfmaq_laneq_f32::<0>(v[0][0], lo, wv), vfmaq_laneq_f32::<0>(v[0][1], hi, wv)];
                    v[1] = [vfmaq_laneq_f32::<1>(v[1][0], lo, wv), vfmaq_laneq_f32::<1>(v[1][1], hi, wv)];
                    v[2] = [vfmaq_laneq_f32::<2>(v[2][0], lo, wv), vfmaq_laneq_f32::<2>(v[2][1], hi, wv)];
                    v[3] = [vfmaq_laneq_f32::<3>(v[3][0], lo, wv), vfmaq_laneq_f32::<3>(v[3][1], hi, wv)];
                }
            }
        }
        let mut acc = [[0f32; COLS]; LANES];
        for (a, vj) in acc.iter_mut().zip(&v) {
            // SAFETY: `a` holds eight f32.
            unsafe {
                vst1q_f32(a[..4].as_mut_ptr(), vj[0]);
                vst1q_f32(a[4..].as_mut_ptr(), vj[1]);
            }
        }
        acc
    }

    /// The sums of the four channels at one output pixel whose taps start at
    /// input column `x0 − pad_left` (padded coordinates `x0 + kx`), kernel
    /// rows `ky0 .. ky1`; taps outside the input are skipped.
    #[inline]
    #[target_feature(enable = "neon")]
    unsafe fn pixel(&self, top: usize, x0: usize, (ky0, ky1): (usize, usize)) -> [f32; LANES] {
        let p = self.p;
        let (in_w, kh, kw) = (p.in_w as usize, p.kh as usize, p.kw as usize);
        let pl = p.pad_left as usize;
        let kx0 = pl.saturating_sub(x0);
        let kx1 = kw.min((in_w + pl).saturating_sub(x0));
        let mut acc = vdupq_n_f32(0.0);
        for (j, &b) in self.bias.iter().enumerate() {
            acc = set_lane(acc, j, b);
        }
        for ci in 0..p.cin_total() {
            let xc = self.plane(ci);
            for ky in ky0..ky1 {
                let row = &xc[(top + ky - p.pad_top as usize) * in_w..][..in_w];
                let t0 = (ci * kh + ky) * kw;
                for kx in kx0..kx1 {
                    let xv = widen1(row[x0 + kx - pl]);
                    // SAFETY: four weights in bounds.
                    let wv = unsafe { vld1q_f32(self.w4[(t0 + kx) * LANES..][..LANES].as_ptr()) };
                    acc = vfmaq_n_f32(acc, wv, xv);
                }
            }
        }
        let mut out = [0f32; LANES];
        // SAFETY: `out` holds four f32.
        unsafe { vst1q_f32(out.as_mut_ptr(), acc) };
        out
    }
}

/// `v` with lane `j` (0 to 3) set to `x`.
#[inline]
#[target_feature(enable = "neon")]
fn set_lane(v: float32x4_t, j: usize, x: f32) -> float32x4_t {
    match j {
        0 => vsetq_lane_f32::<0>(x, v),
        1 => vsetq_lane_f32::<1>(x, v),
        2 => vsetq_lane_f32::<2>(x, v),
        _ => vsetq_lane_f32::<3>(x, v),
    }
}
