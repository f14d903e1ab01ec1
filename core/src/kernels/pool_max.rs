//! Max pooling with the window's bounds checks hoisted out of the interior,
//! bit-identical to [`reference::pool2d`] and portable.
//!
//! The reference tests every tap against the padding. Here the output rows
//! and columns whose whole window lies inside the input are found once; they
//! take the taps without tests, in the reference's `ky`, `kx` order (the
//! order matters for `±0` and NaN: `v > m ? v : m`). Border outputs and
//! average pooling run the reference.

use half::f16;

use super::reference::{self, pool_point};
use super::{Pool2d, PoolKind};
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
            for ox in cols.clone() {
                let left = ox * sw - pl;
                let mut m = f32::NEG_INFINITY;
                for ky in 0..kh {
                    let row = &xc[(top + ky * dh) * in_w..(top + ky * dh + 1) * in_w];
                    for kx in 0..kw {
                        let v = row[left + kx * dw].to_f32();
                        m = if v > m { v } else { m };
                    }
                }
                yrow[ox] = f16::from_f32(m);
            }
        }
    }
    Ok(())
}

/// Outputs `o` whose taps `o·s + k·d − pad` (`k < taps`) all lie in `0..n`.
fn interior(pad: usize, n: usize, taps: usize, s: usize, d: usize, outs: usize) -> core::ops::Range<usize> {
    let lo = pad.div_ceil(s).min(outs);
    let span = (taps.max(1) - 1) * d;
    // Last tap `o·s + span − pad ≤ n − 1`.
    let hi = if n + pad > span { ((n - 1 + pad - span) / s + 1).min(outs) } else { 0 };
    lo..hi.max(lo)
}
