//! Max pooling with the window's bounds checks hoisted out of the interior,
//! bit-identical to [`reference::pool2d`] and portable.
//!
//! The reference tests every tap against the padding. Here the output rows
//! and columns whose whole window lies inside the input are found once; they
//! take the taps without tests. Border outputs and average pooling run the
//! reference.
//!
//! Interior rows work on f32 copies of the input rows and of the output row
//! (`half`'s slice conversions, F16C eight at a time where the build has it):
//! each kernel row's taps are folded, `kx` ascending, then folded into the
//! output row, `ky` ascending. The fold `v > m ? v : m` from −∞ keeps the
//! first of the largest non-NaN values (`+0` and `−0` count as equal), and
//! folding the rows' results keeps the first of them, so the grouping gives
//! the reference's bits, signed zeros and NaN included.

use half::f16;
use half::slice::HalfFloatSliceExt;

use super::super::reference::{self, pool_point};
use super::super::{Pool2d, PoolKind};
use crate::error::Result;

/// [`reference::pool2d`], same contract and bits; faster for max pooling.
pub fn pool2d(p: &Pool2d, x: &[f16], y: &mut [f16]) -> Result<()> {
    let (in_h, in_w) = (p.in_h as usize, p.in_w as usize);
    let (out_h, out_w) = (p.out_h as usize, p.out_w as usize);
    let (plane, out_plane) = (in_h * in_w, out_h * out_w);
    let valid = x.len() == p.c as usize * plane
        && y.len() == p.c as usize * out_plane
        && p.sh > 0
        && p.sw > 0
        && p.dh > 0
        && p.dw > 0
        && plane > 0
        && out_plane > 0;
    if p.kind != PoolKind::Max || !valid {
        // Average pooling, or the reference's typed error for a bad shape.
        return reference::pool2d(p, x, y);
    }
    let (kh, kw) = (p.kh as usize, p.kw as usize);
    let (sh, sw, dh, dw) = (p.sh as usize, p.sw as usize, p.dh as usize, p.dw as usize);
    let (pt, pl) = (p.pads[0] as usize, p.pads[1] as usize);
    let rows = interior(pt, in_h, kh, sh, dh, out_h);
    let cols = interior(pl, in_w, kw, sw, dw, out_w);
    let buffered = in_w <= ROW_CAP && out_w <= ROW_CAP;
    let (mut row, mut acc) = ([0f32; ROW_CAP], [0f32; ROW_CAP]);
    for (xc, yc) in x.chunks_exact(plane).zip(y.chunks_exact_mut(out_plane)) {
        for (oy, yrow) in yc.chunks_exact_mut(out_w).enumerate() {
            if !rows.contains(&oy) || cols.is_empty() {
                for (ox, v) in yrow.iter_mut().enumerate() {
                    *v = pool_point(p, xc, oy, ox);
                }
                continue;
            }
            for ox in (0..cols.start).chain(cols.end..out_w) {
                yrow[ox] = pool_point(p, xc, oy, ox);
            }
            let top = oy * sh - pt;
            if !buffered {
                for ox in cols.clone() {
                    let left = ox * sw - pl;
                    let mut m = f32::NEG_INFINITY;
                    for ky in 0..kh {
                        let r = &xc[(top + ky * dh) * in_w..(top + ky * dh + 1) * in_w];
                        for kx in 0..kw {
                            m = max_fold(m, r[left + kx * dw].to_f32());
                        }
                    }
                    yrow[ox] = f16::from_f32(m);
                }
                continue;
            }
            let acc = &mut acc[cols.clone()];
            acc.fill(f32::NEG_INFINITY);
            for ky in 0..kh {
                let iy = top + ky * dh;
                xc[iy * in_w..(iy + 1) * in_w].convert_to_f32_slice(&mut row[..in_w]);
                for (a, ox) in acc.iter_mut().zip(cols.clone()) {
                    let left = ox * sw - pl;
                    let mut m = f32::NEG_INFINITY;
                    for kx in 0..kw {
                        m = max_fold(m, row[left + kx * dw]);
                    }
                    *a = max_fold(*a, m);
                }
            }
            yrow[cols.clone()].convert_from_f32_slice(acc);
        }
    }
    Ok(())
}

/// Input and output row widths of the buffered interior: 2 KiB of f32 each
/// on the stack (this module also runs on microcontrollers), enough for
/// every preset's max pool (208 input columns at `edge` and `paper`).
const ROW_CAP: usize = 512;

/// The reference's max step: `v` replaces `m` only when larger (NaN never).
#[inline]
fn max_fold(m: f32, v: f32) -> f32 {
    if v > m {
        v
    } else {
        m
    }
}

/// Outputs `o` whose taps `o·s + k·d − pad` (`k < taps`) all lie in `0..n`.
fn interior(pad: usize, n: usize, taps: usize, s: usize, d: usize, outs: usize) -> core::ops::Range<usize> {
    let lo = pad.div_ceil(s).min(outs);
    let span = (taps.max(1) - 1) * d;
    // Last tap `o·s + span − pad ≤ n − 1`.
    let hi = if n + pad > span { ((n - 1 + pad - span) / s + 1).min(outs) } else { 0 };
    lo..hi.max(lo)
}
